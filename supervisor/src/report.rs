//! The run's figures: every sample the logger saw goes through here once.

use armrt::cdr::TickTiming;
use armrt::protocol::{
    ControllerStats, StateSample, TickReport, TorqueOutcome, TorqueSample, SOLVE_FALLBACK,
    SOLVE_UNCONSTRAINED,
};
use armrt::timing::{LatencyHistogram, Percentiles};
use serde::Serialize;
use std::fmt::Write as _;

/// Sequence accounting of one stream: gaps are samples the logger lost.
#[derive(Debug, Default, Clone, Copy, Serialize)]
pub struct StreamCount {
    pub received: u64,
    pub lost: u64,
    /// Samples whose number was below the last one seen.
    pub out_of_order: u64,
    /// Samples with the same number as the one before.
    pub repeated: u64,
    #[serde(skip)]
    next: u64,
}

/// Where a sample's number fell relative to the stream so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Seq {
    /// Next, or later (the samples in between were lost).
    Ahead,
    Repeated,
    OutOfOrder,
}

impl StreamCount {
    fn see(&mut self, seq: u64) -> Seq {
        self.received += 1;
        // A foreign peer's number can be anything, u64::MAX included: no overflow.
        if seq.checked_add(1) == Some(self.next) {
            self.repeated += 1;
            return Seq::Repeated;
        }
        if seq < self.next {
            self.out_of_order += 1;
            return Seq::OutOfOrder;
        }
        self.lost = self.lost.saturating_add(seq - self.next);
        self.next = seq.saturating_add(1);
        Seq::Ahead
    }

    /// The same count with the samples after this stream's last one and before `published` counted lost
    /// (a gap at the end has no later sample to reveal it).
    fn with_tail(mut self, published: u64) -> Self {
        self.lost = self
            .lost
            .saturating_add(published.saturating_sub(self.next));
        self
    }
}

/// Running figures of the tracking error (a 24 h run at 1 kHz would otherwise keep 1.4 GB of samples).
#[derive(Default)]
struct ErrorSums {
    count: u64,
    sum_sq: [f64; 2],
    max_abs: [f64; 2],
    last: [f64; 2],
}

/// Tick lists in the report (missed ticks, solver fallbacks) keep the first this many; the counts are complete.
pub const TICKS_LISTED: usize = 10_000;

/// Appends `k` while the list is shorter than [`TICKS_LISTED`].
fn list_tick(list: &mut Vec<u64>, k: u64) {
    if list.len() < TICKS_LISTED {
        list.push(k);
    }
}

#[derive(Default)]
pub struct RunStats {
    pub state: StreamCount,
    pub torque: StreamCount,
    pub tick: StreamCount,
    wake_latency: LatencyHistogram,
    period_deviation: LatencyHistogram,
    transport: LatencyHistogram,
    compute: LatencyHistogram,
    sense_to_actuate: LatencyHistogram,
    missed_ticks: Vec<u64>,
    /// Ticks the plant woke for more than D/2 late (the first TICKS_LISTED), and how many in all.
    late_wakes: Vec<u64>,
    late_wake_count: u64,
    deadline_ns: u64,
    late: u64,
    missing: u64,
    plant_late: u64,
    states_skipped: u64,
    last_wake_ns: Option<u64>,
    period_ns: u64,
    safe_mode_from: Option<u64>,
    safe_mode: Vec<SafeEpisode>,
    contract: PeerContract,
    controller_contract: PeerContract,
    /// The previous in-order state's and tick report's stamps, for the "not earlier" checks.
    last_state_stamp_ns: u64,
    last_tick_nominal_ns: u64,
    /// Σe², max |e| and the newest e = θd − θ, in order of arrival: constant memory however long the run.
    errors: ErrorSums,
    peak_tau_applied: [f64; 2],
    mpc: Option<MpcCounts>,
    /// From the torques' publication counter: what the controller published, seen or not.
    torques_published: u64,
}

/// The constrained law's totals, from the controller's newest `ControllerStats`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MpcCounts {
    pub horizon: u32,
    pub unconstrained: u64,
    /// Solved by the warm-started active-set method.
    pub active_set: u64,
    /// Solved by Clarabel.
    pub solved: u64,
    pub fallbacks: u64,
    pub max_iterations: u32,
    /// The states whose torque came from the clamped one-step law, in arrival order (the first
    /// [`TICKS_LISTED`]).
    pub fallback_ticks: Vec<u64>,
    /// Solver ticks whose `ControllerStats` the supervisor never received (the totals still count them).
    pub messages_lost: u64,
    #[serde(skip)]
    ticks_reported: u64,
}

