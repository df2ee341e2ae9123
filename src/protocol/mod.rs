//! The wire contract between plant, controller and supervisor (docs/protocol.md is its prose form).
//!
//! Payloads are fixed-size `#[repr(C)]` structs with explicit padding and an explicit iceoryx2 type name
//! that carries the protocol version: a peer built against another layout or version is refused by
//! iceoryx2 when it opens the service (`IncompatibleTypes`), it cannot silently misread the bytes.

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;

/// Bumped whenever a payload layout or the tick protocol changes. Each type name carries the version of
/// its own layout (`armrt.Control.v2`): version 2 added gain changes to the control command and the arm's
/// geometry and the peer's capabilities to the peer description.
pub const PROTOCOL_VERSION: u32 = 2;

/// The logger's queue on every per-tick topic, in samples: a realtime logger stalled for up to this many
/// periods (4.096 s at 1 kHz) loses nothing; a longer stall loses samples and counts them. In lockstep the
/// plant waits for the logger instead (see [`LOCKSTEP_LOGGER_LEAD`]), so no stall loses anything.
pub const LOGGER_BUFFER: usize = 4096;

/// Lockstep: the plant publishes state k only when the supervisor has logged tick k − this (it reports
/// its progress on [`TOPIC_LOGGED`]); half the logger's queue, so the queues never overflow.
pub const LOCKSTEP_LOGGER_LEAD: u64 = LOGGER_BUFFER as u64 / 2;

/// A real-time peer's queue on a per-tick topic (the plant's torques, the controller's states): it only
/// ever wants the newest sample, a deeper queue would only hold stale ones.
pub const PEER_BUFFER: usize = 16;

/// A peer's queue of control commands: every setpoint and gain change the controller can hold, plus Start
/// and Stop, so that a burst (all of them sent before Start, or a live client's) loses none.
pub const CONTROL_BUFFER: usize = 2 * MAX_SETPOINTS + 8;

/// Queue sizes one service is created with. iceoryx2 sizes each publisher's shared memory for
/// `max_subscribers × (subscriber_max_buffer + borrowed)` samples, whatever the subscribers ask for, so
/// both are per topic: only the topics the logger records get a deep queue, and only as many
/// subscribers as the protocol has (plus one for a monitor or bridge on the per-tick topics).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicQos {
    pub max_subscribers: usize,
    pub subscriber_max_buffer: usize,
}

/// The queue sizes of `topic` (docs/protocol.md, "Services").
pub fn topic_qos(topic: &str) -> TopicQos {
    let (max_subscribers, subscriber_max_buffer) = match topic {
        // The controller, the supervisor and one monitor.
        TOPIC_STATE => (3, LOGGER_BUFFER),
        // The plant, the supervisor and one monitor.
        TOPIC_TORQUE => (3, LOGGER_BUFFER),
        TOPIC_TICK | TOPIC_CONTROLLER_STATS => (2, LOGGER_BUFFER),
        // The plant, the controller and one monitor.
        TOPIC_CONTROL => (3, CONTROL_BUFFER),
        // Only the newest count matters.
        TOPIC_LOGGED => (2, 1),
        // Hello and PeerInfo, repeated until Start: the supervisor keeps up with a few per peer.
        _ => (2, 64),
    };
    TopicQos {
        max_subscribers,
        subscriber_max_buffer,
    }
}

/// The run name is part of every service name; kept to a safe set so it can never act as a path.
pub const RUN_NAME_MAX: usize = 64;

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

pub const ROLE_PLANT: u32 = 1;
pub const ROLE_CONTROLLER: u32 = 2;
pub const MODE_REALTIME: u32 = 0;
pub const MODE_LOCKSTEP: u32 = 1;

/// Invalid `--run` name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("run name {0:?} is invalid: use 1 to {RUN_NAME_MAX} characters from A-Z a-z 0-9 _ - (no path separators)")]
pub struct RunNameError(pub String);

/// Checks a run name: it becomes part of iceoryx2 service names and of file names.
pub fn validate_run_name(run: &str) -> Result<&str, RunNameError> {
    let ok = !run.is_empty()
        && run.len() <= RUN_NAME_MAX
        && run
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(run)
    } else {
        Err(RunNameError(run.to_owned()))
    }
}

/// Service names of one run.
pub fn service_name(run: &str, topic: &str) -> String {
    format!("armrt/{run}/{topic}")
}

