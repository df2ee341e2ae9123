//! Beyond the seed: moving references with feedforward, torque limits, and the constrained N-step MPC,
//! in the in-process loop (src/study/sim.rs run_law) and through the real processes.

mod common;

use armrt::law::Law;
use armrt::mpc::Solve;
use armrt::plant_model::PlantModel;
use armrt::study::compare::figures;
use armrt::study::sim::{run_law, LawTick};
use armrt::trajectory::Trajectory;
use armrt::{ArmParams, Controller, Joint, Scenario};
use common::{read_log, refused, set_arg, Role, RunSpec};
use std::time::Duration;

const PERIOD: f64 = 1e-3;

fn limited_plant(limit: Option<Joint>) -> PlantModel {
    PlantModel {
        torque_limit: limit,
        ..PlantModel::ideal(ArmParams::seed())
    }
}

/// The same construction as the controller process's `--law constrained`.
fn constrained(n: usize, limit: Option<Joint>, budget: Duration) -> Law {
    Law::constrained(Controller::seed(), n, limit, budget, true).expect("valid")
}

fn step(scenario: &Scenario) -> Trajectory {
    Trajectory::Step {
        theta_d: scenario.theta_d,
    }
}

/// Largest |θd − θ| over both joints and all ticks.
fn max_error(ticks: &[LawTick]) -> f64 {
    ticks
        .iter()
        .map(|t| (t.theta_d - t.record.theta).abs().max())
        .fold(0.0, f64::max)
}

/// Scenario (i)'s move as a 2 s minimum-jerk motion.
fn min_jerk_i() -> Trajectory {
    let s = Scenario::preset("i").expect("preset");
    Trajectory::MinJerk {
        from: s.initial.theta,
        to: s.theta_d,
        start: 0.0,
        duration: 2.0,
    }
}

fn simulate(
    law: &mut Law,
    plant: &PlantModel,
    reference: &Trajectory,
    scenario: &str,
    seconds: f64,
) -> Vec<LawTick> {
    let s = Scenario::preset(scenario).expect("preset");
    run_law(
        plant,
        law,
        reference,
        s.initial,
        PERIOD,
        (seconds / PERIOD) as u64,
    )
}

#[test]
fn with_no_active_limits_and_n_1_the_constrained_law_reproduces_the_one_step_trajectory_to_1e9() {
    // Scenario (i) peaks at 44.75 N·m: limits of 100 N·m are never active.
    let limit = Some(Joint::new(100.0, 100.0));
    let plant = limited_plant(limit);
    let s = Scenario::preset("i").expect("preset");
    let seed = simulate(
        &mut Law::OneStep(Controller::seed()),
        &plant,
        &step(&s),
        "i",
        5.0,
    );
    let mpc = simulate(
        &mut constrained(1, limit, Duration::from_secs(1)),
        &plant,
        &step(&s),
        "i",
        5.0,
    );
    assert_eq!(seed.len(), mpc.len());
    let mut worst = 0.0f64;
    for (a, b) in seed.iter().zip(&mpc) {
        assert_eq!(
            b.solve,
            Some(Solve::Unconstrained),
            "tick {}",
            b.record.tick
        );
        worst = worst.max((a.record.theta - b.record.theta).abs().max());
    }
    eprintln!("N = 1 vs one-step: max |Δθ| over 5 s = {worst:e} rad");
    assert!(worst <= 1e-9, "{worst:e}");
}

