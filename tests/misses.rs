//! Deterministic misses in lockstep (docs/robustness.md): a list of ticks, a seeded rate, a recorded realtime
//! run's outcomes, and draws like them. Real processes over iceoryx2, the logs read back.

use crate::common;

use common::{
    expected_lockstep_safe_mode, logged_safe_mode, read_log, refused, set_arg, Log, RunSpec,
};
use std::collections::BTreeMap;

const ON_TIME: u8 = 1;
const LATE: u8 = 2;
const MISSING: u8 = 3;

fn lockstep(tag: &str, seconds: f64, plant_extra: &[&str]) -> RunSpec {
    let mut spec = RunSpec::new(tag, "i", "lockstep", seconds);
    spec.plant.extend(plant_extra.iter().map(|a| a.to_string()));
    spec.run_all().assert_success();
    spec
}

/// Each tick report's outcome by seq.
fn outcomes(log: &Log) -> BTreeMap<u64, u8> {
    log.ticks.iter().map(|(_, t)| (t.seq, t.outcome)).collect()
}

/// The ticks whose torque was not on time (tick 0, which has none, left out).
fn missed(log: &Log) -> Vec<u64> {
    log.ticks
        .iter()
        .filter(|(_, t)| t.seq > 0 && t.outcome != ON_TIME)
        .map(|(_, t)| t.seq)
        .collect()
}

fn same_bits(a: &std::path::Path, b: &std::path::Path) -> bool {
    let diff = crate::common::program("armrt diff")
        .arg(a)
        .arg(b)
        .output()
        .expect("run armrt diff");
    match diff.status.code() {
        Some(0) => true,
        Some(1) => false,
        other => panic!(
            "armrt diff: {other:?}\n{}",
            String::from_utf8_lossy(&diff.stderr)
        ),
    }
}

/// The seq of the first state at which two logs' θ or ω differ, bit for bit (both logs hold every state
/// from 0 on, in order).
fn first_different_state(a: &Log, b: &Log) -> Option<u64> {
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    a.states
        .iter()
        .zip(&b.states)
        .position(|((_, x), (_, y))| {
            bits(&x.position) != bits(&y.position) || bits(&x.velocity) != bits(&y.velocity)
        })
        .map(|i| i as u64)
}

#[test]
fn forced_miss_ticks_land_on_their_ticks_and_the_watchdog_counts_them() {
    let spec = lockstep("miss-ticks", 2.0, &["--miss-ticks", "500-540,900"]);
    let log = read_log(&spec.mcap());
    // The torque answering state k is applied at tick k + 1: that tick's report has the outcome.
    let expected: Vec<u64> = (501..=541).chain([901]).collect();
    assert_eq!(missed(&log), expected);
    assert!(log
        .ticks
        .iter()
        .all(|(_, t)| !expected.contains(&t.seq) || t.outcome == MISSING));
    let report = spec.report();
    assert_eq!(report.deadline_misses, 42);
    let states: Vec<u64> = (500..=540).chain([900]).collect();
    assert_eq!(report.missed_ticks, states, "the report names the states");
    // 41 consecutive misses: safe mode after 20, back after 100 on-time answers.
    let safe = logged_safe_mode(&log);
    assert_eq!(safe, expected_lockstep_safe_mode(&log, 20, 100, 1_000_000));
    assert_eq!(safe.len(), 1, "{safe:?}");
}

#[test]
fn a_late_forced_miss_is_logged_late() {
    let spec = lockstep(
        "miss-late",
        1.0,
        &["--miss-ticks", "100-104", "--miss-kind", "late"],
    );
    let log = read_log(&spec.mcap());
    let late: Vec<u64> = log
        .ticks
        .iter()
        .filter(|(_, t)| t.outcome == LATE)
        .map(|(_, t)| t.seq)
        .collect();
    assert_eq!(late, (101..=105).collect::<Vec<_>>());
}