pub const TOPIC_STATE: &str = "state";
pub const TOPIC_TORQUE: &str = "torque";
pub const TOPIC_TICK: &str = "tick";
pub const TOPIC_CONTROL: &str = "control";
pub const TOPIC_HELLO: &str = "hello";
pub const TOPIC_INFO: &str = "info";
pub const TOPIC_CONTROLLER_STATS: &str = "controller-stats";
pub const TOPIC_LOGGED: &str = "logged";
pub const EVENT_STATE: &str = "state-ready";
pub const EVENT_TORQUE: &str = "torque-ready";

pub type Error = Box<dyn std::error::Error + Send + Sync>;

/// The run's service name for `topic`, as text (for messages) and as iceoryx2's type.
fn iceoryx2_service_name(run: &str, topic: &str) -> Result<(String, ServiceName), Error> {
    let name = service_name(run, topic);
    let parsed = name
        .as_str()
        .try_into()
        .map_err(|e| format!("service name {name:?}: {e:?}"))?;
    Ok((name, parsed))
}

/// Publishers per publish-subscribe service: the topic's own (plant, controller or supervisor) and one
/// more (a link or a monitor).
pub const MAX_PUBLISHERS: usize = 2;

/// Opens (or creates) one run's publish-subscribe service with the QoS every armrt process uses.
///
/// Every peer must ask for the same settings or lower: iceoryx2 treats them as minimum requirements.
pub fn open_topic<S: iceoryx2::service::Service, T: Debug + ZeroCopySend + 'static>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Result<PubSubFactory<S, T, ()>, Error> {
    let (name, service_name) = iceoryx2_service_name(run, topic)?;
    let qos = topic_qos(topic);
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(qos.subscriber_max_buffer)
        .subscriber_max_borrowed_samples(4)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(8)
        .open_or_create()
        .map_err(|e| {
            use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError;
            use iceoryx2::service::builder::publish_subscribe::{
                PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
            };
            match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes,
                ) => {
                    let mismatch: Error =
                        Box::new(TypeMismatch(type_mismatch::<T>(&name, &service_name)));
                    return mismatch;
                }
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::Interrupt,
                )
                | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                    PublishSubscribeCreateError::Interrupt,
                ) => return Box::new(Interrupted),
                _ => {}
            }
            format!(
                "cannot open service {name:?} for {}: {e:?}",
                core::any::type_name::<T>()
            )
            .into()
        })
}

/// SIGINT or SIGTERM came while the service was being opened: the process was told to stop before its
/// run started, which is no error of its own.
#[derive(Debug, Clone, Copy, thiserror::Error)]
#[error(
    "stopped by SIGINT or SIGTERM while opening its shared-memory services, before the run started"
)]
pub struct Interrupted;

/// A service exists with another payload type: a peer of another protocol version or layout.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{0}")]
pub struct TypeMismatch(pub String);

/// Explains an `IncompatibleTypes` refusal: which payload or header differs from what this process
/// expects, read from the existing service's static configuration.
fn type_mismatch<T: ZeroCopySend>(name: &str, service_name: &ServiceName) -> String {
    use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
    let expected_payload = TypeDetail::new::<T>(TypeVariant::FixedSize);
    let expected_header = TypeDetail::new::<()>(TypeVariant::FixedSize);
    let describe = |d: &TypeDetail| {
        format!(
            "{:?} ({} bytes, alignment {}{})",
            d.type_name().to_string(),
            d.size(),
            d.alignment(),
            if d.variant() == TypeVariant::Dynamic {
                ", dynamic slice"
            } else {
                ""
            }
        )
    };
    let found = <ipc::Service as iceoryx2::service::Service>::details(
        service_name,
        Config::global_config(),
        iceoryx2::service::messaging_pattern::MessagingPattern::PublishSubscribe,
    );
    let mut diffs = Vec::new();
    if let Ok(Some(details)) = found {
        let existing = details
            .static_details
            .publish_subscribe()
            .message_type_details();
        for (what, theirs, ours) in [
            ("payload", &existing.payload, &expected_payload),
            ("user header", &existing.user_header, &expected_header),
        ] {
            if theirs != ours {
                let mut how = Vec::new();
                if theirs.type_name() != ours.type_name() {
                    how.push("type name");
                }
                if theirs.size() != ours.size() {
                    how.push("size");
                }
                if theirs.alignment() != ours.alignment() {
                    how.push("alignment");
                }
                if theirs.variant() != ours.variant() {
                    how.push("fixed-size/slice");
                }
                diffs.push(format!(
                    "its {what} is {}, this process expects {} (differs in {})",
                    describe(theirs),
                    describe(ours),
                    how.join(", ")
                ));
            }
        }
    }
    if diffs.is_empty() {
        diffs.push(format!(
            "this process expects the payload {}",
            describe(&expected_payload)
        ));
    }
    format!(
        "service {name:?} exists with another message type: {}. A peer built against another armrt protocol \
         version or payload layout created it; see docs/protocol.md for the types of protocol version {PROTOCOL_VERSION}",
        diffs.join("; ")
    )
}

