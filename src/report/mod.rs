//! The run's report: what armrt-supervisor writes as `<run>.report.json` and prints as text, as types a
//! reader (the tests, a user's tool) can load back with serde.

pub mod stats;
pub mod timing;
pub mod tracking;

pub use stats::{Remote, RunStats};

use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use timing::Percentiles;

/// Tick lists in the report (missed ticks, solver fallbacks) keep the first this many; the counts are complete.
pub const TICKS_LISTED: usize = 10_000;

/// Refused hellos listed in the report (one per process and role): an intruder cannot grow it unbounded.
pub const REFUSALS_LISTED: usize = 100;

/// Sequence accounting of one stream: gaps are samples the logger lost.
#[derive(Debug, Default, Clone, Copy, Serialize, Deserialize)]
pub struct StreamCount {
    pub received: u64,
    pub lost: u64,
    /// Samples whose number was below the last one seen.
    pub out_of_order: u64,
    /// Samples with the same number as the one before.
    pub repeated: u64,
    /// The number the next in-order sample will have; not in the report.
    #[serde(skip)]
    next: u64,
}

/// Where a sample's number fell relative to the stream so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seq {
    /// Next, or later (the samples in between were lost).
    Ahead,
    Repeated,
    OutOfOrder,
}

impl StreamCount {
    pub fn see(&mut self, seq: u64) -> Seq {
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
    /// The number the next in-order sample will have (one past the highest seen).
    pub fn next(&self) -> u64 {
        self.next
    }

    pub fn with_tail(mut self, published: u64) -> Self {
        self.lost = self
            .lost
            .saturating_add(published.saturating_sub(self.next));
        self
    }
}

/// The constrained law's totals, from the controller's newest `ControllerStats`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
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
    /// Solver records received (each tick the law had something to say about); not in the report.
    #[serde(skip)]
    pub ticks_reported: u64,
}

/// How a peer kept the contract of docs/protocol.md (seq order, finite values, plausible stamps).
#[derive(Debug, Default, Clone, Serialize, Deserialize)]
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
    /// States, tick reports, torques or solver records numbered past the run's last tick (`seq` ≥ the
    /// ticks Start asked for): no tick of the run, so left out of the log and of every figure.
    #[serde(default)]
    pub ticks_outside_the_run: u64,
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
            + self.ticks_outside_the_run
    }

    /// One line: the counts that are not zero, and the first offence.
    pub fn summary(&self) -> String {
        let counts: Vec<String> = [
            (self.repeated_ticks, "repeated"),
            (self.out_of_order_ticks, "out-of-order"),
            (self.non_finite_states, "non-finite states"),
            (self.implausible_stamps, "implausible stamps"),
            (self.invalid_outcomes, "invalid outcomes"),
            (self.ticks_outside_the_run, "numbered outside the run"),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        let (seq, what) = self.first_violation.clone().unwrap_or_default();
        format!("{} (first at tick {seq}: {what})", counts.join(", "))
    }

    pub fn stamp(&mut self, seq: u64, what: &str) {
        self.implausible_stamps += 1;
        self.note(seq, what);
    }

    /// A sample numbered past the run's last tick.
    pub fn outside(&mut self, seq: u64, what: &str) {
        self.ticks_outside_the_run += 1;
        self.note(seq, what);
    }

    pub fn note(&mut self, seq: u64, what: &str) {
        if self.first_violation.is_none() {
            self.first_violation = Some((seq, what.to_owned()));
        }
    }
}

/// One stretch of safe mode: from the first tick report with the safe-mode flag to the first without it.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct SafeEpisode {
    pub from_tick: u64,
    /// The first tick back under the controller; None: safe mode lasted to the end of the run.
    pub until_tick: Option<u64>,
}

/// Tracking figures over the whole run: e = θd − θ per joint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Tracking {
    pub rms_error: [f64; 2],
    pub max_abs_error: [f64; 2],
    /// e at the last tick (the steady-state error of a run long enough to settle).
    pub final_error: [f64; 2],
    /// Largest |τ| the plant applied.
    pub peak_tau_applied: [f64; 2],
}

/// How a recorded run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EndedBy {
    /// Every tick was recorded (or the last state's grace period ran out).
    Completed,
    /// Ctrl-C or SIGTERM to the supervisor.
    Signal,
    /// No sample for `--peer-timeout`.
    PlantStopped,
    /// The plant died, or a peer died under `--on-peer-death end`.
    PeerDied,
    /// The supervisor's own transport failed (a port it could not read or send on): the report holds
    /// everything counted until then, and the exit status is the failure's.
    Error,
}

