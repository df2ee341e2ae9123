//! `armrt plot --animate`: the arm moving, as an animated GIF, from any log, with the reference θd drawn
//! as a ghost arm, so a reader sees what a run did without Foxglove. Frames are evenly spaced in
//! simulated time and play at the run's own speed.

use armrt::cli::Failure;
use armrt::log::read::RunLog;
use armrt::math::urdf::ArmGeometry;
use plotters::prelude::*;
use std::path::Path;

/// Options of one animation.
pub struct Animation {
    pub fps: u32,
    pub size: u32,
    /// At most this many frames: a longer run gets frames further apart (and plays faster).
    pub max_frames: usize,
}

/// The frame times: every 1/fps s of simulated time from the first state to the last, at most
/// `max_frames` of them.
pub fn frame_times(first: f64, last: f64, fps: u32, max_frames: usize) -> Vec<f64> {
    let span = (last - first).max(0.0);
    let mut step = 1.0 / f64::from(fps);
    let wanted = (span / step).floor() as usize + 1;
    if wanted > max_frames {
        step = span / (max_frames - 1).max(1) as f64;
    }
    let count = ((span / step).floor() as usize + 1).min(max_frames);
    (0..count).map(|i| first + i as f64 * step).collect()
}

/// The elbow and the tip of the arm at θ (docs/model.md: θ1 from the vertical, y up).
fn joints(arm: &ArmGeometry, theta: [f64; 2]) -> [(f64, f64); 3] {
    let (t1, t12) = (theta[0], theta[0] + theta[1]);
    let elbow = (arm.l1 * t1.sin(), arm.l1 * t1.cos());
    let tip = (elbow.0 + arm.l2 * t12.sin(), elbow.1 + arm.l2 * t12.cos());
    [(0.0, 0.0), elbow, tip]
}

/// Writes the GIF; returns the number of frames.
pub fn write(log: &RunLog, path: &Path, options: &Animation) -> Result<usize, Failure> {
    let bad = |what: &str| Failure::bad_input(what.to_owned());
    if !(1..=100).contains(&options.fps) {
        return Err(bad("--fps must be 1 to 100 frames per second"));
    }
    if !(64..=2048).contains(&options.size) {
        return Err(bad("--size must be 64 to 2048 pixels"));
    }
    if options.max_frames < 2 {
        return Err(bad("--max-frames must be at least 2"));
    }
    let arm = log.arm().unwrap_or_else(ArmGeometry::seed);
    let (first, last) = match (log.states.first(), log.states.last()) {
        (Some(a), Some(b)) => (a.t, b.t),
        _ => return Err(bad("the log holds no joint state to animate")),
    };
    let times = frame_times(first, last, options.fps, options.max_frames);
    let draw_err = |e: &dyn std::fmt::Display| {
        Failure::io(format!("cannot draw the animation {}: {e}", path.display()))
    };
    // GIF delays are in hundredths of a second.
    let delay_cs = ((1000 / options.fps).max(10) + 5) / 10;
    let side = options.size as u16; // at most 2048, checked above
    let size = (options.size, options.size);
    // Encoded to memory, then written at once: a failed write (a full disk) is an error naming the file.
    let mut bytes = Vec::new();
    let mut encoder = gif::Encoder::new(&mut bytes, side, side, &[]).map_err(|e| draw_err(&e))?;
    encoder
        .set_repeat(gif::Repeat::Infinite)
        .map_err(|e| draw_err(&e))?;
    let mut rgb = super::canvas(size);
    for &t in &times {
        let at = log.states.partition_point(|s| s.t <= t).saturating_sub(1);
        let state = &log.states[at];
        draw_frame(&mut rgb, size, log, &arm, state, options.size).map_err(|e| draw_err(&e))?;
        let mut frame = gif::Frame::from_rgb_speed(side, side, &rgb, 10);
        frame.delay = delay_cs as u16;
        encoder.write_frame(&frame).map_err(|e| draw_err(&e))?;
    }
    drop(encoder);
    std::fs::write(path, &bytes)
        .map_err(|e| Failure::io(format!("cannot write {}: {e}", path.display())))?;
    Ok(times.len())
}

/// One frame: the arm at `state` (links, point masses, the base), θd as a grey ghost arm.
fn draw_frame(
    rgb: &mut [u8],
    size: (u32, u32),
    log: &RunLog,
    arm: &ArmGeometry,
    state: &armrt::log::read::LoggedState,
    pixels: u32,
) -> Result<(), String> {
    let reach = (arm.l1 + arm.l2) * 1.1;
    let radius = |m: f64| (f64::from(pixels) * 0.025 * m.cbrt()).round() as i32;
    let root = BitMapBackend::with_buffer(rgb, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .margin(10)
        .caption(format!("t = {:.2} s", state.t), ("sans-serif", 20))
        .build_cartesian_2d(-reach..reach, -reach..reach)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_mesh()
        .draw()
        .map_err(|e| e.to_string())?;
    if let Some(theta_d) = log.theta_d_at(state.t) {
        let ghost = RGBColor(190, 190, 190);
        let points = joints(arm, theta_d);
        chart
            .draw_series(LineSeries::new(points, ghost.stroke_width(3)))
            .map_err(|e| e.to_string())?
            .label("θd")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], ghost.stroke_width(3)));
    }
    let base = reach * 0.03;
    chart
        .draw_series([Rectangle::new(
            [(-base, -base), (base, base)],
            BLACK.filled(),
        )])
        .map_err(|e| e.to_string())?;
    let points = joints(arm, state.theta);
    let rod = RGBColor(60, 60, 70);
    chart
        .draw_series(LineSeries::new(points, rod.stroke_width(4)))
        .map_err(|e| e.to_string())?
        .label("θ")
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], rod.stroke_width(4)));
    let masses = [
        (points[1], radius(arm.m1), RGBColor(217, 84, 26)),
        (points[2], radius(arm.m2), RGBColor(26, 115, 217)),
    ];
    chart
        .draw_series(
            masses
                .iter()
                .map(|&(p, r, color)| Circle::new(p, r.max(2), color.filled())),
        )
        .map_err(|e| e.to_string())?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())?;
    drop(chart);
    drop(root);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_one_per_frame_period_of_simulated_time_capped() {
        assert_eq!(frame_times(0.0, 3.0, 20, 1000).len(), 61);
        assert_eq!(frame_times(0.0, 2.999, 20, 1000).len(), 60);
        let capped = frame_times(0.0, 100.0, 20, 300);
        assert_eq!(capped.len(), 300);
        assert!((capped[299] - 100.0).abs() < 1e-9);
        assert_eq!(frame_times(1.0, 1.0, 20, 300), vec![1.0]);
    }
}
