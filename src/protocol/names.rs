//! Names and queues: a run's service names, the topics and events, and each topic's queue sizes.

use super::*;
use std::fmt::Debug;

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
