//! Baseline for the benchmark: a raw iceoryx2 ping-pong between two processes with the pipeline's own
//! payloads (StateSample out, TorqueSample back), services and QoS, and no control law.
//!
//! pong: target/release/examples/pingpong --role pong --run R [--wait block|spin] [--cpu N] [--priority P]
//! ping: target/release/examples/pingpong --role ping --run R --samples N [--period-us P] [same options]
//!
//! ping prints one JSON line: one-way latency (ping publish → pong took it, CLOCK_MONOTONIC on both
//! sides), round-trip latency, and round trips per second.

use armrt::cli::{self, Failure};
use armrt::node::clock::{monotonic_ns, sleep_until_ns};
use armrt::protocol::{self, StateSample, TorqueSample};
use armrt::report::timing::LatencyHistogram;
use armrt::rt::RtArgs;
use clap::{Parser, ValueEnum};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum RoleArg {
    Ping,
    Pong,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum WaitArg {
    Block,
    Spin,
}

#[derive(Debug, Parser)]
struct Args {
    #[arg(long, value_enum)]
    role: RoleArg,
    #[arg(long)]
    run: String,
    #[arg(long, value_enum, default_value_t = WaitArg::Block)]
    wait: WaitArg,
    #[arg(long, default_value_t = 10_000)]
    samples: u64,
    /// Pace the pings at this period (0: back to back, for the round-trip rate).
    #[arg(long, default_value_t = 0)]
    period_us: u64,
    #[command(flatten)]
    rt: RtArgs,
}

fn main() -> std::process::ExitCode {
    cli::report_failure("pingpong", run(Args::parse()))
}

fn run(args: Args) -> Result<(), Failure> {
    let run = protocol::validate_run_name(&args.run)
        .map_err(|e| Failure::bad_input(e.to_string()))?
        .to_owned();
    let node = protocol::node("pingpong", &run).map_err(Failure::transport)?;
    let t = |e: protocol::Error| Failure::transport(e);
    let ping_pub = protocol::publisher::<_, StateSample>(&node, &run, "bench-ping");
    let pong_pub = protocol::publisher::<_, TorqueSample>(&node, &run, "bench-pong");
    let deadline = Instant::now() + Duration::from_secs(30);
    match args.role {
        RoleArg::Pong => {
            let sub =
                protocol::subscriber::<StateSample>(&node, &run, "bench-ping", 16).map_err(t)?;
            let publisher = pong_pub.map_err(t)?;
            let listener = protocol::listener(&node, &run, "bench-ping-ready").map_err(t)?;
            let notifier = protocol::notifier(&node, &run, "bench-pong-ready").map_err(t)?;
            let _rt = args.rt.apply()?;
            let mut answered = 0;
            while answered < args.samples && Instant::now() < deadline {
                if args.wait == WaitArg::Block {
                    protocol::wait_event(&listener, Duration::from_millis(100))
                        .map_err(|e| Failure::transport(format!("{e:?}")))?;
                }
                while let Some(s) = sub
                    .receive()
                    .map_err(|e| Failure::transport(format!("{e:?}")))?
                {
                    let receive_ns = monotonic_ns();
                    let ping = *s.payload();
                    drop(s);
                    let pong = TorqueSample {
                        seq: ping.seq,
                        state_stamp_ns: ping.stamp_ns,
                        receive_ns,
                        stamp_ns: monotonic_ns(),
                        ..Default::default()
                    };
                    protocol::send(&publisher, pong)
                        .map_err(|e| Failure::transport(format!("{e:?}")))?;
                    notifier
                        .notify()
                        .map_err(|e| Failure::transport(format!("{e:?}")))?;
                    answered += 1;
                }
            }
            Ok(())
        }
        RoleArg::Ping => {
            let publisher = ping_pub.map_err(t)?;
            let sub =
                protocol::subscriber::<TorqueSample>(&node, &run, "bench-pong", 16).map_err(t)?;
            let listener = protocol::listener(&node, &run, "bench-pong-ready").map_err(t)?;
            let notifier = protocol::notifier(&node, &run, "bench-ping-ready").map_err(t)?;
            // Wait for the pong side to be there.
            let service =
                protocol::open_topic::<_, StateSample>(&node, &run, "bench-ping").map_err(t)?;
            use iceoryx2::prelude::PortFactory;
            while service.dynamic_config().number_of_subscribers() == 0 {
                if Instant::now() > deadline {
                    return Err(Failure::peer("no pong process appeared"));
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            std::thread::sleep(Duration::from_millis(50));
            let _rt = args.rt.apply()?;
            let mut one_way = LatencyHistogram::new();
            let mut round_trip = LatencyHistogram::new();
            let period_ns = args.period_us * 1_000;
            let began = monotonic_ns();
            let mut next = began + period_ns;
            for seq in 0..args.samples {
                if period_ns > 0 {
                    sleep_until_ns(next);
                    next += period_ns;
                }
                let sent = monotonic_ns();
                let ping = StateSample {
                    seq,
                    stamp_ns: sent,
                    ..Default::default()
                };
                protocol::send(&publisher, ping)
                    .map_err(|e| Failure::transport(format!("{e:?}")))?;
                notifier
                    .notify()
                    .map_err(|e| Failure::transport(format!("{e:?}")))?;
                loop {
                    if let Some(s) = sub
                        .receive()
                        .map_err(|e| Failure::transport(format!("{e:?}")))?
                    {
                        let now = monotonic_ns();
                        let pong = *s.payload();
                        if pong.seq == seq {
                            one_way.record(pong.receive_ns.saturating_sub(pong.state_stamp_ns));
                            round_trip.record(now - sent);
                            break;
                        }
                        continue;
                    }
                    if Instant::now() > deadline {
                        return Err(Failure::peer("the pong process stopped answering"));
                    }
                    if args.wait == WaitArg::Block {
                        protocol::wait_event(&listener, Duration::from_millis(100))
                            .map_err(|e| Failure::transport(format!("{e:?}")))?;
                    }
                }
            }
            let elapsed_s = (monotonic_ns() - began) as f64 / 1e9;
            let out = serde_json::json!({
                "one_way_ns": one_way.percentiles(),
                "round_trip_ns": round_trip.percentiles(),
                "round_trips_per_s": args.samples as f64 / elapsed_s,
            });
            println!("{out}");
            Ok(())
        }
    }
}
