//! The plant swapped for one that shares no code with armrt-plant: scripts/plants/mujoco_plant.py, a
//! Python process that simulates the arm with MuJoCo and speaks docs/protocol.md over iceoryx2's
//! Python bindings (the armrt Python package's Plant base class, python/armrt). Also the contract's
//! enforcement: mismatched types, bad tick numbers, NaN states.

use crate::common;

use armrt::study::sim::settling_time;
use common::{read_log, repo_root, venv_python, wait_with_timeout, Log, Role, RunSpec};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

const TICKS_3S: usize = 3000;

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn max_theta_difference(a: &Log, b: &Log) -> f64 {
    assert_eq!(a.states.len(), b.states.len());
    a.states
        .iter()
        .zip(&b.states)
        .flat_map(|((_, x), (_, y))| (0..2).map(move |j| (x.position[j] - y.position[j]).abs()))
        .fold(0.0, f64::max)
}

/// Runs the same lockstep scenario with the Rust plant and with the MuJoCo plant.
fn lockstep_pair(scenario: &str) -> (RunSpec, Log, Log) {
    let rust = RunSpec::new(&format!("rs-{scenario}"), scenario, "lockstep", 3.0);
    let mujoco =
        RunSpec::new(&format!("mj-{scenario}"), scenario, "lockstep", 3.0).with_mujoco_plant();
    rust.run_all().assert_success();
    mujoco.run_all().assert_success();
    let (rust_log, mujoco_log) = (read_log(&rust.mcap()), read_log(&mujoco.mcap()));
    (mujoco, rust_log, mujoco_log)
}

fn mujoco_lockstep_settles_and_agrees_with_the_rust_plant(scenario: &str) {
    let (mujoco, rust_log, log) = lockstep_pair(scenario);
    let report = mujoco.report();
    assert!(
        report.head.plant.contains("MuJoCo"),
        "the report names the plant that ran: {}",
        report.head.plant
    );
    assert_eq!(report.ticks_recorded, TICKS_3S as u64);
    assert_eq!(report.deadline_misses, 0);
    assert_eq!(report.logger.samples_lost, 0);
    assert_eq!(log.states.len(), TICKS_3S);
    assert_eq!(log.torques.len(), TICKS_3S);
    assert_eq!(log.errors.len(), TICKS_3S);

    let times: Vec<f64> = log.errors.iter().map(|(t, _)| *t as f64 / 1e9).collect();
    for joint in 0..2 {
        let errors: Vec<f64> = log.errors.iter().map(|(_, (_, e))| e[joint]).collect();
        let settled = settling_time(&times, &errors, 0.02)
            .unwrap_or_else(|| panic!("joint {joint} did not settle within 3 s"));
        assert!(settled <= 1.6, "joint {joint} settled (2 %) at {settled} s");
    }
    let difference = max_theta_difference(&rust_log, &log);
    eprintln!("scenario {scenario}: MuJoCo vs armrt-plant, max |Δθ| over 3 s = {difference:e} rad");
    assert!(difference <= 1e-6, "max |Δθ| = {difference:e} rad");
    assert!(
        difference > 0.0,
        "bit-identical trajectories: the MuJoCo plant cannot have run"
    );
}

#[test]
fn mujoco_plant_scenario_i_settles_and_agrees_with_the_rust_plant_within_1e6_rad() {
    mujoco_lockstep_settles_and_agrees_with_the_rust_plant("i");
}

#[test]
fn mujoco_plant_scenario_ii_settles_and_agrees_with_the_rust_plant_within_1e6_rad() {
    mujoco_lockstep_settles_and_agrees_with_the_rust_plant("ii");
}

/// Scenario (ii), lockstep, 3 s, with the plant's actuators limited to ±50 N·m and `controller` options.
fn limited_run(tag: &str, mujoco: bool, controller: &[&str]) -> (RunSpec, Log) {
    let mut spec = RunSpec::new(tag, "ii", "lockstep", 3.0);
    if mujoco {
        spec = spec.with_mujoco_plant();
    }
    spec.plant.extend(["--torque-limit".into(), "50,50".into()]);
    spec.controller
        .extend(controller.iter().map(|s| s.to_string()));
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    (spec, log)
}

/// Largest applied |τ| (the states' effort) over the run, per joint.
fn peak_applied(log: &Log) -> [f64; 2] {
    let mut peak = [0.0f64; 2];
    for (_, state) in &log.states {
        for (p, tau) in peak.iter_mut().zip(&state.effort) {
            *p = p.max(tau.abs());
        }
    }
    peak
}

