//! The payloads: fixed-size `#[repr(C)]` samples and commands, and the wire integers they carry.

use iceoryx2::prelude::*;
use std::fmt::Debug;

/// Reference changes a controller must be able to queue (sent before Start or during the run).
pub const MAX_SETPOINTS: usize = 64;

/// Marks the last state of a run (`StateSample::flags`, `TickReport::flags`).
pub const FLAG_LAST: u32 = 1;
/// The plant is in safe mode: it ignores torques and brakes the arm to rest, gravity compensated.
pub const FLAG_SAFE_MODE: u32 = 2;
/// Tick reports only: the plant waited for the torque and judged its deadline by when it arrived, on the
/// plant's clock (`--torque-clock arrival`, for a controller on another host): `torque_receive_ns` is
/// that arrival, and `torque_receive_ns − prev_state_stamp_ns` is sense-to-actuate on one clock.
pub const FLAG_TORQUE_ARRIVAL: u32 = 4;

/// Joint state x_k published by the plant at tick k.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armrt.StateSample.v1")]
#[repr(C)]
pub struct StateSample {
    /// Tick number k.
    pub seq: u64,
    /// CLOCK_MONOTONIC when the sample was published, ns.
    pub stamp_ns: u64,
    /// Nominal tick time t_k on CLOCK_MONOTONIC, ns; 0 in lockstep mode.
    pub nominal_ns: u64,
    /// Simulated time k·T, s.
    pub sim_time: f64,
    pub theta: [f64; 2],
    pub omega: [f64; 2],
    /// Torque that was held over the step that ended in this state (N·m).
    pub tau_applied: [f64; 2],
    pub flags: u32,
    pub reserved: u32,
}

/// The controller's answer to one state.
/// Also the log's `armrt_msgs/msg/TorqueCommand`, field for field (serde, src/log/cdr.rs).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("armrt.TorqueSample.v1")]
#[repr(C)]
pub struct TorqueSample {
    /// Echo of the answered state's `seq`.
    pub seq: u64,
    /// Echo of the answered state's `stamp_ns`.
    pub state_stamp_ns: u64,
    /// CLOCK_MONOTONIC when the controller took the state, ns.
    pub receive_ns: u64,
    /// CLOCK_MONOTONIC when this torque was published, ns.
    pub stamp_ns: u64,
    pub tau: [f64; 2],
    /// Synthetic input v (the MPC output before feedback linearization).
    pub v: [f64; 2],
    /// Reference the controller used.
    pub theta_d: [f64; 2],
    /// Torques this controller published before this one (0, 1, 2, …): gaps are samples a reader lost.
    pub count: u64,
    /// States the controller skipped so far because a newer one was already queued (realtime catch-up).
    pub states_skipped: u64,
}

/// What the plant did with the torque that should have answered state k−1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum TorqueOutcome {
    /// Tick 0: no torque is due yet.
    Initial = 0,
    OnTime = 1,
    /// Arrived, but published after the deadline: the fallback was applied.
    Late = 2,
    /// Not there at all: the fallback was applied.
    Missing = 3,
    /// Late or missing, but the plant itself published state k−1 more than D/2 after t_{k−1}: the
    /// controller had less than half its budget, so the miss is the plant's (the OS woke it late).
    PlantLate = 4,
}

impl TorqueOutcome {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Initial),
            1 => Some(Self::OnTime),
            2 => Some(Self::Late),
            3 => Some(Self::Missing),
            4 => Some(Self::PlantLate),
            _ => None,
        }
    }

    pub fn is_miss(self) -> bool {
        matches!(self, Self::Late | Self::Missing | Self::PlantLate)
    }
}

