//! armrt diff: where two armrt logs part. For each channel, the first tick at which the logged values
//! differ, bit for bit or beyond a tolerance, and whether that tick follows a deadline miss (then a
//! difference is expected: the plant applied its fallback instead of the controller's torque).
//! Wall-clock stamps are not compared: two runs never share them.

use armrt::cli::{report_failure, Failure};
use armrt::log::format::{self, CHANNELS};
use armrt::log::read::{self as logread, Fields, LoggedFields};
use clap::Parser;
use std::path::PathBuf;

/// Compares two armrt MCAP logs channel by channel and tick by tick (exit 0: they agree, 1: they differ,
/// 2: bad options, 4: a file that is not an armrt log).
#[derive(Debug, Parser)]
#[command(
    name = "armrt diff",
    version,
    after_help = "Example:\n  armrt diff runs/a.mcap runs/b.mcap\n  armrt diff runs/rust.mcap runs/mujoco.mcap --tolerance 1e-6"
)]
struct Args {
    a: PathBuf,
    b: PathBuf,
    /// Largest |a − b| that still counts as equal (default 0: bit for bit).
    #[arg(long, default_value_t = 0.0)]
    tolerance: f64,
    /// Compare only this channel (repeatable), e.g. /joint_state.
    #[arg(long = "channel")]
    channels: Vec<String>,
}

pub fn main(argv: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    let (args, _) = armrt::cli::config::parse_args::<Args>("diff", &argv);
    match run(&args) {
        Ok(true) => std::process::ExitCode::SUCCESS,
        Ok(false) => std::process::ExitCode::from(1),
        Err(failure) => report_failure("armrt diff", Err(failure)),
    }
}

/// The first difference on one channel.
struct Difference {
    log_ns: u64,
    field: &'static str,
    a: Option<f64>,
    b: Option<f64>,
}

fn run(args: &Args) -> Result<bool, Failure> {
    if !(args.tolerance.is_finite() && args.tolerance >= 0.0) {
        return Err(Failure::bad_input(format!(
            "--tolerance {} must be a finite number ≥ 0",
            args.tolerance
        )));
    }
    for topic in &args.channels {
        if format::channel(topic).is_none() {
            let known: Vec<&str> = CHANNELS.iter().map(|c| c.topic).collect();
            return Err(Failure::bad_input(format!(
                "--channel {topic}: not an armrt channel (one of {})",
                known.join(", ")
            )));
        }
    }
    let a = logread::read_fields(&args.a).map_err(Failure::io)?;
    let b = logread::read_fields(&args.b).map_err(Failure::io)?;
    let period_ns = match (a.period_ns, b.period_ns) {
        (Some(pa), Some(pb)) if pa != pb => {
            return Err(Failure::bad_input(format!(
            "the logs have different tick periods ({pa} and {pb} ns): their ticks do not line up"
        )))
        }
        (Some(p), _) | (_, Some(p)) => p,
        (None, None) => {
            return Err(Failure::io(format!(
                "neither {} nor {} says its tick period (no {} metadata record: a file armrt-supervisor \
                 did not write, or one an older armrt recover made, which dropped it: recover the \
                 supervisor's file again)",
                args.a.display(),
                args.b.display(),
                logread::RUN_METADATA
            )))
        }
    };
    let mut agree = true;
    for channel in &CHANNELS {
        if !args.channels.is_empty() && !args.channels.iter().any(|c| c == channel.topic) {
            continue;
        }
        let (in_a, in_b) = (&a.channels[channel.index], &b.channels[channel.index]);
        if in_a.is_empty() && in_b.is_empty() {
            continue;
        }
        match first_difference(in_a, in_b, args.tolerance) {
            None => println!("{:<16} same ({} messages)", channel.topic, in_a.len()),
            Some(d) => {
                agree = false;
                let tick = d.log_ns / period_ns;
                let value = |v: Option<f64>| v.map_or("absent".to_owned(), |v| format!("{v:e}"));
                let delta = match (d.a, d.b) {
                    (Some(x), Some(y)) => format!(" (Δ {:e})", y - x),
                    _ => String::new(),
                };
                println!(
                    "{:<16} differs from tick {tick} (t = {} s): {} {} vs {}{delta}{}",
                    channel.topic,
                    d.log_ns as f64 / 1e9,
                    d.field,
                    value(d.a),
                    value(d.b),
                    after_a_miss(&a, &b, tick)
                );
            }
        }
    }
    Ok(agree)
}

/// The first log time at which the two channels disagree: a field beyond the tolerance, or a message
/// in one log only.
fn first_difference(
    a: &[(u64, Fields)],
    b: &[(u64, Fields)],
    tolerance: f64,
) -> Option<Difference> {
    let mut i = 0;
    let mut j = 0;
    while i < a.len() || j < b.len() {
        let (ta, tb) = (a.get(i).map(|m| m.0), b.get(j).map(|m| m.0));
        match (ta, tb) {
            (Some(x), Some(y)) if x == y => {
                for ((field, va), (_, vb)) in a[i].1.iter().zip(&b[j].1) {
                    // Bit for bit at tolerance 0 (0.0 and −0.0 differ, two NaNs of the same bits agree).
                    let same = va.to_bits() == vb.to_bits()
                        || (tolerance > 0.0 && (va - vb).abs() <= tolerance);
                    if !same {
                        return Some(Difference {
                            log_ns: x,
                            field,
                            a: Some(*va),
                            b: Some(*vb),
                        });
                    }
                }
                i += 1;
                j += 1;
            }
            (Some(x), y) if y.is_none_or(|y| x < y) => {
                return Some(Difference {
                    log_ns: x,
                    field: "message",
                    a: Some(1.0),
                    b: None,
                })
            }
            (_, Some(y)) => {
                return Some(Difference {
                    log_ns: y,
                    field: "message",
                    a: None,
                    b: Some(1.0),
                })
            }
            _ => break,
        }
    }
    None
}

/// Why a difference at `tick` is expected: the plant applied its fallback at that tick, or at the one
/// before (the state then came from a fallback step), because the torque for the state before it missed
/// its deadline.
fn after_a_miss(a: &LoggedFields, b: &LoggedFields, tick: u64) -> String {
    let mut notes = Vec::new();
    for (name, log) in [("A", a), ("B", b)] {
        let missed = log
            .missed_ticks
            .iter()
            .rev()
            .find(|&&m| m <= tick && m + 1 >= tick);
        if let Some(&m) = missed {
            notes.push(format!(
                "in {name} the torque for state {} missed its deadline and tick {m} applied the fallback",
                m.saturating_sub(1)
            ));
        }
    }
    if notes.is_empty() {
        String::new()
    } else {
        format!("; expected: {}", notes.join("; "))
    }
}
