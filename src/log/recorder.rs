//! MCAP recording: one channel per sample stream, ROS 2 CDR with ros2msg schemas, log time = simulated
//! time of the tick, wall (CLOCK_MONOTONIC) stamps kept inside the messages and as publish time.
//! The supervisor records with it; it lives here so the benchmark can time it alone (examples/recorder_rate.rs).

use super::cdr::{
    ArmFrames, JointError, PeerEvent, RobotDescription, Setpoint, Steering, TickTiming,
    TimingSummary,
};
use super::codec::Codec;
use super::format::{Channel, Logged, ALWAYS, CHANNELS, JOINT_STATE};
use super::mcap_writer::McapWriter;
use crate::math::urdf::{self, ArmGeometry};
use crate::protocol::{ControllerStats, StateSample, TorqueSample};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The file's write buffer: one write syscall per this many bytes. With std's 8 KiB the raw mcap writer
/// managed 2.7 against 3.6 M messages/s uncompressed (a variant of examples/recorder_rate.rs, 2026-12-22).
pub const WRITE_BUFFER: usize = 1 << 20;

/// How the log is cut into MCAP chunks: a chunk is what is compressed at once, one entry of the file's
/// index (which the writer keeps in memory until the file is finished), and what a SIGKILLed supervisor
/// loses at most (only closed chunks are on disk).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chunking {
    pub codec: Codec,
    /// A chunk is closed once its messages add up to this many bytes (before compression)…
    pub max_bytes: u64,
    /// …and all open data is closed into a chunk and written at least this often (a chunk closed by size
    /// in between does not reset it), which bounds what a SIGKILL loses.
    pub max_age: Duration,
}

impl Default for Chunking {
    /// 4 MiB chunks (the MCAP study's 1–4 MiB) closed at least every 5 s: one index entry (≈ 290 B of the
    /// writer's memory) per 4 MiB of log or 5 s, where 100 ms chunks grew the supervisor by 172 kB a minute.
    fn default() -> Self {
        Self {
            codec: Codec::Zstd,
            max_bytes: 4 << 20,
            max_age: Duration::from_secs(5),
        }
    }
}

/// When a log file is closed and the next one begun (like rosbag2's max-bag-size and max-bag-duration).
/// Each file is a complete MCAP on its own: channels, the run's metadata, the reference in effect, a summary.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Split {
    /// Once the file's messages add up to this many bytes (records as written, before chunk compression,
    /// so the file itself is no larger).
    pub max_bytes: Option<u64>,
    /// Once the file spans this much log (simulated) time.
    pub max_log_ns: Option<u64>,
}

impl Split {
    pub fn is_on(&self) -> bool {
        self.max_bytes.is_some() || self.max_log_ns.is_some()
    }
}

/// Where every message written also goes as it is written: the supervisor's live view (Foxglove).
pub trait Tap {
    /// One encoded message of `channel`.
    fn log(&self, channel: &Channel, data: &[u8], log_time_ns: u64);
    /// The arm's encoded URDF, which a client that joins later gets first.
    fn set_arm(&self, data: &[u8], log_time_ns: u64);
}

/// A recorder without a live view.
pub enum NoTap {}

impl Tap for NoTap {
    fn log(&self, _: &Channel, _: &[u8], _: u64) {
        match *self {}
    }
    fn set_arm(&self, _: &[u8], _: u64) {
        match *self {}
    }
}

