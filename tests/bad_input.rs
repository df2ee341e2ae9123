//! Invalid options are refused before anything starts: exit status 2 and one line naming the option.

use crate::common;

use common::refused;
use std::path::Path;

#[test]
fn plant_refuses_a_negative_mass() {
    refused("armrt-plant", &["--run", "bad", "--m2", "-1"], "m2 = -1");
}

#[test]
fn plant_refuses_a_deadline_longer_than_the_period() {
    refused(
        "armrt-plant",
        &["--run", "bad", "--rate", "1000", "--deadline-us", "1500"],
        "--deadline-us 1500",
    );
}

#[test]
fn plant_refuses_a_zero_or_unrepresentable_rate() {
    refused("armrt-plant", &["--run", "bad", "--rate", "0"], "--rate 0");
    refused(
        "armrt-plant",
        &["--run", "bad", "--rate", "2e6"],
        "0.1 Hz to 1 MHz",
    );
    refused(
        "armrt-plant",
        &["--run", "bad", "--rate", "nan"],
        "positive finite",
    );
}

#[test]
fn unknown_scenario_is_refused_listing_the_presets() {
    refused(
        "armrt-plant",
        &["--run", "bad", "--scenario", "iii"],
        "i, ii",
    );
}

#[test]
fn run_name_with_a_path_separator_is_refused() {
    refused(
        "armrt-supervisor",
        &["--run", "../etc"],
        "no path separators",
    );
}

#[test]
fn controller_refuses_zeta_below_one_over_sqrt2() {
    refused(
        "armrt-controller",
        &["--run", "bad", "--zeta", "0.7"],
        "1/sqrt(2)",
    );
}

#[test]
fn controller_refuses_a_malformed_reference() {
    refused(
        "armrt-controller",
        &["--run", "bad", "--theta-d", "1.0"],
        "two comma-separated numbers",
    );
}

#[test]
fn supervisor_refuses_a_non_positive_duration() {
    refused(
        "armrt-supervisor",
        &["--run", "bad", "--duration", "0"],
        "--duration 0",
    );
}

