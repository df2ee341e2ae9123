//! Pairs each state with the torque that answered it (they arrive on two queues, in either order), for the
//! error e = θd − θ and the reference changes worth a `/armrt/setpoint` record: one rule for a run's log
//! (the session) and a replay's (`armrt replay`).

use crate::log::cdr::{JointError, Setpoint};
use crate::protocol::{StateSample, TorqueSample, LOGGER_BUFFER};

/// (seq, θ) of a state seen.
type Seen = (u64, [f64; 2]);
/// (seq, θd, stamp) of a torque still waiting for its state.
type Waiting = (u64, [f64; 2], u64);

/// States kept for pairing with their torque. A drain takes every queued state before the torques, so a
/// logger that lags by up to a whole subscriber queue (LOGGER_BUFFER samples, more is lost and counted) still
/// finds each torque's state: with a shorter window a lockstep run whose logger fell 1024 ticks behind lost
/// error samples.
const RECENT: usize = LOGGER_BUFFER;

/// Pairs each state with the torque that answered it (they arrive on two queues, in either order) for the
/// error e = θd − θ, and notes the reference changes worth a `/armrt/setpoint` record.
pub struct Pairing {
    /// θ of recent states by seq % RECENT, to log e = θd − θ when their torque arrives.
    recent_theta: Box<[Option<Seen>]>,
    /// (seq, θd, stamp) of torques that arrived before their state.
    waiting_ref: Box<[Option<Waiting>]>,
    /// The ticks from which the supervisor's setpoint changes apply, latest first: those still to come.
    changes: Vec<u64>,
    /// Whether the run's first reference has been recorded.
    recorded: bool,
    /// A change is due: the reference before it, recorded as changed once a torque's θd differs from it (a
    /// change that reached the controller late applies from a later state than stated).
    awaiting: Option<[f64; 2]>,
    /// θd of the newest torque.
    last_theta_d: Option<[f64; 2]>,
}

impl Pairing {
    pub fn new(mut changes: Vec<u64>) -> Self {
        changes.sort_unstable_by(|a, b| b.cmp(a));
        Self {
            recent_theta: vec![None; RECENT].into_boxed_slice(),
            waiting_ref: vec![None; RECENT].into_boxed_slice(),
            changes,
            recorded: false,
            awaiting: None,
            last_theta_d: None,
        }
    }

    /// A reference change from tick `at` on, decided during the run.
    pub fn expect_change(&mut self, at: u64) {
        let place = self.changes.partition_point(|&c| c > at);
        self.changes.insert(place, at);
    }

    /// A state arrived: its error, if its torque came first (with that torque's stamp).
    pub fn state(&mut self, state: &StateSample) -> Option<(JointError, u64)> {
        let slot = (state.seq % RECENT as u64) as usize;
        self.recent_theta[slot] = Some((state.seq, state.theta));
        let (seq, theta_d, stamp_ns) = self.waiting_ref[slot].take()?;
        (seq == state.seq).then(|| (error(seq, &theta_d, &state.theta), stamp_ns))
    }

    /// A torque arrived: the reference change it starts, if any (the run's first reference, and each of
    /// the supervisor's setpoint changes from the tick it applies; a moving reference's θd of every tick
    /// is in the torque itself), and its error, if its state came first.
    pub fn torque(&mut self, torque: &TorqueSample) -> (Option<Setpoint>, Option<JointError>) {
        while self.changes.last().is_some_and(|&at| at <= torque.seq) {
            self.changes.pop();
            if self.awaiting.is_none() {
                self.awaiting = Some(self.last_theta_d.unwrap_or(torque.theta_d));
            }
        }
        let bits = |t: [f64; 2]| t.map(f64::to_bits);
        let moved = self
            .awaiting
            .is_some_and(|before| bits(before) != bits(torque.theta_d));
        let change = !self.recorded || moved;
        if moved {
            self.awaiting = None;
        }
        self.recorded = true;
        self.last_theta_d = Some(torque.theta_d);
        let setpoint = change.then_some(Setpoint {
            from_seq: torque.seq,
            theta_d: torque.theta_d,
        });
        let slot = (torque.seq % RECENT as u64) as usize;
        let error = match self.recent_theta[slot] {
            Some((seq, theta)) if seq == torque.seq => Some(error(seq, &torque.theta_d, &theta)),
            _ => {
                self.waiting_ref[slot] = Some((torque.seq, torque.theta_d, torque.stamp_ns));
                None
            }
        };
        (setpoint, error)
    }
}

/// e = θd − θ of state `seq`.
fn error(seq: u64, theta_d: &[f64; 2], theta: &[f64; 2]) -> JointError {
    JointError {
        seq,
        error: crate::report::tracking::error(*theta_d, *theta),
    }
}
