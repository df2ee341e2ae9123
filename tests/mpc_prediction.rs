//! An independent check of the constrained MPC's N-step prediction (src/math/mpc.rs) for N > 1.
//!
//! The law builds its QP from prediction matrices A, B and a free response; here the same plan is instead
//! simulated move by move on the double integrators θ̈ = v that feedback linearization leaves (with M, C, G
//! frozen at the current state, as the law's prediction assumes), and the seed's cost
//! J = Σ_joints Σ_{i=1..N} (θd − θ_i)² + ρ (θ̇d − θ̇_i)² is summed from the simulated states. That code shares
//! nothing with the law's but the arm model.

use armrt::control::horizon_of;
use armrt::mpc::{ConstrainedMpc, Solve};
use armrt::trajectory::Trajectory;
use armrt::{ArmParams, Controller, Joint, JointState, Scenario};
use std::time::Duration;

/// Scenario (ii)'s start (τ1 = −120 N·m unconstrained), a little into the motion so that θ̇ ≠ 0.
fn state() -> (JointState, Joint) {
    let s = Scenario::preset("ii").expect("preset");
    let mut initial = s.initial;
    initial.omega = Joint::new(0.8, -0.5);
    (initial, s.theta_d)
}

fn mpc(n: usize, limit: Option<Joint>) -> (ConstrainedMpc, f64) {
    let gains = Controller::seed().gains;
    let (delta, rho) = horizon_of(&gains);
    let law = ConstrainedMpc::new(n, delta, rho, limit, Duration::from_secs(5)).expect("valid");
    (law, rho)
}

/// The law's command for `x` at t = 0 (its plan is then `law.plan()`).
fn first_tick(law: &mut ConstrainedMpc, x: &JointState, reference: &Trajectory) -> Solve {
    let gains = Controller::seed().gains;
    law.command(&ArmParams::seed(), &gains, x, reference, 0.0).1
}

/// J of a torque plan (τ of move i at [2i], [2i+1]) against a constant θd, by simulating each move for δ.
fn simulated_cost(state: &JointState, theta_d: &Joint, plan: &[f64], delta: f64, rho: f64) -> f64 {
    let targets = vec![(*theta_d, Joint::zeros()); plan.len() / 2];
    simulated_cost_against(state, &targets, plan, delta, rho)
}