#[test]
fn the_same_miss_seed_gives_the_same_bits_and_another_seed_other_ticks() {
    let rate = ["--miss-rate", "0.02"];
    let a = lockstep(
        "miss-seed-a",
        2.0,
        &[&rate[..], &["--miss-seed", "7"]].concat(),
    );
    let b = lockstep(
        "miss-seed-b",
        2.0,
        &[&rate[..], &["--miss-seed", "7"]].concat(),
    );
    let c = lockstep(
        "miss-seed-c",
        2.0,
        &[&rate[..], &["--miss-seed", "8"]].concat(),
    );
    assert!(same_bits(&a.mcap(), &b.mcap()), "seed 7 twice");
    let (log_a, log_c) = (read_log(&a.mcap()), read_log(&c.mcap()));
    let (ticks_a, ticks_c) = (missed(&log_a), missed(&log_c));
    assert!(
        (10..=90).contains(&ticks_a.len()),
        "rate 0.02 of 2000 ticks forced {}",
        ticks_a.len()
    );
    assert_ne!(ticks_a, ticks_c, "seeds 7 and 8");
}

/// A realtime run at 20 Hz with a 25 ms deadline (no miss of the machine's at that pace, as in
/// tests/timing.rs), its controller holding states 10, 11 and 30 back 35 ms: late torques on those ticks.
fn realtime_with_misses(tag: &str) -> RunSpec {
    let mut spec = RunSpec::new(tag, "i", "realtime", 3.0);
    set_arg(&mut spec.plant, "--rate", "20");
    set_arg(&mut spec.plant, "--deadline-us", "25000");
    for state in [10, 11, 30] {
        spec.controller
            .extend(["--inject-delay".into(), format!("{state}:35000")]);
    }
    spec.run_all().assert_success();
    spec
}

fn lockstep_at_20_hz(tag: &str, seconds: f64, plant_extra: &[&str]) -> RunSpec {
    let mut spec = RunSpec::new(tag, "i", "lockstep", seconds);
    set_arg(&mut spec.plant, "--rate", "20");
    set_arg(&mut spec.plant, "--deadline-us", "25000");
    spec.plant.extend(plant_extra.iter().map(|a| a.to_string()));
    spec.run_all().assert_success();
    spec
}

#[test]
fn misses_replayed_from_a_realtime_log_land_on_its_ticks_and_change_the_trajectory_from_there() {
    let realtime = realtime_with_misses("miss-rt");
    let realtime_log = read_log(&realtime.mcap());
    let source = realtime.mcap();
    let replayed = lockstep_at_20_hz(
        "miss-from",
        3.0,
        &["--misses-from", source.to_str().expect("utf-8 path")],
    );
    let plain = lockstep_at_20_hz("miss-none", 3.0, &[]);
    let (replayed_log, plain_log) = (read_log(&replayed.mcap()), read_log(&plain.mcap()));

    let recorded_misses = missed(&realtime_log);
    assert!(
        recorded_misses.contains(&11) && recorded_misses.contains(&31),
        "the held-back answers missed: {recorded_misses:?}"
    );
    assert_eq!(
        outcomes(&replayed_log),
        outcomes(&realtime_log),
        "every tick's outcome as recorded"
    );
    assert!(missed(&plain_log).is_empty());
    // Bit for bit the unmissed run up to the first miss; the tick that applied the fallback moves the arm
    // differently.
    let first = recorded_misses[0];
    assert_eq!(
        first_different_state(&replayed_log, &plain_log),
        Some(first)
    );
}

#[test]
fn misses_drawn_like_a_recorded_run_are_the_same_for_the_same_seed() {
    let realtime = realtime_with_misses("miss-like-src");
    let source = realtime.mcap();
    let source = source.to_str().expect("utf-8 path");
    // 400 ticks drawn from a chain fitted to 60: a few misses, on ticks of the seed's choosing.
    let like =
        |tag, seed| lockstep_at_20_hz(tag, 20.0, &["--misses-like", source, "--miss-seed", seed]);
    let (a, b) = (like("miss-like-a", "3"), like("miss-like-b", "3"));
    assert!(
        !missed(&read_log(&a.mcap())).is_empty(),
        "seed 3 drew no miss"
    );
    assert!(same_bits(&a.mcap(), &b.mcap()), "seed 3 twice");
}

