//! Figures from a log: armrt plot renders valid PNGs whose plotted series are the logged ones.

use crate::common;

use common::{read_log, RunSpec};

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
    let status = crate::common::program("armrt plot")
        .arg(spec.mcap())
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run armrt plot");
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

    // The plotted series are the logged ones: figures.json summarizes the data each one drew (count,
    // ranges, first and last point, sums in log order), and each summary is that of the series computed
    // here from the log, read by the mcap crate. A series drawn from another field, another joint, in
    // another order or with a sample left out or added gives another summary.
    let figures: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("figures.json")).expect("figures.json"))
            .expect("JSON");
    let log = read_log(&spec.mcap());
    let seconds = |log_time: u64| log_time as f64 / 1e9;
    // No reference change in this run: θd is the scenario's from tick 0 on, in the torques too.
    assert_eq!(log.setpoints.len(), 1, "{:?}", log.setpoints);
    // Logged at the first tick the controller answered in time: tick 0, or later after a miss (1 kHz here).
    let (at, (from_seq, theta_d)) = log.setpoints[0];
    assert_eq!(at, from_seq * 1_000_000);
    assert!(log.torques.iter().all(|(_, t)| t.theta_d == theta_d));
    let per_state = |f: &dyn Fn(&armrt::cdr::JointStateMsg) -> f64| -> Vec<(f64, f64)> {
        log.states
            .iter()
            .map(|(t, s)| (seconds(*t), f(s)))
            .collect()
    };
    // θd (and so e) is known from the first torque or the setpoint on: a loaded machine can leave the first
    // states of a realtime run unanswered (the controller skips to the newest), and then they have none.
    let first_reference = log.torques.first().map_or(at, |(t, _)| (*t).min(at));
    let per_referenced_state = |f: &dyn Fn(&armrt::cdr::JointStateMsg) -> f64| -> Vec<(f64, f64)> {
        log.states
            .iter()
            .filter(|(t, _)| *t >= first_reference)
            .map(|(t, s)| (seconds(*t), f(s)))
            .collect()
    };
    let mut expected: Vec<(&str, Vec<Line>)> = Vec::new();
    for (file, j) in [("theta1.png", 0), ("theta2.png", 1)] {
        expected.push((
            file,
            vec![
                (format!("θ{}", j + 1), per_state(&|s| s.position[j])),
                (
                    format!("θ{}d", j + 1),
                    per_referenced_state(&|_| theta_d[j]),
                ),
            ],
        ));
    }
    expected.push((
        "torque.png",
        (0..2)
            .map(|j| {
                let tau = log
                    .torques
                    .iter()
                    .map(|(t, q)| (seconds(*t), q.tau[j]))
                    .collect();
                (format!("τ{}", j + 1), tau)
            })
            .collect(),
    ));
    expected.push((
        "error.png",
        (0..2)
            .map(|j| {
                (
                    format!("e{}", j + 1),
                    per_referenced_state(&|s| theta_d[j] - s.position[j]),
                )
            })
            .collect(),
    ));
    for (file, series) in &expected {
        let figure = figure_named(&figures, file);
        assert_eq!(
            figure["series"].as_array().map(Vec::len),
            Some(series.len()),
            "{file}"
        );
        for (i, (name, points)) in series.iter().enumerate() {
            assert_eq!(figure["series"][i]["name"], name.as_str(), "{file}");
            assert_summary_of_line(&figure["series"][i], points, &format!("{file}: {name}"));
        }
    }
    // The histograms: the wake-up latency of every tick with a nominal time and the tick channel's own
    // sense-to-actuate figure (on one clock across hosts, tests/distributed.rs); tick 0 answers no state
    // and has none. In µs, in log order.
    let wake: Vec<f64> = log
        .ticks
        .iter()
        .filter(|(_, t)| t.nominal_ns != 0)
        .map(|(_, t)| t.wake_latency_ns.max(0) as f64 / 1e3)
        .collect();
    assert_eq!(wake.len(), log.ticks.len(), "a realtime run");
    let s2a: Vec<f64> = log
        .ticks
        .iter()
        .filter(|(_, t)| t.sense_to_actuate_ns >= 0)
        .map(|(_, t)| t.sense_to_actuate_ns as f64 / 1e3)
        .collect();
    assert!(s2a.len() < log.ticks.len());
    for (file, samples) in [("wake_latency.png", wake), ("sense_to_actuate.png", s2a)] {
        let series = &figure_named(&figures, file)["series"];
        assert_eq!(series.as_array().map(Vec::len), Some(1), "{file}");
        assert_summary_of_histogram(&series[0], &samples, file);
    }
}

/// A line series as it should be drawn: its name and its points in log order.
type Line = (String, Vec<(f64, f64)>);

fn figure_named<'a>(figures: &'a serde_json::Value, file: &str) -> &'a serde_json::Value {
    figures
        .as_array()
        .expect("a list of figures")
        .iter()
        .find(|f| f["file"] == file)
        .unwrap_or_else(|| panic!("no {file} in figures.json: {figures}"))
}

