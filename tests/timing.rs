//! Detection and the real-time path: injected faults are reported exactly, the loops allocate nothing of
//! their own, every wait strategy stays deterministic, refused real-time requests are errors.

use crate::common;

use armrt::report::Report;

use armrt::study::sim::run as reference_run;
use armrt::{Scenario, SimConfig};
use common::{read_log, refused, set_arg, Role, RunSpec};

/// "N heap allocations in the … loop (P pool blocks, M samples published)" → (N, P, M).
fn allocation_report(stderr: &str, process: &str) -> (u64, u64, u64) {
    let line = stderr
        .lines()
        .find(|l| l.starts_with(process) && l.contains("heap allocations"))
        .unwrap_or_else(|| panic!("{process} printed no allocation report:\n{stderr}"));
    let numbers: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    (numbers[0], numbers[1], numbers[2])
}

fn check_loops_make_no_heap_allocation(
    mode: &str,
    plant_extra: &[&str],
    controller_extra: &[&str],
) {
    // Lockstep: 10 000 ticks, so the plant's flow control (from tick 2048 on) runs inside the window too.
    let seconds = if mode == "lockstep" { 10.0 } else { 1.0 };
    let mut spec = RunSpec::new(&format!("alloc-{mode}"), "i", mode, seconds);
    spec.plant.extend(plant_extra.iter().map(|a| a.to_string()));
    spec.controller
        .extend(controller_extra.iter().map(|a| a.to_string()));
    spec.plant.push("--report-allocations".into());
    spec.controller.push("--report-allocations".into());
    let outcome = spec.run_all();
    outcome.assert_success();
    for (role, process) in [
        (Role::Plant, "armrt-plant"),
        (Role::Controller, "armrt-controller"),
    ] {
        let stderr = String::from_utf8_lossy(&outcome.of(role).stderr).into_owned();
        let (heap, pool, published) = allocation_report(&stderr, process);
        assert!(published > 0, "{process} published nothing");
        assert_eq!(
            heap, 0,
            "{process}: system-heap allocations inside the loop"
        );
        // iceoryx2 0.10 takes one small block (its `Rc`) per loaned sample, and every sample the loop
        // publishes is loaned once (send_copy); receiving takes none. So the pool serves exactly the
        // published samples: one block more is an allocation of the loop's own, one fewer a sample sent
        // another way.
        assert_eq!(
            pool, published,
            "{process}: {pool} pool blocks for {published} samples"
        );
    }
}

#[test]
fn lockstep_loops_make_no_heap_allocation() {
    check_loops_make_no_heap_allocation("lockstep", &[], &[]);
}

#[test]
fn forced_misses_make_no_heap_allocation_in_the_plants_loop() {
    // A seeded draw every tick, and every 20th tick's torque dropped for the fallback.
    check_loops_make_no_heap_allocation("lockstep", &["--miss-rate", "0.05"], &[]);
}

#[test]
fn moving_references_make_no_heap_allocation_either() {
    for trajectory in [
        &["--trajectory", "min-jerk", "--move-duration", "0.5"][..],
        &["--trajectory", "sine", "--sine-period", "0.5"][..],
    ] {
        check_loops_make_no_heap_allocation("lockstep", &[], trajectory);
    }
}

#[test]
fn plant_variants_make_no_heap_allocation_either() {
    check_loops_make_no_heap_allocation(
        "lockstep",
        &[
            "--payload",
            "0.2",
            "--friction",
            "0.1,0.1",
            "--torque-limit",
            "30,30",
            "--noise",
            "1e-4,1e-3",
        ],
        &[],
    );
}

#[test]
fn realtime_loops_make_no_heap_allocation() {
    check_loops_make_no_heap_allocation("realtime", &[], &[]);
}

#[test]
fn the_plant_judging_torques_on_arrival_makes_no_heap_allocation_in_its_loop() {
    // Its wait for each torque (ppoll on the event, then draining it) is inside the tick loop.
    check_loops_make_no_heap_allocation("realtime", &["--torque-clock", "arrival"], &[]);
}

