//! armrt-plant: the arm simulator, the pipeline's clock master.
//!
//! The physics is the arm's RK4 step with the robustness variants (payload, friction, torque limits,
//! sensor noise); the node runtime does the rest: the clock, deadlines, fallback, safe mode, the log's
//! samples and the handshake.

mod variant;

use armrt::alloc_count::CountingAllocator;
use armrt::cli::{ArmArgs, Failure, ScenarioArgs};
use armrt::config::{ConfigArgs, WithConfig};
use armrt::node::plant::{self, PlantOptions};
use clap::Parser;
use variant::{ArmPlant, VariantArgs};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The armrt plant process: simulates the two-link arm and publishes its joint state every tick.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  armrt-plant --run demo --scenario ii --rate 1000 --mode realtime"
)]
struct Args {
    #[command(flatten)]
    node: PlantOptions,
    #[command(flatten)]
    config: ConfigArgs,
    #[command(flatten)]
    arm: ArmArgs,
    #[command(flatten)]
    scenario: ScenarioArgs,
    #[command(flatten)]
    variant: VariantArgs,
}

impl WithConfig for Args {
    fn config_args(&mut self) -> &mut ConfigArgs {
        &mut self.config
    }
}

fn main() -> std::process::ExitCode {
    armrt::config::main::<Args>("plant", "armrt-plant", run)
}

fn run(args: Args) -> Result<(), Failure> {
    let model = args.variant.model(args.arm.params()?)?;
    let (initial, _) = args.scenario.resolve()?;
    let description = args
        .variant
        .describe(&model, args.node.rate, args.node.mode);
    let arm = ArmPlant {
        model,
        noise: args.variant.noise()?,
        description,
    };
    plant::run("armrt-plant", &args.node, arm, initial)
}
