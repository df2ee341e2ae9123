//! Benchmark: the supervisor's recorder alone (encode + write of armrt's real message mix: per tick a
//! joint state, its `/tf` frames, the torque, the tick report and the tracking error) against the `mcap`
//! crate writing the very same messages pre-encoded, with the same codec and chunking, in the same run.
//! Also times the parts of a message's cost (encoding, the `/tf` frames, writing to memory instead of a
//! file), so the table says where the time goes. Prints one JSON document.
//!
//!   recorder_rate [--ticks N] [--out DIR]
//!   recorder_rate --count-allocations [--ticks N] [--out DIR]
//!
//! With `--count-allocations` it only records the mix once per codec with the default chunking and prints
//! how many heap allocations the recorder made after its first two chunks (its buffers grown), up to the
//! summary: the recorder's claim that a long run's log allocates nothing per message or per chunk.

use armrt::alloc_count::{self, CountingAllocator};
use armrt::cdr::{ArmFrames, JointError, TickTiming};
use armrt::log::codec::Codec;
use armrt::log::format::{Channel, Logged, ALWAYS, JOINT_STATE, TF};
use armrt::log::recorder::{Chunking, Recorder, Split, WRITE_BUFFER};
use armrt::math::urdf::{self, ArmGeometry};
use armrt::protocol::{StateSample, TorqueSample};
use armrt::{Scenario, SimConfig};
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

const PERIOD_NS: u64 = 1_000_000;
/// Messages per tick in the mix: state, /tf, torque, tick report, error.
const PER_TICK: u64 = 5;
/// The supervisor calls `flush_if_due` once per drain; a drain takes about this many ticks at speed.
const TICKS_PER_DRAIN: usize = 64;

/// Counts allocations between [`alloc_count::open_realtime_window`] and its close (this program has one thread).
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// One tick's messages, as the supervisor receives them.
struct Tick {
    state: StateSample,
    torque: TorqueSample,
    report: TickTiming,
    error: JointError,
}

fn mix(ticks: u64) -> Vec<Tick> {
    let scenario = Scenario::preset("i").unwrap_or_else(|| std::process::exit(2));
    let cfg = SimConfig::seed(&scenario, PERIOD_NS as f64 * 1e-9, ticks);
    let t0 = 1_000_000_000_000u64;
    armrt::study::sim::run(&cfg)
        .iter()
        .map(|r| {
            let k = r.tick;
            let stamp = t0 + k * PERIOD_NS + 3_000 + (k * 7919) % 900;
            Tick {
                state: StateSample {
                    seq: k,
                    stamp_ns: stamp,
                    nominal_ns: 0,
                    sim_time: r.time,
                    theta: r.theta.into(),
                    omega: r.omega.into(),
                    tau_applied: r.tau.into(),
                    flags: 0,
                    reserved: 0,
                },
                torque: TorqueSample {
                    seq: k,
                    state_stamp_ns: stamp,
                    receive_ns: stamp + 700,
                    stamp_ns: stamp + 5_100,
                    tau: r.tau.into(),
                    v: r.v.into(),
                    theta_d: [0.5, -0.3],
                    count: k,
                    states_skipped: 0,
                },
                report: TickTiming {
                    seq: k,
                    nominal_ns: 0,
                    wake_ns: stamp - 1_200,
                    publish_ns: stamp,
                    wake_latency_ns: 0,
                    sense_to_actuate_ns: 5_100,
                    outcome: 0,
                    tau_applied: r.tau.into(),
                    flags: 0,
                },
                error: JointError {
                    seq: k,
                    error: [0.5 - r.theta[0], -0.3 - r.theta[1]],
                },
            }
        })
        .collect()
}

/// armrt's recorder, as the supervisor drives it.
fn recorder(ticks: &[Tick], base: &Path, chunking: Chunking) -> Result<f64, String> {
    recorder_counting(ticks, base, chunking, None).map(|(seconds, _)| seconds)
}

