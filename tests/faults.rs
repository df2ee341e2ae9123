//! Faults with real processes and real signals.

use crate::common;

use armrt::report::Peer;

use common::{expected_safe_mode, logged_safe_mode, read_log, set_arg, Role, RunSpec};
use std::collections::BTreeMap;
use std::time::Duration;

fn kill9(child: &std::process::Child) {
    // SAFETY: kill(2) on our own child process.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
}

#[test]
fn sigkill_of_the_controller_puts_the_plant_in_safe_mode_and_brings_the_arm_to_rest() {
    // Not the default 20: on a loaded 2-core machine the controller alone can be kept off the CPU for 20 ms
    // (the plant's own lateness no longer counts), which would put the plant in safe mode before the kill.
    let safe_after = 200;
    let mut spec = RunSpec::new("kill-ctrl", "ii", "realtime", 4.0);
    set_arg(&mut spec.plant, "--safe-after", &safe_after.to_string());
    set_arg(&mut spec.plant, "--safe-damping", "20");
    // About 1 s into the 4 s run: time enough after it for the arm to come to rest.
    let (supervisor_out, supervisor_err) = spec.run_and_kill_the_controller_at_the_first_progress();
    assert!(
        supervisor_err.contains("the controller of run"),
        "{supervisor_err}"
    );

    let report = spec.report();
    let missed: std::collections::BTreeSet<u64> = report.missed_ticks.iter().copied().collect();
    let safe_from = report.safe_mode_from_tick.expect("safe mode");
    // The streak of consecutive misses that the kill started (a VM stall may add isolated misses earlier).
    let mut first_miss = safe_from - 1;
    while first_miss > 0 && missed.contains(&(first_miss - 1)) {
        first_miss -= 1;
    }
    // Safe mode began where the watchdog's rule says, on the outcomes the plant logged (the plant's own
    // lateness, e.g. a VM stall after the kill, neither counts nor resets), and lasted: nobody answers.
    let log = read_log(&spec.mcap());
    assert_eq!(
        expected_safe_mode(&log, safe_after as u32, 0),
        vec![(safe_from, None)],
        "safe mode at tick {safe_from}"
    );
    assert_eq!(logged_safe_mode(&log), vec![(safe_from, None)]);
    assert!(String::from_utf8_lossy(&supervisor_out.stdout).contains("SAFE MODE from tick"));
    // docs/protocol.md: the supervisor reads the node list every 100 ms and takes a peer for dead after
    // two reads in a row without it, so it sees the controller's node dead within 200 ms of the kill,
    // 200 ticks at 1 kHz (the first miss is the first tick after the kill). Margin: one more read period,
    // for a supervisor kept off the CPU on a loaded machine. Its logger may lag the plant by a few ticks,
    // so detection can come before it drained the first miss.
    const LIVENESS_READ_EVERY_MS: u64 = 100;
    const LIVENESS_READS: u64 = 2;
    let ticks_per_ms = 1; // RunSpec runs at 1 kHz
    let detection = LIVENESS_READS * LIVENESS_READ_EVERY_MS * ticks_per_ms;
    let margin = LIVENESS_READ_EVERY_MS * ticks_per_ms;
    let death = &report.head.dead_peers[0];
    assert_eq!(death.peer, Peer::Controller);
    let seen = death.last_tick_seen.expect("tick at detection");
    assert!(
        seen + margin >= first_miss && seen <= first_miss + detection + margin,
        "detected at tick {seen}, first miss {first_miss}: not within {detection} ticks (+ {margin})"
    );

    assert_eq!(
        log.states.len(),
        4000,
        "every tick is logged, before and after the kill"
    );
    let last = &log.states.last().expect("states").1;
    let speed = last.velocity[0].abs().max(last.velocity[1].abs());
    assert!(speed < 1e-3, "the arm is at rest at the end: |θ̇| = {speed}");
}

