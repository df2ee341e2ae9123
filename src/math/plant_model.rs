//! What a real arm adds to the nominal model, for robustness studies: a payload, viscous joint
//! friction, actuator torque limits and sensor noise. All deterministic (the noise is seeded), so a
//! lockstep run with a variant is as reproducible as one without.

use crate::model::{rk4_step, saturate, ArmParams, Joint, JointState};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;

/// The plant's physics: the true arm, its friction and its actuators' limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantModel {
    pub arm: ArmParams,
    /// Viscous friction per joint, τ_f = −b θ̇, N·m·s/rad.
    pub friction: Joint,
    /// Actuator limits |τ_i| ≤ L_i, N·m; None: unlimited.
    pub torque_limit: Option<Joint>,
}

impl PlantModel {
    /// The arm alone: no friction, no limits (bit-identical to [`ArmParams::step`]).
    pub fn ideal(arm: ArmParams) -> Self {
        Self {
            arm,
            friction: Joint::zeros(),
            torque_limit: None,
        }
    }

    /// The torque the actuators deliver for a commanded one.
    #[inline]
    pub fn saturate(&self, tau: &Joint) -> Joint {
        saturate(tau, self.torque_limit)
    }

    /// One RK4 step with `tau` (already saturated) held over it; friction acts inside the step.
    #[inline]
    pub fn step(&self, state: &JointState, tau: &Joint, dt: f64) -> JointState {
        if self.friction == Joint::zeros() {
            return self.arm.step(state, tau, dt);
        }
        rk4_step(state, dt, |s| {
            let net = tau - self.friction.component_mul(&s.omega);
            self.arm.acceleration(s, &net)
        })
    }
}

/// Gaussian noise on the published joint state (the plant's own state stays exact).
#[derive(Debug, Clone)]
pub struct SensorNoise {
    rng: Pcg64Mcg,
    theta: Normal<f64>,
    omega: Normal<f64>,
}

impl SensorNoise {
    /// σθ in rad and σω in rad/s (≥ 0, finite); the same seed gives the same noise sequence.
    pub fn new(sigma_theta: f64, sigma_omega: f64, seed: u64) -> Result<Self, String> {
        for (name, sigma) in [("σθ", sigma_theta), ("σω", sigma_omega)] {
            if !sigma.is_finite() || sigma < 0.0 {
                return Err(format!(
                    "noise {name} = {sigma} must be a finite number ≥ 0"
                ));
            }
        }
        let normal = |sigma| Normal::new(0.0, sigma).map_err(|e| e.to_string());
        Ok(Self {
            rng: Pcg64Mcg::seed_from_u64(seed),
            theta: normal(sigma_theta)?,
            omega: normal(sigma_omega)?,
        })
    }

    /// The state as the sensors report it.
    #[inline]
    pub fn measure(&mut self, x: &JointState) -> JointState {
        let mut noisy = *x;
        for i in 0..2 {
            noisy.theta[i] += self.theta.sample(&mut self.rng);
            noisy.omega[i] += self.omega.sample(&mut self.rng);
        }
        noisy
    }
}
