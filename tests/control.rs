//! Gain design (seed eqs 18-21) and the FL+MPC law (eqs 8, 14).

use armrt::control::{design, feedback_linearize, GainError};
use armrt::{ArmParams, Controller, Gains, Joint, JointState};
use proptest::prelude::*;
use std::f64::consts::{FRAC_1_SQRT_2, SQRT_2};

#[test]
fn seed_design_gives_k1_16_k2_4_sqrt2_and_double_root() {
    let d = design(FRAC_1_SQRT_2, 4.0).unwrap();
    assert!((d.gains.k1 - 16.0).abs() < 1e-9, "k1 = {}", d.gains.k1);
    assert!((d.gains.k3 - 16.0).abs() < 1e-9, "k3 = {}", d.gains.k3);
    assert!(
        (d.gains.k2 - 4.0 * SQRT_2).abs() < 1e-9,
        "k2 = {}",
        d.gains.k2
    );
    assert!((d.h - SQRT_2 / 4.0).abs() < 1e-9, "h = {}", d.h);
    assert!(d.rho.abs() < 1e-9, "rho = {}", d.rho);
}

#[test]
fn seed_zeta_written_as_decimal_is_accepted() {
    let typed: f64 = "0.70710678".parse().unwrap();
    let d = design(typed, 4.0).unwrap();
    assert!((d.gains.k1 - 16.0).abs() < 1e-9);
}

#[test]
fn zeta_0_7_is_an_error_not_nan() {
    let err = design(0.7, 4.0).unwrap_err();
    assert_eq!(err, GainError::ZetaTooSmall(0.7));
    assert!(err.to_string().contains("1/sqrt(2)"), "{err}");
}

#[test]
fn non_positive_or_non_finite_inputs_are_errors() {
    assert_eq!(
        design(1.0, 0.0).unwrap_err(),
        GainError::NonPositiveOmega0(0.0)
    );
    assert_eq!(
        design(1.0, -3.0).unwrap_err(),
        GainError::NonPositiveOmega0(-3.0)
    );
    assert!(matches!(
        design(f64::NAN, 4.0),
        Err(GainError::NotFinite { name: "zeta", .. })
    ));
    assert!(matches!(
        design(1.0, f64::INFINITY),
        Err(GainError::NotFinite { name: "omega0", .. })
    ));
}

#[test]
fn direct_gains_are_accepted_and_validated() {
    let seed_rounded = Gains::direct(15.99, 5.65, 15.99).unwrap();
    assert_eq!(seed_rounded.k2, 5.65);
    assert!(matches!(
        Gains::direct(16.0, 0.0, 16.0),
        Err(GainError::NonPositiveGain { name: "k2", .. })
    ));
    assert!(matches!(
        Gains::direct(f64::NAN, 1.0, 1.0),
        Err(GainError::NotFinite { name: "k1", .. })
    ));
}

#[test]
fn mpc_law_is_k3_thetad_minus_k1_theta_minus_k2_omega() {
    let gains = Gains::direct(16.0, 5.0, 15.0).unwrap();
    let s = JointState::new(Joint::new(0.5, -0.25), Joint::new(1.0, 2.0));
    let v = gains.synthetic_input(&s, &Joint::new(1.0, -1.0));
    assert_eq!(v, Joint::new(15.0 - 8.0 - 5.0, -15.0 + 4.0 - 10.0));
}

proptest! {
    #[test]
    fn design_gives_k1_omega0_squared_and_k2_two_zeta_omega0(zeta in 0.7072..5.0f64, omega0 in 0.1..200.0f64) {
        let d = design(zeta, omega0).unwrap();
        let scale = omega0 * omega0;
        prop_assert!((d.gains.k1 - scale).abs() < 1e-9 * scale, "k1 {} vs {}", d.gains.k1, scale);
        prop_assert!((d.gains.k2 - 2.0 * zeta * omega0).abs() < 1e-9 * (2.0 * zeta * omega0));
        prop_assert_eq!(d.gains.k1, d.gains.k3);
        prop_assert!(d.h > 0.0 && d.rho >= 0.0, "h {} rho {}", d.h, d.rho);
    }

    #[test]
    fn feedback_linearization_turns_the_arm_into_double_integrators(
        t in prop::array::uniform2(-4.0..4.0f64),
        w in prop::array::uniform2(-5.0..5.0f64),
        v in prop::array::uniform2(-100.0..100.0f64),
        m in prop::array::uniform2(0.2..5.0f64),
        l in prop::array::uniform2(0.2..2.0f64),
    ) {
        let arm = ArmParams::new(m[0], m[1], l[0], l[1], 9.81).unwrap();
        let s = JointState::new(Joint::from(t), Joint::from(w));
        let v = Joint::from(v);
        let tau = feedback_linearize(&arm, &s, &v);
        let acc = arm.acceleration(&s, &tau);
        prop_assert!((acc - v).amax() < 1e-9 * (1.0 + v.amax()), "acc {:?} v {:?}", acc, v);
    }
}

