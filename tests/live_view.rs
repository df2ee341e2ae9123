//! The live view, with a real third-party client: Foxglove's own WebSocket protocol client
//! (`@foxglove/ws-protocol` over `ws`, decoding with `@foxglove/rosmsg2-serialization`) connects to a
//! running supervisor, reads what it streams, and steers the run (tests/live_client/client.mjs).

use crate::common;

use armrt::cdr::Steering;
use armrt::protocol::TorqueSample;
use common::{read_log, Log, Role, RunSpec};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// A 100 Hz realtime run of scenario (i) with the supervisor's live view on a free localhost port.
fn live_spec(tag: &str, duration: f64) -> RunSpec {
    let mut spec = RunSpec::new(tag, "i", "realtime", duration);
    common::set_arg(&mut spec.plant, "--rate", "100");
    spec.supervisor
        .extend(["--live".into(), "127.0.0.1:0".into()]);
    spec
}

/// What one client saw, in order.
struct Seen {
    events: Vec<Value>,
}

impl Seen {
    fn messages(&self, topic: &str) -> Vec<&Value> {
        self.events
            .iter()
            .filter(|e| e["event"] == "message" && e["topic"] == topic)
            .collect()
    }

    fn statuses(&self) -> Vec<(u64, String)> {
        self.events
            .iter()
            .filter(|e| e["event"] == "status")
            .map(|e| {
                (
                    e["level"].as_u64().expect("level"),
                    e["message"].as_str().expect("message").to_owned(),
                )
            })
            .collect()
    }
}

/// The live view's ws:// URL, once the supervisor says it listens.
fn live_url(lines: &mut common::Lines) -> String {
    let line = lines.wait_for("live view address", |l| l.contains("live view on ws://"));
    line.split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .expect("ws:// URL")
        .to_owned()
}

/// Runs the three processes and a client (`client`: its command for the live view's URL), which starts
/// once the supervisor listens; returns the JSON lines the client printed, the log and the controller's
/// stderr, all four having succeeded.
fn run_with(spec: &RunSpec, client: impl FnOnce(&str) -> Command) -> (Vec<Value>, Log, String) {
    run_with_after(spec, |_| {}, client)
}

/// [`run_with`], the client started only once `ready` has seen what it waits for on the supervisor's
/// stderr.
fn run_with_after(
    spec: &RunSpec,
    ready: impl FnOnce(&mut common::Lines),
    client: impl FnOnce(&str) -> Command,
) -> (Vec<Value>, Log, String) {
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let url = live_url(&mut lines);
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    ready(&mut lines);
    let client = client(&url)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the client (scripts/setup-node.sh installs the Node.js client's packages)");
    let client = common::wait_with_timeout(client, Duration::from_secs(60));
    assert!(
        client.status.success(),
        "client: {}",
        String::from_utf8_lossy(&client.stderr)
    );
    let events = json_lines(&String::from_utf8_lossy(&client.stdout));
    let (log, controller_stderr) = finish(spec, supervisor, lines, controller, plant);
    (events, log, controller_stderr)
}

/// The client's JSON lines.
fn json_lines(stdout: &str) -> Vec<Value> {
    stdout
        .lines()
        .map(|l| serde_json::from_str(l).expect("client prints JSON lines"))
        .collect()
}

/// Waits for the run's three processes, each of which must succeed; the log and the controller's stderr.
fn finish(
    spec: &RunSpec,
    supervisor: Child,
    mut lines: common::Lines,
    controller: Child,
    plant: Child,
) -> (Log, String) {
    let mut controller_stderr = String::new();
    for (child, role) in [(controller, Role::Controller), (plant, Role::Plant)] {
        let out = common::wait_with_timeout(child, Duration::from_secs(60));
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{role:?}: {stderr}");
        if role == Role::Controller {
            controller_stderr = stderr;
        }
    }
    let out = common::wait_with_timeout(supervisor, Duration::from_secs(60));
    assert!(out.status.success(), "supervisor: {}", lines.all());
    (read_log(&spec.mcap()), controller_stderr)
}

/// Like [`run_with`], but the client connects before the plant and the controller start, and they start
/// only once the client's first line (`first_event`) says it has done what it does before the run.
fn run_with_client_first(
    spec: &RunSpec,
    first_event: &str,
    client: impl FnOnce(&str) -> Command,
) -> (Vec<Value>, Log) {
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let url = live_url(&mut lines);
    let mut client = client(&url)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the client");
    let mut stdout = BufReader::new(client.stdout.take().expect("piped stdout"));
    // Bounded: without peers the supervisor gives up after its peer timeout and closes the server.
    let mut first = String::new();
    stdout.read_line(&mut first).expect("read the client");
    let first: Value = serde_json::from_str(&first)
        .unwrap_or_else(|_| panic!("the client's first line is JSON: {first:?}"));
    assert_eq!(first["event"], first_event, "{first}");
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).expect("read the client");
    let client = common::wait_with_timeout(client, Duration::from_secs(60));
    assert!(
        client.status.success(),
        "client: {}",
        String::from_utf8_lossy(&client.stderr)
    );
    let mut events = vec![first];
    events.extend(json_lines(&rest));
    let (log, _) = finish(spec, supervisor, lines, controller, plant);
    (events, log)
}

