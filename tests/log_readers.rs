//! The MCAP log decodes with the official Python readers (mcap + mcap-ros2-support), not only ours.

mod common;

use common::{read_log, RunSpec};

#[test]
fn python_mcap_ros2_reader_decodes_every_channel() {
    let spec = RunSpec::new("pyread", "ii", "lockstep", 0.5);
    spec.run_all().assert_success();
    let decoded = common::python_decode(&spec.mcap());
    let topics = &decoded["topics"];
    assert_eq!(
        topics["/joint_state"]["schema"],
        "sensor_msgs/msg/JointState"
    );
    for topic in [
        "/joint_state",
        "/armrt/torque",
        "/armrt/tick",
        "/armrt/error",
    ] {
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

#[test]
fn foxglove_layout_plots_only_fields_the_log_has() {
    let spec = RunSpec::new("layout", "i", "lockstep", 0.2);
    spec.run_all().assert_success();
    let decoded = common::python_decode(&spec.mcap());
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(common::repo_root().join("docs/foxglove-layout.json"))
            .expect("layout"),
    )
    .expect("layout is JSON");
    let mut checked = 0;
    for (panel, config) in layout["configById"].as_object().expect("panels") {
        for path in config["paths"].as_array().expect("paths") {
            // "/topic.field[index]" → the topic's first decoded message must have that field and index.
            let value = path["value"].as_str().expect("path");
            let (topic, field) = value.rsplit_once('.').expect("topic.field");
            let (name, index) = match field.split_once('[') {
                Some((n, i)) => (
                    n,
                    Some(i.trim_end_matches(']').parse::<usize>().expect("index")),
                ),
                None => (field, None),
            };
            let first = &decoded["topics"][topic]["first"];
            assert!(!first.is_null(), "{panel}: topic {topic} is not in the log");
            let v = &first[name];
            let v = index.map_or(v, |i| &v[i]);
            assert!(
                v.is_number(),
                "{panel}: {value} is not a number in the log ({first})"
            );
            checked += 1;
        }
        let layout_text = layout["layout"].to_string();
        assert!(
            layout_text.contains(panel.as_str()),
            "{panel} is not placed in the layout"
        );
    }
    assert_eq!(checked, 10);
}

#[test]
fn python_mcap_ros2_reader_decodes_the_constrained_laws_solver_channel() {
    let mut spec = RunSpec::new("pympc", "ii", "lockstep", 0.5);
    spec.controller
        .extend(["--law", "constrained", "--torque-limit", "50,50"].map(String::from));
    spec.run_all().assert_success();
    let decoded = common::python_decode(&spec.mcap());
    let mpc = &decoded["topics"]["/armrt/mpc"];
    assert_eq!(mpc["schema"], "armrt_msgs/msg/MpcTick");
    let log = read_log(&spec.mcap());
    assert!(!log.mpc.is_empty());
    assert_eq!(mpc["count"], log.mpc.len() as u64);
    let ours = log.mpc[0].1;
    let first = &mpc["first"];
    assert_eq!(first["seq"], ours.seq);
    assert_eq!(first["solve"], u64::from(ours.solve));
    assert_eq!(first["iterations"], u64::from(ours.iterations));
    assert_eq!(first["active_set"], ours.active_set);
    assert_eq!(first["solved"], ours.clarabel);
    assert_eq!(first["fallbacks"], ours.fallbacks);
}
