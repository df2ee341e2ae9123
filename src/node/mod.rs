//! The node runtime: everything a real-time armrt process does besides its physics or its law, written
//! once. A plant is a [`plant::PlantStep`], a controller a [`controller::ControllerStep`]; the runtime
//! owns the stop flag, real-time set-up, the handshake, the waits, the allocation window, the clock
//! master's deadline/fallback/watchdog logic and the controller's newest-state rule, over a
//! [`transport::Transport`]: iceoryx2 between processes, [`memory`] inside one.

pub mod alloc_count;
pub mod clock;
pub mod controller;
pub mod handshake;
pub mod kinds;
pub mod memory;
pub mod misses;
pub mod plant;
pub mod rt;
pub mod transport;

use crate::protocol::ControlCommand;
use crate::protocol::ControlKind;
use std::sync::atomic::{AtomicBool, Ordering};
use transport::Inbox;

pub use kinds::Wait;

/// How a node's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// All ticks done; the supervisor's Stop is still to come.
    Completed,
    /// SIGINT/SIGTERM between ticks.
    Signal,
    /// The supervisor's Stop arrived during the run.
    StopCommand,
}

/// A signal or the supervisor's Stop ends the run between ticks; other commands go to `on_command`.
fn stop_requested(
    control: &impl Inbox<ControlCommand>,
    stop: &AtomicBool,
    mut on_command: impl FnMut(&ControlCommand),
) -> Option<Ended> {
    if stop.load(Ordering::Relaxed) {
        return Some(Ended::Signal);
    }
    while let Ok(Some(command)) = control.receive() {
        if command.command_kind() == Some(ControlKind::Stop) {
            return Some(Ended::StopCommand);
        }
        on_command(&command);
    }
    None
}

/// What the allocation window saw, printed at exit with `--report-allocations` (expected: 0 heap).
fn report_allocations(
    process: &str,
    loop_name: &str,
    counts: alloc_count::WindowCounts,
    sent: u64,
) {
    eprintln!(
        "{process}: {} heap allocations in the {loop_name} ({} pool blocks, {sent} samples published)",
        counts.heap, counts.pool
    );
}