/// The recorder; with `count_from` also the allocations it makes from that tick on until the summary
/// (allocator calls, heap or the counting allocator's pool).
fn recorder_counting(
    ticks: &[Tick],
    base: &Path,
    chunking: Chunking,
    count_from: Option<usize>,
) -> Result<(f64, u64), String> {
    let began = Instant::now();
    let mut recorder: Recorder =
        Recorder::create(base, PERIOD_NS, BTreeMap::new(), Split::default(), chunking)?;
    recorder.describe_arm(ArmGeometry::seed());
    let mut window = None;
    for (i, drain) in ticks.chunks(TICKS_PER_DRAIN).enumerate() {
        if count_from.is_some_and(|from| i * TICKS_PER_DRAIN >= from) && window.is_none() {
            window = Some(alloc_count::open_realtime_window());
        }
        for t in drain {
            recorder.tick(&t.report)?;
            recorder.state(&t.state)?;
            recorder.error(&t.error, t.torque.stamp_ns)?;
            recorder.torque(&t.torque)?;
        }
        recorder.flush_if_due()?;
    }
    let allocations = window.map_or(0, |w| {
        let counts = w.close();
        counts.heap + counts.pool
    });
    recorder.finish(BTreeMap::new())?;
    Ok((began.elapsed().as_secs_f64(), allocations))
}

/// `--count-allocations`: each codec once, default chunking, counting after the first two chunks.
fn count_allocations(ticks: &[Tick], out: &Path) -> Result<serde_json::Value, String> {
    let defaults = Chunking::default();
    let record_bytes_per_tick = 760;
    let from = (2 * defaults.max_bytes as usize).div_ceil(record_bytes_per_tick);
    if ticks.len() < from * 2 {
        return Err(format!(
            "--count-allocations needs at least {} ticks",
            from * 2
        ));
    }
    let mut rows = Vec::new();
    for codec in [Codec::None, Codec::Lz4, Codec::Zstd] {
        let base = out.join(format!("allocations-{}", codec.name()));
        let chunking = Chunking { codec, ..defaults };
        let (_, allocations) = recorder_counting(ticks, &base, chunking, Some(from))?;
        let log = armrt::log::read::read(&base.with_extension("mcap"))?;
        let _ = std::fs::remove_file(base.with_extension("mcap"));
        rows.push(serde_json::json!({
            "codec": codec.name(),
            "counted_from_tick": from,
            "ticks": ticks.len(),
            "allocations": allocations,
            "states_read_back": log.states.len(),
        }));
    }
    Ok(serde_json::json!({ "rows": rows }))
}

/// The same messages, encoded beforehand into one buffer: (channel index, log time, publish time, range).
struct Encoded {
    data: Vec<u8>,
    messages: Vec<(usize, u64, u64, std::ops::Range<usize>)>,
}

fn encode_all(ticks: &[Tick]) -> Encoded {
    let arm = ArmGeometry::seed();
    let mut out = Encoded {
        data: Vec::new(),
        messages: Vec::with_capacity(ticks.len() * PER_TICK as usize),
    };
    let mut buf = Vec::with_capacity(1024);
    let push = |out: &mut Encoded, channel: &Channel, buf: &[u8], log: u64, publish: u64| {
        let start = out.data.len();
        out.data.extend_from_slice(buf);
        out.messages
            .push((channel.index, log, publish, start..out.data.len()));
    };
    for t in ticks {
        let log = t.state.seq * PERIOD_NS;
        t.report.encode(&mut buf);
        push(
            &mut out,
            &TickTiming::CHANNEL,
            &buf,
            log,
            t.report.publish_ns,
        );
        t.state.encode(&mut buf);
        push(&mut out, &JOINT_STATE, &buf, log, t.state.stamp_ns);
        let frames = ArmFrames {
            log_time_ns: log,
            frames: urdf::frames(&arm, &t.state.theta),
        };
        frames.encode(&mut buf);
        push(&mut out, &TF, &buf, log, t.state.stamp_ns);
        t.error.encode(&mut buf);
        push(&mut out, &JointError::CHANNEL, &buf, log, t.torque.stamp_ns);
        t.torque.encode(&mut buf);
        push(
            &mut out,
            &TorqueSample::CHANNEL,
            &buf,
            log,
            t.torque.stamp_ns,
        );
    }
    out
}

