//! Command-line pieces shared by the three processes, so that an option means the same everywhere; their
//! config files (config) and the built-in plant's and controller's own options (setup).

pub mod config;
pub mod node_args;
pub mod setup;

use crate::control::{Controller, Gains};
use crate::model::{ArmParams, Joint, JointState};
use crate::protocol::validate_run_name;
use crate::scenario::Scenario;
use clap::Args;
use std::fmt;

/// Exit status of every armrt process.
pub mod exit {
    /// Invalid option or parameter; nothing was started.
    pub const BAD_INPUT: u8 = 2;
    /// A peer did not appear, died or broke the protocol.
    pub const PEER: u8 = 3;
    /// Reading or writing a file failed.
    pub const IO: u8 = 4;
    /// Shared-memory transport failure.
    pub const TRANSPORT: u8 = 5;
    /// The run completed but had more deadline misses than `--max-misses` allows.
    pub const DEADLINE_BUDGET: u8 = 6;
}

/// An error with the exit status it maps to.
#[derive(Debug)]
pub struct Failure {
    pub code: u8,
    pub message: String,
}

impl Failure {
    pub fn bad_input(message: impl Into<String>) -> Self {
        Self {
            code: exit::BAD_INPUT,
            message: message.into(),
        }
    }
    /// Not an error: told to stop (SIGINT, SIGTERM) before there was a run to end; exit status 0.
    pub fn stopped(message: impl Into<String>) -> Self {
        Self {
            code: 0,
            message: message.into(),
        }
    }
    pub fn peer(message: impl Into<String>) -> Self {
        Self {
            code: exit::PEER,
            message: message.into(),
        }
    }
    pub fn io(message: impl Into<String>) -> Self {
        Self {
            code: exit::IO,
            message: message.into(),
        }
    }
    /// Opening ports failed: a type mismatch is the peer's fault (3), a role another process has in the
    /// run already is this process's bad input (2: nothing started), anything else the transport's (5).
    pub fn open_ports(e: crate::protocol::Error) -> Self {
        if e.downcast_ref::<crate::protocol::TypeMismatch>().is_some() {
            Self::peer(e.to_string())
        } else if e.downcast_ref::<crate::protocol::Interrupted>().is_some() {
            Self::stopped(e.to_string())
        } else if e.downcast_ref::<crate::protocol::RoleTaken>().is_some() {
            Self::bad_input(e.to_string())
        } else {
            Self::transport(e)
        }
    }
    pub fn transport(message: impl fmt::Display) -> Self {
        Self {
            code: exit::TRANSPORT,
            message: message.to_string(),
        }
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

/// A tool whose output goes into a pipe that closes early (`armrt diff A B | head -1`) ends quietly, as a Unix
/// filter does, instead of panicking in `println!` (Rust ignores SIGPIPE, so the write fails instead).
pub fn end_quietly_on_a_closed_pipe() {
    // SAFETY: restores one signal's default disposition; the tools call it first thing in main, before any
    // thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Prints the failure as one line and turns it into the process exit status.
pub fn report_failure(process: &str, result: Result<(), Failure>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(f) if f.code == 0 => {
            eprintln!("{process}: {f}");
            std::process::ExitCode::SUCCESS
        }
        Err(f) => {
            eprintln!("{process}: error: {f}");
            std::process::ExitCode::from(f.code)
        }
    }
}

/// Parses "a,b" into a joint vector (radians or rad/s).
pub fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!(
            "expected two comma-separated numbers like 0.5,-0.25, got {s:?}"
        ));
    }
    let mut out = [0.0; 2];
    for (slot, part) in out.iter_mut().zip(&parts) {
        let v: f64 = part
            .parse()
            .map_err(|_| format!("{part:?} is not a number"))?;
        if !v.is_finite() {
            return Err(format!("{part:?} is not a finite number"));
        }
        *slot = v;
    }
    Ok(out)
}

fn parse_run(s: &str) -> Result<String, String> {
    validate_run_name(s)
        .map(str::to_owned)
        .map_err(|e| e.to_string())
}

/// The run every process of one pipeline shares.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// Run name: scopes every shared-memory service (armrt/<run>/...).
    #[arg(long, value_parser = parse_run)]
    pub run: String,
    /// Check every option, then exit without touching shared memory: `armrt run` checks what it hands
    /// on this way, so that a bad value is refused once, before anything starts.
    #[arg(long, hide = true)]
    pub check: bool,
}