impl std::fmt::Display for EndedBy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Completed => "completed",
            Self::Signal => "signal",
            Self::PlantStopped => "plant-stopped",
            Self::PeerDied => "peer-died",
            Self::Error => "error",
        })
    }
}

/// Whose clocks the report's latencies are on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Clocks {
    /// Every process on this host: one CLOCK_MONOTONIC.
    #[default]
    OneHost,
    /// A peer on another host: each figure comes from one process's clock, none subtracts two.
    CrossHost,
}

/// A peer of the run: its plant or its controller (the supervisor writes the report).
pub use crate::protocol::Role as Peer;

/// A peer found dead during the run (its iceoryx2 node dead or gone before the supervisor's Stop).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PeerDeath {
    pub peer: Peer,
    /// Seconds from Start to the supervisor's noticing.
    pub detected_after_s: f64,
    /// The newest tick whose state the supervisor had received, if any.
    pub last_tick_seen: Option<u64>,
}

/// A hello the supervisor refused because another process has that role in the run: the first hello of
/// each role is the run's peer, a later one from another pid never replaces it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RefusedHello {
    pub pid: u32,
    /// The role it claimed, as sent (1 plant, 2 controller).
    pub role: u32,
    /// Why, naming the process that has the role.
    pub reason: String,
}

/// One controller's part of a run: the run's first controller from Start, a replacement from the moment
/// the supervisor accepted its hello, each until it left or the run ended.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ControllerStretch {
    pub pid: u32,
    /// Its own description (its `PeerInfo`).
    pub description: String,
    /// Seconds from Start to the supervisor's accepting it (0 for the run's first controller).
    pub joined_after_s: f64,
    /// The newest state the supervisor had when it joined (None: before tick 0).
    pub joined_after_tick: Option<u64>,
    /// The first and last state it answered, and how many torques it published.
    pub first_tick: Option<u64>,
    pub last_tick: Option<u64>,
    pub torques: u64,
    /// Its compute time (took the state → published the torque), on its own clock.
    pub compute_ns: Percentiles,
    /// How it left (None: it stayed to the end of the run).
    pub left: Option<String>,
}

