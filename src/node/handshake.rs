//! The start-up handshake every peer (plant, controller) runs before its loop.
//!
//! iceoryx2 connects ports lazily and a service with no history drops samples sent before a subscriber
//! exists, so a peer first opens all its ports, then says hello until the supervisor, having heard both
//! peers, sends Start. Whatever the start order, no sample of the run is lost.

use super::transport::{Inbox, Outbox};
use crate::cli::Failure;
use crate::protocol::ControlKind;
use crate::protocol::{ControlCommand, Hello, PeerInfo};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How often a waiting peer repeats its hello.
const HELLO_REPEAT: Duration = Duration::from_millis(20);

/// How often a waiting peer looks for Start (well inside the start lead time).
const HELLO_INTERVAL: Duration = Duration::from_millis(2);

/// How the wait for Start ended.
pub enum StartOutcome {
    Start {
        ticks: u64,
        start_at_ns: u64,
    },
    /// Stop command or signal before the run started.
    Stopped,
}

/// Installs the SIGINT/SIGTERM handler: it only sets a flag that the loops poll. The flag is set in the
/// signal handler itself (signal-hook), not by a helper thread: a real-time process keeps one thread, and
/// no 2 MB thread stack is locked under `--mlock`.
pub fn install_stop_flag() -> Result<Arc<AtomicBool>, Failure> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag)).map_err(|e| {
            Failure::transport(format!("cannot install the SIGINT/SIGTERM handler: {e}"))
        })?;
    }
    Ok(flag)
}

/// What a peer says while it waits: its description first, then its hello (so the description is
/// there when the supervisor has heard the hello).
pub struct Greeting<'a, I, H> {
    pub info_pub: &'a I,
    pub info: PeerInfo,
    pub hello_pub: &'a H,
    pub hello: Hello,
}

impl<I: Outbox<PeerInfo>, H: Outbox<Hello>> Greeting<'_, I, H> {
    fn send(&self) -> Result<(), Failure> {
        self.info_pub
            .send(self.info)
            .map_err(|e| Failure::transport(format!("cannot send the peer description: {e}")))?;
        self.hello_pub
            .send(self.hello)
            .map_err(|e| Failure::transport(format!("cannot send hello: {e}")))
    }
}

/// How far ahead a Start may schedule tick 0: armrt's supervisor uses a few hundred ms.
const MAX_START_LEAD_NS: u64 = 10_000_000_000;

/// A Start from whatever process sent it: at least one tick, tick 0 not more than 10 s ahead (a plant would
/// otherwise sleep until then, deaf to signals), and the last tick's time representable.
pub fn check_start(ticks: u64, start_at_ns: u64, now_ns: u64) -> Result<(), Failure> {
    if ticks == 0 {
        return Err(Failure::peer("the supervisor's Start asks for 0 ticks"));
    }
    if start_at_ns > now_ns.saturating_add(MAX_START_LEAD_NS) {
        return Err(Failure::peer(format!(
            "the supervisor's Start schedules tick 0 {:.1} s ahead (at most {} s)",
            (start_at_ns - now_ns) as f64 / 1e9,
            MAX_START_LEAD_NS / 1_000_000_000
        )));
    }
    Ok(())
}

/// Says hello until Start (or Stop, or a signal, or the timeout). Other commands that arrive first
/// (setpoints sent before Start) go to `on_command`.
pub fn await_start(
    greeting: &Greeting<'_, impl Outbox<PeerInfo>, impl Outbox<Hello>>,
    control_sub: &impl Inbox<ControlCommand>,
    stop: &AtomicBool,
    timeout: Duration,
    mut on_command: impl FnMut(&ControlCommand),
) -> Result<StartOutcome, Failure> {
    let began = Instant::now();
    let mut last_hello: Option<Instant> = None;
    loop {
        if stop.load(Ordering::SeqCst) {
            return Ok(StartOutcome::Stopped);
        }
        if last_hello.is_none_or(|t| t.elapsed() >= HELLO_REPEAT) {
            greeting.send()?;
            last_hello = Some(Instant::now());
        }
        while let Some(sample) = control_sub
            .receive()
            .map_err(|e| Failure::transport(format!("cannot receive control commands: {e}")))?
        {
            match sample.command_kind() {
                Some(ControlKind::Start) => {
                    let (ticks, mut start_at_ns) = (sample.ticks, sample.start_at_ns);
                    let now = crate::node::clock::monotonic_ns();
                    if start_at_ns == 0 {
                        // A supervisor on another host: its clock means nothing here.
                        start_at_ns = now + u64::from(sample.start_delay_us) * 1000;
                    }
                    check_start(ticks, start_at_ns, now)?;
                    return Ok(StartOutcome::Start { ticks, start_at_ns });
                }
                Some(ControlKind::Stop) => return Ok(StartOutcome::Stopped),
                _ => on_command(&sample),
            }
        }
        if began.elapsed() > timeout {
            return Err(Failure::peer(format!(
                "no supervisor started the run within {:.1} s (is armrt-supervisor running with the same --run?)",
                timeout.as_secs_f64()
            )));
        }
        std::thread::sleep(HELLO_INTERVAL);
    }
}

/// Waits (bounded) for the supervisor's Stop after the run, so that samples already in flight stay
/// readable until the logger has them. Signals do not cut this short: the wait is the clean part of
/// shutting down, and it is bounded.
pub fn await_stop(control_sub: &impl Inbox<ControlCommand>, timeout: Duration) {
    let began = Instant::now();
    while began.elapsed() < timeout {
        while let Ok(Some(sample)) = control_sub.receive() {
            if sample.command_kind() == Some(ControlKind::Stop) {
                return;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// How long a peer lingers for Stop: long after a completed run, short after a signal.
pub fn linger(stop: &AtomicBool) -> Duration {
    if stop.load(Ordering::SeqCst) {
        Duration::from_millis(1000)
    } else {
        Duration::from_secs(5)
    }
}
