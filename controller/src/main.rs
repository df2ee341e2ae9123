//! armrt-controller: feedback linearization + the seed's one-step MPC, or the constrained N-step MPC.
//!
//! The law answers each joint state with (v, τ) towards the reference; the node runtime does the rest:
//! waiting for states, the newest-state rule, setpoint changes, publishing, the handshake.

mod law_options;

use armrt::alloc_count::CountingAllocator;
use armrt::cli::Failure;
use armrt::config::ConfigArgs;
use armrt::node::controller::{self, ControllerOptions};
use clap::Parser;
use law_options::LawSetup;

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
    /// What every controller takes: run, waiting, fault injection, real-time options.
    #[command(flatten)]
    node: ControllerOptions,
    #[command(flatten)]
    config: ConfigArgs,
    /// The law: its nominal model, gains and reference.
    #[command(flatten)]
    law: LawSetup,
}

armrt::process_main!(Args, "controller", "armrt-controller", run);

fn run(args: Args) -> Result<(), Failure> {
    let setup = &args.law;
    let seed_law = setup.gains.controller(setup.nominal.params()?)?;
    let (initial, theta_d) = setup.scenario.resolve()?;
    let reference = setup.trajectory.trajectory(initial.theta, theta_d)?;
    let law = setup.kind.law(seed_law)?;
    controller::run("armrt-controller", &args.node, law, reference)
}