pub struct Recorder<L: Tap = NoTap> {
    /// None when recording is off (`--no-record`, for benchmarks): every write is then a no-op.
    writer: Option<McapWriter<BufWriter<File>>>,
    /// The file being written.
    path: PathBuf,
    /// `<out>/<run>`: files are `<run>.mcap`, or `<run>_0.mcap`, `<run>_1.mcap`, … when split.
    base: PathBuf,
    split: Split,
    chunking: Chunking,
    /// Every file begun, in order.
    files: Vec<PathBuf>,
    /// The run's metadata, written into every file.
    metadata: BTreeMap<String, String>,
    /// Log time of the first message of the current file, and the latest.
    file_first_log_ns: Option<u64>,
    last_log_ns: u64,
    /// Message records written to the current file, bytes.
    file_bytes: u64,
    /// The current file has reached its size or duration: the next state begins the next file.
    roll_due: bool,
    /// Log time of the newest message written, per channel.
    last_log_ns_of: [Option<u64>; CHANNELS.len()],
    /// The reference in effect and its stamp: repeated at the start of every later file.
    setpoint_now: Option<(Setpoint, u64)>,
    period_ns: u64,
    /// MCAP channel id per channel of the table; the constrained law's is added with its first record.
    channel_ids: [Option<u16>; CHANNELS.len()],
    sequence: [u32; CHANNELS.len()],
    buf: Vec<u8>,
    last_flush: Instant,
    /// The first write failure (disk full, file gone): recording stops, the run goes on.
    failure: Option<String>,
    /// The live view: every message written is also streamed to its clients (`--live`).
    live: Option<L>,
    /// The plant's arm, if it described one: `/tf` each state and its URDF on `/robot_description`.
    arm: Option<(ArmGeometry, RobotDescription)>,
}

/// A ros2msg schema and its CDR channel; returns the channel id.
fn add_channel(
    writer: &mut McapWriter<BufWriter<File>>,
    channel: &Channel,
) -> std::io::Result<u16> {
    let schema_id = writer.add_schema(channel.schema_name, "ros2msg", channel.schema.as_bytes())?;
    writer.add_channel(schema_id, channel.topic, "cdr")
}

fn io_err(path: &Path, what: &str, e: impl std::fmt::Display) -> String {
    format!("{what} {}: {e}", path.display())
}

impl<L: Tap> Recorder<L> {
    /// Starts `<base>.mcap` (or `<base>_0.mcap` when `split` is on).
    pub fn create(
        base: &Path,
        period_ns: u64,
        metadata: BTreeMap<String, String>,
        split: Split,
        chunking: Chunking,
    ) -> Result<Self, String> {
        let mut recorder = Self::disabled(period_ns);
        recorder.base = base.to_owned();
        recorder.split = split;
        recorder.chunking = chunking;
        recorder.metadata = metadata;
        let path = recorder.file_path(0);
        recorder.open(path)?;
        Ok(recorder)
    }

    fn file_path(&self, index: usize) -> PathBuf {
        let mut name = self.base.clone().into_os_string();
        if self.split.is_on() {
            name.push(format!("_{index}"));
        }
        name.push(".mcap");
        PathBuf::from(name)
    }

    /// Begins a file: its channels and the run's metadata (with the file's index when split).
    fn open(&mut self, path: PathBuf) -> Result<(), String> {
        let file = File::create(&path).map_err(|e| io_err(&path, "cannot create", e))?;
        let mut writer = McapWriter::new(
            BufWriter::with_capacity(WRITE_BUFFER, file),
            "ros2",
            "armrt",
            self.chunking.codec,
            self.chunking.max_bytes,
        )
        .map_err(|e| io_err(&path, "cannot start MCAP file", e))?;
        self.channel_ids = [None; CHANNELS.len()];
        for channel in &ALWAYS {
            let id = add_channel(&mut writer, channel)
                .map_err(|e| io_err(&path, "cannot write channel to", e))?;
            self.channel_ids[channel.index] = Some(id);
        }
        let mut metadata = self.metadata.clone();
        if self.split.is_on() {
            metadata.insert("file_index".into(), self.files.len().to_string());
        }
        writer
            .write_metadata(super::read::RUN_METADATA, &metadata)
            .map_err(|e| io_err(&path, "cannot write metadata to", e))?;
        // On disk now, channels and metadata: a file that cannot be written is refused before the run.
        writer
            .flush()
            .map_err(|e| io_err(&path, "cannot write to", e))?;
        self.writer = Some(writer);
        self.files.push(path.clone());
        self.path = path;
        self.file_first_log_ns = None;
        self.file_bytes = 0;
        Ok(())
    }

