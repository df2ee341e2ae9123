//! Reference trajectories: deterministic functions of the simulated time t = k·T, so a lockstep run with a
//! moving reference is as reproducible as one with a step.

use crate::model::Joint;
use std::f64::consts::PI;

/// The shortest move duration or sine period accepted, s.
pub const MIN_TIME_SCALE_S: f64 = 1e-3;

/// The reference and its first two derivatives at one time (the controller's feedforward is θ̈d).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefPoint {
    pub theta: Joint,
    pub omega: Joint,
    pub accel: Joint,
}

impl RefPoint {
    pub fn hold(theta: Joint) -> Self {
        Self {
            theta,
            omega: Joint::zeros(),
            accel: Joint::zeros(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trajectory {
    /// A constant reference (the seed's): θd for all t.
    Step { theta_d: Joint },
    /// Minimum-jerk (quintic) motion from `from` to `to` over [start, start + duration], at rest at both
    /// ends: s(τ) = 10τ³ − 15τ⁴ + 6τ⁵.
    MinJerk {
        from: Joint,
        to: Joint,
        start: f64,
        duration: f64,
    },
    /// θd(t) = center + amplitude · sin(2π t / period).
    Sine {
        center: Joint,
        amplitude: Joint,
        period: f64,
    },
}

impl Trajectory {
    /// Moving references need the feedforward form of the control law; a step keeps the seed's exact one.
    pub fn is_step(&self) -> bool {
        matches!(self, Self::Step { .. })
    }

    pub fn at(&self, t: f64) -> RefPoint {
        match *self {
            Self::Step { theta_d } => RefPoint::hold(theta_d),
            Self::MinJerk {
                from,
                to,
                start,
                duration,
            } => {
                let tau = ((t - start) / duration).clamp(0.0, 1.0);
                let (t2, t3) = (tau * tau, tau * tau * tau);
                let s = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
                // Both vanish exactly at τ = 0 and τ = 1 (the clamped values before and after the move).
                let ds = 30.0 * t2 * (1.0 - tau) * (1.0 - tau) / duration;
                let dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2) / (duration * duration);
                let delta = to - from;
                RefPoint {
                    theta: from + delta * s,
                    omega: delta * ds,
                    accel: delta * dds,
                }
            }
            Self::Sine {
                center,
                amplitude,
                period,
            } => {
                let w = 2.0 * PI / period;
                let (sin, cos) = (w * t).sin_cos();
                RefPoint {
                    theta: center + amplitude * sin,
                    omega: amplitude * (w * cos),
                    accel: amplitude * (-w * w * sin),
                }
            }
        }
    }

    /// Checks the parameters a user gave (durations and periods must be positive and finite).
    pub fn validate(&self) -> Result<(), String> {
        let finite = |j: &Joint| j.iter().all(|v| v.is_finite());
        match self {
            Self::Step { theta_d } if !finite(theta_d) => {
                Err("the reference must be finite".to_owned())
            }
            Self::MinJerk {
                from,
                to,
                start,
                duration,
            } => {
                if !(finite(from) && finite(to) && start.is_finite()) {
                    return Err("the min-jerk motion's end points and start must be finite".into());
                }
                // Shorter than a millisecond, θ̈d (∝ 1/duration²) overflows for tiny values and no plant
                // rate armrt supports would sample the move.
                if !(duration.is_finite() && *duration >= MIN_TIME_SCALE_S) {
                    return Err(format!(
                        "the min-jerk motion's duration {duration} s must be at least {MIN_TIME_SCALE_S} s"
                    ));
                }
                Ok(())
            }
            Self::Sine {
                center,
                amplitude,
                period,
            } => {
                if !(finite(center) && finite(amplitude)) {
                    return Err("the sine's center and amplitude must be finite".into());
                }
                if !(period.is_finite() && *period >= MIN_TIME_SCALE_S) {
                    return Err(format!(
                        "the sine's period {period} s must be at least {MIN_TIME_SCALE_S} s"
                    ));
                }
                Ok(())
            }
            Self::Step { .. } => Ok(()),
        }
    }
}
