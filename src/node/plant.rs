//! The plant's runtime, the pipeline's clock master. Each tick k it integrates x_k from x_{k−1} with the
//! torque that answered state k−1 (or the fallback if that torque missed its deadline), publishes x_k and
//! reports the tick's timing. Everything inside a tick is allocation-free: copies of fixed-size samples,
//! the plant's step, non-blocking receives and one absolute sleep.

pub use super::kinds::{Clock, Fallback, MissKind, Mode, TorqueClock};
use super::misses::MissSchedule;
use super::transport::{Bell, Connect, Doorbell, Inbox, Outbox, Transport};
use super::{alloc_count, handshake, stop_requested, Ended, Wait};
pub use crate::cli::node_args::{MissArgs, PlantOptions};
use crate::cli::{self, Failure};
use crate::model::{Joint, JointState};
use crate::node::clock::{monotonic_ns, period_s, sleep_until_ns, tick_time};
use crate::protocol::ControlKind;
use crate::protocol::{
    ControlCommand, Hello, LoggerProgress, PeerInfo, StateSample, TickReport, TorqueOutcome,
    TorqueSample, CONTROL_BUFFER, EVENT_STATE, EVENT_TORQUE, FLAG_LAST, FLAG_SAFE_MODE,
    FLAG_TORQUE_ARRIVAL, LOCKSTEP_LOGGER_LEAD, MODE_LOCKSTEP, MODE_REALTIME, PEER_BUFFER,
    PROTOCOL_VERSION, ROLE_PLANT, TOPIC_CONTROL, TOPIC_HELLO, TOPIC_INFO, TOPIC_LOGGED,
    TOPIC_STATE, TOPIC_TICK, TOPIC_TORQUE,
};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// A plant: the physics between two ticks. The runtime does the rest (clock, deadlines, fallback,
/// safe mode, publishing, the handshake).
pub trait PlantStep {
    /// x_k from x_{k−1} with `tau` (already saturated) held over `dt` seconds.
    fn step(&mut self, state: &JointState, tau: &Joint, dt: f64) -> JointState;
    /// Gravity torque G(θ): safe mode brakes with τ = G(θ) − Kd θ̇ (M θ̈ + C = −Kd θ̇).
    fn gravity(&self, theta: &Joint) -> Joint;
    /// One line for the report: which plant ran, with which physics.
    fn describe(&self) -> String;
    /// The state at tick 0 from the run's initial conditions (default: exactly those).
    fn start(&mut self, initial: JointState) -> JointState {
        initial
    }
    /// The torque the actuators deliver for a commanded one (default: all of it).
    fn saturate(&self, tau: &Joint) -> Joint {
        *tau
    }
    /// The state as the sensors report it (default: exact).
    fn measure(&mut self, state: &JointState) -> JointState {
        *state
    }
    /// The arm's geometry and masses, for the supervisor's 3D view (default: not said, no arm is drawn).
    fn arm(&self) -> Option<crate::model::ArmParams> {
        None
    }
}

/// (l1, l2, m1, m2) as [`PeerInfo::arm`] carries them.
fn arm_of(arm: Option<crate::model::ArmParams>) -> [f64; 4] {
    arm.map_or([0.0; 4], |a| [a.l1(), a.l2(), a.m1(), a.m2()])
}

/// The built-in physics: the arm's RK4 step with friction and actuator limits, sensors exact.
impl PlantStep for crate::plant_model::PlantModel {
    fn step(&mut self, state: &JointState, tau: &Joint, dt: f64) -> JointState {
        crate::plant_model::PlantModel::step(self, state, tau, dt)
    }
    fn gravity(&self, theta: &Joint) -> Joint {
        self.arm.gravity(theta)
    }
    fn describe(&self) -> String {
        format!("the arm's RK4 step ({:?})", self.arm)
    }
    fn arm(&self) -> Option<crate::model::ArmParams> {
        Some(self.arm)
    }
    fn saturate(&self, tau: &Joint) -> Joint {
        crate::plant_model::PlantModel::saturate(self, tau)
    }
}

