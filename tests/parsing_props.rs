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
        m1 in prop::num::f64::ANY, m2 in prop::num::f64::ANY, g in prop::num::f64::ANY,
    ) {
        let ok = ArmParams::new(m1, m2, 1.0, 1.0, g).is_ok();
        let valid = m1.is_finite() && m1 > 0.0 && m2.is_finite() && m2 > 0.0 && g.is_finite() && g >= 0.0;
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