#[test]
fn miss_options_outside_lockstep_or_malformed_are_refused_in_one_line() {
    let run = common::unique_run("miss-refused");
    refused(
        "armrt-plant",
        &["--run", &run, "--miss-rate", "0.1"],
        "--mode lockstep",
    );
    // The mode is what is wrong, even with a log that is not there.
    refused(
        "armrt-plant",
        &["--run", &run, "--misses-from", "/nonexistent/run.mcap"],
        "--mode lockstep",
    );
    for (flag, value, needle) in [
        ("--miss-ticks", "5-3", "a range runs upwards"),
        ("--miss-ticks", "ten", "not a tick number"),
        ("--miss-rate", "1.5", "a probability between 0 and 1"),
        ("--misses-from", "/nonexistent/run.mcap", "miss pattern"),
    ] {
        refused(
            "armrt-plant",
            &["--run", &run, "--mode", "lockstep", flag, value],
            needle,
        );
    }
    refused(
        "armrt-plant",
        &[
            "--run",
            &run,
            "--mode",
            "lockstep",
            "--miss-rate",
            "0.1",
            "--miss-ticks",
            "5",
        ],
        "give only one of",
    );
}

#[test]
fn a_lockstep_run_with_a_realtime_runs_misses_has_that_runs_trajectory_bit_for_bit() {
    // The one-step law answers each state from that state alone, so with the same misses (the same
    // fallbacks on the same ticks) lockstep integrates exactly what the realtime plant did.
    let realtime = realtime_with_misses("miss-same-rt");
    let source = realtime.mcap();
    let replayed = lockstep_at_20_hz(
        "miss-same-ls",
        3.0,
        &["--misses-from", source.to_str().expect("utf-8 path")],
    );
    let (realtime_log, replayed_log) = (read_log(&source), read_log(&replayed.mcap()));
    assert!(!missed(&realtime_log).is_empty());
    assert_eq!(realtime_log.states.len(), replayed_log.states.len());
    assert_eq!(first_different_state(&realtime_log, &replayed_log), None);
}

#[test]
fn an_in_memory_run_with_forced_misses_gives_the_bits_of_the_process_run() {
    use armrt::law::Law;
    use armrt::node::misses::MissSchedule;
    use armrt::plant_model::PlantModel;
    use armrt::protocol::TorqueOutcome;
    use armrt::study::sim::run_in_memory_with_misses;
    use armrt::trajectory::Trajectory;
    use armrt::{ArmParams, Controller, Scenario};

    let spec = lockstep(
        "miss-in-memory",
        2.0,
        &["--miss-rate", "0.05", "--miss-seed", "7"],
    );
    let log = read_log(&spec.mcap());
    assert!(!missed(&log).is_empty());
    let scenario = Scenario::preset("i").expect("preset");
    let schedule = MissSchedule::bernoulli(0.05, TorqueOutcome::Missing, 7).expect("schedule");
    let in_memory = run_in_memory_with_misses(
        PlantModel::ideal(ArmParams::seed()),
        Law::OneStep(Controller::seed()),
        Trajectory::Step {
            theta_d: scenario.theta_d,
        },
        scenario.initial,
        1_000_000,
        2000,
        schedule,
    )
    .expect("in-memory run");
    assert_eq!(in_memory.len(), log.states.len());
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (tick, (_, logged)) in in_memory.iter().zip(&log.states) {
        assert_eq!(
            (bits(&tick.state.theta), bits(&tick.state.omega)),
            (bits(&logged.position), bits(&logged.velocity)),
            "state {}",
            tick.state.seq
        );
    }
}
