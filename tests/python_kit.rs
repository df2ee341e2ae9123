//! The armrt Python package (python/armrt) as a user meets it: examples/python/arm_plant.py, a plant of about
//! 30 lines on the package's Plant base class, runs as a process with the real controller and supervisor,
//! directly and through scripts/run.sh. The physics is the example's; the options, handshake, lockstep,
//! deadlines, watchdog and reports are the base class's. (The MuJoCo plant, on the same base class, is
//! tests/mujoco_plant.rs.)

mod common;

use armrt::report::Peer;

use armrt::sim::settling_time;
use common::{read_log, repo_root, set_arg, venv_python, wait_with_timeout, Log, Role, RunSpec};
use std::process::{Command, Output};
use std::time::Duration;

const EXAMPLE: &str = "examples/python/arm_plant.py";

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

/// Every state k of the log is answered by the torque for state k, which echoes that state's stamp.
fn assert_every_state_has_its_torque(log: &Log, ticks: usize) {
    assert_eq!(log.states.len(), ticks, "states logged");
    assert_eq!(log.torques.len(), ticks, "torques logged");
    for (k, ((_, state), (_, torque))) in log.states.iter().zip(&log.torques).enumerate() {
        assert_eq!(
            torque.seq, k as u64,
            "the torque logged {k}th answers state {k}"
        );
        let stamp = state.sec as u64 * 1_000_000_000 + u64::from(state.nanosec);
        assert_eq!(
            torque.state_stamp_ns, stamp,
            "the torque for state {k} echoes its stamp"
        );
    }
}

/// Both joints within 2 % of their initial error from `by` seconds on.
fn assert_settled(log: &Log, by: f64) {
    let times: Vec<f64> = log.errors.iter().map(|(t, _)| *t as f64 / 1e9).collect();
    for joint in 0..2 {
        let errors: Vec<f64> = log.errors.iter().map(|(_, (_, e))| e[joint]).collect();
        let settled = settling_time(&times, &errors, 0.02)
            .unwrap_or_else(|| panic!("joint {joint} did not settle"));
        assert!(settled <= by, "joint {joint} settled (2 %) at {settled} s");
    }
}

#[test]
fn the_python_example_plant_settles_in_lockstep_and_agrees_with_the_rust_plant() {
    let python = RunSpec::new("py-ex-ii", "ii", "lockstep", 3.0).with_python_plant(EXAMPLE);
    let rust = RunSpec::new("py-rs-ii", "ii", "lockstep", 3.0);
    python.run_all().assert_success();
    rust.run_all().assert_success();
    let report = python.report();
    let plant = report.head.plant;
    assert!(
        plant.starts_with("arm_plant (1000 Hz, lockstep): m1 1 kg"),
        "the report names the plant that ran: {plant}"
    );
    assert_eq!(report.ticks_recorded, 3000);
    assert_eq!(report.deadline_misses, 0);
    assert_eq!(report.logger.samples_lost, 0);
    let log = read_log(&python.mcap());
    assert_every_state_has_its_torque(&log, 3000);
    assert_eq!(log.errors.len(), 3000);
    assert_settled(&log, 1.6);
    // The same model and integrator in another language: the same trajectory but for the rounding.
    let difference = max_theta_difference(&read_log(&rust.mcap()), &log);
    eprintln!("scenario ii: arm_plant.py vs armrt-plant, max |Δθ| over 3 s = {difference:e} rad");
    assert!(difference <= 1e-9, "max |Δθ| = {difference:e} rad");
}