/// Runs the three processes with Foxglove's client connected (`client_args` go to client.mjs after the
/// URL); returns what it saw and the log.
fn run_with_client(spec: &RunSpec, client_args: &[&str]) -> (Seen, Log) {
    let (events, log, _) = run_with(spec, |url| {
        let mut node = Command::new("node");
        node.arg(common::repo_root().join("tests/live_client/client.mjs"))
            .args(["--url", url])
            .args(client_args);
        node
    });
    (Seen { events }, log)
}

/// A decoded float64[2] (the reader gives a Float64Array, which JSON writes as {"0": a, "1": b}).
fn pair(v: &Value) -> [f64; 2] {
    let at = |i: usize| {
        v.get(i)
            .or_else(|| v.get(i.to_string()))
            .and_then(Value::as_f64)
            .unwrap_or_else(|| panic!("no element {i} in {v}"))
    };
    [at(0), at(1)]
}

fn log_time(event: &Value) -> u64 {
    event["log_time"]
        .as_str()
        .and_then(|s| s.parse().ok())
        .expect("log_time")
}

/// The tick a status like "accepted: … from tick 174 (t = 1.740 s)" names.
fn stated_tick(status: &str) -> u64 {
    status
        .split("from tick ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|k| k.parse().ok())
        .unwrap_or_else(|| panic!("no tick in {status:?}"))
}

fn torque_of(log: &Log, seq: u64) -> &TorqueSample {
    &log.torques
        .iter()
        .find(|(_, t)| t.seq == seq)
        .unwrap_or_else(|| panic!("no torque for state {seq}"))
        .1
}

fn accepted(log: &Log) -> Vec<&Steering> {
    log.steering
        .iter()
        .map(|(_, s)| s)
        .filter(|s| s.accepted)
        .collect()
}

#[test]
fn a_live_client_decodes_the_same_joint_states_and_frames_as_the_log_at_the_same_ticks() {
    let spec = live_spec("live-read", 2.0);
    let (seen, log) = run_with_client(
        &spec,
        &["--topic", "/joint_state", "--topic", "/tf", "--count", "30"],
    );
    let states = seen.messages("/joint_state");
    assert_eq!(states.len(), 30);
    for event in &states {
        let t = log_time(event);
        let (_, logged) = log
            .states
            .iter()
            .find(|(at, _)| *at == t)
            .unwrap_or_else(|| panic!("no logged state at log time {t}"));
        assert_eq!(pair(&event["msg"]["position"]), logged.position[..]);
        assert_eq!(pair(&event["msg"]["velocity"]), logged.velocity[..]);
        assert_eq!(pair(&event["msg"]["effort"]), logged.effort[..]);
        assert_eq!(
            event["msg"]["name"],
            serde_json::json!(["joint1", "joint2"])
        );
    }
    let frames = seen.messages("/tf");
    assert_eq!(frames.len(), 30);
    for event in &frames {
        let t = log_time(event);
        let (_, logged) = log.tf.iter().find(|(at, _)| *at == t).expect("logged /tf");
        let live = event["msg"]["transforms"].as_array().expect("transforms");
        assert_eq!(live.len(), logged.transforms.len());
        for (l, ours) in live.iter().zip(&logged.transforms) {
            assert_eq!(l["child_frame_id"], ours.child_frame_id.as_str());
            let r = &l["transform"]["rotation"];
            let q = ["x", "y", "z", "w"].map(|k| r[k].as_f64().expect("quaternion"));
            assert_eq!(q, ours.rotation);
        }
    }
}

#[test]
fn a_setpoint_from_a_live_client_applies_from_the_tick_the_supervisor_states() {
    let spec = live_spec("live-setpoint", 3.0);
    let (seen, log) = run_with_client(
        &spec,
        &[
            "--topic",
            "/joint_state",
            "--count",
            "20",
            "--send",
            r#"{"theta_d": [0.5, -0.3]}"#,
        ],
    );
    let statuses = seen.statuses();
    assert_eq!(statuses.len(), 1, "{statuses:?}");
    let (level, message) = &statuses[0];
    assert_eq!(*level, 0, "info, not an error: {message}");
    let k = stated_tick(message);
    let changes = accepted(&log);
    assert_eq!(changes.len(), 1);
    assert_eq!(changes[0].from_seq, k);
    assert_eq!(changes[0].theta_d, [0.5, -0.3]);
    assert!(changes[0].source.starts_with("foxglove client"));
    // The scenario's reference up to tick k − 1, the new one from tick k on, in the torques themselves.
    let before = torque_of(&log, k - 1).theta_d;
    assert_ne!(before, [0.5, -0.3]);
    assert_eq!(torque_of(&log, k).theta_d, [0.5, -0.3]);
    assert!(log
        .torques
        .iter()
        .all(|(_, t)| (t.seq < k) == (t.theta_d == before)));
    // And the setpoint channel records the change at its tick.
    assert!(log
        .setpoints
        .iter()
        .any(|(_, (from, theta_d))| *from == k && *theta_d == [0.5, -0.3]));
}

/// The first state at which two logs differ, bit for bit.
fn first_difference(a: &Log, b: &Log) -> Option<u64> {
    let seq = |t: u64| t / 10_000_000;
    a.states
        .iter()
        .zip(&b.states)
        .find(|((ta, sa), (tb, sb))| {
            ta != tb || sa.position != sb.position || sa.velocity != sb.velocity
        })
        .map(|((t, _), _)| seq(*t))
}

/// Asserts the realtime log equals the lockstep one up to the first deadline miss (after one, the
/// plant applied its fallback, so the next state differs and every later one may).
fn assert_matches_until_the_first_miss(realtime: &Log, lockstep: &Log) {
    let first_miss = realtime
        .ticks
        .iter()
        .find(|(_, t)| t.outcome().is_some_and(|o| o.is_miss()))
        .map(|(_, t)| t.seq - 1);
    let diff = first_difference(realtime, lockstep);
    match first_miss {
        None => assert_eq!(diff, None, "a run without misses is bit-exact"),
        Some(miss) => assert_eq!(
            diff,
            Some(miss + 1),
            "first difference vs first miss {miss}"
        ),
    }
}

#[test]
fn invalid_changes_from_a_live_client_are_refused_with_the_reason_and_change_nothing() {
    let spec = live_spec("live-refuse", 2.0);
    let (seen, log) = run_with_client(
        &spec,
        &[
            "--topic",
            "/joint_state",
            "--count",
            "10",
            "--send",
            r#"{"zeta": 0.5, "omega0": 4}"#,
            "--send",
            r#"{"zeta": "stiff", "omega0": 4}"#,
            "--send",
            r#"{"k1": -16, "k2": 5.6}"#,
            "--send",
            r#"{"theta_d": [0.5]}"#,
        ],
    );
    let statuses = seen.statuses();
    assert_eq!(statuses.len(), 4, "{statuses:?}");
    // Foxglove's status levels: 0 info, 1 warning, 2 error.
    assert!(
        statuses
            .iter()
            .all(|(level, m)| *level == 2 && m.starts_with("refused")),
        "{statuses:?}"
    );
    assert!(
        statuses[0].1.contains("below 1/sqrt(2)"),
        "{}",
        statuses[0].1
    );
    assert!(statuses[1].1.contains("invalid type"), "{}", statuses[1].1);
    assert!(statuses[2].1.contains("k1 = -16"), "{}", statuses[2].1);
    let refused: Vec<&Steering> = log.steering.iter().map(|(_, s)| s).collect();
    assert_eq!(refused.len(), 4);
    assert!(refused.iter().all(|s| !s.accepted && !s.reason.is_empty()));
    // The run went on as if nothing had been sent: the same bits as a lockstep run of it.
    let report = spec.report();
    assert_eq!(report.ticks_recorded, report.head.ticks_expected);
    let lockstep = RunSpec::new("live-refuse-ref", "i", "lockstep", 2.0);
    let mut lockstep = lockstep;
    common::set_arg(&mut lockstep.plant, "--rate", "100");
    lockstep.run_all().assert_success();
    assert_matches_until_the_first_miss(&log, &read_log(&lockstep.mcap()));
}

#[test]
fn a_run_steered_live_replays_in_lockstep_to_the_same_bits() {
    let spec = live_spec("live-steer", 3.0);
    let (seen, live_log) = run_with_client(
        &spec,
        &[
            "--topic",
            "/joint_state",
            "--count",
            "20",
            "--send",
            r#"{"theta_d": [0.5, -0.3]}"#,
            "--send",
            r#"{"zeta": 1.0, "omega0": 6}"#,
            "--send",
            r#"{"k1": 30, "k2": 12}"#,
        ],
    );
    assert!(
        seen.statuses().iter().all(|(level, _)| *level == 0),
        "{:?}",
        seen.statuses()
    );
    let changes = accepted(&live_log);
    assert_eq!(changes.len(), 3);
    assert_eq!(changes[1].gains, {
        let g = armrt::control::design(1.0, 6.0).unwrap().gains;
        [g.k1, g.k2, g.k3]
    });
    assert_eq!(changes[2].gains, [30.0, 12.0, 30.0]);

    let mut replay = RunSpec::new("live-replay", "i", "lockstep", 3.0);
    common::set_arg(&mut replay.plant, "--rate", "100");
    replay.supervisor.extend([
        "--steer-from".into(),
        spec.mcap().to_str().expect("utf-8").into(),
    ]);
    replay.run_all().assert_success();
    let replay_log = read_log(&replay.mcap());
    let replayed = accepted(&replay_log);
    assert_eq!(
        replayed
            .iter()
            .map(|s| (s.from_seq, s.gains.map(f64::to_bits)))
            .collect::<Vec<_>>(),
        changes
            .iter()
            .map(|s| (s.from_seq, s.gains.map(f64::to_bits)))
            .collect::<Vec<_>>()
    );
    assert_matches_until_the_first_miss(&live_log, &replay_log);
    // Without the changes the run differs from the first of them on: the replay proves they applied.
    let mut plain = RunSpec::new("live-plain", "i", "lockstep", 3.0);
    common::set_arg(&mut plain.plant, "--rate", "100");
    plain.run_all().assert_success();
    assert_eq!(
        first_difference(&replay_log, &read_log(&plain.mcap())),
        Some(changes[0].from_seq + 1)
    );
}

#[test]
fn a_run_steered_live_replays_bit_for_bit_with_armrt_replay() {
    let spec = live_spec("live-steer-replay", 2.0);
    let (seen, live_log) = run_with_client(
        &spec,
        &[
            "--topic",
            "/joint_state",
            "--count",
            "20",
            "--send",
            r#"{"theta_d": [0.5, -0.3]}"#,
            "--send",
            r#"{"k1": 30, "k2": 12}"#,
        ],
    );
    assert!(
        seen.statuses().iter().all(|(level, _)| *level == 0),
        "{:?}",
        seen.statuses()
    );
    assert_eq!(accepted(&live_log).len(), 2);
    common::assert_replays_bit_for_bit(&spec.mcap(), live_log.torques.len());
}

#[test]
fn the_constrained_law_refuses_gain_changes_and_says_why() {
    let mut spec = live_spec("live-constrained", 2.0);
    spec.controller.extend(
        [
            "--law",
            "constrained",
            "--horizon",
            "5",
            "--torque-limit",
            "50,50",
        ]
        .map(String::from),
    );
    let (seen, log) = run_with_client(
        &spec,
        &[
            "--topic",
            "/joint_state",
            "--count",
            "10",
            "--send",
            r#"{"zeta": 1.0, "omega0": 5}"#,
        ],
    );
    let statuses = seen.statuses();
    assert_eq!(statuses.len(), 1);
    assert_eq!(statuses[0].0, 2);
    assert!(
        statuses[0].1.contains("takes no gain changes"),
        "{}",
        statuses[0].1
    );
    assert!(accepted(&log).is_empty());
}

#[test]
fn a_stalled_live_client_loses_its_own_messages_and_the_run_loses_none() {
    // 5 kHz: about 4 MB/s of live data, more than the server's queue and the kernel's socket buffers hold
    // for the stall.
    let mut spec = RunSpec::new("live-stall", "ii", "realtime", 4.0);
    common::set_arg(&mut spec.plant, "--rate", "5000");
    spec.supervisor
        .extend(["--live".into(), "127.0.0.1:0".into()]);
    // Subscribed and stalled before the run starts, so the stall spans its first 2-3 s however late the
    // client got a CPU: far more than the server's 16 384-message queue and the kernel's buffers hold. Then
    // it reads what is left.
    let (events, log) = run_with_client_first(&spec, "stalled", |url| {
        let mut python = Command::new("python3");
        python
            .arg(common::repo_root().join("tests/live_client/stalled_client.py"))
            .args([url, "3"]);
        python
    });
    let stalled = events
        .iter()
        .find(|e| e["event"] == "stalled")
        .expect("it stalled");
    assert!(
        stalled["channels"].as_u64() >= Some(5),
        "subscribed to every channel: {stalled}"
    );
    let report = spec.report();
    let ticks = report.head.ticks_expected;
    assert_eq!(report.ticks_recorded, ticks);
    assert_eq!(report.logger.samples_lost, 0);
    assert_eq!(log.states.len() as u64, ticks);
    assert_eq!(log.tf.len() as u64, ticks);
    // Over TCP nothing is lost on the way: states missing between the first and the last the client
    // received are the ones the server dropped from this client's queue while it read nothing.
    let resumed = events
        .iter()
        .find(|e| e["event"] == "resumed")
        .expect("it resumed");
    let received = &resumed["received"]["/joint_state"];
    let at = |i: usize| {
        received[i]
            .as_u64()
            .or_else(|| received[i].as_str().and_then(|s| s.parse().ok()))
            .expect("count and log times")
    };
    let (count, first, last) = (at(0), at(1), at(2));
    let spanned = (last - first) / 200_000 + 1;
    assert!(
        count < spanned,
        "the stalled client received {count} of the {spanned} states between its first and last"
    );
}

#[test]
fn the_python_ros2_reader_decodes_the_live_timing_and_steering_channels() {
    let spec = live_spec("live-pyread", 2.0);
    let (_, log) = run_with_client(
        &spec,
        &[
            "--topic",
            "/joint_state",
            "--count",
            "10",
            "--send",
            r#"{"zeta": 0.5, "omega0": 4}"#,
        ],
    );
    let decoded = common::python_decode(&spec.mcap());
    let topics = &decoded["topics"];
    // Once a second of a 2 s run.
    assert!(!log.timing.is_empty());
    assert_eq!(topics["/armrt/timing"]["count"], log.timing.len() as u64);
    let (ours, py) = (&log.timing[0].1, &topics["/armrt/timing"]["first"]);
    assert_eq!(py["seq"], ours.seq);
    assert_eq!(py["ticks"], ours.ticks);
    assert_eq!(py["s2a_p99_us"].as_f64(), Some(ours.s2a_p99_us));
    assert_eq!(py["last_misses"], ours.last_misses);
    assert!(
        ours.ticks_per_s > 50.0 && ours.ticks_per_s < 150.0,
        "{} ticks/s at 100 Hz",
        ours.ticks_per_s
    );
    let steering = &topics["/armrt/steering"];
    assert_eq!(steering["count"], 1);
    assert_eq!(steering["first"]["accepted"], false);
    assert_eq!(
        steering["first"]["reason"].as_str(),
        Some(log.steering[0].1.reason.as_str())
    );
}

#[test]
fn live_changes_reach_the_controller_without_a_heap_allocation_in_its_loop() {
    let mut spec = live_spec("live-alloc", 2.0);
    spec.controller.push("--report-allocations".into());
    let (events, log, controller) = run_with(&spec, |url| {
        let mut node = Command::new("node");
        node.arg(common::repo_root().join("tests/live_client/client.mjs"))
            .args(["--url", url, "--topic", "/joint_state", "--count", "10"])
            .args(["--send", r#"{"theta_d": [0.4, 0.1]}"#])
            .args(["--send", r#"{"zeta": 0.9, "omega0": 5}"#]);
        node
    });
    assert_eq!(events.iter().filter(|e| e["event"] == "status").count(), 2);
    assert_eq!(accepted(&log).len(), 2);
    let report = controller
        .lines()
        .find(|l| l.contains("heap allocations in the answer loop"))
        .unwrap_or_else(|| panic!("no allocation report:\n{controller}"));
    assert!(
        report.starts_with("armrt-controller: 0 heap allocations"),
        "{report}"
    );
    assert!(!controller.contains("refused"), "{controller}");
    assert!(!controller.contains("arrived after"), "{controller}");
}

#[test]
fn a_client_that_subscribes_late_gets_the_arms_urdf_at_once() {
    let spec = live_spec("live-urdf", 3.0);
    // It connects once the supervisor reports progress, about a second into the run: long after the URDF
    // went out, before tick 0.
    let (events, log, _) = run_with_after(
        &spec,
        |lines| {
            lines.wait_for_progress();
        },
        |url| {
            let mut node = Command::new("node");
            node.arg(common::repo_root().join("tests/live_client/client.mjs"))
                .args([
                    "--url",
                    url,
                    "--topic",
                    "/robot_description",
                    "--count",
                    "1",
                ]);
            node
        },
    );
    let seen = Seen { events };
    let urdf = seen.messages("/robot_description");
    assert_eq!(urdf.len(), 1);
    assert_eq!(
        urdf[0]["msg"]["data"].as_str(),
        Some(armrt::math::urdf::urdf(&armrt::math::urdf::ArmGeometry::seed()).as_str())
    );
    // Once in the log, at the start.
    assert_eq!(log.robot_description.len(), 1);
    assert_eq!(log.robot_description[0].0, 0);
}

#[test]
fn a_setpoint_from_a_live_client_in_lockstep_lands_exactly_on_its_stated_tick() {
    // The pure-Python plant keeps lockstep slow enough (thousands of ticks a second) for a client to
    // take part; it honours the logger's flow control, which is what makes the tick exact.
    let mut spec = RunSpec::new("live-lockstep", "i", "lockstep", 100.0)
        .with_python_plant("examples/python/arm_plant.py");
    common::set_arg(&mut spec.plant, "--rate", "100");
    spec.supervisor
        .extend(["--live".into(), "127.0.0.1:0".into()]);
    let (seen, log) = run_with_client(
        &spec,
        &[
            "--topic",
            "/joint_state",
            "--count",
            "5",
            "--send",
            r#"{"theta_d": [0.2, 0.1]}"#,
        ],
    );
    let statuses = seen.statuses();
    assert_eq!(statuses.len(), 1, "{statuses:?}");
    assert_eq!(statuses[0].0, 0, "{}", statuses[0].1);
    let k = stated_tick(&statuses[0].1);
    assert_eq!(torque_of(&log, k).theta_d, [0.2, 0.1]);
    assert_ne!(torque_of(&log, k - 1).theta_d, [0.2, 0.1]);
}

#[test]
fn a_client_flooding_the_steering_topic_before_the_run_queues_64_requests_and_20_a_second_are_decided(
) {
    let spec = live_spec("live-flood", 1.0);
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let url = live_url(&mut lines);
    let burst = 200;
    let mut client = Command::new("node")
        .arg(common::repo_root().join("tests/live_client/client.mjs"))
        .args(["--url", &url, "--burst", &burst.to_string()])
        .args(["--send", r#"{"theta_d": [0.5]}"#])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the client (scripts/setup-node.sh installs the Node.js client's packages)");
    let mut answers = common::Lines::of(client.stdout.take().expect("stdout"));
    // While the supervisor still waits for its peers it takes no request: beyond its queue of 64 each
    // is refused at once, so the flood cannot grow its memory.
    let queue_full = |l: &str| l.contains("requests already wait for the supervisor");
    for _ in 0..burst - 64 {
        answers.wait_for("a refusal of a full queue", queue_full);
    }
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    let client = common::wait_with_timeout(client, Duration::from_secs(60));
    assert!(
        client.status.success(),
        "client: {}",
        String::from_utf8_lossy(&client.stderr)
    );
    for child in [controller, plant, supervisor] {
        let out = common::wait_with_timeout(child, Duration::from_secs(60));
        assert!(out.status.success(), "{}", lines.all());
    }
    let statuses: Vec<String> = answers
        .all()
        .lines()
        .filter(|l| l.contains(r#""event":"status""#))
        .map(str::to_owned)
        .collect();
    assert_eq!(statuses.len(), burst, "every request is answered");
    let count = |needle: &str| statuses.iter().filter(|s| s.contains(needle)).count();
    assert_eq!(
        count("requests already wait for the supervisor"),
        burst - 64
    );
    // Of the 64 queued, the first 20 are decided (and logged) in their second, the rest refused unlogged.
    assert_eq!(count("more than 20 changes a second"), 64 - 20);
    let log = read_log(&spec.mcap());
    assert_eq!(log.steering.len(), 20);
    assert!(log.steering.iter().all(|(_, s)| !s.accepted));
}
