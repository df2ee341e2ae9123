//! A run's score: how well it tracked, what it cost in torque, and what its misses did. One definition for the
//! in-process run of a sweep point and for the log of the same point run as processes, so that the two give
//! the same bits (docs/robustness.md, "The sweep's metrics").

use crate::protocol::{TorqueOutcome, FLAG_SAFE_MODE};
use crate::report::tracking::{self, TrackingError};

/// What the score needs of one tick k: the state the plant published, the reference the controller used for
/// it (from its torque; `None` if no torque answered it), and the plant's tick report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoredTick {
    pub seq: u64,
    pub theta: [f64; 2],
    pub omega: [f64; 2],
    /// The torque applied over the step into this state (after saturation).
    pub tau_applied: [f64; 2],
    pub theta_d: Option<[f64; 2]>,
    /// The tick report's outcome for the torque that answered state k − 1.
    pub outcome: Option<TorqueOutcome>,
    pub safe_mode: bool,
}

impl ScoredTick {
    pub fn new(
        state: &crate::protocol::StateSample,
        theta_d: Option<[f64; 2]>,
        outcome: u32,
    ) -> Self {
        Self {
            seq: state.seq,
            theta: state.theta,
            omega: state.omega,
            tau_applied: state.tau_applied,
            theta_d,
            outcome: TorqueOutcome::from_u32(outcome),
            safe_mode: state.flags & FLAG_SAFE_MODE != 0,
        }
    }
}

/// The score of one run. Errors are the norm |e| over both joints of e = θd − θ, rad
/// ([`crate::report::tracking`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Score {
    pub ticks: u64,
    /// √(mean over ticks of ‖e‖²).
    pub rms_error: f64,
    pub max_error: f64,
    pub final_error: f64,
    /// 2 % settling time: the simulated time of the first tick after which ‖e‖ stays within 2 % of ‖e₀‖; `None`
    /// if the run ends outside that band.
    pub settling_time: Option<f64>,
    /// How far a joint went past its reference, as a percentage of its initial error (the larger joint).
    pub overshoot_pct: f64,
    /// max |τ applied| over both joints, N·m.
    pub peak_tau: f64,
    /// Ticks whose torque was late or missing (the plant applied its fallback).
    pub misses: u64,
    pub safe_mode_ticks: u64,
    /// A state was not finite, or the run ended farther from its reference than it began.
    pub diverged: bool,
}

/// Scores ticks 0, 1, … of one run, in order, at period `period_s`.
pub fn score(ticks: &[ScoredTick], period_s: f64) -> Score {
    let mut scorer = Scorer::new(period_s);
    for tick in ticks {
        scorer.add(tick);
    }
    scorer.finish()
}

/// [`score`] one tick at a time, so that a long in-process run keeps no trajectory.
#[derive(Debug, Clone)]
pub struct Scorer {
    period_s: f64,
    ticks: u64,
    theta_d: Option<[f64; 2]>,
    first_error: Option<[f64; 2]>,
    initial: f64,
    band: f64,
    errors: TrackingError,
    overshoot: f64,
    peak_tau: f64,
    misses: u64,
    safe_mode_ticks: u64,
    finite: bool,
    /// The time of the first tick of the current stretch inside the 2 % band (None while outside).
    settled_at: Option<f64>,
}

impl Scorer {
    pub fn new(period_s: f64) -> Self {
        Self {
            period_s,
            ticks: 0,
            theta_d: None,
            first_error: None,
            initial: 0.0,
            band: 0.0,
            errors: TrackingError::default(),
            overshoot: 0.0,
            peak_tau: 0.0,
            misses: 0,
            safe_mode_ticks: 0,
            finite: true,
            settled_at: None,
        }
    }

    pub fn add(&mut self, tick: &ScoredTick) {
        // A state no torque answered keeps the reference before it (armrt's lockstep answers state 0).
        let theta_d = tick.theta_d.or(self.theta_d).unwrap_or([0.0; 2]);
        self.theta_d = Some(theta_d);
        let e = tracking::error(theta_d, tick.theta);
        let norm = tracking::norm(e);
        let e0 = match self.first_error {
            Some(e0) => e0,
            None => {
                self.first_error = Some(e);
                self.initial = norm;
                self.band = 0.02 * norm.abs();
                e
            }
        };
        for j in 0..2 {
            // Past the reference: the error has the other sign than at the start.
            if e0[j] != 0.0 {
                self.overshoot = self
                    .overshoot
                    .max(-e[j] * e0[j].signum() / e0[j].abs() * 100.0);
            }
        }
        self.finite &= tick.theta.iter().chain(&tick.omega).all(|x| x.is_finite());
        self.errors.add(e);
        self.peak_tau = tick
            .tau_applied
            .iter()
            .fold(self.peak_tau, |p, t| p.max(t.abs()));
        self.misses += u64::from(matches!(
            tick.outcome,
            Some(TorqueOutcome::Late | TorqueOutcome::Missing | TorqueOutcome::PlantLate)
        ));
        self.safe_mode_ticks += u64::from(tick.safe_mode);
        let t = crate::node::clock::tick_time(tick.seq, self.period_s);
        if norm.abs() > self.band {
            self.settled_at = None;
        } else if self.settled_at.is_none() {
            self.settled_at = Some(t);
        }
        self.ticks += 1;
    }

