//! armrt-plant: the arm simulator, the pipeline's clock master.
//!
//! The physics is the arm's RK4 step with the robustness variants (payload, friction, torque limits,
//! sensor noise); the node runtime does the rest: the clock, deadlines, fallback, safe mode, the log's
//! samples and the handshake.

mod variant;

use armrt::alloc_count::CountingAllocator;
use armrt::cli::Failure;
use armrt::config::ConfigArgs;
use armrt::node::plant::{self, PlantOptions};
use clap::Parser;
use variant::{ArmPlant, Physics};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The armrt plant process: simulates the two-link arm and publishes its joint state every tick.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  armrt-plant --run demo --scenario ii --rate 1000 --mode realtime"
)]
struct Args {
    /// What every plant takes: run, rate, mode, deadline, fallback, watchdog, real-time options.
    #[command(flatten)]
    node: PlantOptions,
    #[command(flatten)]
    config: ConfigArgs,
    /// The arm's physics and where it starts.
    #[command(flatten)]
    physics: Physics,
}

armrt::process_main!(Args, "plant", "armrt-plant", run);

fn run(args: Args) -> Result<(), Failure> {
    let Physics {
        arm,
        scenario,
        variant,
    } = &args.physics;
    let model = variant.model(arm.params()?)?;
    let (initial, _) = scenario.resolve()?;
    let arm = ArmPlant {
        model,
        noise: variant.noise()?,
        description: variant.describe(&model, args.node.rate, args.node.mode),
    };
    plant::run("armrt-plant", &args.node, arm, initial)
}
