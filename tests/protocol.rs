//! The wire layouts and names that docs/protocol.md promises to plants written in other languages.

use crate::common;

use armrt::protocol::{
    service_name, topic_qos, validate_run_name, ControlCommand, ControllerStats, Hello,
    LoggerProgress, PeerInfo, StateSample, TickReport, TorqueOutcome, TorqueSample, CONTROL_BUFFER,
    CONTROL_GAINS, CONTROL_RESUME, CONTROL_SETPOINT, CONTROL_START, CONTROL_STOP, FLAG_LAST,
    FLAG_SAFE_MODE, FLAG_TORQUE_ARRIVAL, LOCKSTEP_LOGGER_LEAD, MODE_LOCKSTEP, MODE_REALTIME,
    ROLE_CONTROLLER, ROLE_PLANT, TOPIC_CONTROL, TOPIC_CONTROLLER_STATS, TOPIC_HELLO, TOPIC_INFO,
    TOPIC_LOGGED, TOPIC_STATE, TOPIC_TICK, TOPIC_TORQUE,
};
use iceoryx2::prelude::ZeroCopySend;
use std::collections::BTreeMap;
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
    assert_eq!(type_name::<TickReport>(), "armrt.TickReport.v2");
    assert_eq!((size_of::<TickReport>(), align_of::<TickReport>()), (80, 8));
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
        offset_of!(TickReport, torque_receive_ns),
    ];
    assert_eq!(offsets, [0, 8, 16, 24, 32, 40, 48, 64, 68, 72]);
}

