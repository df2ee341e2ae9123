//! The log's message encoding: ROS 2 messages in little-endian CDR with ros2msg schemas, so Foxglove,
//! the Python `mcap-ros2-support` reader and ROS 2 tools decode the MCAP file without armrt. The bytes come
//! from the `cdr` crate (serde): each message is a struct whose fields are the schema's, in its order (a
//! sequence is a slice or Vec, a fixed array a Rust array). Which message goes on which channel with which
//! schema is [`super::format`].
//!
//! Why the crate and not a hand-written encoder (there was one): `cargo run --release --example cdr_crate`
//! shows the same bytes for the joint state and the torque command (the other channels are checked by the
//! Python ROS 2 reader in tests/log_readers.rs), no allocation per message into a reused buffer, and a
//! cost per message of a few tens of nanoseconds either way (docs/log.md, "What a run writes").

use crate::protocol::{TickReport, TorqueOutcome};
use serde::{Deserialize, Serialize};

/// A log message that is not what its schema says (truncated, another encapsulation, bad UTF-8).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct CdrError(String);

/// Encodes `message` into `buf` (cleared first; its capacity is kept, so nothing allocates once it is
/// large enough), with the little-endian CDR encapsulation header.
pub fn encode<T: Serialize>(buf: &mut Vec<u8>, message: &T) {
    buf.clear();
    // Writing into a Vec cannot fail, and `Infinite` sets no size limit: there is no error to report.
    let _ = cdr::serialize_into::<_, _, _, cdr::CdrLe>(&mut *buf, message, cdr::Infinite);
}

/// CDR encapsulation header: CDR, little endian, no options (what armrt writes, and all it reads).
const ENCAPSULATION_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Decodes one message, little-endian CDR only (what armrt writes).
pub fn decode<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T, CdrError> {
    if data.get(..4) != Some(&ENCAPSULATION_LE[..]) {
        return Err(CdrError("message is not little-endian CDR".to_owned()));
    }
    cdr::deserialize::<T>(data).map_err(|e| CdrError(e.to_string()))
}

/// One field of a message, as far as the length check needs to know it.
#[derive(Debug, Clone, Copy)]
pub enum Field {
    /// A primitive of this size (aligned to it).
    Fixed(usize),
    Str,
    /// A sequence: its u32 length, then that many elements of these fields.
    Seq(&'static [Field]),
}

/// cdr 0.2.4 allocates (and zeroes) a string's stated length before it checks it against the data, so a
/// corrupt length in a log would allocate up to 4 GiB: every string and sequence length of a message with
/// strings is checked against the bytes that are there first (`fields`: the message's layout).
pub fn check_lengths(data: &[u8], fields: &[Field]) -> Result<(), CdrError> {
    let body = data.get(4..).unwrap_or_default();
    let mut at = 0;
    walk(body, fields, &mut at)
}

fn walk(body: &[u8], fields: &[Field], at: &mut usize) -> Result<(), CdrError> {
    let truncated = |at: usize| CdrError(format!("message ends early at byte {}", at + 4));
    let u32_at = |at: usize| -> Result<usize, CdrError> {
        let bytes: [u8; 4] = body
            .get(at..at + 4)
            .and_then(|b| b.try_into().ok())
            .ok_or_else(|| truncated(at))?;
        Ok(u32::from_le_bytes(bytes) as usize)
    };
    let align = |at: usize, to: usize| at.div_ceil(to) * to;
    for field in fields {
        match *field {
            Field::Fixed(size) => {
                *at = align(*at, size) + size;
                if *at > body.len() {
                    return Err(truncated(*at));
                }
            }
            Field::Str => {
                let start = align(*at, 4);
                let len = u32_at(start)?;
                *at = (start + 4)
                    .checked_add(len)
                    .filter(|&end| end <= body.len())
                    .ok_or_else(|| truncated(start))?;
            }
            Field::Seq(element) => {
                let start = align(*at, 4);
                let count = u32_at(start)?;
                *at = start + 4;
                // Every element takes at least one byte: a count beyond the bytes left is corrupt.
                if count > body.len() - *at {
                    return Err(truncated(start));
                }
                for _ in 0..count {
                    walk(body, element, at)?;
                }
            }
        }
    }
    Ok(())
}

/// `sensor_msgs/msg/JointState`: header (stamp, frame_id), name[], position[], velocity[], effort[].
const JOINT_STATE_FIELDS: &[Field] = &[
    Field::Fixed(4),
    Field::Fixed(4),
    Field::Str,
    Field::Seq(&[Field::Str]),
    Field::Seq(&[Field::Fixed(8)]),
    Field::Seq(&[Field::Fixed(8)]),
    Field::Seq(&[Field::Fixed(8)]),
];

fn check_joint_state_strings(data: &[u8]) -> Result<(), CdrError> {
    check_lengths(data, JOINT_STATE_FIELDS)
}

/// A decoded `sensor_msgs/msg/JointState` (header.stamp.sec, header.stamp.nanosec, header.frame_id, …).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct JointStateMsg {
    pub sec: i32,
    pub nanosec: u32,
    pub frame_id: String,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// The same message through serde (the reference the hand-written encoder is tested against).
#[cfg(test)]
#[derive(Serialize)]
struct JointStateRef<'a> {
    sec: i32,
    nanosec: u32,
    frame_id: &'a str,
    name: &'a [&'a str],
    position: &'a [f64],
    velocity: &'a [f64],
    effort: &'a [f64],
}

