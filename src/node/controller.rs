//! The controller's runtime: sleep until the plant signals a state, answer the newest one with the
//! controller step, publish the torque with the answered state's sequence number and stamp.
//! Allocation-free inside the loop.

use super::transport::{Bell, Connect, Doorbell, Inbox, Outbox, Transport};
use super::{alloc_count, handshake, stop_requested, Ended, Wait};
pub use crate::cli::node_args::ControllerOptions;
use crate::cli::{self, Failure};
use crate::control::{Command, Gains};
use crate::law::Law;
use crate::model::{Joint, JointState};
use crate::mpc::Solve;
use crate::node::clock::monotonic_ns;
use crate::protocol::ControlKind;
use crate::protocol::{
    ControlCommand, ControllerStats, Hello, PeerInfo, StateSample, TorqueSample, CAN_RETUNE,
    CONTROL_BUFFER, EVENT_STATE, EVENT_TORQUE, FLAG_LAST, MAX_SETPOINTS, PEER_BUFFER,
    PROTOCOL_VERSION, ROLE_CONTROLLER, SOLVE_ACTIVE_SET, SOLVE_CLARABEL, SOLVE_FALLBACK,
    SOLVE_UNCONSTRAINED, TOPIC_CONTROL, TOPIC_CONTROLLER_STATS, TOPIC_HELLO, TOPIC_INFO,
    TOPIC_STATE, TOPIC_TORQUE,
};
use crate::trajectory::Trajectory;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// A controller: a torque for a state. The runtime does the rest (waits, the newest-state rule,
/// setpoint changes, refusing non-finite states, publishing, the handshake).
pub trait ControllerStep {
    /// (v_k, τ_k) for x_k at time `t` (seconds since tick 0) towards `reference`, and, for a law that
    /// solves a problem, what the solver did (its `seq` is filled in by the runtime).
    fn command(
        &mut self,
        state: &JointState,
        reference: &Trajectory,
        t: f64,
    ) -> (Command, Option<ControllerStats>);
    /// One line for the report: which law, which gains, which reference.
    fn describe(&self, reference: &Trajectory) -> String;
    /// What to print at exit (solver statistics); default nothing.
    fn summary(&self) -> Option<String> {
        None
    }
    /// Whether [`Self::retune`] works: only then does the supervisor accept gain changes for this run.
    fn retunable(&self) -> bool {
        false
    }
    /// New gains (valid: finite and positive) from this tick on; called inside the loop, so it must not
    /// allocate, lock or wait.
    fn retune(&mut self, _gains: &Gains) {}
}

impl ControllerStep for Law {
    fn command(
        &mut self,
        state: &JointState,
        reference: &Trajectory,
        t: f64,
    ) -> (Command, Option<ControllerStats>) {
        let (cmd, solve) = Law::command(self, state, reference, t);
        let stats = match (&*self, solve) {
            (Law::Constrained { mpc, .. }, Some(solve)) => {
                let s = mpc.stats;
                let (outcome, iterations) = match solve {
                    Solve::Unconstrained => (SOLVE_UNCONSTRAINED, 0),
                    Solve::Clarabel { iterations } => (SOLVE_CLARABEL, iterations as u32),
                    Solve::ActiveSet { iterations } => (SOLVE_ACTIVE_SET, iterations as u32),
                    Solve::Fallback => (SOLVE_FALLBACK, 0),
                };
                Some(ControllerStats {
                    solved: s.clarabel,
                    fallbacks: s.fallbacks,
                    horizon: mpc.horizon() as u32,
                    max_iterations: s.max_iterations as u32,
                    seq: 0,
                    solve: outcome,
                    iterations,
                    active_set: s.active_set,
                })
            }
            _ => None,
        };
        (cmd, stats)
    }

    fn describe(&self, reference: &Trajectory) -> String {
        describe(self, reference)
    }

    /// The one-step law's gains are three numbers; the constrained law's QP is built from them (its
    /// prediction step δ and weight ρ), which would allocate, so it takes no gain changes.
    fn retunable(&self) -> bool {
        matches!(self, Law::OneStep(_))
    }

    fn retune(&mut self, gains: &Gains) {
        if let Law::OneStep(controller) = self {
            controller.gains = *gains;
        }
    }

