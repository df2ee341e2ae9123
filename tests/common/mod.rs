//! Helpers for tests that launch the real binaries as separate processes.
#![allow(dead_code)]

use armrt::cdr::{self, JointError, JointStateMsg, Setpoint, TickTiming};
use armrt::log::format::{self, Logged};
use armrt::protocol::{ControllerStats, StateSample, TorqueSample};
use armrt::report::timing::Percentiles;
use armrt::report::Report;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The workspace's target folder (tests run from target/<profile>/deps/).
fn target_dir() -> PathBuf {
    if let Ok(dir) = std::env::var("CARGO_TARGET_DIR") {
        return PathBuf::from(dir);
    }
    let exe = std::env::current_exe().expect("test executable path");
    exe.ancestors().nth(3).expect("target folder").to_path_buf()
}

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Builds the three release binaries and the examples (the kit's plant and controller) once per test
/// process and returns their folder. All features, as scripts/test.sh builds the tests: the live view too.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut build = Command::new(cargo);
        build.current_dir(repo_root()).args(BUILD_ARGS);
        // Cargo sets these for a test process. Some build scripts (ring's) declare them with
        // rerun-if-env-changed, so a build that saw them would rebuild ring, rustls and Zenoh, and the next
        // `cargo test` from the shell would rebuild them back (minutes each, both ways).
        for (name, _) in std::env::vars_os() {
            let name = name.to_string_lossy();
            if name.starts_with("CARGO_PKG_")
                || name.starts_with("CARGO_MANIFEST_")
                || name.starts_with("CARGO_BIN_")
                || [
                    "CARGO_CRATE_NAME",
                    "CARGO_PRIMARY_PACKAGE",
                    "CARGO_TARGET_TMPDIR",
                    "OUT_DIR",
                    // Set by `scripts/test.sh --times` for libtest only.
                    "RUSTC_BOOTSTRAP",
                ]
                .contains(&name.as_ref())
            {
                build.env_remove(name.as_ref());
            }
        }
        let status = build.status().expect("run cargo build");
        assert!(status.success(), "building the binaries failed");
        target_dir().join("release")
    })
}

/// What `scripts/test.sh` builds before the tests (the same arguments, so that this build finds it done).
const BUILD_ARGS: [&str; 7] = [
    "build",
    "--release",
    "--quiet",
    "--workspace",
    "--all-features",
    "--bins",
    "--examples",
];

pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// A command of this build: "armrt-plant" (an executable), or "armrt plot" (the front door and its
/// subcommand).
pub fn program(name: &str) -> Command {
    let mut words = name.split_whitespace();
    let mut command = Command::new(bin(words.next().expect("a program name")));
    command.args(words);
    command
}

/// A run name no other test (or test process) uses.
pub fn unique_run(tag: &str) -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    format!("t{}-{tag}-{n}", std::process::id())
}

/// A fresh output folder under the target folder.
pub fn out_dir(run: &str) -> PathBuf {
    let dir = target_dir().join("test-runs").join(run);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create output folder");
    dir
}

/// One of the three processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Plant,
    Controller,
    Supervisor,
}

impl Role {
    /// As in the iceoryx2 node name `armrt-<role>-<run>`.
    pub fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Supervisor => "supervisor",
        }
    }
}

/// Waits (10 s at most) until an iceoryx2 node of this name is alive, or `child` has exited.
pub fn wait_for_node(name: &str, child: &mut Child) {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let began = Instant::now();
    while began.elapsed() < Duration::from_secs(10) {
        if child.try_wait().ok().flatten().is_some() {
            return;
        }
        let mut found = false;
        let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
            if let NodeState::Alive(view) = state {
                found |= view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == name);
            }
            CallbackProgression::Continue
        });
        if found {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no iceoryx2 node {name} within 10 s");
}

pub struct RunSpec {
    pub run: String,
    pub out: PathBuf,
    /// Another plant program (it gets `plant` as its arguments); None: armrt-plant.
    pub plant_program: Option<PathBuf>,
    pub plant: Vec<String>,
    pub controller: Vec<String>,
    pub supervisor: Vec<String>,
}

