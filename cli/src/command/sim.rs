//! armrt sim: the engine under the sweep (`python -m armrt.sweep`, docs/robustness.md). It runs sweep points as
//! the lockstep pipeline in-process (the node runtime's in-memory transport, armrt's own plant and law) and
//! scores recorded runs, with one definition of the score for both, so a point run in-process and the same
//! point run as processes give the same bits.

use armrt::cli::{report_failure, Failure};
use armrt::study::sweep::{PointSpec, AXES};
use clap::{Parser, Subcommand};
use std::io::{BufRead, Write};
use std::path::PathBuf;

/// Runs sweep points in-process and scores armrt logs (exit 0; 2: bad options or a bad point with --check;
/// 4: a file that is not an armrt log).
#[derive(Debug, Parser)]
#[command(
    name = "armrt sim",
    version,
    after_help = "Example:\n  echo '{\"index\":0,\"axes\":{\"payload\":0.5,\"miss_rate\":0.05}}' | armrt sim run\n  armrt sim score runs/demo.mcap"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Reads points as JSON lines on stdin and writes one JSON line per point: its options and score, or why
    /// it could not run.
    Run {
        /// Only check each point's options (nothing runs); exit 2 at the first bad point, named in one line.
        #[arg(long)]
        check: bool,
        /// Only turn each point's axes into options (unknown axes are refused), for a plant or controller of
        /// the user's whose options armrt cannot check.
        #[arg(long, conflicts_with = "check")]
        resolve_only: bool,
    },
    /// The score of each recorded lockstep run, one JSON line per log.
    Score { logs: Vec<PathBuf> },
    /// The axes a sweep can span.
    Axes,
}

pub fn main(argv: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    let args = Args::parse_from(argv);
    report_failure("armrt sim", run(args))
}

fn run(args: Args) -> Result<(), Failure> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let write = |out: &mut std::io::BufWriter<_>, line: serde_json::Value| {
        writeln!(out, "{line}")
            .and_then(|()| out.flush())
            .map_err(|e| Failure::io(format!("writing to stdout: {e}")))
    };
    match args.command {
        Command::Axes => {
            for (name, meaning) in AXES {
                write(&mut out, serde_json::json!({"axis": name, "sets": meaning}))?;
            }
        }
        Command::Score { logs } => {
            for log in logs {
                let score = armrt::study::metrics::score_log(&log)
                    .map_err(|e| Failure::io(format!("{}: {e}", log.display())))?;
                write(
                    &mut out,
                    serde_json::json!({"log": log.display().to_string(), "score": score}),
                )?;
            }
        }
        Command::Run {
            check,
            resolve_only,
        } => {
            for (n, line) in std::io::stdin().lock().lines().enumerate() {
                let line = line.map_err(|e| Failure::io(format!("reading stdin: {e}")))?;
                if line.trim().is_empty() {
                    continue;
                }
                let spec: PointSpec = serde_json::from_str(&line).map_err(|e| {
                    Failure::bad_input(format!("line {} of stdin is not a point: {e}", n + 1))
                })?;
                let answer = run_point(&spec, check, resolve_only);
                if check || resolve_only {
                    if let Some(error) = answer.get("error").and_then(|e| e.as_str()) {
                        return Err(Failure::bad_input(format!("point {}: {error}", spec.index)));
                    }
                }
                write(&mut out, answer)?;
            }
        }
    }
    Ok(())
}

/// One point's line: its options and score, or the reason it failed (a failed row, not the end of the sweep).
fn run_point(spec: &PointSpec, check: bool, resolve_only: bool) -> serde_json::Value {
    let point = match spec.resolve() {
        Ok(point) => point,
        Err(f) => return serde_json::json!({"index": spec.index, "error": f.message}),
    };
    if resolve_only {
        return serde_json::json!({"index": spec.index, "point": point});
    }
    let began = std::time::Instant::now();
    let result = point.prepare().and_then(|prepared| {
        if check {
            Ok(None)
        } else {
            prepared.run().map(Some)
        }
    });
    match result {
        Ok(score) => serde_json::json!({
            "index": spec.index,
            "point": point,
            "score": score,
            "seconds": began.elapsed().as_secs_f64(),
        }),
        Err(f) => serde_json::json!({"index": spec.index, "point": point, "error": f.message}),
    }
}
