//! The plant's tick loops. Everything inside a tick is allocation-free: copies of fixed-size samples,
//! the library's RK4 step, non-blocking receives and one absolute sleep.

use armrt::cli::Failure;
use armrt::plant_model::{PlantModel, SensorNoise};
use armrt::protocol::{
    self, ControlCommand, Hello, LoggerProgress, PeerInfo, StateSample, TickReport, TorqueOutcome,
    TorqueSample, CONTROL_STOP, EVENT_STATE, EVENT_TORQUE, FLAG_LAST, FLAG_SAFE_MODE,
    LOCKSTEP_LOGGER_LEAD, PEER_BUFFER, TOPIC_CONTROL, TOPIC_HELLO, TOPIC_INFO, TOPIC_LOGGED,
    TOPIC_STATE, TOPIC_TICK, TOPIC_TORQUE,
};
use armrt::sim::tick_time;
use armrt::timing::{monotonic_ns, period_s, sleep_until_ns};
use armrt::{Joint, JointState};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What to apply when the torque for the last state missed its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Fallback {
    /// Keep the last applied torque.
    Hold,
    /// Apply zero torque.
    Zero,
}

/// How the realtime plant waits for t_k.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Clock {
    /// clock_nanosleep to t_k (absolute).
    Sleep,
    /// clock_nanosleep to t_k − spin margin, then spin on the clock to t_k: trades CPU for jitter.
    Hybrid,
}

/// How the lockstep plant waits for each torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Wait {
    /// Sleep on the controller's torque-ready event.
    Block,
    /// Poll the torque queue in a tight loop.
    Spin,
}

/// Timing strategy of one plant.
#[derive(Debug, Clone, Copy)]
pub struct Strategy {
    pub clock: Clock,
    pub spin_margin_ns: u64,
    pub wait: Wait,
}

/// Every port the plant uses, opened before the handshake.
pub struct Ports {
    pub state: Publisher<ipc::Service, StateSample, ()>,
    pub tick: Publisher<ipc::Service, TickReport, ()>,
    pub torque: Subscriber<ipc::Service, TorqueSample, ()>,
    pub control: Subscriber<ipc::Service, ControlCommand, ()>,
    /// Lockstep flow control: the supervisor's progress.
    pub logged: Subscriber<ipc::Service, LoggerProgress, ()>,
    pub hello: Publisher<ipc::Service, Hello, ()>,
    pub info: Publisher<ipc::Service, PeerInfo, ()>,
    pub state_ready: Notifier<ipc::Service>,
    /// Only in lockstep with `--wait block`, the one loop that sleeps on it: a listener nobody waits on
    /// would make every controller's notify a system call that wakes nobody.
    pub torque_ready: Option<Listener<ipc::Service>>,
}

impl Ports {
    pub fn connect_now(&self) -> Result<(), protocol::Error> {
        protocol::connect_now(&[
            &self.state,
            &self.tick,
            &self.torque,
            &self.control,
            &self.logged,
            &self.state_ready,
        ])
    }

    /// `wait_for_torque`: the loop sleeps on the controller's torque-ready event (lockstep, `--wait block`).
    pub fn open(
        node: &Node<ipc::Service>,
        run: &str,
        wait_for_torque: bool,
    ) -> Result<Self, protocol::Error> {
        Ok(Self {
            state: protocol::publisher(node, run, TOPIC_STATE)?,
            tick: protocol::publisher(node, run, TOPIC_TICK)?,
            torque: protocol::subscriber(node, run, TOPIC_TORQUE, PEER_BUFFER)?,
            control: protocol::subscriber(node, run, TOPIC_CONTROL, PEER_BUFFER)?,
            logged: protocol::subscriber(node, run, TOPIC_LOGGED, 1)?,
            hello: protocol::publisher(node, run, TOPIC_HELLO)?,
            info: protocol::publisher(node, run, TOPIC_INFO)?,
            state_ready: protocol::notifier(node, run, EVENT_STATE)?,
            torque_ready: if wait_for_torque {
                Some(protocol::listener(node, run, EVENT_TORQUE)?)
            } else {
                None
            },
        })
    }
}

