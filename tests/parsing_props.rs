//! Property tests: argument parsing and sample validation never panic and accept exactly what they should.

use armrt::cli::parse_pair;
use armrt::{ArmParams, Joint, JointState};
use proptest::prelude::*;

proptest! {
    #[test]
    fn parse_pair_never_panics_on_any_text(text in ".{0,40}") {
        let _ = parse_pair(&text);
    }

    #[test]
    fn parse_pair_reads_back_any_finite_pair(a in -1e6..1e6f64, b in -1e6..1e6f64) {
        prop_assert_eq!(parse_pair(&format!("{a},{b}")), Ok([a, b]));
    }

    #[test]
    fn arm_parameters_are_accepted_exactly_when_finite_and_in_range(
        m1 in prop_oneof![prop::num::f64::ANY, 1e-7..2e6f64],
        m2 in prop_oneof![prop::num::f64::ANY, 1e-7..2e6f64],
        g in prop_oneof![prop::num::f64::ANY, -10.0..2e3f64],
    ) {
        let ok = ArmParams::new(m1, m2, 1.0, 1.0, g).is_ok();
        // Masses in 1e-6 … 1e6 kg, gravity in 0 … 1000 m/s² (src/math/model.rs).
        let mass = |m: f64| (1e-6..=1e6).contains(&m);
        let valid = mass(m1) && mass(m2) && (0.0..=1e3).contains(&g);
        prop_assert_eq!(ok, valid);
    }

    #[test]
    fn a_state_with_any_non_finite_value_is_not_finite(
        values in prop::array::uniform4(prop::num::f64::ANY),
    ) {
        let s = JointState::new(Joint::new(values[0], values[1]), Joint::new(values[2], values[3]));
        prop_assert_eq!(s.is_finite(), values.iter().all(|v| v.is_finite()));
    }
}

#[derive(Debug, clap::Parser)]
struct ToyArgs {
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    rate: f64,
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    theta0: Option<[f64; 2]>,
    #[arg(long)]
    mlock: bool,
    #[arg(long)]
    config: Option<std::path::PathBuf>,
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn config_parsing_never_panics_on_any_file(text in "(\\[plant\\]\n)?([a-z0-9_ =\\[\\],.\"-]{0,30}\n){0,6}") {
        let dir = std::env::temp_dir().join(format!("armrt-prop-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("cfg.toml");
        std::fs::write(&path, &text).expect("write");
        let argv: Vec<std::ffi::OsString> = vec!["toy".into(), "--config".into(), path.into_os_string()];
        // Any outcome is fine except a panic: Ok, a config error, or a clap error.
        let _ = armrt::cli::config::parse_from::<ToyArgs>("plant", &argv);
    }

    #[test]
    fn a_config_value_means_what_the_same_option_means(rate in -1e6..1e6f64, a in -10.0..10.0f64, b in -10.0..10.0f64) {
        let dir = std::env::temp_dir().join(format!("armrt-prop2-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("cfg.toml");
        std::fs::write(&path, format!("[plant]\nrate = {rate:?}\ntheta0 = [{a:?}, {b:?}]\nmlock = true\n")).expect("write");
        let argv: Vec<std::ffi::OsString> = vec!["toy".into(), "--config".into(), path.into_os_string()];
        let Ok((parsed, _)) = armrt::cli::config::parse_from::<ToyArgs>("plant", &argv) else {
            return Err(TestCaseError::fail("a valid config was refused"));
        };
        prop_assert_eq!(parsed.rate, rate);
        prop_assert_eq!(parsed.theta0, Some([a, b]));
        prop_assert!(parsed.mlock);
    }
}
