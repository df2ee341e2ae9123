//! Before the run: its plan, its log, and the changes and Start sent to the peers. A refusal here
//! releases the peers.

use super::{Peers, Plan, Session};
use crate::recorder::Recorder;
use crate::steering::Change;
use crate::Args;
use armrt::cli::Failure;
use armrt::protocol::{
    ControlCommand, CONTROL_SETPOINT, CONTROL_START, MODE_LOCKSTEP, PROTOCOL_VERSION,
};
use std::collections::BTreeMap;
use std::time::Duration;

/// Tick 0 is this far after Start: peers look for Start every 2 ms, so all are in their loops by then.
pub(super) const START_LEAD: Duration = Duration::from_millis(50);

impl Session {
    /// The run the options and the plant's hello ask for; a refusal releases the peers.
    pub(super) fn plan(&self, args: &Args, peers: &Peers) -> Result<Plan, Failure> {
        let period_ns = peers.plant.period_ns;
        let rate_hz = 1e9 / period_ns as f64;
        let ticks = (args.duration * 1e9 / period_ns as f64).round();
        if ticks < 1.0 {
            self.release_peers();
            return Err(Failure::bad_input(format!(
                "--duration {} s is shorter than one period of the plant ({} ns): the run would have no tick",
                args.duration, period_ns
            )));
        }
        let ticks = ticks as u64;
        if let Some(&(at, _)) = args
            .setpoints
            .iter()
            .find(|(at, _)| (at * rate_hz).round() >= ticks as f64)
        {
            self.release_peers();
            return Err(Failure::bad_input(format!(
                "--setpoint at {at} s falls on tick {} or later, after the run's last tick {}",
                ticks,
                ticks - 1
            )));
        }
        let mode = if peers.plant.mode == MODE_LOCKSTEP {
            "lockstep"
        } else {
            "realtime"
        };
        Ok(Plan {
            ticks,
            period_ns,
            rate_hz,
            mode,
        })
    }

    /// The log with the run's metadata (or a recorder that writes nothing, with `--no-record`).
    pub(super) fn open_log(
        &self,
        args: &Args,
        peers: &Peers,
        plan: &Plan,
    ) -> Result<Recorder, Failure> {
        if args.no_record {
            return Ok(Recorder::disabled(plan.period_ns));
        }
        let metadata = BTreeMap::from([
            ("run".to_owned(), self.run.clone()),
            ("mode".to_owned(), plan.mode.to_owned()),
            ("period_ns".to_owned(), plan.period_ns.to_string()),
            (
                "deadline_ns".to_owned(),
                peers.plant.deadline_ns.to_string(),
            ),
            ("ticks".to_owned(), plan.ticks.to_string()),
            ("plant_pid".to_owned(), peers.plant.pid.to_string()),
            (
                "controller_pid".to_owned(),
                peers.controller.pid.to_string(),
            ),
            ("protocol_version".to_owned(), PROTOCOL_VERSION.to_string()),
            ("plant".to_owned(), peers.plant_info.clone()),
            ("controller".to_owned(), peers.controller_info.clone()),
        ]);
        let mut metadata = metadata;
        if let Some(arm) = peers.plant_arm {
            let arm: Vec<String> = arm.iter().map(|v| v.to_string()).collect();
            metadata.insert("arm".to_owned(), arm.join(","));
        }
        let split = match args.split() {
            Ok(split) => split,
            Err(e) => {
                self.release_peers();
                return Err(e);
            }
        };
        let log_base = args.out.join(&self.run);
        Recorder::create(
            &log_base,
            plan.period_ns,
            metadata,
            split,
            args.chunking(peers.plant.mode == MODE_LOCKSTEP)?,
        )
        .map_err(|e| {
            self.release_peers();
            Failure::io(format!("{e}; the run was not started"))
        })
    }

    /// The setpoint and replayed changes first (the controller queues them by tick), then Start; returns
    /// tick 0's time.
    pub(super) fn start(
        &self,
        args: &Args,
        peers: &Peers,
        plan: &Plan,
        replayed: &[(u64, Change)],
    ) -> Result<u64, Failure> {
        for &(at, theta_d) in &args.setpoints {
            self.send_control(ControlCommand {
                kind: CONTROL_SETPOINT,
                theta_d,
                apply_at_seq: (at * plan.rate_hz).round() as u64,
                ..Default::default()
            })
            .inspect_err(|_| self.release_peers())?;
        }
        for (from_seq, change) in replayed {
            self.send_control(change.command(*from_seq))
                .inspect_err(|_| self.release_peers())?;
        }
        let start_at_ns = armrt::node::clock::monotonic_ns() + START_LEAD.as_nanos() as u64;
        // A peer on another host has a clock of its own: it starts the lead after Start arrives (a tick-0
        // time on this host's clock could be hours away on its).
        let remote = !args.remote.is_empty();
        self.send_control(ControlCommand {
            kind: CONTROL_START,
            ticks: plan.ticks,
            start_at_ns: if remote { 0 } else { start_at_ns },
            start_delay_us: START_LEAD.as_micros() as u32,
            ..Default::default()
        })
        .inspect_err(|_| self.release_peers())?;
        if !args.quiet {
            eprintln!(
                "armrt-supervisor: run {} started: {}, {} Hz, {} ticks (plant pid {}, controller pid {})",
                self.run, plan.mode, plan.rate_hz, plan.ticks, peers.plant.pid, peers.controller.pid
            );
        }
        Ok(start_at_ns)
    }
}
