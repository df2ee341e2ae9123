//! The MCAP log decodes with the official Python readers (mcap + mcap-ros2-support) and Foxglove's own
//! (@mcap/core, tests/live_client/read_mcap.mjs), not only ours.

use crate::common;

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
    // The 3D view's channels: the arm's frames every state, its URDF once.
    assert_eq!(topics["/tf"]["schema"], "tf2_msgs/msg/TFMessage");
    assert_eq!(topics["/tf"]["count"], 500);
    assert_eq!(topics["/robot_description"]["count"], 1);
    assert_eq!(
        topics["/robot_description"]["first"]["data"],
        armrt::math::urdf::urdf(&armrt::math::urdf::ArmGeometry::seed())
    );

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
    let py_tf = &topics["/tf"]["first"]["transforms"];
    for (i, ours) in log.tf[0].1.transforms.iter().enumerate() {
        let t = &py_tf[i];
        assert_eq!(t["header"]["frame_id"], ours.frame_id.as_str());
        assert_eq!(t["child_frame_id"], ours.child_frame_id.as_str());
        let q = &t["transform"]["rotation"];
        assert_eq!(
            ["x", "y", "z", "w"].map(|k| q[k].as_f64().expect("quaternion")),
            ours.rotation
        );
        let v = &t["transform"]["translation"];
        assert_eq!(
            ["x", "y", "z"].map(|k| v[k].as_f64().expect("vector")),
            ours.translation
        );
    }
}

/// Every codec the supervisor offers (`auto` gives none in lockstep and zstd in realtime) reads back with
/// the Python reader and ours, message for message.
#[test]
fn every_log_compression_decodes_with_the_python_reader_and_ours() {
    for codec in ["none", "lz4", "zstd"] {
        let mut spec = RunSpec::new(&format!("codec-{codec}"), "i", "lockstep", 0.3);
        spec.supervisor
            .extend(["--log-compression", codec].map(String::from));
        spec.run_all().assert_success();
        let chunk_codecs: std::collections::BTreeSet<String> =
            mcap::read::LinearReader::new(&std::fs::read(spec.mcap()).expect("read the log"))
                .expect("MCAP")
                .filter_map(|record| match record.expect("a record") {
                    mcap::records::Record::Chunk { header, .. } => Some(header.compression),
                    _ => None,
                })
                .collect();
        let written = if codec == "none" { "" } else { codec };
        assert_eq!(chunk_codecs, [written.to_owned()].into(), "{codec}");
        let decoded = common::python_decode(&spec.mcap());
        let log = read_log(&spec.mcap());
        assert_eq!(log.states.len(), 300, "{codec}");
        for topic in ["/joint_state", "/armrt/torque", "/armrt/tick", "/tf"] {
            assert_eq!(decoded["topics"][topic]["count"], 300, "{codec} {topic}");
        }
        assert_eq!(
            decoded["topics"]["/joint_state"]["first"]["position"][0].as_f64(),
            Some(log.states[0].1.position[0]),
            "{codec}"
        );
    }
}

