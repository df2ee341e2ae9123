//! armrt replay: a controller regression-tested on recorded runs, with real processes over iceoryx2 and
//! real logs read back.

use crate::common;

use common::{bin, bin_dir, read_log, RunSpec};
use std::path::{Path, PathBuf};
use std::process::Output;

/// armrt replay of `log` into `controller` (a command line).
fn replay(log: &Path, controller: &str, options: &[&str]) -> (Output, PathBuf) {
    common::replay(log, Some(controller), options)
}

fn armrt_controller() -> String {
    bin("armrt-controller").display().to_string()
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn line_of<'a>(text: &'a str, start: &str) -> &'a str {
    text.lines()
        .find(|l| l.starts_with(start))
        .unwrap_or_else(|| panic!("no line starting {start:?}:\n{text}"))
}

fn lockstep(tag: &str, seconds: f64) -> RunSpec {
    let spec = RunSpec::new(tag, "ii", "lockstep", seconds);
    spec.run_all().assert_success();
    spec
}

#[test]
fn a_lockstep_log_replays_bit_for_bit_and_armrt_diff_finds_the_replay_log_the_same() {
    let recorded = lockstep("replay-lockstep", 1.0);
    let (out, replay_log) = replay(&recorded.mcap(), &armrt_controller(), &[]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(0), "{text}{}", stderr(&out));
    assert!(
        text.contains("compared 1000 ticks: 1000 equal, 0 differ (bit for bit); max |Δτ| 0 N·m"),
        "{text}"
    );
    for quantity in ["tau ", "v ", "theta_d "] {
        assert!(
            line_of(&text, quantity).contains("same (1000 ticks)"),
            "{text}"
        );
    }
    let diff = crate::common::program("armrt diff")
        .arg(recorded.mcap())
        .arg(&replay_log)
        .output()
        .expect("run armrt diff");
    assert_eq!(diff.status.code(), Some(0), "{}", stdout(&diff));
}

#[test]
fn the_controllers_loop_makes_no_heap_allocation_under_replay() {
    let recorded = lockstep("replay-alloc", 0.5);
    let controller = format!("{} --report-allocations", armrt_controller());
    let (out, _) = replay(&recorded.mcap(), &controller, &[]);
    let (text, err) = (stdout(&out), stderr(&out));
    assert_eq!(out.status.code(), Some(0), "{text}{err}");
    let report = line_of(&err, "armrt-controller: ");
    assert!(
        report.starts_with("armrt-controller: 0 heap allocations in the answer loop"),
        "{err}"
    );
    assert!(report.contains("500 samples published"), "{report}");
}

#[test]
fn the_replay_says_its_pace_in_ticks_per_second() {
    let recorded = lockstep("replay-pace", 0.3);
    let (out, _) = replay(&recorded.mcap(), &armrt_controller(), &[]);
    let text = stdout(&out);
    let line = line_of(&text, "replayed 300 ticks in ");
    let rate: f64 = line
        .rsplit(": ")
        .next()
        .and_then(|r| r.split_whitespace().next())
        .and_then(|r| r.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(rate > 0.0, "{line}");
}

#[test]
fn the_replay_reports_the_controllers_compute_time_under_the_recorded_inputs() {
    let recorded = lockstep("replay-compute", 0.3);
    let (out, _) = replay(&recorded.mcap(), &armrt_controller(), &[]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(0), "{text}");
    for line in ["compute (replay):", "compute (recorded):"] {
        let line = line_of(&text, line);
        let figures: Vec<f64> = ["p50 ", "p99 ", "max "]
            .iter()
            .map(|k| {
                let at = line.find(k).unwrap_or_else(|| panic!("{k} in {line}")) + k.len();
                line[at..]
                    .split_whitespace()
                    .next()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or_else(|| panic!("a figure after {k} in {line}"))
            })
            .collect();
        assert!(
            figures[0] <= figures[1] && figures[1] <= figures[2],
            "{line}"
        );
        assert!(line.ends_with("(300 torques)"), "{line}");
    }
}

#[test]
fn a_realtime_log_with_misses_replays_bit_for_bit_on_the_states_its_controller_answered() {
    // A 3.5 ms stall at state 500 of a 1 kHz run: the torque misses, and the states queued meanwhile are
    // skipped by the newest-state rule; the replay feeds exactly the states that were answered.
    let mut recorded = RunSpec::new("replay-realtime", "i", "realtime", 1.0);
    recorded
        .controller
        .extend(["--inject-delay".into(), "500:3500".into()]);
    recorded.run_all().assert_success();
    let log = read_log(&recorded.mcap());
    let skipped = log.torques.last().expect("torques").1.states_skipped;
    assert!(skipped > 0, "the stall made the controller skip states");
    let answered = log.torques.len();
    let (out, _) = replay(&recorded.mcap(), &armrt_controller(), &[]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(0), "{text}{}", stderr(&out));
    assert!(
        text.contains(&format!(
            "{answered} torques replayed, the {skipped} states the recorded controller skipped skipped again"
        )),
        "{text}"
    );
    assert!(
        text.contains(&format!("compared {answered} ticks: {answered} equal")),
        "{text}"
    );
}

#[test]
fn a_controller_given_other_gains_differs_from_the_first_tick_and_exits_1() {
    let recorded = lockstep("replay-omega", 0.3);
    let (out, _) = replay(
        &recorded.mcap(),
        &format!("{} --omega0 5", armrt_controller()),
        &[],
    );
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        line_of(&text, "tau ").contains("differs from tick 0 (t = 0.000 s): tau1"),
        "{text}"
    );
    assert!(line_of(&text, "theta_d ").contains("same"), "{text}");
    // Within a tolerance larger than any torque of the run they agree.
    let (out, _) = replay(
        &recorded.mcap(),
        &format!("{} --omega0 5", armrt_controller()),
        &["--tolerance", "1e6"],
    );
    assert_eq!(out.status.code(), Some(0), "{}", stdout(&out));
}

