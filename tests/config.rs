//! Config files: every option has a key, values get the option's own validation, the command line wins,
//! and errors name the file and the line.

use crate::common;

use std::path::PathBuf;
use std::process::Output;

fn write_config(tag: &str, text: &str) -> PathBuf {
    let dir = common::out_dir(&common::unique_run(tag));
    let path = dir.join("armrt.toml");
    std::fs::write(&path, text).expect("write config");
    path
}

fn run(binary: &str, args: &[&str]) -> Output {
    common::program(binary)
        .args(args)
        .output()
        .expect("run binary")
}

fn dump(binary: &str, args: &[&str]) -> String {
    let mut all = vec!["--dump-args"];
    all.extend_from_slice(args);
    let out = run(binary, &all);
    assert!(
        out.status.success(),
        "{binary} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Long options listed by --help (without help, version and config).
fn long_options(binary: &str) -> Vec<String> {
    let help = String::from_utf8_lossy(&run(binary, &["--help"]).stdout).into_owned();
    let mut options: Vec<String> = help
        .split_whitespace()
        .filter_map(|w| w.strip_prefix("--"))
        .map(|w| {
            w.trim_end_matches(|c: char| !(c.is_alphanumeric() || c == '-'))
                .to_owned()
        })
        .filter(|w| !w.is_empty() && !matches!(w.as_str(), "help" | "version" | "config"))
        .collect();
    options.sort();
    options.dedup();
    options
}

/// A valid, non-default TOML value for each option of the three processes.
fn example_value(option: &str) -> &'static str {
    match option {
        "run" => "\"cfg\"",
        "m1" | "m2" | "l1" | "l2" => "1.25",
        "g" => "9.0",
        "scenario" => "\"ii\"",
        "theta0" | "theta-d" => "[0.5, -0.25]",
        "dtheta0" => "[0.1, 0.0]",
        "rate" => "500",
        "deadline-us" => "1500",
        "mode" => "\"lockstep\"",
        "fallback" => "\"zero\"",
        "priority" => "10",
        "cpu" => "0",
        "mlock" | "report-allocations" | "quiet" | "no-record" | "no-warm-start" => "true",
        "cpu-dma-latency" => "10",
        "cpu-resume-latency" => "10",
        "clock" => "\"hybrid\"",
        "spin-margin-us" => "200",
        "wait" => "\"spin\"",
        "peer-timeout" => "4.5",
        "remote" => "[\"controller\"]",
        "remote-timeout" => "0.75",
        "zeta" => "0.9",
        "omega0" => "5.0",
        "gains" => "[20.0, 6.0]",
        "inject-delay" => "[\"10:500\"]",
        "duration" => "2.5",
        "out" => "\"/tmp/armrt-cfg\"",
        "setpoint" => "[\"1.5:0.3,-0.2\"]",
        "max-misses" => "7",
        "split-size-mb" => "2.5",
        "split-duration" => "60.0",
        "log-compression" => "\"lz4\"",
        "chunk-size-mb" => "2.0",
        "chunk-max-age" => "0.5",
        "safe-after" => "7",
        "recover-after" => "50",
        "safe-damping" => "12.5",
        "on-peer-death" => "\"end\"",
        "payload" => "0.2",
        "friction" => "[0.5, 0.25]",
        "torque-limit" => "[50.0, 20.0]",
        "noise" => "[0.001, 0.01]",
        "noise-seed" => "7",
        "law" => "\"constrained\"",
        "horizon" => "5",
        "solve-budget-us" => "250",
        "trajectory" => "\"sine\"",
        "move-start" => "0.5",
        "move-duration" => "1.5",
        "amplitude" => "[0.25, 0.1]",
        "sine-period" => "3.0",
        "live" => "\"127.0.0.1:9876\"",
        "steer-from" => "\"/tmp/armrt-cfg/steered.mcap\"",
        "torque-clock" => "\"arrival\"",
        "torque-timeout" => "0.05",
        "late-by-us" => "100",
        "inject-transport-failure" => "100",
        "miss-ticks" => "\"100,200-209\"",
        "miss-rate" => "0.05",
        "misses-from" => "\"/tmp/armrt-cfg/recorded.mcap\"",
        "misses-like" => "\"/tmp/armrt-cfg/recorded.mcap\"",
        "miss-kind" => "\"late\"",
        "miss-seed" => "7",
        other => {
            panic!("no example value for --{other}: add one (every option must have a config key)")
        }
    }
}

/// The same value as a command-line argument.
fn as_cli(option: &str, toml_value: &str) -> Vec<String> {
    let flag = format!("--{option}");
    if toml_value == "true" {
        return vec![flag];
    }
    let v = toml_value.trim_matches(|c| c == '[' || c == ']');
    let v = v.replace(", ", ",").replace('"', "");
    vec![flag, v]
}

#[test]
fn every_option_of_every_process_is_a_config_key_with_the_same_meaning() {
    for (binary, section) in [
        ("armrt-plant", "plant"),
        ("armrt-controller", "controller"),
        ("armrt-supervisor", "supervisor"),
    ] {
        let options = long_options(binary);
        assert!(
            options.len() >= 5,
            "{binary}: options from --help: {options:?}"
        );
        let mut text = format!("[{section}]\n");
        let mut cli: Vec<String> = Vec::new();
        for option in &options {
            let value = example_value(option);
            text.push_str(&format!("{option} = {value}\n"));
            cli.extend(as_cli(option, value));
        }
        let config = write_config(section, &text);
        let from_config = dump(binary, &["--config", config.to_str().expect("utf-8")]);
        let cli_refs: Vec<&str> = cli.iter().map(String::as_str).collect();
        let from_cli = dump(binary, &cli_refs);
        assert_eq!(
            from_config, from_cli,
            "{binary}: config and command line disagree"
        );
    }
}

#[test]
fn the_command_line_overrides_the_config_file() {
    let config = write_config(
        "override",
        "[plant]\nrun = \"a\"\nrate = 500\nscenario = \"ii\"\n",
    );
    let path = config.to_str().expect("utf-8");
    let out = dump("armrt-plant", &["--config", path, "--rate", "2000"]);
    assert!(out.contains("rate: 2000.0"), "{out}");
    assert!(
        out.contains("scenario: \"ii\""),
        "the rest of the config still applies: {out}"
    );
}

/// `binary --config <file with text>` must exit 2 with a message naming every needle.
fn config_refused(binary: &str, name: &str, text: &str, needles: &[&str]) {
    let config = write_config(name, text);
    let out = run(binary, &["--config", config.to_str().expect("utf-8")]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    for needle in needles {
        assert!(
            stderr.contains(needle),
            "{stderr:?} should mention {needle:?}"
        );
    }
}

#[test]
fn an_invalid_config_value_is_refused_with_its_file_and_line() {
    config_refused(
        "armrt-controller",
        "bad-zeta",
        "# gains\n[controller]\nrun = \"x\"\nzeta = 0.7\n",
        &["1/sqrt(2)", "line 4"],
    );
    config_refused(
        "armrt-plant",
        "bad-rate",
        "[plant]\nrun = \"x\"\nrate = \"fast\"\n",
        &["'fast'", "line 3"],
    );
}

#[test]
fn an_unknown_key_or_a_key_outside_a_section_is_refused() {
    config_refused(
        "armrt-plant",
        "unknown",
        "[plant]\nrun = \"x\"\nspeed = 3\n",
        &["line 3", "no option \"speed\""],
    );
    config_refused(
        "armrt-plant",
        "toplevel",
        "rate = 100\n[plant]\nrun = \"x\"\n",
        &["line 1", "outside a section"],
    );
}

#[test]
fn the_shipped_configs_are_valid_for_all_three_processes() {
    // configs/sweeps/ holds sweep files (python -m armrt.sweep), not process configs.
    let mut files: Vec<_> = std::fs::read_dir(common::repo_root().join("configs"))
        .expect("configs/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(files.len() >= 5, "{files:?}");
    for path in &files {
        let path = path.to_str().expect("utf-8");
        for binary in ["armrt-plant", "armrt-controller", "armrt-supervisor"] {
            dump(binary, &["--run", "cfgcheck", "--config", path]);
        }
    }
}

#[test]
fn help_of_each_binary_exits_0_with_an_example() {
    for binary in [
        "armrt-plant",
        "armrt-controller",
        "armrt-supervisor",
        "armrt plot",
    ] {
        let out = run(binary, &["--help"]);
        assert!(out.status.success(), "{binary}");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Example:"),
            "{binary}"
        );
    }
}