#[test]
fn mujoco_plant_saturates_its_actuators_at_the_torque_limit() {
    // The seed law asks for 120 N·m at the start of scenario (ii).
    let (spec, log) = limited_run("mj-sat", true, &[]);
    assert!(log.torques.iter().any(|(_, t)| t.tau[0].abs() > 100.0));
    let peak = peak_applied(&log);
    assert_eq!(peak[0], 50.0, "joint 1 clipped at its limit");
    assert!(peak[1] <= 50.0, "joint 2: {}", peak[1]);
    assert!(spec
        .report()
        .head
        .plant
        .contains("torque limit ±50,±50 N·m"));
}

#[test]
fn the_constrained_law_on_mujoco_with_torque_limits_agrees_with_the_rust_plant_within_1e6_rad() {
    let law = [
        "--law",
        "constrained",
        "--torque-limit",
        "50,50",
        "--solve-budget-us",
        "5000000",
    ];
    let (_, mujoco) = limited_run("mj-mpc", true, &law);
    let (_, rust) = limited_run("rs-mpc", false, &law);
    let difference = max_theta_difference(&rust, &mujoco);
    eprintln!(
        "constrained MPC, ±50 N·m: MuJoCo vs armrt-plant, max |Δθ| over 3 s = {difference:e} rad"
    );
    assert!(difference <= 1e-6, "max |Δθ| = {difference:e} rad");
    assert!(
        mujoco
            .torques
            .iter()
            .all(|(_, t)| t.tau.iter().all(|x| x.abs() <= 50.0)),
        "every commanded torque inside the limits"
    );
}

#[test]
fn with_payload_and_friction_mujoco_and_the_rust_plant_agree_within_1e6_rad() {
    let variant = ["--payload", "0.2", "--friction", "0.5,0.25"].map(String::from);
    let mut logs = Vec::new();
    for mujoco in [true, false] {
        let mut spec = RunSpec::new(
            if mujoco { "mj-variant" } else { "rs-variant" },
            "ii",
            "lockstep",
            3.0,
        );
        if mujoco {
            spec = spec.with_mujoco_plant();
        }
        spec.plant.extend(variant.clone());
        spec.run_all().assert_success();
        let plant = spec.report().head.plant;
        assert!(
            plant.contains("payload 0.2 kg") && plant.contains("friction"),
            "{plant}"
        );
        logs.push(read_log(&spec.mcap()));
    }
    let difference = max_theta_difference(&logs[0], &logs[1]);
    eprintln!("payload 0.2 kg, friction 0.5,0.25: MuJoCo vs armrt-plant, max |Δθ| over 3 s = {difference:e} rad");
    assert!(difference <= 1e-6, "max |Δθ| = {difference:e} rad");
    // The variant changed the motion (the controller's nominal model knows neither).
    let plain = RunSpec::new("rs-plain", "ii", "lockstep", 3.0);
    plain.run_all().assert_success();
    let effect = max_theta_difference(&read_log(&plain.mcap()), &logs[1]);
    assert!(effect > 1e-3, "the variant moved θ by {effect:e} rad only");
}

/// A Python plant whose StateSample differs from docs/protocol.md (`change`: "name" or "size").
/// It opens the state service and then waits, so that a Rust peer meets the wrong type.
fn mismatched_plant(run: &str, change: &str, hold_s: f64) -> Command {
    let script = format!(
        r#"
import ctypes, time
from armrt import protocol as ap

fields = list(ap.StateSample._fields_)
name = "armrt.StateSample.v1"
if {change:?} == "name":
    name = "armrt.StateSample.v0"
else:
    fields.append(("extra", ctypes.c_uint64))

class StateSample(ctypes.Structure):
    _fields_ = fields
    @staticmethod
    def type_name():
        return name

try:
    node = ap.node("plant", {run:?})
    keep = ap.publisher(node, {run:?}, "state", StateSample)
except ap.ContractError as e:
    ap.fail("mismatched_plant", e)
print("opened", flush=True)
time.sleep({hold_s})
"#
    );
    let mut command = Command::new(venv_python());
    command
        .args(["-c", &script])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    command
}