/// The plant's watchdog over the controller: after `safe_after` consecutive controller misses (late or
/// missing torques while the plant itself was on time) it brakes the arm to rest; after `recover_after`
/// consecutive on-time answers in safe mode it hands the arm back to the controller. A miss of the
/// plant's own making (`PlantLate`) neither counts nor resets: it says nothing about the controller.
/// That blame rule alone would never catch a dead controller behind a plant that is late on most ticks,
/// so in realtime a second rule does not look at the labels: no answer taken for `torque_timeout_ns` of
/// the plant's clock is safe mode too.
#[derive(Debug, Clone, Copy)]
pub struct Watchdog {
    /// Consecutive controller misses that trigger safe mode; None: never.
    pub safe_after: Option<u32>,
    /// Realtime: wake of tick k − wake of the last tick that took an answer, beyond which tick k enters
    /// safe mode whatever its outcome; None: no such rule.
    pub torque_timeout_ns: Option<u64>,
    /// Consecutive on-time answers that end safe mode; None: safe mode lasts until the end of the run.
    pub recover_after: Option<u32>,
    /// Braking gain Kd of the safe-mode torque τ = G(θ) − Kd θ̇, N·m·s/rad.
    pub damping: f64,
}

/// The clock master's timing: period, deadline, what to do about a miss, how to wait.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    pub mode: Mode,
    pub period_ns: u64,
    pub deadline_ns: u64,
    pub fallback: Fallback,
    pub clock: Clock,
    pub spin_margin_ns: u64,
    pub wait: Wait,
    pub watchdog: Watchdog,
    pub torque_clock: TorqueClock,
    /// Test fault: each realtime state is published this long after the plant woke (0: none).
    pub late_by_ns: u64,
}

impl Timing {
    /// Lockstep at `period_ns` with the defaults of armrt-plant (for in-process runs).
    pub fn lockstep(period_ns: u64) -> Self {
        Self {
            mode: Mode::Lockstep,
            period_ns,
            deadline_ns: period_ns,
            fallback: Fallback::Hold,
            clock: Clock::Sleep,
            spin_margin_ns: 0,
            wait: Wait::Block,
            watchdog: Watchdog {
                safe_after: Some(20),
                torque_timeout_ns: Some(20 * period_ns),
                recover_after: Some(100),
                damping: 5.0,
            },
            torque_clock: TorqueClock::Controller,
            late_by_ns: 0,
        }
    }
}

/// Every port the plant uses, opened before the handshake.
pub struct PlantPorts<T: Transport> {
    pub state: T::Out<StateSample>,
    pub tick: T::Out<TickReport>,
    pub torque: T::In<TorqueSample>,
    pub control: T::In<ControlCommand>,
    /// Lockstep flow control: the supervisor's progress.
    pub logged: T::In<LoggerProgress>,
    pub hello: T::Out<Hello>,
    pub info: T::Out<PeerInfo>,
    pub state_ready: T::Ring,
    /// Only in the loops that sleep on it (lockstep, or realtime judged on arrival, with `--wait block`):
    /// a listener nobody waits on would make every controller's notify a system call that wakes nobody.
    pub torque_ready: Option<T::Wait>,
}

impl<T: Transport> PlantPorts<T> {
    pub fn open(transport: &T, timing: &Timing) -> Result<Self, crate::protocol::Error> {
        let sleeps_on_torque = timing.wait == Wait::Block
            && (timing.mode == Mode::Lockstep || timing.torque_clock == TorqueClock::Arrival);
        Ok(Self {
            state: transport.publisher(TOPIC_STATE)?,
            tick: transport.publisher(TOPIC_TICK)?,
            torque: transport.subscriber(TOPIC_TORQUE, PEER_BUFFER)?,
            control: transport.subscriber(TOPIC_CONTROL, CONTROL_BUFFER)?,
            logged: transport.subscriber(TOPIC_LOGGED, 1)?,
            hello: transport.publisher(TOPIC_HELLO)?,
            info: transport.publisher(TOPIC_INFO)?,
            state_ready: transport.notifier(EVENT_STATE)?,
            torque_ready: if sleeps_on_torque {
                Some(transport.listener(EVENT_TORQUE)?)
            } else {
                None
            },
        })
    }

    pub fn connect_now(&self) -> Result<(), crate::protocol::Error> {
        self.state.connect_now()?;
        self.tick.connect_now()?;
        self.torque.connect_now()?;
        self.control.connect_now()?;
        self.logged.connect_now()?;
        self.state_ready.connect_now()
    }
}

/// The torque found for one state, or why there was none.
#[derive(Debug, Clone, Copy)]
pub struct Answer {
    pub outcome: TorqueOutcome,
    pub sample: Option<TorqueSample>,
    /// The plant's clock when it took the sample from its queue (0 without one).
    pub receive_ns: u64,
}

