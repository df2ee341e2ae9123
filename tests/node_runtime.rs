//! The node runtime without processes: the plant and controller steps under the clock master and the
//! responder, over the in-memory transport, give the reference's bits.

use armrt::law::Law;
use armrt::node::controller::ControllerStep;
use armrt::node::plant::PlantStep;
use armrt::plant_model::PlantModel;
use armrt::protocol::{ControllerStats, FLAG_SAFE_MODE};
use armrt::study::sim::{run, run_in_memory, run_law, PipelineTick};
use armrt::trajectory::Trajectory;
use armrt::{ArmParams, Controller, Joint, JointState, Scenario, SimConfig};
use std::time::Duration;

const PERIOD_NS: u64 = 1_000_000;

fn same_bits(a: Joint, b: [f64; 2]) -> bool {
    (0..2).all(|j| a[j].to_bits() == b[j].to_bits())
}

fn seed_in_memory(scenario: &Scenario, ticks: u64) -> Vec<PipelineTick> {
    run_in_memory(
        PlantModel::ideal(ArmParams::seed()),
        Law::OneStep(Controller::seed()),
        Trajectory::Step {
            theta_d: scenario.theta_d,
        },
        scenario.initial,
        PERIOD_NS,
        ticks,
    )
    .expect("in-memory run")
}

#[test]
fn the_in_memory_pipeline_equals_the_reference_bit_for_bit_in_both_seed_scenarios() {
    for name in Scenario::PRESETS {
        let scenario = Scenario::preset(name).expect("preset");
        let reference = run(&SimConfig::seed(&scenario, 1e-3, 3000));
        let ticks = seed_in_memory(&scenario, 3000);
        assert_eq!(ticks.len(), 3000);
        assert_eq!(ticks.len(), reference.len());
        for (t, r) in ticks.iter().zip(&reference) {
            let torque = t.torque.expect("every state answered");
            assert_eq!(t.state.seq, r.tick);
            assert_eq!(torque.seq, r.tick, "the torque answers its own state");
            assert!(same_bits(r.theta, t.state.theta), "θ at tick {}", r.tick);
            assert!(same_bits(r.omega, t.state.omega), "ω at tick {}", r.tick);
            assert!(same_bits(r.tau, torque.tau), "τ at tick {}", r.tick);
            assert!(same_bits(r.v, torque.v), "v at tick {}", r.tick);
        }
    }
}

#[test]
fn the_in_memory_pipeline_equals_run_law_with_torque_limits_and_the_constrained_law() {
    let scenario = Scenario::preset("ii").expect("preset");
    let limit = Joint::new(50.0, 50.0);
    let plant = PlantModel {
        torque_limit: Some(limit),
        ..PlantModel::ideal(ArmParams::seed())
    };
    let law = || {
        Law::constrained(
            Controller::seed(),
            10,
            Some(limit),
            Duration::from_secs(1),
            true,
        )
        .expect("law")
    };
    let reference = Trajectory::Step {
        theta_d: scenario.theta_d,
    };
    let expected = run_law(&plant, &mut law(), &reference, scenario.initial, 1e-3, 2000);
    let ticks = run_in_memory(plant, law(), reference, scenario.initial, PERIOD_NS, 2000)
        .expect("in-memory run");
    assert_eq!((ticks.len(), expected.len()), (2000, 2000));
    for (t, e) in ticks.iter().zip(&expected) {
        let torque = t.torque.expect("every state answered");
        assert!(
            same_bits(e.record.theta, t.state.theta),
            "θ at tick {}",
            e.record.tick
        );
        assert!(
            same_bits(e.tau_applied, t.state.tau_applied),
            "applied τ at {}",
            e.record.tick
        );
        assert!(
            same_bits(e.record.tau, torque.tau),
            "τ at tick {}",
            e.record.tick
        );
    }
}

/// A plant whose step is not the arm's: it moves θ1 by the torque it is given, and remembers every torque.
struct Recording {
    taus: Vec<Joint>,
}

