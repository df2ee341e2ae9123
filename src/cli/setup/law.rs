//! armrt-controller's law options: the nominal model, gains, the choice of law and the reference trajectory. In
//! the library so that the sweep's in-process runs (armrt sim) read a point's options as armrt-controller does.

use crate::cli::config::ConfigArgs;
use crate::cli::{self, ArmArgs, Failure, GainArgs, ScenarioArgs};
use crate::law::Law;
use crate::node::controller::ControllerOptions;
use crate::trajectory::Trajectory;
use crate::{Controller, Joint};
use std::time::Duration;

/// The armrt controller process: answers every joint state with a torque.
#[derive(Debug, clap::Parser)]
#[command(
    name = "armrt-controller",
    version,
    after_help = "Example:\n  armrt-controller --run demo --scenario ii --zeta 0.7071 --omega0 4 --priority 79 --cpu 1\n  armrt-controller --run demo --scenario ii --law constrained --horizon 10 --torque-limit 50,50\n\n\
                  The nominal model (--m1 … --g) defaults to the plant's defaults; set it to model a mismatch."
)]
pub struct Args {
    /// What every controller takes: run, waiting, fault injection, real-time options.
    #[command(flatten)]
    pub node: ControllerOptions,
    #[command(flatten)]
    pub config: ConfigArgs,
    /// The law: its nominal model, gains and reference.
    #[command(flatten)]
    pub law: LawSetup,
}

impl crate::cli::config::WithConfig for Args {
    fn config_args(&mut self) -> &mut ConfigArgs {
        &mut self.config
    }
}

#[derive(Debug, clap::Args)]
/// The law: its nominal model, gains, kind and reference.
pub struct LawSetup {
    /// The controller's nominal arm model.
    #[command(flatten)]
    pub nominal: ArmArgs,
    /// The reference comes from the scenario (or --theta-d); the initial state options are ignored.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    #[command(flatten)]
    pub gains: GainArgs,
    #[command(flatten)]
    pub kind: LawArgs,
    #[command(flatten)]
    pub trajectory: TrajectoryArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LawKind {
    /// The seed's one-step MPC + FL (exact seed behaviour; no limits).
    OneStep,
    /// N-step MPC with the torque limits as constraints (warm-started active set, then Clarabel), within a
    /// time budget.
    Constrained,
}

#[derive(Debug, clap::Args)]
pub struct LawArgs {
    /// Control law.
    #[arg(long = "law", value_enum, default_value_t = LawKind::OneStep)]
    kind: LawKind,
    /// Constrained law: number of moves N, each held for the seed's horizon h [default: 10].
    #[arg(long)]
    horizon: Option<usize>,
    /// Torque limits "L1,L2", N·m, that the constrained law respects (set them to the plant's).
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true)]
    torque_limit: Option<[f64; 2]>,
    /// Constrained law: time budget of one solve, µs; past it the clamped one-step law is used (counted)
    /// [default: 500].
    #[arg(long, allow_negative_numbers = true)]
    solve_budget_us: Option<f64>,
    /// Constrained law: no warm start (every tick with active limits goes to Clarabel), for comparison.
    #[arg(long)]
    no_warm_start: bool,
}

/// The longest per-solve budget accepted, µs (one minute).
const MAX_SOLVE_BUDGET_US: f64 = 60e6;
const DEFAULT_HORIZON: usize = 10;
const DEFAULT_SOLVE_BUDGET_US: f64 = 500.0;

impl LawArgs {
    /// The constrained law's per-solve budget, µs.
    pub fn solve_budget_us(&self) -> f64 {
        self.solve_budget_us.unwrap_or(DEFAULT_SOLVE_BUDGET_US)
    }

