//! The controller's tick: wait for a state, answer it. Allocation-free inside the loop.

use armrt::cli::Failure;
use armrt::control::Law;
use armrt::mpc::Solve;
use armrt::protocol::{
    self, ControlCommand, ControllerStats, Hello, PeerInfo, StateSample, TorqueSample,
    CONTROL_SETPOINT, CONTROL_STOP, EVENT_STATE, EVENT_TORQUE, FLAG_LAST, SOLVE_ACTIVE_SET,
    SOLVE_FALLBACK, SOLVE_SOLVED, SOLVE_UNCONSTRAINED, TOPIC_CONTROL, TOPIC_CONTROLLER_STATS,
    TOPIC_HELLO, TOPIC_INFO, TOPIC_STATE, TOPIC_TORQUE,
};
use armrt::timing::monotonic_ns;
use armrt::trajectory::Trajectory;
use armrt::{Joint, JointState};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Longest single wait: bounds how long a Stop or a signal can go unnoticed.
const WAIT_SLICE: Duration = Duration::from_millis(20);

pub struct Ports {
    pub state: Subscriber<ipc::Service, StateSample, ()>,
    pub torque: Publisher<ipc::Service, TorqueSample, ()>,
    pub control: Subscriber<ipc::Service, ControlCommand, ()>,
    pub hello: Publisher<ipc::Service, Hello, ()>,
    pub info: Publisher<ipc::Service, PeerInfo, ()>,
    pub stats: Publisher<ipc::Service, ControllerStats, ()>,
    /// Only with `--wait block`: a listener nobody waits on would make every state's notify a system call
    /// on the plant's tick that wakes nobody.
    pub state_ready: Option<Listener<ipc::Service>>,
    pub torque_ready: Notifier<ipc::Service>,
}

impl Ports {
    pub fn connect_now(&self) -> Result<(), protocol::Error> {
        protocol::connect_now(&[
            &self.state,
            &self.torque,
            &self.control,
            &self.stats,
            &self.torque_ready,
        ])
    }

    pub fn open(node: &Node<ipc::Service>, run: &str, wait: Wait) -> Result<Self, protocol::Error> {
        Ok(Self {
            state: protocol::subscriber(node, run, TOPIC_STATE, 16)?,
            torque: protocol::publisher(node, run, TOPIC_TORQUE)?,
            control: protocol::subscriber(node, run, TOPIC_CONTROL, 16)?,
            hello: protocol::publisher(node, run, TOPIC_HELLO)?,
            info: protocol::publisher(node, run, TOPIC_INFO)?,
            stats: protocol::publisher(node, run, TOPIC_CONTROLLER_STATS)?,
            state_ready: if wait == Wait::Block {
                Some(protocol::listener(node, run, EVENT_STATE)?)
            } else {
                None
            },
            torque_ready: protocol::notifier(node, run, EVENT_TORQUE)?,
        })
    }
}

/// How the controller waits for the next state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Wait {
    /// Sleep on the plant's state-ready event (default; no CPU use while idle).
    Block,
    /// Poll the state queue in a tight loop: lowest latency, one CPU fully busy.
    Spin,
}

/// Polls between checks of the stop flag and the control queue in spin mode.
const SPIN_CHECK_EVERY: u32 = 4096;

pub struct Answerer {
    pub law: Law,
    reference: Trajectory,
    /// Reference changes still to come, by the state seq they apply from (deterministic in lockstep).
    /// Capacity fixed before the loop; changes beyond it are refused and counted, never allocated.
    setpoints: Vec<(u64, Joint)>,
    /// Fault injection: (state seq, extra delay ns) sorted by seq; the answer to that state is held back.
    delays: Vec<(u64, u64)>,
    /// Torques published (also each torque's `count`, so a gap is a lost sample).
    pub published: u64,
    pub stats_published: u64,
    pub states_skipped: u64,
    pub rejected_states: u64,
    pub refused_setpoints: u64,
}

impl Answerer {
    pub fn new(law: Law, reference: Trajectory, mut delays: Vec<(u64, u64)>) -> Self {
        delays.sort_unstable();
        Self {
            law,
            reference,
            setpoints: Vec::with_capacity(protocol::MAX_SETPOINTS),
            delays,
            published: 0,
            stats_published: 0,
            states_skipped: 0,
            rejected_states: 0,
            refused_setpoints: 0,
        }
    }

    /// Answers states until Stop (returns true) or a signal (returns false).
    pub fn serve(
        &mut self,
        ports: &Ports,
        stop: &AtomicBool,
        wait: Wait,
        stale_after: Duration,
    ) -> Result<bool, Failure> {
        let mut spins: u32 = 0;
        let stale_ns = stale_after.as_nanos() as u64;
        let mut last_state_ns = monotonic_ns();
        loop {
            if let Some(listener) = &ports.state_ready {
                protocol::wait_event(listener, WAIT_SLICE)
                    .map_err(|e| Failure::transport(format!("waiting for state: {e:?}")))?;
            }
            let answered = self.answer_newest(ports)?;
            if answered {
                last_state_ns = monotonic_ns();
            } else if monotonic_ns().saturating_sub(last_state_ns) > stale_ns {
                return Err(Failure::peer(format!(
                    "the plant is stale: no state for {:.1} s (after {} answered)",
                    stale_after.as_secs_f64(),
                    self.published
                )));
            }
            if wait == Wait::Spin {
                if !answered {
                    core::hint::spin_loop();
                    spins += 1;
                    if spins < SPIN_CHECK_EVERY {
                        continue;
                    }
                }
                spins = 0;
            }
            if self.poll_control(ports) {
                return Ok(true);
            }
            if stop.load(Ordering::Relaxed) {
                return Ok(false);
            }
        }
    }

