//! The live timing summary: once a second of the run, the timing so far and over the last second, on
//! `/armrt/timing` (live and in the log), so a viewer plots it while the run goes on.

use crate::report::RunStats;
use armrt::cdr::{TickTiming, TimingSummary};
use armrt::protocol::TorqueSample;
use armrt::report::timing::LatencyHistogram;
use std::time::{Duration, Instant};

/// How often a summary is written.
pub const EVERY: Duration = Duration::from_secs(1);

/// The last second's figures; the totals come from the run's statistics.
pub struct LiveTiming {
    wake: LatencyHistogram,
    s2a: LatencyHistogram,
    misses: u64,
    ticks: u64,
    newest_seq: Option<u64>,
    window_start: Instant,
    /// A peer on another host: sense-to-actuate comes from the plant's tick reports (one clock), not
    /// from the torques' stamps.
    cross_host: bool,
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

impl LiveTiming {
    pub fn new(cross_host: bool) -> Self {
        Self {
            cross_host,
            wake: LatencyHistogram::new(),
            s2a: LatencyHistogram::new(),
            misses: 0,
            ticks: 0,
            newest_seq: None,
            window_start: Instant::now(),
        }
    }

    pub fn on_tick(&mut self, t: &TickTiming) {
        let on_arrival = t.flags & armrt::protocol::FLAG_TORQUE_ARRIVAL != 0;
        if self.cross_host && on_arrival && t.sense_to_actuate_ns >= 0 {
            self.s2a.record(t.sense_to_actuate_ns as u64);
        }
        if t.nominal_ns != 0 {
            self.wake.record(t.wake_latency_ns.max(0) as u64);
        }
        self.misses += u64::from(t.outcome().is_some_and(|o| o.is_miss()));
        self.ticks += 1;
        self.newest_seq = Some(self.newest_seq.map_or(t.seq, |s| s.max(t.seq)));
    }

    /// Sense-to-actuate of one torque, as the report counts it (torque stamp − state stamp).
    pub fn on_torque(&mut self, t: &TorqueSample) {
        if self.cross_host {
            return;
        }
        self.s2a.record(t.stamp_ns.saturating_sub(t.state_stamp_ns));
    }

    /// The summary, once [`EVERY`] has passed since the last one (and a tick arrived); the window
    /// starts again.
    pub fn due(&mut self, stats: &RunStats, started: Instant) -> Option<TimingSummary> {
        let window = self.window_start.elapsed();
        let seq = self.newest_seq?;
        if window < EVERY {
            return None;
        }
        let (wake, s2a, [late, missing, plant_late], samples_lost) = stats.so_far();
        let (last_wake, last_s2a) = (self.wake.percentiles(), self.s2a.percentiles());
        let summary = TimingSummary {
            seq,
            elapsed_s: started.elapsed().as_secs_f64(),
            ticks: stats.tick.received,
            ticks_per_s: self.ticks as f64 / window.as_secs_f64(),
            wake_p50_us: us(wake.p50),
            wake_p99_us: us(wake.p99),
            wake_max_us: us(wake.max),
            s2a_p50_us: us(s2a.p50),
            s2a_p99_us: us(s2a.p99),
            s2a_max_us: us(s2a.max),
            last_wake_p50_us: us(last_wake.p50),
            last_wake_p99_us: us(last_wake.p99),
            last_wake_max_us: us(last_wake.max),
            last_s2a_p50_us: us(last_s2a.p50),
            last_s2a_p99_us: us(last_s2a.p99),
            last_s2a_max_us: us(last_s2a.max),
            misses: late + missing + plant_late,
            torque_late: late,
            torque_missing: missing,
            plant_late,
            last_misses: self.misses,
            samples_lost,
        };
        self.wake.reset();
        self.s2a.reset();
        self.misses = 0;
        self.ticks = 0;
        self.window_start = Instant::now();
        Some(summary)
    }
}
