//! The supervisor's safety net: nothing a peer sends wraps or panics it, a second plant, controller or
//! hello never replaces the first, its own transport failing still leaves a report and released peers,
//! and one bad read of iceoryx2's node list is no death. Where a real peer cannot misbehave on purpose, the
//! test process plays it: a node of the peer's name and crafted samples on the run's services.

use crate::common;

use armrt::protocol::{
    self, ControlCommand, ControllerStats, Hello, LoggerProgress, StateSample, TickReport,
    TorqueSample, CONTROL_BUFFER, CONTROL_START, CONTROL_STOP, FLAG_LAST, MODE_LOCKSTEP,
    PROTOCOL_VERSION, ROLE_CONTROLLER, ROLE_PLANT, SOLVE_CLARABEL, TOPIC_CONTROL,
    TOPIC_CONTROLLER_STATS, TOPIC_HELLO, TOPIC_LOGGED, TOPIC_STATE, TOPIC_TICK, TOPIC_TORQUE,
};
use armrt::report::{EndedBy, Peer};
use common::{read_log, set_arg, wait_with_timeout, Lines, Role, RunSpec};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::process::{Child, Output};
use std::time::{Duration, Instant};

type Pub<T> = Publisher<ipc::Service, T, ()>;
type Sub<T> = Subscriber<ipc::Service, T, ()>;

/// The played plant's period: 1 kHz, lockstep (no clock to keep).
const PERIOD_NS: u64 = 1_000_000;

fn now_ns() -> u64 {
    armrt::node::clock::monotonic_ns()
}

fn send<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(port: &Pub<T>, value: T) {
    protocol::send(port, value).expect("publish a crafted sample");
}

fn plant_hello(pid: u32) -> Hello {
    Hello {
        role: ROLE_PLANT,
        protocol_version: PROTOCOL_VERSION,
        pid,
        mode: MODE_LOCKSTEP,
        period_ns: PERIOD_NS,
        deadline_ns: PERIOD_NS,
    }
}

fn controller_hello(pid: u32) -> Hello {
    Hello {
        role: ROLE_CONTROLLER,
        protocol_version: PROTOCOL_VERSION,
        pid,
        ..Default::default()
    }
}

/// The run's plant played by the test process: a node named as armrt-plant's (the supervisor watches
/// its liveness by that name) with the plant's ports. Its one hello publisher says whatever hello a test
/// gives it, for any role and pid, as a link carries several peers' hellos over one publisher.
struct PlayedPlant {
    hello: Pub<Hello>,
    /// The run's hellos as the supervisor hears them.
    heard: Sub<Hello>,
    state: Pub<StateSample>,
    tick: Pub<TickReport>,
    control: Sub<ControlCommand>,
    logged: Sub<LoggerProgress>,
    // Last: ports are dropped before their node.
    _node: Node<ipc::Service>,
}

/// How the wait for the supervisor's verdict ended.
#[derive(Debug, PartialEq)]
enum Verdict {
    Start(ControlCommand),
    Stop,
}

impl PlayedPlant {
    fn open(run: &str) -> Self {
        let node = protocol::node("plant", run).expect("plant node");
        Self {
            hello: protocol::publisher(&node, run, TOPIC_HELLO).expect("hello"),
            heard: protocol::subscriber(&node, run, TOPIC_HELLO, 64).expect("hello subscriber"),
            state: protocol::publisher(&node, run, TOPIC_STATE).expect("state"),
            tick: protocol::publisher(&node, run, TOPIC_TICK).expect("tick"),
            control: protocol::subscriber(&node, run, TOPIC_CONTROL, CONTROL_BUFFER)
                .expect("control"),
            logged: protocol::subscriber(&node, run, TOPIC_LOGGED, 1).expect("logged"),
            _node: node,
        }
    }

