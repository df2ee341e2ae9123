//! The seed report's scenarios: where the arm starts and where it should go.

use crate::model::{Joint, JointState};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

/// Initial state and constant reference of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scenario {
    pub name: &'static str,
    pub initial: JointState,
    pub theta_d: Joint,
}

impl Scenario {
    /// Names accepted by [`Scenario::preset`].
    pub const PRESETS: [&'static str; 2] = ["i", "ii"];

    /// The seed report's scenarios: (i) small move, (ii) large move through the other side.
    pub fn preset(name: &str) -> Option<Self> {
        let initial = JointState::at_rest(Joint::new(FRAC_PI_2, -FRAC_PI_2));
        match name {
            "i" => Some(Self {
                name: "i",
                initial,
                theta_d: Joint::new(FRAC_PI_4, -FRAC_PI_4),
            }),
            "ii" => Some(Self {
                name: "ii",
                initial,
                theta_d: Joint::new(-FRAC_PI_2, FRAC_PI_2),
            }),
            _ => None,
        }
    }
}