    /// Takes every queued state and answers the newest: an older one's deadline has passed already.
    /// In lockstep there is never more than one.
    fn answer_newest(&mut self, ports: &Ports) -> Result<bool, Failure> {
        let mut newest: Option<StateSample> = None;
        loop {
            let received = ports
                .state
                .receive()
                .map_err(|e| Failure::transport(format!("receiving state: {e:?}")))?;
            let Some(sample) = received else { break };
            if newest.is_some() {
                self.states_skipped += 1;
            }
            newest = Some(*sample.payload());
        }
        match newest {
            Some(state) => {
                self.answer(ports, &state)?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn answer(&mut self, ports: &Ports, state: &StateSample) -> Result<(), Failure> {
        let receive_ns = monotonic_ns();
        let x = JointState::new(Joint::from(state.theta), Joint::from(state.omega));
        if !x.is_finite() || !state.sim_time.is_finite() {
            self.rejected_states += 1;
            return Ok(());
        }
        while let Some(&(from_seq, theta_d)) = self.setpoints.first() {
            if state.seq < from_seq {
                break;
            }
            // A setpoint change is a step to the new reference, whatever the trajectory was.
            self.reference = Trajectory::Step { theta_d };
            self.setpoints.remove(0);
        }
        let (cmd, solve) = self.law.command(&x, &self.reference, state.sim_time);
        self.injected_delay(state.seq);
        let torque = TorqueSample {
            seq: state.seq,
            state_stamp_ns: state.stamp_ns,
            receive_ns,
            stamp_ns: monotonic_ns(),
            tau: cmd.tau.into(),
            v: cmd.v.into(),
            theta_d: self.reference.at(state.sim_time).theta.into(),
            count: self.published,
            states_skipped: self.states_skipped,
        };
        protocol::send(&ports.torque, torque)
            .map_err(|e| Failure::transport(format!("publishing torque {}: {e:?}", state.seq)))?;
        self.published += 1;
        ports
            .torque_ready
            .notify()
            .map_err(|e| Failure::transport(format!("notifying torque {}: {e:?}", state.seq)))?;
        if let (Law::Constrained { mpc, .. }, Some(solve)) = (&self.law, solve) {
            let s = mpc.stats;
            // Nothing new to say on a tick without active limits (the report derives those), except on the
            // first and the last: the supervisor waits for the last one before it closes the log.
            let last = state.flags & FLAG_LAST != 0;
            if solve == Solve::Unconstrained && self.published > 1 && !last {
                return Ok(());
            }
            let (outcome, iterations) = match solve {
                Solve::Unconstrained => (SOLVE_UNCONSTRAINED, 0),
                Solve::Solver { iterations } => (SOLVE_SOLVED, iterations as u32),
                Solve::ActiveSet { iterations } => (SOLVE_ACTIVE_SET, iterations as u32),
                Solve::Fallback => (SOLVE_FALLBACK, 0),
            };
            let stats = ControllerStats {
                solved: s.solver,
                fallbacks: s.fallbacks,
                horizon: mpc.horizon() as u32,
                max_iterations: s.max_iterations as u32,
                seq: state.seq,
                solve: outcome,
                iterations,
                active_set: s.active_set,
            };
            protocol::send(&ports.stats, stats).map_err(|e| {
                Failure::transport(format!("publishing controller stats {}: {e:?}", state.seq))
            })?;
            self.stats_published += 1;
        }
        Ok(())
    }

    /// Holds the answer to a scheduled state back by spinning on the clock (no syscall, no sleep
    /// granularity), as a slow computation would.
    fn injected_delay(&mut self, seq: u64) {
        while let Some(&(at, delay_ns)) = self.delays.first() {
            if at > seq {
                return;
            }
            self.delays.remove(0);
            if at == seq {
                let until = monotonic_ns() + delay_ns;
                while monotonic_ns() < until {
                    core::hint::spin_loop();
                }
                return;
            }
        }
    }

    /// Handles control commands; true on Stop.
    fn poll_control(&mut self, ports: &Ports) -> bool {
        while let Ok(Some(sample)) = ports.control.receive() {
            if sample.payload().kind == CONTROL_STOP {
                return true;
            }
            self.on_command(sample.payload());
        }
        false
    }

    /// Queues a setpoint change in seq order (no allocation: the capacity is reserved up front).
    pub fn on_command(&mut self, cmd: &ControlCommand) {
        if cmd.kind != CONTROL_SETPOINT || !cmd.theta_d.iter().all(|t| t.is_finite()) {
            return;
        }
        if self.setpoints.len() == self.setpoints.capacity() {
            self.refused_setpoints += 1;
            return;
        }
        let at = self
            .setpoints
            .partition_point(|&(seq, _)| seq <= cmd.apply_at_seq);
        self.setpoints
            .insert(at, (cmd.apply_at_seq, Joint::from(cmd.theta_d)));
    }
}
