//! scripts/run.sh keeps the safety design: when one of the three processes dies (a real SIGKILL), the
//! others do what docs/protocol.md says, and run.sh's exit status names the failure.

use crate::common;

use armrt::report::{EndedBy, Report};

use common::Lines;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// run.sh started with its stderr read line by line, so that a test can wait for an event.
struct Launch {
    child: Child,
    lines: Lines,
    out: std::path::PathBuf,
    run: String,
}

impl Launch {
    /// A 4 s realtime run at 1 kHz of scenario (ii) under run.sh (`extra` options after the defaults).
    fn start(tag: &str, extra: &[&str]) -> Self {
        let run = common::unique_run(tag);
        let out = common::out_dir(&run);
        let mut args = vec![
            "--scenario",
            "ii",
            "--duration",
            "4",
            "--no-plot",
            "--run",
            &run,
            "--out",
            out.to_str().expect("utf-8 path"),
        ];
        args.extend_from_slice(extra);
        let mut child = common::run_script(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start run.sh");
        let lines = Lines::of(child.stderr.take().expect("stderr"));
        Self {
            child,
            lines,
            out,
            run,
        }
    }

    /// The pid run.sh gave for `role` ("supervisor", "controller", "plant").
    fn pid(&mut self, role: &str) -> i32 {
        let line = match self
            .lines
            .seen
            .iter()
            .find(|l| l.contains("supervisor pid"))
        {
            Some(line) => line.clone(),
            None => self
                .lines
                .wait_for("pid line", |l| l.contains("supervisor pid")),
        };
        let key = format!("{role} pid ");
        let at = line.find(&key).expect("role in the pid line") + key.len();
        line[at..]
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .and_then(|n| n.parse().ok())
            .expect("pid")
    }

    /// Waits for run.sh to end (60 s at most): its exit status and the time it took.
    fn wait(&mut self) -> (Option<i32>, Duration) {
        let began = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().expect("wait") {
                return (status.code(), began.elapsed());
            }
            assert!(
                began.elapsed() < Duration::from_secs(60),
                "run.sh did not end"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for run.sh to end; its exit status, stdout, the whole stderr and the report.
    fn finish(mut self) -> (Option<i32>, String, String, Report) {
        let (code, _) = self.wait();
        let mut stdout = String::new();
        use std::io::Read as _;
        if let Some(mut out) = self.child.stdout.take() {
            let _ = out.read_to_string(&mut stdout);
        }
        let stderr = self.lines.all();
        let report = common::read_report(&self.out, &self.run);
        (code, stdout, stderr, report)
    }
}

fn kill9(pid: i32) {
    // SAFETY: kill(2) on a process this test started (through run.sh).
    assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0, "kill {pid}");
}

fn is_gone(pid: i32) -> bool {
    // A zombie (exited, not yet reaped by run.sh) is gone too.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat.split_whitespace().nth(2) == Some("Z"),
    }
}

fn dead_peer(report: &Report) -> (String, u64) {
    let deaths = &report.head.dead_peers;
    assert_eq!(deaths.len(), 1, "{deaths:?}");
    let tick = deaths[0].last_tick_seen.expect("tick seen");
    (deaths[0].peer.to_string(), tick)
}

#[test]
fn under_run_sh_a_killed_controller_leaves_the_plant_braking_and_the_supervisor_reporting_it() {
    // --safe-after 200, not 20: a loaded machine that keeps the controller alone off the CPU for 20 ms before
    // the kill must not be what put the plant in safe mode.
    let mut launch = Launch::start("rs-kill-ctrl", &["--plant-args", "--safe-after 200"]);
    let controller = launch.pid("controller");
    let plant = launch.pid("plant");
    let before_kill = launch.lines.wait_for_progress();
    kill9(controller);
    let (code, stdout, stderr, report) = launch.finish();
    assert_eq!(code, Some(3), "a dead peer is exit status 3:\n{stderr}");
    let (peer, tick) = dead_peer(&report);
    assert_eq!(peer, "controller");
    assert!(
        (before_kill..4000).contains(&tick),
        "killed mid-run, after tick {before_kill}: the supervisor saw it dead after tick {tick}"
    );
    // Safe mode came from the kill: after it, and within --safe-after (200) ticks plus the supervisor's
    // detection lag (it checks liveness every 100 ms) of the death it saw.
    let safe_from = report.safe_mode_from_tick.expect("safe mode");
    assert!(
        safe_from > before_kill && safe_from <= tick + 500,
        "safe mode at {safe_from}; kill after tick {before_kill}, seen dead after tick {tick}"
    );
    assert_eq!(report.ticks_recorded, 4000, "the run went on to its end");
    assert!(
        stdout.contains("DEAD PEER: the controller died"),
        "{stdout}"
    );
    assert!(stdout.contains("SAFE MODE from tick"), "{stdout}");
    assert!(
        stderr.contains("armrt run: the controller ended: killed by SIGKILL"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("armrt run: the plant"),
        "the plant ended by itself, with status 0:\n{stderr}"
    );
    assert!(is_gone(plant));
}

#[test]
fn under_run_sh_a_killed_plant_ends_the_run_through_the_supervisor() {
    let mut launch = Launch::start("rs-kill-plant", &[]);
    let plant = launch.pid("plant");
    let controller = launch.pid("controller");
    let before_kill = launch.lines.wait_for_progress();
    kill9(plant);
    let (code, stdout, stderr, report) = launch.finish();
    assert_eq!(code, Some(3), "{stderr}");
    let (peer, tick) = dead_peer(&report);
    assert_eq!(peer, "plant");
    assert!(
        (before_kill..4000).contains(&tick),
        "killed after tick {before_kill}, seen dead after {tick}"
    );
    assert_eq!(report.head.ended_by, EndedBy::PeerDied);
    let recorded = report.ticks_recorded;
    assert!(recorded < 4000, "{recorded} ticks");
    assert!(stdout.contains("DEAD PEER: the plant died"), "{stdout}");
    assert!(
        !stderr.contains("still running"),
        "the controller was released by the supervisor's Stop:\n{stderr}"
    );
    assert!(is_gone(controller));
}

#[test]
fn under_run_sh_a_killed_supervisor_stops_the_plant_and_the_controller_at_once() {
    let mut launch = Launch::start("rs-kill-sup", &["--duration", "30"]);
    let supervisor = launch.pid("supervisor");
    let (plant, controller) = (launch.pid("plant"), launch.pid("controller"));
    launch.lines.wait_for_progress();
    kill9(supervisor);
    let (code, stopped_after) = launch.wait();
    let stderr = launch.lines.all();
    assert_eq!(code, Some(3), "a dead supervisor is a dead peer: {stderr}");
    assert!(
        stderr.contains("without the supervisor: stopping the plant and the controller"),
        "{stderr}"
    );
    assert!(
        stderr.contains("the supervisor did not close the log: `armrt recover "),
        "the launcher says how to recover the log: {stderr}"
    );
    assert!(
        stopped_after < Duration::from_secs(5),
        "run.sh took {stopped_after:?} to stop the 30 s run"
    );
    assert!(is_gone(plant) && is_gone(controller));
}

#[test]
fn a_bad_option_value_is_refused_once_before_any_process_starts() {
    let run = common::unique_run("refused-once");
    let out = common::out_dir(&run);
    // Two bad values, each of which every process that takes it would refuse on its own.
    let output = common::run_script(&[
        "--run",
        &run,
        "--out",
        out.to_str().expect("utf-8 path"),
        "--scenario",
        "iii",
        "--rate",
        "0",
    ])
    .output()
    .expect("run.sh");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one refusal, nothing interleaved: {stderr}");
    assert!(
        lines[0].starts_with("armrt run: armrt-")
            && lines[0].contains("unknown scenario \"iii\"")
            && lines[0].ends_with("nothing was started (armrt run --help lists the options)"),
        "{stderr}"
    );
    assert!(
        !out.join(format!("{run}.mcap")).exists() && !out.join(format!("{run}.launch")).exists(),
        "nothing was started, nothing written"
    );
}

#[test]
fn a_plant_that_dies_before_it_connects_ends_the_run_at_once_with_its_cause() {
    let run = common::unique_run("plant-dies-early");
    let out = common::out_dir(&run);
    // A plant command whose interpreter is missing, as with the Python kit's plant outside its venv.
    let output = common::run_script(&[
        "--run",
        &run,
        "--out",
        out.to_str().expect("utf-8 path"),
        "--no-plot",
        "--plant",
        "/nonexistent/python3 examples/python/arm_plant.py",
    ])
    .output()
    .expect("run.sh");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(2),
        "a plant that cannot start: {stderr}"
    );
    assert!(
        stderr.contains("/nonexistent/python3"),
        "the shell's cause: {stderr}"
    );
    assert!(
        stderr.contains(&format!(
            "the plant failed before run {run} started: stopping the run"
        )),
        "{stderr}"
    );
    // The supervisor's peer timeout (10 s) never came, and the supervisor, stopped, blames nobody.
    assert!(
        !stderr.contains("appeared") && !stderr.contains("is armrt-supervisor running"),
        "no timeout waited out: {stderr}"
    );
    assert!(!stderr.contains("armrt-supervisor: error"), "{stderr}");
}

/// The tests that change CPU 1's idle setting (the plant restores what it found, so two at once could
/// restore each other's value).
static CPU_IDLE_SETTING: std::sync::Mutex<()> = std::sync::Mutex::new(());

const RESUME_LATENCY: &str = "/sys/devices/system/cpu/cpu1/power/pm_qos_resume_latency_us";

#[test]
fn the_plants_cpu_resume_latency_holds_while_it_runs_and_is_restored_when_it_exits() {
    let _only = CPU_IDLE_SETTING.lock().unwrap_or_else(|e| e.into_inner());
    let plant = |timeout: &str| {
        std::process::Command::new(common::bin("armrt-plant"))
            .args(["--run", &common::unique_run("resume"), "--cpu", "1"])
            .args(["--cpu-resume-latency", "0", "--peer-timeout", timeout])
            .stderr(Stdio::piped())
            .spawn()
            .expect("armrt-plant")
    };
    if std::thread::available_parallelism().map_or(1, |n| n.get()) < 2 {
        return; // no CPU 1 to pin to (the refusal of a missing CPU has its own test)
    }
    let Ok(before) = std::fs::read_to_string(RESUME_LATENCY) else {
        // No cpuidle PM QoS here: the option is refused at start-up, never silently ignored.
        let out = plant("1").wait_with_output().expect("wait");
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains(RESUME_LATENCY));
        return;
    };
    // The plant waits for a supervisor that never comes (2 s), holding the setting meanwhile.
    let mut child = plant("2");
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut held = String::new();
    while Instant::now() < deadline {
        held = std::fs::read_to_string(RESUME_LATENCY).unwrap_or_default();
        if held.trim() == "n/a" {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait().expect("wait");
    assert_eq!(out.code(), Some(3), "no supervisor: a peer failure");
    assert_eq!(
        held.trim(),
        "n/a",
        "held while it ran (no idle state beyond polling)"
    );
    let after = std::fs::read_to_string(RESUME_LATENCY).expect("read");
    assert_eq!(after.trim(), before.trim(), "restored at exit");
}

#[test]
fn run_sh_says_on_its_first_line_which_configuration_it_runs_and_uses_the_real_time_one_when_permitted(
) {
    let _only = CPU_IDLE_SETTING.lock().unwrap_or_else(|e| e.into_inner());
    let run = common::unique_run("rs-default");
    let out_dir = common::out_dir(&run);
    let out = common::run_script_as_given(&[
        "--run",
        &run,
        "--duration",
        "0.5",
        "--out",
        out_dir.to_str().expect("utf-8"),
        "--no-plot",
    ])
    .output()
    .expect("run.sh");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let first = stderr.lines().next().unwrap_or_default();
    let memory = common::read_report(&out_dir, &run).memory;
    let plant_locked_kb = memory.plant.expect("the plant's memory").vm_lck_kb;
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0
        && std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2
    {
        assert!(
            first.starts_with("armrt run: real-time configuration: plant and controller on CPU"),
            "{stderr}"
        );
        // mlock was applied: the plant's memory is locked.
        assert!(plant_locked_kb > 0, "{memory:?}");
    } else {
        assert!(first.starts_with("armrt run: unprivileged run"), "{stderr}");
        assert_eq!(plant_locked_kb, 0, "{memory:?}");
    }
}

#[test]
fn run_sh_refuses_rt_for_a_user_who_may_not_use_sched_fifo() {
    // A copy of run.sh and armrt that nobody can read (the checkout may be in a private folder); armrt run
    // stops at the check, before it looks for the pipeline's programs.
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("armrt-nobody-{}", std::process::id()));
    let script = dir.join("scripts/run.sh");
    let armrt = dir.join("target/release/armrt");
    for file in [&script, &armrt] {
        std::fs::create_dir_all(file.parent().expect("folder")).expect("create");
    }
    std::fs::copy(common::repo_root().join("scripts/run.sh"), &script).expect("copy run.sh");
    std::fs::copy(common::bin("armrt"), &armrt).expect("copy armrt");
    for path in [
        &dir,
        &dir.join("scripts"),
        &script,
        &dir.join("target"),
        &dir.join("target/release"),
        &armrt,
    ] {
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    }
    let out = common::as_nobody("bash")
        .arg(&script)
        .args(["--no-build", "--rt"])
        .env_remove("CARGO_TARGET_DIR")
        .current_dir(&dir)
        .output()
        .expect("setpriv (util-linux)");
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--rt is not permitted here (SCHED_FIFO not permitted)"),
        "{stderr}"
    );
}

