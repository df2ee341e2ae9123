//! The wire layouts and names that docs/protocol.md promises to plants written in other languages.

use armrt::protocol::{
    service_name, validate_run_name, ControlCommand, Hello, StateSample, TickReport, TorqueSample,
};
use iceoryx2::prelude::ZeroCopySend;
use std::mem::{align_of, offset_of, size_of};

fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: type_name only returns the registered name.
    unsafe { <T as ZeroCopySend>::type_name() }
}

#[test]
fn state_sample_layout_matches_the_contract() {
    assert_eq!(type_name::<StateSample>(), "armrt.StateSample.v1");
    assert_eq!(
        (size_of::<StateSample>(), align_of::<StateSample>()),
        (88, 8)
    );
    let offsets = [
        offset_of!(StateSample, seq),
        offset_of!(StateSample, stamp_ns),
        offset_of!(StateSample, nominal_ns),
        offset_of!(StateSample, sim_time),
        offset_of!(StateSample, theta),
        offset_of!(StateSample, omega),
        offset_of!(StateSample, tau_applied),
        offset_of!(StateSample, flags),
        offset_of!(StateSample, reserved),
    ];
    assert_eq!(offsets, [0, 8, 16, 24, 32, 48, 64, 80, 84]);
}

#[test]
fn torque_sample_layout_matches_the_contract() {
    assert_eq!(type_name::<TorqueSample>(), "armrt.TorqueSample.v1");
    assert_eq!(
        (size_of::<TorqueSample>(), align_of::<TorqueSample>()),
        (96, 8)
    );
    let offsets = [
        offset_of!(TorqueSample, seq),
        offset_of!(TorqueSample, state_stamp_ns),
        offset_of!(TorqueSample, receive_ns),
        offset_of!(TorqueSample, stamp_ns),
        offset_of!(TorqueSample, tau),
        offset_of!(TorqueSample, v),
        offset_of!(TorqueSample, theta_d),
        offset_of!(TorqueSample, count),
        offset_of!(TorqueSample, states_skipped),
    ];
    assert_eq!(offsets, [0, 8, 16, 24, 32, 48, 64, 80, 88]);
}

#[test]
fn tick_report_layout_matches_the_contract() {
    assert_eq!(type_name::<TickReport>(), "armrt.TickReport.v1");
    assert_eq!((size_of::<TickReport>(), align_of::<TickReport>()), (72, 8));
    let offsets = [
        offset_of!(TickReport, seq),
        offset_of!(TickReport, nominal_ns),
        offset_of!(TickReport, wake_ns),
        offset_of!(TickReport, publish_ns),
        offset_of!(TickReport, torque_stamp_ns),
        offset_of!(TickReport, prev_state_stamp_ns),
        offset_of!(TickReport, tau_applied),
        offset_of!(TickReport, outcome),
        offset_of!(TickReport, flags),
    ];
    assert_eq!(offsets, [0, 8, 16, 24, 32, 40, 48, 64, 68]);
}

#[test]
fn control_and_hello_layouts_match_the_contract() {
    assert_eq!(type_name::<ControlCommand>(), "armrt.Control.v1");
    assert_eq!(
        (size_of::<ControlCommand>(), align_of::<ControlCommand>()),
        (48, 8)
    );
    assert_eq!(
        [
            offset_of!(ControlCommand, kind),
            offset_of!(ControlCommand, reserved),
            offset_of!(ControlCommand, ticks),
            offset_of!(ControlCommand, theta_d),
            offset_of!(ControlCommand, apply_at_seq),
            offset_of!(ControlCommand, start_at_ns),
        ],
        [0, 4, 8, 16, 32, 40]
    );
    assert_eq!(type_name::<Hello>(), "armrt.Hello.v1");
    assert_eq!((size_of::<Hello>(), align_of::<Hello>()), (32, 8));
    assert_eq!(
        [
            offset_of!(Hello, role),
            offset_of!(Hello, protocol_version),
            offset_of!(Hello, pid),
            offset_of!(Hello, mode),
            offset_of!(Hello, period_ns),
            offset_of!(Hello, deadline_ns),
        ],
        [0, 4, 8, 12, 16, 24]
    );
}

#[test]
fn service_names_are_scoped_by_the_run() {
    assert_eq!(service_name("demo", "state"), "armrt/demo/state");
}

#[test]
fn run_names_outside_the_safe_set_are_refused() {
    for good in ["demo", "run-2026_12", "A1"] {
        assert!(validate_run_name(good).is_ok(), "{good}");
    }
    let too_long = "x".repeat(65);
    for bad in ["", "a/b", "../up", "with space", "ü", too_long.as_str()] {
        let err = validate_run_name(bad).expect_err(bad);
        assert!(err.to_string().contains("A-Z a-z 0-9 _ -"), "{err}");
    }
}
