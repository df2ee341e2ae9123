//! A controller leaves a running run and another takes its place (docs/usage.md, "Swap a controller"): real
//! processes, real SIGKILL and SIGTERM, the log read back.

use crate::common;

use common::{
    assert_replays_bit_for_bit, bin, expected_safe_mode, logged_safe_mode, read_log,
    wait_with_timeout, Role, RunSpec,
};
use std::process::{Command, Output};
use std::time::Duration;

fn signal(child: &std::process::Child, signal: i32) {
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, signal) };
}

fn succeeded(out: &Output, who: &str) {
    assert!(
        out.status.success(),
        "{who}: {:?}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `armrt diff A B` exits 0: the two logs are the same bits on every compared channel.
fn assert_same_bits(a: &std::path::Path, b: &std::path::Path) {
    let diff = crate::common::program("armrt diff")
        .arg(a)
        .arg(b)
        .output()
        .expect("run armrt diff");
    assert_eq!(
        diff.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&diff.stdout)
    );
}

/// A lockstep run whose controller holds its answer to state 500 back for 5 s: long enough for the test to
/// take it out of the run there, whatever the machine's speed.
fn lockstep_held_at_500(tag: &str) -> RunSpec {
    let mut spec = RunSpec::new(tag, "ii", "lockstep", 2.0);
    spec.controller
        .extend(["--inject-delay".into(), "500:5000000".into()]);
    spec
}

/// Runs `spec` with its controller taken out by `how` while it holds state 500 back, and `replacement`
/// (armrt-controller's arguments, or another program's) started in its place; returns the supervisor's
/// stderr.
fn swap_in_lockstep(spec: &RunSpec, how: i32, replacement: Command) -> String {
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    // The first progress line comes a second into the run: the plant waits for torque 500 by then.
    lines.wait_for_progress();
    signal(&controller, how);
    let _ = wait_with_timeout(controller, Duration::from_secs(10));
    let mut replacement = replacement;
    let replacement = replacement
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn the replacement controller");
    succeeded(
        &wait_with_timeout(replacement, Duration::from_secs(60)),
        "replacement",
    );
    succeeded(&wait_with_timeout(plant, Duration::from_secs(60)), "plant");
    let out = wait_with_timeout(supervisor, Duration::from_secs(60));
    let err = lines.all();
    assert!(out.status.success(), "supervisor: {:?}\n{err}", out.status);
    err
}

fn armrt_controller(spec: &RunSpec) -> Command {
    let mut command = Command::new(bin("armrt-controller"));
    command.args(["--run", &spec.run, "--scenario", "ii"]);
    command
}

#[test]
fn a_lockstep_run_whose_controller_is_killed_and_replaced_gives_the_bits_of_the_uninterrupted_run()
{
    let whole = RunSpec::new("swap-whole", "ii", "lockstep", 2.0);
    whole.run_all().assert_success();
    let swapped = lockstep_held_at_500("swap-killed");
    let err = swap_in_lockstep(&swapped, libc::SIGKILL, armrt_controller(&swapped));
    assert!(err.contains("joined run"), "{err}");
    assert_same_bits(&whole.mcap(), &swapped.mcap());
    let report = swapped.report();
    assert_eq!(report.ticks_recorded, 2000);
    assert_eq!(
        report.logger.samples_lost, 0,
        "the restart of the torque count is no loss"
    );
    let stretches = &report.head.controllers;
    assert_eq!(stretches.len(), 2, "{stretches:?}");
    assert_eq!(
        (stretches[0].last_tick, stretches[1].first_tick),
        (Some(499), Some(500)),
        "the replacement answered the state its predecessor held back"
    );
    assert!(stretches[0].left.is_some() && stretches[1].left.is_none());
    assert_eq!(stretches[1].last_tick, Some(1999));
}

#[test]
fn a_join_and_a_leave_are_logged_on_armrt_peers_with_their_ticks() {
    let spec = lockstep_held_at_500("swap-peers");
    let _ = swap_in_lockstep(&spec, libc::SIGKILL, armrt_controller(&spec));
    let log = armrt::log::read::read_recorded(&spec.mcap()).expect("read the log");
    let events: Vec<(&str, u64)> = log
        .peers
        .iter()
        .map(|e| (e.event.as_str(), e.after_tick))
        .collect();
    assert_eq!(events, [("leave", 500), ("join", 500)], "{:?}", log.peers);
    let report = spec.report();
    assert_eq!(log.peers[1].pid, report.head.controllers[1].pid);
    assert!(
        log.peers[1].description.starts_with("armrt-controller "),
        "{:?}",
        log.peers[1]
    );
    let text = report.text();
    assert!(text.contains("CONTROLLER 2 (pid"), "{text}");
    assert!(
        text.contains("HANDED OVER: a controller died") && !text.contains("DEAD PEER"),
        "a handover is not headlined as a dead peer: {text}"
    );
    // The official Python reader (mcap-ros2-support) decodes the channel from its embedded schema.
    let decoded = common::python_decode(&spec.mcap());
    let peers = &decoded["topics"]["/armrt/peers"];
    assert_eq!(peers["count"], 2, "{decoded}");
    assert_eq!(peers["first"]["event"], "leave", "{decoded}");
    assert_eq!(peers["first"]["after_tick"], 500, "{decoded}");
}

#[test]
fn the_rust_kits_pd_controller_can_take_the_place_of_fl_mpc_after_a_sigterm() {
    let spec = lockstep_held_at_500("swap-pd");
    let mut pd = Command::new(bin_example("pd_controller"));
    pd.args(["--run", &spec.run, "--scenario", "ii"]);
    let _ = swap_in_lockstep(&spec, libc::SIGTERM, pd);
    let report = spec.report();
    assert_eq!(report.ticks_recorded, 2000);
    let stretches = &report.head.controllers;
    assert_eq!(stretches.len(), 2, "{stretches:?}");
    assert!(
        stretches[0].description.contains("MPC") && !stretches[1].description.contains("MPC"),
        "{stretches:?}"
    );
    // SIGTERM ends the controller between answers: the one it was holding back went out first.
    assert_eq!(stretches[0].last_tick, Some(500));
    assert_eq!(stretches[1].first_tick, Some(501));
    assert_eq!(stretches[1].last_tick, Some(1999));
}

fn bin_example(name: &str) -> std::path::PathBuf {
    common::bin_dir().join("examples").join(name)
}

#[test]
fn a_python_kit_plant_publishes_its_state_again_for_the_replacement_and_keeps_the_bits() {
    const PLANT: &str = "examples/python/arm_plant.py";
    let whole = RunSpec::new("swap-py-whole", "ii", "lockstep", 2.0).with_python_plant(PLANT);
    whole.run_all().assert_success();
    let swapped = lockstep_held_at_500("swap-py").with_python_plant(PLANT);
    let _ = swap_in_lockstep(&swapped, libc::SIGKILL, armrt_controller(&swapped));
    assert_same_bits(&whole.mcap(), &swapped.mcap());
    assert_eq!(swapped.report().head.controllers.len(), 2);
}

/// The line `armrt run: run R: supervisor pid …, controller pid N, plant pid …`: N.
fn controller_pid(line: &str) -> i32 {
    line.split("controller pid ")
        .nth(1)
        .and_then(|rest| rest.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|pid| pid.parse().ok())
        .unwrap_or_else(|| panic!("no controller pid in {line:?}"))
}

#[test]
fn run_sh_join_starts_a_controller_with_the_runs_own_options_into_the_running_run() {
    let run = common::unique_run("swap-join");
    let out_dir = common::out_dir(&run);
    let out = out_dir.to_str().expect("utf-8 path");
    let first = |run: &str| {
        let mut command = common::run_script(&[
            "--mode",
            "lockstep",
            "--scenario",
            "ii",
            "--duration",
            "2",
            "--run",
            run,
            "--out",
            out,
            "--no-plot",
        ]);
        command.stdout(std::process::Stdio::null());
        command.stderr(std::process::Stdio::piped());
        command
    };
    let whole_run = format!("{run}-whole");
    let whole = first(&whole_run).output().expect("run.sh");
    assert!(
        whole.status.success(),
        "{}",
        String::from_utf8_lossy(&whole.stderr)
    );
    let mut swapped = first(&run)
        .args(["--controller-args", "--inject-delay 500:5000000"])
        .spawn()
        .expect("run.sh");
    let mut lines = common::Lines::of(swapped.stderr.take().expect("stderr"));
    let started = lines.wait_for("armrt run's pids", |l| l.starts_with("armrt run: run "));
    lines.wait_for_progress();
    // SAFETY: kill(2) on a process of this test's run.
    unsafe { libc::kill(controller_pid(&started), libc::SIGKILL) };
    std::thread::sleep(Duration::from_millis(300));
    // Not --scenario ii: run.sh takes it from the run's launch file.
    let join = common::run_script(&["--join", &run, "--out", out])
        .output()
        .expect("run.sh --join");
    assert!(
        join.status.success(),
        "{}",
        String::from_utf8_lossy(&join.stderr)
    );
    let swapped = wait_with_timeout(swapped, Duration::from_secs(60));
    // The first run.sh started the killed controller: its death is that run.sh's failure to report.
    assert_eq!(swapped.status.code(), Some(3), "{}", lines.all());
    let report = common::read_report(&out_dir, &run);
    assert_eq!(
        report.head.controllers.len(),
        2,
        "{:?}",
        report.head.controllers
    );
    assert_same_bits(
        &out_dir.join(format!("{whole_run}.mcap")),
        &out_dir.join(format!("{run}.mcap")),
    );
}

fn signal_pid(pid: i32, signal: i32) {
    // SAFETY: kill(2) on a process of this test's run.
    unsafe { libc::kill(pid, signal) };
}

/// Realtime swaps need the CPU headroom to recover: run alone (scripts/test.sh).
mod timing_sensitive {
    use super::*;

    /// Its SIGTERMed controller lingers about 1 s: the join must start within it, so it runs alone.
    #[test]
    fn run_sh_join_right_after_a_sigterm_waits_for_the_old_controller_to_leave() {
        let run = common::unique_run("swap-join-wait");
        let out_dir = common::out_dir(&run);
        let out = out_dir.to_str().expect("utf-8 path");
        let mut first =
            common::run_script(&["--duration", "6", "--run", &run, "--out", out, "--no-plot"]);
        let mut first = first
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("run.sh");
        let mut lines = common::Lines::of(first.stderr.take().expect("stderr"));
        let started = lines.wait_for("armrt run's pids", |l| l.starts_with("armrt run: run "));
        lines.wait_for_progress();
        // SIGTERM: the old controller finishes its answer and lingers up to 1 s; the join comes at once.
        signal_pid(controller_pid(&started), libc::SIGTERM);
        let join = common::run_script(&["--join", &run, "--out", out])
            .output()
            .expect("run.sh --join");
        let said = String::from_utf8_lossy(&join.stderr);
        assert!(join.status.success(), "{said}");
        assert!(
            said.contains("'s controller (pid ")
                && said.contains("is still there: waiting up to 3 s for it to leave"),
            "{said}"
        );
        assert!(
            said.contains("it has left: starting the new controller"),
            "{said}"
        );
        assert!(!said.contains("end that process first"), "{said}");
        let first = wait_with_timeout(first, Duration::from_secs(30));
        assert!(
            first.status.success(),
            "a SIGTERMed controller exits 0: {}",
            lines.all()
        );
        let report = common::read_report(&out_dir, &run);
        assert_eq!(
            report.head.controllers.len(),
            2,
            "{:?}",
            report.head.controllers
        );
    }

    #[test]
    fn a_realtime_controller_killed_and_replaced_200_ms_later_hands_over_through_safe_mode() {
        let spec = RunSpec::new("swap-realtime", "i", "realtime", 4.0);
        let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
        let controller = spec.spawn(Role::Controller);
        let plant = spec.spawn(Role::Plant);
        lines.wait_for_progress();
        signal(&controller, libc::SIGKILL);
        let _ = wait_with_timeout(controller, Duration::from_secs(5));
        std::thread::sleep(Duration::from_millis(200));
        let replacement = spec.spawn(Role::Controller);
        for (child, who) in [(replacement, "replacement"), (plant, "plant")] {
            succeeded(&wait_with_timeout(child, Duration::from_secs(60)), who);
        }
        let out = wait_with_timeout(supervisor, Duration::from_secs(60));
        let err = lines.all();
        assert!(out.status.success(), "{:?}\n{err}", out.status);
        let report = spec.report();
        let stretches = &report.head.controllers;
        assert_eq!(stretches.len(), 2, "{stretches:?}\n{err}");
        let (first, second) = (&stretches[0], &stretches[1]);
        assert!(
            first.left.is_some() && second.left.is_none(),
            "{stretches:?}"
        );
        assert!(
            second.first_tick > first.last_tick && second.torques > 1000,
            "{stretches:?}"
        );
        let log = read_log(&spec.mcap());
        let episodes = logged_safe_mode(&log);
        assert_eq!(episodes, expected_safe_mode(&log, 20, 100), "{err}");
        assert!(
            matches!(episodes.as_slice(), [(_, Some(_))]),
            "one safe-mode stretch, ended by the replacement: {episodes:?}"
        );
        // Every torque either controller sent is what armrt's controller gives for that state.
        let answered = (first.torques + second.torques) as usize;
        assert_replays_bit_for_bit(&spec.mcap(), answered);
    }
}
