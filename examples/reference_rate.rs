//! Benchmark baseline: ticks per second of the in-process reference loop (same math, no processes).
//! Prints one JSON line.

use armrt::{Scenario, SimConfig};
use std::time::Instant;

fn main() {
    let ticks = 200_000;
    let Some(scenario) = Scenario::preset("ii") else {
        return;
    };
    let cfg = SimConfig::seed(&scenario, 1e-3, ticks);
    let began = Instant::now();
    let traj = armrt::study::sim::run(&cfg);
    let elapsed = began.elapsed().as_secs_f64();
    let last = traj.last().map_or(f64::NAN, |r| r.theta[0]);
    println!(
        "{}",
        serde_json::json!({ "ticks": ticks, "ticks_per_s": ticks as f64 / elapsed, "last_theta1": last })
    );
}
