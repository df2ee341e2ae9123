//! Feedback linearization (seed eq 8) and the one-step MPC (seed eqs 14, 15) with its gain design
//! from a damping ratio and a natural frequency (seed eqs 18-21).

use crate::model::{ArmParams, Joint, JointState};

/// How far from 1/√2 the damping ratio may be and still count as the critical design ζ = √2/2; absorbs
/// ζ written as an 8-digit decimal or computed in floating point.
pub const ZETA_TOLERANCE: f64 = 1e-8;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GainError {
    #[error("{name} = {value} is not a finite number")]
    NotFinite { name: &'static str, value: f64 },
    #[error("natural frequency omega0 = {0} rad/s must be greater than zero")]
    NonPositiveOmega0(f64),
    #[error(
        "damping ratio zeta = {0} is below 1/sqrt(2) = 0.70710678...: eq 21 (omega0² h² − 4 zeta omega0 h + 2 = 0) \
         then has no real horizon h, so the one-step MPC cannot reach this response"
    )]
    ZetaTooSmall(f64),
    #[error("gain {name} = {value} must be greater than zero for a stable closed loop")]
    NonPositiveGain { name: &'static str, value: f64 },
}

/// MPC gains of eq 14: v = k3 θd − k1 θ − k2 θ̇ (the same for both joints).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
}

/// Result of the (ζ, ω0) design: the seed's horizon h, weight ρ and the gains they give.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainDesign {
    pub zeta: f64,
    pub omega0: f64,
    pub h: f64,
    pub rho: f64,
    pub gains: Gains,
}

fn finite(name: &'static str, value: f64) -> Result<f64, GainError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(GainError::NotFinite { name, value })
    }
}

impl Gains {
    /// Gains given directly (for example the seed's rounded 15.99 / 5.65).
    pub fn direct(k1: f64, k2: f64, k3: f64) -> Result<Self, GainError> {
        for (name, value) in [("k1", k1), ("k2", k2), ("k3", k3)] {
            if finite(name, value)? <= 0.0 {
                return Err(GainError::NonPositiveGain { name, value });
            }
        }
        Ok(Self { k1, k2, k3 })
    }

    /// Gains from a damping ratio and natural frequency; see [`design`].
    pub fn from_response(zeta: f64, omega0: f64) -> Result<Self, GainError> {
        design(zeta, omega0).map(|d| d.gains)
    }

    /// The one-step MPC law on the tracking error, with the reference's acceleration as feedforward:
    /// v = θ̈d + k1 (θd − θ) + k2 (θ̇d − θ̇). For a constant reference it is eq 14 with k3 = k1.
    #[inline]
    pub fn tracking_input(&self, state: &JointState, r: &crate::trajectory::RefPoint) -> Joint {
        r.accel + (r.theta - state.theta) * self.k1 + (r.omega - state.omega) * self.k2
    }

    /// The one-step MPC law (eq 14), per joint.
    #[inline]
    pub fn synthetic_input(&self, state: &JointState, theta_d: &Joint) -> Joint {
        theta_d * self.k3 - state.theta * self.k1 - state.omega * self.k2
    }
}