pub const JOINT_NAMES: [&str; 2] = ["joint1", "joint2"];

/// Encodes the arm's joint state; `stamp_ns` becomes header.stamp.
pub fn encode_joint_state(
    buf: &mut Vec<u8>,
    stamp_ns: u64,
    theta: &[f64; 2],
    omega: &[f64; 2],
    effort: &[f64; 2],
) {
    let (sec, nanosec) = ros_time(stamp_ns);
    const ROOM: usize = 8
        + str_room(JOINT_FRAME)
        + 4
        + str_room(JOINT_NAMES[0])
        + str_room(JOINT_NAMES[1])
        + 3 * (4 + 7 + 2 * 8);
    write_cdr(buf, ROOM, |w| {
        w.i32(sec);
        w.u32(nanosec);
        w.str(JOINT_FRAME);
        w.u32(JOINT_NAMES.len() as u32);
        for name in JOINT_NAMES {
            w.str(name);
        }
        for values in [theta, omega, effort] {
            w.u32(values.len() as u32);
            for &v in values {
                w.f64(v);
            }
        }
    });
}

/// The joint state's header.frame_id.
const JOINT_FRAME: &str = "arm";

/// The joint state through serde's encoder: what [`encode_joint_state`] must equal byte for byte.
#[cfg(test)]
fn encode_joint_state_serde(
    buf: &mut Vec<u8>,
    stamp_ns: u64,
    theta: &[f64; 2],
    omega: &[f64; 2],
    effort: &[f64; 2],
) {
    let (sec, nanosec) = ros_time(stamp_ns);
    let message = JointStateRef {
        sec,
        nanosec,
        frame_id: JOINT_FRAME,
        name: &JOINT_NAMES,
        position: theta,
        velocity: omega,
        effort,
    };
    encode(buf, &message);
}

/// Little-endian CDR written field by field, for the per-tick messages with strings (`/joint_state`,
/// `/tf`): serde's encoder took about 250 ns for a `/tf` message (examples/recorder_rate.rs). It writes
/// into a slice with its position in a local, not through the Vec: a byte stored through the Vec could
/// alias its length, which the compiler then reloads after every byte. The tests check it gives serde's
/// bytes.
struct Writer<'a> {
    out: &'a mut [u8],
    pos: usize,
}

/// Room for a string: its length, up to 3 bytes of padding before it, its bytes and the NUL.
const fn str_room(s: &str) -> usize {
    4 + 3 + s.len() + 1
}

