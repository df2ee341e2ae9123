//! A plant of your own: the same arm, integrated by semi-implicit Euler in sub-steps instead of RK4.
//! The node runtime gives it the clock, deadlines, fallback, safe mode, the log and the handshake.
//!
//!   cargo build --release --examples
//!   scripts/run.sh --plant target/release/examples/euler_plant --mode lockstep --scenario ii

use armrt::alloc_count::CountingAllocator;
use armrt::cli::{report_failure, ArmArgs, Failure, ScenarioArgs};
use armrt::node::plant::{self, PlantOptions, PlantStep};
use armrt::{ArmParams, Joint, JointState};
use clap::Parser;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The two-link arm under semi-implicit Euler.
#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    node: PlantOptions,
    #[command(flatten)]
    arm: ArmArgs,
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Euler sub-steps per tick.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    substeps: u32,
}

struct EulerArm {
    arm: ArmParams,
    substeps: u32,
}

impl PlantStep for EulerArm {
    fn step(&mut self, state: &JointState, tau: &Joint, dt: f64) -> JointState {
        let h = dt / f64::from(self.substeps);
        let mut x = *state;
        for _ in 0..self.substeps {
            x.omega += self.arm.acceleration(&x, tau) * h;
            x.theta += x.omega * h;
        }
        x
    }
    fn gravity(&self, theta: &Joint) -> Joint {
        self.arm.gravity(theta)
    }
    fn arm(&self) -> Option<ArmParams> {
        Some(self.arm)
    }
    fn describe(&self) -> String {
        format!(
            "euler_plant: semi-implicit Euler, {} sub-steps per tick",
            self.substeps
        )
    }
}

fn main() -> std::process::ExitCode {
    // As armrt's own processes parse: a repeated option counts once, the last one.
    let (args, _) = armrt::cli::config::parse::<Args>("plant");
    report_failure("euler_plant", run(args))
}

fn run(args: Args) -> Result<(), Failure> {
    let (initial, _) = args.scenario.resolve()?;
    let arm = EulerArm {
        arm: args.arm.params()?,
        substeps: args.substeps,
    };
    plant::run("euler_plant", &args.node, arm, initial)
}
