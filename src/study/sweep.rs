//! One point of a sweep (docs/robustness.md, "Sweeps"): the axis values of the point turned into armrt-plant's
//! and armrt-controller's own options, run in-process as the lockstep pipeline, and scored. The options are the
//! point's reproduce command: `scripts/run.sh --mode lockstep` with them gives the same bits.

use crate::cli::setup::law::LawSetup;
use crate::cli::setup::plant::ArmPlant;
use crate::cli::Failure;
use crate::node::plant::Mode;
use crate::study::metrics::{Score, ScoredTick, Scorer};
use clap::Parser;
use serde_json::Value;
use std::collections::BTreeMap;

/// A point as the sweep driver sends it: the sweep's base options and this point's axis values.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointSpec {
    pub index: u64,
    #[serde(default = "default_rate")]
    pub rate: f64,
    #[serde(default = "default_duration")]
    pub duration: f64,
    #[serde(default = "default_scenario")]
    pub scenario: String,
    /// Options every point's plant gets (armrt-plant's, before the axes').
    #[serde(default)]
    pub plant: Vec<String>,
    #[serde(default)]
    pub controller: Vec<String>,
    /// This point's value of each swept axis, by axis name ([`AXES`]).
    #[serde(default)]
    pub axes: BTreeMap<String, Value>,
}

fn default_rate() -> f64 {
    1000.0
}
fn default_duration() -> f64 {
    5.0
}
fn default_scenario() -> String {
    "i".into()
}

/// The axes a sweep can span, and what each sets.
pub const AXES: &[(&str, &str)] = &[
    ("rate", "the tick rate, Hz"),
    ("duration", "simulated seconds"),
    ("scenario", "the seed scenario, i or ii"),
    ("payload", "plant --payload, kg at the tip"),
    (
        "mass_error",
        "plant --m1/--m2 = (1 + e) × the controller's nominal masses",
    ),
    (
        "length_error",
        "plant --l1/--l2 = (1 + e) × the controller's nominal lengths",
    ),
    ("friction", "plant --friction b,b (or [b1, b2])"),
    ("noise", "plant --noise σθ,σω (a pair, or one σ for both)"),
    ("noise_seed", "plant --noise-seed"),
    ("torque_limit", "plant --torque-limit L,L (or [L1, L2])"),
    ("zeta", "controller --zeta"),
    ("omega0", "controller --omega0"),
    ("law", "controller --law one-step|constrained"),
    ("horizon", "controller --horizon (constrained law)"),
    ("trajectory", "controller --trajectory step|min-jerk|sine"),
    (
        "fallback",
        "plant --fallback hold|zero: the torque a miss gets",
    ),
    ("miss_rate", "plant --miss-rate"),
    ("miss_seed", "plant --miss-seed"),
    ("miss_kind", "plant --miss-kind missing|late"),
    ("miss_ticks", "plant --miss-ticks"),
    (
        "misses_like",
        "plant --misses-like LOG (a recorded run's miss pattern)",
    ),
    ("misses_from", "plant --misses-from LOG"),
];

/// A point resolved into the options of a normal lockstep run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Point {
    pub index: u64,
    pub rate: f64,
    pub duration: f64,
    pub scenario: String,
    pub plant: Vec<String>,
    pub controller: Vec<String>,
}

/// The controller's law options alone: node options (fault injection, real-time) have no meaning in-process.
#[derive(Debug, Parser)]
#[command(name = "armrt-controller")]
struct LawOnly {
    #[command(flatten)]
    law: LawSetup,
}

/// A number as an option value: Rust's shortest form that reads back to the same f64.
fn number(axis: &str, value: &Value) -> Result<f64, Failure> {
    value
        .as_f64()
        .filter(|v| v.is_finite())
        .ok_or_else(|| Failure::bad_input(format!("axis {axis}: {value} is not a finite number")))
}

/// A pair option from one number (both joints) or a list of two.
fn pair(axis: &str, value: &Value) -> Result<String, Failure> {
    match value {
        Value::Array(items) if items.len() == 2 => Ok(format!(
            "{},{}",
            number(axis, &items[0])?,
            number(axis, &items[1])?
        )),
        _ => {
            let v = number(axis, value)?;
            Ok(format!("{v},{v}"))
        }
    }
}

fn text(axis: &str, value: &Value) -> Result<String, Failure> {
    match value {
        Value::String(s) => Ok(s.clone()),
        Value::Number(n) => Ok(n.to_string()),
        _ => Err(Failure::bad_input(format!(
            "axis {axis}: {value} is neither a string nor a number"
        ))),
    }
}

