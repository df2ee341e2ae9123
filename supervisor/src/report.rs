//! The run's figures: every sample the logger saw goes through here once.

use armrt::cdr::TickTiming;
use armrt::protocol::TorqueOutcome;
use armrt::timing::{LatencyHistogram, Percentiles};
use serde::Serialize;
use std::fmt::Write as _;

/// Sequence accounting of one stream: gaps are samples the logger lost.
#[derive(Debug, Default, Clone, Copy, Serialize)]
pub struct StreamCount {
    pub received: u64,
    pub lost: u64,
    pub out_of_order: u64,
    #[serde(skip)]
    next: u64,
}

impl StreamCount {
    fn see(&mut self, seq: u64) {
        self.received += 1;
        if seq < self.next {
            self.out_of_order += 1;
            return;
        }
        self.lost += seq - self.next;
        self.next = seq + 1;
    }
}

#[derive(Default)]
pub struct RunStats {
    pub state: StreamCount,
    pub torque: StreamCount,
    pub tick: StreamCount,
    wake_latency: LatencyHistogram,
    sense_to_actuate: LatencyHistogram,
    missed_ticks: Vec<u64>,
    late: u64,
    missing: u64,
    pub last_tick: Option<u64>,
}

impl RunStats {
    pub fn on_state(&mut self, seq: u64) {
        self.state.see(seq);
    }

    pub fn on_torque(&mut self, seq: u64, state_stamp_ns: u64, stamp_ns: u64) {
        self.torque.see(seq);
        self.sense_to_actuate
            .record(stamp_ns.saturating_sub(state_stamp_ns));
    }

    pub fn on_tick(&mut self, t: &TickTiming) {
        self.tick.see(t.seq);
        self.last_tick = Some(t.seq);
        if t.nominal_ns != 0 {
            self.wake_latency.record(t.wake_latency_ns.max(0) as u64);
        }
        match t.outcome() {
            Some(TorqueOutcome::Late) => {
                self.late += 1;
                self.missed_ticks.push(t.seq - 1);
            }
            Some(TorqueOutcome::Missing) => {
                self.missing += 1;
                self.missed_ticks.push(t.seq - 1);
            }
            _ => {}
        }
    }

    pub fn report(&self, head: ReportHead) -> Report {
        Report {
            head,
            ticks_recorded: self.state.received,
            deadline_misses: self.late + self.missing,
            misses_by_cause: MissCauses {
                torque_late: self.late,
                torque_missing: self.missing,
            },
            missed_ticks: self.missed_ticks.clone(),
            wake_latency_ns: self.wake_latency.percentiles(),
            sense_to_actuate_ns: self.sense_to_actuate.percentiles(),
            logger: LoggerCounts {
                state: self.state,
                torque: self.torque,
                tick: self.tick,
                samples_lost: self.state.lost + self.torque.lost + self.tick.lost,
            },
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
    /// "completed", "signal" (Ctrl-C/SIGTERM) or "plant-stopped".
    pub ended_by: String,
    pub mcap: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct MissCauses {
    pub torque_late: u64,
    pub torque_missing: u64,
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
    pub misses_by_cause: MissCauses,
    /// States whose torque missed its deadline (the trajectory differs from the next tick on).
    pub missed_ticks: Vec<u64>,
    pub wake_latency_ns: Percentiles,
    pub sense_to_actuate_ns: Percentiles,
    pub logger: LoggerCounts,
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
        let shown: Vec<String> = self
            .missed_ticks
            .iter()
            .take(20)
            .map(u64::to_string)
            .collect();
        let more = if self.missed_ticks.len() > 20 {
            ", …"
        } else {
            ""
        };
        let _ = writeln!(
            out,
            "  deadline misses: {} (torque late {}, torque missing {}){}",
            self.deadline_misses,
            self.misses_by_cause.torque_late,
            self.misses_by_cause.torque_missing,
            if shown.is_empty() {
                String::new()
            } else {
                format!(" at ticks {}{more}", shown.join(", "))
            }
        );
        let _ = writeln!(
            out,
            "  {:<22} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "latency (µs)", "min", "p50", "p90", "p99", "p99.9", "max", "count"
        );
        row(&mut out, "wake-up (vs t_k)", &self.wake_latency_ns);
        row(&mut out, "sense-to-actuate", &self.sense_to_actuate_ns);
        let _ = writeln!(
            out,
            "  logger: {} states, {} torques, {} tick reports, {} samples lost",
            self.logger.state.received,
            self.logger.torque.received,
            self.logger.tick.received,
            self.logger.samples_lost
        );
        let _ = writeln!(out, "  log: {}", h.mcap);
        out
    }
}
