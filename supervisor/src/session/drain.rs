//! The drain: everything the peers published moved into the log and the statistics; the lockstep plant
//! told how far the log has got.

use super::{Run, Session, POLL};
use armrt::cdr::TickTiming;
use armrt::cli::Failure;
use armrt::protocol::{self, LoggerProgress, FLAG_LAST};
use std::time::{Duration, Instant};

/// After a stop, how long to wait for the tick reports of the states already logged: the plant publishes a
/// tick's state and then its report, and Ctrl-C under run.sh stops the plant and the supervisor at once, so
/// the supervisor's last drain can fall between the two (a fresh-clone run of the suite saw it once).
const REPORT_GRACE: Duration = Duration::from_millis(500);

impl Run<'_> {
    /// The last drain: also waits (at most [`REPORT_GRACE`]) for the tick report of the newest state, so
    /// that a log never ends on a state without its report because the stop came between the two.
    pub(super) fn final_drain(&mut self) -> Result<(), Failure> {
        let began = Instant::now();
        loop {
            self.drain()?;
            let drain = &self.recording.drain;
            let report_pending = drain
                .newest_state_seq
                .is_some_and(|state| drain.last_tick_seq.is_none_or(|tick| tick < state));
            if !report_pending || began.elapsed() > REPORT_GRACE {
                return Ok(());
            }
            std::thread::sleep(POLL);
        }
    }

    /// Moves everything queued into the log and the statistics; true if anything arrived. A sample
    /// numbered past the run's last tick is counted as a contract violation and nothing else: it is not
    /// logged, paired, or taken as progress or as the end of the run.
    pub(super) fn drain(&mut self) -> Result<bool, Failure> {
        self.drain_controller_stats()?;
        let ticks = self.drain_ticks()?;
        let states = self.drain_states()?;
        let torques = self.drain_torques()?;
        Ok(ticks || states || torques)
    }

    /// The controller's statistics (constrained law only).
    fn drain_controller_stats(&mut self) -> Result<(), Failure> {
        let (recorder, run) = (&mut self.recorder, &mut self.recording);
        let (stats, drain) = (&mut run.stats, &mut run.drain);
        let in_run = |seq: u64| seq < run.ticks;
        let now = armrt::node::clock::monotonic_ns;
        while let Some(sample) = self
            .session
            .controller_stats
            .receive()
            .map_err(|e| rx("controller stats", e))?
        {
            stats.on_controller_stats(sample.payload());
            if !in_run(sample.payload().seq) {
                continue;
            }
            drain.last_stats_seq = Some(sample.payload().seq);
            recorder.mpc(sample.payload(), now()).map_err(Failure::io)?;
        }
        Ok(())
    }

    /// The plant's tick reports; true if any of the run's arrived.
    fn drain_ticks(&mut self) -> Result<bool, Failure> {
        let (recorder, run) = (&mut self.recorder, &mut self.recording);
        let (stats, drain) = (&mut run.stats, &mut run.drain);
        let live_timing = &mut run.live_timing;
        let in_run = |seq: u64| seq < run.ticks;
        let mut progressed = false;
        let now = armrt::node::clock::monotonic_ns;
        while let Some(sample) = self
            .session
            .tick
            .receive()
            .map_err(|e| rx("tick reports", e))?
        {
            let report = sample.payload();
            stats.on_tick(report, now());
            if !in_run(report.seq) {
                continue;
            }
            progressed = true;
            drain.last_tick_seen |= report.flags & FLAG_LAST != 0;
            drain.last_tick_seq = Some(report.seq);
            let timing = TickTiming::from_report(report, stats.remote.any());
            live_timing.on_tick(&timing);
            recorder.tick(&timing).map_err(Failure::io)?;
        }
        Ok(progressed)
    }

    /// The plant's states, each paired with the torque it is answered by; true if any of the run's arrived.
    fn drain_states(&mut self) -> Result<bool, Failure> {
        let (recorder, run) = (&mut self.recorder, &mut self.recording);
        let (stats, drain, pairing) = (&mut run.stats, &mut run.drain, &mut run.pairing);
        let in_run = |seq: u64| seq < run.ticks;
        let mut progressed = false;
        let now = armrt::node::clock::monotonic_ns;
        let resumed = &mut run.resumed;
        while let Some(sample) = self.session.state.receive().map_err(|e| rx("states", e))? {
            let state = *sample.payload();
            if *resumed == Some(state.seq) && drain.last_state_seq == Some(state.seq) {
                // Published again for a new controller (CONTROL_RESUME): logged already.
                *resumed = None;
                continue;
            }
            stats.on_state(&state, now());
            if !in_run(state.seq) {
                continue;
            }
            progressed = true;
            recorder.state(&state).map_err(Failure::io)?;
            if let Some((error, stamp_ns)) = pairing.state(&state) {
                stats.on_error(&error.error);
                recorder.error(&error, stamp_ns).map_err(Failure::io)?;
            }
            drain.last_state_seen |= state.flags & FLAG_LAST != 0;
            drain.state_at = Some(Instant::now());
            drain.last_state_seq = Some(state.seq);
            drain.newest_state_seq = drain.newest_state_seq.max(Some(state.seq));
        }
        Ok(progressed)
    }

    /// The controller's torques, with the setpoint changes they answer; true if any of the run's arrived.
    fn drain_torques(&mut self) -> Result<bool, Failure> {
        let (recorder, run) = (&mut self.recorder, &mut self.recording);
        let (stats, drain, pairing) = (&mut run.stats, &mut run.drain, &mut run.pairing);
        let live_timing = &mut run.live_timing;
        let in_run = |seq: u64| seq < run.ticks;
        let mut progressed = false;
        let now = armrt::node::clock::monotonic_ns;
        while let Some(sample) = self
            .session
            .torque
            .receive()
            .map_err(|e| rx("torques", e))?
        {
            let torque = *sample.payload();
            stats.on_torque(&torque, now());
            if !in_run(torque.seq) {
                continue;
            }
            progressed = true;
            live_timing.on_torque(&torque);
            let (change, error) = pairing.torque(&torque);
            if let Some(setpoint) = change {
                recorder
                    .setpoint(&setpoint, torque.stamp_ns)
                    .map_err(Failure::io)?;
            }
            recorder.torque(&torque).map_err(Failure::io)?;
            if let Some(error) = error {
                stats.on_error(&error.error);
                recorder
                    .error(&error, torque.stamp_ns)
                    .map_err(Failure::io)?;
            }
            drain.last_torque_seq = Some(torque.seq);
            drain.torque_at = Some(Instant::now());
        }
        Ok(progressed)
    }
}

