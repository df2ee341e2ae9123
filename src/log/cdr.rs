//! The log's message encoding: ROS 2 messages in little-endian CDR with ros2msg schemas, so Foxglove,
//! the Python `mcap-ros2-support` reader and ROS 2 tools decode the MCAP file without armrt.
//!
//! Only what armrt logs is implemented: primitive fields, fixed arrays, sequences of f64 and strings.
//! Which message goes on which channel with which schema is [`super::format`].

use crate::protocol::{TickReport, TorqueOutcome, TorqueSample};

/// CDR encapsulation header: CDR, little endian, no options.
const ENCAPSULATION_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends CDR-encoded fields to a reusable buffer (alignment is relative to the end of the header).
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
}

impl<'a> CdrWriter<'a> {
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&ENCAPSULATION_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - ENCAPSULATION_LE.len()).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i64(&mut self, v: i64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        self.f64_array(v);
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    pub fn string_seq(&mut self, v: &[&str]) {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s);
        }
    }
}

/// Reads CDR fields back; every read is bounds-checked, so a corrupt record is an error.
pub struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("message is not little-endian CDR")]
    BadHeader,
    #[error("message ends early at byte {0}")]
    Truncated(usize),
    #[error("string at byte {0} is not valid UTF-8 or lacks its terminator")]
    BadString(usize),
}

impl<'a> CdrReader<'a> {
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < 4 || data[..4] != ENCAPSULATION_LE {
            return Err(CdrError::BadHeader);
        }
        Ok(Self { data, pos: 4 })
    }

    fn align(&mut self, n: usize) {
        while !(self.pos - 4).is_multiple_of(n) {
            self.pos += 1;
        }
    }

    fn take<const N: usize>(&mut self, align: usize) -> Result<[u8; N], CdrError> {
        self.align(align);
        let end = self.pos + N;
        let bytes = self
            .data
            .get(self.pos..end)
            .ok_or(CdrError::Truncated(self.pos))?;
        self.pos = end;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take::<1>(1)?[0])
    }
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        self.take::<4>(4).map(u32::from_le_bytes)
    }
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        self.take::<4>(4).map(i32::from_le_bytes)
    }
    pub fn u64(&mut self) -> Result<u64, CdrError> {
        self.take::<8>(8).map(u64::from_le_bytes)
    }
    pub fn i64(&mut self) -> Result<i64, CdrError> {
        self.take::<8>(8).map(i64::from_le_bytes)
    }
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        self.take::<8>(8).map(f64::from_le_bytes)
    }
    pub fn f64_pair(&mut self) -> Result<[f64; 2], CdrError> {
        Ok([self.f64()?, self.f64()?])
    }
    pub fn f64_seq(&mut self) -> Result<Vec<f64>, CdrError> {
        let n = self.u32()? as usize;
        if n > self.data.len() {
            return Err(CdrError::Truncated(self.pos));
        }
        (0..n).map(|_| self.f64()).collect()
    }
    pub fn string(&mut self) -> Result<String, CdrError> {
        let n = self.u32()? as usize;
        let start = self.pos;
        let bytes = self
            .data
            .get(start..start + n)
            .ok_or(CdrError::Truncated(start))?;
        self.pos += n;
        match bytes.split_last() {
            Some((0, text)) => std::str::from_utf8(text)
                .map(str::to_owned)
                .map_err(|_| CdrError::BadString(start)),
            _ => Err(CdrError::BadString(start)),
        }
    }
    pub fn string_seq(&mut self) -> Result<Vec<String>, CdrError> {
        let n = self.u32()? as usize;
        if n > self.data.len() {
            return Err(CdrError::Truncated(self.pos));
        }
        (0..n).map(|_| self.string()).collect()
    }
}

/// A decoded `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq)]
pub struct JointStateMsg {
    pub sec: i32,
    pub nanosec: u32,
    pub frame_id: String,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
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
    let mut w = CdrWriter::new(buf);
    w.i32((stamp_ns / 1_000_000_000) as i32);
    w.u32((stamp_ns % 1_000_000_000) as u32);
    w.string("arm");
    w.string_seq(&JOINT_NAMES);
    w.f64_seq(theta);
    w.f64_seq(omega);
    w.f64_seq(effort);
}

pub fn decode_joint_state(data: &[u8]) -> Result<JointStateMsg, CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok(JointStateMsg {
        sec: r.i32()?,
        nanosec: r.u32()?,
        frame_id: r.string()?,
        name: r.string_seq()?,
        position: r.f64_seq()?,
        velocity: r.f64_seq()?,
        effort: r.f64_seq()?,
    })
}

pub fn encode_torque(buf: &mut Vec<u8>, t: &TorqueSample) {
    let mut w = CdrWriter::new(buf);
    w.u64(t.seq);
    w.u64(t.state_stamp_ns);
    w.u64(t.receive_ns);
    w.u64(t.stamp_ns);
    w.f64_array(&t.tau);
    w.f64_array(&t.v);
    w.f64_array(&t.theta_d);
    w.u64(t.count);
    w.u64(t.states_skipped);
}