/// The torque found for one state, or why there was none.
struct Answer {
    outcome: TorqueOutcome,
    sample: Option<TorqueSample>,
}

/// The plant's watchdog over the controller: after `safe_after` consecutive controller misses (late or
/// missing torques while the plant itself was on time) it brakes the arm to rest; after `recover_after`
/// consecutive on-time answers in safe mode it hands the arm back to the controller. A miss of the
/// plant's own making (`PlantLate`) neither counts nor resets: it says nothing about the controller.
#[derive(Debug, Clone, Copy)]
pub struct Watchdog {
    /// Consecutive controller misses that trigger safe mode; None: never.
    pub safe_after: Option<u32>,
    /// Consecutive on-time answers that end safe mode; None: safe mode lasts until the end of the run.
    pub recover_after: Option<u32>,
    /// Braking gain Kd of the safe-mode torque τ = G(θ) − Kd θ̇, N·m·s/rad.
    pub damping: f64,
}

pub struct Plant {
    model: PlantModel,
    /// Noise on the published state; the integrated state stays exact.
    noise: Option<SensorNoise>,
    state: JointState,
    tau_applied: Joint,
    period_ns: u64,
    period_s: f64,
    deadline_ns: u64,
    fallback: Fallback,
    strategy: Strategy,
    watchdog: Watchdog,
    /// The controller's consecutive misses (outside safe mode) or on-time answers (in safe mode).
    consecutive_misses: u32,
    consecutive_on_time: u32,
    /// Safe mode: entered after too many consecutive controller misses.
    safe: bool,
    /// Stamp of the last published state (for the round-trip figure of the next tick).
    last_state_stamp_ns: u64,
    last_nominal_ns: u64,
    /// Samples published by the tick loop (for the allocation report: iceoryx2 0.10 allocates per loan).
    pub published: u64,
}