/// What Foxglove's MCAP readers make of a file (tests/live_client/read_mcap.mjs).
fn foxglove_read(log: &std::path::Path) -> serde_json::Value {
    let out = std::process::Command::new("node")
        .arg(common::repo_root().join("tests/live_client/read_mcap.mjs"))
        .arg(log)
        .output()
        .expect("node runs (scripts/setup-node.sh)");
    assert!(
        out.status.success(),
        "Foxglove's readers refused {}: {}",
        log.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read_mcap.mjs prints JSON")
}

/// Foxglove opens a local file with @mcap/core's indexed reader: footer, summary, chunk indexes, then each
/// chunk's message indexes. For every codec it finds every message through them, with the chunk CRCs checked,
/// and decodes each against its schema; its stream reader, checking CRCs front to back, finds the same.
#[test]
fn foxglove_readers_find_every_message_through_the_indexes_with_crcs_checked() {
    for codec in ["none", "lz4", "zstd"] {
        let mut spec = RunSpec::new(&format!("fox-{codec}"), "i", "lockstep", 0.3);
        spec.supervisor
            .extend(["--log-compression", codec].map(String::from));
        spec.run_all().assert_success();
        let read = foxglove_read(&spec.mcap());
        let log = read_log(&spec.mcap());
        let topics = read["topics"].as_object().expect("topics");
        for topic in [
            "/joint_state",
            "/armrt/torque",
            "/armrt/tick",
            "/armrt/error",
            "/tf",
        ] {
            let t = &topics[topic];
            assert_eq!(t["indexed"], 300, "{codec} {topic}");
            assert_eq!(t["stream"], 300, "{codec} {topic}");
            assert_eq!(t["first"]["log_time"], 0, "{codec} {topic}");
            assert_eq!(t["last"]["log_time"], 299_000_000u64, "{codec} {topic}");
        }
        let indexed: u64 = topics
            .values()
            .map(|t| t["indexed"].as_u64().unwrap_or(0))
            .sum();
        let streamed: u64 = topics
            .values()
            .map(|t| t["stream"].as_u64().unwrap_or(0))
            .sum();
        assert_eq!(read["statistics"]["messageCount"], indexed, "{codec}");
        assert_eq!(indexed, streamed, "{codec}");
        assert_eq!(read["statistics"]["chunkCount"], read["chunks"], "{codec}");
        let state = &topics["/joint_state"]["last"]["msg"];
        let ours = &log.states.last().expect("a state").1;
        for j in 0..2 {
            assert_eq!(
                state["position"][j.to_string()].as_f64(),
                Some(ours.position[j]),
                "{codec}"
            );
            assert_eq!(
                state["velocity"][j.to_string()].as_f64(),
                Some(ours.velocity[j]),
                "{codec}"
            );
        }
        let metadata = read["metadata"].as_array().expect("metadata names");
        for name in [armrt::log::read::RUN_METADATA, "armrt.report"] {
            assert!(metadata.iter().any(|m| m == name), "{codec}: {metadata:?}");
        }
    }
}

/// The type of `field` in a channel's ros2msg schema (its own fields, before any dependency).
fn schema_type(channel: &armrt::log::format::Channel, field: &str) -> Option<String> {
    channel
        .schema
        .lines()
        .take_while(|l| !l.starts_with("===="))
        .filter_map(|l| l.split_once(' '))
        .find(|(_, name)| *name == field)
        .map(|(ty, _)| ty.to_owned())
}

#[test]
fn foxglove_layout_shows_only_fields_and_topics_armrt_logs() {
    let spec = RunSpec::new("layout", "i", "lockstep", 0.2);
    spec.run_all().assert_success();
    let decoded = common::python_decode(&spec.mcap());
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(common::repo_root().join("docs/foxglove-layout.json"))
            .expect("layout"),
    )
    .expect("layout is JSON");
    let channel = |topic: &str| {
        armrt::log::format::channel(topic).unwrap_or_else(|| panic!("{topic} is no armrt channel"))
    };
    let mut checked = 0;
    for (panel, config) in layout["configById"].as_object().expect("panels") {
        for path in config["paths"].as_array().into_iter().flatten() {
            // "/topic.field[index]": a number field of the channel's schema (an array for an index); where
            // this short lockstep log has the topic (the timing summary and the solver channel come from
            // other runs), its first decoded message has that number too.
            let value = path["value"].as_str().expect("path");
            let (topic, field) = value.rsplit_once('.').expect("topic.field");
            let (name, index) = match field.split_once('[') {
                Some((n, i)) => (
                    n,
                    Some(i.trim_end_matches(']').parse::<usize>().expect("index")),
                ),
                None => (field, None),
            };
            let ty = schema_type(channel(topic), name)
                .unwrap_or_else(|| panic!("{panel}: {topic} has no field {name}"));
            assert_eq!(
                ty.ends_with(']'),
                index.is_some(),
                "{panel}: {value} is {ty}"
            );
            let first = &decoded["topics"][topic]["first"];
            if !first.is_null() {
                let v = &first[name];
                let v = index.map_or(v, |i| &v[i]);
                assert!(
                    v.is_number(),
                    "{panel}: {value} is not a number in the log ({first})"
                );
            }
            checked += 1;
        }
        // The 3D panel: the arm's URDF and frames, both in the log.
        for layer in config["layers"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(_, l)| l)
        {
            if layer["layerId"] == "foxglove.Urdf" {
                let topic = layer["topic"].as_str().expect("URDF topic");
                assert_eq!(decoded["topics"][topic]["count"], 1, "{panel}: {topic}");
                checked += 1;
            }
        }
        for topic in config["topics"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(t, _)| t)
        {
            assert!(
                decoded["topics"][topic]["count"].as_u64() > Some(0),
                "{panel}: {topic}"
            );
            checked += 1;
        }
        if let Some(topic) = config["topicPath"].as_str() {
            channel(topic);
            checked += 1;
        }
        if let Some(topic) = config["topicName"].as_str() {
            assert_eq!(topic, "/armrt/steer", "{panel}: the steering topic");
            checked += 1;
        }
        let layout_text = layout["layout"].to_string();
        assert!(
            layout_text.contains(panel.as_str()),
            "{panel} is not placed in the layout"
        );
    }
    assert_eq!(checked, 21);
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
