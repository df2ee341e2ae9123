//! The per-tick accumulator: every sample the supervisor's logger saw goes through here once, and the
//! report is made from what it gathered.

use super::timing::{LatencyHistogram, Percentiles};
use super::*;
use crate::cdr::TickTiming;
use crate::protocol::{
    ControllerStats, StateSample, TickReport, TorqueOutcome, TorqueSample, SOLVE_FALLBACK,
    SOLVE_UNCONSTRAINED,
};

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
    /// Cross-host: sense-to-actuate minus the controller's compute, tick by tick.
    link: LatencyHistogram,
    /// Which peers are on another host, with a clock of their own.
    pub remote: Remote,
    /// Cross-host: each answered state's compute time (controller clock) and sense-to-actuate (plant
    /// clock), by seq modulo their length, until the other of the pair comes (torque and tick report
    /// arrive in either order).
    compute_by_seq: Vec<(u64, u64)>,
    s2a_by_seq: Vec<(u64, u64)>,
    missed_ticks: Vec<u64>,
    /// Ticks the plant woke for more than D/2 late (the first TICKS_LISTED), and how many in all.
    late_wakes: Vec<u64>,
    late_wake_count: u64,
    deadline_ns: u64,
    /// The ticks Start asked for: a sample numbered from here on is no tick of the run.
    ticks: u64,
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
    /// The tracking error's running figures (a 24 h run at 1 kHz would otherwise keep 1.4 GB of samples).
    errors: super::tracking::TrackingError,
    peak_tau_applied: [f64; 2],
    mpc: Option<MpcCounts>,
    /// From the torques' publication counter: what the controller published, seen or not.
    torques_published: u64,
    /// Each controller's figures (the current one last); a replacement numbers its torques from 0 again,
    /// so its counters are offset by what its predecessors published.
    stretches: Vec<StretchFigures>,
}

/// One controller's torques, for its [`ControllerStretch`].
#[derive(Default)]
struct StretchFigures {
    first_tick: Option<u64>,
    last_tick: Option<u64>,
    torques: u64,
    compute: LatencyHistogram,
    /// Its predecessors' torques and skipped states: added to its own counters.
    count_base: u64,
    skipped_base: u64,
}

/// Which peers run on another host. Their stamps are on their own CLOCK_MONOTONIC, unrelated to this
/// host's: no figure may subtract them from another process's stamps, nor compare them to the supervisor's
/// clock.
#[derive(Debug, Default, Clone, Copy)]
pub struct Remote {
    pub plant: bool,
    pub controller: bool,
}

impl Remote {
    pub fn any(self) -> bool {
        self.plant || self.controller
    }
}

/// The ticks the constrained law's solvers worked on, from a controller's totals (which may be anything a
/// foreign peer sends: the sum saturates).
fn solver_ticks(active_set: u64, solved: u64, fallbacks: u64) -> u64 {
    active_set.saturating_add(solved).saturating_add(fallbacks)
}

/// Samples lost on the three streams (a foreign peer's numbering can make each near u64::MAX).
fn samples_lost(state: &StreamCount, torque: &StreamCount, tick: &StreamCount) -> u64 {
    state
        .lost
        .saturating_add(torque.lost)
        .saturating_add(tick.lost)
}

/// Compute times kept for pairing with the tick report one period later (4 s at 1 kHz).
const COMPUTE_PAIRING: usize = 4096;

