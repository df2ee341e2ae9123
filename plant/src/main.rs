//! armrt-plant: the arm simulator, the pipeline's clock master.
//!
//! Each tick k it integrates x_k from x_{k−1} with the torque that answered state k−1 (or the fallback
//! if that torque missed its deadline), publishes x_k and reports the tick's timing.

mod ticker;
mod variant;

use armrt::alloc_count::{self, CountingAllocator};
use armrt::cli::{self, ArmArgs, Failure, RunArgs, ScenarioArgs};
use armrt::peer::{self, StartOutcome};
use armrt::protocol::{self, Hello, PeerInfo, MODE_LOCKSTEP, MODE_REALTIME, ROLE_PLANT};
use armrt::rt::RtArgs;
use clap::{Parser, ValueEnum};
use ticker::{Clock, Ended, Fallback, Plant, Ports, Strategy, Wait, Watchdog};
use variant::VariantArgs;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    /// Absolute-deadline periodic ticks on CLOCK_MONOTONIC.
    Realtime,
    /// Wait for each torque instead of the clock: deterministic, as fast as the processes go.
    Lockstep,
}

/// The armrt plant process: simulates the two-link arm and publishes its joint state every tick.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  armrt-plant --run demo --scenario ii --rate 1000 --mode realtime"
)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    config: armrt::config::ConfigArgs,
    #[command(flatten)]
    arm: ArmArgs,
    #[command(flatten)]
    scenario: ScenarioArgs,
    #[command(flatten)]
    variant: VariantArgs,
    /// Tick rate, Hz.
    #[arg(long, default_value_t = 1000.0, allow_negative_numbers = true)]
    rate: f64,
    /// Deadline for the torque after its state, µs (default: one period; must not exceed it).
    #[arg(long, allow_negative_numbers = true)]
    deadline_us: Option<f64>,
    #[arg(long, value_enum, default_value_t = Mode::Realtime)]
    mode: Mode,
    /// Torque applied when the answer to the last state is late or missing.
    #[arg(long, value_enum, default_value_t = Fallback::Hold)]
    fallback: Fallback,
    #[command(flatten)]
    rt: RtArgs,
    /// Realtime: how to wait for each tick time.
    #[arg(long, value_enum, default_value_t = Clock::Sleep)]
    clock: Clock,
    /// Hybrid clock: wake this many µs early and spin to the tick time.
    #[arg(long, default_value_t = 100.0, allow_negative_numbers = true)]
    spin_margin_us: f64,
    /// Lockstep: how to wait for each torque.
    #[arg(long, value_enum, default_value_t = Wait::Block)]
    wait: Wait,
    /// Enter safe mode after this many consecutive late or missing torques while the plant was on time (0: never).
    #[arg(long, default_value_t = 20)]
    safe_after: u32,
    /// Leave safe mode after this many consecutive on-time torques (0: stay in safe mode to the end of the run).
    #[arg(long, default_value_t = 100)]
    recover_after: u32,
    /// Safe mode's braking gain Kd in τ = G(θ) − Kd θ̇, N·m·s/rad.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    safe_damping: f64,
    /// Print the heap allocations made inside the tick loop at exit (expected: 0).
    #[arg(long)]
    report_allocations: bool,
    /// How long to wait for the supervisor's Start, and in lockstep for each torque, s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    peer_timeout: f64,
}

fn main() -> std::process::ExitCode {
    armrt::config::main::<Args>("plant", "armrt-plant", run)
}

impl armrt::config::WithConfig for Args {
    fn config_args(&mut self) -> &mut armrt::config::ConfigArgs {
        &mut self.config
    }
}

