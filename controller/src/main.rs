//! armrt-controller: feedback linearization + the seed's one-step MPC, or the constrained N-step MPC.
//!
//! The law answers each joint state with (v, τ) towards the reference; the node runtime does the rest:
//! waiting for states, the newest-state rule, setpoint changes, publishing, the handshake.

mod law_options;

use armrt::alloc_count::CountingAllocator;
use armrt::cli::{ArmArgs, Failure, GainArgs, ScenarioArgs};
use armrt::config::{ConfigArgs, WithConfig};
use armrt::node::controller::{self, ControllerOptions};
use clap::Parser;
use law_options::{LawArgs, TrajectoryArgs};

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
    node: ControllerOptions,
    #[command(flatten)]
    config: ConfigArgs,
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
}

impl WithConfig for Args {
    fn config_args(&mut self) -> &mut ConfigArgs {
        &mut self.config
    }
}

fn main() -> std::process::ExitCode {
    armrt::config::main::<Args>("controller", "armrt-controller", run)
}

fn run(args: Args) -> Result<(), Failure> {
    let seed_law = args.gains.controller(args.nominal.params()?)?;
    let (initial, theta_d) = args.scenario.resolve()?;
    let reference = args.trajectory.trajectory(initial.theta, theta_d)?;
    let law = args.law.law(seed_law)?;
    controller::run("armrt-controller", &args.node, law, reference)
}
