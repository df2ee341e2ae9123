//! Runs the seed's one-step law and the constrained N-step MPC on the same scenario, with the same plant
//! (torque limits included), in the in-process reference loop, and prints their figures side by side.
//!
//!     cargo run --release --example compare_laws -- --scenario ii --limit 50,50 --horizons 1,10,20 --cold

use armrt::law::Law;
use armrt::plant_model::PlantModel;
use armrt::study::compare::{figures, LawFigures};
use armrt::study::sim::run_law;
use armrt::trajectory::Trajectory;
use armrt::{ArmParams, Controller, Joint, Scenario};
use clap::Parser;
use std::time::Duration;

#[derive(Parser)]
struct Args {
    /// Seed scenario: i or ii.
    #[arg(long, default_value = "ii")]
    scenario: String,
    /// Torque limit "L1,L2" of the plant and of the constrained law, N·m.
    #[arg(long, value_parser = armrt::cli::parse_pair, default_value = "50,50")]
    limit: [f64; 2],
    /// Horizons N of the constrained law to compare.
    #[arg(long, value_delimiter = ',', default_value = "1,10,20")]
    horizons: Vec<usize>,
    /// Simulated seconds at 1 kHz.
    #[arg(long, default_value_t = 5.0)]
    duration: f64,
    /// Reference: step (the scenario's), min-jerk (from the start to the scenario's θd in 2 s) or sine.
    #[arg(long, default_value = "step")]
    trajectory: String,
    /// Solver budget per tick, µs.
    #[arg(long, default_value_t = 500.0)]
    budget_us: f64,
    /// Also run each horizon without the warm start (every tick with active limits to Clarabel).
    #[arg(long)]
    cold: bool,
}

fn main() {
    let args = Args::parse();
    let scenario = Scenario::preset(&args.scenario).unwrap_or_else(|| {
        eprintln!("unknown scenario {:?}", args.scenario);
        std::process::exit(2)
    });
    let limit = Joint::from(args.limit);
    let reference = match args.trajectory.as_str() {
        "step" => Trajectory::Step {
            theta_d: scenario.theta_d,
        },
        "min-jerk" => Trajectory::MinJerk {
            from: scenario.initial.theta,
            to: scenario.theta_d,
            start: 0.0,
            duration: 2.0,
        },
        "sine" => Trajectory::Sine {
            center: scenario.initial.theta,
            amplitude: Joint::new(0.5, 0.5),
            period: 2.0,
        },
        other => {
            eprintln!("unknown trajectory {other:?}: step, min-jerk or sine");
            std::process::exit(2)
        }
    };
    let period = 1e-3;
    let ticks = (args.duration / period).round() as u64;
    let plant = PlantModel {
        torque_limit: Some(limit),
        ..PlantModel::ideal(ArmParams::seed())
    };
    let mut rows: Vec<(String, LawFigures)> = Vec::new();
    let mut one_step = Law::OneStep(Controller::seed());
    let ticks_out = run_law(
        &plant,
        &mut one_step,
        &reference,
        scenario.initial,
        period,
        ticks,
    );
    rows.push(("one-step (seed)".into(), figures(&ticks_out, Some(limit))));
    let warm_starts: &[bool] = if args.cold { &[true, false] } else { &[true] };
    for &n in &args.horizons {
        for &warm in warm_starts {
            // The same construction as armrt-controller's --law constrained [--no-warm-start].
            let mut law = Law::constrained(
                Controller::seed(),
                n,
                Some(limit),
                Duration::from_secs_f64(args.budget_us * 1e-6),
                warm,
            )
            .unwrap_or_else(|e| {
                eprintln!("{e}");
                std::process::exit(2)
            });
            let out = run_law(
                &plant,
                &mut law,
                &reference,
                scenario.initial,
                period,
                ticks,
            );
            let name = if warm {
                format!("constrained N={n}")
            } else {
                format!("constrained N={n}, no warm start")
            };
            rows.push((name, figures(&out, Some(limit))));
        }
    }
    println!(
        "scenario ({}), {} reference, plant and law limit ±{},±{} N·m, {} s at 1 kHz, solver budget {} µs",
        args.scenario, args.trajectory, limit[0], limit[1], args.duration, args.budget_us
    );
    let header = [
        "law",
        "rms e1,e2 (rad)",
        "max abs e1,e2",
        "peak τ cmd",
        "peak τ applied",
        "sat. ticks",
        "settle 2 % (s)",
        "compute p50/p99/max (µs)",
        "warm active set",
        "Clarabel or fallback",
        "fallbacks",
    ];
    println!("| {} |", header.join(" | "));
    println!("|{}", "---|".repeat(header.len()));
    let pair = |j: Joint, digits: usize| format!("{:.*}, {:.*}", digits, j[0], digits, j[1]);
    let settle = |s: Option<f64>| s.map_or("—".to_owned(), |s| format!("{s:.3}"));
    let us = |ns: u64| format!("{:.1}", ns as f64 / 1e3);
    for (name, f) in &rows {
        println!(
            "| {name} | {} | {} | {} | {} | {} | {}, {} | {}/{}/{} | {} | {} | {} |",
            pair(f.rms_error, 4),
            pair(f.max_abs_error, 4),
            pair(f.peak_tau_commanded, 1),
            pair(f.peak_tau_applied, 1),
            f.saturated_ticks,
            settle(f.settling_s[0]),
            settle(f.settling_s[1]),
            us(f.compute.p50),
            us(f.compute.p99),
            us(f.compute.max),
            f.active_set,
            f.solver_calls,
            f.fallbacks
        );
    }
}