/// (program, arguments, what the message must name). Each must exit 2 before anything starts.
const BAD_INPUTS: &[(&str, &[&str], &str)] = &[
    ("armrt-plant", &["--run", "b", "--m1", "0"], "m1 = 0"),
    ("armrt-plant", &["--run", "b", "--l2", "nan"], "l2 = NaN"),
    ("armrt-plant", &["--run", "b", "--g", "-9.81"], "g = -9.81"),
    (
        "armrt-plant",
        &["--run", "b", "--rate", "-1000"],
        "--rate -1000",
    ),
    (
        "armrt-plant",
        &["--run", "b", "--rate", "inf"],
        "--rate inf",
    ),
    (
        "armrt-plant",
        &["--run", "b", "--deadline-us", "0"],
        "--deadline-us 0",
    ),
    (
        "armrt-plant",
        &["--run", "b", "--theta0", "1,2,3"],
        "two comma-separated numbers",
    ),
    (
        "armrt-plant",
        &["--run", "b", "--theta0", "1,inf"],
        "not a finite number",
    ),
    ("armrt-plant", &["--run", "b", "--mode", "fast"], "--mode"),
    (
        "armrt-plant",
        &["--run", "b", "--fallback", "brake"],
        "--fallback",
    ),
    (
        "armrt-plant",
        &["--run", "b", "--safe-damping", "0"],
        "--safe-damping 0",
    ),
    ("armrt-plant", &["--run", "a b"], "no path separators"),
    (
        "armrt-plant",
        &["--run", "b", "--peer-timeout", "0"],
        "--peer-timeout 0",
    ),
    (
        "armrt-controller",
        &["--run", "b", "--omega0", "0"],
        "omega0 = 0",
    ),
    (
        "armrt-controller",
        &["--run", "b", "--zeta", "nan"],
        "zeta = NaN",
    ),
    (
        "armrt-controller",
        &["--run", "b", "--gains", "16,-1"],
        "k2 = -1",
    ),
    ("armrt-controller", &["--run", "b", "--m2", "-3"], "m2 = -3"),
    (
        "armrt-controller",
        &["--run", "b", "--inject-delay", "5"],
        "SEQ:US",
    ),
    (
        "armrt-controller",
        &["--run", "b", "--scenario", "x"],
        "unknown scenario",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--duration", "-1"],
        "--duration -1",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--setpoint", "x:1,2"],
        "not a time",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--setpoint", "1.0"],
        "T:θ1d,θ2d",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--out", "/proc/armrt-cannot"],
        "cannot create output folder",
    ),
    (
        "armrt-supervisor",
        &["--run", "/etc/passwd"],
        "no path separators",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--max-misses", "many"],
        "--max-misses",
    ),
    (
        "armrt-plant",
        &["--run", "b", "--l1", "1e200"],
        "l1 = 1e200 is outside",
    ),
    (
        "armrt-controller",
        &["--run", "b", "--m2", "1e-9"],
        "m2 = 1e-9 is outside",
    ),
    (
        "armrt-plant",
        &["--run", "b", "--g", "2000"],
        "g = 2e3 is outside",
    ),
    (
        "armrt-controller",
        &[
            "--run",
            "b",
            "--trajectory",
            "min-jerk",
            "--move-duration",
            "1e-300",
        ],
        "at least 0.001 s",
    ),
    (
        "armrt-controller",
        &[
            "--run",
            "b",
            "--trajectory",
            "sine",
            "--sine-period",
            "1e-300",
        ],
        "at least 0.001 s",
    ),
    (
        "armrt-plant",
        &["--run", "b", "--deadline-us", "0.0004"],
        "--deadline-us 0.0004",
    ),
    (
        "armrt-controller",
        &["--run", "b", "--omega0", "1e300"],
        "k1 = inf",
    ),
    (
        "armrt-controller",
        &["--run", "b", "--zeta", "1e200"],
        "gain k1 = 0",
    ),
    (
        "armrt-controller",
        &[
            "--run",
            "b",
            "--law",
            "constrained",
            "--torque-limit",
            "50,50",
            "--gains",
            "1e200,1e50",
        ],
        "Hessian singular or overflow",
    ),
    (
        "armrt-controller",
        &[
            "--run",
            "b",
            "--law",
            "constrained",
            "--torque-limit",
            "50,50",
            "--gains",
            "1e-200,1e-100",
        ],
        "Hessian singular or overflow",
    ),
    (
        "armrt-controller",
        &[
            "--run",
            "b",
            "--law",
            "constrained",
            "--solve-budget-us",
            "0",
        ],
        "--solve-budget-us 0",
    ),
    (
        "armrt-controller",
        &[
            "--run",
            "b",
            "--law",
            "constrained",
            "--solve-budget-us",
            "1e30",
        ],
        "--solve-budget-us 1000000000000000000000000000000",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--duration", "1e300"],
        "at most 1e8",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--duration", "2", "--setpoint", "5:0.1,0.1"],
        "--setpoint at 5 s is not inside the run",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--chunk-size-mb", "0"],
        "--chunk-size-mb 0 must be a number of MB from 0.004 to 1000",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--chunk-max-age", "NaN"],
        "--chunk-max-age NaN must be a number of seconds",
    ),
    (
        "armrt-supervisor",
        &["--run", "b", "--log-compression", "gzip"],
        "possible values: auto, none, lz4, zstd",
    ),
];

#[test]
fn supervisor_refuses_itself_as_a_remote_peer() {
    refused(
        "armrt-supervisor",
        &["--run", "bad", "--remote", "supervisor"],
        "--remote supervisor: the supervisor is this process",
    );
}

#[test]
fn a_table_of_bad_inputs_is_refused_with_a_message_naming_the_problem() {
    assert!(BAD_INPUTS.len() >= 20);
    for (binary, args, needle) in BAD_INPUTS {
        refused(binary, args, needle);
    }
}

