//! The log format in one place: for every message the supervisor logs, its topic, ros2msg schema name
//! and text, how it is encoded and how it is read back. The recorder, the readers (armrt plot, armrt diff)
//! and the tests all go through this table; armrt recover copies every channel as it is.

use super::cdr::{
    self, ArmFrames, CdrError, JointError, JointStateMsg, MpcTick, PeerEvent, RobotDescription,
    Setpoint, Steering, TfMessage, TickTiming, TimingSummary,
};
use crate::protocol::{ControllerStats, StateSample, TorqueSample};

/// One channel of an armrt log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    pub topic: &'static str,
    pub schema_name: &'static str,
    /// The ros2msg schema text, dependencies included.
    pub schema: &'static str,
    /// This channel's place in [`CHANNELS`] (the recorder keeps one sequence counter per channel).
    pub index: usize,
}

pub const JOINT_STATE: Channel = Channel {
    topic: "/joint_state",
    schema_name: "sensor_msgs/msg/JointState",
    schema: "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\
================================================================================\nMSG: std_msgs/Header\n\
builtin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\nMSG: builtin_interfaces/Time\n\
int32 sec\nuint32 nanosec\n",
    index: 0,
};

pub const TORQUE: Channel = Channel {
    topic: "/armrt/torque",
    schema_name: "armrt_msgs/msg/TorqueCommand",
    schema: "uint64 seq\nuint64 state_stamp_ns\nuint64 receive_ns\nuint64 stamp_ns\n\
float64[2] tau\nfloat64[2] v\nfloat64[2] theta_d\nuint64 count\nuint64 states_skipped\n",
    index: 1,
};

pub const TICK: Channel = Channel {
    topic: "/armrt/tick",
    schema_name: "armrt_msgs/msg/TickTiming",
    schema: "uint64 seq\nuint64 nominal_ns\nuint64 wake_ns\nuint64 publish_ns\n\
int64 wake_latency_ns\nint64 sense_to_actuate_ns\nuint8 outcome\nfloat64[2] tau_applied\nuint32 flags\n",
    index: 2,
};

pub const SETPOINT: Channel = Channel {
    topic: "/armrt/setpoint",
    schema_name: "armrt_msgs/msg/Setpoint",
    schema: "uint64 from_seq\nfloat64[2] theta_d\n",
    index: 3,
};

pub const ERROR: Channel = Channel {
    topic: "/armrt/error",
    schema_name: "armrt_msgs/msg/JointError",
    schema: "uint64 seq\nfloat64[2] error\n",
    index: 4,
};

/// Only in logs of the constrained law: the recorder adds it with the first solver record.
pub const MPC: Channel = Channel {
    topic: "/armrt/mpc",
    schema_name: "armrt_msgs/msg/MpcTick",
    schema: "uint64 seq\nuint8 solve\nuint32 iterations\nuint64 active_set\nuint64 solved\nuint64 fallbacks\n",
    index: 5,
};

