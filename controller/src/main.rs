//! armrt-controller: feedback linearization + the seed's one-step MPC, or the constrained N-step MPC.
//!
//! It sleeps until the plant signals a new state, answers it with (v, τ) from the library's control law,
//! and publishes the torque with the answered state's sequence number and stamp.

mod answer;
mod law_options;

use answer::{Answerer, Ports, Wait};
use armrt::alloc_count::{self, CountingAllocator};
use armrt::cli::{self, ArmArgs, Failure, GainArgs, RunArgs, ScenarioArgs};
use armrt::control::Law;
use armrt::peer::{self, StartOutcome};
use armrt::protocol::{self, Hello, PeerInfo, ROLE_CONTROLLER};
use armrt::rt::RtArgs;
use clap::Parser;
use law_options::{describe, LawArgs, TrajectoryArgs};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The armrt controller process: answers every joint state with a torque.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  armrt-controller --run demo --scenario ii --zeta 0.7071 --omega0 4 --priority 79 --cpu 1\n  armrt-controller --run demo --scenario ii --law constrained --horizon 10 --torque-limit 50,50\n\n\
                  The nominal model (--m1 … --g) defaults to the plant's defaults; set it to model a mismatch."
)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    config: armrt::config::ConfigArgs,
    /// The controller's nominal arm model.
    #[command(flatten)]
    nominal: ArmArgs,
    /// The reference comes from the scenario (or --theta-d); the initial state options are ignored.
    #[command(flatten)]
    scenario: ScenarioArgs,
    #[command(flatten)]
    gains: GainArgs,
    #[command(flatten)]
    law: LawArgs,
    #[command(flatten)]
    trajectory: TrajectoryArgs,
    #[command(flatten)]
    rt: RtArgs,
    /// How to wait for the next state.
    #[arg(long, value_enum, default_value_t = Wait::Block)]
    wait: Wait,
    /// Fault injection: hold the answer to state SEQ back by US microseconds ("SEQ:US", repeatable).
    #[arg(long = "inject-delay", value_parser = parse_delay)]
    inject_delays: Vec<(u64, u64)>,
    /// Print the heap allocations made inside the answer loop at exit (expected: 0).
    #[arg(long)]
    report_allocations: bool,
    /// How long to wait for the supervisor's Start, and the longest gap between states before the
    /// plant is reported stale (exit status 3), s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    peer_timeout: f64,
}

fn parse_delay(s: &str) -> Result<(u64, u64), String> {
    let (seq, us) = s
        .split_once(':')
        .ok_or_else(|| format!("expected SEQ:US, got {s:?}"))?;
    let seq = seq
        .trim()
        .parse()
        .map_err(|_| format!("{seq:?} is not a tick number"))?;
    let us: u64 = us
        .trim()
        .parse()
        .map_err(|_| format!("{us:?} is not a whole number of µs"))?;
    if us > 10_000_000 {
        return Err(format!("delay {us} µs is longer than 10 s"));
    }
    Ok((seq, us * 1_000))
}

fn main() -> std::process::ExitCode {
    armrt::config::main::<Args>("controller", "armrt-controller", run)
}

impl armrt::config::WithConfig for Args {
    fn config_args(&mut self) -> &mut armrt::config::ConfigArgs {
        &mut self.config
    }
}

fn run(args: Args) -> Result<(), Failure> {
    let controller = args.gains.controller(args.nominal.params()?)?;
    let (initial, theta_d) = args.scenario.resolve()?;
    let reference = args.trajectory.trajectory(initial.theta, theta_d)?;
    let law = args.law.law(controller)?;
    let description = describe(&law, &reference);
    let peer_timeout = cli::timeout("--peer-timeout", args.peer_timeout)?;
    let stop = peer::install_stop_flag()?;
    // Real-time set-up first: a refused request stops the process before it touches shared memory.
    let _rt = args.rt.apply()?;

    let node = protocol::node("controller", &args.run.run).map_err(Failure::transport)?;
    let ports = Ports::open(&node, &args.run.run, args.wait).map_err(Failure::open_ports)?;
    let hello = Hello {
        role: ROLE_CONTROLLER,
        protocol_version: protocol::PROTOCOL_VERSION,
        pid: std::process::id(),
        mode: 0,
        period_ns: 0,
        deadline_ns: 0,
    };
    let mut answerer = Answerer::new(law, reference, args.inject_delays.clone());
    let greeting = peer::Greeting {
        info_pub: &ports.info,
        info: PeerInfo::new(ROLE_CONTROLLER, &description),
        hello_pub: &ports.hello,
        hello,
    };
    let started = peer::await_start(&greeting, &ports.control, &stop, peer_timeout, |cmd| {
        answerer.on_command(cmd);
    })?;
    if let StartOutcome::Stopped = started {
        return Ok(());
    }

    ports.connect_now().map_err(Failure::transport)?;
    let window = alloc_count::open_realtime_window();
    let served = answerer.serve(&ports, &stop, args.wait, peer_timeout);
    let allocations = window.close();
    let stopped_by_supervisor = served?;
    if !stopped_by_supervisor {
        peer::await_stop(&ports.control, peer::linger(&stop));
    }
    if args.report_allocations {
        eprintln!(
            "armrt-controller: {} heap allocations in the answer loop ({} pool blocks, {} samples published)",
            allocations.heap,
            allocations.pool,
            answerer.published + answerer.stats_published
        );
    }
    if let Law::Constrained { mpc, .. } = &answerer.law {
        let s = mpc.stats;
        eprintln!(
            "armrt-controller: constrained MPC (N = {}): {} ticks without active limits, {} solved by the \
             warm-started active set, {} by Clarabel (at most {} iterations), {} fallbacks to the clamped \
             one-step law (budget {} µs)",
            mpc.horizon(),
            s.unconstrained,
            s.active_set,
            s.solver,
            s.max_iterations,
            s.fallbacks,
            args.law.solve_budget_us()
        );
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