#[test]
fn the_python_example_plant_brakes_in_safe_mode_when_the_controller_dies() {
    // 100 Hz: wide timing margins for an interpreter, so the only misses are the dead controller's.
    let mut spec = RunSpec::new("py-ex-safe", "ii", "realtime", 4.0).with_python_plant(EXAMPLE);
    set_arg(&mut spec.plant, "--rate", "100");
    set_arg(&mut spec.plant, "--safe-damping", "20");
    let (supervisor, mut supervisor_lines) = spec.spawn_watched(Role::Supervisor);
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    supervisor_lines.wait_for_progress();
    // SAFETY: kill(2) on our own child process.
    unsafe { libc::kill(controller.id() as i32, libc::SIGKILL) };
    let _ = wait_with_timeout(controller, Duration::from_secs(5));
    let plant_out = wait_with_timeout(plant, Duration::from_secs(30));
    let supervisor_out = wait_with_timeout(supervisor, Duration::from_secs(30));
    assert!(plant_out.status.success(), "{}", stderr(&plant_out));
    assert_eq!(
        supervisor_out.status.code(),
        Some(3),
        "a dead peer: {}",
        supervisor_lines.all()
    );
    let report = spec.report();
    assert_eq!(report.head.dead_peers[0].peer, Peer::Controller);
    let safe_from = report.safe_mode_from_tick.expect("safe mode");
    assert_eq!(
        report.safe_mode[0].until_tick, None,
        "to the end of the run"
    );

    let log = read_log(&spec.mcap());
    assert_eq!(log.states.len(), 400);
    assert_eq!(log.ticks.len(), 400);
    for (_, tick) in &log.ticks {
        assert_eq!(
            tick.flags & 2 != 0,
            tick.seq >= safe_from,
            "safe-mode flag of tick {}",
            tick.seq
        );
    }
    // The watchdog's rule: the 20 (--safe-after) controller misses before it, the plant's own lateness
    // (outcome 4) neither counting nor resetting.
    let outcomes: Vec<u8> = log.ticks[..=safe_from as usize]
        .iter()
        .rev()
        .map(|(_, t)| t.outcome)
        .filter(|&o| o != 4)
        .take(20)
        .collect();
    assert!(
        outcomes.len() == 20 && outcomes.iter().all(|&o| o == 2 || o == 3),
        "outcomes before safe mode at {safe_from}: {outcomes:?}"
    );
    // The base class's brake τ = G(θ) − Kd θ̇ on the state before (M = L = 1, g = 9.81, Kd = 20).
    let before = log.states[safe_from as usize - 1..].iter();
    let after = log.states[safe_from as usize..].iter();
    for (k, ((_, previous), (_, state))) in (safe_from..).zip(before.zip(after)) {
        let (theta, omega) = (&previous.position, &previous.velocity);
        let g2 = -9.81 * (theta[0] + theta[1]).sin();
        let g1 = -2.0 * 9.81 * theta[0].sin() + g2;
        let brake = [g1 - 20.0 * omega[0], g2 - 20.0 * omega[1]];
        for (applied, expected) in state.effort.iter().zip(brake) {
            assert!(
                (applied - expected).abs() <= 1e-9,
                "tick {k}: applied {applied}, brake {expected}"
            );
        }
    }
    let last = &log.states.last().expect("states").1;
    let speed = last.velocity[0].abs().max(last.velocity[1].abs());
    assert!(speed < 1e-3, "the arm is at rest at the end: |θ̇| = {speed}");
}

#[test]
fn run_script_runs_the_python_example_plant_with_the_configs_plant_section() {
    let plant = format!(
        "{} {}",
        venv_python().display(),
        repo_root().join(EXAMPLE).display()
    );
    let (report, out, run) =
        common::run_foreign_plant_with_the_constrained_config("py-ex-script", &plant);
    let plant = report.head.plant;
    // The config's torque limit is the base class's option: every Python plant takes it.
    assert!(
        plant.starts_with("arm_plant (1000 Hz, lockstep)"),
        "{plant}"
    );
    assert!(plant.contains("torque limit ±50,±50 N·m"), "{plant}");
    assert_eq!(report.head.mode, "lockstep");
    assert_eq!(report.ticks_recorded, 500);
    let log = read_log(&out.join(format!("{run}.mcap")));
    assert_every_state_has_its_torque(&log, 500);
    assert!(
        log.states
            .iter()
            .all(|(_, s)| s.effort.iter().all(|tau| tau.abs() <= 50.0)),
        "every applied torque within the limits"
    );
}

#[test]
fn the_python_example_plant_refuses_bad_options_with_one_line_and_status_2() {
    for (args, needle) in [
        (
            &["--run", "x", "--m1", "-1"][..],
            "arm_plant: error: --m1 -1.0 must be greater than zero",
        ),
        (&["--run", "x", "--rate", "2e6"][..], "--rate 2000000.0 Hz"),
        (
            &["--run", "x", "--safe-after", "-3"][..],
            "--safe-after -3 must be ≥ 0",
        ),
        (&["--run", "x", "--theta0", "1"][..], "--theta0"),
        // An option of the MuJoCo plant's, not of the base class.
        (
            &["--run", "x", "--payload", "0.2"][..],
            "unrecognized arguments: --payload 0.2",
        ),
        (&["--scenario", "i"][..], "--run"),
    ] {
        let out = Command::new(venv_python())
            .arg(repo_root().join(EXAMPLE))
            .args(args)
            .output()
            .expect("run arm_plant.py");
        let message = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {message}");
        assert!(
            message.contains(needle),
            "{message:?} should mention {needle:?}"
        );
        assert_eq!(message.trim_end().lines().count(), 1, "one line: {message}");
    }
}
