//! The run's loop: drain and record, look for dead peers and for hellos, take the live view's changes,
//! until the run ends.

use super::changes::STEER_PER_SECOND;
use super::liveness::LIVENESS_EVERY;
use super::{Run, POLL};
use crate::report::EndedBy;
use armrt::cli::Failure;
use armrt::protocol::MODE_LOCKSTEP;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// After the last state, how long to wait for its torque and tick report before closing the log.
const LAST_TORQUE_GRACE: Duration = Duration::from_millis(500);

impl Run<'_> {
    /// Drains and records until the run ends, and says how it ended.
    pub(super) fn run_loop(&mut self) -> Result<EndedBy, Failure> {
        let mut last_progress = Instant::now();
        let peer_timeout = Duration::from_secs_f64(self.args.peer_timeout);
        let mut status = StatusLine::new(!self.args.quiet);
        let mut last_liveness = Instant::now();
        let last_tick = self.plan.ticks - 1;
        let ended_by = loop {
            self.steer()?;
            let run = &mut self.recording;
            if let Some(summary) = run.live_timing.due(&run.stats, run.started) {
                self.recorder
                    .timing(&summary, armrt::node::clock::monotonic_ns())
                    .map_err(Failure::io)?;
            }
            if last_liveness.elapsed() >= LIVENESS_EVERY {
                last_liveness = Instant::now();
                if self.watch_peers()? {
                    break EndedBy::PeerDied;
                }
                self.hellos_during_run()?;
            }
            let progressed = self.drain()?;
            let (args, peers, plan, run) = (self.args, self.peers, &self.plan, &mut self.recording);
            if let Some(at) = args.inject_transport_failure {
                if run.drain.newest_state_seq.is_some_and(|k| k >= at) {
                    return Err(Failure::transport(format!(
                        "receiving states: a failure injected after tick {at} (--inject-transport-failure)"
                    )));
                }
            }
            if peers.plant.mode == MODE_LOCKSTEP && progressed {
                run.progress_sent = self.session.report_progress(&run.drain)?;
            }
            self.recorder.flush_if_due().map_err(Failure::io)?;
            status.maybe_show(|| {
                let elapsed = run.started.elapsed().as_secs_f64();
                run.stats.status(plan.ticks, plan.period_ns, elapsed)
            });
            if progressed {
                last_progress = Instant::now();
            }
            let drain = &run.drain;
            if drain.last_state_seen && run.last_state_at.is_none() {
                run.last_state_at = Some(Instant::now());
            }
            if let Some(at) = run.last_state_at {
                // A plant may publish the last tick report after the last state (the Python plant does).
                let answered = drain.last_torque_seq == Some(last_tick);
                // A controller that sends ControllerStats sends them for the last torque too.
                let stats_done = drain.last_stats_seq.is_none_or(|seq| seq == last_tick);
                if (answered && drain.last_tick_seen && stats_done)
                    || at.elapsed() > LAST_TORQUE_GRACE
                {
                    break EndedBy::Completed;
                }
            }
            if self.stop.load(Ordering::SeqCst) {
                break EndedBy::Signal;
            }
            if last_progress.elapsed() > peer_timeout {
                break EndedBy::PlantStopped;
            }
            std::thread::sleep(POLL);
        };
        status.finish();
        if self.recording.steer_flooded > 0 {
            eprintln!(
                "armrt-supervisor: {} live requests refused without a log record: more than {STEER_PER_SECOND} a second",
                self.recording.steer_flooded
            );
        }
        Ok(ended_by)
    }
}

/// The live status: one updating line on a terminal, a plain line per second otherwise (stderr).
struct StatusLine {
    enabled: bool,
    terminal: bool,
    last: Option<Instant>,
    shown: bool,
}

impl StatusLine {
    fn new(enabled: bool) -> Self {
        use std::io::IsTerminal;
        Self {
            enabled,
            terminal: std::io::stderr().is_terminal(),
            last: None,
            shown: false,
        }
    }

    fn maybe_show(&mut self, line: impl FnOnce() -> String) {
        let every = if self.terminal {
            Duration::from_millis(250)
        } else {
            Duration::from_secs(1)
        };
        if !self.enabled || self.last.is_some_and(|t| t.elapsed() < every) {
            return;
        }
        if self.last.is_none() {
            // First call: start the clock, show nothing yet.
            self.last = Some(Instant::now());
            return;
        }
        self.last = Some(Instant::now());
        if self.terminal {
            eprint!("\r{}\x1b[K", line());
        } else {
            eprintln!("armrt-supervisor: {}", line());
        }
        self.shown = true;
    }

    fn finish(&self) {
        if self.enabled && self.terminal && self.shown {
            eprintln!();
        }
    }
}
