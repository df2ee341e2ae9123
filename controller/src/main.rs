//! armrt-controller: feedback linearization + one-step MPC.
//!
//! It sleeps until the plant signals a new state, answers it with (v, τ) from the library's control law,
//! and publishes the torque with the answered state's sequence number and stamp.

mod answer;

use answer::{Answerer, Ports, Wait};
use armrt::alloc_count::{self, CountingAllocator};
use armrt::cli::{self, ArmArgs, Failure, GainArgs, RunArgs, ScenarioArgs};
use armrt::control::Law;
use armrt::peer::{self, StartOutcome};
use armrt::protocol::{self, Hello, PeerInfo, ROLE_CONTROLLER};
use armrt::rt::RtArgs;
use armrt::trajectory::Trajectory;
use armrt::{Controller, Joint};
use clap::Parser;
use std::time::Duration;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The armrt controller process: answers every joint state with a torque.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  armrt-controller --run demo --scenario ii --zeta 0.7071 --omega0 4 --priority 79 --cpu 1\n\n\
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LawKind {
    /// The seed's one-step MPC + FL (exact seed behaviour; no limits).
    OneStep,
    /// N-step MPC with the torque limits as constraints (QP by Clarabel), within a time budget.
    Constrained,
}

#[derive(Debug, clap::Args)]
struct LawArgs {
    /// Control law.
    #[arg(long = "law", value_enum, default_value_t = LawKind::OneStep)]
    kind: LawKind,
    /// Constrained law: number of moves N, each held for the seed's horizon h.
    #[arg(long, default_value_t = 10)]
    horizon: usize,
    /// Torque limits "L1,L2", N·m, that the constrained law respects (set them to the plant's).
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true)]
    torque_limit: Option<[f64; 2]>,
    /// Constrained law: time budget of one solve, µs; past it the clamped one-step law is used (counted).
    #[arg(long, default_value_t = 500.0, allow_negative_numbers = true)]
    solve_budget_us: f64,
}

impl LawArgs {
    fn law(&self, controller: Controller) -> Result<Law, Failure> {
        match self.kind {
            LawKind::OneStep => {
                if self.torque_limit.is_some() {
                    return Err(Failure::bad_input(
                        "--torque-limit needs --law constrained (the one-step law has no limits)",
                    ));
                }
                Ok(Law::OneStep(controller))
            }
            LawKind::Constrained => {
                if !(self.solve_budget_us.is_finite() && self.solve_budget_us >= 0.0) {
                    return Err(Failure::bad_input(format!(
                        "--solve-budget-us {} must be a number of µs ≥ 0",
                        self.solve_budget_us
                    )));
                }
                Law::constrained(
                    controller,
                    self.horizon,
                    self.torque_limit.map(Joint::from),
                    Duration::from_secs_f64(self.solve_budget_us * 1e-6),
                )
                .map_err(|e| Failure::bad_input(format!("--law constrained: {e}")))
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum TrajectoryKind {
    /// Constant reference θd (the seed's; setpoint changes are steps too).
    Step,
    /// Minimum-jerk move from the scenario's start to θd.
    MinJerk,
    /// θd + amplitude · sin(2π t / period).
    Sine,
}

#[derive(Debug, clap::Args)]
struct TrajectoryArgs {
    /// Reference trajectory (a function of the state's simulated time, so lockstep stays exact).
    #[arg(long, value_enum, default_value_t = TrajectoryKind::Step)]
    trajectory: TrajectoryKind,
    /// Min-jerk: when the move starts, s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    move_start: f64,
    /// Min-jerk: how long the move takes, s.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    move_duration: f64,
    /// Sine: amplitude "a1,a2", rad.
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true, default_value = "0.5,0.5")]
    amplitude: [f64; 2],
    /// Sine: period, s.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    sine_period: f64,
}

impl TrajectoryArgs {
    fn trajectory(&self, initial: Joint, theta_d: Joint) -> Result<Trajectory, Failure> {
        let trajectory = match self.trajectory {
            TrajectoryKind::Step => Trajectory::Step { theta_d },
            TrajectoryKind::MinJerk => Trajectory::MinJerk {
                from: initial,
                to: theta_d,
                start: self.move_start,
                duration: self.move_duration,
            },
            TrajectoryKind::Sine => Trajectory::Sine {
                center: theta_d,
                amplitude: Joint::from(self.amplitude),
                period: self.sine_period,
            },
        };
        trajectory
            .validate()
            .map_err(|e| Failure::bad_input(format!("--trajectory: {e}")))?;
        Ok(trajectory)
    }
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
    let ports = Ports::open(&node, &args.run.run).map_err(Failure::open_ports)?;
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
            answerer.published
        );
    }
    if let Law::Constrained { mpc, .. } = &answerer.law {
        let s = mpc.stats;
        eprintln!(
            "armrt-controller: constrained MPC (N = {}): {} ticks without active limits, {} solved by Clarabel \
             (at most {} iterations), {} fallbacks to the clamped one-step law (budget {} µs)",
            mpc.horizon(),
            s.unconstrained,
            s.solver,
            s.max_iterations,
            s.fallbacks,
            args.law.solve_budget_us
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

/// One line for the report: which law, which gains, which nominal model, which reference.
fn describe(law: &Law, reference: &Trajectory) -> String {
    let controller = law.controller();
    let (g, a) = (&controller.gains, &controller.nominal);
    let name = match law {
        Law::OneStep(_) => "FL + one-step MPC".to_owned(),
        Law::Constrained { mpc, .. } => format!(
            "FL + constrained MPC N = {} (δ {:.4} s{})",
            mpc.horizon(),
            mpc.delta(),
            mpc.limit()
                .map_or(String::new(), |l| format!(", |τ| ≤ {},{} N·m", l[0], l[1]))
        ),
    };
    let reference = match reference {
        Trajectory::Step { .. } => "step".to_owned(),
        Trajectory::MinJerk { duration, .. } => format!("min-jerk {duration} s"),
        Trajectory::Sine { period, .. } => format!("sine {period} s"),
    };
    format!(
        "armrt-controller {}: {name}, k1 {:.6} k2 {:.6} k3 {:.6}, {reference} reference; nominal m1 {} kg, m2 {} kg, l1 {} m, l2 {} m, g {}",
        env!("CARGO_PKG_VERSION"),
        g.k1,
        g.k2,
        g.k3,
        a.m1(),
        a.m2(),
        a.l1(),
        a.l2(),
        a.g()
    )
}
