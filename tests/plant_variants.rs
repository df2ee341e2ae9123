//! armrt-plant's robustness variants (payload, friction, torque limits, sensor noise) in real
//! lockstep runs: each runs, is deterministic, and does what it says in the report and the log.

use crate::common;

use common::{read_log, refused, Log, RunSpec};

fn variant_run(tag: &str, scenario: &str, duration: f64, plant_args: &[&str]) -> (RunSpec, Log) {
    let mut spec = RunSpec::new(tag, scenario, "lockstep", duration);
    spec.plant.extend(plant_args.iter().map(|a| a.to_string()));
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    (spec, log)
}

#[test]
fn a_20_percent_payload_mismatch_stays_stable_and_the_report_shows_the_steady_state_error() {
    let (spec, log) = variant_run("payload", "i", 10.0, &["--payload", "0.2"]);
    let report = spec.report();
    assert!(
        report.head.plant.contains("m2 1.2 kg (payload 0.2 kg)"),
        "{}",
        report.head.plant
    );
    let final_error = &report.tracking.as_ref().expect("tracking").final_error;
    // Uncompensated gravity of the payload: a constant offset, no integral action removes it. docs/usage.md gives
    // (−0.059, 0.102) rad, rounded to 1e-3: the lockstep run is deterministic, so the bound is that rounding.
    for (j, documented) in [-0.059, 0.102].into_iter().enumerate() {
        let e = final_error[j];
        assert!(
            (e - documented).abs() <= 5e-4,
            "final e{j} = {e}, documented {documented}"
        );
    }
    // Stable: over the last second the error no longer moves.
    let last_second = &log.errors[log.errors.len() - 1000..];
    for j in 0..2 {
        let spread = last_second
            .iter()
            .map(|(_, (_, e))| e[j])
            .fold((f64::MAX, f64::MIN), |(lo, hi), e| (lo.min(e), hi.max(e)));
        assert!(spread.1 - spread.0 < 1e-4, "e{j} still moves: {spread:?}");
        assert_eq!(last_second[999].1 .1[j], final_error[j]);
    }
}

#[test]
fn torque_limits_bound_every_applied_torque_and_do_saturate() {
    let (spec, log) = variant_run("limits", "ii", 3.0, &["--torque-limit", "50,20"]);
    let limit = [50.0, 20.0];
    let mut saturated = [0u32; 2];
    for (_, tick) in &log.ticks {
        for j in 0..2 {
            assert!(
                tick.tau_applied[j].abs() <= limit[j],
                "tick {}: τ{j} = {}",
                tick.seq,
                tick.tau_applied[j]
            );
            if tick.tau_applied[j].abs() == limit[j] {
                saturated[j] += 1;
            }
        }
    }
    assert!(
        log.torques[0].1.tau[0].abs() > limit[0],
        "the controller asks for more than the limit at first"
    );
    assert!(saturated[0] > 0, "joint 1 never saturated");
    let report = spec.report();
    assert_eq!(
        report.tracking.as_ref().expect("tracking").peak_tau_applied[0],
        50.0
    );
    assert!(report.head.plant.contains("torque limit ±50,±20 N·m"));
}

#[test]
fn viscous_friction_changes_the_trajectory_deterministically() {
    let args = ["--friction", "0.5,0.5"];
    let (_, first) = variant_run("friction-a", "i", 2.0, &args);
    let (_, second) = variant_run("friction-b", "i", 2.0, &args);
    let (_, ideal) = variant_run("friction-none", "i", 2.0, &[]);
    let positions = |log: &Log| -> Vec<u64> {
        log.states
            .iter()
            .flat_map(|(_, s)| s.position.iter().map(|p| p.to_bits()).collect::<Vec<_>>())
            .collect()
    };
    assert_eq!(
        positions(&first),
        positions(&second),
        "same options, same bits"
    );
    assert_ne!(
        positions(&first),
        positions(&ideal),
        "friction changed nothing"
    );
}

#[test]
fn sensor_noise_is_reproducible_from_its_seed_and_changes_with_it() {
    let noisy = |tag, seed| {
        variant_run(
            tag,
            "i",
            1.0,
            &["--noise", "1e-3,1e-2", "--noise-seed", seed],
        )
        .1
    };
    let (a, b, c) = (
        noisy("noise-a", "7"),
        noisy("noise-b", "7"),
        noisy("noise-c", "8"),
    );
    let published = |log: &Log| -> Vec<u64> {
        log.states
            .iter()
            .flat_map(|(_, s)| {
                s.position
                    .iter()
                    .chain(&s.velocity)
                    .map(|p| p.to_bits())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    assert_eq!(published(&a), published(&b));
    assert_ne!(published(&a), published(&c));
    // Tick 0 is the exact initial state plus one draw of noise.
    let start = [std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2];
    for (j, start) in start.iter().enumerate() {
        let d = (a.states[0].1.position[j] - start).abs();
        assert!(d > 0.0 && d < 6e-3, "θ{j} noise at tick 0: {d}");
    }
}

#[test]
fn plant_variant_options_are_checked_before_anything_starts() {
    for (args, needle) in [
        (
            &["--run", "x", "--payload", "-0.1"][..],
            "--payload -0.1 kg",
        ),
        (&["--run", "x", "--friction", "-1,0"][..], "--friction -1,0"),
        (
            &["--run", "x", "--torque-limit", "50,0"][..],
            "--torque-limit 50,0",
        ),
        (
            &["--run", "x", "--noise", "-1,0"][..],
            "--noise: noise σθ = -1",
        ),
    ] {
        refused("armrt-plant", args, needle);
    }
}
