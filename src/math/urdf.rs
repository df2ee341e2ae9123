//! The arm as a 3D viewer sees it: a URDF of the two-link arm and the link frames of one state (the
//! `/tf` transforms), so Foxglove's 3D panel draws the arm moving, live and from a log.
//!
//! The plane of docs/model.md (x horizontal, y up, θ1 from the vertical) is the viewer's x–z plane (z up):
//! each joint turns about +y, which takes a link's +z axis to (sin θ, 0, cos θ), so the tip is at
//! (x, 0, y) of docs/model.md. Links are massless rods along their +z axis; the point masses M1, M2 are
//! spheres at their tips, sized by mass.

/// Frame names, root first: the URDF's links and the `/tf` frames.
pub const BASE: &str = "base_link";
pub const LINK1: &str = "link1";
pub const LINK2: &str = "link2";
pub const TIP: &str = "tip";

/// The arm's geometry as the plant describes it: (l1, l2, m1, m2), m and kg.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmGeometry {
    pub l1: f64,
    pub l2: f64,
    pub m1: f64,
    pub m2: f64,
}

impl ArmGeometry {
    pub fn from_array([l1, l2, m1, m2]: [f64; 4]) -> Self {
        Self { l1, l2, m1, m2 }
    }

    /// The seed's arm (1 kg, 1 m each).
    pub fn seed() -> Self {
        let a = crate::model::ArmParams::seed();
        Self::from_array([a.l1(), a.l2(), a.m1(), a.m2()])
    }
}

/// One parent → child transform: a translation and a rotation about +y by `angle` (a joint's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub parent: &'static str,
    pub child: &'static str,
    pub translation: [f64; 3],
    /// Unit quaternion (x, y, z, w).
    pub rotation: [f64; 4],
}

fn about_y(angle: f64) -> [f64; 4] {
    let (s, c) = (angle / 2.0).sin_cos();
    [0.0, s, 0.0, c]
}

/// The three transforms of joint angles θ: base → link1 (joint 1), link1 → link2 (joint 2, at link 1's
/// tip), link2 → tip (fixed, at link 2's tip).
pub fn frames(arm: &ArmGeometry, theta: &[f64; 2]) -> [Frame; 3] {
    [
        Frame {
            parent: BASE,
            child: LINK1,
            translation: [0.0; 3],
            rotation: about_y(theta[0]),
        },
        Frame {
            parent: LINK1,
            child: LINK2,
            translation: [0.0, 0.0, arm.l1],
            rotation: about_y(theta[1]),
        },
        Frame {
            parent: LINK2,
            child: TIP,
            translation: [0.0, 0.0, arm.l2],
            rotation: [0.0, 0.0, 0.0, 1.0],
        },
    ]
}

/// A sphere's radius for a point mass: a 1 kg mass gets 0.08 m, volume proportional to mass.
fn radius(mass: f64) -> f64 {
    0.08 * mass.cbrt()
}

/// The arm's URDF: base_link, link1 and link2 joined by revolute joints `joint1` and `joint2` about +y
/// (the names of the log's `/joint_state`), and a fixed `tip` frame.
pub fn urdf(arm: &ArmGeometry) -> String {
    let rod = 0.02;
    let link = |name: &str, length: f64, mass: f64, color: &str| {
        let r = radius(mass);
        format!(
            r#"  <link name="{name}">
    <visual>
      <origin xyz="0 0 {half}" rpy="0 0 0"/>
      <geometry><cylinder radius="{rod}" length="{length}"/></geometry>
      <material name="rod"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 {length}" rpy="0 0 0"/>
      <geometry><sphere radius="{r}"/></geometry>
      <material name="{name}_mass"><color rgba="{color}"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0 {length}" rpy="0 0 0"/>
      <mass value="{mass}"/>
      <inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/>
    </inertial>
  </link>
"#,
            half = length / 2.0,
        )
    };
    let joint = |name: &str, parent: &str, child: &str, z: f64| {
        format!(
            r#"  <joint name="{name}" type="continuous">
    <parent link="{parent}"/>
    <child link="{child}"/>
    <origin xyz="0 0 {z}" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
"#
        )
    };
    let mut out = String::from(
        "<?xml version=\"1.0\"?>\n<!-- The armrt two-link arm (src/math/urdf.rs): joint angles from the vertical, \
         the plane of docs/model.md is x-z, z up. -->\n<robot name=\"armrt_two_link_arm\">\n",
    );
    out.push_str(&format!(
        r#"  <link name="{BASE}">
    <visual>
      <geometry><box size="0.1 0.1 0.04"/></geometry>
      <material name="base"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
  </link>
"#
    ));
    out.push_str(&link(LINK1, arm.l1, arm.m1, "0.85 0.33 0.1 1"));
    out.push_str(&link(LINK2, arm.l2, arm.m2, "0.1 0.45 0.85 1"));
    out.push_str(&format!("  <link name=\"{TIP}\"/>\n"));
    out.push_str(&joint("joint1", BASE, LINK1, 0.0));
    out.push_str(&joint("joint2", LINK1, LINK2, arm.l1));
    out.push_str(&format!(
        r#"  <joint name="tip_joint" type="fixed">
    <parent link="{LINK2}"/>
    <child link="{TIP}"/>
    <origin xyz="0 0 {}" rpy="0 0 0"/>
  </joint>
</robot>
"#,
        arm.l2
    ));
    out
}
