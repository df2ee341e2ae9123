//! Reads an armrt MCAP log back, through the format table: as series (armrt plot) or as the values two
//! runs are compared by (armrt diff); [`scan`] is the one pass over a file they and armrt recover share.
//! Any malformed input is an error, never a panic: the scan drives mcap's sans-io reader itself and parses
//! only the records it needs, each checked first where mcap's parser would panic (an attachment's
//! lengths), so no crafted file reaches a panicking path and nothing process-wide is touched.

use crate::cdr::{self, ArmFrames, JointError, PeerEvent, Setpoint, Steering, TickTiming};
use crate::log::format::{self, Logged, CHANNELS};
use crate::protocol::{ControllerStats, StateSample, TorqueSample};
use mcap::records::{op, Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

/// One logged joint state.
#[derive(Debug, Clone, Copy)]
pub struct LoggedState {
    /// Simulated time, s.
    pub t: f64,
    pub theta: [f64; 2],
}

#[derive(Debug, Default)]
pub struct RunLog {
    pub states: Vec<LoggedState>,
    /// (simulated time s of the answered state, torque)
    pub torques: Vec<(f64, TorqueSample)>,
    pub ticks: Vec<TickTiming>,
    /// (simulated time s from which it applies, θd)
    pub setpoints: Vec<(f64, [f64; 2])>,
    /// `/armrt/steering`, accepted and refused, in log order.
    pub steering: Vec<Steering>,
    pub metadata: BTreeMap<String, String>,
}

impl RunLog {
    /// θd at simulated time t: the reference of the newest torque at or before t (a moving reference
    /// changes every tick; a state without a torque keeps the last one), or of a later reference change.
    pub fn theta_d_at(&self, t: f64) -> Option<[f64; 2]> {
        let torque = self.torques[..self.torques.partition_point(|(at, _)| *at <= t)]
            .last()
            .map(|(at, torque)| (*at, torque.theta_d));
        let change = self
            .setpoints
            .iter()
            .take_while(|(from, _)| *from <= t)
            .last()
            .copied();
        match (torque, change) {
            (Some((at, theta_d)), Some((from, _))) if at >= from => Some(theta_d),
            (_, Some((_, theta_d))) => Some(theta_d),
            (torque, None) => torque.map(|(_, theta_d)| theta_d),
        }
    }

    /// The plant's arm (l1, l2, m1, m2) as the run's metadata records it ("arm"), if the plant said.
    pub fn arm(&self) -> Option<crate::math::urdf::ArmGeometry> {
        arm_of(&self.metadata)
    }

    pub fn deadline_ns(&self) -> Option<u64> {
        self.metadata
            .get("deadline_ns")?
            .parse()
            .ok()
            .filter(|&d| d > 0)
    }
}

/// The plant's arm (l1, l2, m1, m2) as a run's metadata records it ("arm"), if the plant said.
pub fn arm_of(metadata: &BTreeMap<String, String>) -> Option<crate::math::urdf::ArmGeometry> {
    let values: Vec<f64> = metadata
        .get("arm")?
        .split(',')
        .map(|v| v.trim().parse().ok())
        .collect::<Option<_>>()?;
    let arm: [f64; 4] = values.try_into().ok()?;
    arm.iter()
        .all(|v| v.is_finite() && *v > 0.0)
        .then(|| crate::math::urdf::ArmGeometry::from_array(arm))
}

pub fn read(path: &Path) -> Result<RunLog, String> {
    read_with(path, parse)
}

/// The name of the metadata record with the run's configuration (period, deadline, arm, …), written at
/// the start of every file the supervisor begins, so that a file cut short still has it.
pub const RUN_METADATA: &str = "armrt.run";

/// A record of a log that its readers act on, in file order (schemas and channels are linked into the
/// messages; indexes and the summary are not needed by a reader that reads the file from its start).
#[derive(Debug)]
pub enum LogRecord {
    Message(mcap::Message<'static>),
    Metadata(Metadata),
}

/// How far a [`scan`] got.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Progress {
    /// Messages handed to the visitor and accepted by it.
    pub messages: u64,
    /// Of them, `/armrt/tick` reports.
    pub ticks: u64,
    /// The latest log time among them, ns.
    pub last_log_ns: u64,
}

impl Progress {
    /// What was read before a failure, for its message: "after N messages (…) were read" ("" when
    /// nothing was).
    pub fn kept(&self) -> String {
        if self.messages == 0 {
            return String::new();
        }
        format!(
            "after {} messages ({} ticks, to log time {:.3} s) were read",
            self.messages,
            self.ticks,
            self.last_log_ns as f64 / 1e9
        )
    }
}

/// Why a [`scan`] stopped before the end of the file.
#[derive(Debug)]
pub enum Stop<E> {
    /// The file: a record that is not valid MCAP, or the file ends in the middle of one.
    Unreadable(String),
    /// The visitor refused a record.
    Visitor(E),
}

/// A [`scan`] that stopped, and how far it had got.
#[derive(Debug)]
pub struct Cut<E> {
    pub progress: Progress,
    pub stop: Stop<E>,
}

/// Reads `bytes` as MCAP from its start and hands every message (linked to its channel and schema) and
/// every metadata record to `visit`, in file order, until the end of the data section; the rest of the
/// file is read for its structure only. Stops at the first unreadable record or refusal by `visit`.
pub fn scan<E>(
    bytes: &[u8],
    mut visit: impl FnMut(LogRecord) -> Result<(), E>,
) -> Result<Progress, Cut<E>> {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default().with_record_length_limit(bytes.len()),
    );
    let mut channels = mcap::read::ChannelAccumulator::default();
    let mut progress = Progress::default();
    let mut rest = bytes;
    let mut past_data_end = false;
    let unreadable = |progress, e: String| Cut {
        progress,
        stop: Stop::Unreadable(e),
    };
    while let Some(event) = reader.next_event() {
        let record = match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let len = need.min(rest.len());
                reader.insert(len).copy_from_slice(&rest[..len]);
                reader.notify_read(len);
                rest = &rest[len..];
                continue;
            }
            Ok(LinearReadEvent::Record { .. }) if past_data_end => continue,
            Ok(LinearReadEvent::Record { opcode, data }) => {
                if opcode == op::DATA_END {
                    // The summary after it repeats schemas and channels and indexes the rest.
                    past_data_end = true;
                    continue;
                }
                match linked(opcode, data, &mut channels) {
                    Ok(Some(record)) => record,
                    Ok(None) => continue,
                    Err(e) => return Err(unreadable(progress, e)),
                }
            }
            Err(e) => return Err(unreadable(progress, e.to_string())),
        };
        let message = match &record {
            LogRecord::Message(m) => Some((m.log_time, m.channel.topic == format::TICK.topic)),
            LogRecord::Metadata(_) => None,
        };
        visit(record).map_err(|e| Cut {
            progress,
            stop: Stop::Visitor(e),
        })?;
        if let Some((log_time, is_tick)) = message {
            progress.messages += 1;
            progress.ticks += u64::from(is_tick);
            progress.last_log_ns = progress.last_log_ns.max(log_time);
        }
    }
    Ok(progress)
}