impl RunSpec {
    /// Lockstep or realtime run of a seed scenario at 1 kHz.
    pub fn new(tag: &str, scenario: &str, mode: &str, duration: f64) -> Self {
        let run = unique_run(tag);
        let out = out_dir(&run);
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        Self {
            plant: s(&[
                "--run",
                &run,
                "--scenario",
                scenario,
                "--mode",
                mode,
                "--rate",
                "1000",
            ]),
            controller: s(&["--run", &run, "--scenario", scenario]),
            supervisor: s(&[
                "--run",
                &run,
                "--duration",
                &duration.to_string(),
                "--out",
                out.to_str().expect("utf-8 path"),
                "--quiet",
            ]),
            run,
            out,
            plant_program: None,
        }
    }

    /// The plant is the Python script `script` (a path in the repository) run by the project's .venv
    /// Python, which has the armrt package (python/) installed.
    pub fn with_python_plant(mut self, script: &str) -> Self {
        self.plant_program = Some(venv_python());
        let script = repo_root().join(script);
        self.plant
            .insert(0, script.to_str().expect("utf-8 path").to_owned());
        self
    }

    /// The plant is scripts/plants/mujoco_plant.py run by the project's .venv Python.
    pub fn with_mujoco_plant(self) -> Self {
        self.with_python_plant("scripts/plants/mujoco_plant.py")
    }

    pub fn mcap(&self) -> PathBuf {
        self.out.join(format!("{}.mcap", self.run))
    }

    pub fn report(&self) -> Report {
        read_report(&self.out, &self.run)
    }

    pub fn spawn(&self, role: Role) -> Child {
        let (name, args) = match role {
            Role::Plant => ("armrt-plant", &self.plant),
            Role::Controller => ("armrt-controller", &self.controller),
            Role::Supervisor => ("armrt-supervisor", &self.supervisor),
        };
        let program = match (role, &self.plant_program) {
            (Role::Plant, Some(program)) => program.clone(),
            _ => bin(name),
        };
        Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"))
    }

    /// Starts `role` with its stderr read line by line (the supervisor not quiet, so that it prints its
    /// progress), for tests that wait for an event instead of sleeping.
    pub fn spawn_watched(&self, role: Role) -> (Child, Lines) {
        let mut spec = RunSpec {
            run: self.run.clone(),
            out: self.out.clone(),
            plant_program: self.plant_program.clone(),
            plant: self.plant.clone(),
            controller: self.controller.clone(),
            supervisor: self.supervisor.clone(),
        };
        spec.supervisor.retain(|a| a != "--quiet");
        let mut child = spec.spawn(role);
        let lines = Lines::of(child.stderr.take().expect("stderr"));
        (child, lines)
    }

    /// Runs all three, SIGSTOPs `victim` for `stall` once the supervisor reports progress, SIGCONTs it,
    /// asserts that all three succeed and returns the report.
    pub fn run_with_a_stall(&self, victim: Role, stall: Duration) -> Report {
        let (supervisor, mut lines) = self.spawn_watched(Role::Supervisor);
        let controller = self.spawn(Role::Controller);
        let plant = self.spawn(Role::Plant);
        lines.wait_for_progress();
        let pid = match victim {
            Role::Plant => plant.id(),
            Role::Controller => controller.id(),
            Role::Supervisor => supervisor.id(),
        } as i32;
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(pid, libc::SIGSTOP) };
        std::thread::sleep(stall);
        unsafe { libc::kill(pid, libc::SIGCONT) };
        for child in [controller, plant] {
            let out = wait_with_timeout(child, Duration::from_secs(60));
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let out = wait_with_timeout(supervisor, Duration::from_secs(60));
        assert!(out.status.success(), "{}", lines.all());
        self.report()
    }

