//! Two-link planar arm: point masses at the link tips, angles from the vertical, y up.
//!
//! The equations are derived from the seed report's kinetic and potential energy (its eqs 2 and 3)
//! with the Euler-Lagrange equation; the report's printed C and G vectors and its MATLAB appendix do
//! not follow from those energies (see docs/model.md for the errata).

use nalgebra::{Matrix2, Vector2};

/// Joint-space vector (θ, θ̇, θ̈, τ or v): one entry per joint.
pub type Joint = Vector2<f64>;

/// Invalid physical parameter: names the field and the rejected value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("{field} = {value} is not a finite number")]
    NotFinite { field: &'static str, value: f64 },
    #[error("{field} = {value} must be greater than zero")]
    NotPositive { field: &'static str, value: f64 },
    #[error("{field} = {value} must not be negative")]
    Negative { field: &'static str, value: f64 },
    #[error("{field} = {value:e} is outside {min:e} … {max:e}: the arm's dynamics overflow or vanish in floating point")]
    OutOfRange {
        field: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
}

/// Masses (kg) and lengths (m) an arm may have: far beyond any robot either way, but inside what f64
/// dynamics can square and multiply (l1 = 1e200 makes M infinite).
const SIZE_RANGE: (f64, f64) = (1e-6, 1e6);
/// Gravity up to 1000 m/s² (100 g).
const MAX_GRAVITY: f64 = 1e3;

fn sized(field: &'static str, value: f64) -> Result<f64, ParamError> {
    let value = positive(field, value)?;
    let (min, max) = SIZE_RANGE;
    if (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(ParamError::OutOfRange {
            field,
            value,
            min,
            max,
        })
    }
}

/// Physical parameters of the arm, valid by construction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmParams {
    m1: f64,
    m2: f64,
    l1: f64,
    l2: f64,
    g: f64,
}

/// Joint angles and velocities: the state the plant publishes every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState {
    pub theta: Joint,
    pub omega: Joint,
}

impl JointState {
    pub fn new(theta: Joint, omega: Joint) -> Self {
        Self { theta, omega }
    }

    /// At rest at the given angles.
    pub fn at_rest(theta: Joint) -> Self {
        Self::new(theta, Joint::zeros())
    }

    pub fn is_finite(&self) -> bool {
        self.theta
            .iter()
            .chain(self.omega.iter())
            .all(|x| x.is_finite())
    }
}

fn finite(field: &'static str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParamError::NotFinite { field, value })
    }
}

fn positive(field: &'static str, value: f64) -> Result<f64, ParamError> {
    if finite(field, value)? > 0.0 {
        Ok(value)
    } else {
        Err(ParamError::NotPositive { field, value })
    }
}

impl ArmParams {
    /// Standard gravity used by the seed report.
    pub const SEED_GRAVITY: f64 = 9.81;

    pub fn new(m1: f64, m2: f64, l1: f64, l2: f64, g: f64) -> Result<Self, ParamError> {
        let g = finite("g", g)?;
        if g < 0.0 {
            return Err(ParamError::Negative {
                field: "g",
                value: g,
            });
        }
        if g > MAX_GRAVITY {
            return Err(ParamError::OutOfRange {
                field: "g",
                value: g,
                min: 0.0,
                max: MAX_GRAVITY,
            });
        }
        Ok(Self {
            m1: sized("m1", m1)?,
            m2: sized("m2", m2)?,
            l1: sized("l1", l1)?,
            l2: sized("l2", l2)?,
            g,
        })
    }

    /// The seed report's arm: M1 = M2 = 1 kg, L1 = L2 = 1 m, g = 9.81 m/s².
    pub fn seed() -> Self {
        Self {
            m1: 1.0,
            m2: 1.0,
            l1: 1.0,
            l2: 1.0,
            g: Self::SEED_GRAVITY,
        }
    }

    pub fn m1(&self) -> f64 {
        self.m1
    }
    pub fn m2(&self) -> f64 {
        self.m2
    }
    pub fn l1(&self) -> f64 {
        self.l1
    }
    pub fn l2(&self) -> f64 {
        self.l2
    }
    pub fn g(&self) -> f64 {
        self.g
    }

    /// Inertia matrix M(θ) = [[D1, D2], [D2, D4]].
    pub fn inertia(&self, theta: &Joint) -> Matrix2<f64> {
        let (m1, m2, l1, l2) = (self.m1, self.m2, self.l1, self.l2);
        let c2 = theta[1].cos();
        let d4 = m2 * l2 * l2;
        let d2 = d4 + m2 * l1 * l2 * c2;
        let d1 = (m1 + m2) * l1 * l1 + d4 + 2.0 * m2 * l1 * l2 * c2;
        Matrix2::new(d1, d2, d2, d4)
    }