fn rx(what: &str, e: iceoryx2::port::ReceiveError) -> Failure {
    Failure::transport(format!("receiving {what}: {e:?}"))
}

impl Session {
    /// Lockstep flow control: the ticks whose state, tick report and torque are all in the log; returns
    /// the count it sent.
    pub(super) fn report_progress(&self, drain: &Drain) -> Result<u64, Failure> {
        let logged = [
            drain.last_state_seq,
            drain.last_tick_seq,
            drain.last_torque_seq,
        ]
        .into_iter()
        .map(|seq| seq.map_or(0, |k| k.saturating_add(1)))
        .min()
        .unwrap_or(0);
        protocol::send(
            &self.logged,
            LoggerProgress {
                ticks_logged: logged,
            },
        )
        .map_err(|e| Failure::transport(format!("publishing the logger's progress: {e:?}")))?;
        Ok(logged)
    }
}

/// What the drain loop has seen so far that decides when the run is over.
#[derive(Default)]
pub(super) struct Drain {
    /// When the newest state and torque arrived (a remote peer's liveness).
    pub(super) state_at: Option<Instant>,
    pub(super) torque_at: Option<Instant>,
    pub(super) last_state_seen: bool,
    pub(super) last_tick_seen: bool,
    pub(super) last_torque_seq: Option<u64>,
    pub(super) last_state_seq: Option<u64>,
    /// The highest tick whose state arrived (the dead-peer report's "after tick").
    pub(super) newest_state_seq: Option<u64>,
    pub(super) last_tick_seq: Option<u64>,
    /// `seq` of the newest ControllerStats (constrained law only).
    pub(super) last_stats_seq: Option<u64>,
}
