//! armrt-plant: the arm simulator, the pipeline's clock master.
//!
//! The physics is the arm's RK4 step with the robustness variants (payload, friction, torque limits,
//! sensor noise); the node runtime does the rest: the clock, deadlines, fallback, safe mode, the log's
//! samples and the handshake.

use armrt::alloc_count::CountingAllocator;
use armrt::cli::setup::plant::{Args, ArmPlant, Physics};
use armrt::cli::Failure;
use armrt::node::plant;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn main() -> std::process::ExitCode {
    armrt::cli::config::main::<Args>("plant", "armrt-plant", run)
}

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
