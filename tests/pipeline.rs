//! The three real processes over real iceoryx2 shared memory, checked against the in-process reference.
//!
//! What the bit-for-bit comparisons prove: transport, ordering and determinism. The reference (src/study/sim.rs)
//! calls the same `ArmParams::step` and `Controller::command` as the processes, so a wrong equation would be
//! wrong in both; the physics and the law are checked independently by tests/model.rs, tests/control.rs,
//! tests/reference.rs (against the ideal second-order response), tests/mpc_prediction.rs and the MuJoCo
//! plant (tests/mujoco_plant.rs), which shares no code with armrt-plant.

use crate::common;

use armrt::law::Law;
use armrt::plant_model::PlantModel;
use armrt::protocol::{TorqueSample, LOGGER_BUFFER};
use armrt::study::sim::{run as reference_run, run_in_memory};
use armrt::trajectory::Trajectory;
use armrt::{ArmParams, Controller, Scenario, SimConfig, TickRecord};
use common::{read_log, Log, Role, RunSpec};
use std::process::Stdio;
use std::time::{Duration, Instant};

const TICKS_3S: u64 = 3000;

fn reference(scenario: &str, ticks: u64) -> Vec<TickRecord> {
    let s = Scenario::preset(scenario).expect("preset");
    reference_run(&SimConfig::seed(&s, 1e-3, ticks))
}

/// The same steps as the processes' (the arm's RK4, the seed law) under the node runtime, in memory.
fn in_memory(scenario: &str, ticks: u64) -> Vec<TickRecord> {
    let s = Scenario::preset(scenario).expect("preset");
    let step = Trajectory::Step { theta_d: s.theta_d };
    let plant = PlantModel::ideal(ArmParams::seed());
    let law = Law::OneStep(Controller::seed());
    run_in_memory(plant, law, step, s.initial, 1_000_000, ticks)
        .expect("in-memory run")
        .iter()
        .map(|t| {
            let torque = t.torque.expect("every state answered");
            TickRecord {
                tick: t.state.seq,
                time: t.state.sim_time,
                theta: t.state.theta.into(),
                omega: t.state.omega.into(),
                v: torque.v.into(),
                tau: torque.tau.into(),
            }
        })
        .collect()
}

/// First tick at which the logged state, or a logged torque, differs from the reference in any bit.
/// Torques are matched by the state they answer; a torque that is absent (in realtime a controller skips
/// a stale state) is not a difference by itself, its effect shows in the next state. Completeness is
/// checked separately by `assert_complete_log`.
fn first_difference(log: &Log, reference: &[TickRecord]) -> Option<u64> {
    let torques: std::collections::HashMap<u64, &TorqueSample> =
        log.torques.iter().map(|(_, t)| (t.seq, t)).collect();
    for (k, r) in reference.iter().enumerate() {
        let Some((_, state)) = log.states.get(k) else {
            return Some(k as u64);
        };
        let same_state = (0..2).all(|j| {
            state.position[j].to_bits() == r.theta[j].to_bits()
                && state.velocity[j].to_bits() == r.omega[j].to_bits()
        });
        let same_torque = torques.get(&(k as u64)).is_none_or(|t| {
            (0..2).all(|j| {
                t.tau[j].to_bits() == r.tau[j].to_bits() && t.v[j].to_bits() == r.v[j].to_bits()
            })
        });
        let same = same_state && same_torque;
        if !same {
            return Some(k as u64);
        }
    }
    None
}