pub fn publisher<S: iceoryx2::service::Service, T: Debug + ZeroCopySend + 'static>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Result<Publisher<S, T, ()>, Error> {
    let service = open_topic::<_, T>(node, run, topic)?;
    service
        .publisher_builder()
        .max_loaned_samples(2)
        .create()
        .map_err(|e| -> Error {
            use iceoryx2::port::publisher::PublisherCreateError;
            if matches!(e, PublisherCreateError::ExceedsMaxSupportedPublishers) {
                // iceoryx2's limit is the protocol's: on hello, the run's plant and controller.
                return Box::new(RoleTaken(format!(
                    "cannot create a publisher on {}: it has the {MAX_PUBLISHERS} publishers a run allows \
                     already (is another plant or controller in run {run}?)",
                    service_name(run, topic)
                )));
            }
            format!("cannot create publisher on {topic}: {e:?}").into()
        })
}

pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    run: &str,
    topic: &str,
    buffer: usize,
) -> Result<Subscriber<ipc::Service, T, ()>, Error> {
    let service = open_topic::<_, T>(node, run, topic)?;
    service
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| format!("cannot create subscriber on {topic}: {e:?}").into())
}

fn open_event<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, Error> {
    let (name, service_name) = iceoryx2_service_name(run, topic)?;
    node.service_builder(&service_name)
        .event()
        .max_notifiers(4)
        .max_listeners(4)
        .max_nodes(8)
        .open_or_create()
        .map_err(|e| format!("cannot open event service {name:?}: {e:?}").into())
}

pub fn notifier<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Result<Notifier<S>, Error> {
    open_event(node, run, topic)?
        .notifier_builder()
        .create()
        .map_err(|e| format!("cannot create notifier on {topic}: {e:?}").into())
}

pub fn listener(
    node: &Node<ipc::Service>,
    run: &str,
    topic: &str,
) -> Result<Listener<ipc::Service>, Error> {
    open_event(node, run, topic)?
        .listener_builder()
        .create()
        .map_err(|e| format!("cannot create listener on {topic}: {e:?}").into())
}

/// A node for one armrt process. Signal handling stays with the process (signal-hook), and iceoryx2 only
/// logs errors, so its start-up warning about a missing config file does not look like a fault.
pub fn node(role: &str, run: &str) -> Result<Node<ipc::Service>, Error> {
    node_of::<ipc::Service>(role, run)
}

/// [`node`] for another iceoryx2 service variant (the link's thread-safe ports: the same shared memory).
pub fn node_of<S: iceoryx2::service::Service>(role: &str, run: &str) -> Result<Node<S>, Error> {
    check_shared_memory_space(SHM_DIR, MIN_SHM_FREE_BYTES)?;
    set_log_level(LogLevel::Error);
    let name = format!("armrt-{role}-{run}");
    let node_name: NodeName = name
        .as_str()
        .try_into()
        .map_err(|e| format!("node name {name:?}: {e:?}"))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| {
            let why = unusable_iceoryx2_folder().unwrap_or_default();
            format!("cannot create iceoryx2 node {name:?}: {e:?}{why}").into()
        })
}

/// iceoryx2's folder in /tmp is made by the first user to run (mode 0750): after a run as root, another user
/// cannot create a node, and iceoryx2 says only `InternalError`. What to do, when that is the cause.
fn unusable_iceoryx2_folder() -> Option<String> {
    use std::os::unix::fs::MetadataExt as _;
    const FOLDER: &str = "/tmp/iceoryx2";
    let meta = std::fs::metadata(FOLDER).ok()?;
    let path = std::ffi::CString::new(FOLDER).ok()?;
    // SAFETY: access(2) reads a NUL-terminated path and nothing else.
    if unsafe { libc::access(path.as_ptr(), libc::W_OK | libc::X_OK) } == 0 {
        return None;
    }
    Some(format!(
        ": iceoryx2's folder {FOLDER} (owner uid {}, mode {:o}) is not writable by this user, so an earlier run \
         as another user made it; run as that user, or remove the folder while no run is going on \
         (sudo rm -rf {FOLDER})",
        meta.uid(),
        meta.mode() & 0o7777
    ))
}

/// The roles a run has exactly one process of: a second plant or controller would publish a second
/// stream of states or torques into the run, a second supervisor would start and stop it.
pub const EXCLUSIVE_ROLES: [&str; 3] = ["plant", "controller", "supervisor"];

