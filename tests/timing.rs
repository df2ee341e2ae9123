//! Detection and the real-time path: injected faults are reported exactly, the loops allocate nothing of
//! their own, every wait strategy stays deterministic, refused real-time requests are errors.

mod common;

use armrt::report::Report;

use armrt::sim::run as reference_run;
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
        // iceoryx2 0.10 takes one small block per loaned sample; the pool serves those and nothing else.
        assert!(
            pool <= published,
            "{process}: {pool} pool blocks for {published} samples"
        );
    }
}

#[test]
fn lockstep_loops_make_no_heap_allocation() {
    check_loops_make_no_heap_allocation("lockstep", &[], &[]);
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

#[test]
fn spin_wait_strategies_stay_bit_exact_in_lockstep() {
    let mut spec = RunSpec::new("spin", "ii", "lockstep", 1.0);
    set_arg(&mut spec.plant, "--wait", "spin");
    set_arg(&mut spec.controller, "--wait", "spin");
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    let scenario = Scenario::preset("ii").expect("preset");
    let reference = reference_run(&SimConfig::seed(&scenario, 1e-3, 1000));
    assert_eq!(log.states.len(), 1000);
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

#[test]
fn with_mlock_each_real_time_process_locks_at_most_16_mb_and_a_run_maps_at_most_32_mb_of_shared_memory(
) {
    // The queues are sized per topic (docs/protocol.md, "Services"); before that each process locked
    // about 195 MB, most of it 16 384-sample queues for 8 subscribers on every service.
    let mut spec = RunSpec::new("memory", "i", "realtime", 1.0);
    spec.plant.push("--mlock".into());
    spec.controller.push("--mlock".into());
    spec.run_all().assert_success();
    let memory = spec.report().memory;
    for (role, process) in [("plant", memory.plant), ("controller", memory.controller)] {
        let locked = process.expect("the process's memory").vm_lck_kb;
        assert!(
            (1024..=16 * 1024).contains(&locked),
            "{role} locked {locked} kB: {memory:?}"
        );
    }
    let supervisor = memory.supervisor.expect("the supervisor's memory");
    assert_eq!(supervisor.vm_lck_kb, 0, "{memory:?}");
    let shm = memory.shm_kb.expect("shm_kb");
    assert!((64..=32 * 1024).contains(&shm), "{shm} kB of /dev/shm");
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

    #[test]
    fn hybrid_clock_run_completes_with_wake_figures() {
        let mut spec = RunSpec::new("hybrid", "i", "realtime", 0.5);
        set_arg(&mut spec.plant, "--clock", "hybrid");
        set_arg(&mut spec.plant, "--spin-margin-us", "200");
        spec.run_all().assert_success();
        let report = spec.report();
        assert_eq!(report.wake_latency_ns.count, report.ticks_recorded);
        assert_eq!(report.logger.samples_lost, 0);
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
