//! Changes asked for while a run goes on (by a live client, or replayed from an earlier log with
//! `--steer-from`): checked here, applied by the controller from a stated tick exactly as a `--setpoint`
//! is, and recorded on `/armrt/steering`, accepted or refused, so a replay of the same changes at the
//! same ticks gives the same bits.

use armrt::cdr::Steering;
use armrt::control::{design, Gains};
use armrt::protocol::{ControlCommand, CONTROL_GAINS, CONTROL_SETPOINT};
use std::path::Path;

/// One change: a new reference, or new gains (with the response they were designed from, if any).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    Setpoint([f64; 2]),
    Gains {
        gains: Gains,
        zeta: f64,
        omega0: f64,
    },
}

/// What a client may send on the steering topic, as JSON; any other key or type is refused.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Asked {
    theta_d: Option<[f64; 2]>,
    zeta: Option<f64>,
    omega0: Option<f64>,
    k1: Option<f64>,
    k2: Option<f64>,
    k3: Option<f64>,
}

const FORMS: &str =
    r#"send {"theta_d": [θ1, θ2]}, {"zeta": ζ, "omega0": ω0} or {"k1": k1, "k2": k2}"#;

/// The change a client's JSON asks for, checked: finite values, ζ ≥ 1/√2, ω0 > 0, positive gains.
pub fn parse(payload: &[u8]) -> Result<Change, String> {
    let asked: Asked = serde_json::from_slice(payload).map_err(|e| format!("{e}: {FORMS}"))?;
    match asked {
        Asked {
            theta_d: Some(theta_d),
            zeta: None,
            omega0: None,
            k1: None,
            k2: None,
            k3: None,
        } => {
            if theta_d.iter().all(|t| t.is_finite()) {
                Ok(Change::Setpoint(theta_d))
            } else {
                Err(format!("theta_d {theta_d:?} is not finite"))
            }
        }
        Asked {
            theta_d: None,
            zeta: Some(zeta),
            omega0: Some(omega0),
            k1: None,
            k2: None,
            k3: None,
        } => {
            let designed = design(zeta, omega0).map_err(|e| e.to_string())?;
            Ok(Change::Gains {
                gains: designed.gains,
                zeta,
                omega0,
            })
        }
        Asked {
            theta_d: None,
            zeta: None,
            omega0: None,
            k1: Some(k1),
            k2: Some(k2),
            k3,
        } => {
            let gains = Gains::direct(k1, k2, k3.unwrap_or(k1)).map_err(|e| e.to_string())?;
            Ok(Change::Gains {
                gains,
                zeta: f64::NAN,
                omega0: f64::NAN,
            })
        }
        _ => Err(format!("one change per message: {FORMS}")),
    }
}

impl Change {
    /// The control command that applies this change from state `from_seq` on.
    pub fn command(&self, from_seq: u64) -> ControlCommand {
        match *self {
            Change::Setpoint(theta_d) => ControlCommand {
                kind: CONTROL_SETPOINT,
                theta_d,
                apply_at_seq: from_seq,
                ..Default::default()
            },
            Change::Gains { gains, .. } => ControlCommand {
                kind: CONTROL_GAINS,
                gains: [gains.k1, gains.k2, gains.k3],
                apply_at_seq: from_seq,
                ..Default::default()
            },
        }
    }

    /// The log record: accepted from `from_seq`, or refused (`Err(reason)`).
    pub fn record(&self, outcome: Result<u64, &str>, source: &str) -> Steering {
        let (kind, theta_d, gains, zeta, omega0) = match *self {
            Change::Setpoint(theta_d) => ("setpoint", theta_d, [f64::NAN; 3], f64::NAN, f64::NAN),
            Change::Gains {
                gains,
                zeta,
                omega0,
            } => (
                "gains",
                [f64::NAN; 2],
                [gains.k1, gains.k2, gains.k3],
                zeta,
                omega0,
            ),
        };
        Steering {
            from_seq: *outcome.as_ref().unwrap_or(&0),
            kind: kind.to_owned(),
            theta_d,
            gains,
            zeta,
            omega0,
            accepted: outcome.is_ok(),
            reason: outcome.err().unwrap_or_default().to_owned(),
            source: source.to_owned(),
        }
    }

    /// What the client is told.
    pub fn describe(&self) -> String {
        match self {
            Change::Setpoint(t) => format!("setpoint θd = ({}, {}) rad", t[0], t[1]),
            Change::Gains { gains, .. } => format!(
                "gains k1 {:.6}, k2 {:.6}, k3 {:.6}",
                gains.k1, gains.k2, gains.k3
            ),
        }
    }
}

/// A record for a message that is not a change at all (bad JSON, another topic).
pub fn refused_message(reason: &str, source: &str) -> Steering {
    Steering {
        from_seq: 0,
        kind: String::new(),
        theta_d: [f64::NAN; 2],
        gains: [f64::NAN; 3],
        zeta: f64::NAN,
        omega0: f64::NAN,
        accepted: false,
        reason: reason.to_owned(),
        source: source.to_owned(),
    }
}

/// The accepted changes of an earlier run's log, by the tick they applied from.
pub fn from_log(path: &Path) -> Result<Vec<(u64, Change)>, String> {
    let log = armrt::log::read::read(path).map_err(|e| format!("--steer-from: {e}"))?;
    log.steering
        .iter()
        .filter(|s| s.accepted)
        .map(|s| {
            let change = match s.kind.as_str() {
                "setpoint" if s.theta_d.iter().all(|t| t.is_finite()) => {
                    Change::Setpoint(s.theta_d)
                }
                "setpoint" => {
                    return Err(format!(
                        "--steer-from {}: a setpoint of {:?} is not finite",
                        path.display(),
                        s.theta_d
                    ))
                }
                "gains" => Change::Gains {
                    gains: Gains::direct(s.gains[0], s.gains[1], s.gains[2])
                        .map_err(|e| format!("--steer-from {}: {e}", path.display()))?,
                    zeta: s.zeta,
                    omega0: s.omega0,
                },
                other => {
                    return Err(format!(
                        "--steer-from {}: a steering record of kind {other:?}",
                        path.display()
                    ))
                }
            };
            Ok((s.from_seq, change))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_damping_ratio_below_one_over_root_two_is_refused_with_the_reason() {
        let err = parse(br#"{"zeta": 0.5, "omega0": 4}"#).unwrap_err();
        assert!(err.contains("below 1/sqrt(2)"), "{err}");
    }

    #[test]
    fn a_gain_of_the_wrong_type_or_an_unknown_key_is_refused() {
        assert!(parse(br#"{"zeta": "high", "omega0": 4}"#).is_err());
        assert!(parse(br#"{"kp": 3}"#).is_err());
        assert!(parse(br#"{"theta_d": [0.1]}"#).is_err());
        assert!(parse(br#"{"theta_d": [0.1, 0.2], "zeta": 1.0, "omega0": 4}"#).is_err());
        assert!(parse(br#"{"k1": 1e999, "k2": 1}"#).is_err());
    }

    #[test]
    fn a_response_becomes_the_gains_of_its_design() {
        let Change::Gains { gains, .. } = parse(br#"{"zeta": 1.0, "omega0": 5}"#).unwrap() else {
            panic!("not gains");
        };
        let expected = design(1.0, 5.0).unwrap().gains;
        assert_eq!(gains, expected);
        assert_eq!(
            parse(br#"{"theta_d": [0.5, -0.25]}"#).unwrap(),
            Change::Setpoint([0.5, -0.25])
        );
    }
}
