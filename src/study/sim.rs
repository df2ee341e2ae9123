//! The in-process reference loop: the same math as the plant and controller processes, no processes.
//!
//! Tick k follows the pipeline's timing model: the plant integrates x_k from x_{k−1} with the torque
//! that answered state k−1, then the controller answers x_k. The multi-process pipeline in lockstep
//! mode must reproduce this trajectory bit for bit.

use crate::cli::Failure;
use crate::control::Controller;
use crate::model::{ArmParams, Joint, JointState};
pub use crate::node::clock::tick_time;
use crate::node::controller::{ControllerPorts, ControllerStep, Responder};
use crate::node::memory::Memory;
use crate::node::misses::MissSchedule;
use crate::node::plant::{Answer, ClockMaster, PlantPorts, PlantStep, Timing};
use crate::node::transport::{Inbox, Transport};
use crate::node::Wait;
use crate::protocol::{
    StateSample, TickReport, TorqueSample, TOPIC_STATE, TOPIC_TICK, TOPIC_TORQUE,
};
pub use crate::scenario::Scenario;

/// Everything a reference run needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    pub plant: ArmParams,
    pub controller: Controller,
    pub initial: JointState,
    pub theta_d: Joint,
    /// Tick period T in seconds; also the integrator step.
    pub period: f64,
    /// Number of ticks, tick 0 being the initial state.
    pub ticks: u64,
}

impl SimConfig {
    /// A seed scenario with the seed's arm and controller.
    pub fn seed(scenario: &Scenario, period: f64, ticks: u64) -> Self {
        Self {
            plant: ArmParams::seed(),
            controller: Controller::seed(),
            initial: scenario.initial,
            theta_d: scenario.theta_d,
            period,
            ticks,
        }
    }
}

/// One tick: the state x_k at t_k = k·T and the command that answers it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    pub tick: u64,
    pub time: f64,
    pub theta: Joint,
    pub omega: Joint,
    pub v: Joint,
    pub tau: Joint,
}

/// Runs the reference loop and returns every tick.
pub fn run(cfg: &SimConfig) -> Vec<TickRecord> {
    let capacity = usize::try_from(cfg.ticks).unwrap_or(0);
    let mut out = Vec::with_capacity(capacity);
    let mut state = cfg.initial;
    for tick in 0..cfg.ticks {
        if tick > 0 {
            let tau_prev = out.last().map_or_else(Joint::zeros, |r: &TickRecord| r.tau);
            state = cfg.plant.step(&state, &tau_prev, cfg.period);
        }
        let cmd = cfg.controller.command(&state, &cfg.theta_d);
        out.push(TickRecord {
            tick,
            time: tick_time(tick, cfg.period),
            theta: state.theta,
            omega: state.omega,
            v: cmd.v,
            tau: cmd.tau,
        });
    }
    out
}

/// One tick of [`run_law`]: also the torque the plant applied, the reference, and what the law took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawTick {
    pub record: TickRecord,
    pub theta_d: Joint,
    /// The torque the plant applied over the step into this tick (after saturation).
    pub tau_applied: Joint,
    pub solve: Option<crate::mpc::Solve>,
    /// Wall time of the law's evaluation, ns (for comparisons; not part of the trajectory).
    pub compute_ns: u64,
}

/// The reference loop with any law, reference trajectory and plant physics (torque limits, friction,
/// payload): the same tick model as [`run`] and as the pipeline in lockstep.
pub fn run_law(
    plant: &crate::plant_model::PlantModel,
    law: &mut crate::law::Law,
    reference: &crate::trajectory::Trajectory,
    initial: JointState,
    period: f64,
    ticks: u64,
) -> Vec<LawTick> {
    let mut out: Vec<LawTick> = Vec::with_capacity(usize::try_from(ticks).unwrap_or(0));
    let mut state = initial;
    let mut tau_applied = Joint::zeros();
    for tick in 0..ticks {
        if let Some(last) = out.last() {
            tau_applied = plant.saturate(&last.record.tau);
            state = plant.step(&state, &tau_applied, period);
        }
        let t = tick_time(tick, period);
        let began = std::time::Instant::now();
        let (cmd, solve) = law.command(&state, reference, t);
        let compute_ns = began.elapsed().as_nanos() as u64;
        out.push(LawTick {
            record: TickRecord {
                tick,
                time: t,
                theta: state.theta,
                omega: state.omega,
                v: cmd.v,
                tau: cmd.tau,
            },
            theta_d: reference.at(t).theta,
            tau_applied,
            solve,
            compute_ns,
        });
    }
    out
}

/// 2 % settling time of an error signal: the time after the last sample whose magnitude exceeds
/// 2 % of the initial error. `None` if the signal is still outside the band at the end.
pub fn settling_time(times: &[f64], errors: &[f64], fraction: f64) -> Option<f64> {
    let e0 = errors.first()?.abs();
    let band = fraction * e0;
    match errors.iter().rposition(|e| e.abs() > band) {
        None => Some(times[0]),
        Some(last) if last + 1 < times.len() => Some(times[last + 1]),
        Some(_) => None,
    }
}