impl PointSpec {
    /// The point's options: the base options, then each axis's. An unknown axis or a value of the wrong kind
    /// is refused here; options the processes refuse are found by [`Point::prepare`].
    pub fn resolve(&self) -> Result<Point, Failure> {
        let mut point = Point {
            index: self.index,
            rate: self.rate,
            duration: self.duration,
            scenario: self.scenario.clone(),
            plant: self.plant.clone(),
            controller: self.controller.clone(),
        };
        let nominal = LawOnly::try_parse_from(
            ["armrt-controller".to_string()]
                .into_iter()
                .chain(self.controller.iter().cloned()),
        )
        .map_err(|e| clap_failure("the controller's options", e))?
        .law
        .nominal;
        for (axis, value) in &self.axes {
            let option = axis_option(axis, value, &mut point, &nominal)?;
            match option {
                Some((true, option)) => point.plant.extend(option),
                Some((false, option)) => point.controller.extend(option),
                None => {}
            }
        }
        Ok(point)
    }
}

/// One axis's value: set on the point itself (rate, duration, scenario, the model errors on the plant), or
/// an option for the plant (true) or the controller (false).
fn axis_option(
    axis: &str,
    value: &Value,
    point: &mut Point,
    nominal: &crate::cli::ArmArgs,
) -> Result<Option<(bool, [String; 2])>, Failure> {
    let opt = |name: &str, v: String| [name.to_string(), v];
    Ok(match axis {
        "rate" => {
            point.rate = number(axis, value)?;
            None
        }
        "duration" => {
            point.duration = number(axis, value)?;
            None
        }
        "scenario" => {
            point.scenario = text(axis, value)?;
            None
        }
        "mass_error" | "length_error" => {
            let e = number(axis, value)?;
            let (a, b, names) = if axis == "mass_error" {
                (nominal.m1, nominal.m2, ["--m1", "--m2"])
            } else {
                (nominal.l1, nominal.l2, ["--l1", "--l2"])
            };
            point
                .plant
                .extend(opt(names[0], format!("{}", a * (1.0 + e))));
            point
                .plant
                .extend(opt(names[1], format!("{}", b * (1.0 + e))));
            None
        }
        "payload" => Some((true, opt("--payload", format!("{}", number(axis, value)?)))),
        "friction" => Some((true, opt("--friction", pair(axis, value)?))),
        "noise" => Some((true, opt("--noise", pair(axis, value)?))),
        "torque_limit" => Some((true, opt("--torque-limit", pair(axis, value)?))),
        "noise_seed" => Some((true, opt("--noise-seed", text(axis, value)?))),
        "fallback" => Some((true, opt("--fallback", text(axis, value)?))),
        "miss_rate" => Some((
            true,
            opt("--miss-rate", format!("{}", number(axis, value)?)),
        )),
        "miss_seed" => Some((true, opt("--miss-seed", text(axis, value)?))),
        "miss_kind" => Some((true, opt("--miss-kind", text(axis, value)?))),
        "miss_ticks" => Some((true, opt("--miss-ticks", text(axis, value)?))),
        "misses_like" => Some((true, opt("--misses-like", text(axis, value)?))),
        "misses_from" => Some((true, opt("--misses-from", text(axis, value)?))),
        "zeta" => Some((false, opt("--zeta", format!("{}", number(axis, value)?)))),
        "omega0" => Some((false, opt("--omega0", format!("{}", number(axis, value)?)))),
        "law" => Some((false, opt("--law", text(axis, value)?))),
        "horizon" => Some((false, opt("--horizon", text(axis, value)?))),
        "trajectory" => Some((false, opt("--trajectory", text(axis, value)?))),
        _ => {
            let known: Vec<&str> = AXES.iter().map(|(name, _)| *name).collect();
            return Err(Failure::bad_input(format!(
                "unknown axis {axis:?} (the axes: {})",
                known.join(", ")
            )));
        }
    })
}

fn clap_failure(what: &str, e: clap::Error) -> Failure {
    let text = e.to_string();
    let first = text
        .lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .trim_start_matches("error: ");
    Failure::bad_input(format!("{what}: {first}"))
}

/// A point ready to run: the plant and law built exactly as the processes build them.
pub struct Prepared {
    plant: ArmPlant,
    law: crate::law::Law,
    reference: crate::trajectory::Trajectory,
    initial: crate::JointState,
    timing: crate::node::plant::Timing,
    misses: crate::node::misses::MissSchedule,
    ticks: u64,
}

impl Point {
    /// armrt-plant's command line of this point, as scripts/run.sh in lockstep gives it.
    fn plant_argv(&self) -> Vec<String> {
        let head = [
            "armrt-plant",
            "--run",
            "sweep",
            "--mode",
            "lockstep",
            "--rate",
            &format!("{}", self.rate),
            "--scenario",
            &self.scenario,
        ];
        head.iter()
            .map(|s| s.to_string())
            .chain(self.plant.iter().cloned())
            .collect()
    }