    /// Waits (20 s at most) until a hello of `role` that this process did not send is on the run.
    fn wait_for_hello_of(&self, role: u32) {
        let began = Instant::now();
        while began.elapsed() < Duration::from_secs(20) {
            while let Some(sample) = self.heard.receive().expect("receive hello") {
                if sample.payload().role == role && sample.payload().pid != std::process::id() {
                    return;
                }
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        panic!("no hello of role {role} within 20 s");
    }

    /// Waits (20 s at most) until the supervisor's hello subscriber exists: a hello sent from then on is
    /// queued for it, in the order sent.
    fn wait_for_the_supervisor(&self, run: &str) {
        use iceoryx2::service::port_factory::PortFactory as _;
        let service = protocol::open_topic::<ipc::Service, Hello>(&self._node, run, TOPIC_HELLO)
            .expect("hello");
        let began = Instant::now();
        // This process's own `heard` is one subscriber: the supervisor is the other.
        while service.dynamic_config().number_of_subscribers() < 2 {
            assert!(
                began.elapsed() < Duration::from_secs(20),
                "no supervisor subscribed to hello within 20 s"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Says `hellos` every 20 ms until the supervisor sends Start or Stop (20 s at most).
    fn await_verdict(&self, hellos: &[Hello]) -> Verdict {
        self.verdict_within(hellos)
            .unwrap_or_else(|| panic!("the supervisor sent neither Start nor Stop within 20 s"))
    }

    /// As await_verdict, `None` after 20 s without a verdict.
    fn verdict_within(&self, hellos: &[Hello]) -> Option<Verdict> {
        let began = Instant::now();
        while began.elapsed() < Duration::from_secs(20) {
            for hello in hellos {
                send(&self.hello, *hello);
            }
            while let Some(sample) = self.control.receive().expect("receive control") {
                match sample.payload().kind {
                    CONTROL_START => return Some(Verdict::Start(*sample.payload())),
                    CONTROL_STOP => return Some(Verdict::Stop),
                    _ => {}
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    fn start(&self, hellos: &[Hello]) -> ControlCommand {
        match self.await_verdict(hellos) {
            Verdict::Start(start) => start,
            Verdict::Stop => panic!("the supervisor sent Stop instead of Start"),
        }
    }

    /// The newest logger progress the supervisor sent, if one came since the last look.
    fn progress(&self) -> Option<u64> {
        let mut newest = None;
        while let Some(sample) = self.logged.receive().expect("receive progress") {
            newest = Some(sample.payload().ticks_logged);
        }
        newest
    }
}

/// The run's controller played by the test process: a node of armrt-controller's name and its ports.
struct PlayedController {
    torque: Pub<TorqueSample>,
    stats: Pub<ControllerStats>,
    _node: Node<ipc::Service>,
}

impl PlayedController {
    fn open(run: &str) -> Self {
        let node = protocol::node("controller", run).expect("controller node");
        Self {
            torque: protocol::publisher(&node, run, TOPIC_TORQUE).expect("torque"),
            stats: protocol::publisher(&node, run, TOPIC_CONTROLLER_STATS).expect("stats"),
            _node: node,
        }
    }
}

/// The samples of one tick as a peer that keeps the contract publishes them.
struct Tick {
    state: StateSample,
    report: TickReport,
    torque: TorqueSample,
}

/// An honest lockstep run of `ticks` ticks, stamped on this host's clock as they are made.
struct HonestRun {
    ticks: u64,
    prev_state_ns: u64,
    prev_torque_ns: u64,
}

impl HonestRun {
    fn new(ticks: u64) -> Self {
        Self {
            ticks,
            prev_state_ns: 0,
            prev_torque_ns: 0,
        }
    }

    fn tick(&mut self, k: u64) -> Tick {
        let wake_ns = now_ns();
        let stamp_ns = now_ns();
        let last = if k + 1 == self.ticks { FLAG_LAST } else { 0 };
        let state = StateSample {
            seq: k,
            stamp_ns,
            sim_time: k as f64 * PERIOD_NS as f64 / 1e9,
            theta: [0.1, -0.2],
            flags: last,
            ..Default::default()
        };
        let report = TickReport {
            seq: k,
            wake_ns,
            publish_ns: stamp_ns,
            torque_stamp_ns: self.prev_torque_ns,
            prev_state_stamp_ns: self.prev_state_ns,
            outcome: if k == 0 { 0 } else { 1 },
            flags: last,
            ..Default::default()
        };
        let receive_ns = now_ns();
        let torque = TorqueSample {
            seq: k,
            state_stamp_ns: stamp_ns,
            receive_ns,
            stamp_ns: now_ns(),
            theta_d: [0.1, -0.2],
            count: k,
            ..Default::default()
        };
        self.prev_state_ns = stamp_ns;
        self.prev_torque_ns = torque.stamp_ns;
        Tick {
            state,
            report,
            torque,
        }
    }
}

fn publish(plant: &PlayedPlant, controller: &PlayedController, tick: &Tick) {
    send(&plant.state, tick.state);
    send(&plant.tick, tick.report);
    send(&controller.torque, tick.torque);
}

/// A supervisor for a lockstep run of `ticks` ticks at 1 kHz, its stderr watched line by line.
fn supervisor_for(tag: &str, ticks: u64) -> (RunSpec, Child, Lines) {
    let mut spec = RunSpec::new(tag, "i", "lockstep", ticks as f64 * PERIOD_NS as f64 / 1e9);
    set_arg(&mut spec.supervisor, "--peer-timeout", "20");
    let (supervisor, lines) = spec.spawn_watched(Role::Supervisor);
    (spec, supervisor, lines)
}

/// Waits for the supervisor; its exit status and all it wrote on stderr.
fn finish(supervisor: Child, lines: &mut Lines) -> (Output, String) {
    let out = wait_with_timeout(supervisor, Duration::from_secs(60));
    let stderr = lines.all();
    assert!(!stderr.contains("panicked"), "{stderr}");
    (out, stderr)
}

#[test]
fn no_value_a_peer_sends_wraps_or_panics_the_supervisor() {
    const MAX: u64 = u64::MAX;
    let ticks = 10;
    let (spec, supervisor, mut lines) = supervisor_for("max-fields", ticks);
    let plant = PlayedPlant::open(&spec.run);
    let controller = PlayedController::open(&spec.run);
    let me = std::process::id();
    let start = plant.start(&[plant_hello(me), controller_hello(me)]);
    assert_eq!(start.ticks, ticks);
    let mut run = HonestRun::new(ticks);
    let mut progress = Vec::new();
    for k in 0..ticks {
        let mut tick = run.tick(k);
        if k == 5 {
            // A tick of the run whose every stamp and counter is u64::MAX.
            (tick.state.stamp_ns, tick.state.nominal_ns) = (MAX, MAX);
            let r = &mut tick.report;
            (r.nominal_ns, r.wake_ns, r.publish_ns) = (MAX, MAX, MAX);
            (
                r.torque_stamp_ns,
                r.prev_state_stamp_ns,
                r.torque_receive_ns,
            ) = (MAX, MAX, MAX);
            let t = &mut tick.torque;
            (t.state_stamp_ns, t.receive_ns, t.stamp_ns) = (MAX, MAX, MAX);
            (t.count, t.states_skipped) = (MAX, MAX);
            send(
                &controller.stats,
                ControllerStats {
                    seq: 5,
                    solved: MAX,
                    fallbacks: MAX,
                    active_set: MAX,
                    horizon: u32::MAX,
                    max_iterations: u32::MAX,
                    solve: SOLVE_CLARABEL,
                    iterations: u32::MAX,
                },
            );
        }
        publish(&plant, &controller, &tick);
        if k == 4 {
            // Samples numbered u64::MAX, every stamp u64::MAX: no tick of the run.
            let all_max = |seq| StateSample {
                seq,
                stamp_ns: MAX,
                nominal_ns: MAX,
                ..Default::default()
            };
            send(&plant.state, all_max(MAX));
            send(
                &plant.tick,
                TickReport {
                    seq: MAX,
                    nominal_ns: MAX,
                    wake_ns: MAX,
                    publish_ns: MAX,
                    torque_stamp_ns: MAX,
                    prev_state_stamp_ns: MAX,
                    outcome: 1,
                    torque_receive_ns: MAX,
                    ..Default::default()
                },
            );
            send(
                &controller.torque,
                TorqueSample {
                    seq: MAX,
                    state_stamp_ns: MAX,
                    receive_ns: MAX,
                    stamp_ns: MAX,
                    count: MAX,
                    states_skipped: MAX,
                    ..Default::default()
                },
            );
            send(
                &controller.stats,
                ControllerStats {
                    seq: MAX,
                    solved: MAX,
                    fallbacks: MAX,
                    active_set: MAX,
                    solve: SOLVE_CLARABEL,
                    ..Default::default()
                },
            );
        }
        // Time for the supervisor to drain and say how far its log has got.
        std::thread::sleep(Duration::from_millis(50));
        progress.extend(plant.progress());
    }
    let (out, stderr) = finish(supervisor, &mut lines);

    // It refused the run cleanly: the contract violations named, the report written.
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("the plant broke the contract"), "{stderr}");
    assert!(
        stderr.contains("the controller broke the contract"),
        "{stderr}"
    );
    let report = spec.report();
    assert_eq!(report.plant_contract.ticks_outside_the_run, 2, "{report:?}");
    assert_eq!(
        report.controller_contract.ticks_outside_the_run, 2,
        "{report:?}"
    );
    assert_eq!(
        report.ticks_recorded, ticks,
        "a state numbered u64::MAX is no tick of the run"
    );
    // No figure wrapped: the loss is the sum of the streams' losses, the solver's totals saturate (no
    // torque left over without active limits, all but the one record received lost).
    let l = &report.logger;
    assert_eq!(
        l.state
            .lost
            .checked_add(l.torque.lost)
            .and_then(|s| s.checked_add(l.tick.lost)),
        Some(l.samples_lost),
        "{l:?}"
    );
    let mpc = report
        .constrained_mpc
        .as_ref()
        .expect("the solver record of tick 5");
    assert_eq!(
        (mpc.unconstrained, mpc.messages_lost),
        (0, MAX - 1),
        "{mpc:?}"
    );
    // The logger's progress only grew, and never past the run.
    assert!(!progress.is_empty());
    assert!(
        progress.windows(2).all(|w| w[0] <= w[1]) && progress.iter().all(|&p| p <= ticks),
        "logger progress {progress:?}"
    );
    // The log has the run's ticks, and tick 5's stamp as the last time ROS can say, not a wrapped one.
    let log = read_log(&spec.mcap());
    assert_eq!(log.states.len() as u64, ticks);
    let (_, state_5) = log
        .states
        .iter()
        .find(|(t, _)| *t == 5 * PERIOD_NS)
        .expect("state 5 in the log");
    assert_eq!((state_5.sec, state_5.nanosec), (i32::MAX, 999_999_999));
}

/// Starts a realtime run at 100 Hz, starts a second process of `role` once the run is under way, and
/// checks that the second one refuses to join, naming the first, and that the first runs the run to its end.
fn a_second_process_is_refused_while_the_first_runs_on(tag: &str, role: Role) {
    let mut spec = RunSpec::new(tag, "i", "realtime", 3.0);
    set_arg(&mut spec.plant, "--rate", "100");
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    lines.wait_for_progress();
    let first = if role == Role::Plant {
        plant.id()
    } else {
        controller.id()
    };
    let second = wait_with_timeout(spec.spawn(role), Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{stderr}");
    let refusal = format!(
        "another {} is already in run {} (pid {first})",
        role.name(),
        spec.run
    );
    assert!(
        stderr.contains(&refusal),
        "{stderr:?} should say {refusal:?}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    for child in [controller, plant] {
        let out = wait_with_timeout(child, Duration::from_secs(30));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
    }
    let out = wait_with_timeout(supervisor, Duration::from_secs(30));
    assert!(out.status.success(), "{}", lines.all());
    let report = spec.report();
    assert_eq!(report.ticks_recorded, 300, "{report:?}");
    assert!(report.head.dead_peers.is_empty(), "{report:?}");
}

#[test]
fn a_second_plant_joining_a_running_run_is_refused_and_the_first_runs_on() {
    a_second_process_is_refused_while_the_first_runs_on("second-plant", Role::Plant);
}

#[test]
fn a_second_controller_joining_a_running_run_is_refused_and_the_first_runs_on() {
    a_second_process_is_refused_while_the_first_runs_on("second-ctrl", Role::Controller);
}

/// A pid no process of this test has: the hello of a second plant or controller.
fn intruder_pid() -> u32 {
    std::process::id().wrapping_add(1)
}

#[test]
fn a_second_hello_for_a_role_before_start_is_refused_and_never_replaces_the_first() {
    let ticks = 10;
    let (spec, supervisor, mut lines) = supervisor_for("second-hello", ticks);
    let plant = PlayedPlant::open(&spec.run);
    let controller = PlayedController::open(&spec.run);
    plant.wait_for_the_supervisor(&spec.run);
    let (me, intruder) = (std::process::id(), intruder_pid());
    // The first plant's hello, then another process's for the same role, queued in that order.
    send(&plant.hello, plant_hello(me));
    send(&plant.hello, plant_hello(intruder));
    plant.start(&[plant_hello(me), controller_hello(me)]);
    let mut run = HonestRun::new(ticks);
    for k in 0..ticks {
        publish(&plant, &controller, &run.tick(k));
    }
    let (out, stderr) = finish(supervisor, &mut lines);
    assert!(
        out.status.success(),
        "the run is the first plant's: {stderr}"
    );
    assert!(
        stderr.contains(&format!("(plant pid {me}, controller pid {me})")),
        "started with the first plant: {stderr}"
    );
    assert!(
        stderr.contains(&format!("refused a hello from pid {intruder}")),
        "{stderr}"
    );
    let refused = &spec.report().head.refused_hellos;
    assert_eq!(refused.len(), 1, "{refused:?}");
    assert_eq!((refused[0].pid, refused[0].role), (intruder, ROLE_PLANT));
    assert!(
        refused[0].reason.contains(&format!("pid {me}")),
        "{refused:?}"
    );
}

#[test]
fn a_hello_for_a_taken_role_during_the_run_is_refused_and_reported() {
    let ticks = 10;
    let (spec, supervisor, mut lines) = supervisor_for("late-hello", ticks);
    let plant = PlayedPlant::open(&spec.run);
    let controller = PlayedController::open(&spec.run);
    let (me, intruder) = (std::process::id(), intruder_pid());
    plant.start(&[plant_hello(me), controller_hello(me)]);
    let mut run = HonestRun::new(ticks);
    for k in 0..ticks {
        publish(&plant, &controller, &run.tick(k));
        if k == 4 {
            send(&plant.hello, controller_hello(intruder));
            // More than the supervisor's look at the run's peers, every 100 ms.
            std::thread::sleep(Duration::from_millis(300));
        }
    }
    let (out, stderr) = finish(supervisor, &mut lines);
    assert!(out.status.success(), "the run goes on: {stderr}");
    assert!(
        stderr.contains(&format!("refused a hello from pid {intruder}")),
        "{stderr}"
    );
    let refused = &spec.report().head.refused_hellos;
    assert_eq!(refused.len(), 1, "{refused:?}");
    assert_eq!(
        (refused[0].pid, refused[0].role),
        (intruder, ROLE_CONTROLLER)
    );
    // And logged, with the tick it came at.
    let log = armrt::log::read::read_recorded(&spec.mcap()).expect("read the log");
    let events: Vec<_> = log
        .peers
        .iter()
        .map(|e| (e.event.as_str(), e.role.as_str(), e.pid))
        .collect();
    assert_eq!(
        events,
        [("refused", "controller", intruder)],
        "{:?}",
        log.peers
    );
    assert!(
        (4..10).contains(&log.peers[0].after_tick),
        "{:?}",
        log.peers
    );
}

/// A real controller waits for Start; the played plant says `bad` once the controller's ports are open.
/// The supervisor must refuse the run with `needle` and release both with Stop.
fn a_refused_hello_releases_the_peers(tag: &str, bad: Hello, needle: &str) {
    let (spec, supervisor, mut lines) = supervisor_for(tag, 10);
    let controller = spec.spawn(Role::Controller);
    let plant = PlayedPlant::open(&spec.run);
    plant.wait_for_hello_of(ROLE_CONTROLLER);
    let verdict = plant.verdict_within(&[bad]);
    let (out, stderr) = finish(supervisor, &mut lines);
    assert_eq!(
        verdict,
        Some(Verdict::Stop),
        "supervisor {:?}: {stderr}",
        out.status
    );
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains(needle), "{stderr}");
    let controller = wait_with_timeout(controller, Duration::from_secs(30));
    assert!(
        controller.status.success(),
        "the controller is released by Stop, not left to its own timeout: {}",
        String::from_utf8_lossy(&controller.stderr)
    );
}

#[test]
fn a_hello_of_another_protocol_version_is_refused_and_the_peers_are_released() {
    let old = Hello {
        protocol_version: 1,
        ..plant_hello(std::process::id())
    };
    a_refused_hello_releases_the_peers("old-version", old, "speaks armrt protocol version 1");
}

#[test]
fn a_hello_of_an_unknown_role_is_refused_and_the_peers_are_released() {
    let stranger = Hello {
        role: 7,
        ..plant_hello(std::process::id())
    };
    a_refused_hello_releases_the_peers("unknown-role", stranger, "unknown role 7");
}

#[test]
fn a_transport_failure_mid_run_still_writes_the_report_and_releases_the_peers() {
    // iceoryx2 turns a connection it cannot make into a warning, so nothing from outside makes the
    // supervisor's ports fail on demand: its fault injection fails the loop as a broken port would.
    // 60 s of realtime ticks: released peers end long before that.
    let mut spec = RunSpec::new("port-fails", "i", "realtime", 60.0);
    set_arg(&mut spec.plant, "--rate", "100");
    set_arg(&mut spec.supervisor, "--inject-transport-failure", "150");
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    let out = wait_with_timeout(supervisor, Duration::from_secs(30));
    let stderr = lines.all();
    assert_eq!(out.status.code(), Some(5), "a transport failure: {stderr}");
    assert!(
        stderr.contains("a failure injected after tick 150"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let report = spec.report();
    assert_eq!(report.head.ended_by, EndedBy::Error, "{report:?}");
    assert!(
        report.ticks_recorded > 150,
        "what came before is counted: {report:?}"
    );
    assert!(read_log(&spec.mcap()).has_summary, "the log is finished");
    for (role, child) in [(Role::Plant, plant), (Role::Controller, controller)] {
        let out = wait_with_timeout(child, Duration::from_secs(20));
        assert!(
            out.status.success(),
            "the {role:?} is released by Stop: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn a_dead_plant_is_reported_after_the_newest_tick_it_published() {
    let ticks = 100;
    let (spec, supervisor, mut lines) = supervisor_for("newest-tick", ticks);
    let plant = PlayedPlant::open(&spec.run);
    let controller = PlayedController::open(&spec.run);
    let me = std::process::id();
    plant.start(&[plant_hello(me), controller_hello(me)]);
    let mut run = HonestRun::new(ticks);
    // Ticks 3 … 9 lost on the way: four states arrive, the newest is tick 10.
    for k in [0, 1, 2, 10] {
        publish(&plant, &controller, &run.tick(k));
    }
    std::thread::sleep(Duration::from_millis(200));
    drop(plant);
    let (out, stderr) = finish(supervisor, &mut lines);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    let deaths = spec.report().head.dead_peers;
    assert_eq!(deaths.len(), 1, "{deaths:?}");
    assert_eq!(
        (deaths[0].peer, deaths[0].last_tick_seen),
        (Peer::Plant, Some(10))
    );
    drop(controller);
}

/// The report must come within the supervisor's 500 ms grace after the test sent SIGTERM: a bound on this
/// process's speed, so the test runs alone.
mod timing_sensitive {
    use super::*;

    /// The plant publishes a tick's state, then its report; Ctrl-C under run.sh stops it and the supervisor at
    /// once. A supervisor whose last drain falls between the two waits for the report: the log does not end on a
    /// state without its tick report.
    #[test]
    fn a_stop_between_a_state_and_its_tick_report_still_logs_the_report() {
        let ticks = 1000;
        let (spec, supervisor, mut lines) = supervisor_for("stop-mid-tick", ticks);
        let plant = PlayedPlant::open(&spec.run);
        let controller = PlayedController::open(&spec.run);
        let me = std::process::id();
        plant.start(&[plant_hello(me), controller_hello(me)]);
        let mut run = HonestRun::new(ticks);
        for k in 0..10 {
            publish(&plant, &controller, &run.tick(k));
        }
        let mid_tick = run.tick(10);
        send(&plant.state, mid_tick.state);
        std::thread::sleep(Duration::from_millis(200));
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(supervisor.id() as i32, libc::SIGTERM) };
        // The supervisor's last drain has begun by now (it looks every 1 ms); without the wait it ends the log
        // on state 10.
        std::thread::sleep(Duration::from_millis(20));
        send(&plant.tick, mid_tick.report);
        send(&controller.torque, mid_tick.torque);
        let (_, stderr) = finish(supervisor, &mut lines);
        let report = spec.report();
        assert_eq!(report.head.ended_by, EndedBy::Signal, "{stderr}");
        let log = read_log(&spec.mcap());
        assert_eq!(log.states.len(), 11, "{stderr}");
        let reported: Vec<u64> = log.ticks.iter().map(|(_, tick)| tick.seq).collect();
        assert_eq!(
            reported,
            (0..11).collect::<Vec<u64>>(),
            "a tick report for every state"
        );
        drop((plant, controller));
    }
}

/// Watches one file for being opened (inotify).
struct OpenWatch(i32);

impl OpenWatch {
    fn new(path: &std::path::Path) -> Self {
        use std::os::unix::ffi::OsStrExt;
        // SAFETY: inotify_init1 takes flags only.
        let fd = unsafe { libc::inotify_init1(libc::IN_NONBLOCK | libc::IN_CLOEXEC) };
        assert!(
            fd >= 0,
            "inotify_init1: {}",
            std::io::Error::last_os_error()
        );
        let path = std::ffi::CString::new(path.as_os_str().as_bytes()).expect("path");
        // SAFETY: a valid descriptor and C string.
        let watch = unsafe { libc::inotify_add_watch(fd, path.as_ptr(), libc::IN_OPEN) };
        assert!(
            watch >= 0,
            "inotify_add_watch: {}",
            std::io::Error::last_os_error()
        );
        Self(fd)
    }

    /// Forgets what happened so far, then waits (5 s at most) until someone opens the file.
    fn wait_for_open(&self) {
        let mut buf = [0u8; 4096];
        // SAFETY: reads into our buffer from our descriptor.
        while unsafe { libc::read(self.0, buf.as_mut_ptr().cast(), buf.len()) } > 0 {}
        let mut poll = libc::pollfd {
            fd: self.0,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        let ready = unsafe { libc::poll(&mut poll, 1, 5000) };
        assert!(ready > 0, "nobody opened the file within 5 s");
    }
}

impl Drop for OpenWatch {
    fn drop(&mut self) {
        // SAFETY: our own descriptor.
        unsafe { libc::close(self.0) };
    }
}

/// A file's mode, put back when this guard goes (whatever the test did meanwhile).
struct ModeGuard {
    path: std::path::PathBuf,
    mode: std::fs::Permissions,
}

impl ModeGuard {
    fn new(path: &std::path::Path) -> Self {
        let mode = std::fs::metadata(path).expect("metadata").permissions();
        Self {
            path: path.to_owned(),
            mode,
        }
    }

    /// False if the file is gone (its node with it).
    fn set(&self, mode: u32) -> bool {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&self.path, std::fs::Permissions::from_mode(mode)).is_ok()
    }

    fn restore(&self) {
        let _ = std::fs::set_permissions(&self.path, self.mode.clone());
    }
}

impl Drop for ModeGuard {
    fn drop(&mut self) {
        let _ = std::fs::set_permissions(&self.path, self.mode.clone());
    }
}

/// The details file of the live iceoryx2 node `name` (iceoryx2 0.10: `<node dir>/<node id>/*.details`).
fn node_details_file(name: &str) -> std::path::PathBuf {
    use iceoryx2::node::NodeView;
    let mut id = None;
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = &state {
            if view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == name)
            {
                id = Some(view.id().value());
            }
        }
        CallbackProgression::Continue
    })
    .expect("node list");
    let id = id.unwrap_or_else(|| panic!("no live node {name}"));
    let dir = std::path::PathBuf::from(Config::global_config().global.node_dir().to_string())
        .join(id.to_string());
    std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with(".details"))
        .unwrap_or_else(|| panic!("no details file in {}", dir.display()))
}

#[test]
fn a_node_list_read_that_misses_the_plant_once_is_no_death() {
    let mut spec = RunSpec::new("one-miss", "i", "realtime", 4.0);
    set_arg(&mut spec.plant, "--rate", "100");
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    lines.wait_for_progress();
    // iceoryx2 takes a details file whose mode is still its creation mode (0600) for one being written,
    // and a read of the node list then finds the node without its name: the plant is missing from it.
    let details = node_details_file(&format!("armrt-plant-{}", spec.run));
    let mode = ModeGuard::new(&details);
    let opened = OpenWatch::new(&details);
    for _ in 0..3 {
        if !mode.set(0o600) {
            break; // The plant has ended: the run did not survive the last miss.
        }
        // The supervisor's next look (every 100 ms) reads it and misses the plant; the one after does not.
        opened.wait_for_open();
        std::thread::sleep(Duration::from_millis(10));
        mode.restore();
        std::thread::sleep(Duration::from_millis(300));
    }
    drop(mode);
    for child in [controller, plant] {
        let out = wait_with_timeout(child, Duration::from_secs(30));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let out = wait_with_timeout(supervisor, Duration::from_secs(30));
    let stderr = lines.all();
    assert!(out.status.success(), "the plant is alive: {stderr}");
    let report = spec.report();
    assert!(report.head.dead_peers.is_empty(), "{report:?}");
    assert_eq!(report.ticks_recorded, 400);
}