    /// Runs the three, SIGKILLs the controller at the supervisor's first progress line, and asserts that
    /// the plant completed its run and the supervisor exited 3 (a dead peer is a peer failure); returns the
    /// supervisor's output and its stderr.
    pub fn run_and_kill_the_controller_at_the_first_progress(&self) -> (Output, String) {
        let (supervisor, mut supervisor_lines) = self.spawn_watched(Role::Supervisor);
        let controller = self.spawn(Role::Controller);
        let plant = self.spawn(Role::Plant);
        supervisor_lines.wait_for_progress();
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(controller.id() as i32, libc::SIGKILL) };
        let _ = wait_with_timeout(controller, Duration::from_secs(5));
        let plant_out = wait_with_timeout(plant, Duration::from_secs(30));
        let supervisor_out = wait_with_timeout(supervisor, Duration::from_secs(30));
        assert!(
            plant_out.status.success(),
            "{}",
            String::from_utf8_lossy(&plant_out.stderr)
        );
        let supervisor_err = supervisor_lines.all();
        assert_eq!(
            supervisor_out.status.code(),
            Some(3),
            "a dead peer is a peer failure: {supervisor_err}"
        );
        (supervisor_out, supervisor_err)
    }

    /// Starts the three processes in the given order (with a short pause between) and waits for all.
    pub fn run_in_order(&self, order: [Role; 3]) -> Outcome {
        let mut children = Vec::new();
        for role in order {
            children.push((role, self.spawn(role)));
            // The next one starts once this one's iceoryx2 node exists (a Python plant names its node
            // the same way: armrt.protocol.node).
            let child = &mut children.last_mut().expect("just pushed").1;
            wait_for_node(&format!("armrt-{}-{}", role.name(), self.run), child);
        }
        let mut outcome = Outcome::default();
        for (role, child) in children {
            let output = wait_with_timeout(child, Duration::from_secs(60));
            outcome.outputs.push((role, output));
        }
        outcome
    }

    pub fn run_all(&self) -> Outcome {
        self.run_in_order([Role::Supervisor, Role::Controller, Role::Plant])
    }
}

#[derive(Default)]
pub struct Outcome {
    pub outputs: Vec<(Role, Output)>,
}

impl Outcome {
    pub fn of(&self, role: Role) -> &Output {
        &self
            .outputs
            .iter()
            .find(|(r, _)| *r == role)
            .expect("role ran")
            .1
    }