/// Another live process has this role in the run already: the process that found it must not join.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{0}")]
pub struct RoleTaken(pub String);

/// Fails with [`RoleTaken`] if another live process has `node`'s name, `armrt-<role>-<run>`, in iceoryx2's
/// node list (a run has one plant, one controller and one supervisor). A dead one (SIGKILL) does not count:
/// a restarted process takes its place. A node list that cannot be read refuses nothing.
pub fn claim_role<S: iceoryx2::service::Service>(
    node: &Node<S>,
    role: &str,
    run: &str,
) -> Result<(), Error> {
    match live_holder::<S>(&node.name().to_string(), Some(node.id().value())) {
        None => Ok(()),
        Some(pid) => Err(Box::new(RoleTaken(format!(
            "another {role} is already in run {run} ({}): a run has one {role}; end that process first, or \
             give this one another --run",
            pid.map_or("pid unknown".to_owned(), |pid| format!("pid {pid}"))
        )))),
    }
}

/// The live process that holds `role` in `run`, if any (Some(its pid, when iceoryx2 knows it)): the
/// launcher's `--join` waits for a leaving controller with it.
pub fn role_holder(role: &str, run: &str) -> Option<Option<i32>> {
    set_log_level(LogLevel::Error);
    live_holder::<ipc::Service>(&format!("armrt-{role}-{run}"), None)
}

/// A live node named `name` other than `except`. A node list that cannot be read finds none.
fn live_holder<S: iceoryx2::service::Service>(
    name: &str,
    except: Option<u128>,
) -> Option<Option<i32>> {
    let mut holder: Option<Option<i32>> = None;
    let _ = Node::<S>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = &state {
            let same_name = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == name);
            if same_name && Some(view.id().value()) != except {
                holder = Some(view.id().pid::<S>().ok().map(|pid| pid.value()));
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    holder
}

/// Where iceoryx2 0.10 keeps its shared memory on Linux.
const SHM_DIR: &str = "/dev/shm";

/// Free space a process needs on /dev/shm: a whole 1 kHz run touched 7.3 MB of it here (`du -sk /dev/shm`
/// during a run), one process alone less than 4 MB.
pub const MIN_SHM_FREE_BYTES: u64 = 8 << 20;

/// iceoryx2 sizes its segments with ftruncate, which succeeds on a full tmpfs; the first write to a page
/// that has no room then kills the process with SIGBUS, without a word. Refuse to start instead.
pub fn check_shared_memory_space(dir: &str, needed: u64) -> Result<(), Error> {
    let path = std::ffi::CString::new(dir).map_err(|e| format!("{dir}: {e}"))?;
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a valid C string and a statvfs struct to fill.
    if unsafe { libc::statvfs(path.as_ptr(), &mut stat) } != 0 {
        // Not there (another platform layout): nothing to check; iceoryx2 reports what it cannot create.
        return Ok(());
    }
    // u64 on 64-bit Linux, narrower on some other targets.
    #[allow(clippy::useless_conversion)]
    let free = u64::from(stat.f_bavail).saturating_mul(u64::from(stat.f_frsize));
    if free < needed {
        return Err(format!(
            "{dir} has {} kB free, and an armrt process needs about {} kB of shared memory: free some \
             (stale iox2_* files of dead runs?) or enlarge it",
            free / 1024,
            needed / 1024
        )
        .into());
    }
    Ok(())
}

/// Establishes every pending connection now, before the tick loop, so that connection set-up (which
/// allocates and maps memory) is not paid inside the first ticks.
pub fn connect_now(
    ports: &[&dyn iceoryx2::port::update_connections::UpdateConnections],
) -> Result<(), Error> {
    for port in ports {
        port.update_connections()
            .map_err(|e| format!("cannot connect to the peers' ports: {e:?}"))?;
    }
    Ok(())
}

/// Publishes one sample by copy (the payloads are small and `Copy`); no allocation.
#[inline]
pub fn send<T: Debug + ZeroCopySend + Copy + 'static>(
    publisher: &Publisher<ipc::Service, T, ()>,
    value: T,
) -> Result<(), iceoryx2::port::SendError> {
    publisher.send_copy(value).map(|_| ())
}

/// Waits (bounded) for an event and drains it. A signal interrupting the wait is a normal wake-up:
/// the caller's loop then sees its stop flag.
#[inline]
pub fn wait_event(
    listener: &Listener<ipc::Service>,
    timeout: core::time::Duration,
) -> Result<(), iceoryx2::port::listener::ListenerWaitError> {
    use iceoryx2::port::listener::ListenerWaitError;
    match listener.timed_wait(|_| {}, timeout) {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(e),
    }
}
