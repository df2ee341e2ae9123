//! The arm model: the physics follows from the seed's energies, not from its printed C and G.

use armrt::model::{rk4_step, solve_spd};
use armrt::{ArmParams, Joint, JointState, ParamError};
use proptest::prelude::*;
use std::f64::consts::FRAC_PI_2;

const DT: f64 = 1e-3;
const STEPS_5S: usize = 5000;

fn released_from_horizontal() -> JointState {
    JointState::at_rest(Joint::new(FRAC_PI_2, -FRAC_PI_2))
}

/// Largest |E(t) + U(t) − E(0) − U(0)| over the run, for a given acceleration function.
fn max_energy_drift<F: Fn(&JointState) -> Joint>(arm: &ArmParams, accel: F) -> f64 {
    let mut state = released_from_horizontal();
    let e0 = arm.total_energy(&state);
    let mut worst: f64 = 0.0;
    for _ in 0..STEPS_5S {
        state = rk4_step(&state, DT, &accel);
        worst = worst.max((arm.total_energy(&state) - e0).abs());
    }
    worst
}

/// The seed report's printed Coriolis vector: [−h(2θ̇1θ̇2 + θ̇1²), −h θ̇1θ̇2].
fn seed_printed_coriolis(arm: &ArmParams, s: &JointState) -> Joint {
    let h = arm.m2() * arm.l1() * arm.l2() * s.theta[1].sin();
    Joint::new(
        -h * (2.0 * s.omega[0] * s.omega[1] + s.omega[0] * s.omega[0]),
        -h * s.omega[0] * s.omega[1],
    )
}

#[test]
fn unforced_arm_conserves_total_energy_over_5_s() {
    let arm = ArmParams::seed();
    let drift = max_energy_drift(&arm, |s| arm.acceleration(s, &Joint::zeros()));
    assert!(drift < 1e-6, "energy drift {drift:e} J");
}

#[test]
fn unforced_arm_actually_moves_so_conservation_is_not_trivial() {
    let arm = ArmParams::seed();
    let mut state = released_from_horizontal();
    for _ in 0..1000 {
        state = arm.step(&state, &Joint::zeros(), DT);
    }
    let ke = arm.kinetic_energy(&state);
    assert!(
        ke > 1.0,
        "after 1 s of free fall the kinetic energy is {ke} J"
    );
}

#[test]
fn seed_printed_coriolis_vector_breaks_energy_conservation() {
    let arm = ArmParams::seed();
    let drift = max_energy_drift(&arm, |s| {
        let rhs = -seed_printed_coriolis(&arm, s) - arm.gravity(&s.theta);
        solve_spd(&arm.inertia(&s.theta), &rhs)
    });
    assert!(drift > 1e-3, "the seed's C conserved energy to {drift:e} J");
}

#[test]
fn seed_printed_gravity_without_sin_theta1_breaks_energy_conservation() {
    let arm = ArmParams::seed();
    let drift = max_energy_drift(&arm, |s| {
        let s12 = (s.theta[0] + s.theta[1]).sin();
        let g = arm.g();
        let gravity = Joint::new(
            -(arm.m1() + arm.m2()) * g * arm.l1() - arm.m2() * g * s12,
            -arm.m2() * g * s12,
        );
        let rhs = -arm.coriolis(&s.theta, &s.omega) - gravity;
        solve_spd(&arm.inertia(&s.theta), &rhs)
    });
    assert!(
        drift > 1e-3,
        "the appendix's G conserved energy to {drift:e} J"
    );
}

#[test]
fn gravity_is_the_gradient_of_potential_energy() {
    let arm = ArmParams::new(1.3, 0.7, 0.9, 1.1, 9.81).unwrap();
    let theta = Joint::new(0.4, -1.1);
    let eps = 1e-6;
    for j in 0..2 {
        let mut up = theta;
        let mut down = theta;
        up[j] += eps;
        down[j] -= eps;
        let numeric = (arm.potential_energy(&up) - arm.potential_energy(&down)) / (2.0 * eps);
        assert!((numeric - arm.gravity(&theta)[j]).abs() < 1e-6, "joint {j}");
    }
}

#[test]
fn kinetic_energy_matches_seed_eq_2() {
    let arm = ArmParams::new(1.3, 0.7, 0.9, 1.1, 9.81).unwrap();
    let s = JointState::new(Joint::new(0.4, -1.1), Joint::new(0.8, -2.0));
    let (m1, m2, l1, l2) = (arm.m1(), arm.m2(), arm.l1(), arm.l2());
    let (w1, w2) = (s.omega[0], s.omega[1]);
    let eq2 = 0.5 * (m1 + m2) * l1 * l1 * w1 * w1
        + 0.5 * m2 * l2 * l2 * w1 * w1
        + m2 * l2 * l2 * w1 * w2
        + 0.5 * m2 * l2 * l2 * w2 * w2
        + m2 * l1 * l2 * (w1 * w2 + w1 * w1) * s.theta[1].cos();
    assert!((arm.kinetic_energy(&s) - eq2).abs() < 1e-12);
}

