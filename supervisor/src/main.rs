//! armrt-supervisor: waits for the plant and the controller, starts the run, records every sample to
//! MCAP, stops the run at the end (or on Ctrl-C) and reports timing, misses and logger loss.

mod handover;
#[cfg(feature = "live")]
mod live;
#[cfg(not(feature = "live"))]
#[path = "live_off.rs"]
mod live;
mod live_timing;
mod memory;
mod outcome;
mod recorder {
    //! The log writer is the library's ([`armrt::log::recorder`]), with the live view as its tap.
    pub use armrt::log::recorder::Split;
    pub type Recorder = armrt::log::recorder::Recorder<crate::live::Live>;
}
use armrt::report;
mod session;
mod steering;

use armrt::cli::{self, Failure, RunArgs};
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;

/// The armrt supervisor: orchestration, MCAP recording and the timing report.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  armrt-supervisor --run demo --duration 3 --out runs\n\n\
                  Writes <out>/<run>.mcap and <out>/<run>.report.json."
)]
pub struct Args {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    config: armrt::cli::config::ConfigArgs,
    /// Length of the run in simulated seconds (ticks = duration × the plant's rate).
    #[arg(long, default_value_t = 3.0, allow_negative_numbers = true)]
    duration: f64,
    /// Folder for the MCAP log and the JSON report (created if missing).
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// How long to wait for the plant and the controller to appear, s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    peer_timeout: f64,
    /// Change the reference at a simulated time: "T:θ1d,θ2d", e.g. 1.5:0.3,-0.2 (repeatable).
    #[arg(long = "setpoint", value_parser = parse_setpoint, allow_hyphen_values = true)]
    setpoints: Vec<(f64, [f64; 2])>,
    /// When the plant or controller dies mid-run: keep recording or end the run (a dead plant always ends it).
    #[arg(long, value_enum, default_value_t = session::OnPeerDeath::Continue)]
    on_peer_death: session::OnPeerDeath,
    /// Fail the run (exit status 6) if it has more deadline misses than this, whatever their cause.
    #[arg(long)]
    max_misses: Option<u64>,
    /// Do not write the MCAP log (the report is still computed from every sample): for benchmarks.
    #[arg(long)]
    no_record: bool,
    /// Split the log into files of about this many MB (<run>_0.mcap, <run>_1.mcap, …), each complete on its own.
    #[arg(long, allow_negative_numbers = true)]
    split_size_mb: Option<f64>,
    /// Split the log into files of this many simulated seconds each, each complete on its own.
    #[arg(long, allow_negative_numbers = true)]
    split_duration: Option<f64>,
    /// How the log's chunks are compressed; auto: zstd in realtime, none in lockstep, where the logger
    /// paces the run (compression took half the supervisor's time per tick: docs/log.md).
    #[arg(long, value_enum, default_value_t = LogCompression::Auto)]
    log_compression: LogCompression,
    /// A log chunk is closed once it holds this many MB (before compression).
    #[arg(long, allow_negative_numbers = true, default_value_t = armrt::log::recorder::Chunking::default().max_bytes as f64 / 1e6)]
    chunk_size_mb: f64,
    /// …and the open chunk is closed and written at least every this many seconds (wall time): a SIGKILLed
    /// supervisor loses at most that much. Each chunk keeps an index entry in memory until the file is finished.
    #[arg(long, allow_negative_numbers = true, default_value_t = armrt::log::recorder::Chunking::default().max_age.as_secs_f64())]
    chunk_max_age: f64,
    /// Print only the final report.
    #[arg(long)]
    quiet: bool,
    /// Serve the run live to Foxglove (WebSocket, ws://HOST:PORT) and take changes from it on
    /// /armrt/steer; `--live` alone: 127.0.0.1:8765, this host only. Port 0: any free port (printed).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765",
          value_parser = parse_listen)]
    live: Option<(String, u16)>,
    /// Apply the accepted changes of an earlier run's log (its /armrt/steering) at the same ticks: a
    /// lockstep replay of a steered run gives the same bits.
    #[arg(long, value_name = "MCAP")]
    steer_from: Option<PathBuf>,
    /// A peer that runs on another host, over a link (docs/distributed.md): it has no iceoryx2 node here,
    /// so it lives while its samples come (repeatable: plant, controller).
    #[arg(long, value_enum)]
    remote: Vec<armrt::report::Peer>,
    /// How long a remote peer may be silent during the run before it is reported gone, s.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    remote_timeout: f64,
    /// Fault injection: once the state of tick SEQ is in, fail as a broken shared-memory port would (the
    /// run ends by that error: report written, peers stopped, exit status 5).
    #[arg(long = "inject-transport-failure", value_name = "SEQ")]
    inject_transport_failure: Option<u64>,
}