fn assert_complete_log(log: &Log, ticks: u64) {
    assert!(log.has_summary, "the MCAP file has no summary");
    assert_eq!(log.states.len() as u64, ticks, "joint states");
    assert_eq!(log.torques.len() as u64, ticks, "torques");
    assert_eq!(log.ticks.len() as u64, ticks, "tick reports");
    for (k, (log_time, tick)) in log.ticks.iter().enumerate() {
        assert_eq!(
            tick.seq, k as u64,
            "tick reports have a gap or are out of order"
        );
        assert_eq!(
            *log_time,
            k as u64 * 1_000_000,
            "log time is the simulated tick time"
        );
    }
    for (k, (log_time, _)) in log.states.iter().enumerate() {
        assert_eq!(*log_time, k as u64 * 1_000_000, "state log time");
    }
    for (k, (_, torque)) in log.torques.iter().enumerate() {
        assert_eq!(
            torque.seq, k as u64,
            "torques have a gap or are out of order"
        );
    }
}

fn lockstep_matches_reference(scenario: &str) {
    let spec = RunSpec::new(&format!("lock-{scenario}"), scenario, "lockstep", 3.0);
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    assert_complete_log(&log, TICKS_3S);
    let expected = reference(scenario, TICKS_3S);
    assert_eq!(first_difference(&log, &expected), None, "against sim::run");
    let in_memory = in_memory(scenario, TICKS_3S);
    assert_eq!(
        first_difference(&log, &in_memory),
        None,
        "against the in-memory run"
    );
    let theta_d = Scenario::preset(scenario).expect("preset").theta_d;
    assert_eq!(
        log.errors.len() as u64,
        TICKS_3S,
        "one error sample per tick"
    );
    for ((_, (seq, error)), r) in log.errors.iter().zip(&expected) {
        assert_eq!(*seq, r.tick);
        for j in 0..2 {
            assert_eq!(
                error[j].to_bits(),
                (theta_d[j] - r.theta[j]).to_bits(),
                "e{j} at tick {seq}"
            );
        }
    }
    let report = spec.report();
    assert_eq!(report.ticks_recorded, TICKS_3S);
    assert_eq!(report.deadline_misses, 0);
    assert_eq!(report.logger.samples_lost, 0);
}

#[test]
fn lockstep_scenario_i_equals_the_reference_and_the_in_memory_run_bit_for_bit() {
    lockstep_matches_reference("i");
}

#[test]
fn lockstep_scenario_ii_equals_the_reference_and_the_in_memory_run_bit_for_bit() {
    lockstep_matches_reference("ii");
}

#[test]
fn every_start_order_reaches_the_same_lockstep_result() {
    use Role::{Controller as C, Plant as P, Supervisor as S};
    let orders = [
        [P, C, S],
        [P, S, C],
        [C, P, S],
        [C, S, P],
        [S, P, C],
        [S, C, P],
    ];
    let ticks = 500;
    let expected = reference("ii", ticks);
    for order in orders {
        let spec = RunSpec::new("order", "ii", "lockstep", 0.5);
        spec.run_in_order(order).assert_success();
        let log = read_log(&spec.mcap());
        assert_complete_log(&log, ticks);
        assert_eq!(
            first_difference(&log, &expected),
            None,
            "start order {order:?}"
        );
    }
}

#[test]
fn supervisor_without_peers_fails_within_its_timeout_naming_them() {
    let mut spec = RunSpec::new("lonely", "i", "lockstep", 1.0);
    spec.supervisor
        .extend(["--peer-timeout".into(), "1".into()]);
    let began = Instant::now();
    let out = common::wait_with_timeout(spec.spawn(Role::Supervisor), Duration::from_secs(20));
    let elapsed = began.elapsed();
    assert!(
        common::exited_with(&out.status, 3),
        "exit status {:?}",
        out.status
    );
    assert!(elapsed < Duration::from_secs(5), "took {elapsed:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("plant") && stderr.contains("controller"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn supervisor_names_only_the_peer_that_is_missing() {
    let mut spec = RunSpec::new("half", "i", "lockstep", 1.0);
    spec.supervisor
        .extend(["--peer-timeout".into(), "1".into()]);
    spec.controller
        .extend(["--peer-timeout".into(), "3".into()]);
    let controller = spec.spawn(Role::Controller);
    let out = common::wait_with_timeout(spec.spawn(Role::Supervisor), Duration::from_secs(20));
    let _ = common::wait_with_timeout(controller, Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        common::exited_with(&out.status, 3),
        "exit status {:?}",
        out.status
    );
    assert!(stderr.contains("no plant"), "{stderr}");
    assert!(
        !stderr.contains("controller (armrt-controller)"),
        "{stderr}"
    );
}

fn process_alive(pid: u32) -> bool {
    std::path::Path::new(&format!("/proc/{pid}")).exists()
        && std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .map(|s| !s.contains(") Z "))
            .unwrap_or(false)
}

/// The pids of the armrt processes whose command line mentions this run.
fn pids_of_run(run: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let cmdline = String::from_utf8_lossy(&cmdline);
        // armrt-plant, armrt-controller, armrt-supervisor: not the launcher (armrt) nor run.sh's shell.
        let program = cmdline.split('\0').next().unwrap_or_default();
        let name = program.rsplit('/').next().unwrap_or_default();
        if name.starts_with("armrt-") && cmdline.contains(run) {
            pids.push(pid);
        }
    }
    pids
}

