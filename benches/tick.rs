//! Cost of one tick's math: one controller evaluation (MPC + FL), one RK4 plant step, and one tick of the
//! constrained MPC with its limits active at N = 1, 10 and 20: solved by Clarabel (no warm start, the
//! baseline) and by the active set warm-started from the last tick's (here: the same state's) limits.

use armrt::{ArmParams, Controller, Joint, JointState, Scenario};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn controller_command(c: &mut Criterion) {
    let controller = Controller::seed();
    let scenario = Scenario::preset("ii").expect("preset ii exists");
    let state = JointState::new(Joint::new(0.7, -0.3), Joint::new(1.2, -0.8));
    c.bench_function("controller_command_mpc_fl", |b| {
        b.iter(|| controller.command(black_box(&state), black_box(&scenario.theta_d)))
    });
}

fn plant_rk4_step(c: &mut Criterion) {
    let arm = ArmParams::seed();
    let state = JointState::new(Joint::new(0.7, -0.3), Joint::new(1.2, -0.8));
    let tau = Joint::new(12.0, -3.0);
    c.bench_function("plant_rk4_step", |b| {
        b.iter(|| arm.step(black_box(&state), black_box(&tau), black_box(1e-3)))
    });
}

/// Scenario (ii)'s first state asks for 120 N·m: with ±50 N·m the limits are active, so every call solves.
fn constrained_mpc_solve(c: &mut Criterion) {
    use armrt::law::Law;
    use armrt::trajectory::Trajectory;
    let scenario = Scenario::preset("ii").expect("preset ii exists");
    let reference = Trajectory::Step {
        theta_d: scenario.theta_d,
    };
    for n in [1, 10, 20] {
        for (name, warm) in [("solve", false), ("warm", true)] {
            let mut law = Law::constrained(
                Controller::seed(),
                n,
                Some(Joint::new(50.0, 50.0)),
                std::time::Duration::from_secs(1),
                warm,
            )
            .expect("valid horizon");
            c.bench_function(&format!("constrained_mpc_{name}_n{n}"), |b| {
                b.iter(|| law.command(black_box(&scenario.initial), &reference, 0.0))
            });
        }
    }
}

criterion_group!(
    benches,
    controller_command,
    plant_rk4_step,
    constrained_mpc_solve
);
criterion_main!(benches);