/// Physical parameters of an arm (the plant's true arm or the controller's nominal model).
#[derive(Debug, Clone, Args)]
pub struct ArmArgs {
    /// Mass at the tip of link 1, kg.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub m1: f64,
    /// Mass at the tip of link 2, kg.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub m2: f64,
    /// Length of link 1, m.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub l1: f64,
    /// Length of link 2, m.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub l2: f64,
    /// Gravity, m/s².
    #[arg(long, default_value_t = ArmParams::SEED_GRAVITY, allow_negative_numbers = true)]
    pub g: f64,
}

impl ArmArgs {
    pub fn params(&self) -> Result<ArmParams, Failure> {
        ArmParams::new(self.m1, self.m2, self.l1, self.l2, self.g)
            .map_err(|e| Failure::bad_input(format!("invalid arm parameter: {e}")))
    }
}

/// Which motion to run: a seed preset, optionally overridden joint by joint.
#[derive(Debug, Clone, Args)]
pub struct ScenarioArgs {
    /// Seed scenario: i (θd = (π/4, −π/4)) or ii (θd = (−π/2, π/2)), both from (π/2, −π/2) at rest.
    #[arg(long, default_value = "i")]
    pub scenario: String,
    /// Initial joint angles "θ1,θ2" in rad (overrides the scenario's).
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub theta0: Option<[f64; 2]>,
    /// Initial joint velocities "θ̇1,θ̇2" in rad/s.
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub dtheta0: Option<[f64; 2]>,
    /// Reference joint angles "θ1d,θ2d" in rad (overrides the scenario's).
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub theta_d: Option<[f64; 2]>,
}

impl ScenarioArgs {
    pub fn resolve(&self) -> Result<(JointState, Joint), Failure> {
        let preset = Scenario::preset(&self.scenario).ok_or_else(|| {
            Failure::bad_input(format!(
                "unknown scenario {:?}: choose one of {}",
                self.scenario,
                Scenario::PRESETS.join(", ")
            ))
        })?;
        let mut initial = preset.initial;
        if let Some(t) = self.theta0 {
            initial.theta = Joint::from(t);
        }
        if let Some(w) = self.dtheta0 {
            initial.omega = Joint::from(w);
        }
        let theta_d = self.theta_d.map_or(preset.theta_d, Joint::from);
        Ok((initial, theta_d))
    }
}

/// Controller gains: from (ζ, ω0) by default, or given directly.
#[derive(Debug, Clone, Args)]
pub struct GainArgs {
    /// Damping ratio ζ of the closed loop (≥ 1/√2).
    #[arg(long, default_value_t = std::f64::consts::FRAC_1_SQRT_2, allow_negative_numbers = true)]
    pub zeta: f64,
    /// Natural frequency ω0 of the closed loop, rad/s.
    #[arg(long, default_value_t = 4.0, allow_negative_numbers = true)]
    pub omega0: f64,
    /// Direct gains "k1,k2" (k3 = k1), instead of ζ and ω0.
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub gains: Option<[f64; 2]>,
}

impl GainArgs {
    pub fn gains(&self) -> Result<Gains, Failure> {
        match self.gains {
            Some([k1, k2]) => Gains::direct(k1, k2, k1),
            None => Gains::from_response(self.zeta, self.omega0),
        }
        .map_err(|e| Failure::bad_input(format!("invalid controller gains: {e}")))
    }

    pub fn controller(&self, nominal: ArmParams) -> Result<Controller, Failure> {
        Ok(Controller::new(nominal, self.gains()?))
    }
}

/// Tick rate → period in whole ns (the plant's clock unit), refusing rates the loop cannot represent.
pub fn period_ns_from_rate(rate_hz: f64) -> Result<u64, Failure> {
    if !rate_hz.is_finite() || rate_hz <= 0.0 {
        return Err(Failure::bad_input(format!(
            "--rate {rate_hz} Hz must be a positive finite number"
        )));
    }
    let period = 1e9 / rate_hz;
    let rounded = period.round();
    if !(1_000.0..=10e9).contains(&rounded) {
        return Err(Failure::bad_input(format!(
            "--rate {rate_hz} Hz gives a period of {period} ns; armrt supports 0.1 Hz to 1 MHz"
        )));
    }
    Ok(rounded as u64)
}

/// Peer-wait timeout in seconds → Duration, refusing nonsense.
pub fn timeout(name: &str, seconds: f64) -> Result<std::time::Duration, Failure> {
    if !seconds.is_finite() || seconds <= 0.0 || seconds > 86_400.0 {
        return Err(Failure::bad_input(format!(
            "{name} {seconds} s must be between 0 and 86400 s"
        )));
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}

/// A log's chunk compression as an option value (the log itself knows no command line).
impl clap::ValueEnum for crate::log::codec::Codec {
    fn value_variants<'a>() -> &'a [Self] {
        &Self::ALL
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.name()))
    }
}