/// The `mcap` crate alone: the pre-encoded messages, same channels, codec, chunk size, flush rule and
/// write buffer as the recorder's.
fn raw<W: Write + Seek>(encoded: &Encoded, sink: W, chunking: Chunking) -> Result<f64, String> {
    let began = Instant::now();
    let err = |e: mcap::McapError| e.to_string();
    let mut writer = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(chunking.codec.mcap())
        .chunk_size(Some(chunking.max_bytes))
        .compression_threads(0)
        .create(sink)
        .map_err(err)?;
    let mut ids = [0u16; armrt::log::format::CHANNELS.len()];
    for channel in ALWAYS.iter().chain([&TF]) {
        let schema = writer
            .add_schema(channel.schema_name, "ros2msg", channel.schema.as_bytes())
            .map_err(err)?;
        ids[channel.index] = writer
            .add_channel(schema, channel.topic, "cdr", &BTreeMap::new())
            .map_err(err)?;
    }
    let mut sequence = [0u32; armrt::log::format::CHANNELS.len()];
    let mut last_flush = Instant::now();
    for drain in encoded.messages.chunks(TICKS_PER_DRAIN * PER_TICK as usize) {
        for (index, log_time, publish_time, range) in drain {
            let header = mcap::records::MessageHeader {
                channel_id: ids[*index],
                sequence: sequence[*index],
                log_time: *log_time,
                publish_time: *publish_time,
            };
            sequence[*index] = sequence[*index].wrapping_add(1);
            writer
                .write_to_known_channel(&header, &encoded.data[range.clone()])
                .map_err(err)?;
        }
        if last_flush.elapsed() >= chunking.max_age {
            last_flush = Instant::now();
            writer.flush().map_err(err)?;
        }
    }
    writer.finish().map_err(err)?;
    Ok(began.elapsed().as_secs_f64())
}

/// Encoding alone: every message of every tick into one reused buffer (what the recorder does before
/// each write); with `tf_only`, only the `/tf` frames (computing the transforms and encoding them).
fn encode_only(ticks: &[Tick], tf_only: bool) -> f64 {
    let arm = ArmGeometry::seed();
    let mut buf = Vec::with_capacity(1024);
    let mut bytes = 0usize;
    let began = Instant::now();
    for t in ticks {
        let log = t.state.seq * PERIOD_NS;
        ArmFrames {
            log_time_ns: log,
            frames: urdf::frames(&arm, &t.state.theta),
        }
        .encode(&mut buf);
        bytes += buf.len();
        if tf_only {
            continue;
        }
        t.report.encode(&mut buf);
        bytes += buf.len();
        t.state.encode(&mut buf);
        bytes += buf.len();
        t.error.encode(&mut buf);
        bytes += buf.len();
        t.torque.encode(&mut buf);
        bytes += buf.len();
    }
    std::hint::black_box(bytes);
    began.elapsed().as_secs_f64()
}

fn best_of<F: FnMut() -> Result<f64, String>>(repeats: usize, mut f: F) -> Result<f64, String> {
    let mut best = f64::INFINITY;
    for _ in 0..repeats {
        best = best.min(f()?);
    }
    Ok(best)
}

