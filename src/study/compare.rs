//! Figures of one law on one scenario, from the ticks of [`crate::study::sim::run_law`]: what the comparison
//! command prints side by side and what the tests compare.

use crate::model::Joint;
use crate::report::timing::{LatencyHistogram, Percentiles};
use crate::report::tracking::TrackingError;
use crate::study::sim::{settling_time, LawTick};

#[derive(Debug, Clone, PartialEq)]
pub struct LawFigures {
    pub rms_error: Joint,
    pub max_abs_error: Joint,
    /// Largest |τ| the law commanded, and the plant applied (after saturation).
    pub peak_tau_commanded: Joint,
    pub peak_tau_applied: Joint,
    /// Ticks whose commanded torque the actuators clipped (either joint).
    pub saturated_ticks: u64,
    /// 2 % settling time per joint (None: not settled by the end).
    pub settling_s: [Option<f64>; 2],
    pub compute: Percentiles,
    /// Ticks Clarabel was asked (fallbacks included).
    pub solver_calls: u64,
    /// Ticks the warm-started active-set method solved (Clarabel not asked).
    pub active_set: u64,
    pub fallbacks: u64,
}

pub fn figures(ticks: &[LawTick], limit: Option<Joint>) -> LawFigures {
    let mut tracking = TrackingError::default();
    let mut peak_cmd = Joint::zeros();
    let mut peak_applied = Joint::zeros();
    let mut saturated = 0;
    let mut compute = LatencyHistogram::new();
    let (mut solver_calls, mut active_set, mut fallbacks) = (0, 0, 0);
    let mut errors: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    let times: Vec<f64> = ticks.iter().map(|t| t.record.time).collect();
    for t in ticks {
        let e = t.theta_d - t.record.theta;
        tracking.add([e[0], e[1]]);
        for j in 0..2 {
            peak_cmd[j] = peak_cmd[j].max(t.record.tau[j].abs());
            peak_applied[j] = peak_applied[j].max(t.tau_applied[j].abs());
            errors[j].push(e[j]);
        }
        if let Some(l) = limit {
            if t.record.tau[0].abs() > l[0] || t.record.tau[1].abs() > l[1] {
                saturated += 1;
            }
        }
        compute.record(t.compute_ns);
        match t.solve {
            Some(crate::mpc::Solve::Clarabel { .. }) => solver_calls += 1,
            Some(crate::mpc::Solve::ActiveSet { .. }) => active_set += 1,
            Some(crate::mpc::Solve::Fallback) => {
                solver_calls += 1;
                fallbacks += 1;
            }
            _ => {}
        }
    }
    LawFigures {
        rms_error: Joint::from(tracking.rms_per_joint()),
        max_abs_error: Joint::from(tracking.max_abs_per_joint()),
        peak_tau_commanded: peak_cmd,
        peak_tau_applied: peak_applied,
        saturated_ticks: saturated,
        settling_s: [
            settling_time(&times, &errors[0], 0.02),
            settling_time(&times, &errors[1], 0.02),
        ],
        compute: compute.percentiles(),
        solver_calls,
        active_set,
        fallbacks,
    }
}