    pub fn finish(self) -> Score {
        let last_inside = self.ticks > 0 && self.settled_at.is_some();
        let final_error = self.errors.final_norm();
        Score {
            ticks: self.ticks,
            rms_error: self.errors.rms_norm(),
            max_error: self.errors.max_norm(),
            final_error,
            settling_time: if last_inside { self.settled_at } else { None },
            overshoot_pct: self.overshoot.max(0.0),
            peak_tau: self.peak_tau,
            misses: self.misses,
            safe_mode_ticks: self.safe_mode_ticks,
            diverged: !self.finite || final_error.is_nan() || final_error > self.initial,
        }
    }
}

/// The score of a recorded lockstep run (the process path of a sweep): its states, the references its torques
/// carried, and its tick reports.
pub fn score_log(path: &std::path::Path) -> Result<Score, String> {
    let log = crate::log::read::read_recorded(path)?;
    if let Some(cut) = &log.cut {
        return Err(format!("the log ends early: {cut}"));
    }
    let theta_d: std::collections::BTreeMap<u64, [f64; 2]> =
        log.torques.iter().map(|t| (t.seq, t.theta_d)).collect();
    let outcomes: std::collections::BTreeMap<u64, u8> =
        log.ticks.iter().map(|t| (t.seq, t.outcome)).collect();
    let ticks: Vec<ScoredTick> = log
        .states
        .values()
        .map(|state| {
            ScoredTick::new(
                state,
                theta_d.get(&state.seq).copied(),
                outcomes.get(&state.seq).map_or(u32::MAX, |&o| u32::from(o)),
            )
        })
        .collect();
    Ok(score(&ticks, log.period_ns as f64 * 1e-9))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(seq: u64, theta: f64, outcome: TorqueOutcome) -> ScoredTick {
        ScoredTick {
            seq,
            theta: [theta, 0.0],
            omega: [0.0; 2],
            tau_applied: [seq as f64, -2.0 * seq as f64],
            theta_d: Some([1.0, 0.0]),
            outcome: Some(outcome),
            safe_mode: seq == 2,
        }
    }

    #[test]
    fn a_run_that_overshoots_and_settles_is_scored_by_its_error_norm() {
        let ticks: Vec<_> = [0.0, 0.5, 1.1, 1.0, 1.0]
            .iter()
            .enumerate()
            .map(|(k, &theta)| {
                let outcome = if k == 3 {
                    TorqueOutcome::Missing
                } else {
                    TorqueOutcome::OnTime
                };
                tick(k as u64, theta, outcome)
            })
            .collect();
        let s = score(&ticks, 0.5);
        assert_eq!(s.ticks, 5);
        assert!((s.rms_error - ((1.0 + 0.25 + 0.01) / 5.0f64).sqrt()).abs() < 1e-15);
        assert_eq!(s.max_error, 1.0);
        assert_eq!(s.final_error, 0.0);
        assert!((s.overshoot_pct - 10.0).abs() < 1e-9);
        assert_eq!(s.settling_time, Some(1.5));
        assert_eq!(s.peak_tau, 8.0);
        assert_eq!((s.misses, s.safe_mode_ticks), (1, 1));
        assert!(!s.diverged);
    }

    #[test]
    fn a_run_that_ends_farther_away_or_not_finite_diverged() {
        let away: Vec<_> = [0.5, 0.0, -1.0]
            .iter()
            .enumerate()
            .map(|(k, &theta)| tick(k as u64, theta, TorqueOutcome::OnTime))
            .collect();
        let s = score(&away, 0.1);
        assert!(s.diverged);
        assert_eq!(s.settling_time, None);
        let mut nan = away.clone();
        nan[1].omega[0] = f64::NAN;
        nan[2].theta[0] = 0.9;
        assert!(score(&nan, 0.1).diverged);
        nan[1].omega[0] = 0.0;
        assert!(!score(&nan, 0.1).diverged);
    }
}
