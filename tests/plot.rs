//! Figures from a log: armrt-plot renders valid PNGs whose plotted series are the logged ones.

mod common;

use common::{read_log, RunSpec};
use std::process::Command;

/// Width and height from a PNG's IHDR chunk, after checking the signature.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR", "first chunk is IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

#[test]
fn plot_renders_the_seed_figures_from_a_real_run() {
    let spec = RunSpec::new("plot", "ii", "realtime", 1.0);
    spec.run_all().assert_success();
    let out = spec.out.join("figures");
    let status = Command::new(common::bin("armrt-plot"))
        .arg(spec.mcap())
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run armrt-plot");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    for file in [
        "theta1.png",
        "theta2.png",
        "torque.png",
        "error.png",
        "wake_latency.png",
        "sense_to_actuate.png",
    ] {
        let bytes = std::fs::read(out.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(png_size(&bytes), (1000, 600), "{file}");
        assert!(bytes.len() > 10_000, "{file} is nearly empty");
    }

    // The plotted series are the logged ones: same point counts and data ranges.
    let figures: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("figures.json")).expect("figures.json"))
            .expect("JSON");
    let log = read_log(&spec.mcap());
    let theta1 = &figures[0]["series"][0];
    assert_eq!(figures[0]["file"], "theta1.png");
    assert_eq!(theta1["points"].as_u64(), Some(log.states.len() as u64));
    let (lo, hi) = log
        .states
        .iter()
        .map(|(_, s)| s.position[0])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    assert_eq!(theta1["y_min"].as_f64(), Some(lo));
    assert_eq!(theta1["y_max"].as_f64(), Some(hi));
    let tau2 = &figures[2]["series"][1];
    let tau2_max = log
        .torques
        .iter()
        .map(|(_, t)| t.tau[1])
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(tau2["y_max"].as_f64(), Some(tau2_max));
    let wake = &figures[4]["series"][0];
    assert_eq!(wake["points"].as_u64(), Some(log.ticks.len() as u64));
    // Sense-to-actuate is the tick channel's own figure (on one clock across hosts, tests/distributed.rs):
    // tick 0 answers no state and has none.
    let s2a: Vec<i64> = log
        .ticks
        .iter()
        .map(|(_, t)| t.sense_to_actuate_ns)
        .filter(|&ns| ns >= 0)
        .collect();
    assert!(s2a.len() < log.ticks.len());
    let plotted = &figures[5]["series"][0];
    assert_eq!(figures[5]["file"], "sense_to_actuate.png");
    assert_eq!(plotted["points"].as_u64(), Some(s2a.len() as u64));
    let s2a_max = s2a.iter().copied().max().map(|ns| ns as f64 / 1e3);
    assert_eq!(plotted["x_max"].as_f64(), s2a_max);
}

#[test]
fn plot_of_a_truncated_log_is_an_error_not_a_panic() {
    let spec = RunSpec::new("plot-trunc", "i", "lockstep", 0.5);
    spec.run_all().assert_success();
    let bytes = std::fs::read(spec.mcap()).expect("log");
    let cut = spec.out.join("truncated.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let crafted = spec.out.join("crafted.mcap");
    let mut evil = bytes[..64.min(bytes.len())].to_vec();
    evil.extend(std::iter::repeat_n(0xff, 4096));
    std::fs::write(&crafted, evil).expect("write");
    for file in [&cut, &crafted] {
        let out = Command::new(common::bin("armrt-plot"))
            .arg(file)
            .arg("--out")
            .arg(spec.out.join("nofig"))
            .output()
            .expect("run armrt-plot");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(4), "{}: {stderr}", file.display());
        assert!(
            stderr.contains("armrt-plot: error:") && !stderr.contains("panicked"),
            "{stderr}"
        );
    }
}

#[test]
fn run_script_renders_the_figures_by_default() {
    let run = common::unique_run("runsh-plot");
    let out = common::out_dir(&run);
    let status = common::run_script(&["--mode", "lockstep", "--duration", "0.5", "--run", &run])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run.sh");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    for file in [
        "theta1.png",
        "theta2.png",
        "torque.png",
        "error.png",
        "figures.json",
    ] {
        assert!(
            out.join(format!("{run}-figures")).join(file).exists(),
            "{file} missing"
        );
    }
}

/// (frames, width, height) of a GIF, decoded with the `gif` crate.
fn gif_frames(path: &std::path::Path) -> (usize, u16, u16) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut decoder = gif::DecodeOptions::new()
        .read_info(file)
        .expect("a valid GIF");
    let (width, height) = (decoder.width(), decoder.height());
    let mut frames = 0;
    while let Some(frame) = decoder.read_next_frame().expect("a valid frame") {
        assert_eq!((frame.width, frame.height), (width, height), "full frames");
        frames += 1;
    }
    (frames, width, height)
}

#[test]
fn animate_writes_one_frame_per_frame_period_of_the_run_at_the_size_asked() {
    let spec = RunSpec::new("animate", "ii", "lockstep", 2.0);
    spec.run_all().assert_success();
    let gif = spec.out.join("arm.gif");
    let out = Command::new(common::bin("armrt-plot"))
        .arg(spec.mcap())
        .args([
            "--animate",
            gif.to_str().expect("utf-8"),
            "--fps",
            "10",
            "--size",
            "320",
        ])
        .output()
        .expect("run armrt-plot");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // States at 0 … 1.999 s: frames at 0, 0.1, …, 1.9 s.
    assert_eq!(gif_frames(&gif), (20, 320, 320));
    assert!(String::from_utf8_lossy(&out.stdout).contains("20 frames"));
}

#[test]
fn animate_caps_a_long_run_at_max_frames_and_refuses_a_bad_rate() {
    let spec = RunSpec::new("animate-cap", "i", "lockstep", 3.0);
    spec.run_all().assert_success();
    let gif = spec.out.join("arm.gif");
    let plot = |extra: &[&str]| {
        Command::new(common::bin("armrt-plot"))
            .arg(spec.mcap())
            .args(["--animate", gif.to_str().expect("utf-8"), "--size", "128"])
            .args(extra)
            .output()
            .expect("run armrt-plot")
    };
    let out = plot(&["--max-frames", "12"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(gif_frames(&gif), (12, 128, 128));
    let refused = plot(&["--fps", "0"]);
    assert!(
        common::exited_with(&refused.status, 2),
        "{:?}",
        refused.status
    );
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--fps"));
}