#[test]
fn with_limits_scenario_ii_exceeds_the_one_step_law_saturates_and_tracks_worse_than_the_constrained_mpc(
) {
    let l = Joint::new(50.0, 50.0);
    let plant = limited_plant(Some(l));
    let s = Scenario::preset("ii").expect("preset");
    let seed = simulate(
        &mut Law::OneStep(Controller::seed()),
        &plant,
        &step(&s),
        "ii",
        5.0,
    );
    let seed_figures = figures(&seed, Some(l));
    assert!(
        seed_figures.peak_tau_commanded[0] > 100.0,
        "the seed law asks for ~120 N·m"
    );
    assert!(seed_figures.saturated_ticks > 0);
    assert_eq!(
        seed_figures.peak_tau_applied[0], 50.0,
        "the plant saturates it"
    );
    for n in [1, 10] {
        let ticks = simulate(
            &mut constrained(n, Some(l), Duration::from_secs(1)),
            &plant,
            &step(&s),
            "ii",
            5.0,
        );
        for t in &ticks {
            for j in 0..2 {
                assert!(
                    t.record.tau[j].abs() <= l[j],
                    "N = {n}, tick {}: τ{j} = {}",
                    t.record.tick,
                    t.record.tau[j]
                );
            }
        }
        let f = figures(&ticks, Some(l));
        assert!(
            f.active_set + f.solver_calls > 0,
            "N = {n}: the limits were active"
        );
        assert_eq!(f.fallbacks, 0, "N = {n}: a 1 s budget never runs out");
        let (ours, theirs) = (f.rms_error.sum(), seed_figures.rms_error.sum());
        assert!(
            ours < theirs,
            "N = {n}: rms error {ours} vs one-step {theirs}"
        );
    }
}

#[test]
fn a_min_jerk_move_is_tracked_closely_thanks_to_the_feedforward() {
    let s = Scenario::preset("i").expect("preset");
    let reference = min_jerk_i();
    let plant = limited_plant(None);
    let ticks = simulate(
        &mut Law::OneStep(Controller::seed()),
        &plant,
        &reference,
        "i",
        3.0,
    );
    let worst = max_error(&ticks);
    eprintln!("min-jerk, one-step law with feedforward: max |e| = {worst:e} rad");
    // docs/model.md: within 2.1e-4 rad.
    assert!(worst < 2.2e-4, "max |e| = {worst}");
    // Without the feedforward (the constant-reference law fed θd(t)) the error is far larger.
    let c = Controller::seed();
    let mut state = s.initial;
    let mut lagging = 0.0f64;
    for k in 0..3000u64 {
        let t = k as f64 * PERIOD;
        let cmd = c.command(&state, &reference.at(t).theta);
        lagging = lagging.max((reference.at(t).theta - state.theta).abs().max());
        state = ArmParams::seed().step(&state, &cmd.tau, PERIOD);
    }
    assert!(
        lagging > 100.0 * worst,
        "without feedforward max |e| = {lagging}"
    );
}

#[test]
fn a_sine_reference_is_tracked_with_bounded_error_once_the_start_transient_has_gone() {
    let s = Scenario::preset("i").expect("preset");
    let reference = Trajectory::Sine {
        center: s.initial.theta,
        amplitude: Joint::new(0.3, 0.3),
        period: 2.0,
    };
    for mut law in [
        Law::OneStep(Controller::seed()),
        constrained(10, None, Duration::from_secs(1)),
    ] {
        let ticks = simulate(&mut law, &limited_plant(None), &reference, "i", 6.0);
        let late = max_error(&ticks[3000..]);
        eprintln!(
            "sine, {}: max |e| after 3 s = {late:e} rad",
            law.controller().gains.k1
        );
        assert!(late < 2e-2, "max |e| after 3 s = {late}");
    }
}

/// The constrained law with or without its warm start (the budget is never reached).
fn constrained_warm(n: usize, limit: Joint, warm: bool) -> Law {
    Law::constrained(
        Controller::seed(),
        n,
        Some(limit),
        Duration::from_secs(5),
        warm,
    )
    .expect("valid")
}