#[test]
fn sigint_to_run_script_stops_all_processes_and_leaves_a_valid_log() {
    sigint_stops_the_run("sigint", libc::SIG_DFL);
}

/// A launcher started in the background of a non-interactive shell (`(scripts/run.sh &)`) inherits SIGINT
/// ignored; a bash launcher could not trap it (POSIX), armrt run installs its own handler.
#[test]
fn sigint_stops_a_run_whose_launcher_was_started_with_sigint_ignored() {
    sigint_stops_the_run("sigint-ign", libc::SIG_IGN);
}

/// SIGINT to the launcher, started with SIGINT's disposition `inherited`, 1 s or so into a 30 s run.
fn sigint_stops_the_run(tag: &str, inherited: libc::sighandler_t) {
    let run = common::unique_run(tag);
    let out = common::out_dir(&run);
    let mut command =
        common::run_script(&["--mode", "realtime", "--duration", "30", "--run", &run]);
    command
        .arg("--out")
        .arg(&out)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // SAFETY: signal(2) is async-signal-safe, as pre_exec requires.
    unsafe {
        use std::os::unix::process::CommandExt as _;
        command.pre_exec(move || {
            libc::signal(libc::SIGINT, inherited);
            Ok(())
        });
    }
    let child = command.spawn().expect("start run.sh");
    // Let the run get going: wait until the log has data.
    let mcap = out.join(format!("{run}.mcap"));
    let began = Instant::now();
    while began.elapsed() < Duration::from_secs(15) {
        if std::fs::metadata(&mcap)
            .map(|m| m.len() > 50_000)
            .unwrap_or(false)
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let pids = pids_of_run(&run);
    assert_eq!(pids.len(), 3, "three armrt processes run: {pids:?}");
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let stopped = Instant::now();
    let output = common::wait_with_timeout(child, Duration::from_secs(10));
    while stopped.elapsed() < Duration::from_secs(2) && pids.iter().any(|&p| process_alive(p)) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let alive: Vec<u32> = pids.iter().copied().filter(|&p| process_alive(p)).collect();
    assert!(
        alive.is_empty(),
        "still running 2 s after SIGINT: {alive:?}"
    );
    assert!(
        output.status.success(),
        "run.sh exit {:?}: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );

    let log = read_log(&mcap);
    assert!(log.has_summary, "the MCAP file was finished");
    let n = log.states.len();
    assert!(n > 100, "only {n} states before the stop");
    assert_eq!(log.ticks.len(), n, "a tick report for every state");
    for (k, (_, tick)) in log.ticks.iter().enumerate() {
        assert_eq!(
            tick.seq, k as u64,
            "every tick up to the stop is in the log"
        );
    }
    assert!(n < 30_000, "the run was stopped early");
}

#[test]
fn concurrent_runs_with_different_names_do_not_see_each_other() {
    let a = RunSpec::new("pair-a", "i", "lockstep", 1.0);
    let b = RunSpec::new("pair-b", "ii", "lockstep", 1.0);
    let mut children = Vec::new();
    for spec in [&a, &b] {
        for role in [Role::Supervisor, Role::Controller, Role::Plant] {
            children.push(spec.spawn(role));
        }
    }
    for child in children {
        let out = common::wait_with_timeout(child, Duration::from_secs(60));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    for (spec, scenario) in [(&a, "i"), (&b, "ii")] {
        let log = read_log(&spec.mcap());
        assert_complete_log(&log, 1000);
        assert_eq!(
            first_difference(&log, &reference(scenario, 1000)),
            None,
            "run {}",
            spec.run
        );
    }
}

#[test]
fn setpoint_change_applies_from_its_tick_and_is_logged() {
    let mut spec = RunSpec::new("setpoint", "i", "lockstep", 0.5);
    spec.supervisor
        .extend(["--setpoint".into(), "0.25:0.5,-0.5".into()]);
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    assert_complete_log(&log, 500);
    let changes: Vec<(u64, [f64; 2])> = log.setpoints.iter().map(|(_, s)| *s).collect();
    let scenario = Scenario::preset("i").expect("preset");
    assert_eq!(
        changes,
        vec![(0, scenario.theta_d.into()), (250, [0.5, -0.5])]
    );
    for (_, torque) in &log.torques {
        let expected = if torque.seq < 250 {
            scenario.theta_d.into()
        } else {
            [0.5, -0.5]
        };
        assert_eq!(
            torque.theta_d, expected,
            "reference used for state {}",
            torque.seq
        );
    }
    // Before the change the run is the unchanged reference, bit for bit.
    let unchanged = reference("i", 250);
    assert_eq!(
        first_difference(
            &Log {
                states: log.states[..250].to_vec(),
                torques: log.torques[..250].to_vec(),
                ..Default::default()
            },
            &unchanged
        ),
        None
    );
}

#[test]
fn supervisor_prints_plain_status_lines_when_not_on_a_terminal() {
    let mut spec = RunSpec::new("status", "i", "realtime", 2.5);
    spec.supervisor.retain(|a| a != "--quiet");
    let outcome = spec.run_all();
    outcome.assert_success();
    let stderr = String::from_utf8_lossy(&outcome.of(Role::Supervisor).stderr).into_owned();
    let status: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("ticks/s  s2a p99"))
        .collect();
    assert!(status.len() >= 2, "{stderr}");
    assert!(
        !stderr.contains('\r'),
        "no carriage returns when stderr is not a terminal"
    );
    assert!(
        status[0].contains("/ 2.50 s") && status[0].contains("misses"),
        "{}",
        status[0]
    );
}

/// Asserts that the report counts as lost exactly what the log of a run of `ticks` (of `period_ns`) is
/// missing, stream by stream: the states and tick reports numbered 0 … ticks − 1 that are not in it, and
/// the torques missing from the controller's numbering (`count`) up to the last one logged (the supervisor
/// waits for that one). Returns the total.
fn assert_lost_is_what_the_log_misses(
    report: &armrt::report::Report,
    log: &Log,
    ticks: u64,
    period_ns: u64,
) -> u64 {
    use std::collections::BTreeSet;
    let missing = |what: &str, numbers: Vec<u64>, of: u64| {
        let distinct: BTreeSet<u64> = numbers.iter().copied().collect();
        assert_eq!(distinct.len(), numbers.len(), "{what}: logged twice");
        assert!(
            distinct.iter().all(|&n| n < of),
            "{what}: numbered past {of}"
        );
        of - distinct.len() as u64
    };
    let states = missing(
        "states",
        log.states.iter().map(|(t, _)| t / period_ns).collect(),
        ticks,
    );
    let tick_reports = missing(
        "tick reports",
        log.ticks.iter().map(|(_, t)| t.seq).collect(),
        ticks,
    );
    let published = log
        .torques
        .iter()
        .map(|(_, t)| t.count + 1)
        .max()
        .unwrap_or(0);
    let torques = missing(
        "torques",
        log.torques.iter().map(|(_, t)| t.count).collect(),
        published,
    );
    let logger = &report.logger;
    assert_eq!(
        (logger.state.lost, logger.tick.lost, logger.torque.lost),
        (states, tick_reports, torques),
        "lost (states, tick reports, torques) vs missing from the log: {logger:?}"
    );
    assert_eq!(logger.samples_lost, states + tick_reports + torques);
    logger.samples_lost
}

#[test]
fn a_logger_stalled_for_a_second_in_a_lockstep_run_slows_the_plant_and_loses_nothing() {
    // 100 000 ticks at well over 10 000 ticks/s: a 1 s stall is many times the logger's queue, so only the
    // plant's flow control keeps every sample.
    let spec = RunSpec::new("stall-ls", "i", "lockstep", 100.0);
    let report = spec.run_with_a_stall(Role::Supervisor, Duration::from_secs(1));
    let log = read_log(&spec.mcap());
    assert_eq!(
        assert_lost_is_what_the_log_misses(&report, &log, 100_000, 1_000_000),
        0,
        "{report:?}"
    );
    assert_eq!(log.states.len(), 100_000);
    assert_eq!(log.torques.len(), 100_000);
    assert_eq!(log.ticks.len(), 100_000);
    assert_eq!(log.errors.len(), 100_000, "one error sample per tick");
}

/// Realtime at 4 kHz: the logger's queues hold LOGGER_BUFFER periods, 1.024 s.
fn fast_realtime_spec(tag: &str) -> RunSpec {
    let mut spec = RunSpec::new(tag, "i", "realtime", 3.0);
    common::set_arg(&mut spec.plant, "--rate", "4000");
    // The run's misses on a loaded machine are not what this test is about.
    spec.plant
        .extend(["--safe-after".to_owned(), "0".to_owned()]);
    spec
}

const FAST_TICKS: u64 = 12_000;
const FAST_PERIOD_NS: u64 = 250_000;

#[test]
fn a_realtime_logger_stalled_for_less_than_its_queue_loses_nothing() {
    let spec = fast_realtime_spec("stall-rt");
    let stall = LOGGER_BUFFER as f64 / 4000.0 * 0.6;
    let report = spec.run_with_a_stall(Role::Supervisor, Duration::from_secs_f64(stall));
    let log = read_log(&spec.mcap());
    assert_eq!(
        assert_lost_is_what_the_log_misses(&report, &log, FAST_TICKS, FAST_PERIOD_NS),
        0,
        "{report:?}"
    );
    assert_eq!(log.states.len() as u64, FAST_TICKS);
    assert_eq!(log.ticks.len() as u64, FAST_TICKS);
}

#[test]
fn a_realtime_logger_stalled_for_longer_than_its_queue_counts_what_it_lost() {
    let spec = fast_realtime_spec("stall-rt-long");
    let stall = LOGGER_BUFFER as f64 / 4000.0 * 1.6;
    let report = spec.run_with_a_stall(Role::Supervisor, Duration::from_secs_f64(stall));
    let log = read_log(&spec.mcap());
    // Every state, tick report and torque is either in the log or counted as lost, never both.
    let lost = assert_lost_is_what_the_log_misses(&report, &log, FAST_TICKS, FAST_PERIOD_NS);
    assert!(lost > 0, "{report:?}");
    assert!(
        report.logger.state.lost > 0 && report.logger.tick.lost > 0,
        "{report:?}"
    );
}

/// A moving reference changes θd every tick; the torques carry it, and `/armrt/setpoint` records only where
/// the reference starts and where the supervisor changes it.
#[test]
fn a_moving_reference_logs_its_changes_on_the_setpoint_channel_not_every_tick() {
    let mut spec = RunSpec::new("moving-ref", "i", "lockstep", 1.0);
    spec.controller
        .extend(["--trajectory", "min-jerk", "--move-duration", "0.5"].map(String::from));
    spec.supervisor
        .extend(["--setpoint".into(), "0.75:0.5,-0.5".into()]);
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    let distinct_theta_d = log
        .torques
        .windows(2)
        .filter(|w| w[0].1.theta_d != w[1].1.theta_d)
        .count();
    assert!(
        distinct_theta_d > 400,
        "the reference moves: {distinct_theta_d} changes"
    );
    let changes: Vec<(u64, [f64; 2])> = log.setpoints.iter().map(|(_, s)| *s).collect();
    assert_eq!(
        changes,
        vec![(0, log.torques[0].1.theta_d), (750, [0.5, -0.5])]
    );
}

/// Tests read the report through its type; the JSON file's key names are what other tools (bench.py, a
/// user's scripts) read, so they are checked as text once.
#[test]
fn the_report_file_keeps_its_key_names() {
    let spec = RunSpec::new("report-keys", "i", "lockstep", 0.2);
    spec.run_all().assert_success();
    let path = spec.out.join(format!("{}.report.json", spec.run));
    let text = std::fs::read_to_string(&path).expect("report file");
    let json: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    for key in [
        "run",
        "mode",
        "ticks_expected",
        "ended_by",
        "dead_peers",
        "plant",
        "controller",
        "ticks_recorded",
        "deadline_misses",
        "misses_by_cause",
        "missed_ticks",
        "safe_mode",
        "wake_latency_ns",
        "sense_to_actuate_ns",
        "logger",
        "memory",
        "mcap_files",
    ] {
        assert!(json.get(key).is_some(), "no {key:?} in {text}");
    }
    assert_eq!(json["ended_by"], "completed");
    assert_eq!(json["logger"]["samples_lost"], 0);
}

/// A realtime run whose every state must reach the controller: with other tests on the two CPUs a starved
/// controller's queue once dropped 64 states (a fresh-clone run). Run alone (scripts/test.sh).
mod timing_sensitive {
    use super::*;

    #[test]
    fn realtime_run_has_latency_figures_and_matches_lockstep_until_the_first_miss() {
        let spec = RunSpec::new("rt", "i", "realtime", 2.0);
        spec.run_all().assert_success();
        let report = spec.report();
        let ticks = report.ticks_recorded;
        assert!(
            (1999..=2001).contains(&ticks),
            "{ticks} ticks in 2 s at 1 kHz"
        );
        let log = read_log(&spec.mcap());
        let skipped = report.controller_states_skipped;
        let torques = log.torques.len() as u64;
        // Every state is answered or skipped; under heavy load the answer to the very last state may come
        // after the supervisor's grace period and is then not in the run.
        assert!(
            torques + skipped == ticks || torques + skipped + 1 == ticks,
            "{torques} torques + {skipped} skipped for {ticks} states"
        );
        // The report's figures are the log's per-tick stamps, summarized.
        assert_eq!(log.ticks.len() as u64, ticks, "one tick report per tick");
        common::assert_latency_figures_match_the_log(&report, &log);
        assert_eq!(report.logger.samples_lost, 0);

        let lockstep = reference("i", ticks);
        let missed: Vec<u64> = report.missed_ticks.clone();
        assert_eq!(missed.len() as u64, report.deadline_misses);
        match missed.first() {
            None => assert_eq!(
                first_difference(&log, &lockstep),
                None,
                "a run without misses is bit-exact"
            ),
            Some(&first_miss) => {
                // The torque answering state `first_miss` was not applied, so state first_miss + 1 differs.
                let diff =
                    first_difference(&log, &lockstep).expect("a miss changes the trajectory");
                assert_eq!(
                    diff,
                    first_miss + 1,
                    "first difference vs first miss {first_miss}"
                );
            }
        }
    }
}