#[test]
fn controller_command_is_fl_of_mpc() {
    let c = Controller::seed();
    let s = JointState::new(Joint::new(0.3, 0.2), Joint::new(-0.1, 0.4));
    let theta_d = Joint::new(1.0, -1.0);
    let cmd = c.command(&s, &theta_d);
    assert_eq!(cmd.v, c.gains.synthetic_input(&s, &theta_d));
    assert_eq!(cmd.tau, feedback_linearize(&c.nominal, &s, &cmd.v));
}

#[test]
fn the_tracking_law_is_feedforward_plus_gains_on_the_position_and_velocity_errors() {
    let gains = Gains::direct(16.0, 5.0, 16.0).unwrap();
    let state = JointState::new(Joint::new(0.3, -0.2), Joint::new(1.5, -0.7));
    let reference = armrt::trajectory::RefPoint {
        theta: Joint::new(1.0, 0.5),
        omega: Joint::new(0.25, -2.0),
        accel: Joint::new(3.0, -4.0),
    };
    let v = gains.tracking_input(&state, &reference);
    // v = θ̈d + k1 (θd − θ) + k2 (θ̇d − θ̇), joint by joint.
    let expected = [
        3.0 + 16.0 * (1.0 - 0.3) + 5.0 * (0.25 - 1.5),
        -4.0 + 16.0 * (0.5 + 0.2) + 5.0 * (-2.0 + 0.7),
    ];
    for j in 0..2 {
        assert!((v[j] - expected[j]).abs() < 1e-12, "v{j} = {}", v[j]);
    }
}

#[test]
fn for_a_constant_reference_the_tracking_law_is_the_seeds_law() {
    let gains = Controller::seed().gains;
    let state = JointState::new(Joint::new(0.3, -0.2), Joint::new(1.5, -0.7));
    let theta_d = Joint::new(1.0, 0.5);
    let tracking = gains.tracking_input(&state, &armrt::trajectory::RefPoint::hold(theta_d));
    let seed = gains.synthetic_input(&state, &theta_d);
    assert!((tracking - seed).amax() < 1e-12, "{tracking} vs {seed}");
}

#[test]
fn a_zeta_at_the_edge_of_the_tolerance_below_one_over_sqrt2_is_the_critical_design() {
    let edge = FRAC_1_SQRT_2 - armrt::control::ZETA_TOLERANCE;
    let d = design(edge, 4.0).expect("within the tolerance");
    assert!((d.gains.k1 - 16.0).abs() < 1e-6, "{d:?}");
    assert!(matches!(
        design(edge - 1e-9, 4.0),
        Err(GainError::ZetaTooSmall(_))
    ));
}

#[test]
fn horizon_of_inverts_the_gain_design() {
    for (zeta, omega0) in [(FRAC_1_SQRT_2, 4.0), (0.8, 4.0), (1.0, 2.5), (1.5, 10.0)] {
        let d = design(zeta, omega0).unwrap();
        let (h, rho) = armrt::control::horizon_of(&d.gains);
        assert!(
            // At the critical ζ the discriminant is 0 up to rounding, and its square root is ~1e-7.
            (h - d.h).abs() < 1e-6 * d.h && (rho - d.rho).abs() < 1e-6,
            "ζ {zeta}, ω0 {omega0}: (h, ρ) = ({h}, {rho}), design ({}, {})",
            d.h,
            d.rho
        );
    }
}

#[test]
fn gains_below_the_critical_damping_get_the_horizon_k2_over_k1_and_no_velocity_weight() {
    // k2² < 2 k1: eq 15 has no real root.
    let gains = Gains::direct(16.0, 4.0, 16.0).unwrap();
    let (h, rho) = armrt::control::horizon_of(&gains);
    assert_eq!(h, 0.25);
    assert!(
        (rho - (2.0 / 16.0 - 0.0625) / 4.0).abs() < 1e-15,
        "ρ = {rho}"
    );
}