#[test]
fn a_plant_late_on_every_tick_brakes_within_its_torque_timeout_when_the_controller_dies() {
    // Every state leaves 6 ms into its 10 ms period: more than half the budget, so each miss is the
    // plant's own (outcome 4) and the consecutive-miss rule never counts one. Only the torque timeout
    // (20 ticks' time, the default for --safe-after 20) can see that nobody answers any more.
    let mut spec = RunSpec::new("late-plant-kill", "ii", "realtime", 3.0);
    set_arg(&mut spec.plant, "--rate", "100");
    spec.plant.extend(["--late-by-us".into(), "6000".into()]);
    spec.run_and_kill_the_controller_at_the_first_progress();

    let report = spec.report();
    assert_eq!(
        report.head.dead_peers[0].peer,
        Peer::Controller,
        "{report:?}"
    );
    let log = read_log(&spec.mcap());
    let logged = logged_safe_mode(&log);
    assert_eq!(logged, expected_safe_mode(&log, 20, 100), "{report:?}");
    let (safe_from, until) = *logged.first().expect("safe mode after the kill");
    assert_eq!(until, None, "nobody answers again");
    assert!(
        common::expected_safe_mode_with(&log, 20, 100, None).is_empty(),
        "the consecutive-miss rule alone never brakes this plant"
    );
    // Within the timeout: the tick that entered safe mode woke just past 200 ms after the last answer.
    let answered = |t: &armrt::cdr::TickTiming| t.sense_to_actuate_ns >= 0;
    let wake_of = |seq: u64| log.ticks[seq as usize].1.wake_ns;
    let last_answer = log.ticks[..safe_from as usize]
        .iter()
        .rev()
        .find(|(_, t)| answered(t))
        .expect("answers before the kill")
        .1
        .seq;
    let silence = wake_of(safe_from) - wake_of(last_answer);
    assert!(silence > 200_000_000, "{silence} ns");
    assert!(
        wake_of(safe_from - 1) - wake_of(last_answer) <= 200_000_000,
        "safe mode began at the first tick past the timeout"
    );
}

/// A lockstep run of 0.3 s under `run` must succeed and equal the reference bit for bit.
fn clean_run_under(run: &str) {
    let mut spec = RunSpec::new("again", "i", "lockstep", 0.3);
    let old = spec.run.clone();
    for args in [&mut spec.plant, &mut spec.controller, &mut spec.supervisor] {
        for a in args.iter_mut() {
            if *a == old {
                *a = run.to_owned();
            }
        }
    }
    spec.run = run.to_owned();
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    let scenario = armrt::Scenario::preset("i").expect("preset");
    let reference = armrt::study::sim::run(&armrt::SimConfig::seed(&scenario, 1e-3, 300));
    assert_eq!(log.states.len(), 300);
    for (k, r) in reference.iter().enumerate() {
        assert_eq!(
            log.states[k].1.position[0].to_bits(),
            r.theta[0].to_bits(),
            "tick {k}"
        );
    }
}

/// A lockstep run of 600 s (600 000 ticks, several seconds of wall time) that SIGKILLs `victim` once the
/// supervisor reports progress, then checks that the kill landed mid-run and that each survivor ended with
/// its documented status: with `--on-peer-death end` the supervisor ends the run (3) and its Stop releases
/// the other peer (0); without the supervisor, the peers are stopped with SIGTERM, as run.sh does (0).
fn kill_mid_run(tag: &str, victim: Role) -> String {
    const TICKS: u64 = 600_000;
    let mut spec = RunSpec::new(tag, "i", "lockstep", TICKS as f64 / 1000.0);
    // Time enough for the supervisor to see the death (within 200 ms) and send Stop before a survivor gives
    // up on its peer by itself, even on a loaded machine.
    set_arg(&mut spec.plant, "--peer-timeout", "5");
    set_arg(&mut spec.controller, "--peer-timeout", "5");
    set_arg(&mut spec.supervisor, "--peer-timeout", "5");
    set_arg(&mut spec.supervisor, "--on-peer-death", "end");
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let mut children = vec![
        (Role::Supervisor, supervisor),
        (Role::Controller, spec.spawn(Role::Controller)),
        (Role::Plant, spec.spawn(Role::Plant)),
    ];
    lines.wait_for_progress();
    for (role, child) in children.iter_mut() {
        if *role == victim {
            kill9(child);
        }
    }
    if victim == Role::Supervisor {
        let plant = &mut children[2].1;
        assert!(
            plant.try_wait().expect("try_wait").is_none(),
            "the plant was still running when the supervisor was killed"
        );
        for (role, child) in &children {
            if *role != victim {
                // SAFETY: kill(2) on our own child.
                unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            }
        }
    }
    for (role, child) in children.drain(..) {
        let out = common::wait_with_timeout(child, Duration::from_secs(20));
        let expected = match (role, victim) {
            (r, v) if r == v => continue,
            (Role::Supervisor, _) => 3,
            _ => 0,
        };
        let stderr = if role == Role::Supervisor {
            lines.all()
        } else {
            String::from_utf8_lossy(&out.stderr).into_owned()
        };
        assert_eq!(
            out.status.code(),
            Some(expected),
            "{role:?} after the {victim:?} was killed: {stderr}"
        );
    }
    if victim != Role::Supervisor {
        let report = spec.report();
        let death = &report.head.dead_peers[0];
        let seen = death.last_tick_seen.expect("tick at detection");
        assert!(
            seen > 0 && seen < TICKS - 1,
            "the {victim:?} was killed mid-run: after tick {seen} of {TICKS}"
        );
    }
    spec.run
}