/// Assertions that need the real-time CPU to themselves: they run alone (scripts/test.sh).
mod timing_sensitive {
    use super::*;

    /// The torque outcome "missing" in a logged tick report.
    const MISSING: u8 = 3;
    /// The torque outcome "plant woke late".
    const PLANT_LATE: u8 = 4;

    #[test]
    fn under_the_real_time_configuration_a_controller_overrun_is_the_controllers_miss_and_the_plant_applies_the_fallback_on_time(
    ) {
        // 3 ms of computation for state 1000 and 1.5 ms for state 2000 at 1 kHz: the controller, busy on the
        // plant's CPU, must not keep the plant (the clock master) from waking.
        let launch = Launch::start(
            "rt-overrun",
            &[
                "--rt",
                "--fallback",
                "hold",
                "--controller-args",
                "--inject-delay 1000:3000 --inject-delay 2000:1500",
            ],
        );
        let out = launch.out.clone();
        let run = launch.run.clone();
        let (code, _, stderr, report) = launch.finish();
        assert_eq!(code, Some(0), "{stderr}");
        assert!(
            stderr.contains("SCHED_FIFO 81 (plant) / 80 (controller)"),
            "{stderr}"
        );
        // Both delays missed, and the report names the states they held up.
        assert!(report.missed_ticks.contains(&1000), "{stderr}");
        assert!(report.missed_ticks.contains(&2000), "{stderr}");
        let causes = &report.misses_by_cause;
        assert!(causes.torque_late + causes.torque_missing >= 2, "{stderr}");

        // Every tick whose torque answers a state the delayed computations held up (states 1000–1003 and
        // 2000–2001, answered at ticks 1001–1004 and 2001–2002) is the controller's miss or on time, never
        // "plant woke late": the busy controller did not keep the clock master from waking. Elsewhere a
        // stall of the host's vCPU may make a late wake of its own, which is no concern of this test.
        let log = common::read_log(&out.join(format!("{run}.mcap")));
        let tick = |seq: u64| {
            log.ticks
                .iter()
                .map(|(_, t)| t)
                .find(|t| t.seq == seq)
                .unwrap_or_else(|| panic!("tick report {seq}"))
        };
        for seq in (1001..=1004).chain(2001..=2002) {
            let t = tick(seq);
            assert_ne!(t.outcome, PLANT_LATE, "tick {seq}: {t:?}\n{stderr}");
        }

        // Tick 1001 (the step from state 1000) is where the fallback was due: the plant woke on time,
        // found no torque and held the last one.
        for due in [1001, 2001] {
            let (before, at) = (tick(due - 1), tick(due));
            assert_eq!(at.outcome, MISSING, "tick {due}: {at:?}");
            assert!(
                at.wake_latency_ns < 500_000,
                "the plant woke {} µs late for tick {due}",
                at.wake_latency_ns / 1000
            );
            assert_eq!(
                at.tau_applied, before.tau_applied,
                "tick {due} held the torque"
            );
        }
    }
}
