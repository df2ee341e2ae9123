//! armrt-controller: feedback linearization + the seed's one-step MPC, or the constrained N-step MPC.
//!
//! The law answers each joint state with (v, τ) towards the reference; the node runtime does the rest:
//! waiting for states, the newest-state rule, setpoint changes, publishing, the handshake.

use armrt::alloc_count::CountingAllocator;
use armrt::cli::setup::law::Args;
use armrt::cli::Failure;
use armrt::node::controller;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn main() -> std::process::ExitCode {
    armrt::cli::config::main::<Args>("controller", "armrt-controller", run)
}

fn run(args: Args) -> Result<(), Failure> {
    let setup = &args.law;
    let seed_law = setup.gains.controller(setup.nominal.params()?)?;
    let (initial, theta_d) = setup.scenario.resolve()?;
    let reference = setup.trajectory.trajectory(initial.theta, theta_d)?;
    let law = setup.kind.law(seed_law)?;
    controller::run("armrt-controller", &args.node, law, reference)
}