#[test]
fn the_warm_started_active_set_finds_a_plan_at_least_as_good_as_clarabels_on_every_state() {
    let nominal = ArmParams::seed();
    for (scenario, reference, l) in [
        (
            "ii",
            step(&Scenario::preset("ii").expect("preset")),
            Joint::new(50.0, 50.0),
        ),
        (
            "i",
            Trajectory::Sine {
                center: Scenario::preset("i").expect("preset").theta_d,
                amplitude: Joint::new(1.0, 1.0),
                period: 1.0,
            },
            Joint::new(50.0, 20.0),
        ),
    ] {
        for n in [1, 10, 20] {
            let mut warm = constrained_warm(n, l, true);
            let mut cold = constrained_warm(n, l, false);
            let (Law::Constrained { mpc: warm_mpc, .. }, Law::Constrained { mpc: cold_mpc, .. }) =
                (&mut warm, &mut cold)
            else {
                unreachable!()
            };
            let (mut warm_solves, mut worst_gap, mut worst_tau): (u32, f64, f64) = (0, 0.0, 0.0);
            let gains = Controller::seed().gains;
            let plant = limited_plant(Some(l));
            let s = Scenario::preset(scenario).expect("preset");
            let mut state = s.initial;
            for tick in 0..2000u64 {
                let t = tick as f64 * PERIOD;
                let (cmd, solve) = warm_mpc.command(&nominal, &gains, &state, &reference, t);
                if let Solve::ActiveSet { .. } = solve {
                    warm_solves += 1;
                    let warm_plan = warm_mpc.plan().to_vec();
                    // Clarabel alone on the same state.
                    let (clarabel, cold_solve) =
                        cold_mpc.command(&nominal, &gains, &state, &reference, t);
                    assert!(
                        matches!(cold_solve, Solve::Clarabel { .. }),
                        "{cold_solve:?}"
                    );
                    let cold_plan = cold_mpc.plan().to_vec();
                    for (k, w) in warm_plan.iter().enumerate() {
                        assert!(w.abs() <= l[k % 2], "N = {n}, tick {tick}: move {k} τ {w}");
                    }
                    let ours = warm_mpc.plan_cost(&nominal, &state, &reference, t, &warm_plan);
                    let theirs = warm_mpc.plan_cost(&nominal, &state, &reference, t, &cold_plan);
                    worst_gap = worst_gap.max((ours - theirs) / theirs.abs().max(1.0));
                    worst_tau = worst_tau.max((cmd.tau - clarabel.tau).abs().max());
                }
                state = plant.step(&state, &cmd.tau, PERIOD);
            }
            eprintln!(
                "{scenario}, N = {n}: {warm_solves} warm solves; cost − Clarabel's ≤ {worst_gap:e} (relative), \
                 max |Δτ| {worst_tau:e} N·m"
            );
            assert!(
                warm_solves > 100,
                "{scenario}, N = {n}: {warm_solves} warm solves"
            );
            // Clarabel stops at its tolerance (≈1e-8); the active set's KKT point is exact.
            assert!(
                worst_gap <= 1e-9,
                "{scenario}, N = {n}: cost gap {worst_gap:e}"
            );
            assert!(
                worst_tau <= 0.1,
                "{scenario}, N = {n}: max |Δτ| = {worst_tau:e} N·m"
            );
        }
    }
}

#[test]
fn without_the_warm_start_every_tick_with_active_limits_goes_to_clarabel() {
    let l = Joint::new(50.0, 50.0);
    let s = Scenario::preset("ii").expect("preset");
    let mut law = constrained_warm(10, l, false);
    let ticks = simulate(&mut law, &limited_plant(Some(l)), &step(&s), "ii", 2.0);
    assert!(ticks
        .iter()
        .all(|t| !matches!(t.solve, Some(Solve::ActiveSet { .. }))));
    assert!(ticks
        .iter()
        .any(|t| matches!(t.solve, Some(Solve::Clarabel { .. }))));
}

