//! Cost of one tick's math: one controller evaluation (MPC + FL) and one RK4 plant step.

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

criterion_group!(benches, controller_command, plant_rk4_step);
criterion_main!(benches);