pub fn decode_torque(data: &[u8]) -> Result<TorqueSample, CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok(TorqueSample {
        seq: r.u64()?,
        state_stamp_ns: r.u64()?,
        receive_ns: r.u64()?,
        stamp_ns: r.u64()?,
        tau: r.f64_pair()?,
        v: r.f64_pair()?,
        theta_d: r.f64_pair()?,
        count: r.u64()?,
        states_skipped: r.u64()?,
    })
}

/// One tick's timing as logged: the plant's report plus the figures derived from its stamps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickTiming {
    pub seq: u64,
    pub nominal_ns: u64,
    pub wake_ns: u64,
    pub publish_ns: u64,
    /// wake − nominal (realtime), 0 in lockstep.
    pub wake_latency_ns: i64,
    /// Torque stamp − state stamp of the torque that answered state seq−1; −1 if there was none.
    pub sense_to_actuate_ns: i64,
    pub outcome: u8,
    pub tau_applied: [f64; 2],
    /// The tick report's flags: bit 0 last tick, bit 1 safe mode (so the log says when safe mode began
    /// and ended).
    pub flags: u32,
}

/// a − b for two stamps a peer sent, saturated to i64 rather than wrapped.
fn signed_difference(a: u64, b: u64) -> i64 {
    let d = i128::from(a) - i128::from(b);
    i64::try_from(d).unwrap_or(if d < 0 { i64::MIN } else { i64::MAX })
}

impl TickTiming {
    pub fn from_report(r: &TickReport) -> Self {
        let wake_latency_ns = if r.nominal_ns == 0 {
            0
        } else {
            signed_difference(r.wake_ns, r.nominal_ns)
        };
        let sense_to_actuate_ns = if r.torque_stamp_ns == 0 || r.prev_state_stamp_ns == 0 {
            -1
        } else {
            signed_difference(r.torque_stamp_ns, r.prev_state_stamp_ns)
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

pub fn encode_tick(buf: &mut Vec<u8>, t: &TickTiming) {
    let mut w = CdrWriter::new(buf);
    w.u64(t.seq);
    w.u64(t.nominal_ns);
    w.u64(t.wake_ns);
    w.u64(t.publish_ns);
    w.i64(t.wake_latency_ns);
    w.i64(t.sense_to_actuate_ns);
    w.u8(t.outcome);
    w.f64_array(&t.tau_applied);
    w.u32(t.flags);
}

pub fn decode_tick(data: &[u8]) -> Result<TickTiming, CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok(TickTiming {
        seq: r.u64()?,
        nominal_ns: r.u64()?,
        wake_ns: r.u64()?,
        publish_ns: r.u64()?,
        wake_latency_ns: r.i64()?,
        sense_to_actuate_ns: r.i64()?,
        outcome: r.u8()?,
        tau_applied: r.f64_pair()?,
        flags: r.u32()?,
    })
}

/// A reference change on `/armrt/setpoint`: θd from state `from_seq` on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    pub from_seq: u64,
    pub theta_d: [f64; 2],
}

pub fn encode_setpoint(buf: &mut Vec<u8>, s: &Setpoint) {
    let mut w = CdrWriter::new(buf);
    w.u64(s.from_seq);
    w.f64_array(&s.theta_d);
}

pub fn decode_setpoint(data: &[u8]) -> Result<Setpoint, CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok(Setpoint {
        from_seq: r.u64()?,
        theta_d: r.f64_pair()?,
    })
}

/// e = θd − θ of state `seq`, with the reference its torque used, on `/armrt/error`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointError {
    pub seq: u64,
    pub error: [f64; 2],
}

pub fn encode_error(buf: &mut Vec<u8>, e: &JointError) {
    let mut w = CdrWriter::new(buf);
    w.u64(e.seq);
    w.f64_array(&e.error);
}

pub fn decode_error(data: &[u8]) -> Result<JointError, CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok(JointError {
        seq: r.u64()?,
        error: r.f64_pair()?,
    })
}

/// One [`crate::protocol::ControllerStats`] as logged on `/armrt/mpc`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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

pub fn encode_mpc(buf: &mut Vec<u8>, s: &crate::protocol::ControllerStats) {
    let mut w = CdrWriter::new(buf);
    w.u64(s.seq);
    w.u8(u8::try_from(s.solve).unwrap_or(u8::MAX));
    w.u32(s.iterations);
    w.u64(s.active_set);
    w.u64(s.solved);
    w.u64(s.fallbacks);
}

pub fn decode_mpc(data: &[u8]) -> Result<MpcTick, CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok(MpcTick {
        seq: r.u64()?,
        solve: r.u8()?,
        iterations: r.u32()?,
        active_set: r.u64()?,
        clarabel: r.u64()?,
        fallbacks: r.u64()?,
    })
}
