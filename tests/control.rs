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