#[test]
fn after_sigkill_of_the_controller_a_new_run_under_the_same_name_works_ten_times() {
    let mut run = None;
    for i in 0..10 {
        let name = kill_mid_run(&format!("kill10-{i}"), Role::Controller);
        clean_run_under(&name);
        run.get_or_insert(name);
    }
}

#[test]
fn after_sigkill_of_the_plant_a_new_run_under_the_same_name_works() {
    let run = kill_mid_run("kill-plant", Role::Plant);
    clean_run_under(&run);
}

#[test]
fn after_sigkill_of_the_supervisor_a_new_run_under_the_same_name_works() {
    let run = kill_mid_run("kill-sup", Role::Supervisor);
    clean_run_under(&run);
}

/// A tmpfs of `size` mounted on `dir` for the life of the guard (the test runs as root, as CI does).
struct TmpfsMount(std::path::PathBuf);

impl TmpfsMount {
    fn new(dir: &std::path::Path, size: &str) -> Self {
        std::fs::create_dir_all(dir).expect("mount point");
        let status = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .status()
            .expect("run mount");
        assert!(
            status.success(),
            "mounting a {size} tmpfs on {} needs root",
            dir.display()
        );
        Self(dir.to_owned())
    }
}

impl Drop for TmpfsMount {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_disk_that_fills_mid_run_stops_recording_at_once_while_the_control_loop_runs_on() {
    let mut spec = RunSpec::new("full-disk", "i", "realtime", 2.0);
    // A full disk shows at the next write, when a chunk is closed: every 0.1 s here (default 5 s).
    set_arg(&mut spec.supervisor, "--chunk-max-age", "0.1");
    let small = spec.out.join("small");
    let _mount = TmpfsMount::new(&small, "128k");
    set_arg(
        &mut spec.supervisor,
        "--out",
        small.to_str().expect("utf-8"),
    );
    let outcome = spec.run_in_order([Role::Supervisor, Role::Controller, Role::Plant]);
    let supervisor = outcome.of(Role::Supervisor);
    let stderr = String::from_utf8_lossy(&supervisor.stderr);
    let stdout = String::from_utf8_lossy(&supervisor.stdout);
    assert_eq!(
        supervisor.status.code(),
        Some(4),
        "an I/O failure is exit status 4: {stderr}"
    );
    assert!(
        stderr.contains("No space left on device") && stderr.contains("the run goes on"),
        "{stderr}"
    );
    assert!(
        stdout.contains("2000 of 2000 ticks recorded"),
        "the run completed: {stdout}"
    );
    for role in [Role::Plant, Role::Controller] {
        let out = outcome.of(role);
        assert!(
            out.status.success(),
            "{role:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn an_unwritable_log_is_refused_before_the_run_and_the_peers_are_released() {
    let spec = RunSpec::new("dev-full", "i", "realtime", 2.0);
    // The log file is /dev/full: its first write fails with ENOSPC.
    std::os::unix::fs::symlink("/dev/full", spec.mcap()).expect("symlink to /dev/full");
    let began = std::time::Instant::now();
    let outcome = spec.run_in_order([Role::Supervisor, Role::Controller, Role::Plant]);
    let supervisor = outcome.of(Role::Supervisor);
    let stderr = String::from_utf8_lossy(&supervisor.stderr);
    assert_eq!(supervisor.status.code(), Some(4), "{stderr}");
    assert!(stderr.contains("the run was not started"), "{stderr}");
    for role in [Role::Plant, Role::Controller] {
        assert!(
            outcome.of(role).status.success(),
            "{role:?} is released by Stop"
        );
    }
    assert!(
        began.elapsed() < Duration::from_secs(8),
        "the peers did not wait for their timeout"
    );
}

#[test]
fn a_runs_shared_memory_is_accessible_only_to_its_user() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let mut spec = RunSpec::new("perm", "i", "realtime", 1.5);
    set_arg(&mut spec.plant, "--rate", "100");
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let children = [
        supervisor,
        spec.spawn(Role::Controller),
        spec.spawn(Role::Plant),
    ];
    lines.wait_for_progress();
    let uid = unsafe { libc::geteuid() };
    let mut segments = 0;
    for entry in std::fs::read_dir("/dev/shm").expect("/dev/shm").flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if !(name.starts_with("iox2_") && name.ends_with(".data")) {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        segments += 1;
        // No group or other bits (a segment another test is creating right now is briefly 0o200).
        let mode = meta.permissions().mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "{name}: mode {mode:o}");
        assert_eq!(meta.uid(), uid, "{name}");
    }
    assert!(segments > 0, "the run's data segments are in /dev/shm");
    for child in children {
        let out = common::wait_with_timeout(child, Duration::from_secs(30));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// A realtime run of 10 s whose supervisor is SIGKILLed once it reports progress, its peers then stopped
/// with SIGTERM; returns the run and the monotonic time of the kill.
fn supervisor_killed_mid_run(tag: &str) -> (RunSpec, u64) {
    let mut spec = RunSpec::new(tag, "i", "realtime", 10.0);
    // Chunks closed every 100 ms (the default is 5 s or 4 MiB): what a killed supervisor may lose.
    spec.supervisor
        .extend(["--chunk-max-age", "0.1"].map(String::from));
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    lines.wait_for_progress();
    let kill_ns = armrt::node::clock::monotonic_ns();
    kill9(&supervisor);
    let _ = common::wait_with_timeout(supervisor, Duration::from_secs(5));
    for child in [&controller, &plant] {
        // SAFETY: kill(2) on our own children.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    }
    let _ = common::wait_with_timeout(controller, Duration::from_secs(10));
    let _ = common::wait_with_timeout(plant, Duration::from_secs(10));
    (spec, kill_ns)
}

/// `armrt recover` of the run's log into recovered.mcap beside it, which must succeed.
fn recover(spec: &RunSpec) -> std::path::PathBuf {
    let recovered = spec.out.join("recovered.mcap");
    let out = crate::common::program("armrt recover")
        .arg(spec.mcap())
        .arg("--out")
        .arg(&recovered)
        .output()
        .expect("run armrt recover");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    recovered
}

/// The metadata records of an MCAP file, (name, entries) in file order, read record by record up to the
/// end or the cut.
fn metadata_records(path: &std::path::Path) -> Vec<(String, BTreeMap<String, String>)> {
    let bytes = std::fs::read(path).expect("read the log");
    mcap::read::LinearReader::new(&bytes)
        .expect("MCAP")
        .map_while(Result::ok)
        .filter_map(|record| match record {
            mcap::records::Record::Metadata(m) => Some((m.name, m.metadata)),
            _ => None,
        })
        .collect()
}

#[test]
fn after_sigkill_of_the_supervisor_the_recovered_log_misses_at_most_the_open_chunk() {
    let (spec, kill_ns) = supervisor_killed_mid_run("kill-sup-log");
    let recovered = recover(&spec);
    let log = read_log(&recovered);
    assert!(log.has_summary, "the recovered file is complete");
    let n = log.states.len();
    assert!(n > 500, "{n} states recovered");
    // No gaps: the recovered states are exactly ticks 0 … n−1.
    for (k, (log_time, _)) in log.states.iter().enumerate() {
        assert_eq!(*log_time, k as u64 * 1_000_000, "state {k}");
    }
    // Loss by sequence numbers: states published before the kill that are not in the file.
    let last = &log.states[n - 1].1;
    let last_stamp_ns = last.sec as u64 * 1_000_000_000 + u64::from(last.nanosec);
    let lost_ms = kill_ns.saturating_sub(last_stamp_ns) as f64 / 1e6;
    eprintln!(
        "recovered {n} states; the last one was published {lost_ms:.1} ms before the SIGKILL"
    );
    assert!(
        lost_ms <= 100.0 + 20.0,
        "the last recovered state was published {lost_ms:.1} ms before the kill (--chunk-max-age 0.1)"
    );
}

#[test]
fn a_log_recovered_after_sigkill_of_the_supervisor_keeps_the_run_metadata_for_armrt_diff_and_armrt_plot(
) {
    let (spec, _) = supervisor_killed_mid_run("kill-sup-meta");
    let recovered = recover(&spec);
    let written = metadata_records(&spec.mcap());
    let (_, run) = written
        .iter()
        .find(|(name, _)| name == "armrt.run")
        .expect("the supervisor wrote the run's metadata before the kill");
    assert_eq!(run["period_ns"], "1000000", "{run:?}");
    assert!(
        run.contains_key("deadline_ns") && run.contains_key("arm"),
        "{run:?}"
    );
    assert_eq!(metadata_records(&recovered), written, "the same metadata");

    let diff = crate::common::program("armrt diff")
        .arg(&recovered)
        .arg(&recovered)
        .output()
        .expect("run armrt diff");
    assert_eq!(
        diff.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&diff.stdout),
        String::from_utf8_lossy(&diff.stderr)
    );
    let figures = spec.out.join("figures");
    let plot = crate::common::program("armrt plot")
        .arg(&recovered)
        .arg("--out")
        .arg(&figures)
        .output()
        .expect("run armrt plot");
    assert!(
        plot.status.success(),
        "{}",
        String::from_utf8_lossy(&plot.stderr)
    );
    assert!(figures.join("sense_to_actuate.png").exists());
}

#[test]
fn a_shared_memory_that_cannot_hold_the_services_is_a_transport_failure_status_5() {
    // The plant alone in a mount namespace whose /dev/shm is a 1 MB tmpfs: its services do not fit (without
    // the check, iceoryx2's first write to a page with no room kills it with SIGBUS).
    let run = common::unique_run("no-shm");
    let plant = common::bin("armrt-plant");
    let script = format!(
        "mount -t tmpfs -o size=1m tmpfs /dev/shm && exec {} --run {run} --peer-timeout 1",
        plant.display()
    );
    let out = std::process::Command::new("unshare")
        .args(["--mount", "--propagation", "private", "sh", "-c", &script])
        .output()
        .expect("run unshare (the test runs as root, as CI does)");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(5), "{stderr}");
    assert!(
        stderr.contains("armrt-plant: error:") && stderr.contains("/dev/shm has"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_killed_controller_under_max_misses_is_exit_3_and_both_failures_are_printed() {
    let mut spec = RunSpec::new("kill-budget", "i", "realtime", 4.0);
    set_arg(&mut spec.supervisor, "--max-misses", "0");
    let (supervisor, mut lines) = spec.spawn_watched(Role::Supervisor);
    let controller = spec.spawn(Role::Controller);
    let plant = spec.spawn(Role::Plant);
    lines.wait_for_progress();
    kill9(&controller);
    let _ = common::wait_with_timeout(controller, Duration::from_secs(5));
    let plant_out = common::wait_with_timeout(plant, Duration::from_secs(30));
    let supervisor_out = common::wait_with_timeout(supervisor, Duration::from_secs(30));
    let stderr = lines.all();
    assert!(plant_out.status.success());
    assert_eq!(
        supervisor_out.status.code(),
        Some(3),
        "a dead peer explains the misses: 3 before 6\n{stderr}"
    );
    assert!(
        stderr.contains("the controller died during the run"),
        "{stderr}"
    );
    assert!(
        stderr.contains("exceed the budget --max-misses 0"),
        "the budget failure is printed too:\n{stderr}"
    );
}

#[test]
fn a_controller_stopped_for_300_ms_trips_safe_mode_after_exactly_safe_after_misses_and_recovers() {
    let (safe_after, recover_after) = (20, 100);
    let mut spec = RunSpec::new("stop-ctrl", "ii", "realtime", 2.5);
    set_arg(&mut spec.plant, "--safe-after", &safe_after.to_string());
    set_arg(
        &mut spec.plant,
        "--recover-after",
        &recover_after.to_string(),
    );
    let report = spec.run_with_a_stall(Role::Controller, Duration::from_millis(300));
    let log = read_log(&spec.mcap());
    let logged = logged_safe_mode(&log);
    assert_eq!(
        logged,
        expected_safe_mode(&log, safe_after, recover_after),
        "the plant followed the rule on the outcomes it logged"
    );
    // One stretch, from the stall, ended once the controller answered again.
    let stretches: Vec<(u64, Option<u64>)> = report
        .safe_mode
        .iter()
        .map(|e| (e.from_tick, e.until_tick))
        .collect();
    assert_eq!(stretches, logged, "{report:?}");
    let (from, until) = *logged.last().expect("safe mode was entered");
    let until = until.expect("safe mode ended before the run did");
    assert!(until >= from + u64::from(recover_after), "{from}..{until}");
    assert!(until < 2500, "back under the controller before the end");
    assert_eq!(report.safe_mode_from_tick, Some(logged[0].0));
    assert_eq!(log.ticks.len(), 2500);
}

#[test]
fn a_logger_progress_of_u64_max_does_not_stall_a_lockstep_plant() {
    // 3000 ticks: past the plant's 2048-tick lead, where it first waits for the logger, and within the
    // logger's 4096-sample queues, so the real logger loses nothing whatever pace the plant keeps.
    let spec = RunSpec::new("logged-max", "i", "lockstep", 3.0);
    let node = armrt::protocol::node("monitor", &spec.run).expect("node");
    let logged: iceoryx2::port::publisher::Publisher<_, armrt::protocol::LoggerProgress, ()> =
        armrt::protocol::publisher(&node, &spec.run, armrt::protocol::TOPIC_LOGGED)
            .expect("logged publisher");
    let supervisor = spec.spawn(Role::Supervisor);
    let controller = spec.spawn(Role::Controller);
    let mut plant = spec.spawn(Role::Plant);
    // A progress count no logger can have: the plant must neither wrap it nor wait for it.
    let began = std::time::Instant::now();
    while plant.try_wait().expect("plant status").is_none() && began.elapsed().as_secs() < 60 {
        let progress = armrt::protocol::LoggerProgress {
            ticks_logged: u64::MAX,
        };
        armrt::protocol::send(&logged, progress).expect("publish progress");
        std::thread::sleep(Duration::from_millis(1));
    }
    for child in [plant, controller, supervisor] {
        let out = common::wait_with_timeout(child, Duration::from_secs(30));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let report = spec.report();
    assert_eq!(report.ticks_recorded, 3000);
    assert_eq!(report.logger.samples_lost, 0);
}

/// The plant's catch-up after its stall must find the controller answering: with other tests on the two CPUs
/// the controller once went unanswered for longer than the torque timeout there (a fresh-clone run), and the
/// timeout rule rightly put the plant in safe mode. Run alone (scripts/test.sh).
mod timing_sensitive {
    use super::*;

    #[test]
    fn a_plant_stopped_for_200_ms_is_not_the_controllers_miss_and_does_not_trip_the_watchdog() {
        // Before the watchdog counted only the controller's misses, a plant stall of this length (200 ticks)
        // put the plant in safe mode for the rest of the run.
        let mut spec = RunSpec::new("stop-plant", "ii", "realtime", 2.5);
        set_arg(&mut spec.plant, "--safe-after", "50");
        let report = spec.run_with_a_stall(Role::Plant, Duration::from_millis(200));
        let log = read_log(&spec.mcap());
        assert_eq!(report.safe_mode, [], "{report:?}");
        assert!(logged_safe_mode(&log).is_empty());
        let plant_late = report.misses_by_cause.plant_woke_late;
        assert!(
            plant_late >= 150,
            "the stall's ticks are the plant's: {report:?}"
        );
        assert_eq!(log.ticks.len(), 2500, "every tick is logged");
    }
}