    /// Coriolis and centrifugal torques C(θ, θ̇) = [−h(2θ̇1θ̇2 + θ̇2²), h θ̇1²], h = M2 L1 L2 sin θ2.
    pub fn coriolis(&self, theta: &Joint, omega: &Joint) -> Joint {
        let h = self.m2 * self.l1 * self.l2 * theta[1].sin();
        Joint::new(
            -h * (2.0 * omega[0] * omega[1] + omega[1] * omega[1]),
            h * omega[0] * omega[0],
        )
    }

    /// Gravity torques G(θ) = ∂U/∂θ.
    pub fn gravity(&self, theta: &Joint) -> Joint {
        let s1 = theta[0].sin();
        let s12 = (theta[0] + theta[1]).sin();
        let g2 = -self.m2 * self.g * self.l2 * s12;
        Joint::new(-(self.m1 + self.m2) * self.g * self.l1 * s1 + g2, g2)
    }

    /// Forward dynamics θ̈ = M(θ)⁻¹ (τ − C − G).
    pub fn acceleration(&self, state: &JointState, tau: &Joint) -> Joint {
        let rhs = tau - self.coriolis(&state.theta, &state.omega) - self.gravity(&state.theta);
        solve_spd(&self.inertia(&state.theta), &rhs)
    }

    /// Kinetic energy E (seed eq 2).
    pub fn kinetic_energy(&self, state: &JointState) -> f64 {
        0.5 * state.omega.dot(&(self.inertia(&state.theta) * state.omega))
    }

    /// Potential energy U (seed eq 3), zero at the pivot height.
    pub fn potential_energy(&self, theta: &Joint) -> f64 {
        let y1 = self.l1 * theta[0].cos();
        let y2 = y1 + self.l2 * (theta[0] + theta[1]).cos();
        self.g * (self.m1 * y1 + self.m2 * y2)
    }

    pub fn total_energy(&self, state: &JointState) -> f64 {
        self.kinetic_energy(state) + self.potential_energy(&state.theta)
    }

    /// One fixed step of the plant: RK4 with τ held over the step (zero-order hold).
    ///
    /// The plant process and the in-process reference both call this, which is what makes their
    /// trajectories comparable bit for bit.
    pub fn step(&self, state: &JointState, tau: &Joint, dt: f64) -> JointState {
        rk4_step(state, dt, |s| self.acceleration(s, tau))
    }
}

/// Solves the 2×2 system explicitly (Cramer's rule): fixed operation order, no allocation, no pivoting
/// branches, so every process computes the same bits.
pub fn solve_spd(m: &Matrix2<f64>, rhs: &Joint) -> Joint {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    Joint::new(
        (m[(1, 1)] * rhs[0] - m[(0, 1)] * rhs[1]) / det,
        (m[(0, 0)] * rhs[1] - m[(1, 0)] * rhs[0]) / det,
    )
}

/// Classic fourth-order Runge-Kutta step of θ̈ = accel(θ, θ̇).
///
/// Generic over the acceleration so that a test can plug in another model (for example the seed's
/// printed Coriolis vector) and show that it breaks energy conservation.
pub fn rk4_step<F>(state: &JointState, dt: f64, accel: F) -> JointState
where
    F: Fn(&JointState) -> Joint,
{
    let half = 0.5 * dt;
    let k1_theta = state.omega;
    let k1_omega = accel(state);

    let s2 = JointState::new(state.theta + k1_theta * half, state.omega + k1_omega * half);
    let k2_theta = s2.omega;
    let k2_omega = accel(&s2);

    let s3 = JointState::new(state.theta + k2_theta * half, state.omega + k2_omega * half);
    let k3_theta = s3.omega;
    let k3_omega = accel(&s3);

    let s4 = JointState::new(state.theta + k3_theta * dt, state.omega + k3_omega * dt);
    let k4_theta = s4.omega;
    let k4_omega = accel(&s4);

    let sixth = dt / 6.0;
    JointState::new(
        state.theta + (k1_theta + (k2_theta + k3_theta) * 2.0 + k4_theta) * sixth,
        state.omega + (k1_omega + (k2_omega + k3_omega) * 2.0 + k4_omega) * sixth,
    )
}

/// τ clamped joint by joint to ±limit (unchanged without a limit): the actuators' saturation, and what the
/// constrained law keeps its commands to.
#[inline]
pub fn saturate(tau: &Joint, limit: Option<Joint>) -> Joint {
    match limit {
        Some(l) => Joint::new(tau[0].clamp(-l[0], l[0]), tau[1].clamp(-l[1], l[1])),
        None => *tau,
    }
}