#[test]
fn a_solve_that_runs_out_of_budget_falls_back_to_the_clamped_one_step_law_and_is_counted() {
    let l = Joint::new(50.0, 50.0);
    let s = Scenario::preset("ii").expect("preset");
    let mut law = constrained(10, Some(l), Duration::ZERO);
    let ticks = simulate(&mut law, &limited_plant(Some(l)), &step(&s), "ii", 2.0);
    let fallbacks = ticks
        .iter()
        .filter(|t| t.solve == Some(Solve::Fallback))
        .count();
    assert!(fallbacks > 100, "{fallbacks} fallbacks");
    let Law::Constrained { mpc, .. } = &law else {
        unreachable!()
    };
    assert_eq!(mpc.stats.fallbacks, fallbacks as u64);
    assert_eq!(mpc.stats.clarabel, 0);
    for t in &ticks {
        assert!(t.record.tau[0].abs() <= 50.0 && t.record.tau[1].abs() <= 50.0);
    }
    // The clamped fallback at tick 0 is the seed's command clamped: (−120.15, 0) → (−50, 0).
    assert_eq!(ticks[0].record.tau[0], -50.0);
}

/// A lockstep pipeline run with the plant's and the controller's limits at 50 N·m.
fn constrained_pipeline(tag: &str, budget_us: &str) -> RunSpec {
    let mut spec = RunSpec::new(tag, "ii", "lockstep", 2.0);
    spec.plant.extend(["--torque-limit".into(), "50,50".into()]);
    spec.controller.extend(
        [
            "--law",
            "constrained",
            "--horizon",
            "10",
            "--torque-limit",
            "50,50",
            "--solve-budget-us",
            budget_us,
        ]
        .map(String::from),
    );
    spec
}

/// Transport and determinism only: both sides run the same law code (tests/mpc_prediction.rs checks the
/// law's prediction independently).
#[test]
fn the_constrained_law_in_the_pipeline_equals_the_in_process_loop_bit_for_bit() {
    let spec = constrained_pipeline("mpc-lock", "5000000");
    let outcome = spec.run_all();
    outcome.assert_success();
    let log = read_log(&spec.mcap());
    let l = Joint::new(50.0, 50.0);
    let s = Scenario::preset("ii").expect("preset");
    let expected = simulate(
        &mut constrained(10, Some(l), Duration::from_secs(5)),
        &limited_plant(Some(l)),
        &step(&s),
        "ii",
        2.0,
    );
    assert_eq!(log.states.len(), expected.len());
    for ((_, state), e) in log.states.iter().zip(&expected) {
        for j in 0..2 {
            assert_eq!(
                state.position[j].to_bits(),
                e.record.theta[j].to_bits(),
                "tick {}",
                e.record.tick
            );
        }
    }
    for (_, torque) in &log.torques {
        assert!(
            torque.tau.iter().all(|t| t.abs() <= 50.0),
            "commanded {:?}",
            torque.tau
        );
    }
    let stderr = String::from_utf8_lossy(&outcome.of(Role::Controller).stderr).into_owned();
    assert!(stderr.contains("0 fallbacks"), "{stderr}");
    let report = spec.report();
    assert!(report.head.controller.contains("constrained MPC N = 10"));
    // Every torque is counted once: without active limits (derived), solved (either way) or fallen back.
    let mpc = report.constrained_mpc.as_ref().expect("constrained_mpc");
    let total = mpc.unconstrained + mpc.active_set + mpc.solved + mpc.fallbacks;
    assert_eq!(total, log.torques.len() as u64, "{mpc:?}");
    let solved_here = expected
        .iter()
        .filter(|t| matches!(t.solve, Some(Solve::Clarabel { .. })))
        .count() as u64;
    assert_eq!(mpc.solved, solved_here, "{mpc:?}");
    let warm_here = expected
        .iter()
        .filter(|t| matches!(t.solve, Some(Solve::ActiveSet { .. })))
        .count() as u64;
    assert_eq!(mpc.active_set, warm_here, "{mpc:?}");
}