/// "HOST:PORT" (an IPv6 host in brackets: "[::1]:8765").
fn parse_listen(s: &str) -> Result<(String, u16), String> {
    let (host, port) = s
        .rsplit_once(':')
        .ok_or_else(|| format!("expected HOST:PORT, got {s:?}"))?;
    let port = port
        .parse()
        .map_err(|_| format!("{port:?} is not a port number (0 to 65535)"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(format!(
            "expected HOST:PORT, got {s:?}: the host is missing"
        ));
    }
    Ok((host.to_owned(), port))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LogCompression {
    Auto,
    None,
    Lz4,
    Zstd,
}

impl Args {
    /// How the log is chunked, checked: chunks of 4 kB to 1 GB, closed at least every hour.
    pub fn chunking(&self, lockstep: bool) -> Result<armrt::log::recorder::Chunking, Failure> {
        use armrt::log::codec::Codec;
        let codec = match self.log_compression {
            LogCompression::Auto if lockstep => Codec::None,
            LogCompression::Auto | LogCompression::Zstd => Codec::Zstd,
            LogCompression::None => Codec::None,
            LogCompression::Lz4 => Codec::Lz4,
        };
        let mb = self.chunk_size_mb;
        if !(mb.is_finite() && (0.004..=1000.0).contains(&mb)) {
            return Err(Failure::bad_input(format!(
                "--chunk-size-mb {mb} must be a number of MB from 0.004 to 1000"
            )));
        }
        let age = self.chunk_max_age;
        if !(age.is_finite() && (1e-3..=3600.0).contains(&age)) {
            return Err(Failure::bad_input(format!(
                "--chunk-max-age {age} must be a number of seconds from 0.001 to 3600"
            )));
        }
        Ok(armrt::log::recorder::Chunking {
            codec,
            max_bytes: (mb * 1e6) as u64,
            max_age: Duration::from_secs_f64(age),
        })
    }

    /// The log's split rule, checked: a size of at least 0.1 MB, a duration of at least one millisecond.
    pub fn split(&self) -> Result<recorder::Split, Failure> {
        let max_bytes = match self.split_size_mb {
            None => None,
            Some(mb) if mb.is_finite() && (0.1..=1e6).contains(&mb) => Some((mb * 1e6) as u64),
            Some(mb) => {
                return Err(Failure::bad_input(format!(
                    "--split-size-mb {mb} must be a number of MB from 0.1 to 1000000"
                )))
            }
        };
        let max_log_ns = match self.split_duration {
            None => None,
            Some(s) if s.is_finite() && (1e-3..=MAX_DURATION_S).contains(&s) => {
                Some((s * 1e9).round() as u64)
            }
            Some(s) => {
                return Err(Failure::bad_input(format!(
                "--split-duration {s} must be a number of seconds from 0.001 to {MAX_DURATION_S}"
            )))
            }
        };
        Ok(recorder::Split {
            max_bytes,
            max_log_ns,
        })
    }
}

/// The longest run accepted, simulated seconds (about three years).
const MAX_DURATION_S: f64 = 1e8;

fn parse_setpoint(s: &str) -> Result<(f64, [f64; 2]), String> {
    let (at, pair) = s
        .split_once(':')
        .ok_or_else(|| format!("expected T:θ1d,θ2d, got {s:?}"))?;
    let at: f64 = at
        .trim()
        .parse()
        .map_err(|_| format!("{at:?} is not a time in seconds"))?;
    if !at.is_finite() || at < 0.0 {
        return Err(format!(
            "setpoint time {at} must be a non-negative number of seconds"
        ));
    }
    Ok((at, cli::parse_pair(pair)?))
}

fn main() -> std::process::ExitCode {
    armrt::cli::config::main::<Args>("supervisor", "armrt-supervisor", run)
}

impl armrt::cli::config::WithConfig for Args {
    fn config_args(&mut self) -> &mut armrt::cli::config::ConfigArgs {
        &mut self.config
    }
}

fn run(args: Args) -> Result<(), Failure> {
    let peer_timeout = check(&args)?;
    if args.run.check {
        return Ok(());
    }
    std::fs::create_dir_all(&args.out).map_err(|e| {
        Failure::bad_input(format!(
            "--out: cannot create output folder {}: {e}",
            args.out.display()
        ))
    })?;
    let stop = armrt::node::handshake::install_stop_flag()?;
    // Before the peers: a viewer may connect while the run is still being set up.
    let live = match &args.live {
        Some((host, port)) => Some(start_live(host, *port)?),
        None => None,
    };

    let mut session = session::Session::open(&args.run.run).map_err(Failure::open_ports)?;
    let peers = session.await_peers(peer_timeout, &stop)?;
    let Some(peers) = peers else {
        return Ok(());
    };
    let recorded = session.record(&args, &peers, live, &stop)?;
    let failures = publish(&args, recorded);
    outcome::first_of(failures)
}

/// Every option that can be wrong, before anything is opened; the peer timeout.
fn check(args: &Args) -> Result<std::time::Duration, Failure> {
    if args.remote.contains(&armrt::report::Peer::Supervisor) {
        return Err(Failure::bad_input(
            "--remote supervisor: the supervisor is this process; --remote names the plant or the controller",
        ));
    }
    // The upper bound keeps every tick's nominal time t_0 + k·T within a u64 of nanoseconds.
    if !(args.duration > 0.0 && args.duration <= MAX_DURATION_S) {
        return Err(Failure::bad_input(format!(
            "--duration {} s must be a positive number of seconds, at most {MAX_DURATION_S:e}",
            args.duration
        )));
    }
    if let Some((at, _)) = args.setpoints.iter().find(|(at, _)| *at >= args.duration) {
        return Err(Failure::bad_input(format!(
            "--setpoint at {at} s is not inside the run (--duration {} s): it would never apply",
            args.duration
        )));
    }
    if args.setpoints.len() > armrt::protocol::MAX_SETPOINTS {
        return Err(Failure::bad_input(format!(
            "{} --setpoint options: at most {} per run",
            args.setpoints.len(),
            armrt::protocol::MAX_SETPOINTS
        )));
    }
    let peer_timeout = cli::timeout("--peer-timeout", args.peer_timeout)?;
    cli::timeout("--remote-timeout", args.remote_timeout)?;
    args.split()?;
    args.chunking(false)?;
    Ok(peer_timeout)
}

fn start_live(host: &str, port: u16) -> Result<live::Live, Failure> {
    let live = live::Live::start(host, port).map_err(Failure::bad_input)?;
    let host = if host.contains(':') {
        format!("[{host}]")
    } else {
        host.to_owned()
    };
    eprintln!(
        "armrt-supervisor: live view on ws://{host}:{} (open it in Foxglove)",
        live.port()
    );
    Ok(live)
}

/// The text report on stdout, then the JSON beside the log; every failure of the run, in order.
fn publish(args: &Args, recorded: session::Recorded) -> Vec<Failure> {
    let session::Recorded {
        report,
        log_failure,
        live,
        failures: run_failures,
    } = recorded;
    let json_path = args.out.join(format!("{}.report.json", args.run.run));
    // The text report first: it must reach the user even when the output folder cannot take the JSON.
    // A closed stdout (a pager quit early) must not turn a finished run into a failure.
    use std::io::Write as _;
    let mut stdout = std::io::stdout();
    let _ = write!(stdout, "{}", report.text());
    let mut failures = outcome::failures(&report, args.max_misses);
    failures.extend(run_failures);
    if let Some(failure) = log_failure {
        failures.push(Failure::io(format!(
            "the log is incomplete: {failure} (the run itself completed; the report above is whole)"
        )));
    }
    match serde_json::to_string_pretty(&report) {
        Ok(json) => match std::fs::write(&json_path, json + "\n") {
            Ok(()) => {
                let _ = writeln!(stdout, "  report: {}", json_path.display());
            }
            Err(e) => failures.push(Failure::io(format!(
                "cannot write {}: {e}",
                json_path.display()
            ))),
        },
        Err(e) => failures.push(Failure::io(format!("cannot encode the report: {e}"))),
    }
    // After the report: closing the viewers' connections waits a moment for each.
    drop(live);
    failures
}
