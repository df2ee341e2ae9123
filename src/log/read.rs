//! Reads an armrt MCAP log back, through the format table: as series (armrt-plot) or as the values two
//! runs are compared by (armrt-diff). Any malformed input is an error, never a panic: the mcap
//! crate can panic on crafted files, so parsing runs inside `catch_unwind`.

use crate::cdr::{self, ArmFrames, JointError, Setpoint, Steering, TickTiming};
use crate::log::format::{self, Logged, CHANNELS};
use crate::protocol::{ControllerStats, StateSample, TorqueSample};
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
    pub fn arm(&self) -> Option<crate::urdf::ArmGeometry> {
        let values: Vec<f64> = self
            .metadata
            .get("arm")?
            .split(',')
            .map(|v| v.trim().parse().ok())
            .collect::<Option<_>>()?;
        let arm: [f64; 4] = values.try_into().ok()?;
        arm.iter()
            .all(|v| v.is_finite() && *v > 0.0)
            .then(|| crate::urdf::ArmGeometry::from_array(arm))
    }

    pub fn deadline_ns(&self) -> Option<u64> {
        self.metadata
            .get("deadline_ns")?
            .parse()
            .ok()
            .filter(|&d| d > 0)
    }
}

pub fn read(path: &Path) -> Result<RunLog, String> {
    read_with(path, parse)
}

/// Reads `path` and parses it with `parse`, a panic inside the reader being a malformed file.
fn read_with<T>(path: &Path, parse: fn(&[u8]) -> Result<T, String>) -> Result<T, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    // A panic inside the reader is a malformed file, reported as such: keep its backtrace off the
    // user's terminal.
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let parsed = std::panic::catch_unwind(|| parse(&bytes));
    std::panic::set_hook(previous_hook);
    match parsed {
        Ok(result) => {
            result.map_err(|e| format!("{} is not a valid armrt MCAP log: {e}", path.display()))
        }
        Err(_) => Err(format!(
            "{} is not a valid MCAP file (the reader rejected its structure)",
            path.display()
        )),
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

fn parse_fields(bytes: &[u8]) -> Result<LoggedFields, String> {
    let mut log = LoggedFields {
        channels: Default::default(),
        missed_ticks: Vec::new(),
        period_ns: None,
    };
    let stream = mcap::MessageStream::new(bytes).map_err(|e| e.to_string())?;
    for message in stream {
        let message = message.map_err(|e| e.to_string())?;
        let Some(channel) = format::channel(&message.channel.topic) else {
            continue;
        };
        let data = &message.data;
        let bad = |e: cdr::CdrError| format!("message on {}: {e}", channel.topic);
        let fields: Fields = match channel.index {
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
                    log.missed_ticks.push(t.seq);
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
            i if i == format::TF.index => {
                let tf = ArmFrames::decode(data).map_err(bad)?;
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
            // The same URDF in both runs, or the figures of two runs' wall clocks: nothing to compare.
            i if i == format::ROBOT_DESCRIPTION.index || i == format::TIMING.index => continue,
            i if i == format::STEERING.index => {
                let s = Steering::decode(data).map_err(bad)?;
                // A refusal changed nothing; a replay (--steer-from) repeats only the accepted changes.
                if !s.accepted {
                    continue;
                }
                [("from_seq", s.from_seq as f64)]
                    .into_iter()
                    .chain(pair(["theta_d1", "theta_d2"], &s.theta_d))
                    .chain(pair(["k1", "k2"], &s.gains[..2]))
                    .chain([("k3", s.gains[2])])
                    .collect()
            }
            _ => {
                let m = ControllerStats::decode(data).map_err(bad)?;
                vec![
                    ("solve", f64::from(m.solve)),
                    ("iterations", f64::from(m.iterations)),
                    ("active_set", m.active_set as f64),
                    ("clarabel", m.clarabel as f64),
                    ("fallbacks", m.fallbacks as f64),
                ]
            }
        };
        log.channels[channel.index].push((message.log_time, fields));
    }
    if log.channels[format::JOINT_STATE.index].is_empty() {
        return Err("it holds no /joint_state messages".into());
    }
    if let Ok(Some(summary)) = mcap::Summary::read(bytes) {
        for index in &summary.metadata_indexes {
            if let Some(period) = summary_metadata(bytes, index)
                .ok()
                .and_then(|m| m.get("period_ns")?.parse().ok())
            {
                log.period_ns = Some(period);
            }
        }
    }
    Ok(log)
}

fn parse(bytes: &[u8]) -> Result<RunLog, String> {
    let mut log = RunLog::default();
    let stream = mcap::MessageStream::new(bytes).map_err(|e| e.to_string())?;
    for message in stream {
        let message = message.map_err(|e| e.to_string())?;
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
    }
    // Metadata records (run configuration) if the file has a summary index.
    if let Ok(Some(summary)) = mcap::Summary::read(bytes) {
        for index in &summary.metadata_indexes {
            if let Ok(meta) = summary_metadata(bytes, index) {
                log.metadata.extend(meta);
            }
        }
    }
    if log.states.is_empty() {
        return Err("it holds no /joint_state messages".into());
    }
    Ok(log)
}

fn summary_metadata(
    bytes: &[u8],
    index: &mcap::records::MetadataIndex,
) -> Result<BTreeMap<String, String>, String> {
    let start = usize::try_from(index.offset).map_err(|e| e.to_string())?;
    let len = usize::try_from(index.length).map_err(|e| e.to_string())?;
    let record = bytes
        .get(start..start + len)
        .ok_or("metadata index out of range")?;
    // A record is: opcode (1 byte), length (8 bytes), body.
    let body = record.get(9..).ok_or("metadata record too short")?;
    match mcap::parse_record(mcap::records::op::METADATA, body).map_err(|e| e.to_string())? {
        mcap::records::Record::Metadata(m) => Ok(m.metadata),
        _ => Err("not a metadata record".into()),
    }
}
