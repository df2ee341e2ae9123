//! armrt plot: the seed report's figures (θ with θd, τ, e) and the latency histograms, from an MCAP log
//! alone, and the arm moving as an animated GIF (`--animate`). Pure-Rust rendering with an embedded font:
//! no system font or library is needed.

mod animate;

use armrt::cli::{self, Failure};
use clap::Parser;
use plotters::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
pub const SIZE: (u32, u32) = (1000, 600);

/// Renders PNG figures from an armrt MCAP log.
#[derive(Debug, Parser)]
#[command(
    name = "armrt plot",
    version,
    after_help = "Example:\n  armrt plot runs/demo.mcap --out runs/demo-figures\n  armrt plot runs/demo.mcap --animate runs/demo.gif"
)]
#[command(group(clap::ArgGroup::new("what").required(true).multiple(true).args(["out", "animate"])))]
struct Args {
    /// The MCAP file a run wrote.
    log: PathBuf,
    /// Folder for the PNG files and figures.json (created if missing).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the arm moving to this animated GIF, θd as a grey ghost arm.
    #[arg(long, value_name = "GIF")]
    animate: Option<PathBuf>,
    /// Animation frames per second of simulated time (it plays at the run's speed).
    #[arg(long, default_value_t = 20)]
    fps: u32,
    /// Animation width and height, pixels.
    #[arg(long, default_value_t = 480)]
    size: u32,
    /// At most this many frames: a longer run's frames are spaced further apart.
    #[arg(long, default_value_t = 600)]
    max_frames: usize,
}

/// What each figure shows, so a test (or a person) can check it against the log.
#[derive(Debug, Serialize)]
struct FigureInfo {
    file: String,
    series: Vec<SeriesInfo>,
}

/// One series, summarized from the very data drawn: a line's points (x, y) in log order; a histogram's
/// samples (x, its µs) in log order, its y range the bins' counts.
#[derive(Debug, Serialize)]
struct SeriesInfo {
    name: String,
    points: usize,
    x_min: f64,
    x_max: f64,
    y_min: f64,
    y_max: f64,
    /// The first and the last point of a line; a histogram's first and last sample as [x, 0].
    first: Option<[f64; 2]>,
    last: Option<[f64; 2]>,
    /// Σx and Σy over the points in log order (a histogram: Σ of its samples, y_sum 0).
    x_sum: f64,
    y_sum: f64,
}

impl SeriesInfo {
    fn of_points(name: &str, points: &[(f64, f64)]) -> Self {
        let (x_min, x_max) = range(points.iter().map(|p| p.0));
        let (y_min, y_max) = range(points.iter().map(|p| p.1));
        Self {
            name: name.to_owned(),
            points: points.len(),
            x_min,
            x_max,
            y_min,
            y_max,
            first: points.first().map(|&(x, y)| [x, y]),
            last: points.last().map(|&(x, y)| [x, y]),
            x_sum: points.iter().map(|p| p.0).sum(),
            y_sum: points.iter().map(|p| p.1).sum(),
        }
    }
}

pub fn main(argv: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    cli::report_failure("armrt plot", run(Args::parse_from(argv)))
}

fn run(args: Args) -> Result<(), Failure> {
    let log = armrt::log::read::read(&args.log).map_err(Failure::io)?;
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| Failure::io("the embedded font cannot be loaded"))?;
    if let Some(gif) = &args.animate {
        let options = animate::Animation {
            fps: args.fps,
            size: args.size,
            max_frames: args.max_frames,
        };
        let frames = animate::write(&log, gif, &options)?;
        println!(
            "armrt plot: {frames} frames ({} × {} px, {} fps) in {}",
            args.size,
            args.size,
            args.fps,
            gif.display()
        );
    }
    match &args.out {
        Some(out) => figures(&log, out),
        None => Ok(()),
    }
}

/// `armrt plot LOG --out OUT`: what `armrt run` renders after a run.
pub fn figures_of(log: &Path, out: &Path) -> Result<(), Failure> {
    run(Args::parse_from([
        "armrt plot".as_ref(),
        log.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]))
}

/// The PNG figures and figures.json in `out`.
fn figures(log: &armrt::log::read::RunLog, out: &Path) -> Result<(), Failure> {
    std::fs::create_dir_all(out)
        .map_err(|e| Failure::io(format!("cannot create {}: {e}", out.display())))?;

    let mut figures = line_figures(log, out)?;
    figures.extend(latency_figures(log, out)?);
    let json = serde_json::to_string_pretty(&figures).map_err(|e| Failure::io(e.to_string()))?;
    let index = out.join("figures.json");
    std::fs::write(&index, json + "\n")
        .map_err(|e| Failure::io(format!("cannot write {}: {e}", index.display())))?;
    println!("armrt plot: {} figures in {}", figures.len(), out.display());
    Ok(())
}