/// How a peer kept the contract of docs/protocol.md (seq order, finite values, plausible stamps).
#[derive(Debug, Default, Clone, Serialize)]
pub struct PeerContract {
    pub repeated_ticks: u64,
    pub out_of_order_ticks: u64,
    pub non_finite_states: u64,
    /// Stamps that cannot be true: zero, earlier than the previous sample's, later than the supervisor's
    /// clock when it read them, in the wrong order within one sample, or a sim_time that is not seq·T
    /// (docs/protocol.md, "What a plant must not do").
    pub implausible_stamps: u64,
    /// Tick reports whose outcome is none of the protocol's 0–4.
    pub invalid_outcomes: u64,
    /// The first offending sample's seq and what was wrong with it.
    pub first_violation: Option<(u64, String)>,
}

impl PeerContract {
    pub fn violations(&self) -> u64 {
        self.repeated_ticks
            + self.out_of_order_ticks
            + self.non_finite_states
            + self.implausible_stamps
            + self.invalid_outcomes
    }

    /// One line: the counts that are not zero, and the first offence.
    pub fn summary(&self) -> String {
        let counts: Vec<String> = [
            (self.repeated_ticks, "repeated"),
            (self.out_of_order_ticks, "out-of-order"),
            (self.non_finite_states, "non-finite states"),
            (self.implausible_stamps, "implausible stamps"),
            (self.invalid_outcomes, "invalid outcomes"),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        let (seq, what) = self.first_violation.clone().unwrap_or_default();
        format!("{} (first at tick {seq}: {what})", counts.join(", "))
    }

    fn stamp(&mut self, seq: u64, what: &str) {
        self.implausible_stamps += 1;
        self.note(seq, what);
    }

    fn note(&mut self, seq: u64, what: &str) {
        if self.first_violation.is_none() {
            self.first_violation = Some((seq, what.to_owned()));
        }
    }
}

/// One stretch of safe mode: from the first tick report with the safe-mode flag to the first without it.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq)]
pub struct SafeEpisode {
    pub from_tick: u64,
    /// The first tick back under the controller; None: safe mode lasted to the end of the run.
    pub until_tick: Option<u64>,
}

/// Tracking figures over the whole run: e = θd − θ per joint.
#[derive(Debug, Clone, Serialize)]
pub struct Tracking {
    pub rms_error: [f64; 2],
    pub max_abs_error: [f64; 2],
    /// e at the last tick (the steady-state error of a run long enough to settle).
    pub final_error: [f64; 2],
    /// Largest |τ| the plant applied.
    pub peak_tau_applied: [f64; 2],
}

impl RunStats {
    /// `now_ns`: the supervisor's clock after it took the sample (no stamp can be later).
    pub fn on_state(&mut self, state: &StateSample, now_ns: u64) {
        let order = self.state.see(state.seq);
        if state.stamp_ns == 0 || state.stamp_ns > now_ns {
            self.contract.stamp(
                state.seq,
                "state stamp is zero or later than the supervisor's clock",
            );
        } else if order == Seq::Ahead {
            if state.stamp_ns < self.last_state_stamp_ns {
                self.contract
                    .stamp(state.seq, "state stamp earlier than the previous state's");
            }
            self.last_state_stamp_ns = state.stamp_ns;
        }
        match order {
            Seq::Repeated => {
                self.contract.repeated_ticks += 1;
                self.contract.note(state.seq, "repeated tick number");
            }
            Seq::OutOfOrder => {
                self.contract.out_of_order_ticks += 1;
                self.contract.note(state.seq, "tick number out of order");
            }
            Seq::Ahead => {}
        }
        let finite = state
            .theta
            .iter()
            .chain(&state.omega)
            .chain(&state.tau_applied)
            .chain([&state.sim_time])
            .all(|v| v.is_finite());
        if !finite {
            self.contract.non_finite_states += 1;
            self.contract.note(state.seq, "non-finite value");
        } else if order == Seq::Ahead {
            // sim_time is the reference's clock on the controller: it must be seq·T (to rounding).
            let t = state.seq as f64 * self.period_ns as f64 / 1e9;
            if (state.sim_time - t).abs() > 1e-9 * t.max(1.0) {
                self.contract
                    .stamp(state.seq, "sim_time is not seq × the period");
            }
        }
    }