/// The mismatched plant creates the service first; the controller then refuses to join it.
fn controller_refuses_state_type(change: &str, differs_in: &str, shown: &str) {
    let spec = RunSpec::new(&format!("mismatch-{change}"), "i", "lockstep", 1.0);
    let mut plant = mismatched_plant(&spec.run, change, 5.0)
        .spawn()
        .expect("spawn the mismatched plant");
    let mut line = String::new();
    {
        use std::io::BufRead;
        let stdout = plant.stdout.as_mut().expect("stdout");
        std::io::BufReader::new(stdout)
            .read_line(&mut line)
            .expect("read");
    }
    assert_eq!(
        line.trim(),
        "opened",
        "the mismatched plant created the service"
    );
    let controller = wait_with_timeout(spec.spawn(Role::Controller), Duration::from_secs(20));
    let _ = plant.kill();
    let _ = plant.wait();
    let message = stderr(&controller);
    assert_eq!(controller.status.code(), Some(3), "{message}");
    for needle in [
        "armrt/",
        "/state",
        shown,
        "armrt.StateSample.v1",
        differs_in,
        "docs/protocol.md",
    ] {
        assert!(
            message.contains(needle),
            "{message:?} should mention {needle:?}"
        );
    }
    assert!(!message.contains("panicked"), "{message}");
}

#[test]
fn controller_refuses_a_plant_whose_state_type_name_differs_and_says_so() {
    controller_refuses_state_type("name", "differs in type name", "armrt.StateSample.v0");
}

#[test]
fn controller_refuses_a_plant_whose_state_size_differs_and_says_so() {
    controller_refuses_state_type("size", "differs in size", "96 bytes");
}

