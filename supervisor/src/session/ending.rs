//! The run's end: the peers measured and stopped, the report, the log closed.

use super::{Recorded, Run};
use crate::live::Live;
use crate::report::{EndedBy, Peer, Report, ReportHead};
use armrt::cli::Failure;
use armrt::protocol::{ControlCommand, CONTROL_STOP};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// With a remote peer, Stop is sent again this many times, this far apart.
const REMOTE_STOP_REPEATS: u32 = 10;
const REMOTE_STOP_EVERY: Duration = Duration::from_millis(50);

impl Run<'_> {
    /// Stops the peers (their memory measured first) and returns what the run left: the report, the log
    /// closed, and the failures so far with Stop's.
    pub(super) fn end(self, by: EndedBy, mut failures: Vec<Failure>) -> Recorded {
        // While the peers are still alive (they exit on Stop).
        let local = |peer: Peer, pid: u32| (!self.args.remote.contains(&peer)).then_some(pid);
        let memory = crate::memory::measure(
            local(Peer::Plant, self.peers.plant.pid),
            local(Peer::Controller, self.recording.controllers.hello.pid),
        );
        let stop_command = ControlCommand {
            kind: CONTROL_STOP,
            ..Default::default()
        };
        let mut stopped = self.session.send_control(stop_command);
        if !self.args.remote.is_empty() {
            // A link may not have carried Stop before this process and its publisher are gone (seen with
            // iceoryx2's tunnel under load): repeat it for a while; a peer takes the first and ignores the rest.
            for _ in 0..REMOTE_STOP_REPEATS {
                std::thread::sleep(REMOTE_STOP_EVERY);
                stopped = stopped.and(self.session.send_control(stop_command));
            }
        }
        if let Err(failure) = stopped {
            failures.push(Failure {
                message: format!("{failure}: the peers may not have had Stop"),
                ..failure
            });
        }
        let (report, log_failure, live) = self.outcome(by, memory);
        Recorded {
            report,
            log_failure,
            live,
            failures,
        }
    }

    /// The report, and the log closed with its summary (or the write failure that stopped it).
    fn outcome(
        self,
        by: EndedBy,
        memory: armrt::report::MemoryReport,
    ) -> (Report, Option<String>, Option<Live>) {
        let Run {
            session,
            args,
            peers,
            plan,
            mut recorder,
            recording: run,
            ..
        } = self;
        let live = recorder.take_live();
        let head = ReportHead {
            run: session.run.clone(),
            mode: plan.mode.to_owned(),
            rate_hz: plan.rate_hz,
            period_ns: plan.period_ns,
            ticks_expected: plan.ticks,
            ended_by: by,
            mcap: if args.no_record {
                String::new()
            } else {
                recorder
                    .files()
                    .first()
                    .map_or(String::new(), |p| p.display().to_string())
            },
            wall_s: wall_s(run.started, run.last_state_at),
            dead_peers: run.deaths,
            refused_hellos: run.refused.list,
            plant: peers.plant_info.clone(),
            controller: peers.controller_info.clone(),
            controllers: run.stats.stretches(run.controllers.stretches.clone()),
        };
        let mut report = run.stats.report(head, memory);
        let summary = BTreeMap::from([
            (
                "ticks_recorded".to_owned(),
                report.ticks_recorded.to_string(),
            ),
            (
                "deadline_misses".to_owned(),
                report.deadline_misses.to_string(),
            ),
            (
                "samples_lost".to_owned(),
                report.logger.samples_lost.to_string(),
            ),
            ("ended_by".to_owned(), by.to_string()),
        ]);
        report.mcap_files = recorder
            .files()
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        let log_failure = recorder.finish(summary).err();
        (report, log_failure, live)
    }
}

/// From Start to the last state (the run itself, without the wait for the last torque).
fn wall_s(started: Instant, last_state_at: Option<Instant>) -> f64 {
    last_state_at
        .unwrap_or_else(Instant::now)
        .duration_since(started)
        .as_secs_f64()
}