impl PlantStep for Recording {
    fn step(&mut self, state: &JointState, tau: &Joint, dt: f64) -> JointState {
        self.taus.push(*tau);
        JointState::new(
            state.theta + Joint::new(tau[0] * dt * 1e-3, 0.0),
            state.omega,
        )
    }
    fn gravity(&self, _theta: &Joint) -> Joint {
        Joint::zeros()
    }
    fn describe(&self) -> String {
        "a plant that records its torques".to_owned()
    }
}

#[test]
fn the_runtime_publishes_what_the_plant_step_computes_under_the_torque_that_answered_the_last_state(
) {
    let scenario = Scenario::preset("i").expect("preset");
    let reference = Trajectory::Step {
        theta_d: scenario.theta_d,
    };
    let plant = Recording { taus: Vec::new() };
    let ticks = run_in_memory(
        plant,
        Law::OneStep(Controller::seed()),
        reference,
        scenario.initial,
        PERIOD_NS,
        100,
    )
    .expect("in-memory run");
    assert_eq!(ticks.len(), 100);
    for k in 1..ticks.len() {
        let answer = ticks[k - 1].torque.expect("answered");
        // Tick k applied the torque for state k−1 (no limits: as commanded) and published what the step made.
        assert!(
            same_bits(Joint::from(answer.tau), ticks[k].state.tau_applied),
            "τ at {k}"
        );
        let moved = ticks[k - 1].state.theta[0] + answer.tau[0] * 1e-3 * 1e-3;
        assert_eq!(
            ticks[k].state.theta[0].to_bits(),
            moved.to_bits(),
            "θ1 at {k}"
        );
        assert_eq!(ticks[k].state.theta[1], scenario.initial.theta[1]);
    }
}

/// The seed law, except that it answers the states in `faulty` with a non-finite torque (which the plant
/// treats as no answer at all).
struct Faulty {
    law: Law,
    faulty: std::ops::Range<u64>,
    tick: u64,
}

impl ControllerStep for Faulty {
    fn command(
        &mut self,
        state: &JointState,
        reference: &Trajectory,
        t: f64,
    ) -> (armrt::Command, Option<ControllerStats>) {
        let (mut cmd, stats) = ControllerStep::command(&mut self.law, state, reference, t);
        if self.faulty.contains(&self.tick) {
            cmd.tau = Joint::new(f64::NAN, 0.0);
        }
        self.tick += 1;
        (cmd, stats)
    }
    fn describe(&self, _reference: &Trajectory) -> String {
        "the seed law with NaN answers".to_owned()
    }
}

fn safe_mode_ticks(ticks: &[PipelineTick]) -> Vec<u64> {
    ticks
        .iter()
        .filter(|t| t.state.flags & FLAG_SAFE_MODE != 0)
        .map(|t| t.state.seq)
        .collect()
}

#[test]
fn twenty_missing_answers_put_the_plant_in_safe_mode_and_a_hundred_good_ones_end_it() {
    let scenario = Scenario::preset("i").expect("preset");
    let controller = Faulty {
        law: Law::OneStep(Controller::seed()),
        faulty: 50..80,
        tick: 0,
    };
    let reference = Trajectory::Step {
        theta_d: scenario.theta_d,
    };
    let plant = PlantModel::ideal(ArmParams::seed());
    let ticks = run_in_memory(
        plant,
        controller,
        reference,
        scenario.initial,
        PERIOD_NS,
        400,
    )
    .expect("in-memory run");
    // The answers to states 50..80 are missing at ticks 51..81; the 20th miss is at tick 70. Safe mode ends
    // with the 100th good answer after it: states 80..180, applied at ticks 81..181.
    let expected: Vec<u64> = (70..180).collect();
    assert_eq!(safe_mode_ticks(&ticks), expected);
    // In safe mode the plant brakes: τ = G(θ) − Kd θ̇ of the state it integrates from.
    let arm = ArmParams::seed();
    for k in 71..180 {
        let previous = &ticks[k - 1].state;
        let x = JointState::new(previous.theta.into(), previous.omega.into());
        let brake = arm.gravity(&x.theta) - x.omega * 5.0;
        assert!(
            same_bits(brake, ticks[k].state.tau_applied),
            "brake at tick {k}"
        );
    }
}