fn main() {
    if let Err(e) = run() {
        eprintln!("recorder_rate: error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let mut ticks_n: u64 = 100_000;
    let mut out = PathBuf::from("target/bench/recorder");
    let mut allocations_only = false;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        if arg == "--count-allocations" {
            allocations_only = true;
            continue;
        }
        let value = args.next().ok_or_else(|| format!("{arg} needs a value"))?;
        match arg.as_str() {
            "--ticks" => ticks_n = value.parse().map_err(|e| format!("--ticks {value}: {e}"))?,
            "--out" => out = PathBuf::from(value),
            _ => return Err(format!("unknown option {arg}")),
        }
    }
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let ticks = mix(ticks_n);
    if allocations_only {
        let json = count_allocations(&ticks, &out)?;
        println!("{json}");
        return Ok(());
    }
    let encoded = encode_all(&ticks);
    let messages = encoded.messages.len() as f64;
    // Message records as written: opcode, length, channel, sequence, two times, then the data.
    let record_bytes = encoded.data.len() as f64 + messages * (1.0 + 8.0 + 2.0 + 4.0 + 8.0 + 8.0);
    let repeats = 3;

    let encode_s = best_of(repeats, || Ok(encode_only(&ticks, false)))?;
    let tf_s = best_of(repeats, || Ok(encode_only(&ticks, true)))?;
    let mut rows = Vec::new();
    let defaults = Chunking::default();
    for codec in [Codec::None, Codec::Lz4, Codec::Zstd] {
        for max_bytes in [256 * 1024, 1024 * 1024, 4 * 1024 * 1024] {
            {
                let max_age = defaults.max_age;
                let chunking = Chunking {
                    codec,
                    max_bytes,
                    max_age,
                };
                let tag = format!(
                    "{}-{}k-{}ms",
                    codec.name(),
                    max_bytes / 1024,
                    max_age.as_millis()
                );
                let base = out.join(format!("recorder-{tag}"));
                let rec_s = best_of(repeats, || recorder(&ticks, &base, chunking))?;
                let file_bytes = std::fs::metadata(base.with_extension("mcap"))
                    .map_err(|e| e.to_string())?
                    .len();
                let raw_path = out.join(format!("raw-{tag}.mcap"));
                let raw_s = best_of(repeats, || {
                    let file = std::fs::File::create(&raw_path).map_err(|e| e.to_string())?;
                    raw(
                        &encoded,
                        std::io::BufWriter::with_capacity(WRITE_BUFFER, file),
                        chunking,
                    )
                })?;
                let memory_s = best_of(repeats, || {
                    let sink = std::io::Cursor::new(Vec::with_capacity(
                        encoded.data.len() * 2 + (64 << 20),
                    ));
                    raw(&encoded, sink, chunking)
                })?;
                let _ = std::fs::remove_file(base.with_extension("mcap"));
                let _ = std::fs::remove_file(&raw_path);
                rows.push(serde_json::json!({
                    "codec": codec.name(),
                    "chunk_bytes": max_bytes,
                    "chunk_max_age_s": max_age.as_secs_f64(),
                    "recorder_msgs_per_s": messages / rec_s,
                    "recorder_mb_per_s": record_bytes / rec_s / 1e6,
                    "raw_msgs_per_s": messages / raw_s,
                    "raw_mb_per_s": record_bytes / raw_s / 1e6,
                    "raw_to_memory_msgs_per_s": messages / memory_s,
                    "recorder_over_raw": raw_s / rec_s,
                    "file_bytes": file_bytes,
                    "ns_per_msg": {
                        "recorder": rec_s / messages * 1e9,
                        "raw": raw_s / messages * 1e9,
                        "raw_to_memory": memory_s / messages * 1e9,
                    },
                }));
            }
        }
    }
    let json = serde_json::json!({
        "ticks": ticks_n,
        "messages": messages,
        "record_bytes": record_bytes,
        "bytes_per_tick": record_bytes / ticks_n as f64,
        "encode_ns_per_msg": encode_s / messages * 1e9,
        "tf_ns_per_tick": tf_s / ticks_n as f64 * 1e9,
        "rows": rows,
    });
    println!(
        "{}",
        serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?
    );
    Ok(())
}
