//! Changes for the controller: `--steer-from`'s, checked before Start, and the live view's, decided
//! during the run (each scheduled on a tick, sent, logged and answered).

use super::{Peers, Plan, Run, Session};
use crate::live::STEER_TOPIC;
use crate::steering::{self, Change};
use crate::Args;
use armrt::cli::Failure;
use armrt::protocol::{LOCKSTEP_LOGGER_LEAD, MAX_SETPOINTS, MODE_LOCKSTEP};
use std::time::{Duration, Instant};

/// Realtime: a live change applies this far after the tick now due, so that it reaches the controller
/// before the state it applies from (a control command takes microseconds; the supervisor's loop polls
/// every millisecond).
const STEER_LEAD: Duration = Duration::from_millis(20);

/// Live requests decided (and logged) per second at most; beyond that a client that floods the steering
/// topic is answered with a refusal and counted, not logged, so it cannot grow the log without bound.
pub(super) const STEER_PER_SECOND: u32 = 20;

impl Session {
    /// `--steer-from`'s changes, checked against this run: inside it, gains only for a controller that
    /// takes them, no more than the controller can queue. A refusal releases the peers.
    pub(super) fn replayed_changes(
        &self,
        args: &Args,
        peers: &Peers,
        plan: &Plan,
    ) -> Result<Vec<(u64, Change)>, Failure> {
        let Some(path) = &args.steer_from else {
            return Ok(Vec::new());
        };
        let refuse = |why: String| {
            self.release_peers();
            Failure::bad_input(format!("--steer-from {}: {why}", path.display()))
        };
        let changes = steering::from_log(path).map_err(&refuse)?;
        if let Some((at, _)) = changes.iter().find(|(at, _)| *at >= plan.ticks) {
            return Err(refuse(format!(
                "a change applies from tick {at}, after this run's last tick {}",
                plan.ticks - 1
            )));
        }
        let gains = changes
            .iter()
            .filter(|(_, c)| matches!(c, Change::Gains { .. }))
            .count();
        if gains > 0 && !peers.controller_retunes {
            return Err(refuse(format!(
                "it changes the gains {gains} times, and this controller takes no gain changes"
            )));
        }
        if gains > MAX_SETPOINTS || changes.len() - gains + args.setpoints.len() > MAX_SETPOINTS {
            return Err(refuse(format!(
                "more changes than the {MAX_SETPOINTS} of each kind a controller queues"
            )));
        }
        Ok(changes)
    }
}

