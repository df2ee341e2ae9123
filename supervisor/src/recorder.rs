//! MCAP recording: one channel per sample stream, ROS 2 CDR with ros2msg schemas, log time = simulated
//! time of the tick, wall (CLOCK_MONOTONIC) stamps kept inside the messages and as publish time.

use armrt::cdr::{self, TickTiming};
use armrt::protocol::{ControllerStats, StateSample, TorqueSample};
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// At most this much accepted data is lost if the supervisor is killed (each flush closes a chunk).
const FLUSH_INTERVAL: Duration = Duration::from_millis(100);

pub const TOPIC_JOINT_STATE: &str = "/joint_state";
pub const TOPIC_TORQUE: &str = "/armrt/torque";
pub const TOPIC_TICK: &str = "/armrt/tick";
pub const TOPIC_SETPOINT: &str = "/armrt/setpoint";
pub const TOPIC_ERROR: &str = "/armrt/error";
/// Only in logs of the constrained law: its channel is added with the first controller stats.
pub const TOPIC_MPC: &str = "/armrt/mpc";

pub struct Recorder {
    /// None when recording is off (`--no-record`, for benchmarks): every write is then a no-op.
    writer: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    period_ns: u64,
    joint_state: u16,
    torque: u16,
    tick: u16,
    setpoint: u16,
    error: u16,
    mpc: Option<u16>,
    sequence: [u32; 6],
    buf: Vec<u8>,
    last_flush: Instant,
    /// The first write failure (disk full, file gone): recording stops, the run goes on.
    failure: Option<String>,
}

/// A ros2msg schema and its CDR channel; returns the channel id.
fn add_channel(
    writer: &mut mcap::Writer<BufWriter<File>>,
    schema_name: &str,
    schema: &str,
    topic: &str,
) -> Result<u16, mcap::McapError> {
    let schema_id = writer.add_schema(schema_name, "ros2msg", schema.as_bytes())?;
    writer.add_channel(schema_id, topic, "cdr", &BTreeMap::new())
}

fn io_err(path: &Path, what: &str, e: impl std::fmt::Display) -> String {
    format!("{what} {}: {e}", path.display())
}