/// Deterministic pseudo-random numbers in [−1, 1).
fn noise(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    (*seed >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

#[test]
fn the_qps_cost_is_the_simulated_cost_of_any_plan_up_to_a_constant() {
    let (x, theta_d) = state();
    let reference = Trajectory::Step { theta_d };
    for n in [2, 5, 10] {
        let (mut law, rho) = mpc(n, None);
        let delta = law.delta();
        let mut seed = n as u64;
        let mut offsets = Vec::new();
        for _ in 0..20 {
            let plan: Vec<f64> = (0..2 * n).map(|_| 80.0 * noise(&mut seed)).collect();
            let qp = law.plan_cost(&ArmParams::seed(), &x, &reference, 0.0, &plan);
            offsets.push((simulated_cost(&x, &theta_d, &plan, delta, rho) - qp, qp));
        }
        let (first, _) = offsets[0];
        for (offset, qp) in &offsets {
            assert!(
                (offset - first).abs() <= 1e-9 * qp.abs().max(1.0),
                "N = {n}: J − QP cost is {offset} here and {first} for another plan"
            );
        }
    }
}

#[test]
fn without_active_limits_the_plan_minimizes_the_simulated_cost() {
    let (x, theta_d) = state();
    let reference = Trajectory::Step { theta_d };
    let (mut law, rho) = mpc(5, None);
    let delta = law.delta();
    let solve = first_tick(&mut law, &x, &reference);
    assert_eq!(solve, Solve::Unconstrained);
    let plan = law.plan().to_vec();
    let best = simulated_cost(&x, &theta_d, &plan, delta, rho);
    // A quadratic at its minimum: every step along a coordinate, either way, costs more.
    for k in 0..plan.len() {
        for step in [-1e-3, 1e-3] {
            let mut other = plan.clone();
            other[k] += step;
            let cost = simulated_cost(&x, &theta_d, &other, delta, rho);
            assert!(
                cost > best,
                "moving τ[{k}] by {step} lowers J: {cost} < {best}"
            );
        }
    }
}

#[test]
fn with_active_limits_no_feasible_plan_has_a_lower_simulated_cost() {
    let (x, theta_d) = state();
    let reference = Trajectory::Step { theta_d };
    let limit = 50.0;
    for n in [2, 3, 5] {
        let (mut law, rho) = mpc(n, Some(Joint::new(limit, limit)));
        let delta = law.delta();
        let solve = first_tick(&mut law, &x, &reference);
        assert!(
            matches!(solve, Solve::ActiveSet { .. } | Solve::Clarabel { .. }),
            "N = {n}: the limits are active ({solve:?})"
        );
        let plan = law.plan().to_vec();
        assert!(plan.iter().all(|t| t.abs() <= limit + 1e-9), "{plan:?}");
        assert!(
            plan.iter().any(|t| (t.abs() - limit).abs() < 1e-9),
            "N = {n}: some move is on its limit: {plan:?}"
        );
        let best = simulated_cost(&x, &theta_d, &plan, delta, rho);
        let clamp = |t: f64| t.clamp(-limit, limit);
        // Every feasible step along one coordinate (KKT: no feasible descent direction) …
        for k in 0..plan.len() {
            for step in [-1e-2, 1e-2] {
                let mut other = plan.clone();
                other[k] = clamp(other[k] + step);
                let cost = simulated_cost(&x, &theta_d, &other, delta, rho);
                assert!(
                    cost >= best - 1e-9 * best,
                    "N = {n}: τ[{k}] {step:+} lowers J: {cost} < {best}"
                );
            }
        }
        // … and random feasible plans nearby and far away.
        let mut seed = 7 + n as u64;
        for scale in [0.1, 1.0, 10.0, 100.0] {
            for _ in 0..200 {
                let other: Vec<f64> = plan
                    .iter()
                    .map(|t| clamp(t + scale * noise(&mut seed)))
                    .collect();
                let cost = simulated_cost(&x, &theta_d, &other, delta, rho);
                assert!(
                    cost >= best - 1e-9 * best,
                    "N = {n}: a feasible plan {scale} N·m away has J = {cost} < {best}"
                );
            }
        }
    }
}

#[test]
fn the_laws_accessors_report_its_construction() {
    let limit = Joint::new(50.0, 20.0);
    let (mut law, _) = mpc(7, Some(limit));
    assert_eq!(law.horizon(), 7);
    assert_eq!(law.limit(), Some(limit));
    assert!(law.warm_start());
    law.set_warm_start(false);
    assert!(!law.warm_start());
    assert_eq!(mpc(3, None).0.limit(), None);
}

/// J of a torque plan against explicit targets (θ_i, θ̇_i), i = 1 … N, by simulating each move.
fn simulated_cost_against(
    state: &JointState,
    targets: &[(Joint, Joint)],
    plan: &[f64],
    delta: f64,
    rho: f64,
) -> f64 {
    let arm = ArmParams::seed();
    let inertia = arm.inertia(&state.theta);
    let bias = arm.coriolis(&state.theta, &state.omega) + arm.gravity(&state.theta);
    let m_inv = inertia.try_inverse().expect("M is invertible");
    let (mut theta, mut omega) = (state.theta, state.omega);
    let mut cost = 0.0;
    for (move_i, (theta_d, omega_d)) in plan.chunks(2).zip(targets) {
        let v = m_inv * (Joint::new(move_i[0], move_i[1]) - bias);
        theta += omega * delta + v * (0.5 * delta * delta);
        omega += v * delta;
        for j in 0..2 {
            cost += (theta_d[j] - theta[j]).powi(2) + rho * (omega_d[j] - omega[j]).powi(2);
        }
    }
    cost
}

#[test]
fn on_a_moving_reference_the_qps_cost_is_that_of_the_reference_its_feedforward_predicts() {
    // The law's model of a moving reference over its horizon: from θd(t), θ̇d(t), driven by the reference's
    // acceleration at each move's start, θ̈d(t + iδ), held for δ (the feedforward of move i). Against those
    // targets the QP's cost is the simulated cost up to a constant, for any plan.
    let sine = Trajectory::Sine {
        center: Joint::new(0.3, -0.2),
        amplitude: Joint::new(0.5, 0.25),
        period: 4.0,
    };
    let x = JointState::new(Joint::new(0.1, 0.2), Joint::new(-0.3, 0.4));
    for (n, t) in [(3, 0.0), (5, 0.7), (8, 1.9)] {
        let (mut law, rho) = mpc(n, None);
        let delta = law.delta();
        let now = sine.at(t);
        let (mut theta_d, mut omega_d) = (now.theta, now.omega);
        let targets: Vec<(Joint, Joint)> = (0..n)
            .map(|i| {
                let accel = sine.at(t + i as f64 * delta).accel;
                theta_d += omega_d * delta + accel * (0.5 * delta * delta);
                omega_d += accel * delta;
                (theta_d, omega_d)
            })
            .collect();
        let mut seed = 11 + n as u64;
        let mut offsets = Vec::new();
        for _ in 0..20 {
            let plan: Vec<f64> = (0..2 * n).map(|_| 80.0 * noise(&mut seed)).collect();
            let qp = law.plan_cost(&ArmParams::seed(), &x, &sine, t, &plan);
            let simulated = simulated_cost_against(&x, &targets, &plan, delta, rho);
            offsets.push((simulated - qp, qp));
        }
        let (first, _) = offsets[0];
        for (offset, qp) in &offsets {
            assert!(
                (offset - first).abs() <= 1e-9 * qp.abs().max(1.0),
                "N = {n}, t = {t}: J − QP cost is {offset} here and {first} for another plan"
            );
        }
    }
}

/// The law with `budget` on scenario (ii)'s start (limits active when `limit` is given).
fn law_with(n: usize, limit: Option<Joint>, budget: Duration, warm: bool) -> ConstrainedMpc {
    let gains = Controller::seed().gains;
    let (delta, rho) = horizon_of(&gains);
    let mut law = ConstrainedMpc::new(n, delta, rho, limit, budget).expect("valid");
    law.set_warm_start(warm);
    law
}

#[test]
fn every_path_counts_its_ticks_and_its_v_realizes_its_torque() {
    let (x, theta_d) = state();
    let reference = Trajectory::Step { theta_d };
    let arm = ArmParams::seed();
    let bias = arm.coriolis(&x.theta, &x.omega) + arm.gravity(&x.theta);
    let limit = Some(Joint::new(50.0, 50.0));
    let long = Duration::from_secs(5);
    type Count = fn(&armrt::mpc::MpcStats) -> u64;
    let cases: [(&str, ConstrainedMpc, Count); 4] = [
        ("unconstrained", law_with(5, None, long, true), |s| {
            s.unconstrained
        }),
        ("active set", law_with(5, limit, long, true), |s| {
            s.active_set
        }),
        ("Clarabel", law_with(5, limit, long, false), |s| s.clarabel),
        (
            "fallback",
            law_with(5, limit, Duration::from_nanos(1), true),
            |s| s.fallbacks,
        ),
    ];
    for (path, mut law, count) in cases {
        for tick in 1..=2u64 {
            let gains = Controller::seed().gains;
            let (command, solve) = law.command(&arm, &gains, &x, &reference, 0.0);
            let expected = match path {
                "unconstrained" => matches!(solve, Solve::Unconstrained),
                "active set" => matches!(solve, Solve::ActiveSet { .. }),
                "Clarabel" => matches!(solve, Solve::Clarabel { .. }),
                _ => matches!(solve, Solve::Fallback),
            };
            assert!(expected, "{path}: {solve:?}");
            let stats = law.stats;
            assert_eq!(count(&stats), tick, "{path}: {stats:?}");
            let total = stats.unconstrained + stats.active_set + stats.clarabel + stats.fallbacks;
            assert_eq!(total, tick, "{path}: only its own counter moves: {stats:?}");
            // τ = M v + n: the v the command reports is the one its torque realizes.
            let tau = arm.inertia(&x.theta) * command.v + bias;
            assert!(
                (tau - command.tau).amax() < 1e-9 * command.tau.amax().max(1.0),
                "{path}: M v + n = {tau:?}, τ = {:?}",
                command.tau
            );
        }
        if path == "Clarabel" {
            assert!(
                law.stats.max_iterations > 0,
                "Clarabel's iterations are kept"
            );
        }
    }
}

/// Iterations of the first warm solve on scenario (ii)'s start, and of the next one after a Clarabel tick.
fn warm_iterations(n: usize) -> (Solve, Solve) {
    let (x, theta_d) = state();
    let reference = Trajectory::Step { theta_d };
    let (arm, gains) = (ArmParams::seed(), Controller::seed().gains);
    let limit = Some(Joint::new(50.0, 50.0));
    let mut fresh = law_with(n, limit, Duration::from_secs(5), true);
    let (_, first) = fresh.command(&arm, &gains, &x, &reference, 0.0);
    let mut cold = law_with(n, limit, Duration::from_secs(5), false);
    let _ = cold.command(&arm, &gains, &x, &reference, 0.0);
    cold.set_warm_start(true);
    let (_, after_clarabel) = cold.command(&arm, &gains, &x, &reference, 0.0);
    (first, after_clarabel)
}

#[test]
fn the_warm_starts_first_guesses_need_no_more_iterations_than_measured() {
    // The active set is guessed from the moves the unconstrained plan pushes past a limit, and after a
    // Clarabel tick from the moves Clarabel left on a limit. The answer is exact from any guess (the other
    // tests here check it); the guesses decide the cost. On scenario (ii)'s first state the solves took
    // 1, 3 and 4 iterations at N = 1, 3 and 5, either way (measured 2026-12-15): a worse guess needs more.
    for (n, first_at_most, after_clarabel_at_most) in [(1, 1, 1), (3, 3, 3), (5, 4, 4)] {
        let (first, after) = warm_iterations(n);
        let iterations = |s: Solve| match s {
            Solve::ActiveSet { iterations } => iterations,
            other => panic!("N = {n}: {other:?}"),
        };
        assert!(
            iterations(first) <= first_at_most,
            "N = {n}: first {first:?}"
        );
        assert!(
            iterations(after) <= after_clarabel_at_most,
            "N = {n}: after Clarabel {after:?}"
        );
    }
}

#[test]
fn the_longest_horizon_is_solved_warm_with_its_limits_kept() {
    let (x, theta_d) = state();
    let reference = Trajectory::Step { theta_d };
    let mut law = law_with(
        armrt::mpc::MAX_HORIZON,
        Some(Joint::new(50.0, 50.0)),
        Duration::from_secs(5),
        true,
    );
    let gains = Controller::seed().gains;
    let (command, solve) = law.command(&ArmParams::seed(), &gains, &x, &reference, 0.0);
    assert!(
        matches!(solve, Solve::ActiveSet { .. } | Solve::Clarabel { .. }),
        "{solve:?}"
    );
    assert_eq!(law.plan().len(), 2 * armrt::mpc::MAX_HORIZON);
    assert!(command.tau.amax() <= 50.0 + 1e-9, "{:?}", command.tau);
}
