//! armrt diff and scripts/determinism.sh, the determinism tests as tools: on real logs of real runs.

use crate::common;

use common::{bin, bin_dir, repo_root, set_arg, RunSpec};
use std::path::Path;
use std::process::{Command, Output};

fn diff(a: &Path, b: &Path, options: &[&str]) -> Output {
    crate::common::program("armrt diff")
        .arg(a)
        .arg(b)
        .args(options)
        .output()
        .expect("run armrt diff")
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn lockstep(tag: &str, seconds: f64) -> RunSpec {
    let spec = RunSpec::new(tag, "ii", "lockstep", seconds);
    spec.run_all().assert_success();
    spec
}

fn line_of<'a>(text: &'a str, topic: &str) -> &'a str {
    text.lines()
        .find(|l| l.starts_with(topic))
        .unwrap_or_else(|| panic!("no line for {topic}:\n{text}"))
}

#[test]
fn two_lockstep_runs_are_the_same_on_every_channel_and_armrt_diff_exits_0() {
    let (a, b) = (lockstep("diff-a", 1.0), lockstep("diff-b", 1.0));
    let out = diff(&a.mcap(), &b.mcap(), &[]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(0), "{text}");
    for topic in [
        "/joint_state",
        "/armrt/torque",
        "/armrt/tick",
        "/armrt/error",
    ] {
        assert_eq!(
            line_of(&text, topic).split_whitespace().nth(1),
            Some("same")
        );
    }
    assert!(
        line_of(&text, "/joint_state").contains("(1000 messages)"),
        "{text}"
    );
}

#[test]
fn armrt_diff_names_the_first_tick_and_field_where_two_plants_part_and_exits_1() {
    let reference = lockstep("diff-rk4", 1.0);
    let mut euler = RunSpec::new("diff-euler", "ii", "lockstep", 1.0);
    euler.plant_program = Some(bin_dir().join("examples/euler_plant"));
    euler.run_all().assert_success();
    let out = diff(&reference.mcap(), &euler.mcap(), &[]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        line_of(&text, "/joint_state").contains("differs from tick 1 (t = 0.001 s): theta1"),
        "{text}"
    );
    assert!(
        !text.contains("expected:"),
        "no deadline was missed: {text}"
    );
    // Within a tolerance: Euler in 20 sub-steps keeps the tracking error within 1e-3 rad of RK4's over the
    // whole second, while the applied torque parts by more than 1e-3 N·m at tick 55 (both runs lockstep).
    let error = diff(
        &reference.mcap(),
        &euler.mcap(),
        &["--channel", "/armrt/error", "--tolerance", "1e-3"],
    );
    assert_eq!(error.status.code(), Some(0), "{}", stdout(&error));
    let state = stdout(&diff(
        &reference.mcap(),
        &euler.mcap(),
        &["--channel", "/joint_state", "--tolerance", "1e-3"],
    ));
    assert!(
        line_of(&state, "/joint_state")
            .contains("differs from tick 55 (t = 0.055 s): tau_applied1"),
        "{state}"
    );
}

/// Realtime at 20 Hz with a 25 ms deadline (every miss an injected one) against lockstep: the same until
/// the torque for state 12 comes 35 ms late; the plant applies its fallback at tick 13.
#[test]
fn a_difference_that_starts_at_a_deadline_miss_is_called_expected() {
    let mut realtime = RunSpec::new("diff-rt", "ii", "realtime", 2.0);
    let mut locked = RunSpec::new("diff-lock", "ii", "lockstep", 2.0);
    for spec in [&mut realtime, &mut locked] {
        set_arg(&mut spec.plant, "--rate", "20");
    }
    set_arg(&mut realtime.plant, "--deadline-us", "25000");
    realtime
        .controller
        .extend(["--inject-delay".into(), "12:35000".into()]);
    realtime.run_all().assert_success();
    locked.run_all().assert_success();
    let text = stdout(&diff(
        &locked.mcap(),
        &realtime.mcap(),
        &["--channel", "/joint_state"],
    ));
    let line = line_of(&text, "/joint_state");
    assert!(line.contains("differs from tick 13 "), "{text}");
    assert!(
        line.contains("expected: in B the torque for state 12 missed its deadline and tick 13 applied the fallback"),
        "{text}"
    );
}