    pub fn assert_success(&self) {
        for (role, out) in &self.outputs {
            assert!(
                out.status.success(),
                "{role:?} failed with {:?}\nstdout:\n{}\nstderr:\n{}",
                out.status,
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
}

/// Waits for a child, killing it if it outlives the timeout (the test then fails on its status).
pub fn wait_with_timeout(mut child: Child, timeout: Duration) -> Output {
    let began = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if began.elapsed() > timeout => {
                let _ = child.kill();
                break;
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => panic!("wait: {e}"),
        }
    }
    child.wait_with_output().expect("collect output")
}

pub fn exited_with(status: &ExitStatus, code: i32) -> bool {
    status.code() == Some(code)
}

/// `<out>/<run>.report.json`, as the supervisor wrote it.
/// The run's `<run>.report.json`, read back as the supervisor's own type.
pub fn read_report(out: &Path, run: &str) -> Report {
    let path = out.join(format!("{run}.report.json"));
    let text =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{} is not a report: {e}", path.display()))
}

/// Everything an MCAP log holds, decoded.
#[derive(Default, Debug)]
pub struct Log {
    pub states: Vec<(u64, JointStateMsg)>,
    pub torques: Vec<(u64, TorqueSample)>,
    pub ticks: Vec<(u64, TickTiming)>,
    pub setpoints: Vec<(u64, (u64, [f64; 2]))>,
    pub errors: Vec<(u64, (u64, [f64; 2]))>,
    /// `/armrt/mpc`, constrained law only.
    pub mpc: Vec<(u64, cdr::MpcTick)>,
    /// `/tf` and `/robot_description` (a plant that describes its arm).
    pub tf: Vec<(u64, cdr::TfMessage)>,
    pub robot_description: Vec<(u64, String)>,
    /// `/armrt/timing`, once a second.
    pub timing: Vec<(u64, cdr::TimingSummary)>,
    /// `/armrt/steering`.
    pub steering: Vec<(u64, cdr::Steering)>,
    /// `/armrt/peers`.
    pub peers: Vec<(u64, cdr::PeerEvent)>,
    pub has_summary: bool,
    pub summary_message_count: u64,
}

/// Reads a log back with the mcap crate, checking that it is complete (has its summary).
pub fn read_log(path: &Path) -> Log {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    let mut log = Log::default();
    if let Ok(Some(summary)) = mcap::Summary::read(&bytes) {
        log.has_summary = true;
        log.summary_message_count = summary.stats.map_or(0, |s| s.message_count);
    }
    for message in mcap::MessageStream::new(&bytes).expect("valid MCAP") {
        let message = message.expect("valid message");
        let t = message.log_time;
        let data = &message.data;
        let Some(channel) = format::channel(&message.channel.topic) else {
            panic!("unexpected topic {}", message.channel.topic);
        };
        match channel.index {
            i if i == format::JOINT_STATE.index => log
                .states
                .push((t, StateSample::decode(data).expect("JointState"))),
            i if i == format::TORQUE.index => log
                .torques
                .push((t, TorqueSample::decode(data).expect("torque"))),
            i if i == format::TICK.index => {
                log.ticks.push((t, TickTiming::decode(data).expect("tick")))
            }
            i if i == format::SETPOINT.index => {
                let s = Setpoint::decode(data).expect("setpoint");
                log.setpoints.push((t, (s.from_seq, s.theta_d)));
            }
            i if i == format::ERROR.index => {
                let e = JointError::decode(data).expect("error");
                log.errors.push((t, (e.seq, e.error)));
            }
            i if i == format::MPC.index => log
                .mpc
                .push((t, ControllerStats::decode(data).expect("mpc"))),
            i if i == format::TF.index => {
                log.tf.push((t, cdr::ArmFrames::decode(data).expect("tf")))
            }
            i if i == format::ROBOT_DESCRIPTION.index => log.robot_description.push((
                t,
                cdr::RobotDescription::decode(data)
                    .expect("robot description")
                    .data,
            )),
            i if i == format::TIMING.index => log
                .timing
                .push((t, cdr::TimingSummary::decode(data).expect("timing"))),
            i if i == format::PEERS.index => log
                .peers
                .push((t, cdr::PeerEvent::decode(data).expect("peer event"))),
            _ => log
                .steering
                .push((t, cdr::Steering::decode(data).expect("steering"))),
        }
    }
    log
}

/// armrt replay of `log` into `controller` (a command line; None: armrt's own), its replay log in a fresh
/// folder: the output, and the replay log's path.
pub fn replay(log: &Path, controller: Option<&str>, options: &[&str]) -> (Output, PathBuf) {
    let run = unique_run("replay");
    let out = out_dir(&run);
    let armrt_controller = bin("armrt-controller").display().to_string();
    let output = crate::common::program("armrt replay")
        .arg(log)
        .args([
            "--controller",
            controller.unwrap_or(&armrt_controller),
            "--run",
            &run,
            "--out",
        ])
        .arg(&out)
        .args(options)
        .output()
        .expect("run armrt replay");
    (output, out.join(format!("{run}.mcap")))
}

/// armrt replay of `log` into armrt's own controller gives every one of its `answered` torques again, bit
/// for bit (exit 0).
pub fn assert_replays_bit_for_bit(log: &Path, answered: usize) {
    let (out, _) = replay(log, None, &[]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains(&format!("compared {answered} ticks: {answered} equal")),
        "{text}"
    );
}

/// Sets `flag value` in an argument list, replacing an earlier value of the same flag.
pub fn set_arg(args: &mut Vec<String>, flag: &str, value: &str) {
    if let Some(i) = args.iter().position(|a| a == flag) {
        args[i + 1] = value.to_owned();
    } else {
        args.push(flag.to_owned());
        args.push(value.to_owned());
    }
}

/// Runs a binary that must refuse its arguments before starting anything: exit status 2, a message that
/// names the problem (`needle`), no panic.
pub fn refused(binary: &str, args: &[&str], needle: &str) {
    let out = program(binary)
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

/// `scripts/run.sh` with `args`, using the binaries `bin_dir()` built (run.sh is told not to build), as a plain
/// run (`--no-rt`) unless `args` ask for `--rt`: parallel tests must not all pile SCHED_FIFO onto one CPU.
pub fn run_script(args: &[&str]) -> Command {
    let mut command = run_script_as_given(args);
    if !args.contains(&"--rt") {
        command.arg("--no-rt");
    }
    command
}

/// `scripts/run.sh --plant PLANT --config configs/constrained_ii.toml --mode lockstep --duration 0.5` from the
/// repository root (the config's [plant] section handed to a foreign plant, the command line's mode over its
/// realtime); asserts it succeeded and returns the run's report and output folder.
pub fn run_foreign_plant_with_the_constrained_config(
    tag: &str,
    plant: &str,
) -> (Report, PathBuf, String) {
    let run = unique_run(tag);
    let out = out_dir(&run);
    let config = repo_root().join("configs/constrained_ii.toml");
    let output = run_script(&[
        "--plant",
        plant,
        "--config",
        config.to_str().expect("utf-8 path"),
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
        "--no-plot",
        "--run",
        &run,
        "--out",
        out.to_str().expect("utf-8 path"),
    ])
    .current_dir(repo_root())
    .output()
    .expect("run.sh");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    (read_report(&out, &run), out, run)
}

/// `scripts/run.sh --no-build` with exactly `args` (its own choice of real-time configuration).
pub fn run_script_as_given(args: &[&str]) -> Command {
    let target = bin_dir().parent().expect("target folder").to_path_buf();
    let mut command = Command::new("bash");
    command
        .arg(repo_root().join("scripts/run.sh"))
        .arg("--no-build")
        .args(args)
        .env("CARGO_TARGET_DIR", target);
    command
}

/// `program` run as the unprivileged user nobody, without capabilities (setpriv, from util-linux).
pub fn as_nobody(program: impl AsRef<std::ffi::OsStr>) -> Command {
    let mut command = Command::new("setpriv");
    command
        .args([
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            "--inh-caps=-all",
        ])
        .arg(program);
    command
}

/// Runs the project's Python with `args`, asserts it succeeded, and parses what it printed as JSON.
fn python_output_json<T: serde::de::DeserializeOwned>(args: &[&std::ffi::OsStr]) -> T {
    let out = Command::new(venv_python())
        .args(args)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON from python")
}

/// Runs `script` with the project's Python (which has the armrt package, python/) and parses what it prints
/// as JSON.
pub fn python_json<T: serde::de::DeserializeOwned>(script: &str) -> T {
    python_output_json(&["-c".as_ref(), script.as_ref()])
}

/// The project's Python (`.venv` with the pinned packages and the armrt package, made by
/// scripts/setup-python.sh, which scripts/test.sh runs).
pub fn venv_python() -> PathBuf {
    let python = repo_root().join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup-python.sh (scripts/test.sh does)",
        python.display()
    );
    python
}

/// A log decoded by the official Python readers (`scripts/mcap_check.py` in `.venv`), as JSON.
pub fn python_decode(log: &Path) -> serde_json::Value {
    let checker = repo_root().join("scripts/mcap_check.py");
    python_output_json(&[checker.as_os_str(), log.as_os_str()])
}

/// Per-tick figures from the log's own stamps, as the supervisor records them (ns, at least 1).
pub fn wake_latencies(log: &Log) -> Vec<u64> {
    log.ticks
        .iter()
        .filter(|(_, t)| t.nominal_ns != 0)
        .map(|(_, t)| (t.wake_latency_ns.max(0) as u64).max(1))
        .collect()
}

/// State publish → torque publish of every logged torque, ns (at least 1).
pub fn sense_to_actuate(log: &Log) -> Vec<u64> {
    log.torques
        .iter()
        .map(|(_, t)| t.stamp_ns.saturating_sub(t.state_stamp_ns).max(1))
        .collect()
}

/// The report's wake-up and sense-to-actuate figures are the log's per-tick stamps, summarized.
pub fn assert_latency_figures_match_the_log(report: &Report, log: &Log) {
    assert_percentiles_of(&report.wake_latency_ns, &wake_latencies(log), "wake-up");
    assert_percentiles_of(
        &report.sense_to_actuate_ns,
        &sense_to_actuate(log),
        "sense-to-actuate",
    );
}

/// Checks that a report's figures (count, min, p50 … p99.9, max) are those of `samples`, within the
/// histogram's resolution (3 significant digits), so that a report computed from anything else fails.
pub fn assert_percentiles_of(report: &Percentiles, samples: &[u64], what: &str) {
    let mut sorted = samples.to_vec();
    sorted.sort_unstable();
    let n = sorted.len();
    assert_eq!(report.count, n as u64, "{what}: count");
    assert!(n > 0, "{what}: no samples");
    let close = |reported: u64, exact: u64| {
        let tolerance = exact as f64 * 2e-3 + 1.0;
        (reported as f64 - exact as f64).abs() <= tolerance
    };
    let value = |q: &str| match q {
        "min" => report.min,
        "max" => report.max,
        "p50" => report.p50,
        "p90" => report.p90,
        "p99" => report.p99,
        _ => report.p999,
    };
    assert!(
        close(value("min"), sorted[0]),
        "{what}: min {} vs {}",
        value("min"),
        sorted[0]
    );
    assert!(
        close(value("max"), sorted[n - 1]),
        "{what}: max {} vs {}",
        value("max"),
        sorted[n - 1]
    );
    for (q, quantile) in [("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p999", 0.999)] {
        let v = value(q);
        // The sample of rank ⌈q·n⌉, allowing one rank either way for the rounding of q·n.
        let rank = (quantile * n as f64).ceil() as usize;
        let candidates = rank.saturating_sub(1).max(1)..=(rank + 1).min(n);
        assert!(
            candidates.clone().any(|r| close(v, sorted[r - 1])),
            "{what}.{q} = {v} ns, but the log's samples of rank {candidates:?} are {:?}",
            candidates
                .clone()
                .map(|r| sorted[r - 1])
                .collect::<Vec<_>>()
        );
    }
}

/// A child's stderr, line by line, as it is written.
pub struct Lines {
    rx: Receiver<String>,
    pub seen: Vec<String>,
}

impl Lines {
    pub fn of(stderr: impl std::io::Read + Send + 'static) -> Self {
        use std::io::BufRead as _;
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr)
                .lines()
                .map_while(Result::ok)
            {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            rx,
            seen: Vec::new(),
        }
    }

    /// Waits (30 s at most) for a line that `wanted` accepts and returns it.
    pub fn wait_for(&mut self, what: &str, wanted: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if wanted(&line) {
                        return line;
                    }
                }
                Err(_) => panic!("no {what} on stderr:\n{}", self.seen.join("\n")),
            }
        }
    }

    /// Waits for the supervisor's first progress line (the run has been going for about a second) and
    /// returns the lowest tick it can have seen last by then: the line rounds its seconds to 0.01 s, so
    /// at 1 kHz it had taken at least (s − 0.005)·1000 states, the last of them one less.
    pub fn wait_for_progress(&mut self) -> u64 {
        let line = self.wait_for("supervisor progress line", |l| {
            l.starts_with("armrt-supervisor:") && l.contains("ticks/s")
        });
        // "armrt-supervisor:   0.95 / 4.00 s …": simulated seconds so far, at 1 kHz.
        let seconds: f64 = line
            .trim_start_matches("armrt-supervisor:")
            .split_whitespace()
            .next()
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("progress line {line:?}"));
        (((seconds - 0.005) * 1000.0).floor().max(1.0) as u64) - 1
    }

    /// Everything written so far and until the writer closes (2 s at most after its last line).
    pub fn all(&mut self) -> String {
        while let Ok(line) = self.rx.recv_timeout(Duration::from_secs(2)) {
            self.seen.push(line);
        }
        self.seen.join("\n")
    }
}

