//! Prints the arm's URDF (src/math/urdf.rs): the seed arm by default, or `l1 l2 m1 m2`.
//!   cargo run --release --example urdf > docs/two_link_arm.urdf
use armrt::math::urdf::{urdf, ArmGeometry};

fn main() -> std::process::ExitCode {
    let values: Vec<f64> = match std::env::args().skip(1).map(|a| a.parse()).collect() {
        Ok(values) => values,
        Err(e) => {
            eprintln!("urdf: {e}: give l1 l2 m1 m2 in m and kg, or nothing for the seed arm");
            return std::process::ExitCode::from(2);
        }
    };
    let arm = match <[f64; 4]>::try_from(values) {
        Ok(arm) if arm.iter().all(|v| v.is_finite() && *v > 0.0) => ArmGeometry::from_array(arm),
        Ok(_) => {
            eprintln!("urdf: l1 l2 m1 m2 must be positive numbers");
            return std::process::ExitCode::from(2);
        }
        Err(v) if v.is_empty() => ArmGeometry::seed(),
        Err(_) => {
            eprintln!("urdf: give l1 l2 m1 m2 in m and kg, or nothing for the seed arm");
            return std::process::ExitCode::from(2);
        }
    };
    print!("{}", urdf(&arm));
    std::process::ExitCode::SUCCESS
}