impl Recorder {
    pub fn create(
        path: &Path,
        period_ns: u64,
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, String> {
        let file = File::create(path).map_err(|e| io_err(path, "cannot create", e))?;
        let options = mcap::WriteOptions::new().profile("ros2").library("armrt");
        let mut writer = options
            .create(BufWriter::new(file))
            .map_err(|e| io_err(path, "cannot start MCAP file", e))?;
        let mut channel = |schema_name: &str, schema: &str, topic: &str| {
            add_channel(&mut writer, schema_name, schema, topic)
                .map_err(|e| io_err(path, "cannot write channel to", e))
        };
        let joint_state = channel(
            cdr::JOINT_STATE_SCHEMA_NAME,
            &cdr::joint_state_schema(),
            TOPIC_JOINT_STATE,
        )?;
        let torque = channel(cdr::TORQUE_SCHEMA_NAME, cdr::TORQUE_SCHEMA, TOPIC_TORQUE)?;
        let tick = channel(cdr::TICK_SCHEMA_NAME, cdr::TICK_SCHEMA, TOPIC_TICK)?;
        let setpoint = channel(
            cdr::SETPOINT_SCHEMA_NAME,
            cdr::SETPOINT_SCHEMA,
            TOPIC_SETPOINT,
        )?;
        let error = channel(cdr::ERROR_SCHEMA_NAME, cdr::ERROR_SCHEMA, TOPIC_ERROR)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "armrt.run".into(),
                metadata,
            })
            .map_err(|e| io_err(path, "cannot write metadata to", e))?;
        Ok(Self {
            writer: Some(writer),
            path: path.to_owned(),
            period_ns,
            joint_state,
            torque,
            tick,
            setpoint,
            error,
            mpc: None,
            sequence: [0; 6],
            buf: Vec::with_capacity(256),
            last_flush: Instant::now(),
            failure: None,
        })
    }

    /// A recorder that writes nothing.
    pub fn disabled(period_ns: u64) -> Self {
        Self {
            writer: None,
            path: PathBuf::new(),
            period_ns,
            joint_state: 0,
            torque: 0,
            tick: 0,
            setpoint: 0,
            error: 0,
            mpc: None,
            sequence: [0; 6],
            buf: Vec::with_capacity(256),
            last_flush: Instant::now(),
            failure: None,
        }
    }

    /// Stops recording after a write failure and says so at once; the control loop is not affected.
    fn fail(&mut self, message: String) {
        eprintln!("armrt-supervisor: error: {message}; recording stopped, the run goes on");
        self.writer = None;
        self.failure.get_or_insert(message);
    }

    fn write(
        &mut self,
        slot: usize,
        channel_id: u16,
        seq: u64,
        publish_ns: u64,
    ) -> Result<(), String> {
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence[slot],
            log_time: seq.saturating_mul(self.period_ns),
            publish_time: publish_ns,
        };
        self.sequence[slot] = self.sequence[slot].wrapping_add(1);
        if let Err(e) = writer.write_to_known_channel(&header, &self.buf) {
            let message = io_err(&self.path, "cannot write to", e);
            self.fail(message);
        }
        Ok(())
    }

    pub fn state(&mut self, s: &StateSample) -> Result<(), String> {
        if self.writer.is_none() {
            return Ok(());
        }
        cdr::encode_joint_state(
            &mut self.buf,
            s.stamp_ns,
            &s.theta,
            &s.omega,
            &s.tau_applied,
        );
        self.write(0, self.joint_state, s.seq, s.stamp_ns)
    }

    pub fn torque(&mut self, t: &TorqueSample) -> Result<(), String> {
        if self.writer.is_none() {
            return Ok(());
        }
        cdr::encode_torque(&mut self.buf, t);
        self.write(1, self.torque, t.seq, t.stamp_ns)
    }

    pub fn tick(&mut self, t: &TickTiming) -> Result<(), String> {
        cdr::encode_tick(&mut self.buf, t);
        self.write(2, self.tick, t.seq, t.publish_ns)
    }

    pub fn setpoint(
        &mut self,
        from_seq: u64,
        theta_d: &[f64; 2],
        publish_ns: u64,
    ) -> Result<(), String> {
        cdr::encode_setpoint(&mut self.buf, from_seq, theta_d);
        self.write(3, self.setpoint, from_seq, publish_ns)
    }

    pub fn error(&mut self, seq: u64, error: &[f64; 2], publish_ns: u64) -> Result<(), String> {
        if self.writer.is_none() {
            return Ok(());
        }
        cdr::encode_error(&mut self.buf, seq, error);
        self.write(4, self.error, seq, publish_ns)
    }

    /// One tick of the constrained law (`seq` is the state its torque answered).
    pub fn mpc(&mut self, stats: &ControllerStats, publish_ns: u64) -> Result<(), String> {
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let channel = match self.mpc {
            Some(id) => id,
            None => match add_channel(writer, cdr::MPC_SCHEMA_NAME, cdr::MPC_SCHEMA, TOPIC_MPC) {
                Ok(id) => *self.mpc.insert(id),
                Err(e) => {
                    let message = io_err(&self.path, "cannot write channel to", e);
                    self.fail(message);
                    return Ok(());
                }
            },
        };
        cdr::encode_mpc(&mut self.buf, stats);
        self.write(5, channel, stats.seq, publish_ns)
    }

    /// Closes the current chunk and pushes it to the file, at most every [`FLUSH_INTERVAL`].
    pub fn flush_if_due(&mut self) -> Result<(), String> {
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        if self.last_flush.elapsed() >= FLUSH_INTERVAL {
            self.last_flush = Instant::now();
            if let Err(e) = writer.flush() {
                let message = io_err(&self.path, "cannot flush", e);
                self.fail(message);
            }
        }
        Ok(())
    }

    /// Writes the summary (and with it the index): the file is complete after this.
    pub fn finish(mut self, metadata: BTreeMap<String, String>) -> Result<PathBuf, String> {
        if let Some(failure) = self.failure.take() {
            return Err(failure);
        }
        let Some(writer) = self.writer.as_mut() else {
            return Ok(self.path);
        };
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "armrt.report".into(),
                metadata,
            })
            .map_err(|e| io_err(&self.path, "cannot write metadata to", e))?;
        writer
            .finish()
            .map_err(|e| io_err(&self.path, "cannot finish", e))?;
        Ok(self.path)
    }
}