#[test]
fn the_torque_answering_the_last_state_has_its_solver_record_in_the_log() {
    // Scenario (ii)'s limits are active only in its first second: the last tick has none.
    let spec = constrained_pipeline("mpc-last", "5000000");
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    let last = log.mpc.last().map(|(_, m)| (m.seq, m.solve));
    assert_eq!(
        last,
        Some((1999, 0)),
        "the last tick, without active limits"
    );
    let mpc = spec.report().constrained_mpc.expect("constrained_mpc");
    assert_eq!(mpc.messages_lost, 0);
}

#[test]
fn the_log_says_on_which_ticks_and_in_how_many_iterations_the_solvers_worked() {
    let spec = constrained_pipeline("mpc-log", "5000000");
    spec.run_all().assert_success();
    let l = Joint::new(50.0, 50.0);
    let s = Scenario::preset("ii").expect("preset");
    // (tick, solve code of docs/protocol.md, iterations) of every tick the solvers worked on.
    let expected: Vec<(u64, u8, u32)> = simulate(
        &mut constrained(10, Some(l), Duration::from_secs(5)),
        &limited_plant(Some(l)),
        &step(&s),
        "ii",
        2.0,
    )
    .iter()
    .filter_map(|t| match t.solve {
        Some(Solve::Clarabel { iterations }) => Some((t.record.tick, 1, iterations as u32)),
        Some(Solve::ActiveSet { iterations }) => Some((t.record.tick, 3, iterations as u32)),
        _ => None,
    })
    .collect();
    assert!(
        !expected.is_empty(),
        "scenario (ii) at ±50 N·m needs a solver"
    );
    let logged: Vec<(u64, u8, u32)> = read_log(&spec.mcap())
        .mpc
        .iter()
        .filter(|(_, m)| m.solve != 0)
        .map(|(_, m)| (m.seq, m.solve, m.iterations))
        .collect();
    assert_eq!(logged, expected);
}

#[test]
fn the_pipeline_controller_counts_its_budget_fallbacks() {
    // A budget of 1 ns: over before the first iteration's check.
    let spec = constrained_pipeline("mpc-budget", "0.001");
    let outcome = spec.run_all();
    outcome.assert_success();
    let stderr = String::from_utf8_lossy(&outcome.of(Role::Controller).stderr).into_owned();
    let line = stderr
        .lines()
        .find(|l| l.contains("constrained MPC"))
        .unwrap_or_else(|| panic!("no MPC summary: {stderr}"));
    let fallbacks: u64 = line
        .split(", ")
        .find_map(|part| {
            part.strip_suffix(" fallbacks to the clamped one-step law (budget 0.001 µs)")
        })
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(fallbacks > 100, "{line}");
    let mpc = spec.report().constrained_mpc.expect("constrained_mpc");
    assert_eq!(
        mpc.fallbacks, fallbacks,
        "the supervisor's report counts the same fallbacks"
    );
    assert_eq!(mpc.solved, 0);
    assert_eq!(mpc.messages_lost, 0);
    let log = read_log(&spec.mcap());
    let logged: Vec<u64> = log
        .mpc
        .iter()
        .filter(|(_, m)| m.solve == 2)
        .map(|(_, m)| m.seq)
        .collect();
    assert_eq!(logged.len() as u64, fallbacks, "one log entry per fallback");
    assert_eq!(
        mpc.fallback_ticks, logged,
        "the report lists the ticks the log shows"
    );
    assert!(log
        .torques
        .iter()
        .all(|(_, t)| t.tau.iter().all(|x| x.abs() <= 50.0)));
}

