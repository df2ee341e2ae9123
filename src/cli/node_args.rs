//! The command line of the node runtime: the options every plant and controller process takes besides its
//! physics or its law, and the runtime's choices as option values. The runtime itself (crate::node) knows no
//! command line.

use super::RunArgs;
use crate::node::kinds::{Clock, Fallback, MissKind, Mode, TorqueClock, Wait};

/// A plain enum as an option value: its variants, their names on the command line and their help.
macro_rules! value_enum {
    ($ty:ident, $(($variant:expr, $name:literal, $help:literal)),+ $(,)?) => {
        impl clap::ValueEnum for $ty {
            fn value_variants<'a>() -> &'a [Self] {
                &[$($variant),+]
            }

            fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
                [$(($variant, $name, $help)),+]
                    .into_iter()
                    .find(|(variant, _, _)| variant == self)
                    .map(|(_, name, help)| clap::builder::PossibleValue::new(name).help(help))
            }
        }
    };
}

value_enum!(
    Wait,
    (
        Wait::Block,
        "block",
        "Sleep on the peer's ready event (no CPU use while idle)."
    ),
    (
        Wait::Spin,
        "spin",
        "Poll the queue in a tight loop: lowest latency, one CPU fully busy."
    ),
);

value_enum!(
    Fallback,
    (Fallback::Hold, "hold", "Keep the last applied torque."),
    (Fallback::Zero, "zero", "Apply zero torque."),
);

value_enum!(
    Mode,
    (
        Mode::Realtime,
        "realtime",
        "Absolute-deadline periodic ticks on CLOCK_MONOTONIC."
    ),
    (
        Mode::Lockstep,
        "lockstep",
        "Wait for each torque instead of the clock: deterministic, as fast as the processes go."
    ),
);

value_enum!(Clock,
            (Clock::Sleep, "sleep", "clock_nanosleep to t_k (absolute)."),
            (Clock::Hybrid, "hybrid", "clock_nanosleep to t_k − spin margin, then spin on the clock to t_k: trades CPU for jitter."),
);

value_enum!(TorqueClock,
            (TorqueClock::Controller, "controller", "The controller's publish stamp: one host, one CLOCK_MONOTONIC. The plant looks at the torque only when it wakes for the next tick."),
            (TorqueClock::Arrival, "arrival", "When the torque arrived here, on the plant's clock: the plant waits for each torque until its deadline. For a controller on another host, whose clock means nothing here."),
);

value_enum!(
    MissKind,
    (
        MissKind::Missing,
        "missing",
        "Nothing came: the fallback, and the watchdog's torque timeout runs on."
    ),
    (
        MissKind::Late,
        "late",
        "It came after the deadline: the fallback, but the torque timeout sees an answer."
    ),
);

/// The real-time options every tick loop accepts.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RtArgs {
    /// Run under SCHED_FIFO at this priority (1-99).
    #[arg(long)]
    pub priority: Option<i32>,
    /// Pin the process to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Lock all memory (mlockall) before the loop.
    #[arg(long)]
    pub mlock: bool,
    /// Hold /dev/cpu_dma_latency at this many µs while running (0: keep CPUs out of deep idle states,
    /// as cyclictest does by default; waking an idle vCPU is what costs most on a VM).
    #[arg(long)]
    pub cpu_dma_latency: Option<u32>,
    /// Hold the PM QoS resume latency of the `--cpu` CPU only at this many µs while running (0: it polls
    /// when idle, every other CPU may halt), restored at exit. Preferred to --cpu-dma-latency, which makes
    /// every CPU poll: on this VM two polling vCPUs exceeded the host's CPU quota and were stalled for
    /// 5-20 ms at every 100 ms quota period (docs/timing.md).
    #[arg(long, requires = "cpu")]
    pub cpu_resume_latency: Option<u32>,
}