/// A realtime run at 20 Hz with a 25 ms deadline: slow enough that neither this VM's jitter nor the other
/// tests running in parallel cause a miss, so every miss is an injected one. A 35 ms delay makes the
/// torque late but still there before t_{k+1} = t_k + 50 ms.
fn faulty_run(tag: &str, delays: &[u64], seconds: f64, fallback: &str) -> RunSpec {
    let mut spec = RunSpec::new(tag, "ii", "realtime", seconds);
    set_arg(&mut spec.plant, "--rate", "20");
    set_arg(&mut spec.plant, "--deadline-us", "25000");
    set_arg(&mut spec.plant, "--fallback", fallback);
    for tick in delays {
        spec.controller
            .extend(["--inject-delay".into(), format!("{tick}:35000")]);
    }
    spec.run_all().assert_success();
    spec
}

fn missed_ticks(report: &Report) -> Vec<u64> {
    report.missed_ticks.clone()
}

/// What a process used over its whole life, as wait4(2) reports it when it is reaped.
#[derive(Debug, Clone, Copy)]
struct Usage {
    /// User and system CPU time, ns.
    cpu_ns: u64,
    /// Times it gave up the CPU itself (it slept or blocked); preemption is not counted.
    voluntary_switches: u64,
}

/// Reaps `child` with wait4(2) (60 s at most, then it is killed) and returns its output and usage.
fn wait_with_usage(mut child: std::process::Child) -> (std::process::Output, Usage) {
    use std::io::Read;
    use std::os::unix::process::ExitStatusExt as _;
    let read = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            if let Some(mut pipe) = pipe {
                let _ = pipe.read_to_end(&mut bytes);
            }
            bytes
        })
    };
    let stdout = read(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let stderr = read(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let pid = child.id() as libc::pid_t;
    let began = std::time::Instant::now();
    let (mut status, mut usage) = (0, unsafe { std::mem::zeroed::<libc::rusage>() });
    loop {
        // SAFETY: our own child, valid out-pointers.
        let reaped = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        assert!(reaped >= 0, "wait4: {}", std::io::Error::last_os_error());
        if reaped == pid {
            break;
        }
        if began.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let ns = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    let output = std::process::Output {
        status: std::process::ExitStatus::from_raw(status),
        stdout: stdout.join().expect("stdout reader"),
        stderr: stderr.join().expect("stderr reader"),
    };
    let usage = Usage {
        cpu_ns: ns(usage.ru_utime) + ns(usage.ru_stime),
        voluntary_switches: usage.ru_nvcsw as u64,
    };
    (output, usage)
}

/// Runs the three processes in `order` (each once the one before has its node, as
/// [`RunSpec::run_in_order`] does), asserts that all succeeded, and returns the plant's and the
/// controller's usage.
fn run_measuring_the_peers(spec: &RunSpec, order: [Role; 3]) -> (Usage, Usage) {
    let mut children = Vec::new();
    for role in order {
        let mut child = spec.spawn(role);
        common::wait_for_node(&format!("armrt-{}-{}", role.name(), spec.run), &mut child);
        children.push((role, child));
    }
    let (mut plant, mut controller) = (None, None);
    for (role, child) in children {
        let (output, usage) = match role {
            Role::Supervisor => (
                common::wait_with_timeout(child, std::time::Duration::from_secs(60)),
                None,
            ),
            _ => {
                let (output, usage) = wait_with_usage(child);
                (output, Some(usage))
            }
        };
        assert!(
            output.status.success(),
            "{role:?} failed with {:?}: {}",
            output.status,
            String::from_utf8_lossy(&output.stderr)
        );
        match role {
            Role::Plant => plant = usage,
            Role::Controller => controller = usage,
            Role::Supervisor => {}
        }
    }
    (plant.expect("plant"), controller.expect("controller"))
}

/// A lockstep run of `ticks` of scenario (ii) with `--wait wait` on the plant and the controller, the
/// controller started last (its wait for Start is then short); the peers' usage and the log.
fn lockstep_waiting_by(wait: &str, ticks: u64) -> (Usage, Usage, common::Log) {
    let mut spec = RunSpec::new(
        &format!("wait-{wait}"),
        "ii",
        "lockstep",
        ticks as f64 / 1000.0,
    );
    set_arg(&mut spec.plant, "--wait", wait);
    set_arg(&mut spec.controller, "--wait", wait);
    let (plant, controller) =
        run_measuring_the_peers(&spec, [Role::Supervisor, Role::Plant, Role::Controller]);
    (plant, controller, read_log(&spec.mcap()))
}

#[test]
fn the_spin_wait_strategy_spins_instead_of_sleeping_and_stays_bit_exact_in_lockstep() {
    // Below LOCKSTEP_LOGGER_LEAD (2048): the plant never waits (sleeps) for the logger.
    const TICKS: u64 = 2000;
    let (spin_plant, spin_controller, log) = lockstep_waiting_by("spin", TICKS);
    let scenario = Scenario::preset("ii").expect("preset");
    let reference = reference_run(&SimConfig::seed(&scenario, 1e-3, TICKS));
    assert_eq!(log.states.len() as u64, TICKS);
    for (k, r) in reference.iter().enumerate() {
        assert_eq!(
            log.states[k].1.position[0].to_bits(),
            r.theta[0].to_bits(),
            "tick {k}"
        );
        assert_eq!(
            log.torques[k].1.tau[1].to_bits(),
            r.tau[1].to_bits(),
            "tick {k}"
        );
    }
    // It did spin: a blocking peer sleeps on its peer's event on most ticks (a voluntary context switch;
    // seen: 0.7 a tick), a spinning one never inside its loop; what both have besides is their start-up
    // and their polling for Start and Stop, some tens of sleeps (seen: 67 to 91 in all). Preemption on
    // a loaded machine is involuntary and not counted.
    let (block_plant, block_controller, _) = lockstep_waiting_by("block", TICKS);
    for (peer, spin, block) in [
        ("plant", spin_plant, block_plant),
        ("controller", spin_controller, block_controller),
    ] {
        assert!(
            block.voluntary_switches >= TICKS / 4,
            "the blocking {peer} slept only {} times in {TICKS} ticks",
            block.voluntary_switches
        );
        assert!(
            spin.voluntary_switches * 4 <= block.voluntary_switches,
            "the spinning {peer} slept {} times, the blocking one {}",
            spin.voluntary_switches,
            block.voluntary_switches
        );
    }
}

#[test]
fn pinning_to_a_cpu_that_does_not_exist_is_an_error_at_start_up() {
    refused(
        "armrt-plant",
        &["--run", "rt-bad", "--cpu", "4096"],
        "--cpu 4096",
    );
    refused(
        "armrt-controller",
        &["--run", "rt-bad", "--cpu", "999"],
        "this machine has CPUs 0 to",
    );
}

#[test]
fn an_out_of_range_fifo_priority_is_an_error_at_start_up() {
    refused(
        "armrt-plant",
        &["--run", "rt-bad", "--priority", "0"],
        "1 to 99",
    );
}

#[test]
fn a_spin_margin_not_shorter_than_the_period_is_refused() {
    refused(
        "armrt-plant",
        &[
            "--run",
            "rt-bad",
            "--clock",
            "hybrid",
            "--spin-margin-us",
            "1000",
        ],
        "--spin-margin-us 1000",
    );
}

#[test]
fn fifo_priority_without_permission_is_an_error_not_a_downgrade() {
    // An unprivileged user (nobody) asking for SCHED_FIFO: the OS refuses, the plant must say so.
    let out = common::as_nobody(common::bin("armrt-plant"))
        .args(["--run", "rt-nobody", "--priority", "50"])
        .output()
        .expect("run setpriv (util-linux)");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("SCHED_FIFO refused"), "{stderr}");
}

/// docs/protocol.md ("Services"): at 1 kHz with `--mlock` a plant or controller locks about 14 MB (VmLck)
/// and a run's segments add up to about 6 MB of /dev/shm.
const DOCUMENTED_LOCKED_KB: u64 = 14 * 1024;
const DOCUMENTED_SHM_KB: u64 = 6 * 1024;
/// What "about" allows: the figures are rounded to the MB and move a little with the build; 2 MB either
/// way (so at most 16 MB locked, the limit in docs/benchmarks.md). The queues sized for 8 subscribers on
/// every service, as before the per-topic sizes, locked 195 MB and mapped 186 MB.
const DOCUMENTED_MEMORY_MARGIN_KB: u64 = 2 * 1024;

#[test]
fn with_mlock_each_real_time_process_locks_about_14_mb_and_a_run_maps_about_6_mb_of_shared_memory()
{
    let mut spec = RunSpec::new("memory", "i", "realtime", 1.0);
    spec.plant.push("--mlock".into());
    spec.controller.push("--mlock".into());
    spec.run_all().assert_success();
    let memory = spec.report().memory;
    let about = |documented: u64| {
        documented - DOCUMENTED_MEMORY_MARGIN_KB..=documented + DOCUMENTED_MEMORY_MARGIN_KB
    };
    for (role, process) in [("plant", memory.plant), ("controller", memory.controller)] {
        let locked = process.expect("the process's memory").vm_lck_kb;
        assert!(
            about(DOCUMENTED_LOCKED_KB).contains(&locked),
            "{role} locked {locked} kB, docs/protocol.md says about {DOCUMENTED_LOCKED_KB} kB: {memory:?}"
        );
    }
    let supervisor = memory.supervisor.expect("the supervisor's memory");
    assert_eq!(supervisor.vm_lck_kb, 0, "{memory:?}");
    let shm = memory.shm_kb.expect("shm_kb");
    assert!(
        about(DOCUMENTED_SHM_KB).contains(&shm),
        "{shm} kB of /dev/shm, docs/protocol.md says about {DOCUMENTED_SHM_KB} kB"
    );
}

/// Tests whose assertions need CPU headroom (no miss, exact miss ticks, a latency bound): scripts/test.sh
/// runs them alone, one at a time, after every other test.
mod timing_sensitive {
    use super::*;

    #[test]
    fn injected_delays_are_reported_as_torque_late_at_exactly_those_ticks() {
        let spec = faulty_run("inject", &[12, 30], 2.0, "hold");
        let report = spec.report();
        assert_eq!(missed_ticks(&report), vec![12, 30]);
        assert_eq!(report.misses_by_cause.torque_late, 2);
        assert_eq!(report.misses_by_cause.torque_missing, 0);
        assert_eq!(report.misses_by_cause.plant_woke_late, 0);

        // Up to the first miss the realtime run is the lockstep (reference) run, bit for bit.
        let log = read_log(&spec.mcap());
        let scenario = Scenario::preset("ii").expect("preset");
        let reference = reference_run(&SimConfig::seed(&scenario, 0.05, 40));
        for (k, r) in reference.iter().enumerate().take(13) {
            let state = &log.states[k].1;
            for j in 0..2 {
                assert_eq!(
                    state.position[j].to_bits(),
                    r.theta[j].to_bits(),
                    "tick {k}"
                );
                assert_eq!(
                    state.velocity[j].to_bits(),
                    r.omega[j].to_bits(),
                    "tick {k}"
                );
            }
        }
        let after = &log.states[31].1;
        assert_ne!(
            after.position[0].to_bits(),
            reference[31].theta[0].to_bits(),
            "state 31 used the fallback"
        );
    }

    #[test]
    fn with_fallback_hold_a_run_with_many_misses_goes_on_and_converges() {
        let delays: Vec<u64> = (4..=40).step_by(4).collect();
        let spec = faulty_run("hold", &delays, 5.0, "hold");
        let report = spec.report();
        assert_eq!(report.ticks_recorded, 100);
        assert_eq!(missed_ticks(&report), delays);
        let log = read_log(&spec.mcap());
        let scenario = Scenario::preset("ii").expect("preset");
        let last = &log.states.last().expect("states").1;
        for j in 0..2 {
            let error = (scenario.theta_d[j] - last.position[j]).abs();
            assert!(error < 1e-2, "joint {j} error {error} rad after 5 s");
        }
    }

    /// A realtime run of 1000 ticks at 1 kHz with the plant's `--clock clock` (and `extra`): its report
    /// and the plant's usage.
    fn realtime_plant_clocked_by(clock: &str, extra: &[&str]) -> (Report, Usage) {
        let mut spec = RunSpec::new(&format!("clock-{clock}"), "i", "realtime", 1.0);
        set_arg(&mut spec.plant, "--clock", clock);
        spec.plant.extend(extra.iter().map(|a| a.to_string()));
        let (plant, _) =
            run_measuring_the_peers(&spec, [Role::Supervisor, Role::Controller, Role::Plant]);
        (spec.report(), plant)
    }

    #[test]
    fn the_hybrid_clock_spins_out_its_margin_before_each_tick_and_reports_wake_figures() {
        const MARGIN_US: u64 = 200;
        let (report, hybrid) =
            realtime_plant_clocked_by("hybrid", &["--spin-margin-us", &MARGIN_US.to_string()]);
        assert_eq!(report.ticks_recorded, 1000);
        assert_eq!(report.wake_latency_ns.count, report.ticks_recorded);
        assert_eq!(report.logger.samples_lost, 0);
        // It spins: it sleeps until MARGIN before each tick and spins on the clock from there, so it
        // burns about MARGIN of CPU a tick (200 ms in all) more than the same plant sleeping to the tick
        // (which uses some µs a tick). A quarter of that leaves room for preemption and for wakes later
        // than the margin on a loaded machine; start-up differs between two runs by a few ms.
        let (_, sleeping) = realtime_plant_clocked_by("sleep", &[]);
        let spun_ns = hybrid.cpu_ns.saturating_sub(sleeping.cpu_ns);
        let margins_ns = report.ticks_recorded * MARGIN_US * 1000;
        assert!(
            spun_ns >= margins_ns / 4,
            "the hybrid plant used {} ms of CPU, the sleeping one {} ms: {} ms more for {} ms of margins",
            hybrid.cpu_ns / 1_000_000,
            sleeping.cpu_ns / 1_000_000,
            spun_ns / 1_000_000,
            margins_ns / 1_000_000
        );
    }

    #[test]
    fn more_misses_than_max_misses_fail_the_run_with_status_6() {
        let mut spec = RunSpec::new("budget", "ii", "realtime", 1.5);
        set_arg(&mut spec.plant, "--rate", "20");
        set_arg(&mut spec.plant, "--deadline-us", "25000");
        for tick in [5, 10] {
            spec.controller
                .extend(["--inject-delay".into(), format!("{tick}:35000")]);
        }
        set_arg(&mut spec.supervisor, "--max-misses", "1");
        let outcome = spec.run_all();
        let supervisor = outcome.of(Role::Supervisor);
        let stderr = String::from_utf8_lossy(&supervisor.stderr);
        assert_eq!(supervisor.status.code(), Some(6), "{stderr}");
        assert!(
            stderr.contains("2 deadline misses exceed the budget --max-misses 1"),
            "{stderr}"
        );
        assert_eq!(
            spec.report().deadline_misses,
            2,
            "the report is written all the same"
        );
    }
}