#[test]
fn run_script_refuses_an_unknown_option_and_passes_bad_values_on_to_be_refused() {
    common::bin_dir();
    let began = std::time::Instant::now();
    for (args, needle) in [
        (&["--speed", "3"][..], "unexpected argument '--speed'"),
        (&["--rate", "0", "--no-plot"][..], "--rate 0"),
        (&["--scenario", "iii", "--no-plot"][..], "unknown scenario"),
        (&["--duration", "-1", "--no-plot"][..], "--duration -1"),
        (&["--controller-args", "--zeta 0.1"][..], "damping ratio"),
    ] {
        let out = common::run_script(args).output().expect("run.sh");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "run.sh {args:?}: {stderr}");
        assert!(stderr.contains(needle), "run.sh {args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    assert!(
        began.elapsed() < std::time::Duration::from_secs(5),
        "a refused input stops the run at once, not after the peers' timeouts"
    );
}

#[test]
fn a_duration_shorter_than_one_period_is_refused_and_the_peers_are_released() {
    let mut spec = common::RunSpec::new("short", "i", "realtime", 1e-9);
    common::set_arg(&mut spec.plant, "--rate", "100");
    let outcome = spec.run_all();
    let supervisor = outcome.of(common::Role::Supervisor);
    let stderr = String::from_utf8_lossy(&supervisor.stderr);
    assert_eq!(supervisor.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("shorter than one period"), "{stderr}");
    for role in [common::Role::Plant, common::Role::Controller] {
        assert!(
            outcome.of(role).status.success(),
            "{role:?} is released by Stop"
        );
    }
}

#[test]
fn a_config_with_a_misspelt_section_is_refused() {
    let dir = common::out_dir(&common::unique_run("cfg-section"));
    let path = dir.join("bad.toml");
    std::fs::write(&path, "[contoller]\nzeta = 0.8\n").expect("write config");
    refused(
        "armrt-controller",
        &["--run", "b", "--config", path.to_str().expect("utf-8")],
        "unknown section [contoller]",
    );
}

/// armrt recover on `bytes`: exit 4, a line saying it is no MCAP file, and no output file left behind.
fn recover_refuses(tag: &str, bytes: &[u8], needle: &str) {
    let dir = common::out_dir(&common::unique_run(tag));
    let (input, output) = (dir.join("in.mcap"), dir.join("out.mcap"));
    std::fs::write(&input, bytes).expect("write input");
    let out = crate::common::program("armrt recover")
        .arg(&input)
        .arg("--out")
        .arg(&output)
        .output()
        .expect("run armrt recover");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert!(stderr.contains("is not an MCAP file"), "{stderr}");
    assert!(stderr.contains(needle), "{stderr}");
    assert!(!output.exists(), "no recovered file is made from nothing");
}

#[test]
fn armrt_recover_refuses_an_empty_file() {
    recover_refuses("recover-empty", b"", "it is empty");
}

#[test]
fn armrt_recover_refuses_a_file_that_is_not_mcap() {
    let noise: Vec<u8> = (0u32..4096)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
        .collect();
    recover_refuses("recover-noise", &noise, "MCAP magic bytes");
}

#[test]
fn armrt_recover_refuses_to_overwrite_its_input_under_another_spelling() {
    let dir = common::out_dir(&common::unique_run("recover-same"));
    let input = dir.join("in.mcap");
    std::fs::write(&input, b"not a log").expect("write input");
    let other_spelling = dir.join(".").join("in.mcap");
    let out = crate::common::program("armrt recover")
        .arg(&input)
        .arg("--out")
        .arg(&other_spelling)
        .output()
        .expect("run armrt recover");
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read(&input).expect("input"),
        b"not a log",
        "input intact"
    );
}

/// One line on stderr from `tool args…`: its exit status must be 4 (a malformed log), with no panic.
fn log_refused(tool: &str, args: &[&Path]) -> String {
    let out = common::program(tool)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("run {tool}: {e}"));
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(4), "{tool}: {stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{tool}: {stderr}");
    assert!(
        stderr.starts_with(&format!("{tool}: error: ")) && !stderr.contains("panicked"),
        "{tool}: {stderr}"
    );
    stderr
}