    pub fn on_controller_stats(&mut self, s: &ControllerStats) {
        let mut m = self.mpc.take().unwrap_or_default();
        if s.solve != SOLVE_UNCONSTRAINED {
            m.ticks_reported += 1;
        }
        if s.solve == SOLVE_FALLBACK {
            list_tick(&mut m.fallback_ticks, s.seq);
        }
        // Totals only grow: a late (reordered) message must not take them back.
        if s.active_set + s.solved + s.fallbacks >= m.active_set + m.solved + m.fallbacks {
            (m.active_set, m.solved, m.fallbacks) = (s.active_set, s.solved, s.fallbacks);
        }
        m.horizon = s.horizon;
        m.max_iterations = m.max_iterations.max(s.max_iterations);
        self.mpc = Some(m);
    }

    pub fn on_error(&mut self, error: &[f64; 2]) {
        let sums = &mut self.errors;
        sums.count += 1;
        for ((sum_sq, max_abs), e) in sums.sum_sq.iter_mut().zip(&mut sums.max_abs).zip(error) {
            *sum_sq += e * e;
            *max_abs = max_abs.max(e.abs());
        }
        sums.last = *error;
    }

    pub fn new(period_ns: u64, deadline_ns: u64) -> Self {
        Self {
            period_ns,
            deadline_ns,
            ..Self::default()
        }
    }

    /// Torque loss is counted on the controller's publication counter, not on the answered seq: a
    /// controller that skips a stale state in realtime has not lost a sample.
    pub fn on_torque(&mut self, t: &TorqueSample, now_ns: u64) {
        self.torque.see(t.count);
        // The controller's own stamps: taken ≤ published ≤ now. (It echoes the state's stamp, which is the
        // plant's to get right and checked on the state.)
        if !(0 < t.receive_ns && t.receive_ns <= t.stamp_ns && t.stamp_ns <= now_ns) {
            self.controller_contract.stamp(
                t.seq,
                "torque stamps not in the order receive ≤ publish ≤ the supervisor's clock",
            );
        }
        if !t.tau.iter().chain(&t.theta_d).all(|v| v.is_finite()) {
            self.controller_contract.non_finite_states += 1;
            self.controller_contract
                .note(t.seq, "non-finite torque or reference");
        }
        self.torques_published = self.torques_published.max(t.count.saturating_add(1));
        self.states_skipped = self.states_skipped.max(t.states_skipped);
        self.transport
            .record(t.receive_ns.saturating_sub(t.state_stamp_ns));
        self.compute.record(t.stamp_ns.saturating_sub(t.receive_ns));
        self.sense_to_actuate
            .record(t.stamp_ns.saturating_sub(t.state_stamp_ns));
    }

    /// `raw`: the plant's report as sent, checked against the contract before its figures are used.
    pub fn on_tick(&mut self, raw: &TickReport, now_ns: u64) {
        let order = self.tick.see(raw.seq);
        if !self.plausible_tick(raw, order, now_ns) {
            return;
        }
        let t = &TickTiming::from_report(raw);
        let flags = raw.flags;
        for (peak, tau) in self.peak_tau_applied.iter_mut().zip(t.tau_applied) {
            if tau.is_finite() {
                *peak = peak.max(tau.abs());
            }
        }
        let safe = flags & armrt::protocol::FLAG_SAFE_MODE != 0;
        if safe && self.safe_mode_from.is_none() {
            self.safe_mode_from = Some(t.seq);
        }
        let listed = self.safe_mode.len();
        match self.safe_mode.last_mut() {
            Some(episode) if episode.until_tick.is_none() && !safe => {
                episode.until_tick = Some(t.seq);
            }
            Some(episode) if episode.until_tick.is_none() => {}
            _ if safe && listed < TICKS_LISTED => self.safe_mode.push(SafeEpisode {
                from_tick: t.seq,
                until_tick: None,
            }),
            _ => {}
        }
        if t.nominal_ns != 0 {
            self.wake_latency.record(t.wake_latency_ns.max(0) as u64);
            if t.wake_latency_ns > (self.deadline_ns / 2) as i64 {
                self.late_wake_count += 1;
                list_tick(&mut self.late_wakes, t.seq);
            }
            if let Some(prev) = self.last_wake_ns {
                // Checked plausible: wake_ns ≥ prev. In i128, no value a peer sends can overflow.
                let actual = i128::from(t.wake_ns) - i128::from(prev);
                let deviation = (actual - i128::from(self.period_ns)).unsigned_abs();
                self.period_deviation
                    .record(u64::try_from(deviation).unwrap_or(u64::MAX));
            }
            self.last_wake_ns = Some(t.wake_ns);
        }
        let counter = match t.outcome() {
            Some(TorqueOutcome::Late) => &mut self.late,
            Some(TorqueOutcome::Missing) => &mut self.missing,
            Some(TorqueOutcome::PlantLate) => &mut self.plant_late,
            _ => return,
        };
        *counter += 1;
        list_tick(&mut self.missed_ticks, t.seq.saturating_sub(1));
    }

