//! armrt-controller: feedback linearization + one-step MPC.
//!
//! It sleeps until the plant signals a new state, answers it with (v, τ) from the library's control law,
//! and publishes the torque with the answered state's sequence number and stamp.

mod answer;

use answer::{Answerer, Ports};
use armrt::cli::{self, ArmArgs, Failure, GainArgs, RunArgs, ScenarioArgs};
use armrt::peer::{self, StartOutcome};
use armrt::protocol::{self, Hello, ROLE_CONTROLLER};
use clap::Parser;

/// The armrt controller process: answers every joint state with a torque.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  armrt-controller --run demo --scenario ii --zeta 0.7071 --omega0 4\n\n\
                  The nominal model (--m1 … --g) defaults to the plant's defaults; set it to model a mismatch."
)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The controller's nominal arm model.
    #[command(flatten)]
    nominal: ArmArgs,
    /// The reference comes from the scenario (or --theta-d); the initial state options are ignored.
    #[command(flatten)]
    scenario: ScenarioArgs,
    #[command(flatten)]
    gains: GainArgs,
    /// How long to wait for the supervisor's Start, s.
    #[arg(long, default_value_t = 10.0)]
    peer_timeout: f64,
}

fn main() -> std::process::ExitCode {
    cli::report_failure("armrt-controller", run(Args::parse()))
}

fn run(args: Args) -> Result<(), Failure> {
    let controller = args.gains.controller(args.nominal.params()?)?;
    let (_, theta_d) = args.scenario.resolve()?;
    let peer_timeout = cli::timeout("--peer-timeout", args.peer_timeout)?;
    let stop = peer::install_stop_flag()?;

    let node = protocol::node("controller", &args.run.run).map_err(Failure::transport)?;
    let ports = Ports::open(&node, &args.run.run).map_err(Failure::transport)?;
    let hello = Hello {
        role: ROLE_CONTROLLER,
        protocol_version: protocol::PROTOCOL_VERSION,
        pid: std::process::id(),
        mode: 0,
        period_ns: 0,
    };
    let mut answerer = Answerer::new(controller, theta_d);
    let started = peer::await_start(
        &ports.hello,
        &ports.control,
        hello,
        &stop,
        peer_timeout,
        |cmd| {
            answerer.on_command(cmd);
        },
    )?;
    if let StartOutcome::Stopped = started {
        return Ok(());
    }
    let stopped_by_supervisor = answerer.serve(&ports, &stop)?;
    if !stopped_by_supervisor {
        peer::await_stop(&ports.control, peer::linger(&stop));
    }
    if answerer.rejected_states > 0 {
        eprintln!(
            "armrt-controller: refused {} non-finite states (no torque was computed from them)",
            answerer.rejected_states
        );
    }
    if answerer.refused_setpoints > 0 {
        eprintln!(
            "armrt-controller: refused {} setpoint changes beyond the {} that can be queued",
            answerer.refused_setpoints,
            protocol::MAX_SETPOINTS
        );
    }
    Ok(())
}