impl RunStats {
    /// `now_ns`: the supervisor's clock after it took the sample (no stamp can be later).
    pub fn on_state(&mut self, state: &StateSample, now_ns: u64) {
        if state.seq >= self.ticks {
            self.contract
                .outside(state.seq, "state numbered past the run's last tick");
            return;
        }
        let order = self.state.see(state.seq);
        let after_now = !self.remote.plant && state.stamp_ns > now_ns;
        if state.stamp_ns == 0 || after_now {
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
        if s.seq >= self.ticks {
            self.controller_contract
                .outside(s.seq, "solver record of a state past the run's last tick");
            return;
        }
        let mut m = self.mpc.take().unwrap_or_default();
        if s.solve != SOLVE_UNCONSTRAINED {
            m.ticks_reported += 1;
        }
        if s.solve == SOLVE_FALLBACK {
            list_tick(&mut m.fallback_ticks, s.seq);
        }
        // Totals only grow: a late (reordered) message must not take them back.
        if solver_ticks(s.active_set, s.solved, s.fallbacks)
            >= solver_ticks(m.active_set, m.solved, m.fallbacks)
        {
            (m.active_set, m.solved, m.fallbacks) = (s.active_set, s.solved, s.fallbacks);
        }
        m.horizon = s.horizon;
        m.max_iterations = m.max_iterations.max(s.max_iterations);
        self.mpc = Some(m);
    }

    pub fn on_error(&mut self, error: &[f64; 2]) {
        self.errors.add(*error);
    }

    pub fn new(period_ns: u64, deadline_ns: u64, ticks: u64, remote: Remote) -> Self {
        Self {
            period_ns,
            deadline_ns,
            ticks,
            remote,
            compute_by_seq: if remote.any() {
                vec![(u64::MAX, 0); COMPUTE_PAIRING]
            } else {
                Vec::new()
            },
            s2a_by_seq: if remote.any() {
                vec![(u64::MAX, 0); COMPUTE_PAIRING]
            } else {
                Vec::new()
            },
            ..Self::default()
        }
    }

    /// Torque loss is counted on the controller's publication counter, not on the answered seq: a
    /// controller that skips a stale state in realtime has not lost a sample.
    pub fn on_torque(&mut self, t: &TorqueSample, now_ns: u64) {
        if t.seq >= self.ticks {
            self.controller_contract
                .outside(t.seq, "torque answering a state past the run's last tick");
            return;
        }
        if self.stretches.is_empty() {
            self.stretches.push(StretchFigures::default());
        }
        let last = self.stretches.len() - 1;
        let stretch = &mut self.stretches[last];
        let count = t.count.saturating_add(stretch.count_base);
        let skipped = t.states_skipped.saturating_add(stretch.skipped_base);
        stretch.first_tick.get_or_insert(t.seq);
        stretch.last_tick = Some(t.seq);
        stretch.torques += 1;
        stretch
            .compute
            .record(t.stamp_ns.saturating_sub(t.receive_ns));
        self.torque.see(count);
        // The controller's own stamps: taken ≤ published ≤ now. (It echoes the state's stamp, which is the
        // plant's to get right and checked on the state.)
        let after_now = !self.remote.controller && t.stamp_ns > now_ns;
        if !(0 < t.receive_ns && t.receive_ns <= t.stamp_ns) || after_now {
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
        self.torques_published = self.torques_published.max(count.saturating_add(1));
        self.states_skipped = self.states_skipped.max(skipped);
        let compute = t.stamp_ns.saturating_sub(t.receive_ns);
        self.compute.record(compute);
        if self.remote.any() {
            // The torque echoes the plant's stamp beside the controller's own: two clocks.
            self.pair(t.seq, None, Some(compute));
            return;
        }
        self.transport
            .record(t.receive_ns.saturating_sub(t.state_stamp_ns));
        self.sense_to_actuate
            .record(t.stamp_ns.saturating_sub(t.state_stamp_ns));
    }

    /// A replacement controller from here on: its torques count on from its predecessors'. The
    /// predecessor's torques must all be taken first (it is gone, none can come after).
    pub fn controller_joined(&mut self) {
        if self.stretches.is_empty() {
            self.stretches.push(StretchFigures::default());
        }
        self.stretches.push(StretchFigures {
            count_base: self.torque.next(),
            skipped_base: self.states_skipped,
            ..StretchFigures::default()
        });
    }

    /// Each controller's figures in order, onto the stretches the session kept (pid, description, joins).
    pub fn stretches(&self, mut kept: Vec<ControllerStretch>) -> Vec<ControllerStretch> {
        for (stretch, figures) in kept.iter_mut().zip(&self.stretches) {
            stretch.first_tick = figures.first_tick;
            stretch.last_tick = figures.last_tick;
            stretch.torques = figures.torques;
            stretch.compute_ns = figures.compute.percentiles();
        }
        kept
    }

    /// Cross-host: the plant's own sense-to-actuate (state k−1 published → its torque arrived, one clock)
    /// and what the link took of it.
    fn on_arrival(&mut self, r: &TickReport) {
        let arrival = r.flags & crate::protocol::FLAG_TORQUE_ARRIVAL != 0;
        if !arrival || r.torque_receive_ns == 0 || r.prev_state_stamp_ns == 0 {
            return;
        }
        let s2a = r.torque_receive_ns.saturating_sub(r.prev_state_stamp_ns);
        self.sense_to_actuate.record(s2a);
        self.pair(r.seq.saturating_sub(1), Some(s2a), None);
    }

    /// Cross-host: the link's share of state `seq`'s round trip, once both halves are in.
    fn pair(&mut self, seq: u64, s2a: Option<u64>, compute: Option<u64>) {
        let slot = (seq % COMPUTE_PAIRING as u64) as usize;
        let (Some(s2a_slot), Some(compute_slot)) =
            (self.s2a_by_seq.get(slot), self.compute_by_seq.get(slot))
        else {
            return;
        };
        let s2a = s2a.or((s2a_slot.0 == seq).then_some(s2a_slot.1));
        let compute = compute.or((compute_slot.0 == seq).then_some(compute_slot.1));
        match (s2a, compute) {
            (Some(s2a), Some(compute)) => {
                self.link.record(s2a.saturating_sub(compute));
                self.s2a_by_seq[slot].0 = u64::MAX;
                self.compute_by_seq[slot].0 = u64::MAX;
            }
            (Some(s2a), None) => self.s2a_by_seq[slot] = (seq, s2a),
            (None, Some(compute)) => self.compute_by_seq[slot] = (seq, compute),
            (None, None) => {}
        }
    }

    /// `raw`: the plant's report as sent, checked against the contract before its figures are used.
    pub fn on_tick(&mut self, raw: &TickReport, now_ns: u64) {
        if raw.seq >= self.ticks {
            self.contract
                .outside(raw.seq, "tick report numbered past the run's last tick");
            return;
        }
        let order = self.tick.see(raw.seq);
        if !self.plausible_tick(raw, order, now_ns) {
            return;
        }
        if self.remote.any() {
            self.on_arrival(raw);
        }
        let t = &TickTiming::from_report(raw, self.remote.any());
        let flags = raw.flags;
        for (peak, tau) in self.peak_tau_applied.iter_mut().zip(t.tau_applied) {
            if tau.is_finite() {
                *peak = peak.max(tau.abs());
            }
        }
        let safe = flags & crate::protocol::FLAG_SAFE_MODE != 0;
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
        } else if (!self.remote.plant
            && [r.wake_ns, r.publish_ns, r.prev_state_stamp_ns]
                .iter()
                .any(|&stamp| stamp > now_ns))
            // The torque's stamp is on the controller's clock: the supervisor's only if it is here.
            || (!self.remote.controller && r.torque_stamp_ns > now_ns)
        {
            Some("tick report stamp later than the supervisor's clock")
        } else if r.publish_ns < r.wake_ns {
            Some("tick report published before the plant woke")
        } else if r.nominal_ns != 0 && r.wake_ns < r.nominal_ns {
            Some("tick report woke before its nominal time t_k")
        } else if r.torque_receive_ns != 0 && r.torque_receive_ns < r.prev_state_stamp_ns {
            Some("torque received before the state it answers was published")
        } else if !self.remote.any()
            && r.torque_stamp_ns != 0
            && r.torque_stamp_ns < r.prev_state_stamp_ns
        {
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

    /// The timing so far, for the live summary: wake-up latency, sense-to-actuate, misses by cause
    /// (torque late, torque missing, plant late) and samples lost.
    pub fn so_far(&self) -> (Percentiles, Percentiles, [u64; 3], u64) {
        (
            self.wake_latency.percentiles(),
            self.sense_to_actuate.percentiles(),
            [self.late, self.missing, self.plant_late],
            samples_lost(&self.state, &self.torque, &self.tick),
        )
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
        let errors = &self.errors;
        if errors.count() == 0 {
            return None;
        }
        Some(Tracking {
            rms_error: errors.rms_per_joint(),
            max_abs_error: errors.max_abs_per_joint(),
            final_error: errors.final_per_joint(),
            peak_tau_applied: self.peak_tau_applied,
        })
    }

    pub fn report(&self, head: ReportHead, memory: MemoryReport) -> Report {
        // The plant publishes a state and a tick report per tick: whichever stream got further, both had that many.
        let published = self.state.next().max(self.tick.next());
        let (state, tick) = (
            self.state.with_tail(published),
            self.tick.with_tail(published),
        );
        Report {
            constrained_mpc: self.mpc.as_ref().map(|m| MpcCounts {
                // Every torque published that the solver did not work on had no active limit.
                unconstrained: self.torques_published.saturating_sub(solver_ticks(
                    m.active_set,
                    m.solved,
                    m.fallbacks,
                )),
                messages_lost: solver_ticks(m.active_set, m.solved, m.fallbacks)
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
            link_ns: self.link.percentiles(),
            clocks: if self.remote.any() {
                Clocks::CrossHost
            } else {
                Clocks::OneHost
            },
            logger: LoggerCounts {
                state,
                torque: self.torque,
                tick,
                samples_lost: samples_lost(&state, &self.torque, &tick),
            },
            memory,
            mcap_files: Vec::new(),
        }
    }
}