#[test]
fn control_and_hello_layouts_match_the_contract() {
    assert_eq!(type_name::<ControlCommand>(), "armrt.Control.v2");
    assert_eq!(
        (size_of::<ControlCommand>(), align_of::<ControlCommand>()),
        (72, 8)
    );
    assert_eq!(
        [
            offset_of!(ControlCommand, kind),
            offset_of!(ControlCommand, start_delay_us),
            offset_of!(ControlCommand, ticks),
            offset_of!(ControlCommand, theta_d),
            offset_of!(ControlCommand, apply_at_seq),
            offset_of!(ControlCommand, start_at_ns),
            offset_of!(ControlCommand, gains),
        ],
        [0, 4, 8, 16, 32, 40, 48]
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
fn peer_info_layout_matches_the_contract() {
    assert_eq!(type_name::<PeerInfo>(), "armrt.PeerInfo.v2");
    assert_eq!((size_of::<PeerInfo>(), align_of::<PeerInfo>()), (296, 8));
    assert_eq!(
        [
            offset_of!(PeerInfo, role),
            offset_of!(PeerInfo, len),
            offset_of!(PeerInfo, capabilities),
            offset_of!(PeerInfo, reserved),
            offset_of!(PeerInfo, arm),
            offset_of!(PeerInfo, text)
        ],
        [0, 4, 8, 12, 16, 48]
    );
}

#[test]
fn controller_stats_layout_matches_the_contract() {
    assert_eq!(type_name::<ControllerStats>(), "armrt.ControllerStats.v1");
    assert_eq!(
        (size_of::<ControllerStats>(), align_of::<ControllerStats>()),
        (48, 8)
    );
    assert_eq!(
        [
            offset_of!(ControllerStats, solved),
            offset_of!(ControllerStats, fallbacks),
            offset_of!(ControllerStats, horizon),
            offset_of!(ControllerStats, max_iterations),
            offset_of!(ControllerStats, seq),
            offset_of!(ControllerStats, solve),
            offset_of!(ControllerStats, iterations),
            offset_of!(ControllerStats, active_set),
        ],
        [0, 8, 16, 20, 24, 32, 36, 40]
    );
}

#[test]
fn peer_info_keeps_whole_characters_when_it_cuts_a_long_description() {
    let long = "é".repeat(200);
    let info = PeerInfo::new(1, &long);
    assert_eq!(info.len, 248);
    assert_eq!(info.description(), "é".repeat(124));
    assert_eq!(PeerInfo::new(2, "plant x").description(), "plant x");
}

/// (type name, size, alignment, field offsets) of one payload.
type Layout = (String, usize, usize, Vec<usize>);

fn rust_layouts() -> Vec<Layout> {
    fn layout<T: ZeroCopySend>(offsets: Vec<usize>) -> Layout {
        (
            type_name::<T>().to_owned(),
            size_of::<T>(),
            align_of::<T>(),
            offsets,
        )
    }
    vec![
        layout::<StateSample>(vec![0, 8, 16, 24, 32, 48, 64, 80, 84]),
        layout::<TorqueSample>(vec![0, 8, 16, 24, 32, 48, 64, 80, 88]),
        layout::<TickReport>(vec![0, 8, 16, 24, 32, 40, 48, 64, 68, 72]),
        layout::<ControlCommand>(vec![0, 4, 8, 16, 32, 40, 48]),
        layout::<Hello>(vec![0, 4, 8, 12, 16, 24]),
        layout::<PeerInfo>(vec![0, 4, 8, 12, 16, 48]),
        layout::<LoggerProgress>(vec![0]),
    ]
}

#[test]
fn the_python_contract_module_has_the_same_layouts_as_the_rust_payloads() {
    let python: Vec<Layout> = common::python_json(
        r#"
import ctypes, json
from armrt import protocol as ap
out = []
for cls in (ap.StateSample, ap.TorqueSample, ap.TickReport, ap.ControlCommand, ap.Hello, ap.PeerInfo, ap.LoggerProgress):
    offsets = [getattr(cls, name).offset for name, _ in cls._fields_]
    out.append([cls.type_name(), ctypes.sizeof(cls), ctypes.alignment(cls), offsets])
print(json.dumps(out))
"#,
    );
    assert_eq!(python, rust_layouts());
}

#[test]
fn the_python_contract_module_opens_every_topic_with_the_rust_queue_sizes() {
    let topics = [
        TOPIC_STATE,
        TOPIC_TORQUE,
        TOPIC_TICK,
        TOPIC_CONTROL,
        TOPIC_HELLO,
        TOPIC_INFO,
        TOPIC_CONTROLLER_STATS,
        TOPIC_LOGGED,
    ];
    let python: Vec<[u64; 3]> = common::python_json(&format!(
        r#"
import json
from armrt import protocol as ap
print(json.dumps([list(ap.TOPIC_QOS.get(t, ap.OTHER_TOPIC_QOS)) + [ap.LOCKSTEP_LOGGER_LEAD] for t in {topics:?}]))
"#
    ));
    let rust: Vec<[u64; 3]> = topics
        .iter()
        .map(|t| {
            let qos = topic_qos(t);
            [
                qos.max_subscribers as u64,
                qos.subscriber_max_buffer as u64,
                LOCKSTEP_LOGGER_LEAD,
            ]
        })
        .collect();
    assert_eq!(python, rust);
}

#[test]
fn the_python_contract_module_has_every_flag_command_kind_and_outcome_of_the_rust_one_by_name() {
    // Every constant of the Python module with these prefixes, by its name there.
    let python: BTreeMap<String, u64> = common::python_json(
        "import json\nfrom armrt import protocol as ap\nprint(json.dumps(ap.named_constants()))",
    );
    let mut rust: BTreeMap<String, u64> = [
        ("ROLE_PLANT", ROLE_PLANT),
        ("ROLE_CONTROLLER", ROLE_CONTROLLER),
        ("MODE_REALTIME", MODE_REALTIME),
        ("MODE_LOCKSTEP", MODE_LOCKSTEP),
        ("CONTROL_START", CONTROL_START),
        ("CONTROL_STOP", CONTROL_STOP),
        ("CONTROL_SETPOINT", CONTROL_SETPOINT),
        ("CONTROL_GAINS", CONTROL_GAINS),
        ("CONTROL_RESUME", CONTROL_RESUME),
        ("CONTROL_BUFFER", CONTROL_BUFFER as u32),
        ("FLAG_LAST", FLAG_LAST),
        ("FLAG_SAFE_MODE", FLAG_SAFE_MODE),
        ("FLAG_TORQUE_ARRIVAL", FLAG_TORQUE_ARRIVAL),
    ]
    .into_iter()
    .map(|(name, value)| (name.to_owned(), u64::from(value)))
    .collect();
    // Every TorqueOutcome, named as the report spells it (on_time: OUTCOME_ON_TIME).
    for value in 0..=u32::from(u8::MAX) {
        if let Some(outcome) = TorqueOutcome::from_u32(value) {
            assert_eq!(
                outcome as u32, value,
                "{outcome:?} is read back from its value"
            );
            let name = serde_json::to_value(outcome).expect("serializable");
            let name = name.as_str().expect("a name").to_uppercase();
            rust.insert(format!("OUTCOME_{name}"), u64::from(value));
        }
    }
    assert_eq!(python, rust);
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