/// Transport and determinism only: both sides run the same law code (tests/mpc_prediction.rs checks the
/// law's prediction independently).
#[test]
fn a_moving_reference_through_the_pipeline_equals_the_in_process_loop_bit_for_bit() {
    let mut spec = RunSpec::new("minjerk", "i", "lockstep", 2.5);
    spec.controller
        .extend(["--trajectory", "min-jerk", "--move-duration", "2"].map(String::from));
    spec.run_all().assert_success();
    let log = read_log(&spec.mcap());
    let reference = min_jerk_i();
    let expected = simulate(
        &mut Law::OneStep(Controller::seed()),
        &limited_plant(None),
        &reference,
        "i",
        2.5,
    );
    // Lengths first: zip stops at the shorter side, and a truncated log would pass the comparison.
    assert_eq!(log.states.len(), expected.len(), "one state per tick");
    assert_eq!(log.torques.len(), expected.len(), "one torque per state");
    for ((_, state), e) in log.states.iter().zip(&expected) {
        assert_eq!(
            state.position[0].to_bits(),
            e.record.theta[0].to_bits(),
            "tick {}",
            e.record.tick
        );
        assert_eq!(
            state.position[1].to_bits(),
            e.record.theta[1].to_bits(),
            "tick {}",
            e.record.tick
        );
    }
    // The logged reference is the moving one.
    for ((_, torque), e) in log.torques.iter().zip(&expected) {
        assert_eq!(torque.theta_d, [e.theta_d[0], e.theta_d[1]]);
    }
    assert!(spec.report().tracking.expect("tracking").max_abs_error[0] < 1e-3);
}

#[test]
fn law_and_trajectory_options_are_checked_before_anything_starts() {
    for (args, needle) in [
        (
            &["--run", "x", "--torque-limit", "50,50"][..],
            "--torque-limit needs --law constrained",
        ),
        (
            &["--run", "x", "--no-warm-start"][..],
            "--no-warm-start needs --law constrained",
        ),
        (
            &["--run", "x", "--law", "constrained", "--horizon", "0"][..],
            "horizon N = 0",
        ),
        (
            &["--run", "x", "--law", "constrained", "--horizon", "51"][..],
            "between 1 and 50",
        ),
        (
            &[
                "--run",
                "x",
                "--law",
                "constrained",
                "--torque-limit",
                "0,5",
            ][..],
            "torque limit 0 N·m",
        ),
        (
            &[
                "--run",
                "x",
                "--law",
                "constrained",
                "--solve-budget-us",
                "-1",
            ][..],
            "--solve-budget-us -1",
        ),
        (
            &[
                "--run",
                "x",
                "--trajectory",
                "min-jerk",
                "--move-duration",
                "0",
            ][..],
            "duration 0 s",
        ),
        (
            &["--run", "x", "--trajectory", "sine", "--sine-period", "-2"][..],
            "period -2 s",
        ),
    ] {
        refused("armrt-controller", args, needle);
    }
}

/// The controller's stderr after a 1 s lockstep run with `--report-allocations` and `extra` options.
fn allocation_report(tag: &str, extra: &[&str]) -> String {
    let mut spec = constrained_pipeline(tag, "5000000");
    set_arg(&mut spec.supervisor, "--duration", "1");
    spec.controller.push("--report-allocations".into());
    spec.controller.extend(extra.iter().map(|s| s.to_string()));
    let outcome = spec.run_all();
    outcome.assert_success();
    String::from_utf8_lossy(&outcome.of(Role::Controller).stderr).into_owned()
}

#[test]
fn the_warm_started_constrained_law_makes_no_system_heap_allocation_in_the_loop() {
    let stderr = allocation_report("mpc-alloc-warm", &[]);
    assert!(stderr.contains(", 0 by Clarabel"), "{stderr}");
    assert!(
        !stderr.contains(", 0 solved by the warm-started active set"),
        "{stderr}"
    );
    assert!(
        stderr.contains("armrt-controller: 0 heap allocations in the answer loop"),
        "{stderr}"
    );
}

#[test]
fn clarabels_solves_make_no_system_heap_allocation_in_the_loop() {
    let stderr = allocation_report("mpc-alloc-cold", &["--no-warm-start"]);
    assert!(
        stderr.contains(", 0 solved by the warm-started active set"),
        "{stderr}"
    );
    assert!(!stderr.contains(", 0 by Clarabel"), "{stderr}");
    assert!(
        stderr.contains("armrt-controller: 0 heap allocations in the answer loop"),
        "{stderr}"
    );
}