/// The plant's timing report for tick k, published right after state k.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armrt.TickReport.v2")]
#[repr(C)]
pub struct TickReport {
    pub seq: u64,
    /// Nominal t_k, ns (0 in lockstep).
    pub nominal_ns: u64,
    /// When the plant woke for tick k, ns.
    pub wake_ns: u64,
    /// When state k was published, ns.
    pub publish_ns: u64,
    /// Stamp of the torque that answered state k−1 (0 if missing).
    pub torque_stamp_ns: u64,
    /// Stamp of state k−1 (0 at tick 0).
    pub prev_state_stamp_ns: u64,
    /// Torque held over the step k−1 → k.
    pub tau_applied: [f64; 2],
    /// A [`TorqueOutcome`] as u32.
    pub outcome: u32,
    pub flags: u32,
    /// The plant's clock when it took that torque from its queue (0 if missing or not said): its arrival
    /// with [`FLAG_TORQUE_ARRIVAL`], otherwise the wake-up of tick k. Version 2 added it.
    pub torque_receive_ns: u64,
}

/// Supervisor → peers.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armrt.Control.v2")]
#[repr(C)]
pub struct ControlCommand {
    /// One of the `CONTROL_*` constants.
    pub kind: u32,
    /// Start with `start_at_ns` 0: tick 0 is this many µs after the plant takes Start, on its own clock
    /// (a plant on another host, whose CLOCK_MONOTONIC is not the supervisor's).
    pub start_delay_us: u32,
    /// Start: number of ticks to run (states 0 … ticks−1).
    pub ticks: u64,
    /// Setpoint: new reference, applied from state `apply_at_seq` on.
    pub theta_d: [f64; 2],
    pub apply_at_seq: u64,
    /// Start: CLOCK_MONOTONIC time of tick 0 (ns), far enough ahead that every peer is in its loop; 0:
    /// `start_delay_us` after Start arrives.
    pub start_at_ns: u64,
    /// Gains: the new (k1, k2, k3) of v = k3 θd − k1 θ − k2 θ̇, applied from state `apply_at_seq` on.
    pub gains: [f64; 3],
}

/// Supervisor → plant, lockstep only: how far the log has got, for the plant's flow control.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armrt.LoggerProgress.v1")]
#[repr(C)]
pub struct LoggerProgress {
    /// Ticks 0 … n−1 have their state, tick report and torque in the log.
    pub ticks_logged: u64,
}

pub const CONTROL_START: u32 = 1;
pub const CONTROL_STOP: u32 = 2;
pub const CONTROL_SETPOINT: u32 = 3;
/// New gains from `apply_at_seq` on; only a controller that says [`CAN_RETUNE`] gets one.
pub const CONTROL_GAINS: u32 = 4;
/// To the plant, after a controller took the place of one that left: publish the newest state again, so
/// that a lockstep plant waiting for its torque has it answered by the new controller (which was not
/// subscribed when it first went out). A realtime plant ignores it: its next tick is a new state anyway.
pub const CONTROL_RESUME: u32 = 5;

/// [`ControlCommand::kind`] as a type; an unknown kind (a newer supervisor) is None and ignored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlKind {
    Start,
    Stop,
    Setpoint,
    Gains,
    Resume,
}

impl ControlKind {
    pub const fn from_u32(kind: u32) -> Option<Self> {
        match kind {
            CONTROL_START => Some(Self::Start),
            CONTROL_STOP => Some(Self::Stop),
            CONTROL_SETPOINT => Some(Self::Setpoint),
            CONTROL_GAINS => Some(Self::Gains),
            CONTROL_RESUME => Some(Self::Resume),
            _ => None,
        }
    }
}

impl ControlCommand {
    /// What this command is (None: a kind this build does not know).
    pub const fn command_kind(&self) -> Option<ControlKind> {
        ControlKind::from_u32(self.kind)
    }
}

/// Peer → supervisor, repeated until the run starts: "I am here, with these ports open".
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armrt.Hello.v1")]
#[repr(C)]
pub struct Hello {
    /// [`ROLE_PLANT`] or [`ROLE_CONTROLLER`].
    pub role: u32,
    pub protocol_version: u32,
    pub pid: u32,
    /// [`MODE_REALTIME`] or [`MODE_LOCKSTEP`] (plant only).
    pub mode: u32,
    /// Tick period, ns (plant only).
    pub period_ns: u64,
    /// Torque deadline D after each state, ns (plant only).
    pub deadline_ns: u64,
}

