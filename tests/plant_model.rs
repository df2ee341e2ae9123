//! The plant's physics beyond the nominal arm (src/math/plant_model.rs).

use armrt::plant_model::{PlantModel, SensorNoise};
use armrt::{ArmParams, Joint, JointState};

fn released() -> JointState {
    JointState::at_rest(Joint::new(
        std::f64::consts::FRAC_PI_2,
        -std::f64::consts::FRAC_PI_2,
    ))
}

#[test]
fn without_friction_the_plant_model_steps_bit_for_bit_like_the_arm() {
    let arm = ArmParams::seed();
    let model = PlantModel::ideal(arm);
    let (mut a, mut b) = (released(), released());
    let tau = Joint::new(3.0, -1.0);
    for _ in 0..1000 {
        a = model.step(&a, &tau, 1e-3);
        b = arm.step(&b, &tau, 1e-3);
    }
    assert_eq!(a, b);
}

#[test]
fn viscous_friction_only_ever_removes_energy() {
    let mut model = PlantModel::ideal(ArmParams::seed());
    model.friction = Joint::new(0.3, 0.3);
    let mut x = released();
    let mut energy = model.arm.total_energy(&x);
    for k in 0..5000 {
        x = model.step(&x, &Joint::zeros(), 1e-3);
        let now = model.arm.total_energy(&x);
        assert!(
            now <= energy + 1e-9,
            "energy rose at step {k}: {energy} → {now}"
        );
        energy = now;
    }
    assert!(energy < model.arm.total_energy(&released()) - 1.0);
}

#[test]
fn saturation_clamps_each_joint_to_its_own_limit() {
    let mut model = PlantModel::ideal(ArmParams::seed());
    assert_eq!(
        model.saturate(&Joint::new(120.0, -30.0)),
        Joint::new(120.0, -30.0)
    );
    model.torque_limit = Some(Joint::new(50.0, 20.0));
    assert_eq!(
        model.saturate(&Joint::new(120.0, -30.0)),
        Joint::new(50.0, -20.0)
    );
    assert_eq!(
        model.saturate(&Joint::new(-7.0, 19.0)),
        Joint::new(-7.0, 19.0)
    );
}

#[test]
fn sensor_noise_has_the_requested_spread_and_no_bias() {
    let mut noise = SensorNoise::new(1e-3, 1e-2, 42).expect("valid");
    let x = released();
    let n = 20_000;
    let (mut sum, mut sum_sq) = ([0.0; 2], [0.0; 2]);
    for _ in 0..n {
        let m = noise.measure(&x);
        let d = [m.theta[0] - x.theta[0], m.omega[1] - x.omega[1]];
        for i in 0..2 {
            sum[i] += d[i];
            sum_sq[i] += d[i] * d[i];
        }
    }
    for (i, sigma) in [1e-3, 1e-2].into_iter().enumerate() {
        let mean = sum[i] / n as f64;
        let std = (sum_sq[i] / n as f64 - mean * mean).sqrt();
        assert!((std / sigma - 1.0).abs() < 0.03, "σ {std} vs {sigma}");
        assert!(mean.abs() < 4.0 * sigma / (n as f64).sqrt(), "bias {mean}");
    }
}

#[test]
fn sensor_noise_refuses_negative_or_non_finite_spreads() {
    assert!(SensorNoise::new(-1.0, 0.0, 0).is_err());
    assert!(SensorNoise::new(0.0, f64::NAN, 0).is_err());
    assert!(SensorNoise::new(0.0, 0.0, 0).is_ok());
}