/// Designs h, ρ and the gains so that the closed loop behaves like ω0² / (s² + 2ζω0 s + ω0²).
///
/// h is the smaller root of eq 21, which makes ρ (eq 20) non-negative; k1, k2, k3 then follow from
/// eq 15. Analytically k1 = k3 = ω0² and k2 = 2ζω0.
pub fn design(zeta: f64, omega0: f64) -> Result<GainDesign, GainError> {
    finite("zeta", zeta)?;
    finite("omega0", omega0)?;
    if omega0 <= 0.0 {
        return Err(GainError::NonPositiveOmega0(omega0));
    }
    // Within the tolerance of 1/√2, eq 21 has its double root (the seed's design); rounding must not
    // turn that into a tiny negative discriminant (an error) or a spurious second root.
    let critical = std::f64::consts::FRAC_1_SQRT_2;
    if zeta < critical - ZETA_TOLERANCE {
        return Err(GainError::ZetaTooSmall(zeta));
    }
    // Discriminant of eq 21 divided by 4 ω0².
    // (At the tolerance's lower edge, zeta − critical rounds to just past it: the discriminant is then a
    // tiny negative number, which is the double root too, not a NaN horizon.)
    let disc = if (zeta - critical).abs() <= ZETA_TOLERANCE {
        0.0
    } else {
        (4.0 * zeta * zeta - 2.0).max(0.0)
    };
    let h = (2.0 * zeta - disc.sqrt()) / omega0;
    let rho = ((2.0 - (omega0 * h) * (omega0 * h)) / (4.0 * omega0 * omega0)).max(0.0);
    let k1 = 2.0 / (h * h + 4.0 * rho);
    let k2 = (2.0 * h * h + 4.0 * rho) / (h * h * h + 4.0 * rho * h);
    // An extreme ζ or ω0 overflows or cancels in floating point (ω0 = 1e300 gives k1 = inf): refuse it
    // here rather than let the law publish non-finite torques.
    let gains = Gains::direct(k1, k2, k1)?;
    Ok(GainDesign {
        zeta,
        omega0,
        h,
        rho,
        gains,
    })
}

/// The one-step MPC's horizon h and weight ρ that give these gains (eq 15 inverted), for the constrained
/// law's prediction step. With 4ρ = 2/k1 − h², eq 15 becomes k1 h² − 2 k2 h + 2 = 0; h is its smaller
/// root, as in [`design`]. Gains with k2² < 2 k1 (no real root: a ζ below 1/√2) get h = k2/k1.
pub fn horizon_of(gains: &Gains) -> (f64, f64) {
    let (k1, k2) = (gains.k1, gains.k2);
    let disc = (k2 * k2 - 2.0 * k1).max(0.0);
    let h = (k2 - disc.sqrt()) / k1;
    let rho = ((2.0 / k1 - h * h) / 4.0).max(0.0);
    (h, rho)
}

/// Feedback linearization (eq 8): τ = M(θ) v + C(θ, θ̇) + G(θ), with the controller's nominal model.
#[inline]
pub fn feedback_linearize(nominal: &ArmParams, state: &JointState, v: &Joint) -> Joint {
    nominal.inertia(&state.theta) * v
        + nominal.coriolis(&state.theta, &state.omega)
        + nominal.gravity(&state.theta)
}

/// One controller output: the synthetic input and the torque that realizes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub v: Joint,
    pub tau: Joint,
}

/// The FL+MPC controller: its own nominal arm model (which may differ from the plant's) and gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    pub nominal: ArmParams,
    pub gains: Gains,
}

impl Controller {
    pub fn new(nominal: ArmParams, gains: Gains) -> Self {
        Self { nominal, gains }
    }

    /// The seed's controller: seed arm, ζ = √2/2, ω0 = 4.
    pub fn seed() -> Self {
        let gains = Gains::from_response(std::f64::consts::FRAC_1_SQRT_2, 4.0)
            .expect("the seed's zeta and omega0 are a valid design");
        Self::new(ArmParams::seed(), gains)
    }

    /// A moving reference: the tracking law with feedforward, then FL.
    #[inline]
    pub fn track(&self, state: &JointState, r: &crate::trajectory::RefPoint) -> Command {
        let v = self.gains.tracking_input(state, r);
        let tau = feedback_linearize(&self.nominal, state, &v);
        Command { v, tau }
    }

    /// (state, reference) → (v, τ). Pure and allocation-free: this is the controller's tick.
    #[inline]
    pub fn command(&self, state: &JointState, theta_d: &Joint) -> Command {
        let v = self.gains.synthetic_input(state, theta_d);
        let tau = feedback_linearize(&self.nominal, state, &v);
        Command { v, tau }
    }
}
