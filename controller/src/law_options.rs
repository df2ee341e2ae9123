//! The controller's choice of law and reference trajectory, as options, and its one-line description.

use armrt::cli::{self, Failure};
use armrt::control::Law;
use armrt::trajectory::Trajectory;
use armrt::{Controller, Joint};
use std::time::Duration;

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
    /// Constrained law: number of moves N, each held for the seed's horizon h.
    #[arg(long, default_value_t = 10)]
    horizon: usize,
    /// Torque limits "L1,L2", N·m, that the constrained law respects (set them to the plant's).
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true)]
    torque_limit: Option<[f64; 2]>,
    /// Constrained law: time budget of one solve, µs; past it the clamped one-step law is used (counted).
    #[arg(long, default_value_t = 500.0, allow_negative_numbers = true)]
    pub solve_budget_us: f64,
    /// Constrained law: no warm start (every tick with active limits goes to Clarabel), for comparison.
    #[arg(long)]
    no_warm_start: bool,
}

/// The longest per-solve budget accepted, µs (one minute).
const MAX_SOLVE_BUDGET_US: f64 = 60e6;

impl LawArgs {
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
                Ok(Law::OneStep(controller))
            }
            LawKind::Constrained => {
                // A budget of 0 would make every constrained tick fall back; over a minute is no budget.
                if !(self.solve_budget_us > 0.0 && self.solve_budget_us <= MAX_SOLVE_BUDGET_US) {
                    return Err(Failure::bad_input(format!(
                        "--solve-budget-us {} must be a number of µs above 0 and at most {MAX_SOLVE_BUDGET_US:e}",
                        self.solve_budget_us
                    )));
                }
                Law::constrained(
                    controller,
                    self.horizon,
                    self.torque_limit.map(Joint::from),
                    Duration::from_secs_f64(self.solve_budget_us * 1e-6),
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
    /// Min-jerk: when the move starts, s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    move_start: f64,
    /// Min-jerk: how long the move takes, s.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    move_duration: f64,
    /// Sine: amplitude "a1,a2", rad.
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true, default_value = "0.5,0.5")]
    amplitude: [f64; 2],
    /// Sine: period, s.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    sine_period: f64,
}

impl TrajectoryArgs {
    pub fn trajectory(&self, initial: Joint, theta_d: Joint) -> Result<Trajectory, Failure> {
        let trajectory = match self.trajectory {
            TrajectoryKind::Step => Trajectory::Step { theta_d },
            TrajectoryKind::MinJerk => Trajectory::MinJerk {
                from: initial,
                to: theta_d,
                start: self.move_start,
                duration: self.move_duration,
            },
            TrajectoryKind::Sine => Trajectory::Sine {
                center: theta_d,
                amplitude: Joint::from(self.amplitude),
                period: self.sine_period,
            },
        };
        trajectory
            .validate()
            .map_err(|e| Failure::bad_input(format!("--trajectory: {e}")))?;
        Ok(trajectory)
    }
}

/// One line for the report: which law, which gains, which nominal model, which reference.
pub fn describe(law: &Law, reference: &Trajectory) -> String {
    let controller = law.controller();
    let (g, a) = (&controller.gains, &controller.nominal);
    let name = match law {
        Law::OneStep(_) => "FL + one-step MPC".to_owned(),
        Law::Constrained { mpc, .. } => format!(
            "FL + constrained MPC N = {} (δ {:.4} s{}{})",
            mpc.horizon(),
            mpc.delta(),
            mpc.limit()
                .map_or(String::new(), |l| format!(", |τ| ≤ {},{} N·m", l[0], l[1])),
            if mpc.warm_start() {
                ""
            } else {
                ", no warm start"
            }
        ),
    };
    let reference = match reference {
        Trajectory::Step { .. } => "step".to_owned(),
        Trajectory::MinJerk { duration, .. } => format!("min-jerk {duration} s"),
        Trajectory::Sine { period, .. } => format!("sine {period} s"),
    };
    format!(
        "armrt-controller {}: {name}, k1 {:.6} k2 {:.6} k3 {:.6}, {reference} reference; nominal m1 {} kg, m2 {} kg, l1 {} m, l2 {} m, g {}",
        env!("CARGO_PKG_VERSION"),
        g.k1,
        g.k2,
        g.k3,
        a.m1(),
        a.m2(),
        a.l1(),
        a.l2(),
        a.g()
    )
}