fn f64_of(series: &serde_json::Value, key: &str) -> f64 {
    series[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no {key} in {series}"))
}

fn pair_of(series: &serde_json::Value, key: &str) -> [f64; 2] {
    let v = &series[key];
    [0, 1].map(|i| v[i].as_f64().unwrap_or_else(|| panic!("{key} in {series}")))
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    })
}

/// A line's summary in figures.json is that of `points`, exactly.
fn assert_summary_of_line(series: &serde_json::Value, points: &[(f64, f64)], what: &str) {
    assert!(!points.is_empty(), "{what}: nothing to compare");
    let (x_min, x_max) = range(points.iter().map(|p| p.0));
    let (y_min, y_max) = range(points.iter().map(|p| p.1));
    let (first, last) = (points[0], points[points.len() - 1]);
    assert_eq!(
        series["points"].as_u64(),
        Some(points.len() as u64),
        "{what}"
    );
    for (key, value) in [
        ("x_min", x_min),
        ("x_max", x_max),
        ("y_min", y_min),
        ("y_max", y_max),
        ("x_sum", points.iter().map(|p| p.0).sum()),
        ("y_sum", points.iter().map(|p| p.1).sum()),
    ] {
        assert_eq!(f64_of(series, key), value, "{what}: {key}");
    }
    assert_eq!(
        pair_of(series, "first"),
        [first.0, first.1],
        "{what}: first"
    );
    assert_eq!(pair_of(series, "last"), [last.0, last.1], "{what}: last");
}

/// A histogram's summary in figures.json is that of `samples` (its y range is the bins' counts).
fn assert_summary_of_histogram(series: &serde_json::Value, samples: &[f64], what: &str) {
    assert!(!samples.is_empty(), "{what}: nothing to compare");
    let (lo, hi) = range(samples.iter().copied());
    assert_eq!(
        series["points"].as_u64(),
        Some(samples.len() as u64),
        "{what}"
    );
    for (key, value) in [
        ("x_min", lo),
        ("x_max", hi),
        ("x_sum", samples.iter().sum()),
    ] {
        assert_eq!(f64_of(series, key), value, "{what}: {key}");
    }
    assert_eq!(pair_of(series, "first")[0], samples[0], "{what}: first");
    assert_eq!(
        pair_of(series, "last")[0],
        samples[samples.len() - 1],
        "{what}: last"
    );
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
        let out = crate::common::program("armrt plot")
            .arg(file)
            .arg("--out")
            .arg(spec.out.join("nofig"))
            .output()
            .expect("run armrt plot");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(4), "{}: {stderr}", file.display());
        assert!(
            stderr.contains("armrt plot: error:") && !stderr.contains("panicked"),
            "{stderr}"
        );
    }
}

/// A lockstep run of scenario (i) under run.sh, which renders its figures: (run, out folder).
fn lockstep_run_with_figures(tag: &str, duration: &str) -> (String, std::path::PathBuf) {
    let run = common::unique_run(tag);
    let out = common::out_dir(&run);
    let status = common::run_script(&["--mode", "lockstep", "--duration", duration, "--run", &run])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run.sh");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    (run, out)
}

#[test]
fn run_script_renders_the_figures_by_default() {
    let (run, out) = lockstep_run_with_figures("runsh-plot", "0.5");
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
    let out = crate::common::program("armrt plot")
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
        .expect("run armrt plot");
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
        crate::common::program("armrt plot")
            .arg(spec.mcap())
            .args(["--animate", gif.to_str().expect("utf-8"), "--size", "128"])
            .args(extra)
            .output()
            .expect("run armrt plot")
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

#[test]
fn theta_stays_visible_on_top_of_theta_d_once_it_has_converged() {
    // Scenario (i) has converged to 1e-4 rad well before 3 s.
    let (run, out) = lockstep_run_with_figures("plot-converged", "3");
    let path = out.join(format!("{run}-figures/theta1.png"));
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&path).expect("theta1.png"),
    ));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut rgb = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut rgb).expect("a frame");
    let (width, height) = (frame.width as usize, frame.height as usize);
    let pixel = |x: usize, y: usize| {
        let at = (y * width + x) * 3;
        [rgb[at], rgb[at + 1], rgb[at + 2]]
    };
    const THETA: [u8; 3] = [0, 0, 255];
    const THETA_D: [u8; 3] = [255, 190, 120];
    // In the last fifth of the time axis, θ (blue, 2 px) runs inside θd's wide pale band: the band shows
    // above and below it, and θ is not hidden under it.
    let sandwiched = (width * 4 / 5..width)
        .filter(|&x| {
            (5..height - 6).any(|y| {
                pixel(x, y) == THETA
                    && (1..=4).any(|d| pixel(x, y - d) == THETA_D)
                    && (1..=5).any(|d| pixel(x, y + d) == THETA_D)
            })
        })
        .count();
    assert!(
        sandwiched >= width / 10,
        "θ1 over θ1d in only {sandwiched} of the last {} columns",
        width / 5
    );
}