    fn summary(&self) -> Option<String> {
        let Law::Constrained { mpc, .. } = self else {
            return None;
        };
        let s = mpc.stats;
        Some(format!(
            "constrained MPC (N = {}): {} ticks without active limits, {} solved by the warm-started active \
             set, {} by Clarabel (at most {} iterations), {} fallbacks to the clamped one-step law (budget {} µs)",
            mpc.horizon(),
            s.unconstrained,
            s.active_set,
            s.clarabel,
            s.max_iterations,
            s.fallbacks,
            mpc.budget().as_nanos() as f64 / 1e3
        ))
    }
}

/// One line for the report: which law, which gains, which nominal model, which reference.
fn describe(law: &Law, reference: &Trajectory) -> String {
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

/// Longest single wait: bounds how long a Stop or a signal can go unnoticed.
const WAIT_SLICE: Duration = Duration::from_millis(20);

/// Polls between checks of the stop flag and the control queue in spin mode.
const SPIN_CHECK_EVERY: u32 = 4096;

/// Every port the controller uses, opened before the handshake.
pub struct ControllerPorts<T: Transport> {
    pub state: T::In<StateSample>,
    pub torque: T::Out<TorqueSample>,
    pub control: T::In<ControlCommand>,
    pub hello: T::Out<Hello>,
    pub info: T::Out<PeerInfo>,
    pub stats: T::Out<ControllerStats>,
    /// Only with `--wait block`: a listener nobody waits on would make every state's notify a system call
    /// on the plant's tick that wakes nobody.
    pub state_ready: Option<T::Wait>,
    pub torque_ready: T::Ring,
}

impl<T: Transport> ControllerPorts<T> {
    pub fn open(transport: &T, wait: Wait) -> Result<Self, crate::protocol::Error> {
        Ok(Self {
            state: transport.subscriber(TOPIC_STATE, PEER_BUFFER)?,
            torque: transport.publisher(TOPIC_TORQUE)?,
            control: transport.subscriber(TOPIC_CONTROL, CONTROL_BUFFER)?,
            hello: transport.publisher(TOPIC_HELLO)?,
            info: transport.publisher(TOPIC_INFO)?,
            stats: transport.publisher(TOPIC_CONTROLLER_STATS)?,
            state_ready: if wait == Wait::Block {
                Some(transport.listener(EVENT_STATE)?)
            } else {
                None
            },
            torque_ready: transport.notifier(EVENT_TORQUE)?,
        })
    }

    pub fn connect_now(&self) -> Result<(), crate::protocol::Error> {
        self.state.connect_now()?;
        self.torque.connect_now()?;
        self.control.connect_now()?;
        self.stats.connect_now()?;
        self.torque_ready.connect_now()
    }
}

/// A controller step under the runtime's rules: the newest state, the reference and its changes.
pub struct Responder<S> {
    pub step: S,
    reference: Trajectory,
    /// Reference changes still to come, by the state seq they apply from (deterministic in lockstep).
    setpoints: Changes<Joint>,
    /// Gain changes still to come, the same way.
    gain_changes: Changes<Gains>,
    /// The supervisor's Stop, seen while taking commands before a state: the loop ends after this answer.
    stop_seen: bool,
    /// Fault injection: (state seq, extra delay ns) sorted by seq; the answer to that state is held back.
    delays: Vec<(u64, u64)>,
    /// Torques published (also each torque's `count`, so a gap is a lost sample).
    pub published: u64,
    pub stats_published: u64,
    pub states_skipped: u64,
    pub rejected_states: u64,
    pub refused_setpoints: u64,
    /// Gain changes refused: invalid, beyond the queue, or for a step that does not retune.
    pub refused_gains: u64,
    /// Changes that arrived after the state they were to apply from: applied from the next state instead.
    pub late_changes: u64,
}

impl<S: ControllerStep> Responder<S> {
    pub fn new(step: S, reference: Trajectory, mut delays: Vec<(u64, u64)>) -> Self {
        delays.sort_unstable();
        Self {
            step,
            reference,
            setpoints: Changes::new(),
            gain_changes: Changes::new(),
            stop_seen: false,
            delays,
            published: 0,
            stats_published: 0,
            states_skipped: 0,
            rejected_states: 0,
            refused_setpoints: 0,
            refused_gains: 0,
            late_changes: 0,
        }
    }

    /// Answers states until Stop or a signal, or fails if no state comes for `stale_after`.
    pub fn serve<T: Transport>(
        &mut self,
        ports: &ControllerPorts<T>,
        stop: &AtomicBool,
        wait: Wait,
        stale_after: Duration,
    ) -> Result<Ended, Failure> {
        let mut spins: u32 = 0;
        let stale_ns = stale_after.as_nanos() as u64;
        let mut last_state_ns = monotonic_ns();
        loop {
            if let Some(listener) = &ports.state_ready {
                listener
                    .wait(WAIT_SLICE)
                    .map_err(|e| Failure::transport(format!("waiting for state: {e}")))?;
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
            if self.stop_seen {
                return Ok(Ended::StopCommand);
            }
            if let Some(ended) = stop_requested(&ports.control, stop, |c| self.on_command(c)) {
                return Ok(ended);
            }
        }
    }

    /// Takes every queued state and answers the newest: an older one's deadline has passed already.
    /// In lockstep there is never more than one. True if a state was answered.
    pub fn answer_newest<T: Transport>(
        &mut self,
        ports: &ControllerPorts<T>,
    ) -> Result<bool, Failure> {
        let mut newest: Option<StateSample> = None;
        while let Some(state) = ports
            .state
            .receive()
            .map_err(|e| Failure::transport(format!("receiving state: {e}")))?
        {
            if newest.is_some() {
                self.states_skipped += 1;
            }
            newest = Some(state);
        }
        match newest {
            Some(state) => {
                self.answer(ports, &state)?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn answer<T: Transport>(
        &mut self,
        ports: &ControllerPorts<T>,
        state: &StateSample,
    ) -> Result<(), Failure> {
        let receive_ns = T::now_ns();
        let x = JointState::new(Joint::from(state.theta), Joint::from(state.omega));
        if !x.is_finite() || !state.sim_time.is_finite() {
            self.rejected_states += 1;
            return Ok(());
        }
        // Commands first: a change the supervisor sent before this state was published applies to it, so
        // a change lands on its stated tick in lockstep whatever the two processes' timing.
        while let Ok(Some(command)) = ports.control.receive() {
            if command.command_kind() == Some(ControlKind::Stop) {
                self.stop_seen = true;
            } else {
                self.on_command(&command);
            }
        }
        let late = |from_seq: u64| u64::from(state.seq > from_seq && self.published > 0);
        while let Some((from_seq, theta_d)) = self.setpoints.due(state.seq) {
            // A setpoint change is a step to the new reference, whatever the trajectory was.
            self.reference = Trajectory::Step { theta_d };
            self.late_changes += late(from_seq);
        }
        while let Some((from_seq, gains)) = self.gain_changes.due(state.seq) {
            self.step.retune(&gains);
            self.late_changes += late(from_seq);
        }
        let (cmd, stats) = self.step.command(&x, &self.reference, state.sim_time);
        self.injected_delay(state.seq);
        let torque = TorqueSample {
            seq: state.seq,
            state_stamp_ns: state.stamp_ns,
            receive_ns,
            stamp_ns: T::now_ns(),
            tau: cmd.tau.into(),
            v: cmd.v.into(),
            theta_d: self.reference.at(state.sim_time).theta.into(),
            count: self.published,
            states_skipped: self.states_skipped,
        };
        ports
            .torque
            .send(torque)
            .map_err(|e| Failure::transport(format!("publishing torque {}: {e}", state.seq)))?;
        self.published += 1;
        ports
            .torque_ready
            .ring()
            .map_err(|e| Failure::transport(format!("notifying torque {}: {e}", state.seq)))?;
        if let Some(mut stats) = stats {
            // Nothing new to say on a tick without active limits (the report derives those), except on the
            // first and the last: the supervisor waits for the last one before it closes the log.
            let last = state.flags & FLAG_LAST != 0;
            if stats.solve == SOLVE_UNCONSTRAINED && self.published > 1 && !last {
                return Ok(());
            }
            stats.seq = state.seq;
            ports.stats.send(stats).map_err(|e| {
                Failure::transport(format!("publishing controller stats {}: {e}", state.seq))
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

    /// Queues a setpoint or gain change in seq order (no allocation: the capacity is reserved up front).
    pub fn on_command(&mut self, cmd: &ControlCommand) {
        match cmd.command_kind() {
            Some(ControlKind::Setpoint) => {
                let queued = cmd.theta_d.iter().all(|t| t.is_finite())
                    && self
                        .setpoints
                        .push(cmd.apply_at_seq, Joint::from(cmd.theta_d));
                self.refused_setpoints += u64::from(!queued);
            }
            Some(ControlKind::Gains) => {
                let [k1, k2, k3] = cmd.gains;
                let queued = match Gains::direct(k1, k2, k3) {
                    Ok(gains) if self.step.retunable() => {
                        self.gain_changes.push(cmd.apply_at_seq, gains)
                    }
                    _ => false,
                };
                self.refused_gains += u64::from(!queued);
            }
            _ => {}
        }
    }
}

/// Changes still to come, in the order of the state seq they apply from. The capacity is fixed before
/// the loop: a change beyond it is refused (and counted by the caller), never allocated.
struct Changes<T> {
    queue: Vec<(u64, T)>,
}

impl<T: Copy> Changes<T> {
    fn new() -> Self {
        Self {
            queue: Vec::with_capacity(MAX_SETPOINTS),
        }
    }

    /// Queues `change` from state `at` on (after any change queued for the same state); false if full.
    fn push(&mut self, at: u64, change: T) -> bool {
        if self.queue.len() == self.queue.capacity() {
            return false;
        }
        let place = self.queue.partition_point(|&(seq, _)| seq <= at);
        self.queue.insert(place, (at, change));
        true
    }

    /// The next change due at state `seq` (its own seq and the change), taken off the queue.
    fn due(&mut self, seq: u64) -> Option<(u64, T)> {
        let &(from_seq, _) = self.queue.first()?;
        (from_seq <= seq).then(|| self.queue.remove(0))
    }
}

impl<S: ControllerStep> Responder<S> {
    /// After the loop, on stderr: the law's summary and every input it refused or applied late.
    fn say_what_it_refused(&self, process: &str) {
        if let Some(summary) = self.step.summary() {
            eprintln!("{process}: {summary}");
        }
        if self.rejected_states > 0 {
            eprintln!(
                "{process}: refused {} non-finite states (no torque was computed from them)",
                self.rejected_states
            );
        }
        if self.refused_gains > 0 {
            eprintln!(
                "{process}: refused {} gain changes (not finite and positive, beyond the {MAX_SETPOINTS} that can \
                 be queued, or for a law that takes none)",
                self.refused_gains
            );
        }
        if self.late_changes > 0 {
            eprintln!(
                "{process}: {} setpoint or gain changes arrived after the state they were for and applied from \
                 the next one",
                self.late_changes
            );
        }
        if self.refused_setpoints > 0 {
            eprintln!(
                "{process}: refused {} setpoint changes (not finite, or beyond the {MAX_SETPOINTS} that can be queued)",
                self.refused_setpoints
            );
        }
    }
}

/// Runs a controller process: real-time set-up, the handshake, the answer loop, linger. `process`
/// names it in messages ("armrt-controller").
pub fn run<S: ControllerStep>(
    process: &str,
    options: &ControllerOptions,
    step: S,
    reference: Trajectory,
) -> Result<(), Failure> {
    // Idempotent: armrt's mains have done it already in config::main; a kit user's main may not have.
    super::rt::one_malloc_arena();
    let peer_timeout = cli::timeout("--peer-timeout", options.peer_timeout)?;
    if options.run.check {
        return Ok(());
    }
    let stop = handshake::install_stop_flag()?;
    // Real-time set-up first: a refused request stops the process before it touches shared memory.
    let _rt = options.rt.apply()?;

    let transport = super::transport::Iceoryx2::open("controller", &options.run.run)
        .map_err(Failure::open_ports)?;
    let ports = ControllerPorts::open(&transport, options.wait).map_err(Failure::open_ports)?;
    let greeting = handshake::Greeting {
        info_pub: &ports.info,
        info: PeerInfo::new(ROLE_CONTROLLER, &step.describe(&reference))
            .with_capabilities(if step.retunable() { CAN_RETUNE } else { 0 }),
        hello_pub: &ports.hello,
        hello: Hello {
            role: ROLE_CONTROLLER,
            protocol_version: PROTOCOL_VERSION,
            pid: std::process::id(),
            mode: 0,
            period_ns: 0,
            deadline_ns: 0,
        },
    };
    let mut responder = Responder::new(step, reference, options.inject_delays.clone());
    let started = handshake::await_start(&greeting, &ports.control, &stop, peer_timeout, |c| {
        responder.on_command(c);
    })?;
    if let handshake::StartOutcome::Stopped = started {
        return Ok(());
    }

    ports.connect_now().map_err(Failure::transport)?;
    let window = alloc_count::open_realtime_window();
    let served = responder.serve(&ports, &stop, options.wait, peer_timeout);
    let allocations = window.close();
    if served? != Ended::StopCommand {
        handshake::await_stop(&ports.control, handshake::linger(&stop));
    }
    if options.report_allocations {
        let sent = responder.published + responder.stats_published;
        super::report_allocations(process, "answer loop", allocations, sent);
    }
    responder.say_what_it_refused(process);
    Ok(())
}
