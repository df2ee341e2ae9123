//! A long run's log split into files by duration or size (like rosbag2's max-bag-duration / max-bag-size):
//! every file complete and readable on its own, every sample in exactly one of them.

use crate::common;

use common::{read_log, set_arg, Log, RunSpec};
use std::path::PathBuf;

fn files_of(spec: &RunSpec) -> Vec<PathBuf> {
    spec.report().mcap_files.iter().map(PathBuf::from).collect()
}

/// The seqs of one stream across the files, in file order.
fn all_seqs(logs: &[Log], seqs: impl Fn(&Log) -> Vec<u64>) -> Vec<u64> {
    logs.iter().flat_map(seqs).collect()
}

#[test]
fn a_log_split_by_duration_holds_every_tick_exactly_once_in_files_complete_on_their_own() {
    let mut spec = RunSpec::new("split-t", "i", "lockstep", 20.0);
    set_arg(&mut spec.supervisor, "--split-duration", "5");
    set_arg(&mut spec.supervisor, "--setpoint", "7:0.3,-0.2");
    spec.run_all().assert_success();
    let files = files_of(&spec);
    assert!(files.len() >= 3, "{files:?}");
    for (i, f) in files.iter().enumerate() {
        assert!(f.ends_with(format!("{}_{i}.mcap", spec.run)), "{f:?}");
    }
    let logs: Vec<Log> = files.iter().map(|f| read_log(f)).collect();
    for (f, log) in files.iter().zip(&logs) {
        assert!(log.has_summary, "{f:?} is complete on its own");
        assert!(!log.states.is_empty(), "{f:?}");
    }
    let expected: Vec<u64> = (0..20_000).collect();
    let tick_seqs = |log: &Log| log.ticks.iter().map(|(_, t)| t.seq).collect::<Vec<_>>();
    let torque_seqs = |log: &Log| log.torques.iter().map(|(_, t)| t.seq).collect::<Vec<_>>();
    let state_seqs = |log: &Log| {
        log.states
            .iter()
            .map(|(t, _)| t / 1_000_000)
            .collect::<Vec<_>>()
    };
    assert_eq!(all_seqs(&logs, state_seqs), expected, "states");
    assert_eq!(all_seqs(&logs, tick_seqs), expected, "tick reports");
    assert_eq!(all_seqs(&logs, torque_seqs), expected, "torques");
    // Each file but the last spans at least the split duration of log time (over all its messages: a drain
    // may take the torques a little further than the states); each starts knowing the reference.
    for log in &logs[..logs.len() - 1] {
        let times: Vec<u64> = log
            .states
            .iter()
            .map(|m| m.0)
            .chain(log.torques.iter().map(|m| m.0))
            .chain(log.ticks.iter().map(|m| m.0))
            .collect();
        let (first, last) = (
            times.iter().min().expect("messages"),
            times.iter().max().expect("messages"),
        );
        assert!(last - first >= 5_000_000_000, "{first}..{last}");
    }
    for i in 1..logs.len() {
        let carried = logs[i]
            .setpoints
            .first()
            .expect("a setpoint in every file")
            .1;
        let in_effect = logs[i - 1].setpoints.last().expect("setpoints").1;
        assert_eq!(
            carried, in_effect,
            "file {i} starts with the reference in effect"
        );
        assert!(
            logs[i].setpoints[0].0 <= logs[i].states[0].0,
            "file {i}: the reference comes first"
        );
    }
    let changes: Vec<[f64; 2]> = logs
        .iter()
        .flat_map(|l| &l.setpoints)
        .map(|s| s.1 .1)
        .collect();
    assert!(
        changes.contains(&[0.3, -0.2]),
        "the change at 7 s is logged: {changes:?}"
    );
}

/// The bytes of a file's message records as the recorder counts them for `--split-size-mb` (opcode,
/// length, channel, sequence, two times, then the data), before chunk compression.
fn message_bytes(path: &std::path::Path) -> u64 {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    mcap::MessageStream::new(&bytes)
        .expect("valid MCAP")
        .map(|m| 1 + 8 + 2 + 4 + 8 + 8 + m.expect("valid message").data.len() as u64)
        .sum()
}