    /// Checks a tick report's stamps and outcome; an implausible one is counted and its figures dropped.
    fn plausible_tick(&mut self, r: &TickReport, order: Seq, now_ns: u64) -> bool {
        let seq = r.seq;
        if TorqueOutcome::from_u32(r.outcome).is_none() {
            self.contract.invalid_outcomes += 1;
            self.contract.note(
                seq,
                &format!("tick report outcome {} is not 0–4", r.outcome),
            );
            return false;
        }
        let why = if r.wake_ns == 0 || r.publish_ns == 0 {
            Some("tick report with a zero wake or publish stamp")
        } else if [
            r.wake_ns,
            r.publish_ns,
            r.torque_stamp_ns,
            r.prev_state_stamp_ns,
        ]
        .iter()
        .any(|&stamp| stamp > now_ns)
        {
            Some("tick report stamp later than the supervisor's clock")
        } else if r.publish_ns < r.wake_ns {
            Some("tick report published before the plant woke")
        } else if r.nominal_ns != 0 && r.wake_ns < r.nominal_ns {
            Some("tick report woke before its nominal time t_k")
        } else if r.torque_stamp_ns != 0 && r.torque_stamp_ns < r.prev_state_stamp_ns {
            Some("torque stamped before the state it answers")
        } else if order == Seq::Ahead
            && (r.nominal_ns < self.last_tick_nominal_ns
                || self.last_wake_ns.is_some_and(|prev| r.wake_ns < prev))
        {
            Some("tick report earlier than the previous one")
        } else {
            None
        };
        match why {
            Some(what) => {
                self.contract.stamp(seq, what);
                false
            }
            None => {
                if order == Seq::Ahead {
                    self.last_tick_nominal_ns = r.nominal_ns;
                }
                true
            }
        }
    }

    /// One status line: progress, tick rate, p99 sense-to-actuate so far, misses.
    pub fn status(&self, ticks_expected: u64, period_ns: u64, elapsed_s: f64) -> String {
        let done = self.state.received;
        let sim_s = done as f64 * period_ns as f64 / 1e9;
        let total_s = ticks_expected as f64 * period_ns as f64 / 1e9;
        let p99 = self.sense_to_actuate.percentiles().p99;
        format!(
            "{sim_s:6.2} / {total_s:.2} s  {:7.0} ticks/s  s2a p99 {:7.1} µs  misses {}",
            done as f64 / elapsed_s.max(1e-9),
            p99 as f64 / 1e3,
            self.late + self.missing + self.plant_late
        )
    }

    fn tracking(&self) -> Option<Tracking> {
        let sums = &self.errors;
        if sums.count == 0 {
            return None;
        }
        let n = sums.count as f64;
        Some(Tracking {
            rms_error: sums.sum_sq.map(|s| (s / n).sqrt()),
            max_abs_error: sums.max_abs,
            final_error: sums.last,
            peak_tau_applied: self.peak_tau_applied,
        })
    }

