//! The in-process reference loop on the seed's two scenarios.

use armrt::study::sim::{ideal_error_fraction, run, settling_time, tick_time};
use armrt::{Scenario, SimConfig, TickRecord};
use std::f64::consts::FRAC_1_SQRT_2;

const PERIOD: f64 = 1e-3;
const OMEGA0: f64 = 4.0;

fn seed_run(name: &str, seconds: u64) -> (Scenario, Vec<TickRecord>) {
    let scenario = Scenario::preset(name).unwrap();
    let traj = run(&SimConfig::seed(&scenario, PERIOD, seconds * 1000 + 1));
    (scenario, traj)
}

fn joint_errors(s: &Scenario, traj: &[TickRecord], joint: usize) -> Vec<f64> {
    traj.iter()
        .map(|r| s.theta_d[joint] - r.theta[joint])
        .collect()
}

fn check_settling(name: &str) {
    let (scenario, traj) = seed_run(name, 10);
    let times: Vec<f64> = traj.iter().map(|r| r.time).collect();
    for joint in 0..2 {
        let e = joint_errors(&scenario, &traj, joint);
        let ts = settling_time(&times, &e, 0.02).expect("settles");
        // docs/model.md: 1.489-1.490 s; the margin is one 1 ms tick either side.
        assert!(
            (1.488..=1.491).contains(&ts),
            "scenario {name} joint {joint}: settling {ts} s"
        );
        // docs/model.md: below 2e-12 rad (the run is deterministic: no margin needed).
        let last = e.last().unwrap().abs();
        assert!(
            last < 2e-12,
            "scenario {name} joint {joint}: error {last} after 10 s"
        );
    }
}

/// `bound`: the distance docs/model.md gives for the scenario (4.7e-3 rad for (ii), 9.6e-4 for (i)),
/// rounded up in its last digit.
fn check_second_order(name: &str, bound: f64) {
    let (scenario, traj) = seed_run(name, 10);
    for joint in 0..2 {
        let e0 = scenario.theta_d[joint] - scenario.initial.theta[joint];
        let worst = traj
            .iter()
            .map(|r| {
                let ideal = scenario.theta_d[joint]
                    - e0 * ideal_error_fraction(FRAC_1_SQRT_2, OMEGA0, r.time);
                (r.theta[joint] - ideal).abs()
            })
            .fold(0.0, f64::max);
        assert!(
            worst < bound,
            "scenario {name} joint {joint}: {worst} rad from the ideal response"
        );
    }
}

#[test]
fn scenario_i_settles_in_1_5_s_and_converges() {
    check_settling("i");
}

#[test]
fn scenario_ii_settles_in_1_5_s_and_converges() {
    check_settling("ii");
}

#[test]
fn scenario_i_follows_the_ideal_second_order_response() {
    check_second_order("i", 1e-3);
}

#[test]
fn scenario_ii_follows_the_ideal_second_order_response() {
    check_second_order("ii", 4.8e-3);
}

#[test]
fn reference_run_is_bit_identical_run_after_run() {
    let (_, a) = seed_run("ii", 3);
    let (_, b) = seed_run("ii", 3);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        for j in 0..2 {
            assert_eq!(
                x.theta[j].to_bits(),
                y.theta[j].to_bits(),
                "tick {}",
                x.tick
            );
            assert_eq!(
                x.omega[j].to_bits(),
                y.omega[j].to_bits(),
                "tick {}",
                x.tick
            );
            assert_eq!(x.tau[j].to_bits(), y.tau[j].to_bits(), "tick {}", x.tick);
        }
    }
}

#[test]
fn trajectory_has_one_record_per_tick_starting_at_the_initial_state() {
    let (scenario, traj) = seed_run("i", 1);
    assert_eq!(traj.len(), 1001);
    assert_eq!(traj[0].theta, scenario.initial.theta);
    assert_eq!(traj[0].omega, scenario.initial.omega);
    for (k, r) in traj.iter().enumerate() {
        assert_eq!(r.tick, k as u64);
        assert_eq!(r.time, tick_time(k as u64, PERIOD));
    }
}

#[test]
fn seed_scenario_ii_first_torque_is_minus_120_15_on_joint_1() {
    // docs/model.md: τ = (−120.15, 0) N·m at the start of scenario (ii), which a 50 N·m actuator clips.
    let (_, traj) = seed_run("ii", 1);
    let tau0 = traj[0].tau;
    assert!(
        (tau0[0] + 120.15).abs() < 5e-3 && tau0[1].abs() < 5e-3,
        "first torque {tau0:?}"
    );
}

#[test]
fn unknown_scenario_is_none() {
    assert!(Scenario::preset("iii").is_none());
    for name in Scenario::PRESETS {
        assert!(Scenario::preset(name).is_some());
    }
}