/// The options every plant process takes besides its physics: what `scripts/run.sh` hands any plant.
#[derive(Debug, clap::Args)]
pub struct PlantOptions {
    #[command(flatten)]
    pub run: RunArgs,
    /// Tick rate, Hz.
    #[arg(long, default_value_t = 1000.0, allow_negative_numbers = true)]
    pub rate: f64,
    /// Deadline for the torque after its state, µs (default: one period; must not exceed it).
    #[arg(long, allow_negative_numbers = true)]
    pub deadline_us: Option<f64>,
    #[arg(long, value_enum, default_value_t = Mode::Realtime)]
    pub mode: Mode,
    /// Torque applied when the answer to the last state is late or missing.
    #[arg(long, value_enum, default_value_t = Fallback::Hold)]
    pub fallback: Fallback,
    #[command(flatten)]
    pub rt: RtArgs,
    /// Realtime: how to wait for each tick time.
    #[arg(long, value_enum, default_value_t = Clock::Sleep)]
    pub clock: Clock,
    /// Hybrid clock: wake this many µs early and spin to the tick time.
    #[arg(long, default_value_t = 100.0, allow_negative_numbers = true)]
    pub spin_margin_us: f64,
    /// Lockstep: how to wait for each torque.
    #[arg(long, value_enum, default_value_t = Wait::Block)]
    pub wait: Wait,
    /// Enter safe mode after this many consecutive late or missing torques while the plant was on time (0: never).
    #[arg(long, default_value_t = 20)]
    pub safe_after: u32,
    /// Enter safe mode when no torque has come for this long, s, however the plant's own lateness labelled
    /// the ticks (default: as long as --safe-after ticks take; 0: never). In lockstep the time is k·T: only
    /// forced missing torques (--miss-*) can trip it there.
    #[arg(long, allow_negative_numbers = true)]
    pub torque_timeout: Option<f64>,
    /// Test fault: publish every realtime state this many µs after waking (a plant late on every tick).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub late_by_us: f64,
    /// Leave safe mode after this many consecutive on-time torques (0: stay in safe mode to the end of the run).
    #[arg(long, default_value_t = 100)]
    pub recover_after: u32,
    /// Safe mode's braking gain Kd in τ = G(θ) − Kd θ̇, N·m·s/rad.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    pub safe_damping: f64,
    /// Print the heap allocations made inside the tick loop at exit (expected: 0).
    #[arg(long)]
    pub report_allocations: bool,
    /// Judge each torque's deadline by the controller's stamp (one host), or by its arrival on the plant's
    /// clock, waiting for it (a controller on another host: docs/distributed.md).
    #[arg(long, value_enum, default_value_t = TorqueClock::Controller)]
    pub torque_clock: TorqueClock,
    /// How long to wait for the supervisor's Start, and in lockstep for each torque, s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub peer_timeout: f64,
    #[command(flatten)]
    pub misses: MissArgs,
}

/// Lockstep only: torques that count as missed although they came (docs/robustness.md).
#[derive(Debug, Default, clap::Args)]
pub struct MissArgs {
    /// The torques answering the states of these ticks count as missed: "100,200-209" (the plant applies
    /// its fallback one tick later, as for a real miss; the report names the state's tick).
    #[arg(long, value_name = "TICKS")]
    pub miss_ticks: Option<String>,
    /// Each tick's torque counts as missed with this probability (seeded by --miss-seed).
    #[arg(long, value_name = "P", allow_negative_numbers = true)]
    pub miss_rate: Option<f64>,
    /// Each torque gets the outcome it had in this recorded run's log (/armrt/tick): its misses on the same ticks.
    #[arg(long, value_name = "LOG")]
    pub misses_from: Option<std::path::PathBuf>,
    /// Outcomes drawn (seeded by --miss-seed) from a Markov chain fitted to this recorded run's: its miss
    /// rate and burst lengths, on other ticks.
    #[arg(long, value_name = "LOG")]
    pub misses_like: Option<std::path::PathBuf>,
    /// What a forced miss of --miss-ticks or --miss-rate is: a torque that came late, or none at all.
    #[arg(long, value_enum, default_value_t = MissKind::Missing)]
    pub miss_kind: MissKind,
    /// Seed of --miss-rate and --misses-like (same seed, same misses).
    #[arg(long, default_value_t = 1)]
    pub miss_seed: u64,
}

/// The options every controller process takes besides its law.
#[derive(Debug, clap::Args)]
pub struct ControllerOptions {
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub rt: RtArgs,
    /// How to wait for the next state.
    #[arg(long, value_enum, default_value_t = Wait::Block)]
    pub wait: Wait,
    /// Fault injection: hold the answer to state SEQ back by US microseconds ("SEQ:US", repeatable).
    #[arg(long = "inject-delay", value_parser = parse_delay)]
    pub inject_delays: Vec<(u64, u64)>,
    /// Print the heap allocations made inside the answer loop at exit (expected: 0).
    #[arg(long)]
    pub report_allocations: bool,
    /// How long to wait for the supervisor's Start, and the longest gap between states before the
    /// plant is reported stale (exit status 3), s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub peer_timeout: f64,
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