/// What the supervisor knows about the run before any sample arrives.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReportHead {
    pub run: String,
    pub mode: String,
    pub rate_hz: f64,
    pub period_ns: u64,
    pub ticks_expected: u64,
    pub ended_by: EndedBy,
    /// Empty when recording was off.
    pub mcap: String,
    /// Wall time from Start to the last state, s (lockstep throughput = ticks / wall_s).
    pub wall_s: f64,
    /// Peers whose process died during the run (detected through iceoryx2 node liveness).
    pub dead_peers: Vec<PeerDeath>,
    /// Hellos from processes that claimed a role another process had (the first [`REFUSALS_LISTED`]).
    #[serde(default)]
    pub refused_hellos: Vec<RefusedHello>,
    /// The plant's and the controller's own description of themselves (their `PeerInfo`).
    pub plant: String,
    pub controller: String,
    /// Every controller of the run in order: one, unless a controller left and another took its place.
    #[serde(default)]
    pub controllers: Vec<ControllerStretch>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MissCauses {
    /// The torque arrived after its deadline.
    pub torque_late: u64,
    /// No torque for the state when the plant needed it.
    pub torque_missing: u64,
    /// Late or missing because the plant published the state more than D/2 late (the OS's miss).
    pub plant_woke_late: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LateWakes {
    pub threshold_ns: u64,
    pub count: u64,
    /// The first [`TICKS_LISTED`] of them.
    pub ticks: Vec<u64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LoggerCounts {
    pub state: StreamCount,
    pub torque: StreamCount,
    pub tick: StreamCount,
    pub samples_lost: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// Which clocks the figures below are on (docs/timing.md, "Across hosts").
    #[serde(default)]
    pub clocks: Clocks,
    /// State publish → controller took it. One host only: across hosts it would subtract two clocks.
    pub transport_ns: Percentiles,
    /// Controller took the state → torque published, on the controller's clock.
    pub compute_ns: Percentiles,
    /// One host: state publish → torque publish. Cross-host: state publish → torque arrival at the plant,
    /// both on the plant's clock (the plant judges deadlines by arrival there).
    pub sense_to_actuate_ns: Percentiles,
    /// Cross-host only: sense-to-actuate − compute of the same tick, the link's share of the round trip.
    #[serde(default)]
    pub link_ns: Percentiles,
    pub logger: LoggerCounts,
    /// Each process's locked and resident memory and the run's shared memory, at the end of the run.
    pub memory: MemoryReport,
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
    /// The report as the supervisor prints it: one function per section, in this order.
    pub fn text(&self) -> String {
        let mut out = String::new();
        self.headline(&mut out);
        self.peers(&mut out);
        self.controllers(&mut out);
        self.refusals_and_violations(&mut out);
        self.control(&mut out);
        self.latency(&mut out);
        self.resources(&mut out);
        out
    }

    /// What ran, how far, its misses and its two peers.
    fn headline(&self, out: &mut String) {
        let h = &self.head;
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
            tick_list(&self.missed_ticks, self.deadline_misses)
        );
        let _ = writeln!(out, "  plant: {}", h.plant);
        let _ = writeln!(out, "  controller: {}", h.controller);
    }

    /// The peers that died, or handed over.
    fn peers(&self, out: &mut String) {
        let h = &self.head;
        // A controller that died and was replaced by one that stayed to the end is a handover, not the run's
        // failure (exit 0): its own headline.
        let handed_over =
            h.controllers.len() > 1 && h.controllers.last().is_some_and(|c| c.left.is_none());
        for death in &h.dead_peers {
            let after_tick = death
                .last_tick_seen
                .map_or("none".into(), |k| k.to_string());
            let _ = if handed_over && death.peer == Peer::Controller {
                writeln!(
                    out,
                    "  HANDED OVER: a controller died {:.3} s into the run, after tick {after_tick}, and the next \
                     took its place (the CONTROLLER lines)",
                    death.detected_after_s
                )
            } else {
                writeln!(
                    out,
                    "  DEAD PEER: the {} died {:.3} s into the run, after tick {after_tick}",
                    death.peer, death.detected_after_s
                )
            };
        }
    }

    /// One line per controller, when another took over.
    fn controllers(&self, out: &mut String) {
        let h = &self.head;
        if h.controllers.len() > 1 {
            for (i, c) in h.controllers.iter().enumerate() {
                let ticks = match (c.first_tick, c.last_tick) {
                    (Some(first), Some(last)) => format!("answered ticks {first}–{last}"),
                    _ => "answered no tick".to_owned(),
                };
                let joined = if i == 0 {
                    "from Start".to_owned()
                } else {
                    format!(
                        "joined {:.3} s into the run, after tick {}",
                        c.joined_after_s,
                        c.joined_after_tick.map_or("none".into(), |k| k.to_string())
                    )
                };
                let compute = if c.compute_ns.count == 0 {
                    String::new()
                } else {
                    format!(
                        ", compute p50 {} p99 {} max {} µs",
                        us(c.compute_ns.p50),
                        us(c.compute_ns.p99),
                        us(c.compute_ns.max)
                    )
                };
                let _ = writeln!(
                    out,
                    "  CONTROLLER {} (pid {}): {joined}; {ticks} ({} torques{compute}); {}: {}",
                    i + 1,
                    c.pid,
                    c.torques,
                    c.left.as_deref().unwrap_or("stayed to the end"),
                    c.description
                );
            }
        }
    }

    /// Hellos refused, and broken contracts.
    fn refusals_and_violations(&self, out: &mut String) {
        let h = &self.head;
        for refused in &h.refused_hellos {
            let _ = writeln!(
                out,
                "  REFUSED HELLO from pid {}: {}",
                refused.pid, refused.reason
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
    }

    /// How well it tracked, what the constrained MPC did, and safe mode.
    fn control(&self, out: &mut String) {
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
                tick_list(&m.fallback_ticks, m.fallbacks)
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
    }

    /// The latency table.
    fn latency(&self, out: &mut String) {
        let _ = writeln!(
            out,
            "  {:<22} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "latency (µs)", "min", "p50", "p90", "p99", "p99.9", "max", "count"
        );
        row(out, "wake-up (vs t_k)", &self.wake_latency_ns);
        row(out, "period deviation", &self.period_deviation_ns);
        match self.clocks {
            Clocks::OneHost => {
                row(out, "state transport", &self.transport_ns);
                row(out, "controller compute", &self.compute_ns);
                row(out, "sense-to-actuate", &self.sense_to_actuate_ns);
            }
            Clocks::CrossHost => {
                let _ = writeln!(
                    out,
                    "  cross-host: each figure on one clock (state transport needs two: not measured)"
                );
                row(out, "s2a (plant clock)", &self.sense_to_actuate_ns);
                row(out, "compute (ctrl clock)", &self.compute_ns);
                row(out, "link (s2a − compute)", &self.link_ns);
            }
        }
    }

    /// The logger, memory, wall time and the log's files.
    fn resources(&self, out: &mut String) {
        let h = &self.head;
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
            describe_memory(m.plant.as_ref()),
            describe_memory(m.controller.as_ref()),
            describe_memory(m.supervisor.as_ref()),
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
    }
}

/// " at ticks 3, 17–25, …": consecutive ticks as ranges, the first 20 ranges; nothing for no ticks.
fn tick_list(ticks: &[u64], total: u64) -> String {
    /// Stretches of consecutive ticks the line shows.
    const SHOWN: usize = 20;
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
        .take(SHOWN)
        .map(|&(from, to)| {
            if from == to {
                from.to_string()
            } else {
                format!("{from}–{to}")
            }
        })
        .collect();
    // Said when the line or the report's list stops short, so that a reader never takes it for all of them.
    let mut cut = Vec::new();
    if ranges.len() > SHOWN {
        cut.push(format!("the first {SHOWN} of {} stretches", ranges.len()));
    }
    // The report's list stops at TICKS_LISTED; a list shorter for another reason (solver stats lost on the
    // way) is said where that loss is.
    if ticks.len() >= TICKS_LISTED && (ticks.len() as u64) < total {
        cut.push(format!(
            "the report lists the first {} of {total} ticks",
            ticks.len()
        ));
    }
    let cut = if cut.is_empty() {
        String::new()
    } else {
        format!(", … ({})", cut.join("; "))
    };
    format!(" at ticks {}{cut}", shown.join(", "))
}

/// One process's memory, kB, from /proc/<pid>/status.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct ProcessMemory {
    pub pid: u32,
    /// Locked in RAM (mlockall): what a real-time process costs a small target.
    pub vm_lck_kb: u64,
    pub vm_rss_kb: u64,
    /// Peak resident set.
    pub vm_hwm_kb: u64,
}

/// The run's memory at its end.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct MemoryReport {
    pub plant: Option<ProcessMemory>,
    pub controller: Option<ProcessMemory>,
    pub supervisor: Option<ProcessMemory>,
    /// Apparent size of the /dev/shm files the three processes have mapped (the run's iceoryx2 segments).
    pub shm_kb: Option<u64>,
}

/// "12.3 MB locked, 14.1 MB resident", or "unknown".
fn describe_memory(m: Option<&ProcessMemory>) -> String {
    match m {
        Some(m) => format!(
            "{:.1} MB locked, {:.1} MB resident",
            m.vm_lck_kb as f64 / 1024.0,
            m.vm_rss_kb as f64 / 1024.0
        ),
        None => "unknown".to_owned(),
    }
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
        assert_eq!(
            tick_list(&[3, 7, 8, 9, 12, 13], 6),
            " at ticks 3, 7–9, 12–13"
        );
    }

    #[test]
    fn a_tick_list_cut_short_says_where_and_why() {
        let every_other: Vec<u64> = (0..30).map(|k| 2 * k).collect();
        let line = tick_list(&every_other, 30);
        assert!(line.starts_with(" at ticks 0, 2, 4,"), "{line}");
        assert!(
            line.ends_with(", 38, … (the first 20 of 30 stretches)"),
            "{line}"
        );
        let listed: Vec<u64> = (0..TICKS_LISTED as u64).collect();
        let capped = tick_list(&listed, 12_000);
        assert_eq!(
            capped,
            format!(
                " at ticks 0–{}, … (the report lists the first {TICKS_LISTED} of 12000 ticks)",
                TICKS_LISTED - 1
            )
        );
        assert_eq!(
            tick_list(&[5, 6, 7], 9),
            " at ticks 5–7",
            "a short list for another reason"
        );
    }

    #[test]
    fn no_ticks_list_nothing() {
        assert_eq!(tick_list(&[], 0), "");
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