/// Encodes into `buf` with `f`, given at least the room the message takes (every field's size plus
/// its worst padding).
fn write_cdr(buf: &mut Vec<u8>, room: usize, f: impl FnOnce(&mut Writer)) {
    buf.clear();
    buf.resize(ENCAPSULATION_LE.len() + room, 0);
    buf[..ENCAPSULATION_LE.len()].copy_from_slice(&ENCAPSULATION_LE);
    let mut w = Writer {
        out: &mut buf[..],
        pos: ENCAPSULATION_LE.len(),
    };
    f(&mut w);
    let len = w.pos;
    buf.truncate(len);
}

impl Writer<'_> {
    /// Pads to a multiple of `n` from the end of the encapsulation header, as CDR aligns.
    #[inline]
    fn align(&mut self, n: usize) {
        let pad = (n - (self.pos - ENCAPSULATION_LE.len()) % n) % n;
        self.pos += pad;
    }

    #[inline]
    fn bytes(&mut self, b: &[u8]) {
        self.out[self.pos..self.pos + b.len()].copy_from_slice(b);
        self.pos += b.len();
    }

    #[inline]
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.bytes(&v.to_le_bytes());
    }

    #[inline]
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.bytes(&v.to_le_bytes());
    }

    #[inline]
    fn f64(&mut self, v: f64) {
        self.align(8);
        self.bytes(&v.to_le_bytes());
    }

    /// Its length with the terminating NUL, its bytes, the NUL (the room is zeroed already).
    #[inline]
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.bytes(s.as_bytes());
        self.pos += 1;
    }
}

pub fn decode_joint_state(data: &[u8]) -> Result<JointStateMsg, CdrError> {
    check_joint_state_strings(data)?;
    decode(data)
}

/// One tick's timing as logged: the plant's report plus the figures derived from its stamps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TickTiming {
    pub seq: u64,
    pub nominal_ns: u64,
    pub wake_ns: u64,
    pub publish_ns: u64,
    /// wake − nominal (realtime), 0 in lockstep.
    pub wake_latency_ns: i64,
    /// Torque stamp − state stamp of the torque that answered state seq−1; −1 if there was none. With
    /// flag bit 2 (the plant judged it on arrival, a controller on another host): its arrival at the plant
    /// − the state stamp, both on the plant's clock. Across hosts without bit 2: −1, never two clocks.
    pub sense_to_actuate_ns: i64,
    pub outcome: u8,
    pub tau_applied: [f64; 2],
    /// The tick report's flags: bit 0 last tick, bit 1 safe mode (so the log says when safe mode began
    /// and ended), bit 2 the torque judged on its arrival at the plant (cross-host clocks).
    pub flags: u32,
}

/// a − b for two stamps a peer sent, saturated to i64 rather than wrapped.
fn signed_difference(a: u64, b: u64) -> i64 {
    let d = i128::from(a) - i128::from(b);
    i64::try_from(d).unwrap_or(if d < 0 { i64::MIN } else { i64::MAX })
}

impl TickTiming {
    /// `cross_host`: the plant's and the controller's stamps may be on two hosts' clocks.
    pub fn from_report(r: &TickReport, cross_host: bool) -> Self {
        let wake_latency_ns = if r.nominal_ns == 0 {
            0
        } else {
            signed_difference(r.wake_ns, r.nominal_ns)
        };
        let on_arrival = r.flags & crate::protocol::FLAG_TORQUE_ARRIVAL != 0;
        let answered_at = if on_arrival {
            r.torque_receive_ns
        } else {
            r.torque_stamp_ns
        };
        let sense_to_actuate_ns =
            if answered_at == 0 || r.prev_state_stamp_ns == 0 || (cross_host && !on_arrival) {
                -1
            } else {
                signed_difference(answered_at, r.prev_state_stamp_ns)
            };
        Self {
            seq: r.seq,
            nominal_ns: r.nominal_ns,
            wake_ns: r.wake_ns,
            publish_ns: r.publish_ns,
            wake_latency_ns,
            sense_to_actuate_ns,
            // An outcome outside 0–4 (a contract violation the supervisor counts) stays invalid: 255.
            outcome: u8::try_from(r.outcome).unwrap_or(u8::MAX),
            tau_applied: r.tau_applied,
            flags: r.flags,
        }
    }

