//! The MCAP log decodes with the official Python readers (mcap + mcap-ros2-support), not only ours.

mod common;

use common::{read_log, RunSpec};
use std::process::Command;

#[test]
fn python_mcap_ros2_reader_decodes_every_channel() {
    let spec = RunSpec::new("pyread", "ii", "lockstep", 0.5);
    spec.run_all().assert_success();
    let python = common::repo_root().join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup-python.sh (scripts/test.sh does)",
        python.display()
    );
    let out = Command::new(&python)
        .arg(common::repo_root().join("scripts/mcap_check.py"))
        .arg(spec.mcap())
        .output()
        .expect("run mcap_check.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoded: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("JSON from mcap_check.py");
    let topics = &decoded["topics"];
    assert_eq!(
        topics["/joint_state"]["schema"],
        "sensor_msgs/msg/JointState"
    );
    for topic in ["/joint_state", "/armrt/torque", "/armrt/tick"] {
        assert_eq!(topics[topic]["encoding"], "cdr");
        assert_eq!(topics[topic]["count"], 500, "{topic}");
        assert_eq!(topics[topic]["last_log_time"], 499_000_000u64, "{topic}");
    }
    assert_eq!(topics["/armrt/setpoint"]["count"], 1);

    // Python and Rust decode the same values.
    let log = read_log(&spec.mcap());
    let py_state = &topics["/joint_state"]["first"];
    assert_eq!(py_state["name"], serde_json::json!(["joint1", "joint2"]));
    for j in 0..2 {
        assert_eq!(
            py_state["position"][j].as_f64(),
            Some(log.states[0].1.position[j])
        );
        assert_eq!(
            topics["/armrt/torque"]["first"]["tau"][j].as_f64(),
            Some(log.torques[0].1.tau[j])
        );
    }
    assert_eq!(py_state["header"]["frame_id"], "arm");
}