/// One record of the data section as a reader needs it: a message linked to its channel, a metadata
/// record, or nothing (a schema or channel, recorded in `channels`; any other record).
fn linked(
    opcode: u8,
    data: &[u8],
    channels: &mut mcap::read::ChannelAccumulator<'static>,
) -> Result<Option<LogRecord>, String> {
    match opcode {
        op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA => {}
        // Not needed, but a malformed one is a malformed file (and mcap's parser panics on some).
        op::ATTACHMENT => return check_attachment(data).map(|()| None),
        _ => return Ok(None),
    }
    let record =
        mcap::parse_record(opcode, data).map_err(|e| format!("{e} (opcode {opcode:#04x})"))?;
    let bad = |e: mcap::McapError| e.to_string();
    Ok(match record {
        Record::Schema { header, data } => {
            channels.add_schema_from_slice(header, &data).map_err(bad)?;
            None
        }
        Record::Channel(channel) => {
            channels.add_channel(channel).map_err(bad)?;
            None
        }
        Record::Message { header, data } => {
            let channel = channels.get(header.channel_id).ok_or_else(|| {
                bad(mcap::McapError::UnknownChannel(
                    header.sequence,
                    header.channel_id,
                ))
            })?;
            Some(LogRecord::Message(mcap::Message {
                channel,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: Cow::Owned(data.into_owned()),
            }))
        }
        Record::Metadata(metadata) => Some(LogRecord::Metadata(metadata)),
        _ => None,
    })
}