fn run(args: Args) -> Result<(), Failure> {
    let model = args.variant.model(args.arm.params()?)?;
    let noise = args.variant.noise()?;
    let (initial, _) = args.scenario.resolve()?;
    let period_ns = cli::period_ns_from_rate(args.rate)?;
    let deadline_ns = deadline_ns(args.deadline_us, period_ns)?;
    let peer_timeout = cli::timeout("--peer-timeout", args.peer_timeout)?;
    if !args.safe_damping.is_finite() || args.safe_damping <= 0.0 {
        return Err(Failure::bad_input(format!(
            "--safe-damping {} must be a positive number of N·m·s/rad",
            args.safe_damping
        )));
    }
    let spin_margin_ns = match args.clock {
        Clock::Hybrid => spin_margin_ns(args.spin_margin_us, period_ns)?,
        Clock::Sleep => 0,
    };
    let stop = peer::install_stop_flag()?;
    // Real-time set-up first: a refused request stops the process before it touches shared memory.
    let _rt = args.rt.apply()?;

    let node = protocol::node("plant", &args.run.run).map_err(Failure::transport)?;
    let sleeps_on_torque = args.mode == Mode::Lockstep && args.wait == Wait::Block;
    let ports = Ports::open(&node, &args.run.run, sleeps_on_torque).map_err(Failure::open_ports)?;
    let hello = Hello {
        role: ROLE_PLANT,
        protocol_version: protocol::PROTOCOL_VERSION,
        pid: std::process::id(),
        mode: match args.mode {
            Mode::Realtime => MODE_REALTIME,
            Mode::Lockstep => MODE_LOCKSTEP,
        },
        period_ns,
        deadline_ns,
    };
    let greeting = peer::Greeting {
        info_pub: &ports.info,
        info: PeerInfo::new(
            ROLE_PLANT,
            &args.variant.describe(&model, args.rate, args.mode),
        ),
        hello_pub: &ports.hello,
        hello,
    };
    let (ticks, start_at_ns) =
        match peer::await_start(&greeting, &ports.control, &stop, peer_timeout, |_| {})? {
            StartOutcome::Start { ticks, start_at_ns } => (ticks, start_at_ns),
            StartOutcome::Stopped => return Ok(()),
        };
    // Every tick's nominal time t_0 + k·T (t_0 a period from now at the latest) must fit in a u64.
    let horizon = ticks
        .checked_add(1)
        .and_then(|n| n.checked_mul(period_ns))
        .and_then(|span| span.checked_add(start_at_ns.max(armrt::timing::monotonic_ns())));
    if horizon.is_none() {
        return Err(Failure::peer(format!(
            "the supervisor's Start asks for {ticks} ticks: their times overflow the clock"
        )));
    }

    let strategy = Strategy {
        clock: args.clock,
        spin_margin_ns,
        wait: args.wait,
    };
    let watchdog = Watchdog {
        safe_after: (args.safe_after > 0).then_some(args.safe_after),
        recover_after: (args.recover_after > 0).then_some(args.recover_after),
        damping: args.safe_damping,
    };
    let mut plant = Plant::new(
        model,
        noise,
        initial,
        period_ns,
        deadline_ns,
        args.fallback,
        strategy,
        watchdog,
    );
    ports.connect_now().map_err(Failure::transport)?;
    let window = alloc_count::open_realtime_window();
    let ended = match args.mode {
        Mode::Realtime => plant.run_realtime(&ports, ticks, start_at_ns, &stop),
        Mode::Lockstep => plant.run_lockstep(&ports, ticks, &stop, peer_timeout),
    };
    let allocations = window.close();
    let ended = ended?;
    if args.report_allocations {
        eprintln!(
            "armrt-plant: {} heap allocations in the tick loop ({} pool blocks, {} samples published)",
            allocations.heap,
            allocations.pool,
            plant.published
        );
    }
    if ended != Ended::StopCommand {
        peer::await_stop(&ports.control, peer::linger(&stop));
    }
    Ok(())
}

fn spin_margin_ns(us: f64, period_ns: u64) -> Result<u64, Failure> {
    let ns = us * 1e3;
    if !ns.is_finite() || ns < 0.0 || ns.round() as u64 >= period_ns {
        return Err(Failure::bad_input(format!(
            "--spin-margin-us {us} must be at least 0 and shorter than the period ({} µs)",
            period_ns as f64 / 1e3
        )));
    }
    Ok(ns.round() as u64)
}

fn deadline_ns(deadline_us: Option<f64>, period_ns: u64) -> Result<u64, Failure> {
    let Some(us) = deadline_us else {
        return Ok(period_ns);
    };
    let ns = us * 1e3;
    // Checked after rounding to whole nanoseconds: 0.0004 µs would become a deadline of 0.
    if !ns.is_finite() || ns.round() < 1.0 {
        return Err(Failure::bad_input(format!(
            "--deadline-us {us} must be a positive number of microseconds (at least 0.001)"
        )));
    }
    if ns.round() as u64 > period_ns {
        return Err(Failure::bad_input(format!(
            "--deadline-us {us} is longer than the period ({} µs): a torque that late answers a state that is already gone",
            period_ns as f64 / 1e3
        )));
    }
    Ok(ns.round() as u64)
}