/// The arm's link frames each state, at the tick's log time (only when the plant described its arm).
pub const TF: Channel = Channel {
    topic: "/tf",
    schema_name: "tf2_msgs/msg/TFMessage",
    schema: concat!(
        "geometry_msgs/TransformStamped[] transforms\n",
        "================================================================================\n",
        "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n\
         geometry_msgs/Transform transform\n",
        "================================================================================\n",
        "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n",
        "================================================================================\n",
        "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
        "================================================================================\n",
        "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
        "================================================================================\n",
        "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
        "================================================================================\n",
        "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    ),
    index: 6,
};

/// The arm's URDF (src/math/urdf.rs) at the start of the run and of every file of a split log.
pub const ROBOT_DESCRIPTION: Channel = Channel {
    topic: "/robot_description",
    schema_name: "std_msgs/msg/String",
    schema: "string data\n",
    index: 7,
};

/// Once a second: the timing so far and over the last second.
pub const TIMING: Channel = Channel {
    topic: "/armrt/timing",
    schema_name: "armrt_msgs/msg/TimingSummary",
    schema: "uint64 seq\nfloat64 elapsed_s\nuint64 ticks\nfloat64 ticks_per_s\n\
float64 wake_p50_us\nfloat64 wake_p99_us\nfloat64 wake_max_us\n\
float64 s2a_p50_us\nfloat64 s2a_p99_us\nfloat64 s2a_max_us\n\
float64 last_wake_p50_us\nfloat64 last_wake_p99_us\nfloat64 last_wake_max_us\n\
float64 last_s2a_p50_us\nfloat64 last_s2a_p99_us\nfloat64 last_s2a_max_us\n\
uint64 misses\nuint64 torque_late\nuint64 torque_missing\nuint64 plant_late\nuint64 last_misses\n\
uint64 samples_lost\n",
    index: 8,
};

/// Every change asked for during the run (live or replayed), accepted or refused.
pub const STEERING: Channel = Channel {
    topic: "/armrt/steering",
    schema_name: "armrt_msgs/msg/Steering",
    schema: "uint64 from_seq\nstring kind\nfloat64[2] theta_d\nfloat64[3] gains\nfloat64 zeta\n\
float64 omega0\nbool accepted\nstring reason\nstring source\n",
    index: 9,
};

/// A controller joining a running run or leaving it, and hellos refused during the run.
pub const PEERS: Channel = Channel {
    topic: "/armrt/peers",
    schema_name: "armrt_msgs/msg/PeerEvent",
    schema: "uint64 after_tick\nstring event\nstring role\nuint32 pid\nstring description\nstring reason\n",
    index: 10,
};

/// Every channel, in index order.
pub const CHANNELS: [Channel; 11] = [
    JOINT_STATE,
    TORQUE,
    TICK,
    SETPOINT,
    ERROR,
    MPC,
    TF,
    ROBOT_DESCRIPTION,
    TIMING,
    STEERING,
    PEERS,
];

/// The channels every log has from its start; the others begin with their first message.
pub const ALWAYS: [Channel; 5] = [JOINT_STATE, TORQUE, TICK, SETPOINT, ERROR];

/// The channel of `topic`, if it is one of armrt's.
pub fn channel(topic: &str) -> Option<&'static Channel> {
    CHANNELS.iter().find(|c| c.topic == topic)
}

/// A message as logged: its channel, its encoder and its decoder.
pub trait Logged {
    const CHANNEL: Channel;
    /// What a reader gets back (the joint state comes back as the ROS message).
    type Decoded;
    /// Encodes into `buf` (cleared first; it keeps its capacity, so nothing allocates once it is large
    /// enough).
    fn encode(&self, buf: &mut Vec<u8>);
    fn decode(data: &[u8]) -> Result<Self::Decoded, CdrError>;
}

impl Logged for StateSample {
    const CHANNEL: Channel = JOINT_STATE;
    type Decoded = JointStateMsg;
    fn encode(&self, buf: &mut Vec<u8>) {
        cdr::encode_joint_state(
            buf,
            self.stamp_ns,
            &self.theta,
            &self.omega,
            &self.tau_applied,
        );
    }
    fn decode(data: &[u8]) -> Result<JointStateMsg, CdrError> {
        cdr::decode_joint_state(data)
    }
}

impl Logged for TorqueSample {
    const CHANNEL: Channel = TORQUE;
    type Decoded = TorqueSample;
    fn encode(&self, buf: &mut Vec<u8>) {
        cdr::encode(buf, self);
    }
    fn decode(data: &[u8]) -> Result<TorqueSample, CdrError> {
        cdr::decode(data)
    }
}

impl Logged for TickTiming {
    const CHANNEL: Channel = TICK;
    type Decoded = TickTiming;
    fn encode(&self, buf: &mut Vec<u8>) {
        cdr::encode(buf, self);
    }
    fn decode(data: &[u8]) -> Result<TickTiming, CdrError> {
        cdr::decode(data)
    }
}

impl Logged for Setpoint {
    const CHANNEL: Channel = SETPOINT;
    type Decoded = Setpoint;
    fn encode(&self, buf: &mut Vec<u8>) {
        cdr::encode(buf, self);
    }
    fn decode(data: &[u8]) -> Result<Setpoint, CdrError> {
        cdr::decode(data)
    }
}

impl Logged for JointError {
    const CHANNEL: Channel = ERROR;
    type Decoded = JointError;
    fn encode(&self, buf: &mut Vec<u8>) {
        cdr::encode(buf, self);
    }
    fn decode(data: &[u8]) -> Result<JointError, CdrError> {
        cdr::decode(data)
    }
}