const FLAG_SAFE_MODE: u32 = armrt::protocol::FLAG_SAFE_MODE;

/// The watchdog's rules, applied to the logged outcomes: the ticks at which safe mode must begin and end,
/// with the default torque timeout (as long as `safe_after` ticks take).
pub fn expected_safe_mode(
    log: &Log,
    safe_after: u32,
    recover_after: u32,
) -> Vec<(u64, Option<u64>)> {
    let period_ns = match log.ticks.as_slice() {
        [(_, a), (_, b), ..] => b.nominal_ns.saturating_sub(a.nominal_ns),
        _ => 0,
    };
    let timeout = (safe_after > 0).then(|| u64::from(safe_after) * period_ns);
    expected_safe_mode_with(log, safe_after, recover_after, timeout)
}

/// The watchdog's rules on the logged ticks. Late (2) and missing (3) count, on time (1) resets, the
/// plant's own lateness (4) is neutral; a `recover_after` of 0 never ends safe mode. A tick that woke more
/// than `torque_timeout_ns` after the last tick that took an answer (a sense-to-actuate figure logged)
/// enters safe mode whatever its outcome: in realtime (nominal times logged) by its wake time, in lockstep
/// by its tick (k·T, `lockstep_period_ns`; the plant has no clock there).
pub fn expected_safe_mode_with(
    log: &Log,
    safe_after: u32,
    recover_after: u32,
    torque_timeout_ns: Option<u64>,
) -> Vec<(u64, Option<u64>)> {
    expected_safe_mode_on(log, safe_after, recover_after, torque_timeout_ns, None)
}

