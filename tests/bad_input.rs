//! Invalid options are refused before anything starts: exit status 2 and one line naming the option.

mod common;

use std::process::Command;

fn refused(binary: &str, args: &[&str], needle: &str) {
    let out = Command::new(common::bin(binary))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("run {binary}: {e}"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{binary} {args:?}: {stderr}");
    assert!(
        stderr.contains(needle),
        "{binary} {args:?}: {stderr:?} should mention {needle:?}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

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