impl Answer {
    /// Tick 0 answers nothing.
    pub const INITIAL: Self = Self {
        outcome: TorqueOutcome::Initial,
        sample: None,
        receive_ns: 0,
    };
}

/// A plant step under the clock master's rules.
pub struct ClockMaster<S> {
    pub step: S,
    state: JointState,
    tau_applied: Joint,
    timing: Timing,
    period_s: f64,
    /// The controller's consecutive misses (outside safe mode) or on-time answers (in safe mode).
    consecutive_misses: u32,
    consecutive_on_time: u32,
    /// Safe mode: entered after too many consecutive controller misses.
    safe: bool,
    /// Stamp of the last published state (for the round-trip figure of the next tick).
    last_state_stamp_ns: u64,
    last_nominal_ns: u64,
    /// Judged on arrival: the torque that answered the last state by its deadline, and when it came.
    arrived: Option<(TorqueSample, u64)>,
    /// Wake time of the last tick that took an answer (or of tick 0): the torque timeout's origin.
    last_answer_wake_ns: u64,
    /// Samples published by the tick loop (for the allocation report: iceoryx2 0.10 allocates per loan).
    pub published: u64,
    /// The newest state as published, for [`CONTROL_RESUME`].
    last_state: StateSample,
    /// Lockstep: the ticks whose torque counts as missed (none by default).
    misses: MissSchedule,
}

impl<S: PlantStep> ClockMaster<S> {
    pub fn new(mut step: S, initial: JointState, timing: Timing) -> Self {
        let state = step.start(initial);
        Self {
            step,
            state,
            tau_applied: Joint::zeros(),
            timing,
            period_s: period_s(timing.period_ns),
            consecutive_misses: 0,
            consecutive_on_time: 0,
            safe: false,
            last_state_stamp_ns: 0,
            last_nominal_ns: 0,
            arrived: None,
            last_answer_wake_ns: 0,
            published: 0,
            last_state: StateSample::default(),
            misses: MissSchedule::None,
        }
    }

    /// Lockstep with forced misses: each scheduled tick applies the fallback as if its torque had missed.
    pub fn with_misses(mut self, misses: MissSchedule) -> Self {
        self.misses = misses;
        self
    }

    /// Realtime: tick k wakes at t_k = t_0 + k·T; the torque for state k−1 counts if it was published by
    /// t_{k−1} + D (on the controller's stamp), or arrived by then (on arrival: the plant waits for it).
    pub fn run_realtime<T: Transport>(
        &mut self,
        ports: &PlantPorts<T>,
        ticks: u64,
        start_at_ns: u64,
        stop: &AtomicBool,
    ) -> Result<Ended, Failure> {
        // Tick 0 at the supervisor's start time, so the controller is already waiting; never in the past.
        let t0 = start_at_ns.max(monotonic_ns() + self.timing.period_ns);
        for k in 0..ticks {
            let nominal = t0 + k * self.timing.period_ns;
            let wake = self.wait_until(nominal);
            if self.timing.late_by_ns > 0 {
                sleep_until_ns(wake + self.timing.late_by_ns);
            }
            if k == 0 {
                self.last_answer_wake_ns = wake;
            }
            let answer = if k == 0 {
                Answer::INITIAL
            } else {
                let deadline = self.last_nominal_ns + self.timing.deadline_ns;
                self.collect_answer(ports, k - 1, Some(deadline), wake.saturating_sub(nominal))?
            };
            self.tick(ports, k, nominal, wake, &answer, k + 1 == ticks)?;
            if let Some(ended) = stop_requested(&ports.control, stop, |_| {}) {
                return Ok(ended);
            }
            if self.timing.torque_clock == TorqueClock::Arrival && k + 1 < ticks {
                let deadline = nominal + self.timing.deadline_ns;
                self.arrived = self.await_torque(ports, k, deadline)?;
            }
        }
        Ok(Ended::Completed)
    }