impl Logged for ControllerStats {
    const CHANNEL: Channel = MPC;
    type Decoded = MpcTick;
    fn encode(&self, buf: &mut Vec<u8>) {
        cdr::encode(buf, &MpcTick::of(self));
    }
    fn decode(data: &[u8]) -> Result<MpcTick, CdrError> {
        cdr::decode(data)
    }
}

impl Logged for ArmFrames {
    const CHANNEL: Channel = TF;
    type Decoded = TfMessage;
    fn encode(&self, buf: &mut Vec<u8>) {
        ArmFrames::encode(self, buf);
    }
    fn decode(data: &[u8]) -> Result<TfMessage, CdrError> {
        cdr::check_lengths(data, cdr::TF_FIELDS)?;
        cdr::decode(data)
    }
}

/// The impls whose message is read back as itself; a message with strings names its layout, whose lengths
/// are checked before it is decoded ([`cdr::check_lengths`]).
macro_rules! logged_as_itself {
    ($($message:ty => $channel:expr, $fields:expr);* $(;)?) => {$(
        impl Logged for $message {
            const CHANNEL: Channel = $channel;
            type Decoded = $message;
            fn encode(&self, buf: &mut Vec<u8>) {
                cdr::encode(buf, self);
            }
            fn decode(data: &[u8]) -> Result<$message, CdrError> {
                if let Some(fields) = $fields {
                    cdr::check_lengths(data, fields)?;
                }
                cdr::decode(data)
            }
        }
    )*};
}

logged_as_itself!(
    RobotDescription => ROBOT_DESCRIPTION, Some(cdr::ROBOT_DESCRIPTION_FIELDS);
    TimingSummary => TIMING, None::<&[cdr::Field]>;
    Steering => STEERING, Some(cdr::STEERING_FIELDS);
    PeerEvent => PEERS, Some(cdr::PEER_EVENT_FIELDS);
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::urdf::{frames, ArmGeometry};

    /// Every 4-byte window of a valid message set to u32::MAX, and every cut: an error or a message, never a
    /// 4 GiB allocation (which would abort the test process) or a panic.
    /// `lengths`: where the message's first string or sequence lengths are, which the check must refuse
    /// when corrupt (the cdr crate alone would allocate what they say first).
    fn corrupt_lengths_are_refused<M: Logged>(
        message: &M,
        fields: &[cdr::Field],
        lengths: &[usize],
    ) {
        let mut buf = Vec::new();
        message.encode(&mut buf);
        assert!(
            M::decode(&buf).is_ok(),
            "{}: the valid message decodes",
            M::CHANNEL.topic
        );
        assert!(cdr::check_lengths(&buf, fields).is_ok());
        for &at in lengths {
            let mut corrupt = buf.clone();
            corrupt[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            assert!(
                cdr::check_lengths(&corrupt, fields).is_err(),
                "{} length at {at}",
                M::CHANNEL.topic
            );
        }
        for at in 4..buf.len().saturating_sub(4) {
            let mut corrupt = buf.clone();
            corrupt[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            let _ = M::decode(&corrupt);
        }
        for cut in 0..buf.len() {
            assert!(
                M::decode(&buf[..cut]).is_err(),
                "{} cut at {cut}",
                M::CHANNEL.topic
            );
        }
    }

    #[test]
    fn messages_with_strings_check_their_lengths_before_decoding() {
        // The transform count, the first frame_id.
        corrupt_lengths_are_refused(
            &ArmFrames {
                log_time_ns: 1_500_000_000,
                frames: frames(&ArmGeometry::seed(), &[0.3, -0.2]),
            },
            cdr::TF_FIELDS,
            &[4, 16],
        );
        corrupt_lengths_are_refused(
            &RobotDescription {
                data: crate::math::urdf::urdf(&ArmGeometry::seed()),
            },
            cdr::ROBOT_DESCRIPTION_FIELDS,
            &[4],
        );
        let steering = Steering {
            from_seq: 42,
            kind: "gains".into(),
            theta_d: [f64::NAN; 2],
            gains: [16.0, 5.6, 16.0],
            zeta: 0.8,
            omega0: 4.0,
            accepted: false,
            reason: "a reason".into(),
            source: "foxglove client 1".into(),
        };
        // kind's length, after from_seq.
        corrupt_lengths_are_refused(&steering, cdr::STEERING_FIELDS, &[12]);
    }
}
