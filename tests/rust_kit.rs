//! The Rust kit as a user meets it: examples/euler_plant.rs and examples/pd_controller.rs, a plant and a
//! controller of a screenful each on the node runtime, run as processes by scripts/run.sh with the real
//! other processes. The physics and the law are the examples'; timing, misses, safe mode, the log and the
//! report are the runtime's.

use crate::common;

use armrt::report::Report;
use common::{bin_dir, out_dir, read_log, read_report, run_script, unique_run, Log};
use std::path::PathBuf;

fn example(name: &str) -> PathBuf {
    bin_dir().join("examples").join(name)
}

/// `scripts/run.sh` with one process swapped for an example; returns (report, log).
fn run_with(tag: &str, swap: &[&str], options: &[&str]) -> (Report, Log) {
    let run = unique_run(tag);
    let out = out_dir(&run);
    let out_text = out.to_str().expect("utf-8 path");
    let mut args = vec!["--run", &run, "--out", out_text, "--no-plot"];
    args.extend_from_slice(swap);
    args.extend_from_slice(options);
    let result = run_script(&args).output().expect("run scripts/run.sh");
    assert!(
        result.status.success(),
        "run.sh failed with {:?}:\n{}",
        result.status,
        String::from_utf8_lossy(&result.stderr)
    );
    (
        read_report(&out, &run),
        read_log(&out.join(format!("{run}.mcap"))),
    )
}

fn final_error(report: &Report) -> f64 {
    let tracking = report.tracking.as_ref().expect("tracking figures");
    tracking.final_error.iter().fold(0.0, |m, e| e.abs().max(m))
}

fn assert_every_state_answered(log: &Log, ticks: usize) {
    assert_eq!(log.states.len(), ticks, "states logged");
    assert_eq!(log.torques.len(), ticks, "torques logged");
    for (k, (_, torque)) in log.torques.iter().enumerate() {
        assert_eq!(torque.seq, k as u64, "torque {k} answers state {k}");
    }
}

#[test]
fn the_example_plant_runs_under_run_sh_in_lockstep_and_the_arm_settles() {
    let plant = example("euler_plant");
    let swap = ["--plant", plant.to_str().expect("utf-8 path")];
    let (report, log) = run_with(
        "kit-plant",
        &swap,
        &["--mode", "lockstep", "--scenario", "ii"],
    );
    assert_eq!(report.ticks_recorded, 3000);
    assert!(
        Some(&report.head.plant).is_some_and(|p| p.starts_with("euler_plant: semi-implicit Euler"))
    );
    assert_every_state_answered(&log, 3000);
    assert!(final_error(&report) < 1e-3, "{:?}", report.tracking);
}

#[test]
fn the_example_controller_runs_under_run_sh_in_lockstep_and_the_arm_settles() {
    let controller = example("pd_controller");
    let swap = ["--controller", controller.to_str().expect("utf-8 path")];
    let (report, log) = run_with("kit-ctl", &swap, &["--mode", "lockstep", "--scenario", "i"]);
    assert!(Some(&report.head.controller)
        .is_some_and(|c| c.starts_with("pd_controller: PD + gravity compensation")));
    assert_every_state_answered(&log, 3000);
    assert!(final_error(&report) < 1e-3, "{:?}", report.tracking);
}

#[test]
fn the_example_plant_and_controller_make_no_heap_allocation_in_their_loops() {
    let (plant, controller) = (example("euler_plant"), example("pd_controller"));
    let run = unique_run("kit-alloc");
    let out = out_dir(&run);
    let result = run_script(&[
        "--run",
        &run,
        "--out",
        out.to_str().expect("utf-8 path"),
        "--no-plot",
        "--plant",
        plant.to_str().expect("utf-8 path"),
        "--controller",
        controller.to_str().expect("utf-8 path"),
        "--duration",
        "1",
        "--plant-args",
        "--report-allocations",
        "--controller-args",
        "--report-allocations",
    ])
    .output()
    .expect("run scripts/run.sh");
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stderr}");
    for line in [
        "euler_plant: 0 heap allocations in the tick loop",
        "pd_controller: 0 heap allocations in the answer loop",
    ] {
        assert!(stderr.contains(line), "{line:?} not in:\n{stderr}");
    }
}

/// Tests whose assertions need CPU headroom (no miss, exact miss ticks, a latency bound): scripts/test.sh
/// runs them alone, one at a time, after every other test.
mod timing_sensitive {
    use super::*;

    /// Realtime at 20 Hz with a 25 ms deadline (wide margins: every miss is an injected one); the built-in
    /// controller holds the answers to states 10, 11 and 12 back by 35 ms.
    #[test]
    fn the_example_plant_gets_deadline_misses_fallback_and_safe_mode_from_the_runtime() {
        let plant = example("euler_plant");
        let swap = ["--plant", plant.to_str().expect("utf-8 path")];
        let options = [
            "--rate",
            "20",
            "--deadline-us",
            "25000",
            "--duration",
            "2",
            "--plant-args",
            "--safe-after 3",
            "--controller-args",
            "--inject-delay 10:35000 --inject-delay 11:35000 --inject-delay 12:35000",
        ];
        let (report, log) = run_with("kit-safe", &swap, &options);
        assert_eq!(report.misses_by_cause.torque_late, 3, "{report:?}");
        assert_eq!(
            report.missed_ticks,
            [10, 11, 12],
            "the states whose answers were late"
        );
        assert_eq!(report.safe_mode[0].from_tick, 13, "{:?}", report.safe_mode);
        assert_eq!(
            report.wake_latency_ns.count, 40,
            "timing figures for every tick"
        );
        assert_eq!(log.states.len(), 40);
        // The fallback (hold): ticks 11 and 12 apply tick 10's torque again; tick 13 brakes in safe mode.
        let applied = |k: usize| log.ticks[k].1.tau_applied;
        assert_eq!(applied(11), applied(10), "held at tick 11");
        assert_eq!(applied(12), applied(10), "held at tick 12");
        assert_ne!(applied(13), applied(10), "safe mode's brake at tick 13");
    }
}