    pub fn outcome(&self) -> Option<TorqueOutcome> {
        TorqueOutcome::from_u32(u32::from(self.outcome))
    }
}

/// A reference change on `/armrt/setpoint`: θd from state `from_seq` on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Setpoint {
    pub from_seq: u64,
    pub theta_d: [f64; 2],
}

/// e = θd − θ of state `seq`, with the reference its torque used, on `/armrt/error`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointError {
    pub seq: u64,
    pub error: [f64; 2],
}

/// One [`crate::protocol::ControllerStats`] as logged on `/armrt/mpc` (the schema calls `clarabel`
/// `solved`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MpcTick {
    /// The state whose torque this solve computed.
    pub seq: u64,
    /// 0 no active limits, 1 Clarabel, 2 fallback, 3 warm-started active set.
    pub solve: u8,
    pub iterations: u32,
    /// Totals so far: ticks solved by the active set, by Clarabel, fallbacks.
    pub active_set: u64,
    pub clarabel: u64,
    pub fallbacks: u64,
}

impl MpcTick {
    pub fn of(s: &crate::protocol::ControllerStats) -> Self {
        Self {
            seq: s.seq,
            solve: u8::try_from(s.solve).unwrap_or(u8::MAX),
            iterations: s.iterations,
            active_set: s.active_set,
            clarabel: s.solved,
            fallbacks: s.fallbacks,
        }
    }
}

/// ROS 2's builtin_interfaces/Time (i32 seconds) of a time in ns. A time past its range (2038 on a wall
/// clock, 68 years of CLOCK_MONOTONIC: only a stamp no clock gave) is its last representable time, not a
/// wrapped one.
fn ros_time(ns: u64) -> (i32, u32) {
    match i32::try_from(ns / 1_000_000_000) {
        Ok(sec) => (sec, (ns % 1_000_000_000) as u32),
        Err(_) => (i32::MAX, 999_999_999),
    }
}

/// One geometry_msgs/TransformStamped, borrowed (frame names are static).
#[cfg(test)]
#[derive(Serialize)]
struct TransformRef {
    sec: i32,
    nanosec: u32,
    frame_id: &'static str,
    child_frame_id: &'static str,
    translation: [f64; 3],
    rotation: [f64; 4],
}

#[cfg(test)]
#[derive(Serialize)]
struct TfRef<'a> {
    transforms: &'a [TransformRef],
}

/// The arm's link frames of one state on `/tf` (tf2_msgs/TFMessage), stamped with the tick's log time
/// k·T so that a viewer looks them up at the time it shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmFrames {
    pub log_time_ns: u64,
    pub frames: [crate::math::urdf::Frame; 3],
}

/// `tf2_msgs/msg/TFMessage`'s layout: transforms[] of (stamp, frame_id, child_frame_id, 7 × f64).
pub const TF_FIELDS: &[Field] = &[Field::Seq(&[
    Field::Fixed(4),
    Field::Fixed(4),
    Field::Str,
    Field::Str,
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
])];

/// `/tf` as read back.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TransformStamped {
    pub sec: i32,
    pub nanosec: u32,
    pub frame_id: String,
    pub child_frame_id: String,
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

impl ArmFrames {
    pub fn encode(&self, buf: &mut Vec<u8>) {
        let (sec, nanosec) = ros_time(self.log_time_ns);
        let room = 4 + self
            .frames
            .iter()
            .map(|f| 8 + str_room(f.parent) + str_room(f.child) + 7 + 7 * 8)
            .sum::<usize>();
        write_cdr(buf, room, |w| {
            w.u32(self.frames.len() as u32);
            for f in &self.frames {
                w.i32(sec);
                w.u32(nanosec);
                w.str(f.parent);
                w.str(f.child);
                for &v in f.translation.iter().chain(&f.rotation) {
                    w.f64(v);
                }
            }
        });
    }

