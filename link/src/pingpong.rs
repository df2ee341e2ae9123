//! `armrt-link pingpong`: raw Zenoh's round trip, the baseline armrt's sense-to-actuate across hosts is
//! measured against. It is Zenoh's own z_ping/z_pong (zenoh/examples) with armrt's sample size and
//! express publishers: `pong` answers every ping from its subscriber callback, `ping` sends one sample,
//! waits for its echo and records the round trip; no armrt code on the path.

use clap::{Parser, Subcommand};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(
    name = "armrt-link pingpong",
    about = "Raw Zenoh ping/pong round trip (the baseline)"
)]
struct Args {
    #[command(subcommand)]
    role: Side,
    /// Zenoh endpoint to listen on (e.g. tcp/10.0.0.1:7447).
    #[arg(long, global = true)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to.
    #[arg(long, global = true)]
    connect: Vec<String>,
}

#[derive(Debug, Subcommand)]
enum Side {
    /// Answers every ping until SIGINT/SIGTERM.
    Pong,
    /// Sends pings one at a time and prints the round-trip percentiles.
    Ping {
        /// Round trips measured (after the warm-up).
        #[arg(long, default_value_t = 3000)]
        samples: u64,
        /// Round trips before measuring.
        #[arg(long, default_value_t = 200)]
        warmup: u64,
        /// Payload bytes (armrt's StateSample is 88).
        #[arg(long, default_value_t = 88)]
        size: usize,
        /// Pause between round trips, µs (armrt at 1 kHz sends one state per 1000 µs).
        #[arg(long, default_value_t = 1000)]
        interval_us: u64,
    },
}

fn session(args: &Args) -> Result<zenoh::Session, String> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| format!("zenoh config {key} = {value}: {e}"))
    };
    set(&mut config, "mode", "\"peer\"".into())?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    let list = |endpoints: &[String]| {
        format!(
            "[{}]",
            endpoints
                .iter()
                .map(|e| format!("{e:?}"))
                .collect::<Vec<_>>()
                .join(",")
        )
    };
    set(&mut config, "listen/endpoints", list(&args.listen))?;
    set(&mut config, "connect/endpoints", list(&args.connect))?;
    zenoh::open(config)
        .wait()
        .map_err(|e| format!("cannot open the Zenoh session: {e}"))
}

/// `armrt-link pingpong ARGS…` (`argv` from the word `pingpong` on).
pub fn main(argv: impl IntoIterator<Item = std::ffi::OsString>) -> ExitCode {
    let args = Args::parse_from(argv);
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("armrt-link pingpong: error: {e}");
            ExitCode::from(armrt::cli::exit::TRANSPORT)
        }
    }
}

fn run(args: &Args) -> Result<(), String> {
    let session = session(args)?;
    match args.role {
        Side::Pong => pong(&session),
        Side::Ping {
            samples,
            warmup,
            size,
            interval_us,
        } => ping(&session, samples, warmup, size.max(8), interval_us),
    }
}

fn fail(what: &str) -> impl Fn(zenoh::Error) -> String + '_ {
    move |e| format!("{what}: {e}")
}

/// Echoes every ping until SIGINT or SIGTERM.
fn pong(session: &zenoh::Session) -> Result<(), String> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&stop))
            .map_err(|e| format!("signal handler: {e}"))?;
    }
    let publisher = session
        .declare_publisher("armrt-pingpong/pong")
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(fail("declaring the pong publisher"))?;
    let _subscriber = session
        .declare_subscriber("armrt-pingpong/ping")
        .callback(move |sample| {
            let _ = publisher.put(sample.payload().clone()).wait();
        })
        .wait()
        .map_err(fail("declaring the ping subscriber"))?;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

/// A ping of `size` bytes carrying its number in its first 8: only its own echo ends its round trip, so an
/// echo left over from the start-up pings must not end the next one early.
fn numbered(n: u64, size: usize) -> Vec<u8> {
    let mut payload = vec![0u8; size];
    payload[..8].copy_from_slice(&n.to_le_bytes());
    payload
}

fn number_of(sample: &zenoh::sample::Sample) -> Option<u64> {
    let bytes = sample.payload().to_bytes();
    bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .map(u64::from_le_bytes)
}

/// `warmup + samples` round trips, one every `interval_us`; prints the percentiles of the last `samples`.
fn ping(
    session: &zenoh::Session,
    samples: u64,
    warmup: u64,
    size: usize,
    interval_us: u64,
) -> Result<(), String> {
    let subscriber = session
        .declare_subscriber("armrt-pingpong/pong")
        .wait()
        .map_err(fail("declaring the pong subscriber"))?;
    let publisher = session
        .declare_publisher("armrt-pingpong/ping")
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(fail("declaring the ping publisher"))?;
    // Until pong answers: a ping sent before its subscriber matches is lost.
    let waited = Instant::now();
    loop {
        publisher
            .put(numbered(u64::MAX, size))
            .wait()
            .map_err(fail("ping"))?;
        if subscriber
            .recv_timeout(Duration::from_millis(100))
            .map_err(fail("pong"))?
            .is_some()
        {
            break;
        }
        if waited.elapsed() > Duration::from_secs(20) {
            return Err("no pong answered within 20 s".into());
        }
    }
    let mut rtt = hdrhistogram::Histogram::<u64>::new(3).map_err(|e| e.to_string())?;
    for i in 0..warmup + samples {
        let sent = Instant::now();
        publisher
            .put(numbered(i, size))
            .wait()
            .map_err(fail("ping"))?;
        loop {
            match subscriber
                .recv_timeout(Duration::from_secs(1))
                .map_err(fail("pong"))?
            {
                Some(echo) if number_of(&echo) == Some(i) => break,
                Some(_) => {}
                None => return Err(format!("round trip {i}: no pong within 1 s")),
            }
        }
        let ns = sent.elapsed().as_nanos() as u64;
        if i >= warmup {
            rtt.record(ns).map_err(|e| e.to_string())?;
        }
        let next = sent + Duration::from_micros(interval_us);
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
    }
    let us = |q: f64| rtt.value_at_quantile(q) as f64 / 1000.0;
    println!(
        "zenoh round trip ({size} B, {samples} samples): p50 {:.1} us, p90 {:.1} us, p99 {:.1} us, max {:.1} us",
        us(0.5),
        us(0.9),
        us(0.99),
        rtt.max() as f64 / 1000.0
    );
    Ok(())
}
