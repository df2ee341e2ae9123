//! armrt-plant's physics options: the arm, where it starts, and its robustness variants (what the real arm has
//! that the controller's nominal model does not); the plant step, and the one-line description the report
//! shows. In the library so that the sweep's in-process runs (armrt sim) read a point's options as armrt-plant does.

use crate::cli::config::ConfigArgs;
use crate::cli::{self, ArmArgs, Failure, ScenarioArgs};
use crate::node::plant::PlantOptions;
use crate::node::plant::{Mode, PlantStep};
use crate::plant_model::{PlantModel, SensorNoise};
use crate::{ArmParams, Joint, JointState};

/// The armrt plant process: simulates the two-link arm and publishes its joint state every tick.
#[derive(Debug, clap::Parser)]
#[command(
    name = "armrt-plant",
    version,
    after_help = "Example:\n  armrt-plant --run demo --scenario ii --rate 1000 --mode realtime"
)]
pub struct Args {
    /// What every plant takes: run, rate, mode, deadline, fallback, watchdog, real-time options.
    #[command(flatten)]
    pub node: PlantOptions,
    #[command(flatten)]
    pub config: ConfigArgs,
    /// The arm's physics and where it starts.
    #[command(flatten)]
    pub physics: Physics,
}

impl crate::cli::config::WithConfig for Args {
    fn config_args(&mut self) -> &mut ConfigArgs {
        &mut self.config
    }
}

#[derive(Debug, clap::Args)]
/// The arm's physics and where it starts: the plant's own options.
pub struct Physics {
    #[command(flatten)]
    pub arm: ArmArgs,
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    #[command(flatten)]
    pub variant: VariantArgs,
}

/// The simulated arm: the true physics, and noise on what its sensors publish.
pub struct ArmPlant {
    pub model: PlantModel,
    /// Noise on the published state; the integrated state stays exact.
    pub noise: Option<SensorNoise>,
    pub description: String,
}

impl PlantStep for ArmPlant {
    fn step(&mut self, state: &JointState, tau: &Joint, dt: f64) -> JointState {
        PlantStep::step(&mut self.model, state, tau, dt)
    }
    fn gravity(&self, theta: &Joint) -> Joint {
        self.model.arm.gravity(theta)
    }
    fn describe(&self) -> String {
        self.description.clone()
    }
    fn arm(&self) -> Option<crate::model::ArmParams> {
        Some(self.model.arm)
    }
    fn saturate(&self, tau: &Joint) -> Joint {
        self.model.saturate(tau)
    }
    fn measure(&mut self, state: &JointState) -> JointState {
        match self.noise.as_mut() {
            Some(noise) => noise.measure(state),
            None => *state,
        }
    }
}

/// Robustness variants: what the real arm has that the controller's nominal model does not.
#[derive(Debug, clap::Args)]
pub struct VariantArgs {
    /// Extra point mass at the tip of link 2, kg (the plant's M2 = --m2 + payload).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    payload: f64,
    /// Viscous joint friction "b1,b2", N·m·s/rad (τ_f = −b θ̇).
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true)]
    friction: Option<[f64; 2]>,
    /// Actuator torque limits "L1,L2", N·m: the applied torque is clamped to ±L.
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true)]
    torque_limit: Option<[f64; 2]>,
    /// Gaussian sensor noise on the published state "σθ,σω" (rad, rad/s); the simulated arm stays exact.
    #[arg(long, value_parser = cli::parse_pair, allow_hyphen_values = true)]
    noise: Option<[f64; 2]>,
    /// Seed of the sensor noise (same seed, same noise).
    #[arg(long, default_value_t = 0)]
    noise_seed: u64,
}

impl VariantArgs {
    pub fn model(&self, arm: ArmParams) -> Result<PlantModel, Failure> {
        if !self.payload.is_finite() || self.payload < 0.0 {
            return Err(Failure::bad_input(format!(
                "--payload {} kg must be a finite number ≥ 0",
                self.payload
            )));
        }
        let arm = ArmParams::new(
            arm.m1(),
            arm.m2() + self.payload,
            arm.l1(),
            arm.l2(),
            arm.g(),
        )
        .map_err(|e| Failure::bad_input(format!("invalid arm parameter: {e}")))?;
        let friction = self.friction.unwrap_or([0.0; 2]);
        if friction.iter().any(|&b| b < 0.0) {
            return Err(Failure::bad_input(format!(
                "--friction {},{} must be ≥ 0 N·m·s/rad (negative friction adds energy)",
                friction[0], friction[1]
            )));
        }
        if let Some(limit) = self.torque_limit {
            if limit.iter().any(|&l| l <= 0.0) {
                return Err(Failure::bad_input(format!(
                    "--torque-limit {},{} must be greater than 0 N·m",
                    limit[0], limit[1]
                )));
            }
        }
        Ok(PlantModel {
            arm,
            friction: Joint::from(friction),
            torque_limit: self.torque_limit.map(Joint::from),
        })
    }

    pub fn noise(&self) -> Result<Option<SensorNoise>, Failure> {
        self.noise
            .map(|[theta, omega]| SensorNoise::new(theta, omega, self.noise_seed))
            .transpose()
            .map_err(|e| Failure::bad_input(format!("--noise: {e}")))
    }

    /// One line for the report: which plant ran, with which physics.
    pub fn describe(&self, model: &PlantModel, rate: f64, mode: Mode) -> String {
        let a = &model.arm;
        let mut out = format!(
            "armrt-plant {} (RK4, {rate} Hz, {}): m1 {} kg, m2 {} kg",
            env!("CARGO_PKG_VERSION"),
            match mode {
                Mode::Realtime => "realtime",
                Mode::Lockstep => "lockstep",
            },
            a.m1(),
            a.m2()
        );
        if self.payload > 0.0 {
            out += &format!(" (payload {} kg)", self.payload);
        }
        out += &format!(", l1 {} m, l2 {} m, g {}", a.l1(), a.l2(), a.g());
        if let Some([b1, b2]) = self.friction {
            out += &format!("; friction {b1},{b2} N·m·s/rad");
        }
        if let Some([l1, l2]) = self.torque_limit {
            out += &format!("; torque limit ±{l1},±{l2} N·m");
        }
        if let Some([st, so]) = self.noise {
            out += &format!(
                "; noise σθ {st} rad, σω {so} rad/s, seed {}",
                self.noise_seed
            );
        }
        out
    }
}