/// An attachment record's body holds what its lengths say: log time, create time, name, media type, data
/// (each string and the data after its length), CRC.
fn check_attachment(body: &[u8]) -> Result<(), String> {
    let too_short = || "an attachment record shorter than its fields say".to_owned();
    let length_at = |at: usize, width: usize| -> Option<u64> {
        let field = body.get(at..at.checked_add(width)?)?;
        let mut le = [0u8; 8];
        le[..width].copy_from_slice(field);
        Some(u64::from_le_bytes(le))
    };
    let mut at = 16usize;
    for width in [4, 4, 8] {
        let len = length_at(at, width).ok_or_else(too_short)?;
        at = usize::try_from(len)
            .ok()
            .and_then(|len| at.checked_add(width)?.checked_add(len))
            .ok_or_else(too_short)?;
    }
    if at.checked_add(4).is_some_and(|end| end <= body.len()) {
        Ok(())
    } else {
        Err(too_short())
    }
}

/// Reads `path` and parses it with `parse`; an error names the file (and what was read before it).
fn read_with<T>(path: &Path, parse: fn(&[u8]) -> Result<T, String>) -> Result<T, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    parse(&bytes).map_err(|e| format!("{} is not a valid armrt MCAP log: {e}", path.display()))
}

/// A failed [`scan`] as a reader's error: the cause and what was read before it.
fn cut_short(cut: Cut<String>) -> String {
    let kept = cut.progress.kept();
    let (cause, advice) = match cut.stop {
        // armrt recover copies what was read into a complete file.
        Stop::Unreadable(e) if !kept.is_empty() => (
            e,
            "; armrt recover --out FILE copies them into a complete log",
        ),
        Stop::Unreadable(e) | Stop::Visitor(e) => (e, ""),
    };
    if kept.is_empty() {
        cause
    } else {
        format!("{cause}, {kept}{advice}")
    }
}