    /// Closes the current file (complete, with its summary) and begins the next, which starts with the
    /// reference in effect. A failure stops recording, as any write failure does.
    fn roll(&mut self) {
        let Some(mut writer) = self.writer.take() else {
            return;
        };
        let next = self.file_path(self.files.len());
        let closing = writer
            .write_metadata(
                "armrt.split",
                &BTreeMap::from([(
                    "next_file".to_owned(),
                    next.file_name()
                        .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
                )]),
            )
            .and_then(|_| writer.finish());
        if let Err(e) = closing {
            let message = io_err(&self.path, "cannot finish", e);
            self.fail(message);
            return;
        }
        if let Err(message) = self.open(next) {
            self.fail(message);
            return;
        }
        // The earliest tick any stream of the new file can start with (the streams of one drain end a few
        // ticks apart): the reference in effect and the arm's URDF are logged there, so that a reader of this
        // file alone knows both throughout.
        let next_tick = self.last_log_ns_of[..3]
            .iter()
            .map(|t| t.map_or(0, |t| t.saturating_add(self.period_ns)))
            .min()
            .unwrap_or(0);
        if let Some((setpoint, stamp_ns)) = self.setpoint_now {
            self.write_at(&setpoint, next_tick, stamp_ns);
        }
        if let Some((arm, description)) = self.arm.take() {
            self.write_at(&description, next_tick, 0);
            self.arm = Some((arm, description));
        }
    }

    /// Every file begun so far.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// A recorder that writes nothing.
    pub fn disabled(period_ns: u64) -> Self {
        Self {
            writer: None,
            path: PathBuf::new(),
            base: PathBuf::new(),
            split: Split::default(),
            chunking: Chunking::default(),
            files: Vec::new(),
            metadata: BTreeMap::new(),
            file_first_log_ns: None,
            last_log_ns: 0,
            file_bytes: 0,
            roll_due: false,
            last_log_ns_of: [None; CHANNELS.len()],
            setpoint_now: None,
            period_ns,
            channel_ids: [None; CHANNELS.len()],
            sequence: [0; CHANNELS.len()],
            buf: Vec::with_capacity(256),
            last_flush: Instant::now(),
            failure: None,
            live: None,
            arm: None,
        }
    }

    /// Streams everything written from now on to the live view's clients too.
    pub fn attach_live(&mut self, live: L) {
        self.live = Some(live);
    }

    pub fn live(&self) -> Option<&L> {
        self.live.as_ref()
    }

    /// The plant's arm: its URDF now (log time 0), its link frames with every state from now on.
    pub fn describe_arm(&mut self, arm: ArmGeometry) {
        let description = RobotDescription {
            data: urdf::urdf(&arm),
        };
        self.write_at(&description, 0, 0);
        if let Some(live) = &self.live {
            // `write_at` left the encoded URDF in the buffer.
            live.set_arm(&self.buf, 0);
        }
        self.arm = Some((arm, description));
    }

    /// The live view, taken out before the log is closed (the caller ends it after the report).
    pub fn take_live(&mut self) -> Option<L> {
        self.live.take()
    }

    /// Stops recording after a write failure and says so at once; the control loop is not affected.
    fn fail(&mut self, message: String) {
        eprintln!("armrt-supervisor: error: {message}; recording stopped, the run goes on");
        self.writer = None;
        self.failure.get_or_insert(message);
    }

    /// Writes one message at the log time of tick `seq`.
    fn write<M: Logged>(&mut self, message: &M, seq: u64, publish_ns: u64) -> Result<(), String> {
        self.write_at(message, seq.saturating_mul(self.period_ns), publish_ns);
        Ok(())
    }

    /// Writes one message at `log_time`; a failure stops recording (see [`Self::fail`]).
    fn write_at<M: Logged>(&mut self, message: &M, log_time: u64, publish_ns: u64) {
        let index = M::CHANNEL.index;
        if self.roll_due && index == JOINT_STATE.index {
            self.roll_due = false;
            self.roll();
        }
        if self.live.is_none() && self.writer.is_none() {
            return;
        }
        message.encode(&mut self.buf);
        if let Some(live) = &self.live {
            live.log(&M::CHANNEL, &self.buf, log_time);
        }
        let Some(writer) = self.writer.as_mut() else {
            return;
        };
        let channel_id = match self.channel_ids[index] {
            Some(id) => id,
            None => match add_channel(writer, &M::CHANNEL) {
                Ok(id) => *self.channel_ids[index].insert(id),
                Err(e) => {
                    let message = io_err(&self.path, "cannot write channel to", e);
                    self.fail(message);
                    return;
                }
            },
        };
        let Some(writer) = self.writer.as_mut() else {
            return;
        };
        self.file_first_log_ns.get_or_insert(log_time);
        self.last_log_ns = self.last_log_ns.max(log_time);
        self.last_log_ns_of[index] = Some(log_time);
        let sequence = self.sequence[index];
        self.sequence[index] = sequence.wrapping_add(1);
        // A message record: opcode, length, channel, sequence, two times, then the data.
        self.file_bytes += 1 + 8 + 2 + 4 + 8 + 8 + self.buf.len() as u64;
        if let Err(e) = writer.write_message(channel_id, sequence, log_time, publish_ns, &self.buf)
        {
            let message = io_err(&self.path, "cannot write to", e);
            self.fail(message);
        }
    }