#[test]
fn a_log_split_by_size_keeps_each_file_near_that_size() {
    const SPLIT: u64 = 100_000;
    // The next file begins at the first state after a drain that took the file to SPLIT: at most one drain
    // of a realtime run at 1 kHz over, a few ms of data (a tick's messages are under 1 kB; seen: 1.7 kB
    // over at most).
    const OVER: u64 = 20_000;
    let mut spec = RunSpec::new("split-b", "i", "realtime", 4.0);
    set_arg(&mut spec.supervisor, "--split-size-mb", "0.1");
    spec.run_all().assert_success();
    let files = files_of(&spec);
    assert!(files.len() >= 3, "{files:?}");
    let mut states = 0;
    for (i, f) in files.iter().enumerate() {
        // Every file but the last was closed only once its messages had reached the size, and soon after.
        let messages = message_bytes(f);
        let last = i + 1 == files.len();
        let least = if last { 1 } else { SPLIT };
        assert!(
            (least..=SPLIT + OVER).contains(&messages),
            "{f:?}: {messages} bytes of messages"
        );
        // Compression keeps the file itself no larger than its messages and its records around them.
        let size = std::fs::metadata(f).expect("file").len();
        assert!(size <= SPLIT + OVER, "{f:?}: {size} bytes");
        let log = read_log(f);
        assert!(log.has_summary, "{f:?}");
        // The official Python reader opens a file alone too (the first, the second and the last), with the
        // same count.
        if i <= 1 || last {
            let decoded = common::python_decode(f);
            assert_eq!(
                decoded["topics"]["/joint_state"]["count"],
                log.states.len(),
                "{f:?}"
            );
        }
        states += log.states.len();
    }
    assert_eq!(states, 4000, "every state in one of the files");
}

/// The chunks of a log (uncompressed size, message start and end log time), read record by record.
fn chunks_of(path: &std::path::Path) -> Vec<(u64, u64, u64)> {
    let bytes = std::fs::read(path).expect("read the log");
    mcap::read::LinearReader::new(&bytes)
        .expect("MCAP")
        .filter_map(|record| match record.expect("a record") {
            mcap::records::Record::Chunk { header, .. } => Some((
                header.uncompressed_size,
                header.message_start_time,
                header.message_end_time,
            )),
            _ => None,
        })
        .collect()
}

/// `--chunk-size-mb`: a chunk is closed once it holds that much, so the writer's index (one entry per
/// chunk, kept in memory until the file is finished) grows with the log's size, not per drain.
#[test]
fn a_log_is_cut_into_chunks_of_the_size_asked_for() {
    let mut spec = RunSpec::new("chunk-size", "i", "lockstep", 3.0);
    set_arg(&mut spec.supervisor, "--chunk-size-mb", "0.1");
    spec.run_all().assert_success();
    let chunks = chunks_of(&spec.mcap());
    let total: u64 = chunks.iter().map(|c| c.0).sum();
    // 3000 ticks of about 755 B of records each: some 22 chunks of 0.1 MB, each closed by the first
    // message past its size.
    assert!(
        chunks.len() as u64 >= total / 100_000,
        "{} chunks of {total} B",
        chunks.len()
    );
    for (i, (size, ..)) in chunks.iter().enumerate() {
        assert!(*size <= 100_000 + 4096, "chunk {i}: {size} B");
    }
    // The default size, with the age rule out of the way (a loaded machine may take seconds for the run).
    let mut default = RunSpec::new("chunk-default", "i", "lockstep", 3.0);
    set_arg(&mut default.supervisor, "--chunk-max-age", "3600");
    default.run_all().assert_success();
    // The first chunk holds the file's schemas and channels (the run's metadata record after them closes
    // it); all 3000 ticks fit the second, one default 4 MiB chunk.
    assert_eq!(
        chunks_of(&default.mcap()).len(),
        2,
        "3000 ticks fit one default 4 MiB chunk"
    );
}

/// `--chunk-max-age`: a slow run's chunk is closed once it is that old, so that a killed supervisor
/// loses at most that much.
#[test]
fn a_realtime_log_closes_a_chunk_once_it_is_as_old_as_asked() {
    let mut spec = RunSpec::new("chunk-age", "i", "realtime", 2.0);
    set_arg(&mut spec.supervisor, "--chunk-max-age", "0.25");
    spec.run_all().assert_success();
    let chunks = chunks_of(&spec.mcap());
    // 2 s of 1 kHz (1.5 MB, far below the 4 MiB size) in chunks closed 0.25 s apart by wall time between
    // drains: about 8, fewer only if the supervisor stood still for more than a second.
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
}

/// After its first two chunks the recorder allocates nothing until the summary, with no compression and
/// with zstd (the defaults of lockstep and realtime): no heap churn from chunk to chunk for a long run's
/// memory to grow by (docs/log.md, "Memory"). The lz4 codec allocates its frame context per chunk.
#[test]
fn the_recorder_allocates_nothing_from_chunk_to_chunk_once_its_buffers_have_grown() {
    let run = common::unique_run("rec-alloc");
    let out = common::out_dir(&run);
    let printed = std::process::Command::new(common::bin_dir().join("examples/recorder_rate"))
        .args(["--count-allocations", "--ticks", "40000", "--out"])
        .arg(&out)
        .output()
        .expect("run examples/recorder_rate");
    assert!(
        printed.status.success(),
        "{}",
        String::from_utf8_lossy(&printed.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&printed.stdout).expect("JSON");
    let rows = json["rows"].as_array().expect("rows");
    for row in rows {
        assert_eq!(row["states_read_back"], 40000, "{row}");
        if row["codec"] != "lz4" {
            assert_eq!(row["allocations"], 0, "{row}");
        }
    }
    assert_eq!(rows.len(), 3);
}