    /// Parses and builds everything the run needs; any option the processes would refuse is refused here.
    pub fn prepare(&self) -> Result<Prepared, Failure> {
        let plant_args = crate::cli::setup::plant::Args::try_parse_from(self.plant_argv())
            .map_err(|e| clap_failure("the plant's options", e))?;
        let law_args = LawOnly::try_parse_from(
            ["armrt-controller", "--scenario", &self.scenario]
                .iter()
                .map(|s| s.to_string())
                .chain(self.controller.iter().cloned()),
        )
        .map_err(|e| clap_failure("the controller's options", e))?;
        let physics = &plant_args.physics;
        let model = physics.variant.model(physics.arm.params()?)?;
        let (initial, _) = physics.scenario.resolve()?;
        let timing = plant_args.node.timing()?;
        let misses = plant_args.node.misses.schedule(Mode::Lockstep)?;
        let plant = ArmPlant {
            model,
            noise: physics.variant.noise()?,
            description: String::new(),
        };
        let setup = &law_args.law;
        let seed_law = setup.gains.controller(setup.nominal.params()?)?;
        let (law_initial, theta_d) = setup.scenario.resolve()?;
        let reference = setup.trajectory.trajectory(law_initial.theta, theta_d)?;
        let law = setup.kind.law(seed_law)?;
        if !self.duration.is_finite() || self.duration <= 0.0 {
            return Err(Failure::bad_input(format!(
                "duration {} s must be a positive number",
                self.duration
            )));
        }
        // As the supervisor counts them (supervisor/src/session/start.rs).
        let ticks = (self.duration * 1e9 / timing.period_ns as f64).round();
        if ticks < 1.0 {
            return Err(Failure::bad_input(format!(
                "duration {} s is shorter than one tick at {} Hz",
                self.duration, self.rate
            )));
        }
        Ok(Prepared {
            plant,
            law,
            reference,
            initial,
            timing,
            misses,
            ticks: ticks as u64,
        })
    }
}

impl Prepared {
    /// The point's lockstep run in-process, scored as it runs.
    pub fn run(self) -> Result<Score, Failure> {
        let mut scorer = Scorer::new(self.timing.period_ns as f64 * 1e-9);
        crate::study::sim::run_in_memory_each(
            self.plant,
            self.law,
            self.reference,
            self.initial,
            self.timing,
            self.ticks,
            self.misses,
            |t| {
                scorer.add(&ScoredTick::new(
                    &t.state,
                    t.torque.map(|t| t.theta_d),
                    t.report.outcome,
                ))
            },
        )?;
        Ok(scorer.finish())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(axes: serde_json::Value, controller: &[&str]) -> PointSpec {
        serde_json::from_value(serde_json::json!({
            "index": 3,
            "controller": controller,
            "axes": axes,
        }))
        .expect("a point")
    }

    #[test]
    fn a_mass_error_scales_the_controllers_nominal_masses_into_the_plants() {
        let point = spec(serde_json::json!({"mass_error": 0.25}), &["--m1", "2"])
            .resolve()
            .expect("resolves");
        assert_eq!(point.plant, ["--m1", "2.5", "--m2", "1.25"]);
        assert_eq!(point.controller, ["--m1", "2"]);
    }

    #[test]
    fn pair_axes_take_one_number_for_both_joints_or_two() {
        let point = spec(
            serde_json::json!({"friction": 0.5, "torque_limit": [40, 30.5], "zeta": 0.9, "rate": 500}),
            &[],
        )
        .resolve()
        .expect("resolves");
        assert_eq!(
            point.plant,
            ["--friction", "0.5,0.5", "--torque-limit", "40,30.5"]
        );
        assert_eq!(point.controller, ["--zeta", "0.9"]);
        assert_eq!(point.rate, 500.0);
    }

    #[test]
    fn an_unknown_axis_or_a_value_of_the_wrong_kind_is_refused() {
        let unknown = spec(serde_json::json!({"paylod": 1}), &[]).resolve();
        assert!(unknown.is_err_and(|f| f.message.contains("unknown axis \"paylod\"")));
        let text = spec(serde_json::json!({"payload": "heavy"}), &[]).resolve();
        assert!(text.is_err_and(|f| f.message.contains("not a finite number")));
    }

    #[test]
    fn a_point_runs_with_the_ticks_the_supervisor_would_count() {
        let mut point = spec(serde_json::json!({"duration": 0.0105}), &[])
            .resolve()
            .expect("resolves");
        let score = point.prepare().expect("prepares").run().expect("runs");
        assert_eq!(score.ticks, 11);
        point.duration = 0.0001;
        assert!(point.prepare().is_err());
    }
}