#[test]
fn invalid_parameters_are_refused_naming_field_and_value() {
    let cases = [
        (ArmParams::new(0.0, 1.0, 1.0, 1.0, 9.81), "m1 = 0"),
        (ArmParams::new(1.0, -2.0, 1.0, 1.0, 9.81), "m2 = -2"),
        (ArmParams::new(1.0, 1.0, f64::NAN, 1.0, 9.81), "l1 = NaN"),
        (
            ArmParams::new(1.0, 1.0, 1.0, f64::INFINITY, 9.81),
            "l2 = inf",
        ),
        (ArmParams::new(1.0, 1.0, 1.0, 1.0, -1.0), "g = -1"),
    ];
    for (result, needle) in cases {
        let err = result.expect_err(needle);
        assert!(
            err.to_string().contains(needle),
            "{err} should contain {needle}"
        );
    }
    assert!(matches!(
        ArmParams::new(1.0, 1.0, 1.0, 1.0, -1.0),
        Err(ParamError::Negative { field: "g", .. })
    ));
    assert!(
        ArmParams::new(1.0, 1.0, 1.0, 1.0, 0.0).is_ok(),
        "zero gravity is a valid arm"
    );
}

fn arms() -> impl Strategy<Value = ArmParams> {
    (0.1..10.0, 0.1..10.0, 0.1..3.0, 0.1..3.0, 0.0..20.0)
        .prop_map(|(m1, m2, l1, l2, g)| ArmParams::new(m1, m2, l1, l2, g).unwrap())
}

proptest! {
    #[test]
    fn inertia_is_symmetric_positive_definite(arm in arms(), t1 in -10.0..10.0f64, t2 in -10.0..10.0f64) {
        let m = arm.inertia(&Joint::new(t1, t2));
        prop_assert_eq!(m[(0, 1)], m[(1, 0)]);
        prop_assert!(m[(0, 0)] > 0.0);
        let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
        prop_assert!(det > 0.0, "det = {}", det);
        let eig = m.symmetric_eigenvalues();
        prop_assert!(eig.iter().all(|&l| l > 0.0), "eigenvalues {:?}", eig);
    }

    #[test]
    fn forward_dynamics_solves_the_equation_of_motion(
        arm in arms(),
        t in prop::array::uniform2(-4.0..4.0f64),
        w in prop::array::uniform2(-5.0..5.0f64),
        tau in prop::array::uniform2(-50.0..50.0f64),
    ) {
        let s = JointState::new(Joint::from(t), Joint::from(w));
        let tau = Joint::from(tau);
        let acc = arm.acceleration(&s, &tau);
        let lhs = arm.inertia(&s.theta) * acc + arm.coriolis(&s.theta, &s.omega) + arm.gravity(&s.theta);
        prop_assert!((lhs - tau).norm() < 1e-8 * (1.0 + tau.norm()));
    }
}

#[test]
fn the_parameters_read_back_as_given() {
    let arm = ArmParams::new(1.5, 0.75, 1.25, 0.5, 3.7).unwrap();
    assert_eq!(
        (arm.m1(), arm.m2(), arm.l1(), arm.l2(), arm.g()),
        (1.5, 0.75, 1.25, 0.5, 3.7)
    );
}

/// C(θ, θ̇) from the Christoffel symbols of M(θ) alone: C_i = Σ_jk ½ (∂M_ij/∂θ_k + ∂M_ik/∂θ_j − ∂M_jk/∂θ_i)
/// θ̇_j θ̇_k, with ∂M/∂θ by central differences. Independent of the closed form in src/math/model.rs.
fn christoffel_coriolis(arm: &ArmParams, theta: &Joint, omega: &Joint) -> Joint {
    let eps = 1e-6;
    let dm = |k: usize| {
        let mut plus = *theta;
        let mut minus = *theta;
        plus[k] += eps;
        minus[k] -= eps;
        (arm.inertia(&plus) - arm.inertia(&minus)) / (2.0 * eps)
    };
    let d = [dm(0), dm(1)];
    let mut c = Joint::zeros();
    for i in 0..2 {
        for j in 0..2 {
            for k in 0..2 {
                let gamma = 0.5 * (d[k][(i, j)] + d[j][(i, k)] - d[i][(j, k)]);
                c[i] += gamma * omega[j] * omega[k];
            }
        }
    }
    c
}

#[test]
fn the_coriolis_torques_are_those_of_the_inertia_matrix_christoffel_symbols() {
    let arm = ArmParams::new(1.3, 0.7, 1.1, 0.9, 9.81).unwrap();
    for (theta, omega) in [
        (Joint::new(0.3, 0.8), Joint::new(1.7, -0.6)),
        (Joint::new(-1.2, 2.1), Joint::new(-0.4, 2.5)),
        (Joint::new(2.0, -0.5), Joint::new(3.0, 0.2)),
    ] {
        let closed = arm.coriolis(&theta, &omega);
        let reference = christoffel_coriolis(&arm, &theta, &omega);
        assert!(
            (closed - reference).amax() < 1e-6,
            "θ {theta:?} θ̇ {omega:?}: {closed:?} vs {reference:?}"
        );
    }
}