    /// Judged on arrival: waits (bounded by `deadline_ns`) for the torque that answers state `want`.
    fn await_torque<T: Transport>(
        &self,
        ports: &PlantPorts<T>,
        want: u64,
        deadline_ns: u64,
    ) -> Result<Option<(TorqueSample, u64)>, Failure> {
        loop {
            while let Some(torque) = ports
                .torque
                .receive()
                .map_err(|e| Failure::transport(format!("receiving torque: {e}")))?
            {
                if torque.seq == want && torque.tau.iter().all(|t| t.is_finite()) {
                    return Ok(Some((torque, monotonic_ns())));
                }
            }
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            match &ports.torque_ready {
                Some(listener) => listener
                    .wait_precisely(Duration::from_nanos(deadline_ns - now))
                    .map_err(|e| Failure::transport(format!("waiting for torque: {e}")))?,
                None => core::hint::spin_loop(),
            }
        }
    }

    /// Lockstep: publish state k, then wait for its torque. No clock, no misses, bit-exact.
    pub fn run_lockstep<T: Transport>(
        &mut self,
        ports: &PlantPorts<T>,
        ticks: u64,
        stop: &AtomicBool,
        peer_timeout: Duration,
    ) -> Result<Ended, Failure> {
        let mut answer = Answer::INITIAL;
        let mut ticks_logged: u64 = 0;
        for k in 0..ticks {
            if k >= ticks_logged.saturating_add(LOCKSTEP_LOGGER_LEAD) {
                match self.await_logger(ports, k, ticks_logged, stop, peer_timeout)? {
                    Ok(logged) => ticks_logged = logged,
                    Err(ended) => return Ok(ended),
                }
            }
            self.tick(ports, k, 0, monotonic_ns(), &answer, k + 1 == ticks)?;
            if k + 1 == ticks {
                break;
            }
            let mut waited = Instant::now();
            loop {
                answer = self.collect_answer(ports, k, None, 0)?;
                if answer.sample.is_some() {
                    self.force_miss(k, &mut answer);
                    break;
                }
                let mut resume = false;
                if let Some(ended) = stop_requested(&ports.control, stop, |c| {
                    resume |= c.command_kind() == Some(ControlKind::Resume);
                }) {
                    return Ok(ended);
                }
                if resume {
                    // A new controller took the place of one that left: state k again, for it, and a
                    // whole --peer-timeout for its answer.
                    self.republish(ports, k)?;
                    waited = Instant::now();
                }
                if self.timing.wait == Wait::Spin {
                    core::hint::spin_loop();
                    if waited.elapsed() <= peer_timeout {
                        continue;
                    }
                }
                if waited.elapsed() > peer_timeout {
                    return Err(Failure::peer(format!(
                        "the controller did not answer state {k} within {:.1} s",
                        peer_timeout.as_secs_f64()
                    )));
                }
                // In spin mode (no listener) the loop only gets here past its timeout, and ends above.
                if let Some(listener) = &ports.torque_ready {
                    listener
                        .wait(Duration::from_millis(50))
                        .map_err(|e| Failure::transport(format!("waiting for torque: {e}")))?;
                }
            }
        }
        Ok(Ended::Completed)
    }

    /// A scheduled miss turns the answer to state `k` (applied at tick k + 1) into that outcome: a missing torque is
    /// dropped (the watchdog's torque timeout sees silence), a late one kept, as a real miss would be. Called
    /// once per answered state, in order (the seeded schedules draw once per call).
    #[inline]
    pub fn force_miss(&mut self, k: u64, answer: &mut Answer) {
        if let Some(outcome) = self.misses.forced(k) {
            answer.outcome = outcome;
            if outcome == TorqueOutcome::Missing {
                answer.sample = None;
                answer.receive_ns = 0;
            }
        }
    }