    pub fn report(&self, head: ReportHead, memory: crate::memory::MemoryReport) -> Report {
        // The plant publishes a state and a tick report per tick: whichever stream got further, both had that many.
        let published = self.state.next.max(self.tick.next);
        let (state, tick) = (
            self.state.with_tail(published),
            self.tick.with_tail(published),
        );
        Report {
            constrained_mpc: self.mpc.as_ref().map(|m| MpcCounts {
                // Every torque published that the solver did not work on had no active limit.
                unconstrained: self
                    .torques_published
                    .saturating_sub(m.active_set + m.solved + m.fallbacks),
                messages_lost: (m.active_set + m.solved + m.fallbacks)
                    .saturating_sub(m.ticks_reported),
                ..m.clone()
            }),
            tracking: self.tracking(),
            plant_contract: self.contract.clone(),
            controller_contract: self.controller_contract.clone(),
            head,
            ticks_recorded: self.state.received,
            deadline_misses: self.late + self.missing + self.plant_late,
            misses_by_cause: MissCauses {
                torque_late: self.late,
                torque_missing: self.missing,
                plant_woke_late: self.plant_late,
            },
            controller_states_skipped: self.states_skipped,
            safe_mode_from_tick: self.safe_mode_from,
            safe_mode: self.safe_mode.clone(),
            missed_ticks: self.missed_ticks.clone(),
            late_wakes: LateWakes {
                threshold_ns: self.deadline_ns / 2,
                count: self.late_wake_count,
                ticks: self.late_wakes.clone(),
            },
            wake_latency_ns: self.wake_latency.percentiles(),
            period_deviation_ns: self.period_deviation.percentiles(),
            transport_ns: self.transport.percentiles(),
            compute_ns: self.compute.percentiles(),
            sense_to_actuate_ns: self.sense_to_actuate.percentiles(),
            logger: LoggerCounts {
                state,
                torque: self.torque,
                tick,
                samples_lost: state.lost + self.torque.lost + tick.lost,
            },
            memory,
            mcap_files: Vec::new(),
        }
    }
}

/// What the supervisor knows about the run before any sample arrives.
#[derive(Debug, Clone, Serialize)]
pub struct ReportHead {
    pub run: String,
    pub mode: String,
    pub rate_hz: f64,
    pub period_ns: u64,
    pub ticks_expected: u64,
    /// "completed", "signal" (Ctrl-C/SIGTERM), "plant-stopped" or "peer-died".
    pub ended_by: String,
    /// Empty when recording was off.
    pub mcap: String,
    /// Wall time from Start to the last state, s (lockstep throughput = ticks / wall_s).
    pub wall_s: f64,
    /// Peers whose process died during the run (detected through iceoryx2 node liveness).
    pub dead_peers: Vec<serde_json::Value>,
    /// The plant's and the controller's own description of themselves (their `PeerInfo`).
    pub plant: String,
    pub controller: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct MissCauses {
    /// The torque arrived after its deadline.
    pub torque_late: u64,
    /// No torque for the state when the plant needed it.
    pub torque_missing: u64,
    /// Late or missing because the plant published the state more than D/2 late (the OS's miss).
    pub plant_woke_late: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct LateWakes {
    pub threshold_ns: u64,
    pub count: u64,
    /// The first [`TICKS_LISTED`] of them.
    pub ticks: Vec<u64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct LoggerCounts {
    pub state: StreamCount,
    pub torque: StreamCount,
    pub tick: StreamCount,
    pub samples_lost: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    #[serde(flatten)]
    pub head: ReportHead,
    pub ticks_recorded: u64,
    pub deadline_misses: u64,
    /// Repeated, out-of-order or non-finite states, implausible stamps or outcomes: the plant broke the
    /// contract (exit status 3).
    pub plant_contract: PeerContract,
    /// Implausible stamps or non-finite values in the controller's torques (exit status 3).
    pub controller_contract: PeerContract,
    /// None if no tick had both its state and its torque.
    pub tracking: Option<Tracking>,
    /// With the controller's constrained law: how its commands were found (None otherwise).
    pub constrained_mpc: Option<MpcCounts>,
    pub misses_by_cause: MissCauses,
    /// States the controller did not answer because a newer one was already queued.
    pub controller_states_skipped: u64,
    /// First tick the plant spent in safe mode (too many consecutive misses), if any.
    pub safe_mode_from_tick: Option<u64>,
    /// Every stretch of safe mode, in order (the first [`TICKS_LISTED`]).
    pub safe_mode: Vec<SafeEpisode>,
    /// States whose torque missed its deadline (the trajectory differs from the next tick on): the first
    /// [`TICKS_LISTED`]; `deadline_misses` counts them all.
    pub missed_ticks: Vec<u64>,
    /// Ticks the plant woke for more than D/2 late, whether or not a miss followed: with cyclictest's late
    /// samples, what the benchmark compares for frequency and clustering.
    pub late_wakes: LateWakes,
    /// Plant wake-up lateness against t_k (cyclictest's latency).
    pub wake_latency_ns: Percentiles,
    /// |actual period − T| between consecutive wake-ups.
    pub period_deviation_ns: Percentiles,
    /// State publish → controller took it.
    pub transport_ns: Percentiles,
    /// Controller took the state → torque published.
    pub compute_ns: Percentiles,
    /// State publish → torque publish.
    pub sense_to_actuate_ns: Percentiles,
    pub logger: LoggerCounts,
    /// Each process's locked and resident memory and the run's shared memory, at the end of the run.
    pub memory: crate::memory::MemoryReport,
    /// Every log file of the run, in order (one unless `--split-size-mb` or `--split-duration` is given).
    pub mcap_files: Vec<String>,
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

fn row(out: &mut String, name: &str, p: &Percentiles) {
    if p.count == 0 {
        let _ = writeln!(out, "  {name:<22} (no samples)");
        return;
    }
    let _ = writeln!(
        out,
        "  {name:<22} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        us(p.min),
        us(p.p50),
        us(p.p90),
        us(p.p99),
        us(p.p999),
        us(p.max),
        p.count
    );
}

impl Report {
    pub fn text(&self) -> String {
        let h = &self.head;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "armrt run {}: {} at {} Hz, {} of {} ticks recorded ({})",
            h.run, h.mode, h.rate_hz, self.ticks_recorded, h.ticks_expected, h.ended_by
        );
        let _ = writeln!(
            out,
            "  deadline misses: {} (torque late {}, torque missing {}, plant woke late {}){}",
            self.deadline_misses,
            self.misses_by_cause.torque_late,
            self.misses_by_cause.torque_missing,
            self.misses_by_cause.plant_woke_late,
            tick_list(&self.missed_ticks)
        );
        let _ = writeln!(out, "  plant: {}", h.plant);
        let _ = writeln!(out, "  controller: {}", h.controller);
        for death in &h.dead_peers {
            let _ = writeln!(
                out,
                "  DEAD PEER: the {} died {:.3} s into the run, after tick {}",
                death["peer"].as_str().unwrap_or("peer"),
                death["detected_after_s"].as_f64().unwrap_or(f64::NAN),
                death["last_tick_seen"]
                    .as_u64()
                    .map_or("none".into(), |k| k.to_string())
            );
        }
        for (who, c) in [
            ("PLANT", &self.plant_contract),
            ("CONTROLLER", &self.controller_contract),
        ] {
            if c.violations() > 0 {
                let _ = writeln!(out, "  {who} CONTRACT VIOLATED: {}", c.summary());
            }
        }
        if let Some(t) = &self.tracking {
            let _ = writeln!(
                out,
                "  tracking error e = θd − θ (rad): rms {:.3e}, {:.3e}  max |e| {:.3e}, {:.3e}  final {:.3e}, {:.3e}  peak |τ| {:.2}, {:.2} N·m",
                t.rms_error[0],
                t.rms_error[1],
                t.max_abs_error[0],
                t.max_abs_error[1],
                t.final_error[0],
                t.final_error[1],
                t.peak_tau_applied[0],
                t.peak_tau_applied[1]
            );
        }
        if let Some(m) = &self.constrained_mpc {
            let _ = writeln!(
                out,
                "  constrained MPC N = {}: {} ticks without active limits, {} solved by the warm-started active set, {} by Clarabel (at most {} iterations), {} fallbacks to the clamped one-step law{}",
                m.horizon, m.unconstrained, m.active_set, m.solved, m.max_iterations, m.fallbacks,
                tick_list(&m.fallback_ticks)
            );
            if m.messages_lost > 0 {
                let _ = writeln!(
                    out,
                    "  (the stats of {} solver ticks did not reach the supervisor: the list of fallback ticks is incomplete)",
                    m.messages_lost
                );
            }
        }
        for episode in &self.safe_mode {
            let _ = match episode.until_tick {
                None => writeln!(
                    out,
                    "  SAFE MODE from tick {} to the end of the run: the plant braked the arm to rest after too many consecutive controller misses",
                    episode.from_tick
                ),
                Some(until) => writeln!(
                    out,
                    "  SAFE MODE from tick {} until tick {until}: braked after too many consecutive controller misses, then back under the controller after enough on-time answers",
                    episode.from_tick
                ),
            };
        }
        let _ = writeln!(
            out,
            "  {:<22} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "latency (µs)", "min", "p50", "p90", "p99", "p99.9", "max", "count"
        );
        row(&mut out, "wake-up (vs t_k)", &self.wake_latency_ns);
        row(&mut out, "period deviation", &self.period_deviation_ns);
        row(&mut out, "state transport", &self.transport_ns);
        row(&mut out, "controller compute", &self.compute_ns);
        row(&mut out, "sense-to-actuate", &self.sense_to_actuate_ns);
        let _ = writeln!(
            out,
            "  logger: {} states, {} torques, {} tick reports, {} samples lost",
            self.logger.state.received,
            self.logger.torque.received,
            self.logger.tick.received,
            self.logger.samples_lost
        );
        let m = &self.memory;
        let _ = writeln!(
            out,
            "  memory: plant {}; controller {}; supervisor {}; /dev/shm {}",
            crate::memory::describe(m.plant.as_ref()),
            crate::memory::describe(m.controller.as_ref()),
            crate::memory::describe(m.supervisor.as_ref()),
            m.shm_kb.map_or("unknown".to_owned(), |kb| format!(
                "{:.1} MB",
                kb as f64 / 1024.0
            ))
        );
        let _ = writeln!(
            out,
            "  wall time {:.3} s ({:.0} ticks/s)",
            h.wall_s,
            self.ticks_recorded as f64 / h.wall_s.max(1e-9)
        );
        match self.mcap_files.as_slice() {
            [] if !h.mcap.is_empty() => {
                let _ = writeln!(out, "  log: {}", h.mcap);
            }
            [] => {}
            [one] => {
                let _ = writeln!(out, "  log: {one}");
            }
            [first, .., last] => {
                let _ = writeln!(
                    out,
                    "  log: {} files, {first} … {last}",
                    self.mcap_files.len()
                );
            }
        }
        out
    }
}

/// " at ticks 3, 17–25, …": consecutive ticks as ranges, the first 20 ranges; nothing for no ticks.
fn tick_list(ticks: &[u64]) -> String {
    let mut ranges: Vec<(u64, u64)> = Vec::new();
    for &k in ticks {
        match ranges.last_mut() {
            Some((_, end)) if end.checked_add(1) == Some(k) => *end = k,
            _ => ranges.push((k, k)),
        }
    }
    if ranges.is_empty() {
        return String::new();
    }
    let shown: Vec<String> = ranges
        .iter()
        .take(20)
        .map(|&(from, to)| {
            if from == to {
                from.to_string()
            } else {
                format!("{from}–{to}")
            }
        })
        .collect();
    let more = if ranges.len() > 20 { ", …" } else { "" };
    format!(" at ticks {}{more}", shown.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(seqs: &[u64]) -> StreamCount {
        let mut count = StreamCount::default();
        for &seq in seqs {
            count.see(seq);
        }
        count
    }

    #[test]
    fn consecutive_ticks_are_listed_as_ranges() {
        assert_eq!(tick_list(&[3, 7, 8, 9, 12, 13]), " at ticks 3, 7–9, 12–13");
    }

    #[test]
    fn no_ticks_list_nothing() {
        assert_eq!(tick_list(&[]), "");
    }

    #[test]
    fn a_gap_inside_a_stream_is_counted_lost() {
        assert_eq!(stream(&[0, 1, 4, 5]).lost, 2);
    }

    #[test]
    fn samples_missing_at_the_end_of_a_stream_are_counted_lost() {
        let tick = stream(&[0, 1, 2]).with_tail(5);
        assert_eq!((tick.received, tick.lost), (3, 2));
    }

    #[test]
    fn a_complete_stream_has_no_tail_loss() {
        assert_eq!(stream(&[0, 1, 2]).with_tail(3).lost, 0);
    }

    #[test]
    fn a_foreign_peers_largest_sequence_number_does_not_overflow() {
        let count = stream(&[0, u64::MAX, u64::MAX]).with_tail(u64::MAX);
        assert_eq!((count.received, count.lost), (3, u64::MAX - 1));
    }
}