/// θ with θd per joint, τ, and e: the seed report's figures.
fn line_figures(log: &armrt::log::read::RunLog, out: &Path) -> Result<Vec<FigureInfo>, Failure> {
    let mut figures = Vec::new();
    for joint in 0..2 {
        let n = joint + 1;
        let theta: Vec<(f64, f64)> = log.states.iter().map(|s| (s.t, s.theta[joint])).collect();
        let theta_d: Vec<(f64, f64)> = log
            .states
            .iter()
            .filter_map(|s| log.theta_d_at(s.t).map(|d| (s.t, d[joint])))
            .collect();
        figures.push(lines(
            out,
            &format!("theta{n}.png"),
            &format!("θ{n} and θ{n}d"),
            "rad",
            &[(format!("θ{n}"), theta), (format!("θ{n}d"), theta_d)],
            1,
        )?);
    }
    let tau: Vec<(String, Vec<(f64, f64)>)> = (0..2)
        .map(|j| {
            (
                format!("τ{}", j + 1),
                log.torques.iter().map(|(t, q)| (*t, q.tau[j])).collect(),
            )
        })
        .collect();
    figures.push(lines(
        out,
        "torque.png",
        "commanded torques τ1, τ2",
        "N·m",
        &tau,
        0,
    )?);
    let errors: Vec<(String, Vec<(f64, f64)>)> = (0..2)
        .map(|j| {
            let e = log
                .states
                .iter()
                .filter_map(|s| {
                    log.theta_d_at(s.t)
                        .map(|d| (s.t, armrt::report::tracking::error(d, s.theta)[j]))
                })
                .collect();
            (format!("e{}", j + 1), e)
        })
        .collect();
    figures.push(lines(
        out,
        "error.png",
        "joint errors e = θd − θ",
        "rad",
        &errors,
        0,
    )?);

    Ok(figures)
}

/// The wake-up and sense-to-actuate histograms, with the deadline.
fn latency_figures(log: &armrt::log::read::RunLog, out: &Path) -> Result<Vec<FigureInfo>, Failure> {
    let mut figures = Vec::new();
    let deadline_us = log.deadline_ns().map(|d| d as f64 / 1e3);
    let wake: Vec<f64> = log
        .ticks
        .iter()
        .filter(|t| t.nominal_ns != 0)
        .map(|t| t.wake_latency_ns.max(0) as f64 / 1e3)
        .collect();
    figures.push(histogram(
        out,
        "wake_latency.png",
        "plant wake-up latency",
        &wake,
        deadline_us,
    )?);
    // The tick channel's figure: on one clock even across hosts (the plant's, flag bit 2), absent (−1)
    // where it would take two.
    let s2a: Vec<f64> = log
        .ticks
        .iter()
        .filter(|t| t.sense_to_actuate_ns >= 0)
        .map(|t| t.sense_to_actuate_ns as f64 / 1e3)
        .collect();
    figures.push(histogram(
        out,
        "sense_to_actuate.png",
        "sense-to-actuate latency",
        &s2a,
        deadline_us,
    )?);

    Ok(figures)
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    })
}

fn padded(lo: f64, hi: f64) -> std::ops::Range<f64> {
    if !lo.is_finite() || !hi.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad)..(hi + pad)
}

fn draw_err(path: &Path, e: impl std::fmt::Display) -> Failure {
    Failure::io(format!("cannot render {}: {e}", path.display()))
}

/// An RGB canvas of `(width, height)` for plotters' BitMapBackend::with_buffer. The figures are encoded
/// here with the png crate (and the animation with the gif crate): plotters' own encoders bring the image
/// crate (22 s of the 603 s of CPU that the one-host first build took in the 2026-12-21 timings) for two formats.
pub fn canvas((width, height): (u32, u32)) -> Vec<u8> {
    vec![0; width as usize * height as usize * 3]
}

/// Writes an RGB canvas of SIZE as a PNG file, all of it or an error naming the file (a full disk too).
fn write_png(path: &Path, rgb: &[u8]) -> Result<(), Failure> {
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, SIZE.0, SIZE.1);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    // Adaptive filtering: theta1.png of a 3 s run is 23 KB, against 338 KB with png's default filter.
    encoder.set_compression(png::Compression::Default);
    encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let mut writer = encoder.write_header().map_err(|e| draw_err(path, e))?;
    writer
        .write_image_data(rgb)
        .map_err(|e| draw_err(path, e))?;
    writer.finish().map_err(|e| draw_err(path, e))?;
    std::fs::write(path, &bytes)
        .map_err(|e| Failure::io(format!("cannot write {}: {e}", path.display())))
}

