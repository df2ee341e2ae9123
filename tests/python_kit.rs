//! The armrt Python package (python/armrt) as a user meets it: examples/python/arm_plant.py, a plant of about
//! 30 lines on the package's Plant base class, runs as a process with the real controller and supervisor,
//! directly and through scripts/run.sh. The physics is the example's; the options, handshake, lockstep,
//! deadlines, watchdog and reports are the base class's. (The MuJoCo plant, on the same base class, is
//! tests/mujoco_plant.rs.)

use crate::common;

use armrt::protocol::LOCKSTEP_LOGGER_LEAD;
use armrt::report::Peer;

use armrt::study::sim::settling_time;
use common::{
    expected_safe_mode_with, logged_safe_mode, read_log, repo_root, set_arg, venv_python,
    wait_with_timeout, Lines, Log, Role, RunSpec,
};
use serde_json::{json, Value};
use std::io::Write as _;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

const EXAMPLE: &str = "examples/python/arm_plant.py";

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn signal(child: &Child, signal: i32) {
    // SAFETY: kill(2) on our own child process.
    unsafe { libc::kill(child.id() as i32, signal) };
}

/// A stand-in for the supervisor (and, with "answer", the controller) of one Python plant, on the
/// armrt.protocol module: it waits for the plant's hello and sends it the Start of its spec (`ticks`, tick 0
/// `start_in_s` seconds ahead or, without it, `start_delay_us` after the plant takes Start), however wrong;
/// then it reads the states, answers each with a zero torque ("answer"), keeps publishing "logged" as the
/// LoggerProgress and sends Stop after the last state ("stop_at_last"). One JSON line on stdout for each of
/// "start", "first" (state), "last" (state), and at the end of its stdin "end", with the states it read.
const STAND_IN: &str = r#"
import json, os, select, sys, time
from armrt import protocol as ap

spec = json.loads(sys.argv[1])
run = spec["run"]
node = ap.node("supervisor", run)
control = ap.publisher(node, run, "control", ap.ControlCommand)
hello = ap.subscriber(node, run, "hello", ap.Hello, buffer=64)
states = ap.subscriber(node, run, "state", ap.StateSample, buffer=ap.LOGGER_BUFFER)
logged = ap.publisher(node, run, "logged", ap.LoggerProgress)
torque = ap.publisher(node, run, "torque", ap.TorqueSample)
torque_ready = ap.notifier(node, run, "torque-ready")


def say(event, **fields):
    print(json.dumps(dict(event=event, **fields)), flush=True)


began = time.monotonic()
while not any(h.role == ap.ROLE_PLANT for h in ap.receive_all(hello, ap.Hello)):
    if time.monotonic() - began > 30:
        sys.exit("stand-in: no plant said hello within 30 s")
    time.sleep(0.002)
now = ap.monotonic_ns()
start_at_ns = now + round(spec["start_in_s"] * 1e9) if "start_in_s" in spec else 0
start = ap.ControlCommand(
    kind=ap.CONTROL_START, ticks=spec["ticks"], start_at_ns=start_at_ns, start_delay_us=spec.get("start_delay_us", 0)
)
for port in (control, logged, torque):
    port.update_connections()
control.send_copy(start)
say("start")
seqs = []
ended = False
while True:
    for state in ap.receive_all(states, ap.StateSample):
        seqs.append(state.seq)
        if len(seqs) == 1:
            say("first", seq=state.seq)
        if spec.get("answer"):
            t = ap.monotonic_ns()
            answer = ap.TorqueSample(seq=state.seq, state_stamp_ns=state.stamp_ns, receive_ns=t, stamp_ns=t)
            answer.count = len(seqs) - 1
            torque.send_copy(answer)
            torque_ready.notify()
        if state.flags & ap.FLAG_LAST:
            say("last", seq=state.seq)
            if spec.get("stop_at_last"):
                control.send_copy(ap.ControlCommand(kind=ap.CONTROL_STOP))
    if "logged" in spec:
        logged.send_copy(ap.LoggerProgress(ticks_logged=spec["logged"]))
    if ended:
        break
    # One more drain after stdin closes: the states the plant sent before it exited.
    ended = bool(select.select([sys.stdin], [], [], 0.0002)[0]) and not os.read(0, 64)
say("end", states=len(seqs), in_order=seqs == list(range(len(seqs))))
"#;