    pub fn law(&self, controller: Controller) -> Result<Law, Failure> {
        match self.kind {
            LawKind::OneStep => {
                if self.torque_limit.is_some() {
                    return Err(Failure::bad_input(
                        "--torque-limit needs --law constrained (the one-step law has no limits)",
                    ));
                }
                if self.no_warm_start {
                    return Err(Failure::bad_input(
                        "--no-warm-start needs --law constrained (the one-step law solves no QP)",
                    ));
                }
                if self.horizon.is_some() || self.solve_budget_us.is_some() {
                    return Err(Failure::bad_input(
                        "--horizon and --solve-budget-us need --law constrained (the one-step law has neither)",
                    ));
                }
                Ok(Law::OneStep(controller))
            }
            LawKind::Constrained => {
                let budget_us = self.solve_budget_us();
                // A budget of 0 would make every constrained tick fall back; over a minute is no budget.
                if !(budget_us > 0.0 && budget_us <= MAX_SOLVE_BUDGET_US) {
                    return Err(Failure::bad_input(format!(
                        "--solve-budget-us {budget_us} must be a number of µs above 0 and at most {MAX_SOLVE_BUDGET_US:e}"
                    )));
                }
                Law::constrained(
                    controller,
                    self.horizon.unwrap_or(DEFAULT_HORIZON),
                    self.torque_limit.map(Joint::from),
                    Duration::from_secs_f64(budget_us * 1e-6),
                    !self.no_warm_start,
                )
                .map_err(|e| Failure::bad_input(format!("--law constrained: {e}")))
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TrajectoryKind {
    /// Constant reference θd (the seed's; setpoint changes are steps too).
    Step,
    /// Minimum-jerk move from the scenario's start to θd.
    MinJerk,
    /// θd + amplitude · sin(2π t / period).
    Sine,
}

#[derive(Debug, clap::Args)]
pub struct TrajectoryArgs {
    /// Reference trajectory (a function of the state's simulated time, so lockstep stays exact).
    #[arg(long, value_enum, default_value_t = TrajectoryKind::Step)]
    trajectory: TrajectoryKind,
    /// Min-jerk: when the move starts, s [default: 0].
    #[arg(long, allow_negative_numbers = true)]
    move_start: Option<f64>,
    /// Min-jerk: how long the move takes, s [default: 2].
    #[arg(long, allow_negative_numbers = true)]
    move_duration: Option<f64>,
    /// Sine: amplitude "a1,a2", rad [default: 0.5,0.5].
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true)]
    amplitude: Option<[f64; 2]>,
    /// Sine: period, s [default: 2].
    #[arg(long, allow_negative_numbers = true)]
    sine_period: Option<f64>,
}

impl TrajectoryArgs {
    pub fn trajectory(&self, initial: Joint, theta_d: Joint) -> Result<Trajectory, Failure> {
        // An option of another kind of trajectory would be ignored without a word.
        let min_jerk = self.move_start.is_some() || self.move_duration.is_some();
        let sine = self.amplitude.is_some() || self.sine_period.is_some();
        let stray = match self.trajectory {
            TrajectoryKind::Step => (min_jerk || sine).then_some("step"),
            TrajectoryKind::MinJerk => sine.then_some("min-jerk"),
            TrajectoryKind::Sine => min_jerk.then_some("sine"),
        };
        if let Some(kind) = stray {
            return Err(Failure::bad_input(format!(
                "--move-start/--move-duration belong to --trajectory min-jerk and --amplitude/--sine-period to \
                 --trajectory sine; this run's trajectory is {kind}"
            )));
        }
        let trajectory = match self.trajectory {
            TrajectoryKind::Step => Trajectory::Step { theta_d },
            TrajectoryKind::MinJerk => Trajectory::MinJerk {
                from: initial,
                to: theta_d,
                start: self.move_start.unwrap_or(0.0),
                duration: self.move_duration.unwrap_or(2.0),
            },
            TrajectoryKind::Sine => Trajectory::Sine {
                center: theta_d,
                amplitude: Joint::from(self.amplitude.unwrap_or([0.5, 0.5])),
                period: self.sine_period.unwrap_or(2.0),
            },
        };
        trajectory
            .validate()
            .map_err(|e| Failure::bad_input(format!("--trajectory: {e}")))?;
        Ok(trajectory)
    }
}