/// The messages, and of them `/armrt/tick` reports, the mcap crate reads from `bytes` before its first
/// error.
fn read_before_the_error(bytes: &[u8]) -> (u64, u64) {
    let mut counts = (0, 0);
    for message in mcap::MessageStream::new(bytes)
        .expect("MCAP")
        .map_while(Result::ok)
    {
        counts.0 += 1;
        counts.1 += u64::from(message.channel.topic == "/armrt/tick");
    }
    counts
}

/// A realtime run's log (flushed every 100 ms, so in several chunks).
fn realtime_log(tag: &str) -> (common::RunSpec, Vec<u8>) {
    let mut spec = common::RunSpec::new(tag, "i", "realtime", 1.0);
    // Chunks of 0.1 s: a log of several chunks, so that records can be cut or inserted between them.
    common::set_arg(&mut spec.supervisor, "--chunk-max-age", "0.1");
    spec.run_all().assert_success();
    let bytes = std::fs::read(spec.mcap()).expect("read the log");
    (spec, bytes)
}

#[test]
fn a_log_cut_short_is_refused_with_how_many_messages_and_ticks_were_read_before_the_cut() {
    let (spec, bytes) = realtime_log("cut-kept");
    let cut = &bytes[..bytes.len() / 2];
    let file = spec.out.join("cut.mcap");
    std::fs::write(&file, cut).expect("write");
    let (messages, ticks) = read_before_the_error(cut);
    assert!(ticks > 0, "the cut is after the first ticks");
    let kept = format!("{messages} messages ({ticks} ticks, to log time ");
    let figures = spec.out.join("figures");
    for (tool, args) in [
        (
            "armrt plot",
            vec![file.as_path(), Path::new("--out"), &figures],
        ),
        ("armrt diff", vec![file.as_path(), &file]),
    ] {
        let stderr = log_refused(tool, &args);
        assert!(stderr.contains(&kept), "{tool}: {stderr}");
        assert!(
            stderr.contains("armrt recover --out FILE copies them into a complete log"),
            "{tool}: {stderr}"
        );
    }
}

/// `bytes` with an attachment record inserted before its third top-level chunk, whose body is shorter
/// than its fields say: mcap's record parser panics on it (it slices the data up to 4 bytes before the
/// end of a body that holds none). Also returns the messages before it.
fn with_a_short_attachment(bytes: &[u8]) -> (Vec<u8>, u64) {
    // A top-level record: opcode (1 byte), body length (u64), body.
    let (mut chunks, mut at) = (Vec::new(), mcap::MAGIC.len());
    while at + 9 <= bytes.len() && bytes[at] != mcap::records::op::DATA_END {
        if bytes[at] == mcap::records::op::CHUNK {
            chunks.push(at);
        }
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        at += 9 + usize::try_from(len).expect("length");
    }
    let &before = chunks
        .get(2)
        .unwrap_or_else(|| panic!("{} chunks", chunks.len()));
    // Log and create time, an empty name and media type, data length 0: 32 bytes, no room for the CRC.
    let mut attachment = vec![mcap::records::op::ATTACHMENT];
    attachment.extend(32u64.to_le_bytes());
    attachment.extend([0u8; 32]);
    let crafted = [&bytes[..before], &attachment, &bytes[before..]].concat();
    (crafted, read_before_the_error(&bytes[..before]).0)
}

#[test]
fn a_record_that_panics_the_mcap_parser_is_refused_in_one_line_by_armrt_plot_and_armrt_diff() {
    let (spec, bytes) = realtime_log("short-attachment");
    let (crafted, before) = with_a_short_attachment(&bytes);
    let file = spec.out.join("crafted.mcap");
    std::fs::write(&file, crafted).expect("write");
    let figures = spec.out.join("figures");
    for (tool, args) in [
        (
            "armrt plot",
            vec![file.as_path(), Path::new("--out"), &figures],
        ),
        ("armrt diff", vec![file.as_path(), &file]),
    ] {
        let stderr = log_refused(tool, &args);
        assert!(
            stderr.contains("an attachment record shorter than its fields say")
                && stderr.contains(&format!(", after {before} messages (")),
            "{tool}: {stderr}"
        );
    }
}