#[test]
fn armrt_diff_refuses_a_file_that_is_not_an_armrt_log_in_one_line() {
    let a = lockstep("diff-bad", 0.2);
    let out = diff(&a.mcap(), &repo_root().join("Cargo.toml"), &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("Cargo.toml is not a valid armrt MCAP log"),
        "{stderr}"
    );
    let out = diff(&a.mcap(), &a.mcap(), &["--channel", "/nope"]);
    assert_eq!(out.status.code(), Some(2));
}

/// `log` rewritten into `to` with `period_ns` as its run metadata's tick period, and without its last
/// /joint_state message if `drop_last_state`.
fn with_period(log: &Path, to: &Path, period_ns: &str, drop_last_state: bool) {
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
        let mut metadata = mcap::read::metadata(&bytes, index).expect("metadata");
        if let Some(period) = metadata.metadata.get_mut("period_ns") {
            *period = period_ns.to_owned();
        }
        writer.write_metadata(&metadata).expect("write metadata");
    }
    let messages: Vec<_> = mcap::MessageStream::new(&bytes)
        .expect("MCAP")
        .map(|m| m.expect("message"))
        .collect();
    let last_state = messages
        .iter()
        .rposition(|m| m.channel.topic == "/joint_state");
    for (i, message) in messages.iter().enumerate() {
        if !(drop_last_state && Some(i) == last_state) {
            writer.write(message).expect("write");
        }
    }
    writer.finish().expect("finish");
}

#[test]
fn armrt_diff_refuses_a_log_whose_tick_period_is_0_in_one_line() {
    let run = lockstep("diff-period0", 0.2);
    // Two such logs that part at their last state (the first differing tick is a log time divided by the
    // period).
    let (a, b) = (
        run.out.join("period0-a.mcap"),
        run.out.join("period0-b.mcap"),
    );
    with_period(&run.mcap(), &a, "0", false);
    with_period(&run.mcap(), &b, "0", true);
    let out = diff(&a, &b, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains(&format!(
            "armrt diff: error: {} is not a valid armrt MCAP log: its run metadata (armrt.run) gives \
             period_ns \"0\": a tick period is a whole number of ns above 0",
            a.display()
        )),
        "{stderr}"
    );
}

fn determinism(args: &[&str]) -> Output {
    let target = bin_dir().parent().expect("target folder").to_path_buf();
    Command::new("bash")
        .arg(repo_root().join("scripts/determinism.sh"))
        .arg("--no-build")
        .args(args)
        .env("CARGO_TARGET_DIR", target)
        .output()
        .expect("run scripts/determinism.sh")
}

#[test]
fn determinism_sh_finds_the_example_plant_deterministic_but_not_the_reference() {
    let plant = bin_dir().join("examples/euler_plant");
    let plant = plant.to_str().expect("utf-8 path");
    let out = determinism(&["--plant", plant, "--duration", "0.5"]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        text.contains("determinism.sh: deterministic, differs from the reference"),
        "{text}"
    );
}

#[test]
fn determinism_sh_finds_armrt_plant_deterministic_and_equal_to_the_reference() {
    let plant = bin("armrt-plant");
    let out = determinism(&[
        "--plant",
        plant.to_str().expect("utf-8 path"),
        "--duration",
        "0.5",
    ]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(
        text.contains("determinism.sh: deterministic, agrees with the reference"),
        "{text}"
    );
}

#[test]
fn armrt_diff_into_a_pipe_closed_early_ends_without_a_panic() {
    let (a, b) = (lockstep("diff-pipe-a", 0.2), lockstep("diff-pipe-b", 0.2));
    let mut child = crate::common::program("armrt diff")
        .arg(a.mcap())
        .arg(b.mcap())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run armrt diff");
    // The reader goes away before anything is read: every line armrt diff writes meets a closed pipe.
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.is_empty(), "{stderr}");
}