    /// Lockstep flow control: waits until the supervisor has logged enough ticks that state `k` fits in its
    /// queues, so a logger that stalls (a full disk, SIGSTOP) slows the run down instead of losing samples.
    fn await_logger<T: Transport>(
        &self,
        ports: &PlantPorts<T>,
        k: u64,
        mut logged: u64,
        stop: &AtomicBool,
        peer_timeout: Duration,
    ) -> Result<Result<u64, Ended>, Failure> {
        let waited = Instant::now();
        loop {
            while let Some(progress) = ports
                .logged
                .receive()
                .map_err(|e| Failure::transport(format!("receiving the logger's progress: {e}")))?
            {
                // States 0..k−1 are all there is to log: a larger count is no progress to trust.
                logged = logged.max(progress.ticks_logged.min(k));
            }
            if k < logged.saturating_add(LOCKSTEP_LOGGER_LEAD) {
                return Ok(Ok(logged));
            }
            if let Some(ended) = stop_requested(&ports.control, stop, |_| {}) {
                return Ok(Err(ended));
            }
            if waited.elapsed() > peer_timeout {
                return Err(Failure::peer(format!(
                    "the supervisor logged no tick past {logged} within {:.1} s (state {k} waits for it)",
                    peer_timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Waits for the absolute time `nominal` with the configured clock strategy; returns the wake time.
    #[inline]
    fn wait_until(&self, nominal: u64) -> u64 {
        match self.timing.clock {
            Clock::Sleep => sleep_until_ns(nominal),
            Clock::Hybrid => {
                sleep_until_ns(nominal.saturating_sub(self.timing.spin_margin_ns));
                while monotonic_ns() < nominal {
                    core::hint::spin_loop();
                }
            }
        }
        monotonic_ns()
    }

    /// Drains the torque queue and keeps the answer to state `want`; older or newer answers are dropped.
    pub fn collect_answer<T: Transport>(
        &mut self,
        ports: &PlantPorts<T>,
        want: u64,
        deadline_ns: Option<u64>,
        wake_lateness_ns: u64,
    ) -> Result<Answer, Failure> {
        let mut found: Option<TorqueSample> = None;
        while let Some(torque) = ports
            .torque
            .receive()
            .map_err(|e| Failure::transport(format!("receiving torque: {e}")))?
        {
            if torque.seq == want && torque.tau.iter().all(|t| t.is_finite()) {
                found = Some(torque);
            }
        }
        let mut receive_ns = if found.is_some() { T::now_ns() } else { 0 };
        let arrived = self.arrived.take().filter(|(t, _)| t.seq == want);
        let mut outcome = match (self.timing.torque_clock, deadline_ns) {
            // Realtime on arrival: on time if it came while the plant waited for it, late if only now.
            (TorqueClock::Arrival, Some(deadline)) => match (arrived, found) {
                (Some((t, at)), _) => {
                    (found, receive_ns) = (Some(t), at);
                    if at > deadline {
                        TorqueOutcome::Late
                    } else {
                        TorqueOutcome::OnTime
                    }
                }
                (None, Some(_)) => TorqueOutcome::Late,
                (None, None) => TorqueOutcome::Missing,
            },
            _ => match (found, deadline_ns) {
                (None, _) => TorqueOutcome::Missing,
                (Some(t), Some(deadline)) if t.stamp_ns > deadline => TorqueOutcome::Late,
                (Some(_), _) => TorqueOutcome::OnTime,
            },
        };
        // Blame the OS, not the pipeline, when the plant itself was late by more than half the budget:
        // it published state k−1 that late (the controller had less than half its budget), or it woke
        // for tick k that late (the CPU was not running it; in the recommended placement the controller
        // shares that CPU below the plant's priority, so a busy controller cannot be the reason). A torque
        // whose own computation (its receive → publish stamps, on the controller's clock) took more than
        // half the budget stays the controller's miss whatever the plant's lateness.
        if outcome.is_miss() && deadline_ns.is_some() {
            let budget = self.timing.deadline_ns / 2;
            let state_lateness = self
                .last_state_stamp_ns
                .saturating_sub(self.last_nominal_ns);
            let controller_overran =
                found.is_some_and(|t| t.stamp_ns.saturating_sub(t.receive_ns) > budget);
            if !controller_overran && (state_lateness > budget || wake_lateness_ns > budget) {
                outcome = TorqueOutcome::PlantLate;
            }
        }
        Ok(Answer {
            outcome,
            sample: found,
            receive_ns,
        })
    }

    fn advance(&mut self, k: u64, wake: u64, answer: &Answer) {
        if k == 0 {
            return;
        }
        // Lockstep has no clock: its watchdog's torque timeout counts ticks (k·T), so forced misses trip
        // it as they would in realtime, and the same misses give the same safe mode.
        let watch_clock = match self.timing.mode {
            Mode::Realtime => wake,
            Mode::Lockstep => k.saturating_mul(self.timing.period_ns),
        };
        self.watch(answer, watch_clock);
        let commanded = if self.safe {
            self.step.gravity(&self.state.theta) - self.state.omega * self.timing.watchdog.damping
        } else {
            match (answer.outcome, answer.sample) {
                (TorqueOutcome::OnTime, Some(t)) => Joint::from(t.tau),
                _ => match self.timing.fallback {
                    Fallback::Hold => self.tau_applied,
                    Fallback::Zero => Joint::zeros(),
                },
            }
        };
        // The actuators deliver at most their limits, whoever commanded the torque.
        self.tau_applied = self.step.saturate(&commanded);
        self.state = self
            .step
            .step(&self.state, &self.tau_applied, self.period_s);
    }

    /// Counts the controller's answer to the last state and enters or leaves safe mode.
    fn watch(&mut self, answer: &Answer, wake: u64) {
        match answer.outcome {
            TorqueOutcome::Late | TorqueOutcome::Missing => {
                self.consecutive_misses = self.consecutive_misses.saturating_add(1);
                self.consecutive_on_time = 0;
            }
            TorqueOutcome::OnTime => {
                self.consecutive_misses = 0;
                self.consecutive_on_time = self.consecutive_on_time.saturating_add(1);
            }
            TorqueOutcome::PlantLate | TorqueOutcome::Initial => {}
        }
        let watchdog = self.timing.watchdog;
        if answer.sample.is_some() {
            self.last_answer_wake_ns = wake;
        }
        let silent = watchdog
            .torque_timeout_ns
            .is_some_and(|timeout| wake.saturating_sub(self.last_answer_wake_ns) > timeout);
        if self.safe {
            if watchdog
                .recover_after
                .is_some_and(|n| self.consecutive_on_time >= n)
            {
                // Bumpless: this tick already applies the controller's torque, computed from the current state.
                self.safe = false;
                self.consecutive_misses = 0;
            }
        } else if silent
            || watchdog
                .safe_after
                .is_some_and(|n| self.consecutive_misses >= n)
        {
            self.safe = true;
            self.consecutive_on_time = 0;
        }
    }

    /// Tick k: integrate x_{k−1} → x_k with the answer (or the fallback), publish x_k and the tick report.
    pub fn tick<T: Transport>(
        &mut self,
        ports: &PlantPorts<T>,
        k: u64,
        nominal: u64,
        wake: u64,
        answer: &Answer,
        last: bool,
    ) -> Result<(), Failure> {
        self.advance(k, wake, answer);
        let flags = if last { FLAG_LAST } else { 0 } | if self.safe { FLAG_SAFE_MODE } else { 0 };
        let on_arrival = self.timing.torque_clock == TorqueClock::Arrival;
        let measured = self.step.measure(&self.state);
        let stamp = T::now_ns();
        let state = StateSample {
            seq: k,
            stamp_ns: stamp,
            nominal_ns: nominal,
            sim_time: tick_time(k, self.period_s),
            theta: measured.theta.into(),
            omega: measured.omega.into(),
            tau_applied: self.tau_applied.into(),
            flags,
            reserved: 0,
        };
        ports
            .state
            .send(state)
            .map_err(|e| Failure::transport(format!("publishing state {k}: {e}")))?;
        ports
            .state_ready
            .ring()
            .map_err(|e| Failure::transport(format!("notifying state {k}: {e}")))?;
        let report = TickReport {
            seq: k,
            nominal_ns: nominal,
            wake_ns: wake,
            publish_ns: stamp,
            torque_stamp_ns: answer.sample.map_or(0, |t| t.stamp_ns),
            prev_state_stamp_ns: if k == 0 { 0 } else { self.last_state_stamp_ns },
            tau_applied: self.tau_applied.into(),
            outcome: answer.outcome as u32,
            flags: flags | if on_arrival { FLAG_TORQUE_ARRIVAL } else { 0 },
            torque_receive_ns: answer.receive_ns,
        };
        ports
            .tick
            .send(report)
            .map_err(|e| Failure::transport(format!("publishing tick report {k}: {e}")))?;
        self.published += 2;
        self.last_state = state;
        self.last_state_stamp_ns = stamp;
        self.last_nominal_ns = nominal;
        Ok(())
    }
}

impl<S> ClockMaster<S> {
    /// Lockstep: state `k` once more, bit for bit and with its first stamp (the logger, which has it,
    /// drops the repeat; a controller that joined after it went out answers it).
    fn republish<T: Transport>(&mut self, ports: &PlantPorts<T>, k: u64) -> Result<(), Failure> {
        ports
            .state
            .send(self.last_state)
            .map_err(|e| Failure::transport(format!("publishing state {k} again: {e}")))?;
        ports
            .state_ready
            .ring()
            .map_err(|e| Failure::transport(format!("notifying state {k}: {e}")))?;
        self.published += 1;
        Ok(())
    }
}

impl MissArgs {
    /// The schedule these options ask for; refused outside lockstep, where misses are the machine's.
    pub fn schedule(&self, mode: Mode) -> Result<MissSchedule, Failure> {
        let given = [
            self.miss_ticks.is_some(),
            self.miss_rate.is_some(),
            self.misses_from.is_some(),
            self.misses_like.is_some(),
        ];
        if given.iter().filter(|&&g| g).count() > 1 {
            return Err(Failure::bad_input(
                "give only one of --miss-ticks, --miss-rate, --misses-from and --misses-like",
            ));
        }
        // Before any log is read: in realtime the mode is what is wrong, not the file.
        if mode == Mode::Realtime && given.contains(&true) {
            return Err(Failure::bad_input(
                "--miss-ticks, --miss-rate, --misses-from and --misses-like are for --mode lockstep: \
                 a realtime run's misses are the machine's",
            ));
        }
        let kind = match self.miss_kind {
            MissKind::Missing => TorqueOutcome::Missing,
            MissKind::Late => TorqueOutcome::Late,
        };
        if let Some(list) = &self.miss_ticks {
            MissSchedule::ticks(list, kind)
        } else if let Some(rate) = self.miss_rate {
            MissSchedule::bernoulli(rate, kind, self.miss_seed)
        } else if let Some(log) = &self.misses_from {
            MissSchedule::recorded(log)
        } else if let Some(log) = &self.misses_like {
            MissSchedule::like(log, self.miss_seed)
        } else {
            Ok(MissSchedule::None)
        }
    }
}

impl PlantOptions {
    /// The options checked and in the runtime's units.
    pub fn timing(&self) -> Result<Timing, Failure> {
        let period_ns = cli::period_ns_from_rate(self.rate)?;
        if !self.safe_damping.is_finite() || self.safe_damping <= 0.0 {
            return Err(Failure::bad_input(format!(
                "--safe-damping {} must be a positive number of N·m·s/rad",
                self.safe_damping
            )));
        }
        Ok(Timing {
            mode: self.mode,
            period_ns,
            deadline_ns: deadline_ns(self.deadline_us, period_ns)?,
            fallback: self.fallback,
            clock: self.clock,
            spin_margin_ns: match self.clock {
                Clock::Hybrid => {
                    within_period_ns("--spin-margin-us", self.spin_margin_us, period_ns)?
                }
                Clock::Sleep => 0,
            },
            wait: self.wait,
            watchdog: Watchdog {
                safe_after: (self.safe_after > 0).then_some(self.safe_after),
                torque_timeout_ns: torque_timeout_ns(
                    self.torque_timeout,
                    self.safe_after,
                    period_ns,
                )?,
                recover_after: (self.recover_after > 0).then_some(self.recover_after),
                damping: self.safe_damping,
            },
            torque_clock: self.torque_clock,
            late_by_ns: within_period_ns("--late-by-us", self.late_by_us, period_ns)?,
        })
    }
}

/// Runs a plant process: real-time set-up, the handshake, the tick loop, linger. `process` names it in
/// messages ("armrt-plant").
pub fn run<S: PlantStep>(
    process: &str,
    options: &PlantOptions,
    step: S,
    initial: JointState,
) -> Result<(), Failure> {
    // Idempotent: armrt's mains have done it already in config::main; a kit user's main may not have.
    super::rt::one_malloc_arena();
    let timing = options.timing()?;
    let misses = options.misses.schedule(timing.mode)?;
    let peer_timeout = cli::timeout("--peer-timeout", options.peer_timeout)?;
    if options.run.check {
        return Ok(());
    }
    let stop = handshake::install_stop_flag()?;
    // Real-time set-up first: a refused request stops the process before it touches shared memory.
    let _rt = options.rt.apply()?;

    let transport =
        super::transport::Iceoryx2::open("plant", &options.run.run).map_err(Failure::open_ports)?;
    let ports = PlantPorts::open(&transport, &timing).map_err(Failure::open_ports)?;
    let greeting = handshake::Greeting {
        info_pub: &ports.info,
        info: PeerInfo::new(ROLE_PLANT, &describe(&step, &misses)).with_arm(arm_of(step.arm())),
        hello_pub: &ports.hello,
        hello: Hello {
            role: ROLE_PLANT,
            protocol_version: PROTOCOL_VERSION,
            pid: std::process::id(),
            mode: match timing.mode {
                Mode::Realtime => MODE_REALTIME,
                Mode::Lockstep => MODE_LOCKSTEP,
            },
            period_ns: timing.period_ns,
            deadline_ns: timing.deadline_ns,
        },
    };
    let (ticks, start_at_ns) =
        match handshake::await_start(&greeting, &ports.control, &stop, peer_timeout, |_| {})? {
            handshake::StartOutcome::Start { ticks, start_at_ns } => (ticks, start_at_ns),
            handshake::StartOutcome::Stopped => return Ok(()),
        };
    // Every tick's nominal time t_0 + k·T (t_0 a period from now at the latest) must fit in a u64.
    let horizon = ticks
        .checked_add(1)
        .and_then(|n| n.checked_mul(timing.period_ns))
        .and_then(|span| span.checked_add(start_at_ns.max(monotonic_ns())));
    if horizon.is_none() {
        return Err(Failure::peer(format!(
            "the supervisor's Start asks for {ticks} ticks: their times overflow the clock"
        )));
    }

    let mut plant = ClockMaster::new(step, initial, timing).with_misses(misses);
    ports.connect_now().map_err(Failure::transport)?;
    let window = alloc_count::open_realtime_window();
    let ended = match timing.mode {
        Mode::Realtime => plant.run_realtime(&ports, ticks, start_at_ns, &stop),
        Mode::Lockstep => plant.run_lockstep(&ports, ticks, &stop, peer_timeout),
    };
    let allocations = window.close();
    let ended = ended?;
    if options.report_allocations {
        super::report_allocations(process, "tick loop", allocations, plant.published);
    }
    if ended != Ended::StopCommand {
        handshake::await_stop(&ports.control, handshake::linger(&stop));
    }
    Ok(())
}

/// The plant's description, with its forced misses if it has any (so the log says how it was run).
fn describe<S: PlantStep>(step: &S, misses: &MissSchedule) -> String {
    match misses.describe() {
        Some(m) => format!("{}; {m}", step.describe()),
        None => step.describe(),
    }
}

/// `--torque-timeout`, or as long as `--safe-after` ticks take; None when either is 0.
fn torque_timeout_ns(
    seconds: Option<f64>,
    safe_after: u32,
    period_ns: u64,
) -> Result<Option<u64>, Failure> {
    let Some(s) = seconds else {
        return Ok((safe_after > 0).then(|| u64::from(safe_after).saturating_mul(period_ns)));
    };
    let ns = s * 1e9;
    if !s.is_finite() || !(0.0..=86_400.0).contains(&s) {
        return Err(Failure::bad_input(format!(
            "--torque-timeout {s} s must be between 0 (never) and 86400 s"
        )));
    }
    Ok((ns.round() >= 1.0).then_some(ns.round() as u64))
}

/// `flag`'s µs as ns: at least 0 and shorter than the period (`--late-by-us`, `--spin-margin-us`).
fn within_period_ns(flag: &str, us: f64, period_ns: u64) -> Result<u64, Failure> {
    let ns = us * 1e3;
    if !ns.is_finite() || ns < 0.0 || ns.round() as u64 >= period_ns {
        return Err(Failure::bad_input(format!(
            "{flag} {us} must be at least 0 and shorter than the period ({} µs)",
            period_ns as f64 / 1e3
        )));
    }
    Ok(ns.round() as u64)
}

fn deadline_ns(deadline_us: Option<f64>, period_ns: u64) -> Result<u64, Failure> {
    let Some(us) = deadline_us else {
        return Ok(period_ns);
    };
    let ns = us * 1e3;
    // Checked after rounding to whole nanoseconds: 0.0004 µs would become a deadline of 0.
    if !ns.is_finite() || ns.round() < 1.0 {
        return Err(Failure::bad_input(format!(
            "--deadline-us {us} must be a positive number of microseconds (at least 0.001)"
        )));
    }
    if ns.round() as u64 > period_ns {
        return Err(Failure::bad_input(format!(
            "--deadline-us {us} is longer than the period ({} µs): a torque that late answers a state that is already gone",
            period_ns as f64 / 1e3
        )));
    }
    Ok(ns.round() as u64)
}