/// The legend box every figure uses.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    path: &Path,
) -> Result<(), Failure>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 18))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| draw_err(path, e))
}

const COLORS: [RGBColor; 4] = [BLUE, RED, GREEN, MAGENTA];
/// A reference's colour: light orange, under the measured series' blue.
pub const REFERENCE_COLOR: RGBColor = RGBColor(255, 190, 120);

/// Line plots of `series`, of which the last `references` are references (θd): drawn first, wide and pale,
/// so that the series that converges onto one stays visible on top of it.
fn lines(
    dir: &Path,
    file: &str,
    title: &str,
    unit: &str,
    series: &[(String, Vec<(f64, f64)>)],
    references: usize,
) -> Result<FigureInfo, Failure> {
    let path = dir.join(file);
    let (x0, x1) = range(series.iter().flat_map(|(_, s)| s.iter().map(|p| p.0)));
    let (y0, y1) = range(series.iter().flat_map(|(_, s)| s.iter().map(|p| p.1)));
    let mut rgb = canvas(SIZE);
    let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(&path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(padded(x0, x1), padded(y0, y1))
        .map_err(|e| draw_err(&path, e))?;
    chart
        .configure_mesh()
        .x_desc("simulated time (s)")
        .y_desc(unit)
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| draw_err(&path, e))?;
    let mut info = FigureInfo {
        file: file.to_owned(),
        series: Vec::new(),
    };
    let measured = series.len().saturating_sub(references);
    let drawn = (measured..series.len()).chain(0..measured);
    for i in drawn {
        let (name, points) = &series[i];
        let style = if i >= measured {
            REFERENCE_COLOR.stroke_width(7)
        } else {
            COLORS[i % COLORS.len()].stroke_width(2)
        };
        chart
            .draw_series(LineSeries::new(points.iter().copied(), style))
            .map_err(|e| draw_err(&path, e))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    for (name, points) in series {
        info.series.push(SeriesInfo::of_points(name, points));
    }
    draw_legend(&mut chart, &path)?;
    root.present().map_err(|e| draw_err(&path, e))?;
    drop(chart);
    drop(root);
    write_png(&path, &rgb)?;
    Ok(info)
}

/// Histogram in µs with 200 bins up to the largest value (or the deadline, if larger), deadline in red.
fn histogram(
    dir: &Path,
    file: &str,
    title: &str,
    values_us: &[f64],
    deadline_us: Option<f64>,
) -> Result<FigureInfo, Failure> {
    let path = dir.join(file);
    let samples: Vec<(f64, f64)> = values_us.iter().map(|&v| (v, 0.0)).collect();
    let (_, hi) = range(values_us.iter().copied());
    let top = deadline_us.map_or(hi, |d| hi.max(d * 1.05)).max(1.0);
    const BINS: usize = 200;
    let width = top / BINS as f64;
    let mut counts = [0u64; BINS];
    for &v in values_us {
        counts[((v / width) as usize).min(BINS - 1)] += 1;
    }
    let max_count = counts.iter().copied().max().unwrap_or(0).max(1);
    let mut rgb = canvas(SIZE);
    let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(&path, e))?;
    let caption = if values_us.is_empty() {
        format!("{title} (no samples: lockstep, or across hosts without --torque-clock arrival)")
    } else {
        format!("{title}, {} samples", values_us.len())
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..top, (0.5f64..max_count as f64 * 2.0).log_scale())
        .map_err(|e| draw_err(&path, e))?;
    chart
        .configure_mesh()
        .x_desc("µs")
        .y_desc("ticks")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| draw_err(&path, e))?;
    chart
        .draw_series(
            counts
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0)
                .map(|(i, &c)| {
                    let x0 = i as f64 * width;
                    Rectangle::new([(x0, 0.5), (x0 + width, c as f64)], BLUE.mix(0.7).filled())
                }),
        )
        .map_err(|e| draw_err(&path, e))?;
    if let Some(d) = deadline_us {
        chart
            .draw_series(LineSeries::new(
                [(d, 0.5), (d, max_count as f64 * 2.0)],
                RED.stroke_width(3),
            ))
            .map_err(|e| draw_err(&path, e))?
            .label(format!("deadline {d:.0} µs"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(3)));
        draw_legend(&mut chart, &path)?;
    }
    root.present().map_err(|e| draw_err(&path, e))?;
    drop(chart);
    drop(root);
    write_png(&path, &rgb)?;
    Ok(FigureInfo {
        file: file.to_owned(),
        series: vec![SeriesInfo {
            y_min: 0.0,
            y_max: max_count as f64,
            y_sum: 0.0,
            ..SeriesInfo::of_points(title, &samples)
        }],
    })
}