impl Run<'_> {
    /// The changes the controller was sent before Start: held as queued, `--steer-from`'s also logged.
    pub(super) fn hold_sent_changes(&mut self, replayed: &[(u64, Change)]) -> Result<(), Failure> {
        let (args, plan, recorder, run) = (
            self.args,
            &self.plan,
            &mut self.recorder,
            &mut self.recording,
        );
        // The controller's queues already hold these: live changes count against the same bound.
        for &(at, theta_d) in &args.setpoints {
            run.queued(
                &Change::Setpoint(theta_d),
                (at * plan.rate_hz).round() as u64,
            );
        }
        for (from_seq, change) in replayed {
            run.queued(change, *from_seq);
        }
        if let Some(path) = &args.steer_from {
            let source = format!("--steer-from {}", path.display());
            for (from_seq, change) in replayed {
                if let Change::Setpoint(_) = change {
                    run.pairing.expect_change(*from_seq);
                }
                recorder
                    .steering(&change.record(Ok(*from_seq), &source), 0, 0)
                    .map_err(Failure::io)?;
            }
        }
        Ok(())
    }

    /// Decides on every change the live view's clients sent since the last look: an accepted one goes to
    /// the controller with the tick it applies from; each is logged and answered.
    pub(super) fn steer(&mut self) -> Result<(), Failure> {
        let requests: Vec<_> = match self.recorder.live() {
            Some(live) => live.requests().collect(),
            None => return Ok(()),
        };
        for request in requests {
            if self.recording.steer_window.elapsed() >= Duration::from_secs(1) {
                self.recording.steer_window = Instant::now();
                self.recording.steer_in_window = 0;
            }
            if self.recording.steer_in_window >= STEER_PER_SECOND {
                self.recording.steer_flooded += 1;
                request.answer(
                    false,
                    &format!("refused: more than {STEER_PER_SECOND} changes a second (not logged)"),
                );
                continue;
            }
            self.recording.steer_in_window += 1;
            let source = request.source();
            let newest = self.recording.drain.last_state_seq.unwrap_or(0);
            let decided = if request.topic != STEER_TOPIC {
                Err(format!(
                    "armrt takes changes on {STEER_TOPIC} only, not on {}",
                    request.topic
                ))
            } else {
                steering::parse(&request.payload)
            };
            let change = match decided {
                Ok(change) => change,
                Err(reason) => {
                    let record = steering::refused_message(&reason, &source);
                    self.recorder
                        .steering(&record, newest, armrt::node::clock::monotonic_ns())
                        .map_err(Failure::io)?;
                    self.say(&format!("{source}: refused: {reason}"));
                    request.answer(false, &format!("refused: {reason}"));
                    continue;
                }
            };
            let outcome = self.schedule(&change);
            let record = change.record(outcome.as_ref().copied().map_err(String::as_str), &source);
            match &outcome {
                Ok(from_seq) => {
                    self.session.send_control(change.command(*from_seq))?;
                    if let Change::Setpoint(_) = change {
                        self.recording.pairing.expect_change(*from_seq);
                    }
                    let message = format!(
                        "accepted: {} from tick {from_seq} (t = {:.3} s)",
                        change.describe(),
                        *from_seq as f64 / self.plan.rate_hz
                    );
                    self.say(&format!("{source}: {message}"));
                    request.answer(true, &message);
                }
                Err(reason) => {
                    self.say(&format!("{source}: refused: {reason}"));
                    request.answer(false, &format!("refused: {reason}"));
                }
            }
            self.recorder
                .steering(&record, newest, armrt::node::clock::monotonic_ns())
                .map_err(Failure::io)?;
        }
        Ok(())
    }

    /// The tick a valid change applies from, or why it cannot apply. Realtime: [`STEER_LEAD`] after the
    /// tick now due by the clock. Lockstep: the first state the plant may not publish before the log's
    /// next progress report, which the supervisor sends only after this command.
    fn schedule(&mut self, change: &Change) -> Result<u64, String> {
        let (peers, plan, run) = (self.peers, &self.plan, &mut self.recording);
        if let Change::Gains { .. } = change {
            if !run.controllers.retunes {
                return Err(format!(
                    "this controller takes no gain changes ({})",
                    run.controllers.description
                ));
            }
        }
        let from_seq = if peers.plant.mode == MODE_LOCKSTEP {
            run.progress_sent.saturating_add(LOCKSTEP_LOGGER_LEAD)
        } else {
            let due =
                armrt::node::clock::monotonic_ns().saturating_sub(run.start_at_ns) / plan.period_ns;
            due + (STEER_LEAD.as_nanos() as u64)
                .div_ceil(plan.period_ns)
                .max(1)
        };
        if from_seq >= plan.ticks {
            return Err(format!(
                "the run ends at tick {} before the change could apply (tick {from_seq})",
                plan.ticks - 1
            ));
        }
        let newest = run.drain.last_state_seq.unwrap_or(0);
        let pending = run
            .pending
            .entry(std::mem::discriminant(change))
            .or_default();
        pending.retain(|&at| at > newest);
        if pending.len() >= MAX_SETPOINTS {
            return Err(format!(
                "{MAX_SETPOINTS} changes of this kind are still to apply: the controller queues no more"
            ));
        }
        run.queued(change, from_seq);
        Ok(from_seq)
    }

    fn say(&self, line: &str) {
        if !self.args.quiet {
            eprintln!("armrt-supervisor: {line}");
        }
    }
}