/// Waits (10 s at most) until the publish-subscribe service `name` exists, or `child` has exited.
fn wait_for_service(name: &str, child: &mut std::process::Child) {
    use iceoryx2::prelude::*;
    let service: ServiceName = name.try_into().expect("a service name");
    let began = std::time::Instant::now();
    while began.elapsed() < Duration::from_secs(10) {
        if child.try_wait().ok().flatten().is_some() {
            return;
        }
        let exists = ipc::Service::does_exist(
            &service,
            Config::global_config(),
            MessagingPattern::PublishSubscribe,
        );
        if exists.unwrap_or(false) {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no service {name} within 10 s");
}

#[test]
fn a_python_plant_with_another_state_type_is_refused_by_a_running_pipeline() {
    let mut spec = RunSpec::new("mismatch-late", "i", "lockstep", 1.0);
    common::set_arg(&mut spec.supervisor, "--peer-timeout", "3");
    let mut supervisor = spec.spawn(Role::Supervisor);
    // The pipeline is running once the supervisor has created the run's state service (with the real
    // StateSample type): only then is there a service for the plant to be refused by.
    wait_for_service(
        &armrt::protocol::service_name(&spec.run, armrt::protocol::TOPIC_STATE),
        &mut supervisor,
    );
    let plant = mismatched_plant(&spec.run, "size", 0.0)
        .output()
        .expect("run the mismatched plant");
    let message = stderr(&plant);
    assert_eq!(plant.status.code(), Some(3), "{message}");
    assert!(message.contains("IncompatibleTypes"), "{message}");
    assert!(message.contains("96 bytes"), "{message}");
    assert!(!message.contains("Traceback"), "{message}");
    let supervisor = wait_with_timeout(supervisor, Duration::from_secs(20));
    assert_eq!(supervisor.status.code(), Some(3));
    assert!(stderr(&supervisor).contains("no plant"));
}

/// A realtime MuJoCo run at 100 Hz (wide timing margins) with contract-breaking faults injected.
fn faulty_run(tag: &str, faults: &[&str]) -> (RunSpec, common::Outcome) {
    let mut spec = RunSpec::new(tag, "i", "realtime", 1.0).with_mujoco_plant();
    common::set_arg(&mut spec.plant, "--rate", "100");
    for fault in faults {
        spec.plant.push("--fault".into());
        spec.plant.push((*fault).into());
    }
    let outcome = spec.run_all();
    (spec, outcome)
}

#[test]
fn a_nan_state_is_refused_by_the_controller_and_reported_by_the_supervisor() {
    let (spec, outcome) = faulty_run("nan", &["nan:50"]);
    let supervisor = outcome.of(Role::Supervisor);
    let controller = outcome.of(Role::Controller);
    assert_eq!(supervisor.status.code(), Some(3), "{}", stderr(supervisor));
    assert!(
        stderr(supervisor).contains("1 non-finite states (first at tick 50"),
        "{}",
        stderr(supervisor)
    );
    assert!(controller.status.success(), "{}", stderr(controller));
    assert!(
        stderr(controller).contains("refused 1 non-finite states"),
        "{}",
        stderr(controller)
    );
    for (_, out) in &outcome.outputs {
        assert!(!stderr(out).contains("panicked"), "{}", stderr(out));
    }
    let log = read_log(&spec.mcap());
    assert!(
        log.torques.iter().all(|(_, t)| t.seq != 50),
        "no torque answers the NaN state"
    );
    assert!(
        log.torques
            .iter()
            .all(|(_, t)| t.tau.iter().all(|x| x.is_finite())),
        "every torque is finite"
    );
    let report = spec.report();
    assert_eq!(report.plant_contract.non_finite_states, 1);
    assert!(
        report.missed_ticks.contains(&50),
        "the unanswered state is a deadline miss: {:?}",
        report.missed_ticks
    );
}

#[test]
fn repeated_and_out_of_order_tick_numbers_are_detected_and_reported() {
    let (spec, outcome) = faulty_run("seq", &["repeat:30", "reorder:60"]);
    let supervisor = outcome.of(Role::Supervisor);
    assert_eq!(supervisor.status.code(), Some(3), "{}", stderr(supervisor));
    let message = stderr(supervisor);
    assert!(message.contains("1 repeated, 1 out-of-order"), "{message}");
    assert!(message.contains("first at tick 30: repeated"), "{message}");
    let report = spec.report();
    assert_eq!(report.plant_contract.repeated_ticks, 1);
    assert_eq!(report.plant_contract.out_of_order_ticks, 1);
    assert_eq!(report.logger.state.lost, 0);
}

/// A foreign plant's `fault` at tick 40 is a contract violation: exit 3, one line naming it, and the
/// report counts it under `counter`.
fn contract_violation(tag: &str, fault: &str, counter: &str, needle: &str) {
    let (spec, outcome) = faulty_run(tag, &[fault]);
    let supervisor = outcome.of(Role::Supervisor);
    let message = stderr(supervisor);
    assert_eq!(supervisor.status.code(), Some(3), "{message}");
    assert!(
        message.contains("the plant broke the contract") && message.contains(needle),
        "{message}"
    );
    assert!(message.contains("first at tick 40"), "{message}");
    assert!(!message.contains("panicked"), "{message}");
    let report = spec.report();
    let c = &report.plant_contract;
    let count = match counter {
        "implausible_stamps" => c.implausible_stamps,
        "invalid_outcomes" => c.invalid_outcomes,
        "repeated_ticks" => c.repeated_ticks,
        "out_of_order_ticks" => c.out_of_order_ticks,
        "non_finite_states" => c.non_finite_states,
        other => panic!("no contract counter {other}"),
    };
    assert_eq!(count, 1, "{counter}: {c:?}");
    assert_eq!(report.controller_contract.implausible_stamps, 0);
}

#[test]
fn a_state_stamped_zero_is_a_contract_violation() {
    contract_violation(
        "zero-stamp",
        "zero-stamp:40",
        "implausible_stamps",
        "state stamp is zero",
    );
}

#[test]
fn a_state_stamped_before_the_previous_one_is_a_contract_violation() {
    contract_violation(
        "stale-stamp",
        "stale-stamp:40",
        "implausible_stamps",
        "earlier than the previous state's",
    );
}

#[test]
fn a_state_stamped_in_the_future_is_a_contract_violation() {
    contract_violation(
        "future-stamp",
        "future-stamp:40",
        "implausible_stamps",
        "later than the supervisor's clock",
    );
}

#[test]
fn a_tick_report_outcome_outside_0_to_4_is_a_contract_violation() {
    contract_violation(
        "bad-outcome",
        "bad-outcome:40",
        "invalid_outcomes",
        "outcome 300 is not 0–4",
    );
}

#[test]
fn the_supervisor_waits_for_a_last_tick_report_that_follows_the_last_state() {
    // 1 s at 100 Hz: tick 99 is the last; its report comes 100 ms after its state and torque.
    let (spec, outcome) = faulty_run("late-report", &["late-report:99"]);
    let supervisor = outcome.of(Role::Supervisor);
    assert!(supervisor.status.success(), "{}", stderr(supervisor));
    let report = spec.report();
    assert_eq!(report.ticks_recorded, 100);
    assert_eq!(report.wake_latency_ns.count, 100, "every tick report");
    assert_eq!(report.logger.samples_lost, 0);
    let log = read_log(&spec.mcap());
    assert_eq!(log.ticks.last().map(|(_, t)| t.seq), Some(99));
}

#[test]
fn mujoco_plant_refuses_bad_parameters_with_one_line_and_status_2() {
    for (args, needle) in [
        (
            &["--run", "x", "--m1", "-1"][..],
            "--m1 -1.0 must be greater than zero",
        ),
        (&["--run", "x", "--rate", "0"][..], "--rate 0.0 Hz"),
        (&["--run", "x", "--fault", "boom:3"][..], "--fault 'boom:3'"),
        (
            &["--run", "x", "--torque-limit", "0,5"][..],
            "--torque-limit 0,5 must be two positive numbers",
        ),
        (
            &["--run", "x", "--payload", "-1"][..],
            "--payload -1 kg must be a finite number ≥ 0",
        ),
        (
            &["--run", "x", "--friction", "0,-1"][..],
            "--friction 0,-1 must be two numbers ≥ 0",
        ),
    ] {
        let out = Command::new(venv_python())
            .arg(repo_root().join("scripts/plants/mujoco_plant.py"))
            .args(args)
            .output()
            .expect("run mujoco_plant.py");
        let message = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {message}");
        assert!(
            message.contains(needle),
            "{message:?} should mention {needle:?}"
        );
        assert!(!message.contains("Traceback"), "{message}");
    }
}

#[test]
fn run_script_hands_the_configs_plant_section_to_a_foreign_plant_and_the_command_line_wins() {
    let (report, _, _) = common::run_foreign_plant_with_the_constrained_config(
        "mj-config",
        "scripts/plants/mujoco-plant",
    );
    let plant = report.head.plant;
    // torque-limit from the config's [plant]; lockstep from the command line over the config's realtime.
    assert!(plant.contains("MuJoCo"), "{plant}");
    assert!(plant.contains("torque limit ±50,±50 N·m"), "{plant}");
    assert!(plant.contains("lockstep"), "{plant}");
    assert_eq!(report.head.mode, "lockstep");
}

/// Tests whose assertions need CPU headroom (no miss, exact miss ticks, a latency bound): scripts/test.sh
/// runs them alone, one at a time, after every other test.
mod timing_sensitive {
    use super::*;

    #[test]
    fn mujoco_plant_runs_in_realtime_at_1khz_and_the_report_has_timing_figures() {
        let spec = RunSpec::new("mj-rt", "i", "realtime", 2.0).with_mujoco_plant();
        spec.run_all().assert_success();
        let report = spec.report();
        eprintln!(
            "MuJoCo plant realtime 1 kHz: wake {:?}, s2a {:?}, misses {}",
            report.wake_latency_ns, report.sense_to_actuate_ns, report.deadline_misses
        );
        assert_eq!(report.ticks_recorded, 2000);
        assert_eq!(report.head.mode, "realtime");
        assert_eq!(report.wake_latency_ns.count, 2000, "one wake-up per tick");
        assert_eq!(report.period_deviation_ns.count, 1999);
        // Every state is answered or skipped as stale (the answer to the very last one may come after the
        // supervisor's grace period under load; beside other tests, two were seen to).
        let log = read_log(&spec.mcap());
        let torques = log.torques.len() as u64;
        let skipped = report.controller_states_skipped;
        assert!(
            (1999..=2000).contains(&(torques + skipped)),
            "{torques} torques + {skipped} skipped for 2000 states"
        );
        common::assert_latency_figures_match_the_log(&report, &log);
        // Misses are counted, not bounded (an interpreter on a loaded 2-CPU machine misses 2-12 % of the ticks
        // here): the report's count and causes are exactly the log's per-tick outcomes.
        let outcomes = |wanted: u8| {
            log.ticks
                .iter()
                .filter(|(_, t)| t.outcome == wanted)
                .count() as u64
        };
        let causes = &report.misses_by_cause;
        assert_eq!(causes.torque_late, outcomes(2), "late");
        assert_eq!(causes.torque_missing, outcomes(3), "missing");
        assert_eq!(causes.plant_woke_late, outcomes(4), "plant late");
        assert_eq!(
            report.deadline_misses,
            outcomes(2) + outcomes(3) + outcomes(4)
        );
        assert_eq!(report.logger.samples_lost, 0);
    }
}