/// The watchdog's rules on a lockstep log of period `period_ns`, whose torque timeout counts ticks.
pub fn expected_lockstep_safe_mode(
    log: &Log,
    safe_after: u32,
    recover_after: u32,
    period_ns: u64,
) -> Vec<(u64, Option<u64>)> {
    let timeout = (safe_after > 0).then(|| u64::from(safe_after) * period_ns);
    expected_safe_mode_on(log, safe_after, recover_after, timeout, Some(period_ns))
}

fn expected_safe_mode_on(
    log: &Log,
    safe_after: u32,
    recover_after: u32,
    torque_timeout_ns: Option<u64>,
    lockstep_period_ns: Option<u64>,
) -> Vec<(u64, Option<u64>)> {
    let (mut misses, mut on_time, mut safe) = (0, 0, false);
    let mut last_answer_wake = 0;
    let mut episodes: Vec<(u64, Option<u64>)> = Vec::new();
    let wake = |t: &TickTiming| lockstep_period_ns.map_or(t.wake_ns, |p| t.seq * p);
    for (_, t) in &log.ticks {
        if t.seq == 0 {
            last_answer_wake = wake(t);
            continue;
        }
        match t.outcome {
            2 | 3 => (misses, on_time) = (misses + 1, 0),
            1 => (misses, on_time) = (0, on_time + 1),
            _ => {}
        }
        if t.sense_to_actuate_ns >= 0 {
            last_answer_wake = wake(t);
        }
        let clocked = t.nominal_ns != 0 || lockstep_period_ns.is_some();
        let silent = clocked
            && torque_timeout_ns.is_some_and(|timeout| wake(t) - last_answer_wake > timeout);
        if safe && recover_after > 0 && on_time >= recover_after {
            safe = false;
            misses = 0;
            episodes.last_mut().expect("an episode").1 = Some(t.seq);
        } else if !safe && (silent || (safe_after > 0 && misses >= safe_after)) {
            safe = true;
            on_time = 0;
            episodes.push((t.seq, None));
        }
    }
    episodes
}

/// Safe-mode stretches as the log's tick flags show them.
pub fn logged_safe_mode(log: &Log) -> Vec<(u64, Option<u64>)> {
    let mut episodes: Vec<(u64, Option<u64>)> = Vec::new();
    let mut safe = false;
    for (_, t) in &log.ticks {
        let now = t.flags & FLAG_SAFE_MODE != 0;
        if now && !safe {
            episodes.push((t.seq, None));
        } else if !now && safe {
            episodes.last_mut().expect("an episode").1 = Some(t.seq);
        }
        safe = now;
    }
    episodes
}
