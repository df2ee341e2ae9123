//! The arm's URDF and `/tf` frames (src/math/urdf.rs), checked with a real URDF parser (urdf-rs) against
//! docs/model.md's tip position x = L1 sin θ1 + L2 sin(θ1+θ2), y = L1 cos θ1 + L2 cos(θ1+θ2), which the
//! 3D view shows in its x–z plane (z up).

use crate::common;

use armrt::math::urdf::{frames, urdf, ArmGeometry};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use proptest::prelude::*;

/// docs/model.md's tip, in the viewer's frame.
fn model_tip(arm: &ArmGeometry, theta: [f64; 2]) -> Vector3<f64> {
    let (t1, t12) = (theta[0], theta[0] + theta[1]);
    Vector3::new(
        arm.l1 * t1.sin() + arm.l2 * t12.sin(),
        0.0,
        arm.l1 * t1.cos() + arm.l2 * t12.cos(),
    )
}

/// The tip frame's origin by the URDF's own joints: each joint's origin (xyz, rpy), then its rotation
/// about its axis by its angle, from base_link down the chain to `tip`.
fn urdf_tip(robot: &urdf_rs::Robot, theta: [f64; 2]) -> Vector3<f64> {
    let mut pose = Isometry3::identity();
    let mut link = "base_link".to_owned();
    while link != "tip" {
        let joint = robot
            .joints
            .iter()
            .find(|j| j.parent.link == link)
            .unwrap_or_else(|| panic!("no joint below {link}"));
        let [x, y, z] = *joint.origin.xyz;
        let [roll, pitch, yaw] = *joint.origin.rpy;
        let origin = Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        );
        let angle = match (joint.name.as_str(), &joint.joint_type) {
            ("joint1", urdf_rs::JointType::Continuous) => theta[0],
            ("joint2", urdf_rs::JointType::Continuous) => theta[1],
            (_, urdf_rs::JointType::Fixed) => 0.0,
            (name, other) => panic!("unexpected joint {name} of type {other:?}"),
        };
        let axis = Unit::new_normalize(Vector3::from(*joint.axis.xyz));
        let motion = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&axis, angle),
        );
        pose = pose * origin * motion;
        link = joint.child.link.clone();
    }
    pose.translation.vector
}

/// The tip by the `/tf` transforms a state is logged with.
fn tf_tip(arm: &ArmGeometry, theta: [f64; 2]) -> Vector3<f64> {
    let pose = frames(arm, &theta)
        .iter()
        .fold(Isometry3::identity(), |pose, f| {
            let [qx, qy, qz, qw] = f.rotation;
            let rotation =
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz));
            let [x, y, z] = f.translation;
            pose * Isometry3::from_parts(Translation3::new(x, y, z), rotation)
        });
    pose.translation.vector
}

fn close(a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
    (a - b).norm() <= 1e-12 * (1.0 + b.norm())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn the_urdfs_forward_kinematics_put_the_tip_where_the_model_does(
        l1 in 0.1f64..3.0, l2 in 0.1f64..3.0, m1 in 0.1f64..10.0, m2 in 0.1f64..10.0,
        t1 in -10.0f64..10.0, t2 in -10.0f64..10.0,
    ) {
        let arm = ArmGeometry { l1, l2, m1, m2 };
        let robot = urdf_rs::read_from_string(&urdf(&arm)).expect("the URDF parses");
        let expected = model_tip(&arm, [t1, t2]);
        let tip = urdf_tip(&robot, [t1, t2]);
        prop_assert!(close(&tip, &expected), "URDF tip {tip:?}, model {expected:?}");
    }

    #[test]
    fn the_tf_frames_put_the_tip_where_the_model_does(
        l1 in 0.1f64..3.0, l2 in 0.1f64..3.0, t1 in -10.0f64..10.0, t2 in -10.0f64..10.0,
    ) {
        let arm = ArmGeometry { l1, l2, m1: 1.0, m2: 1.0 };
        let expected = model_tip(&arm, [t1, t2]);
        let tip = tf_tip(&arm, [t1, t2]);
        prop_assert!(close(&tip, &expected), "/tf tip {tip:?}, model {expected:?}");
    }
}

#[test]
fn the_point_masses_are_spheres_at_the_link_tips_with_the_arms_masses() {
    let arm = ArmGeometry {
        l1: 0.7,
        l2: 1.3,
        m1: 2.0,
        m2: 0.5,
    };
    let robot = urdf_rs::read_from_string(&urdf(&arm)).expect("parses");
    for (name, length, mass) in [("link1", arm.l1, arm.m1), ("link2", arm.l2, arm.m2)] {
        let link = robot.links.iter().find(|l| l.name == name).expect("link");
        let sphere = link
            .visual
            .iter()
            .find(|v| matches!(v.geometry, urdf_rs::Geometry::Sphere { .. }))
            .expect("a sphere for the point mass");
        assert_eq!(*sphere.origin.xyz, [0.0, 0.0, length]);
        assert_eq!(link.inertial.mass.value, mass);
        assert_eq!(*link.inertial.origin.xyz, [0.0, 0.0, length]);
    }
}

#[test]
fn docs_urdf_is_the_seed_arms() {
    let shipped = std::fs::read_to_string(common::repo_root().join("docs/two_link_arm.urdf"))
        .expect("docs/two_link_arm.urdf");
    assert_eq!(
        shipped,
        urdf(&ArmGeometry::seed()),
        "regenerate it: cargo run --release --example urdf > docs/two_link_arm.urdf"
    );
}