#[test]
fn armrt_recover_keeps_the_messages_before_a_record_that_panics_the_mcap_parser() {
    let (spec, bytes) = realtime_log("recover-attachment");
    let (crafted, before) = with_a_short_attachment(&bytes);
    let (input, output) = (
        spec.out.join("crafted.mcap"),
        spec.out.join("recovered.mcap"),
    );
    std::fs::write(&input, crafted).expect("write");
    let out = crate::common::program("armrt recover")
        .arg(&input)
        .arg("--out")
        .arg(&output)
        .output()
        .expect("run armrt recover");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.starts_with(&format!(
            "armrt recover: {before} messages and metadata armrt.run recovered"
        )) && stdout
            .contains("unreadable record: an attachment record shorter than its fields say"),
        "{stdout}"
    );
    let log = common::read_log(&output);
    assert!(log.has_summary);
    assert_eq!(log.summary_message_count, before);
}

#[test]
fn a_torque_timeout_that_is_no_number_of_seconds_is_refused() {
    for value in ["-0.5", "NaN", "1e9"] {
        refused(
            "armrt-plant",
            &["--run", "bad", "--torque-timeout", value],
            "must be between 0 (never) and 86400 s",
        );
    }
}

#[test]
fn a_late_by_not_shorter_than_the_period_is_refused() {
    refused(
        "armrt-plant",
        &["--run", "bad", "--rate", "1000", "--late-by-us", "1000"],
        "--late-by-us 1000 must be at least 0 and shorter than the period (1000 µs)",
    );
}

#[test]
fn armrt_replay_refuses_bad_options_before_it_reads_the_log_or_starts_a_controller() {
    let log = "no-such-log.mcap";
    let args = |extra: &[&'static str]| {
        let mut v = vec![log, "--controller", "/bin/false"];
        v.extend_from_slice(extra);
        v
    };
    refused(
        "armrt replay",
        &args(&["--tolerance", "-1"]),
        "--tolerance -1 must be a finite number ≥ 0",
    );
    refused(
        "armrt replay",
        &args(&["--gains", "10:1,2"]),
        "is not three numbers K1,K2,K3",
    );
    refused(
        "armrt replay",
        &args(&["--gains", "10:1,-2,3"]),
        "must be finite and above 0",
    );
    refused("armrt replay", &args(&["--run", "a/b"]), "--run");
    refused(
        "armrt replay",
        &args(&["--peer-timeout", "nan"]),
        "--peer-timeout",
    );
}

#[test]
fn a_user_after_a_run_as_root_is_told_how_to_free_iceoryx2s_folder() {
    use std::os::unix::fs::{MetadataExt as _, PermissionsExt as _};
    let run = common::unique_run("iox-folder");
    // A process as root makes iceoryx2's folder if no run has yet (it waits 0.2 s for a supervisor, exit 3).
    let as_root = std::process::Command::new(common::bin("armrt-plant"))
        .args(["--run", &run, "--peer-timeout", "0.2"])
        .output()
        .expect("armrt-plant");
    assert_eq!(as_root.status.code(), Some(3), "{as_root:?}");
    let mode = std::fs::metadata("/tmp/iceoryx2")
        .expect("iceoryx2's folder")
        .mode();
    assert_eq!(
        mode & 0o002,
        0,
        "iceoryx2 made its folder writable by all: {mode:o}"
    );
    // The plant copied where nobody may run it (the checkout may be in a private folder).
    let dir = std::env::temp_dir().join(format!("armrt-iox-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("create");
    let plant = dir.join("armrt-plant");
    std::fs::copy(common::bin("armrt-plant"), &plant).expect("copy armrt-plant");
    for path in [&dir, &plant] {
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    }
    let out = common::as_nobody(&plant)
        .args(["--run", &run, "--peer-timeout", "0.2"])
        .output()
        .expect("setpriv (util-linux)");
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(5), "a transport failure: {stderr}");
    assert!(
        stderr.contains("/tmp/iceoryx2 (owner uid 0, mode ")
            && stderr.contains("is not writable by this user")
            && stderr.contains("sudo rm -rf /tmp/iceoryx2"),
        "{stderr}"
    );
}
