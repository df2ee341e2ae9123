//! Invalid options are refused before anything starts: exit status 2 and one line naming the option.

mod common;

use common::refused;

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
];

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
        (&["--speed", "3"][..], "unknown option --speed"),
        (&["--rate", "0", "--no-plot"][..], "--rate 0"),
        (&["--scenario", "iii", "--no-plot"][..], "unknown scenario"),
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

/// armrt-recover on `bytes`: exit 4, a line saying it is no MCAP file, and no output file left behind.
fn recover_refuses(tag: &str, bytes: &[u8], needle: &str) {
    let dir = common::out_dir(&common::unique_run(tag));
    let (input, output) = (dir.join("in.mcap"), dir.join("out.mcap"));
    std::fs::write(&input, bytes).expect("write input");
    let out = std::process::Command::new(common::bin("armrt-recover"))
        .arg(&input)
        .arg("--out")
        .arg(&output)
        .output()
        .expect("run armrt-recover");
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
    let out = std::process::Command::new(common::bin("armrt-recover"))
        .arg(&input)
        .arg("--out")
        .arg(&other_spelling)
        .output()
        .expect("run armrt-recover");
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