    /// Through serde's encoder: what [`Self::encode`] must equal byte for byte.
    #[cfg(test)]
    fn encode_serde(&self, buf: &mut Vec<u8>) {
        let (sec, nanosec) = ros_time(self.log_time_ns);
        let transform = |f: &crate::math::urdf::Frame| TransformRef {
            sec,
            nanosec,
            frame_id: f.parent,
            child_frame_id: f.child,
            translation: f.translation,
            rotation: f.rotation,
        };
        let transforms = [
            transform(&self.frames[0]),
            transform(&self.frames[1]),
            transform(&self.frames[2]),
        ];
        encode(
            buf,
            &TfRef {
                transforms: &transforms,
            },
        );
    }
}

pub const ROBOT_DESCRIPTION_FIELDS: &[Field] = &[Field::Str];

/// The arm's URDF on `/robot_description` (std_msgs/String), where Foxglove's 3D panel finds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotDescription {
    pub data: String,
}

/// Once a second of the run, on `/armrt/timing`: the timing so far and over the last second, as
/// Foxglove plots it live. Latencies in µs, on the plant's clock (it stamps every one of them).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TimingSummary {
    /// The newest tick in the figures.
    pub seq: u64,
    /// Wall time since Start, s.
    pub elapsed_s: f64,
    pub ticks: u64,
    /// Tick reports in the last second, per second.
    pub ticks_per_s: f64,
    pub wake_p50_us: f64,
    pub wake_p99_us: f64,
    pub wake_max_us: f64,
    pub s2a_p50_us: f64,
    pub s2a_p99_us: f64,
    pub s2a_max_us: f64,
    pub last_wake_p50_us: f64,
    pub last_wake_p99_us: f64,
    pub last_wake_max_us: f64,
    pub last_s2a_p50_us: f64,
    pub last_s2a_p99_us: f64,
    pub last_s2a_max_us: f64,
    /// Deadline misses so far, by cause (docs/timing.md).
    pub misses: u64,
    pub torque_late: u64,
    pub torque_missing: u64,
    pub plant_late: u64,
    /// Misses in the last second.
    pub last_misses: u64,
    /// Samples the supervisor lost so far (its queues overflowed).
    pub samples_lost: u64,
}

/// [`Steering`]'s layout.
pub const STEERING_FIELDS: &[Field] = &[
    Field::Fixed(8),
    Field::Str,
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(8),
    Field::Fixed(1),
    Field::Str,
    Field::Str,
];

/// A change asked for while the run goes on (or replayed from a log), on `/armrt/steering`: accepted
/// ones apply from state `from_seq` on, refused ones say why (and have `from_seq` 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Steering {
    pub from_seq: u64,
    /// "setpoint" or "gains".
    pub kind: String,
    pub theta_d: [f64; 2],
    /// (k1, k2, k3) of v = k3 θd − k1 θ − k2 θ̇.
    pub gains: [f64; 3],
    /// The response asked for, if the change was given as one (NaN otherwise).
    pub zeta: f64,
    pub omega0: f64,
    pub accepted: bool,
    /// Why it was refused; empty when accepted.
    pub reason: String,
    /// Who asked: "foxglove client 3", "--steer-from run.mcap".
    pub source: String,
}

/// [`PeerEvent`]'s layout.
pub const PEER_EVENT_FIELDS: &[Field] = &[
    Field::Fixed(8),
    Field::Str,
    Field::Str,
    Field::Fixed(4),
    Field::Str,
    Field::Str,
];

