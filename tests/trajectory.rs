//! Reference trajectories (src/math/trajectory.rs): end points, rest at both ends, derivatives that match.

use armrt::trajectory::Trajectory;
use armrt::Joint;

fn min_jerk() -> Trajectory {
    Trajectory::MinJerk {
        from: Joint::new(1.0, -1.0),
        to: Joint::new(-0.5, 0.25),
        start: 0.5,
        duration: 2.0,
    }
}

#[test]
fn min_jerk_holds_its_end_points_at_rest_before_and_after_the_move() {
    let r = min_jerk();
    for (t, theta) in [
        (0.0, Joint::new(1.0, -1.0)),
        (0.5, Joint::new(1.0, -1.0)),
        (2.5, Joint::new(-0.5, 0.25)),
        (9.0, Joint::new(-0.5, 0.25)),
    ] {
        let p = r.at(t);
        assert!((p.theta - theta).norm() < 1e-15, "θ at {t}");
        assert_eq!(p.omega, Joint::zeros(), "θ̇ at {t}");
        assert_eq!(p.accel, Joint::zeros(), "θ̈ at {t}");
    }
    let mid = r.at(1.5);
    assert!(
        (mid.theta - Joint::new(0.25, -0.375)).norm() < 1e-15,
        "halfway at half time"
    );
}

/// Central differences of θ and θ̇ agree with θ̇ and θ̈.
fn derivatives_agree(r: &Trajectory, times: impl Iterator<Item = f64>) {
    let dt = 1e-5;
    for t in times {
        let (before, at, after) = (r.at(t - dt), r.at(t), r.at(t + dt));
        let omega = (after.theta - before.theta) / (2.0 * dt);
        let accel = (after.omega - before.omega) / (2.0 * dt);
        assert!(
            (omega - at.omega).norm() < 1e-6,
            "θ̇ at {t}: {omega} vs {}",
            at.omega
        );
        assert!(
            (accel - at.accel).norm() < 1e-5,
            "θ̈ at {t}: {accel} vs {}",
            at.accel
        );
    }
}

#[test]
fn min_jerk_velocity_and_acceleration_are_the_derivatives_of_its_position() {
    derivatives_agree(&min_jerk(), (1..40).map(|k| 0.5 + k as f64 * 0.05));
    // Another duration too: at 2 s, duration² and 2·duration coincide.
    let short = Trajectory::MinJerk {
        from: Joint::new(1.0, -1.0),
        to: Joint::new(-0.5, 0.25),
        start: 0.0,
        duration: 0.7,
    };
    derivatives_agree(&short, (1..14).map(|k| k as f64 * 0.05));
}

#[test]
fn sine_velocity_and_acceleration_are_the_derivatives_of_its_position() {
    let r = Trajectory::Sine {
        center: Joint::new(0.3, -0.2),
        amplitude: Joint::new(0.5, 0.25),
        period: 1.7,
    };
    derivatives_agree(&r, (0..50).map(|k| k as f64 * 0.1));
    assert!((r.at(1.7 / 4.0).theta - Joint::new(0.8, 0.05)).norm() < 1e-12);
}

#[test]
fn trajectories_with_a_non_positive_duration_or_period_are_refused() {
    let bad = Trajectory::MinJerk {
        from: Joint::zeros(),
        to: Joint::zeros(),
        start: 0.0,
        duration: 0.0,
    };
    assert!(bad.validate().unwrap_err().contains("duration 0 s"));
    let bad = Trajectory::Sine {
        center: Joint::zeros(),
        amplitude: Joint::zeros(),
        period: -1.0,
    };
    assert!(bad.validate().unwrap_err().contains("period -1 s"));
    assert!(min_jerk().validate().is_ok());
}

#[test]
fn only_a_step_reference_is_a_step() {
    let theta_d = Joint::new(1.0, -0.5);
    assert!(Trajectory::Step { theta_d }.is_step());
    let min_jerk = Trajectory::MinJerk {
        from: Joint::zeros(),
        to: theta_d,
        start: 0.0,
        duration: 2.0,
    };
    assert!(!min_jerk.is_step());
    let sine = Trajectory::Sine {
        center: theta_d,
        amplitude: Joint::new(0.5, 0.5),
        period: 2.0,
    };
    assert!(!sine.is_step());
}

#[test]
fn a_reference_with_any_non_finite_number_is_refused() {
    let nan = f64::NAN;
    let ok = Joint::new(0.5, -0.5);
    let with_nan = Joint::new(nan, 0.0);
    let step = Trajectory::Step { theta_d: with_nan };
    assert!(step.validate().is_err());
    assert!(Trajectory::Step { theta_d: ok }.validate().is_ok());
    let min_jerk = |from, to, start| Trajectory::MinJerk {
        from,
        to,
        start,
        duration: 2.0,
    };
    assert!(min_jerk(ok, ok, 0.0).validate().is_ok());
    assert!(min_jerk(with_nan, ok, 0.0).validate().is_err());
    assert!(min_jerk(ok, with_nan, 0.0).validate().is_err());
    assert!(min_jerk(ok, ok, nan).validate().is_err());
    let sine = |center, amplitude| Trajectory::Sine {
        center,
        amplitude,
        period: 2.0,
    };
    assert!(sine(ok, ok).validate().is_ok());
    assert!(sine(with_nan, ok).validate().is_err());
    assert!(sine(ok, with_nan).validate().is_err());
}
