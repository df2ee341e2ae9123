//! Reads an armrt MCAP log back into series. Any malformed input is an error, never a panic: the mcap
//! crate can panic on crafted files, so parsing runs inside `catch_unwind`.

use armrt::cdr::{self, TickTiming};
use armrt::protocol::TorqueSample;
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
    pub metadata: BTreeMap<String, String>,
}

impl RunLog {
    /// θd at simulated time t (the last setpoint at or before t).
    pub fn theta_d_at(&self, t: f64) -> Option<[f64; 2]> {
        self.setpoints
            .iter()
            .take_while(|(from, _)| *from <= t)
            .last()
            .map(|(_, theta_d)| *theta_d)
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

fn parse(bytes: &[u8]) -> Result<RunLog, String> {
    let mut log = RunLog::default();
    let stream = mcap::MessageStream::new(bytes).map_err(|e| e.to_string())?;
    for message in stream {
        let message = message.map_err(|e| e.to_string())?;
        let t = message.log_time as f64 / 1e9;
        let data = &message.data;
        let bad = |e: cdr::CdrError| format!("message on {}: {e}", message.channel.topic);
        match message.channel.topic.as_str() {
            "/joint_state" => {
                let js = cdr::decode_joint_state(data).map_err(bad)?;
                let pair = |v: &[f64]| -> Result<[f64; 2], String> {
                    v.try_into()
                        .map_err(|_| format!("joint state with {} joints, expected 2", v.len()))
                };
                log.states.push(LoggedState {
                    t,
                    theta: pair(&js.position)?,
                });
            }
            "/armrt/torque" => log
                .torques
                .push((t, cdr::decode_torque(data).map_err(bad)?)),
            "/armrt/tick" => log.ticks.push(cdr::decode_tick(data).map_err(bad)?),
            "/armrt/setpoint" => {
                let (_, theta_d) = cdr::decode_setpoint(data).map_err(bad)?;
                log.setpoints.push((t, theta_d));
            }
            _ => {}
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