/// A peer joined or left the running run, or was refused, on `/armrt/peers` (the run's first plant and
/// controller are in the metadata: they are here only when they leave).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerEvent {
    /// The newest state the supervisor had when it happened (0 before tick 0).
    pub after_tick: u64,
    /// "join", "leave" or "refused".
    pub event: String,
    /// "plant" or "controller".
    pub role: String,
    pub pid: u32,
    /// Its own description (its `PeerInfo`), for a join and a leave.
    pub description: String,
    /// How it left, or why it was refused; empty for a join.
    pub reason: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hand-written encoder of the per-tick messages with strings gives serde's bytes, for angles and
    /// stamps across their range (alignment depends on nothing else: the strings are fixed).
    #[test]
    fn the_per_tick_messages_encode_as_serde_does() {
        let arm = crate::math::urdf::ArmGeometry::seed();
        let (mut hand, mut serde) = (Vec::new(), Vec::new());
        for (k, stamp) in [
            0u64,
            1,
            999_999_999,
            1_000_000_000,
            1_234_567_890_123,
            u64::MAX,
        ]
        .into_iter()
        .enumerate()
        {
            let theta = [0.3 * k as f64 - 1.0, f64::NAN];
            let omega = [-2.5e-9, 1e300];
            let tau = [f64::INFINITY, -0.0];
            encode_joint_state(&mut hand, stamp, &theta, &omega, &tau);
            encode_joint_state_serde(&mut serde, stamp, &theta, &omega, &tau);
            assert_eq!(hand, serde, "joint state at stamp {stamp}");
            let frames = ArmFrames {
                log_time_ns: stamp,
                frames: crate::math::urdf::frames(&arm, &theta),
            };
            frames.encode(&mut hand);
            frames.encode_serde(&mut serde);
            assert_eq!(hand, serde, "/tf at stamp {stamp}");
        }
    }

    use crate::protocol::TorqueSample;

    #[test]
    fn a_stamp_past_ros_time_is_its_last_second_not_a_wrapped_one() {
        assert_eq!(ros_time(1_500_000_000), (1, 500_000_000));
        assert_eq!(ros_time(u64::MAX), (i32::MAX, 999_999_999));
    }

    #[test]
    fn a_truncated_message_is_an_error_not_a_panic() {
        let mut buf = Vec::new();
        encode(&mut buf, &TorqueSample::default());
        for cut in 0..buf.len() {
            assert!(decode::<TorqueSample>(&buf[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn a_joint_state_with_a_corrupt_string_length_or_cut_short_is_an_error() {
        let mut buf = Vec::new();
        encode_joint_state(
            &mut buf,
            1_000_000_123,
            &[0.1, 0.2],
            &[0.3, 0.4],
            &[0.5, 0.6],
        );
        assert!(decode_joint_state(&buf).is_ok());
        // frame_id's length (body offset 8) and the first name's length (after "arm\0" and the count).
        for at in [4 + 8, 4 + 16 + 4] {
            let mut corrupt = buf.clone();
            corrupt[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            assert!(decode_joint_state(&corrupt).is_err(), "length at {at}");
        }
        for cut in 0..buf.len() {
            assert!(decode_joint_state(&buf[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn a_big_endian_message_is_refused() {
        let mut buf = Vec::new();
        encode(
            &mut buf,
            &Setpoint {
                from_seq: 1,
                theta_d: [0.5, -0.5],
            },
        );
        buf[1] = 0x00;
        assert!(decode::<Setpoint>(&buf).is_err());
    }

    #[test]
    fn the_header_says_little_endian_cdr() {
        let mut buf = Vec::new();
        encode(
            &mut buf,
            &Setpoint {
                from_seq: 1,
                theta_d: [0.5, -0.5],
            },
        );
        assert_eq!(&buf[..4], &[0x00, 0x01, 0x00, 0x00]);
        // from_seq at offset 0 of the body, then θd aligned to 8.
        assert_eq!(&buf[4..12], &1u64.to_le_bytes());
        assert_eq!(
            decode::<Setpoint>(&buf),
            Ok(Setpoint {
                from_seq: 1,
                theta_d: [0.5, -0.5]
            })
        );
    }
}