#[test]
fn a_retune_given_to_the_replay_makes_it_differ_exactly_from_that_tick() {
    let recorded = lockstep("replay-retune", 1.0);
    let (out, _) = replay(
        &recorded.mcap(),
        &armrt_controller(),
        &["--gains", "400:30,12,30"],
    );
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        line_of(&text, "tau ").contains("differs from tick 400 (t = 0.400 s)"),
        "{text}"
    );
    assert!(text.contains("400 equal, 600 differ"), "{text}");
}

#[test]
fn another_law_is_refused_unless_allow_different_and_then_differs_from_the_first_tick() {
    let recorded = lockstep("replay-pd", 0.3);
    let pd = bin_dir()
        .join("examples/pd_controller")
        .display()
        .to_string();
    let (out, _) = replay(&recorded.mcap(), &pd, &[]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("armrt replay: error: the controller differs from the recorded one"),
        "{err}"
    );
    let (out, _) = replay(&recorded.mcap(), &pd, &["--allow-different"]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        line_of(&text, "tau ").contains("differs from tick 0"),
        "{text}"
    );
}

/// `log` rewritten into `to` without its messages on `topic`.
fn without(log: &Path, to: &Path, topic: &str) {
    let bytes = std::fs::read(log).expect("read the log");
    let summary = mcap::Summary::read(&bytes)
        .expect("MCAP")
        .expect("a complete log");
    let file = std::fs::File::create(to).expect("create");
    let mut writer = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(file))
        .expect("start the file");
    for index in &summary.metadata_indexes {
        let metadata = mcap::read::metadata(&bytes, index).expect("metadata");
        writer.write_metadata(&metadata).expect("write metadata");
    }
    for message in mcap::MessageStream::new(&bytes).expect("MCAP") {
        let message = message.expect("message");
        if message.channel.topic != topic {
            writer.write(&message).expect("write");
        }
    }
    writer.finish().expect("finish");
}

fn assert_refused(out: &Output, code: i32, needle: &str) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains(needle), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_log_without_torques_is_refused_in_one_line() {
    let recorded = lockstep("replay-notorque", 0.2);
    let stripped = recorded.out.join("no-torques.mcap");
    without(&recorded.mcap(), &stripped, "/armrt/torque");
    let (out, _) = replay(&stripped, &armrt_controller(), &[]);
    assert_refused(
        &out,
        2,
        "holds no torques (/armrt/torque): no controller answered in that run",
    );
}

#[test]
fn a_log_cut_before_its_first_torque_is_refused_in_one_line() {
    let recorded = lockstep("replay-cut", 0.2);
    let bytes = std::fs::read(recorded.mcap()).expect("read the log");
    let summary = mcap::Summary::read(&bytes)
        .expect("MCAP")
        .expect("a complete log");
    let torque_channel = summary
        .channels
        .values()
        .find(|c| c.topic == "/armrt/torque")
        .expect("a torque channel")
        .id;
    // Cut inside the first chunk that holds a torque: what comes before it has none.
    let chunk = summary
        .chunk_indexes
        .iter()
        .find(|c| c.message_index_offsets.contains_key(&torque_channel))
        .expect("a chunk with torques");
    let cut = recorded.out.join("cut.mcap");
    std::fs::write(&cut, &bytes[..chunk.chunk_start_offset as usize + 20]).expect("write");
    let (out, _) = replay(&cut, &armrt_controller(), &[]);
    assert_refused(&out, 2, "is cut short before its first torque");
}

#[test]
fn a_controller_that_cannot_start_and_a_file_that_is_no_log_are_named_as_such() {
    let recorded = lockstep("replay-badcmd", 0.2);
    let (out, _) = replay(&recorded.mcap(), "/nonexistent/controller", &[]);
    // The shell says what it could not start (the controller's output is the replay's), then the replay.
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(
        err.trim().lines().last(),
        Some(
            "armrt replay: error: the controller exited with status 127 before it said hello: it refused \
             its arguments or could not be started"
        ),
        "{err}"
    );
    let (out, _) = replay(
        &common::repo_root().join("Cargo.toml"),
        &armrt_controller(),
        &[],
    );
    assert_refused(&out, 4, "Cargo.toml is not a valid armrt MCAP log");
    let (out, _) = replay(
        &recorded.mcap(),
        &armrt_controller(),
        &["--gains", "10:1,2"],
    );
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}
