//! A controller of your own: PD with gravity compensation, τ = G(θ) + Kp (θd − θ) − Kd θ̇, instead of
//! feedback linearization + MPC. The node runtime gives it the waits, the newest-state rule, setpoint
//! changes, the log and the handshake.
//!
//!   cargo build --release --examples
//!   scripts/run.sh --controller target/release/examples/pd_controller --mode lockstep --scenario i

use armrt::alloc_count::CountingAllocator;
use armrt::cli::{report_failure, ArmArgs, Failure, ScenarioArgs};
use armrt::node::controller::{self, ControllerOptions, ControllerStep};
use armrt::protocol::ControllerStats;
use armrt::trajectory::Trajectory;
use armrt::{ArmParams, Command, JointState};
use clap::Parser;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// PD + gravity compensation for the two-link arm.
#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    node: ControllerOptions,
    /// The arm whose gravity is compensated.
    #[command(flatten)]
    arm: ArmArgs,
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Proportional gain, N·m/rad.
    #[arg(long, default_value_t = 400.0)]
    kp: f64,
    /// Derivative gain, N·m·s/rad.
    #[arg(long, default_value_t = 60.0)]
    kd: f64,
}

struct PdGravity {
    arm: ArmParams,
    kp: f64,
    kd: f64,
}

impl ControllerStep for PdGravity {
    fn command(
        &mut self,
        x: &JointState,
        reference: &Trajectory,
        t: f64,
    ) -> (Command, Option<ControllerStats>) {
        let v = (reference.at(t).theta - x.theta) * self.kp - x.omega * self.kd;
        let tau = self.arm.gravity(&x.theta) + v;
        (Command { v, tau }, None)
    }
    fn describe(&self, _reference: &Trajectory) -> String {
        format!(
            "pd_controller: PD + gravity compensation, Kp {} Kd {}",
            self.kp, self.kd
        )
    }
}

fn main() -> std::process::ExitCode {
    // As armrt's own processes parse: a repeated option counts once, the last one.
    let (args, _) = armrt::cli::config::parse::<Args>("controller");
    report_failure("pd_controller", run(args))
}

fn run(args: Args) -> Result<(), Failure> {
    if !(args.kp > 0.0 && args.kd > 0.0 && args.kp.is_finite() && args.kd.is_finite()) {
        return Err(Failure::bad_input("--kp and --kd must be positive numbers"));
    }
    let (_, theta_d) = args.scenario.resolve()?;
    let law = PdGravity {
        arm: args.arm.params()?,
        kp: args.kp,
        kd: args.kd,
    };
    controller::run(
        "pd_controller",
        &args.node,
        law,
        Trajectory::Step { theta_d },
    )
}