/// What a comparison of two runs looks at in one message: every value but the wall-clock stamps (two
/// runs never share them), in schema order.
pub type Fields = Vec<(&'static str, f64)>;

/// A log as [`Fields`] per channel of the format table.
pub struct LoggedFields {
    /// Indexed like [`format::CHANNELS`]: (log time, fields) in log order.
    pub channels: [Vec<(u64, Fields)>; CHANNELS.len()],
    /// Ticks whose torque missed its deadline (late, missing or the plant late).
    pub missed_ticks: Vec<u64>,
    pub period_ns: Option<u64>,
}

pub fn read_fields(path: &Path) -> Result<LoggedFields, String> {
    read_with(path, parse_fields)
}

fn pair<'a>(
    name: [&'static str; 2],
    v: &'a [f64],
) -> impl Iterator<Item = (&'static str, f64)> + 'a {
    name.into_iter().zip(v.iter().copied())
}

/// The tick period the run's metadata gives, if it gives one; a period that is not a whole number of ns
/// above 0 is a malformed log (a tick number is a log time divided by it).
fn period_of(metadata: &Metadata) -> Result<Option<u64>, String> {
    let Some(period) = metadata.metadata.get("period_ns") else {
        return Ok(None);
    };
    match period.trim().parse::<u64>() {
        Ok(p) if p > 0 => Ok(Some(p)),
        _ => Err(format!(
            "its run metadata ({}) gives period_ns {period:?}: a tick period is a whole number of ns above 0",
            metadata.name
        )),
    }
}

fn parse_fields(bytes: &[u8]) -> Result<LoggedFields, String> {
    let mut log = LoggedFields {
        channels: Default::default(),
        missed_ticks: Vec::new(),
        period_ns: None,
    };
    scan(bytes, |record| {
        match record {
            LogRecord::Message(message) => {
                if let Some(channel) = format::channel(&message.channel.topic) {
                    if let Some(fields) = fields_of(channel, &message.data, &mut log.missed_ticks)?
                    {
                        log.channels[channel.index].push((message.log_time, fields));
                    }
                }
            }
            LogRecord::Metadata(metadata) => {
                if let Some(period) = period_of(&metadata)? {
                    log.period_ns = Some(period);
                }
            }
        }
        Ok(())
    })
    .map_err(cut_short)?;
    if log.channels[format::JOINT_STATE.index].is_empty() {
        return Err("it holds no /joint_state messages".into());
    }
    Ok(log)
}

/// The values of one message on `channel` that two runs are compared by (None: nothing to compare);
/// a tick that missed its deadline is added to `missed_ticks`.
fn fields_of(
    channel: &format::Channel,
    data: &[u8],
    missed_ticks: &mut Vec<u64>,
) -> Result<Option<Fields>, String> {
    let bad = |e: cdr::CdrError| format!("message on {}: {e}", channel.topic);
    Ok(Some(match channel.index {
        i if i == format::JOINT_STATE.index => {
            let js = StateSample::decode(data).map_err(bad)?;
            pair(["theta1", "theta2"], &js.position)
                .chain(pair(["omega1", "omega2"], &js.velocity))
                .chain(pair(["tau_applied1", "tau_applied2"], &js.effort))
                .collect()
        }
        i if i == format::TORQUE.index => {
            let t = TorqueSample::decode(data).map_err(bad)?;
            pair(["tau1", "tau2"], &t.tau)
                .chain(pair(["v1", "v2"], &t.v))
                .chain(pair(["theta_d1", "theta_d2"], &t.theta_d))
                .chain([("seq", t.seq as f64)])
                .collect()
        }
        i if i == format::TICK.index => {
            let t = TickTiming::decode(data).map_err(bad)?;
            if t.outcome().is_some_and(|o| o.is_miss()) {
                missed_ticks.push(t.seq);
            }
            pair(["tau_applied1", "tau_applied2"], &t.tau_applied)
                .chain([
                    ("outcome", f64::from(t.outcome)),
                    ("flags", f64::from(t.flags)),
                ])
                .collect()
        }
        i if i == format::SETPOINT.index => {
            let s = Setpoint::decode(data).map_err(bad)?;
            [("from_seq", s.from_seq as f64)]
                .into_iter()
                .chain(pair(["theta_d1", "theta_d2"], &s.theta_d))
                .collect()
        }
        i if i == format::ERROR.index => {
            let e = JointError::decode(data).map_err(bad)?;
            pair(["error1", "error2"], &e.error).collect()
        }
        i if i == format::TF.index => frame_fields(&ArmFrames::decode(data).map_err(bad)?),
        // The same URDF in both runs, the figures of two runs' wall clocks, or which processes came and
        // went (pids): nothing to compare.
        i if i == format::ROBOT_DESCRIPTION.index
            || i == format::TIMING.index
            || i == format::PEERS.index =>
        {
            return Ok(None)
        }
        i if i == format::STEERING.index => {
            let s = Steering::decode(data).map_err(bad)?;
            // A refusal changed nothing; a replay (--steer-from) repeats only the accepted changes.
            if !s.accepted {
                return Ok(None);
            }
            [("from_seq", s.from_seq as f64)]
                .into_iter()
                .chain(pair(["theta_d1", "theta_d2"], &s.theta_d))
                .chain(pair(["k1", "k2"], &s.gains[..2]))
                .chain([("k3", s.gains[2])])
                .collect()
        }
        _ => solver_fields(&ControllerStats::decode(data).map_err(bad)?),
    }))
}

/// Every link frame's translation and rotation.
fn frame_fields(tf: &cdr::TfMessage) -> Fields {
    tf.transforms
        .iter()
        .flat_map(|t| {
            pair(["x", "y"], &t.translation[..2])
                .chain([("z", t.translation[2])])
                .chain(pair(["qx", "qy"], &t.rotation[..2]))
                .chain(pair(["qz", "qw"], &t.rotation[2..]))
        })
        .collect()
}

/// What the constrained MPC's solver did on one tick.
fn solver_fields(m: &cdr::MpcTick) -> Fields {
    vec![
        ("solve", f64::from(m.solve)),
        ("iterations", f64::from(m.iterations)),
        ("active_set", m.active_set as f64),
        ("clarabel", m.clarabel as f64),
        ("fallbacks", m.fallbacks as f64),
    ]
}

fn parse(bytes: &[u8]) -> Result<RunLog, String> {
    let mut log = RunLog::default();
    scan(bytes, |record| {
        let message = match record {
            LogRecord::Message(message) => message,
            // The run's configuration, and the report's figures of a complete file.
            LogRecord::Metadata(metadata) => {
                log.metadata.extend(metadata.metadata);
                return Ok(());
            }
        };
        let t = message.log_time as f64 / 1e9;
        let data = &message.data;
        let bad = |e: cdr::CdrError| format!("message on {}: {e}", message.channel.topic);
        let topic = message.channel.topic.as_str();
        if topic == format::JOINT_STATE.topic {
            let js = StateSample::decode(data).map_err(bad)?;
            let theta = js.position.as_slice().try_into().map_err(|_| {
                format!("joint state with {} joints, expected 2", js.position.len())
            })?;
            log.states.push(LoggedState { t, theta });
        } else if topic == format::TORQUE.topic {
            log.torques
                .push((t, TorqueSample::decode(data).map_err(bad)?));
        } else if topic == format::TICK.topic {
            log.ticks.push(TickTiming::decode(data).map_err(bad)?);
        } else if topic == format::SETPOINT.topic {
            log.setpoints
                .push((t, Setpoint::decode(data).map_err(bad)?.theta_d));
        } else if topic == format::STEERING.topic {
            log.steering.push(Steering::decode(data).map_err(bad)?);
        }
        Ok(())
    })
    .map_err(cut_short)?;
    if log.states.is_empty() {
        return Err("it holds no /joint_state messages".into());
    }
    Ok(log)
}

/// What a controller was given and what it answered in a recorded run: the input of a replay
/// (armrt replay). States are rebuilt as the plant published them (θ, ω, τ applied, stamp, and the tick's
/// flags), with the simulated time k·T armrt's plants give it.
#[derive(Debug, Default)]
pub struct Recorded {
    pub period_ns: u64,
    pub metadata: BTreeMap<String, String>,
    /// The states in the log, by seq.
    pub states: BTreeMap<u64, StateSample>,
    /// The controller's answers, in log order.
    pub torques: Vec<TorqueSample>,
    /// `/armrt/setpoint`: the first reference, then each change from the tick it applied.
    pub setpoints: Vec<Setpoint>,
    /// Accepted changes of `/armrt/steering`, with the tick they were logged at.
    pub steering: Vec<(u64, Steering)>,
    /// The plant's tick reports.
    pub ticks: Vec<TickTiming>,
    /// `/armrt/peers`: controllers that joined or left during the run, hellos refused.
    pub peers: Vec<PeerEvent>,
    /// Why the file ends early, if it does (what was read before is kept).
    pub cut: Option<String>,
}

pub fn read_recorded(path: &Path) -> Result<Recorded, String> {
    read_with(path, parse_recorded)
}

/// Why a joint state was refused: its encoding, or what it says.
enum Refused {
    Cdr(cdr::CdrError),
    Said(String),
}

/// The joint state logged at `log_time` (a whole tick of `period` ns) as the sample it was.
fn joint_state_of(log_time: u64, data: &[u8], period: u64) -> Result<StateSample, Refused> {
    if !log_time.is_multiple_of(period) {
        return Err(Refused::Said(format!(
            "a joint state at log time {} ns, not a whole tick of {period} ns",
            log_time
        )));
    }
    let js = StateSample::decode(data).map_err(Refused::Cdr)?;
    let two = |v: &[f64], what: &str| -> Result<[f64; 2], Refused> {
        v.try_into().map_err(|_| {
            Refused::Said(format!(
                "a joint state with {} {what} values, expected 2",
                v.len()
            ))
        })
    };
    let seq = log_time / period;
    Ok(StateSample {
        seq,
        stamp_ns: u64::try_from(js.sec).unwrap_or(0) * 1_000_000_000 + u64::from(js.nanosec),
        nominal_ns: 0,
        sim_time: crate::node::clock::tick_time(seq, crate::node::clock::period_s(period)),
        theta: two(&js.position, "position")?,
        omega: two(&js.velocity, "velocity")?,
        tau_applied: two(&js.effort, "effort")?,
        flags: 0,
        reserved: 0,
    })
}

fn parse_recorded(bytes: &[u8]) -> Result<Recorded, String> {
    let mut log = Recorded::default();
    let mut period_ns = None;
    let scanned = scan(bytes, |record| {
        let message = match record {
            LogRecord::Message(message) => message,
            LogRecord::Metadata(metadata) => {
                if let Some(period) = period_of(&metadata)? {
                    period_ns = Some(period);
                }
                log.metadata.extend(metadata.metadata);
                return Ok(());
            }
        };
        let data = &message.data;
        let bad = |e: cdr::CdrError| format!("message on {}: {e}", message.channel.topic);
        let topic = message.channel.topic.as_str();
        if topic == format::JOINT_STATE.topic {
            let period =
                period_ns.ok_or("a joint state before the run's metadata (its tick period)")?;
            let state = joint_state_of(message.log_time, data, period).map_err(|e| match e {
                Refused::Cdr(e) => bad(e),
                Refused::Said(e) => e,
            })?;
            log.states.insert(state.seq, state);
        } else if topic == format::TORQUE.topic {
            log.torques.push(TorqueSample::decode(data).map_err(bad)?);
        } else if topic == format::TICK.topic {
            log.ticks.push(TickTiming::decode(data).map_err(bad)?);
        } else if topic == format::SETPOINT.topic {
            log.setpoints.push(Setpoint::decode(data).map_err(bad)?);
        } else if topic == format::STEERING.topic {
            let s = Steering::decode(data).map_err(bad)?;
            if s.accepted {
                log.steering
                    .push((message.log_time / period_ns.unwrap_or(1), s));
            }
        } else if topic == format::PEERS.topic {
            log.peers.push(PeerEvent::decode(data).map_err(bad)?);
        }
        Ok(())
    });
    match scanned {
        Ok(_) => {}
        Err(Cut {
            progress,
            stop: Stop::Unreadable(e),
        }) => {
            log.cut = Some(if progress.messages == 0 {
                e
            } else {
                format!("{e}, {}", progress.kept())
            })
        }
        Err(Cut {
            stop: Stop::Visitor(e),
            ..
        }) => return Err(e),
    }
    log.period_ns = period_ns.ok_or_else(|| {
        format!(
            "it does not say its tick period (no {RUN_METADATA} metadata record with period_ns)"
        )
    })?;
    // What the plant flagged the state with (last tick, safe mode); only the tick report says.
    for tick in &log.ticks {
        if let Some(state) = log.states.get_mut(&tick.seq) {
            state.flags =
                tick.flags & (crate::protocol::FLAG_LAST | crate::protocol::FLAG_SAFE_MODE);
        }
    }
    Ok(log)
}