    /// A state, and the arm's link frames in it.
    pub fn state(&mut self, s: &StateSample) -> Result<(), String> {
        self.write(s, s.seq, s.stamp_ns)?;
        if let Some((arm, _)) = &self.arm {
            let log_time_ns = s.seq.saturating_mul(self.period_ns);
            let frames = ArmFrames {
                log_time_ns,
                frames: urdf::frames(arm, &s.theta),
            };
            self.write_at(&frames, log_time_ns, s.stamp_ns);
        }
        Ok(())
    }

    /// The live timing summary, at the log time of its newest tick.
    pub fn timing(&mut self, summary: &TimingSummary, publish_ns: u64) -> Result<(), String> {
        self.write(summary, summary.seq, publish_ns)
    }

    /// A change asked for during the run, at the log time of the newest tick seen when it was decided (the
    /// tick it applies from is in the message; logging it there, ahead of the run, would move the log's
    /// span and a split file's start).
    pub fn steering(
        &mut self,
        steering: &Steering,
        at_seq: u64,
        publish_ns: u64,
    ) -> Result<(), String> {
        self.write(steering, at_seq, publish_ns)
    }

    /// A peer that joined or left the running run, or was refused, at the log time of the newest tick.
    pub fn peer_event(&mut self, event: &PeerEvent, publish_ns: u64) -> Result<(), String> {
        self.write(event, event.after_tick, publish_ns)
    }

    pub fn torque(&mut self, t: &TorqueSample) -> Result<(), String> {
        self.write(t, t.seq, t.stamp_ns)
    }

    pub fn tick(&mut self, t: &TickTiming) -> Result<(), String> {
        self.write(t, t.seq, t.publish_ns)
    }

    /// A reference change: θd from state `from_seq` on.
    pub fn setpoint(&mut self, setpoint: &Setpoint, publish_ns: u64) -> Result<(), String> {
        self.setpoint_now = Some((*setpoint, publish_ns));
        self.write(setpoint, setpoint.from_seq, publish_ns)
    }

    pub fn error(&mut self, e: &JointError, publish_ns: u64) -> Result<(), String> {
        self.write(e, e.seq, publish_ns)
    }

    /// One tick of the constrained law (`seq` is the state its torque answered).
    pub fn mpc(&mut self, stats: &ControllerStats, publish_ns: u64) -> Result<(), String> {
        self.write(stats, stats.seq, publish_ns)
    }

    /// Closes the current chunk and pushes it to the file every [`Chunking::max_age`]; begins the
    /// next file when the current one has reached its size or duration. Called between drains.
    pub fn flush_if_due(&mut self) -> Result<(), String> {
        if self.writer.is_none() {
            return Ok(());
        }
        let spans = self
            .last_log_ns
            .saturating_sub(self.file_first_log_ns.unwrap_or(u64::MAX));
        if self.split.max_log_ns.is_some_and(|max| spans >= max)
            || self
                .split
                .max_bytes
                .is_some_and(|max| self.file_bytes >= max)
        {
            // The next file begins with the next state: a file is never opened only for the last ticks'
            // torques and reports, which arrive after their states.
            self.roll_due = true;
            return Ok(());
        }
        if self.last_flush.elapsed() >= self.chunking.max_age {
            self.last_flush = Instant::now();
            let flushed = self.writer.as_mut().map_or(Ok(()), |w| w.flush());
            if let Err(e) = flushed {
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
            .write_metadata("armrt.report", &metadata)
            .map_err(|e| io_err(&self.path, "cannot write metadata to", e))?;
        writer
            .finish()
            .map_err(|e| io_err(&self.path, "cannot finish", e))?;
        Ok(self.path)
    }
}