/// Error of the ideal second-order response ω0²/(s² + 2ζω0 s + ω0²) to a step, from rest, at time t,
/// as a multiple of the initial error (1 at t = 0, → 0). Valid for 0 < ζ < 1.
pub fn ideal_error_fraction(zeta: f64, omega0: f64, t: f64) -> f64 {
    let wd = omega0 * (1.0 - zeta * zeta).sqrt();
    let decay = (-zeta * omega0 * t).exp();
    decay * ((wd * t).cos() + zeta * omega0 / wd * (wd * t).sin())
}

/// One tick of [`run_in_memory`], as the supervisor would log it: the state the plant published and the
/// torque that answered it (None for a state the controller refused).
#[derive(Debug, Clone, Copy)]
pub struct PipelineTick {
    pub state: StateSample,
    pub torque: Option<TorqueSample>,
    /// The plant's tick report for this state (the outcome of the torque that answered the one before).
    pub report: TickReport,
}

/// The lockstep pipeline inside one process: the plant and controller steps under the node runtime's
/// clock master and responder, over the in-memory transport, in the order the processes take in
/// lockstep (publish x_k, answer it, collect the answer, integrate). With the built-in arm and law it
/// gives the bits of [`run`], [`run_law`] and the multi-process lockstep run.
pub fn run_in_memory<P: PlantStep, C: ControllerStep>(
    plant: P,
    controller: C,
    reference: crate::trajectory::Trajectory,
    initial: JointState,
    period_ns: u64,
    ticks: u64,
) -> Result<Vec<PipelineTick>, Failure> {
    run_in_memory_with_misses(
        plant,
        controller,
        reference,
        initial,
        period_ns,
        ticks,
        MissSchedule::None,
    )
}

/// [`run_in_memory`] with lockstep's forced misses (docs/robustness.md): the bits of an armrt-plant
/// lockstep run given the same schedule.
pub fn run_in_memory_with_misses<P: PlantStep, C: ControllerStep>(
    plant: P,
    controller: C,
    reference: crate::trajectory::Trajectory,
    initial: JointState,
    period_ns: u64,
    ticks: u64,
    misses: MissSchedule,
) -> Result<Vec<PipelineTick>, Failure> {
    let mut out = Vec::with_capacity(usize::try_from(ticks).unwrap_or(0));
    let timing = Timing::lockstep(period_ns);
    let keep = |tick: &PipelineTick| out.push(*tick);
    run_in_memory_each(
        plant, controller, reference, initial, timing, ticks, misses, keep,
    )?;
    Ok(out)
}

/// The lockstep pipeline in-process under any lockstep timing (fallback, watchdog) that armrt-plant's options
/// give, handing each tick to `each` as it is made and keeping none: what a sweep point runs.
#[allow(clippy::too_many_arguments)]
pub fn run_in_memory_each<P: PlantStep, C: ControllerStep>(
    plant: P,
    controller: C,
    reference: crate::trajectory::Trajectory,
    initial: JointState,
    timing: Timing,
    ticks: u64,
    misses: MissSchedule,
    mut each: impl FnMut(&PipelineTick),
) -> Result<(), Failure> {
    let bus = Memory::new();
    let wire = |e| Failure::transport(format!("in-memory transport: {e}"));
    let plant_ports = PlantPorts::open(&bus, &timing).map_err(wire)?;
    let controller_ports = ControllerPorts::open(&bus, Wait::Block).map_err(wire)?;
    let logged_states = bus
        .subscriber::<StateSample>(TOPIC_STATE, 2)
        .map_err(wire)?;
    let logged_torques = bus
        .subscriber::<TorqueSample>(TOPIC_TORQUE, 2)
        .map_err(wire)?;
    let logged_ticks = bus.subscriber::<TickReport>(TOPIC_TICK, 2).map_err(wire)?;
    let mut master = ClockMaster::new(plant, initial, timing).with_misses(misses);
    let mut responder = Responder::new(controller, reference, Vec::new());
    let mut answer = Answer::INITIAL;
    for k in 0..ticks {
        let now = Memory::now_ns();
        master.tick(&plant_ports, k, 0, now, &answer, k + 1 == ticks)?;
        responder.answer_newest(&controller_ports)?;
        answer = master.collect_answer(&plant_ports, k, None, 0)?;
        if k + 1 < ticks && answer.sample.is_some() {
            // As the process plant does: once per answered state, none for the last one.
            master.force_miss(k, &mut answer);
        }
        let state = logged_states
            .receive()
            .map_err(wire)?
            .ok_or_else(|| Failure::transport(format!("state {k} was not published")))?;
        let torque = logged_torques.receive().map_err(wire)?;
        let report = logged_ticks
            .receive()
            .map_err(wire)?
            .ok_or_else(|| Failure::transport(format!("tick report {k} was not published")))?;
        each(&PipelineTick {
            state,
            torque,
            report,
        });
    }
    Ok(())
}