/// The stand-in of [`STAND_IN`] for run `run` with `spec`, its stdout read line by line.
fn stand_in(run: &str, mut spec: Value) -> (Child, Lines) {
    spec["run"] = json!(run);
    let mut child = Command::new(venv_python())
        .args(["-c", STAND_IN, &spec.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("run the stand-in supervisor");
    let events = Lines::of(child.stdout.take().expect("stdout"));
    (child, events)
}

/// Waits for the stand-in's event `name` and returns it.
fn stand_in_event(events: &mut Lines, name: &str) -> Value {
    let pattern = format!("{{\"event\": \"{name}\"");
    let line = events.wait_for(&format!("stand-in event {name}"), |l| {
        l.starts_with(&pattern)
    });
    serde_json::from_str(&line).expect("JSON event")
}

/// Ends the stand-in (it reads the last states first) and returns its "end" event.
fn end_stand_in(mut child: Child, mut events: Lines) -> Value {
    let mut stdin = child.stdin.take().expect("stdin");
    let _ = stdin.flush();
    drop(stdin);
    let end = stand_in_event(&mut events, "end");
    let out = wait_with_timeout(child, Duration::from_secs(10));
    assert!(out.status.success(), "the stand-in supervisor failed");
    end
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
    // The consecutive-miss rule alone: the torque timeout, which could come first when the plant is late
    // after the kill, has its own test below.
    set_arg(&mut spec.plant, "--torque-timeout", "0");
    spec.run_and_kill_the_controller_at_the_first_progress();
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
fn a_python_plant_late_on_every_tick_still_brakes_in_safe_mode_when_its_controller_dies() {
    // 100 Hz, every state published 6 ms after its wake-up (--late-by-us): more than half the 10 ms
    // deadline, so every miss is the plant's own (outcome 4), which the consecutive-miss rule does not
    // count. The torque timeout must catch the dead controller: by default as long as --safe-after (20)
    // ticks take, 200 ms.
    const PERIOD_NS: u64 = 10_000_000;
    const TIMEOUT_NS: u64 = 20 * PERIOD_NS;
    let mut spec = RunSpec::new("py-late-safe", "ii", "realtime", 3.0).with_python_plant(EXAMPLE);
    set_arg(&mut spec.plant, "--rate", "100");
    set_arg(&mut spec.plant, "--late-by-us", "6000");
    spec.run_and_kill_the_controller_at_the_first_progress();
    let report = spec.report();
    assert_eq!(report.head.dead_peers[0].peer, Peer::Controller);

    let log = read_log(&spec.mcap());
    assert_eq!(log.ticks.len(), 300);
    let misses: Vec<u64> = log
        .ticks
        .iter()
        .filter(|(_, t)| t.outcome == 2 || t.outcome == 3)
        .map(|(_, t)| t.seq)
        .collect();
    assert!(
        misses.is_empty(),
        "every miss is the plant's own, none counts for the consecutive-miss rule: {misses:?}"
    );
    // Where the watchdog's rules put it on the logged ticks: the torque timeout, at the first tick that
    // woke more than 200 ms after the last tick that took an answer, and to the end of the run.
    let safe_from = report.safe_mode_from_tick.expect("safe mode");
    assert_eq!(
        expected_safe_mode_with(&log, 20, 100, Some(TIMEOUT_NS)),
        vec![(safe_from, None)]
    );
    assert_eq!(logged_safe_mode(&log), vec![(safe_from, None)]);
    // That is: the timeout after the dead controller's last torque, give or take the tick or two between
    // its stamp and the wake-up of the tick that took it, and the jitter of the wake-ups.
    let last_torque_ns = log
        .torques
        .iter()
        .map(|(_, t)| t.stamp_ns)
        .max()
        .expect("torques before the kill");
    let woke = log.ticks[safe_from as usize].1.wake_ns;
    let after_ms = woke.saturating_sub(last_torque_ns) as f64 / 1e6;
    eprintln!("safe mode from tick {safe_from}, woken {after_ms:.1} ms after the last torque");
    assert!(
        woke > last_torque_ns + TIMEOUT_NS - PERIOD_NS
            && woke <= last_torque_ns + TIMEOUT_NS + 3 * PERIOD_NS,
        "safe mode at tick {safe_from}, {after_ms:.1} ms after the last torque (timeout 200 ms)"
    );
}

#[test]
fn the_python_plant_refuses_a_start_the_contract_forbids_with_one_line_and_status_3() {
    for (start, needle) in [
        (
            json!({"ticks": 0, "start_in_s": 0.1}),
            "arm_plant: error: the supervisor's Start asks for 0 ticks",
        ),
        (
            json!({"ticks": 100, "start_in_s": 11.0}),
            "s ahead (at most 10 s)",
        ),
        // A supervisor on another host: tick 0 after a delay on the plant's clock, 11 s.
        (
            json!({"ticks": 100, "start_delay_us": 11_000_000}),
            "Start schedules tick 0 11.0 s ahead (at most 10 s)",
        ),
        (
            json!({"ticks": u64::MAX, "start_in_s": 0.1}),
            "asks for 18446744073709551615 ticks: their times overflow the clock",
        ),
    ] {
        let spec = RunSpec::new("py-bad-start", "i", "realtime", 1.0).with_python_plant(EXAMPLE);
        let (stand_in, mut events) = stand_in(&spec.run, start.clone());
        let plant = spec.spawn(Role::Plant);
        stand_in_event(&mut events, "start");
        let out = wait_with_timeout(plant, Duration::from_secs(30));
        let message = stderr(&out);
        assert_eq!(out.status.code(), Some(3), "{start}: {message}");
        assert!(
            message.contains(needle),
            "{start}: {message:?} should say {needle:?}"
        );
        assert_eq!(message.trim_end().lines().count(), 1, "one line: {message}");
        let end = end_stand_in(stand_in, events);
        assert_eq!(end["states"], 0, "{start}: no tick ran");
    }
}

#[test]
fn a_python_plant_sleeping_to_a_far_tick_ends_the_run_at_once_on_sigterm_or_sigint() {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        // At 0.5 Hz tick 1 is 2 s after tick 0: the signal comes while the plant sleeps to it.
        let mut spec =
            RunSpec::new("py-far-tick", "i", "realtime", 20.0).with_python_plant(EXAMPLE);
        set_arg(&mut spec.plant, "--rate", "0.5");
        let (stand_in, mut events) = stand_in(&spec.run, json!({"ticks": 2, "start_in_s": 0.1}));
        let plant = spec.spawn(Role::Plant);
        stand_in_event(&mut events, "first");
        signal(&plant, sig);
        let out = wait_with_timeout(plant, Duration::from_secs(30));
        assert!(out.status.success(), "signal {sig}: {}", stderr(&out));
        let end = end_stand_in(stand_in, events);
        assert_eq!(
            end["states"], 1,
            "signal {sig}: state 0 and no other; the plant did not sleep on to tick 1"
        );
    }
}

#[test]
fn a_python_plant_lingering_for_stop_after_its_last_tick_ends_the_wait_on_sigterm_or_sigint() {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        let spec = RunSpec::new("py-linger", "i", "realtime", 1.0).with_python_plant(EXAMPLE);
        // One tick and no Stop: the plant would wait 5 s for one.
        let (stand_in, mut events) = stand_in(&spec.run, json!({"ticks": 1, "start_in_s": 0.1}));
        let plant = spec.spawn(Role::Plant);
        stand_in_event(&mut events, "last");
        signal(&plant, sig);
        // After a signal a peer waits up to ~1 s for Stop (docs/protocol.md, "Start and stop" 5).
        let out = wait_with_timeout(plant, Duration::from_secs(3));
        assert!(
            out.status.success(),
            "signal {sig}: the plant exited by itself within 3 s of it, not at the end of its 5 s wait \
             ({:?}): {}",
            out.status,
            stderr(&out)
        );
        end_stand_in(stand_in, events);
    }
}

#[test]
fn a_lockstep_python_plant_carries_on_when_the_supervisor_has_logged_u64_max_ticks() {
    // Past the flow control's lead, so the plant waits for the logger's progress once: u64::MAX, which no
    // sum may wrap.
    let ticks = LOCKSTEP_LOGGER_LEAD + 500;
    let mut spec = RunSpec::new("py-logged-max", "i", "lockstep", 1.0).with_python_plant(EXAMPLE);
    set_arg(&mut spec.plant, "--peer-timeout", "5");
    let (stand_in, events) = stand_in(
        &spec.run,
        json!({"ticks": ticks, "start_in_s": 0.1, "answer": true, "logged": u64::MAX, "stop_at_last": true}),
    );
    let plant = spec.spawn(Role::Plant);
    let out = wait_with_timeout(plant, Duration::from_secs(60));
    assert!(out.status.success(), "{}", stderr(&out));
    let end = end_stand_in(stand_in, events);
    assert_eq!(end["states"], ticks, "every state published");
    assert_eq!(end["in_order"], true, "in order, without gaps");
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
        (
            &["--run", "x", "--torque-timeout", "-0.5"][..],
            "--torque-timeout -0.5 s must be between 0 (never) and 86400 s",
        ),
        (
            &["--run", "x", "--torque-timeout", "inf"][..],
            "--torque-timeout inf s must be between 0 (never) and 86400 s",
        ),
        (
            &["--run", "x", "--rate", "100", "--late-by-us", "10000"][..],
            "--late-by-us 10000 must be at least 0 and shorter than the period (10000 µs)",
        ),
        (
            &["--run", "x", "--late-by-us", "-1"][..],
            "--late-by-us -1 must be at least 0",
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