impl Plant {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: PlantModel,
        noise: Option<SensorNoise>,
        initial: JointState,
        period_ns: u64,
        deadline_ns: u64,
        fallback: Fallback,
        strategy: Strategy,
        watchdog: Watchdog,
    ) -> Self {
        Self {
            model,
            noise,
            state: initial,
            tau_applied: Joint::zeros(),
            period_ns,
            period_s: period_s(period_ns),
            deadline_ns,
            fallback,
            strategy,
            watchdog,
            consecutive_misses: 0,
            consecutive_on_time: 0,
            safe: false,
            last_state_stamp_ns: 0,
            last_nominal_ns: 0,
            published: 0,
        }
    }

    /// Realtime: tick k wakes at t_k = t_0 + k·T; the torque for state k−1 counts if it was published by
    /// t_{k−1} + D.
    pub fn run_realtime(
        &mut self,
        ports: &Ports,
        ticks: u64,
        start_at_ns: u64,
        stop: &AtomicBool,
    ) -> Result<Ended, Failure> {
        // Tick 0 at the supervisor's start time, so the controller is already waiting; never in the past.
        let t0 = start_at_ns.max(monotonic_ns() + self.period_ns);
        for k in 0..ticks {
            let nominal = t0 + k * self.period_ns;
            let wake = self.wait_until(nominal);
            let answer = if k == 0 {
                Answer {
                    outcome: TorqueOutcome::Initial,
                    sample: None,
                }
            } else {
                let deadline = self.last_nominal_ns + self.deadline_ns;
                self.collect_answer(ports, k - 1, Some(deadline), wake.saturating_sub(nominal))?
            };
            self.advance(k, &answer);
            self.publish(ports, k, nominal, wake, &answer, k + 1 == ticks)?;
            if let Some(ended) = stop_requested(ports, stop) {
                return Ok(ended);
            }
        }
        Ok(Ended::Completed)
    }

    /// Lockstep: publish state k, then wait for its torque. No clock, no misses, bit-exact.
    pub fn run_lockstep(
        &mut self,
        ports: &Ports,
        ticks: u64,
        stop: &AtomicBool,
        peer_timeout: Duration,
    ) -> Result<Ended, Failure> {
        let mut answer = Answer {
            outcome: TorqueOutcome::Initial,
            sample: None,
        };
        let mut ticks_logged = 0;
        for k in 0..ticks {
            if k >= ticks_logged + LOCKSTEP_LOGGER_LEAD {
                match self.await_logger(ports, k, ticks_logged, stop, peer_timeout)? {
                    Ok(logged) => ticks_logged = logged,
                    Err(ended) => return Ok(ended),
                }
            }
            let wake = monotonic_ns();
            self.advance(k, &answer);
            self.publish(ports, k, 0, wake, &answer, k + 1 == ticks)?;
            if k + 1 == ticks {
                break;
            }
            let waited = Instant::now();
            loop {
                answer = self.collect_answer(ports, k, None, 0)?;
                if answer.sample.is_some() {
                    break;
                }
                if let Some(ended) = stop_requested(ports, stop) {
                    return Ok(ended);
                }
                if self.strategy.wait == Wait::Spin {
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
                    protocol::wait_event(listener, Duration::from_millis(50))
                        .map_err(|e| Failure::transport(format!("waiting for torque: {e:?}")))?;
                }
            }
        }
        Ok(Ended::Completed)
    }

    /// Lockstep flow control: waits until the supervisor has logged enough ticks that state `k` fits in its
    /// queues, so a logger that stalls (a full disk, SIGSTOP) slows the run down instead of losing samples.
    fn await_logger(
        &self,
        ports: &Ports,
        k: u64,
        mut logged: u64,
        stop: &AtomicBool,
        peer_timeout: Duration,
    ) -> Result<Result<u64, Ended>, Failure> {
        let waited = Instant::now();
        loop {
            while let Some(sample) = ports.logged.receive().map_err(|e| {
                Failure::transport(format!("receiving the logger's progress: {e:?}"))
            })? {
                logged = logged.max(sample.payload().ticks_logged);
            }
            if k < logged + LOCKSTEP_LOGGER_LEAD {
                return Ok(Ok(logged));
            }
            if let Some(ended) = stop_requested(ports, stop) {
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
        match self.strategy.clock {
            Clock::Sleep => sleep_until_ns(nominal),
            Clock::Hybrid => {
                sleep_until_ns(nominal.saturating_sub(self.strategy.spin_margin_ns));
                while monotonic_ns() < nominal {
                    core::hint::spin_loop();
                }
            }
        }
        monotonic_ns()
    }

    /// Drains the torque queue and keeps the answer to state `want`; older or newer answers are dropped.
    fn collect_answer(
        &self,
        ports: &Ports,
        want: u64,
        deadline_ns: Option<u64>,
        wake_lateness_ns: u64,
    ) -> Result<Answer, Failure> {
        let mut found: Option<TorqueSample> = None;
        loop {
            let received = ports
                .torque
                .receive()
                .map_err(|e| Failure::transport(format!("receiving torque: {e:?}")))?;
            let Some(sample) = received else { break };
            let torque = *sample.payload();
            if torque.seq == want && torque.tau.iter().all(|t| t.is_finite()) {
                found = Some(torque);
            }
        }
        let mut outcome = match (found, deadline_ns) {
            (None, _) => TorqueOutcome::Missing,
            (Some(t), Some(deadline)) if t.stamp_ns > deadline => TorqueOutcome::Late,
            (Some(_), _) => TorqueOutcome::OnTime,
        };
        // Blame the OS, not the pipeline, when the plant itself was late by more than half the budget:
        // it published state k−1 that late (the controller had less than half its budget), or it woke
        // for tick k that late (the CPU was not running it; in the recommended placement the controller
        // shares that CPU at a lower priority, so it was not running either).
        if outcome.is_miss() && deadline_ns.is_some() {
            let state_lateness = self
                .last_state_stamp_ns
                .saturating_sub(self.last_nominal_ns);
            if state_lateness > self.deadline_ns / 2 || wake_lateness_ns > self.deadline_ns / 2 {
                outcome = TorqueOutcome::PlantLate;
            }
        }
        Ok(Answer {
            outcome,
            sample: found,
        })
    }

    /// Integrates x_{k−1} → x_k with the answered torque or the fallback.
    fn advance(&mut self, k: u64, answer: &Answer) {
        if k == 0 {
            return;
        }
        self.watch(answer.outcome);
        let commanded = if self.safe {
            // Gravity-compensated braking: M θ̈ + C = −Kd θ̇, so the energy falls as Kd |θ̇|² until rest.
            self.model.arm.gravity(&self.state.theta) - self.state.omega * self.watchdog.damping
        } else {
            match (answer.outcome, answer.sample) {
                (TorqueOutcome::OnTime, Some(t)) => Joint::from(t.tau),
                _ => match self.fallback {
                    Fallback::Hold => self.tau_applied,
                    Fallback::Zero => Joint::zeros(),
                },
            }
        };
        // The actuators deliver at most their limits, whoever commanded the torque.
        self.tau_applied = self.model.saturate(&commanded);
        self.state = self
            .model
            .step(&self.state, &self.tau_applied, self.period_s);
    }

    /// Counts the controller's answer to the last state and enters or leaves safe mode.
    fn watch(&mut self, outcome: TorqueOutcome) {
        match outcome {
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
        if self.safe {
            if self
                .watchdog
                .recover_after
                .is_some_and(|n| self.consecutive_on_time >= n)
            {
                // Bumpless: this tick already applies the controller's torque, computed from the current state.
                self.safe = false;
                self.consecutive_misses = 0;
            }
        } else if self
            .watchdog
            .safe_after
            .is_some_and(|n| self.consecutive_misses >= n)
        {
            self.safe = true;
            self.consecutive_on_time = 0;
        }
    }

    fn publish(
        &mut self,
        ports: &Ports,
        k: u64,
        nominal: u64,
        wake: u64,
        answer: &Answer,
        last: bool,
    ) -> Result<(), Failure> {
        let flags = if last { FLAG_LAST } else { 0 } | if self.safe { FLAG_SAFE_MODE } else { 0 };
        let measured = match self.noise.as_mut() {
            Some(noise) => noise.measure(&self.state),
            None => self.state,
        };
        let stamp = monotonic_ns();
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
        protocol::send(&ports.state, state)
            .map_err(|e| Failure::transport(format!("publishing state {k}: {e:?}")))?;
        ports
            .state_ready
            .notify()
            .map_err(|e| Failure::transport(format!("notifying state {k}: {e:?}")))?;
        let report = TickReport {
            seq: k,
            nominal_ns: nominal,
            wake_ns: wake,
            publish_ns: stamp,
            torque_stamp_ns: answer.sample.map_or(0, |t| t.stamp_ns),
            prev_state_stamp_ns: if k == 0 { 0 } else { self.last_state_stamp_ns },
            tau_applied: self.tau_applied.into(),
            outcome: answer.outcome as u32,
            flags,
        };
        protocol::send(&ports.tick, report)
            .map_err(|e| Failure::transport(format!("publishing tick report {k}: {e:?}")))?;
        self.published += 2;
        self.last_state_stamp_ns = stamp;
        self.last_nominal_ns = nominal;
        Ok(())
    }
}

/// How a plant loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// All ticks done; the supervisor's Stop is still to come.
    Completed,
    /// SIGINT/SIGTERM between ticks.
    Signal,
    /// The supervisor's Stop arrived during the run.
    StopCommand,
}

/// A signal or the supervisor's Stop ends the run between ticks.
fn stop_requested(ports: &Ports, stop: &AtomicBool) -> Option<Ended> {
    if stop.load(Ordering::Relaxed) {
        return Some(Ended::Signal);
    }
    while let Ok(Some(sample)) = ports.control.receive() {
        if sample.payload().kind == CONTROL_STOP {
            return Some(Ended::StopCommand);
        }
    }
    None
}
