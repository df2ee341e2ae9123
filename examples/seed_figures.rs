//! Prints the figures that docs/model.md quotes: settling time, final error and distance from the ideal
//! second-order response for both seed scenarios, and the free-fall energy drift of the integrator.
//!
//! cargo run --release --example seed_figures

use armrt::study::sim::{ideal_error_fraction, run, settling_time};
use armrt::{ArmParams, Joint, JointState, Scenario, SimConfig};
use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2};

fn main() {
    const PERIOD: f64 = 1e-3;
    for name in Scenario::PRESETS {
        let Some(scenario) = Scenario::preset(name) else {
            continue;
        };
        let traj = run(&SimConfig::seed(&scenario, PERIOD, 10_001));
        let times: Vec<f64> = traj.iter().map(|r| r.time).collect();
        println!(
            "scenario ({name}): first torque tau = ({:.2}, {:.2}) N·m",
            traj[0].tau[0], traj[0].tau[1]
        );
        for joint in 0..2 {
            let errors: Vec<f64> = traj
                .iter()
                .map(|r| scenario.theta_d[joint] - r.theta[joint])
                .collect();
            let e0 = errors[0];
            let from_ideal = traj
                .iter()
                .map(|r| {
                    let ideal = scenario.theta_d[joint]
                        - e0 * ideal_error_fraction(FRAC_1_SQRT_2, 4.0, r.time);
                    (r.theta[joint] - ideal).abs()
                })
                .fold(0.0, f64::max);
            let settle = settling_time(&times, &errors, 0.02)
                .map_or("never".into(), |t| format!("{t:.3} s"));
            println!(
                "  joint {}: 2% settling {settle}, |error| after 10 s {:.1e} rad, max distance from ideal {:.1e} rad",
                joint + 1,
                errors.last().map_or(f64::NAN, |e| e.abs()),
                from_ideal
            );
        }
    }
    let arm = ArmParams::seed();
    let mut state = JointState::at_rest(Joint::new(FRAC_PI_2, -FRAC_PI_2));
    let e0 = arm.total_energy(&state);
    let mut drift: f64 = 0.0;
    for _ in 0..5000 {
        state = arm.step(&state, &Joint::zeros(), PERIOD);
        drift = drift.max((arm.total_energy(&state) - e0).abs());
    }
    println!("free fall, tau = 0, 5 s at 1 ms: max |energy drift| {drift:.1e} J");
}