/// Controller to supervisor, with the constrained law only: what the solver did on one tick and its totals
/// so far, sent with the first torque and then with each torque the solver worked on, so the report counts
/// fallbacks and the log says which ticks fell back (optional; the one-step law sends none). Ticks without
/// active limits are the torques published minus active_set, solved and fallbacks.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armrt.ControllerStats.v1")]
#[repr(C)]
pub struct ControllerStats {
    /// Ticks solved by the QP solver with active limits.
    pub solved: u64,
    /// Ticks whose solve ran out of budget (clamped one-step law instead).
    pub fallbacks: u64,
    pub horizon: u32,
    pub max_iterations: u32,
    /// The state this tick's torque answered.
    pub seq: u64,
    /// What the law did on this tick: one of the `SOLVE_*` values.
    pub solve: u32,
    /// Iterations on this tick: Clarabel's, or the active-set method's (0 otherwise).
    pub iterations: u32,
    /// Ticks the warm-started active-set method solved (before Clarabel is asked).
    pub active_set: u64,
}

/// [`ControllerStats::solve`]: the unconstrained optimum was inside the limits (no solver call).
pub const SOLVE_UNCONSTRAINED: u32 = 0;
/// [`ControllerStats::solve`]: Clarabel solved the QP with active limits.
pub const SOLVE_CLARABEL: u32 = 1;
/// [`ControllerStats::solve`]: out of budget or failed: the clamped one-step law was applied.
pub const SOLVE_FALLBACK: u32 = 2;
/// [`ControllerStats::solve`]: the warm-started active-set method solved the QP with active limits.
pub const SOLVE_ACTIVE_SET: u32 = 3;

/// Bytes of text in a [`PeerInfo`].
pub const PEER_INFO_TEXT: usize = 248;

/// Peer to supervisor, sent with every hello: what this peer is and which options it runs with, as
/// one line of UTF-8 (NUL-padded), so the report and the log can say which plant and controller ran.
/// Optional: a peer that never sends one is reported as "not described".
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("armrt.PeerInfo.v2")]
#[repr(C)]
pub struct PeerInfo {
    /// `ROLE_PLANT` or `ROLE_CONTROLLER`.
    pub role: u32,
    /// Bytes of `text` in use.
    pub len: u32,
    /// What the peer takes besides the protocol's minimum: [`CAN_RETUNE`].
    pub capabilities: u32,
    pub reserved: u32,
    /// Plant only: the arm it simulates or drives, (l1, l2, m1, m2) in m and kg, for the 3D view's URDF;
    /// all zero when it does not say.
    pub arm: [f64; 4],
    pub text: [u8; PEER_INFO_TEXT],
}

/// [`PeerInfo::capabilities`]: the controller applies [`CONTROL_GAINS`] without leaving its budget.
pub const CAN_RETUNE: u32 = 1;

impl PeerInfo {
    /// Cuts the description at a character boundary if it is longer than the payload holds.
    pub fn new(role: u32, description: &str) -> Self {
        let mut end = description.len().min(PEER_INFO_TEXT);
        while !description.is_char_boundary(end) {
            end -= 1;
        }
        let mut text = [0u8; PEER_INFO_TEXT];
        text[..end].copy_from_slice(&description.as_bytes()[..end]);
        Self {
            role,
            len: end as u32,
            capabilities: 0,
            reserved: 0,
            arm: [0.0; 4],
            text,
        }
    }

    pub fn with_capabilities(mut self, capabilities: u32) -> Self {
        self.capabilities = capabilities;
        self
    }

    /// (l1, l2, m1, m2) of the plant's arm.
    pub fn with_arm(mut self, arm: [f64; 4]) -> Self {
        self.arm = arm;
        self
    }

    /// The arm's (l1, l2, m1, m2), if the peer gave one that can be drawn (every value finite, > 0).
    pub fn arm(&self) -> Option<[f64; 4]> {
        self.arm
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
            .then_some(self.arm)
    }

    /// The description; invalid UTF-8 from a foreign peer is replaced, never trusted.
    pub fn description(&self) -> String {
        let len = (self.len as usize).min(PEER_INFO_TEXT);
        String::from_utf8_lossy(&self.text[..len]).into_owned()
    }
}

pub const MODE_REALTIME: u32 = 0;
pub const MODE_LOCKSTEP: u32 = 1;
