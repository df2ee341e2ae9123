//! One supervised run: handshake, Start, drain and record, Stop.
//!
//! [`Session`] holds the supervisor's ports; [`Run`] what one run holds from Start on, and its phases are
//! its methods, one file each: the handshake before it ([`handshake`]), the start ([`start`]), the loop that
//! records it ([`run_loop`]) with the drain of the peers' samples ([`drain`]), the look for dead peers
//! ([`liveness`]), the hellos and controllers that come during the run ([`join`]), the changes sent to the
//! controller ([`changes`]), and the end: Stop and the report ([`ending`]).

mod changes;
mod drain;
mod ending;
mod handshake;
mod join;
mod liveness;
mod run_loop;
mod start;

use crate::handover::Controllers;
use crate::live::Live;
use crate::live_timing::LiveTiming;
use crate::recorder::Recorder;
use crate::report::{EndedBy, Peer, PeerDeath, Report, RunStats};
use crate::steering::Change;
use crate::Args;
use armrt::cli::Failure;
use armrt::log::pairing::Pairing;
use armrt::protocol::{
    self, ControlCommand, ControllerStats, Hello, LoggerProgress, PeerInfo, StateSample,
    TickReport, TorqueSample, LOGGER_BUFFER, TOPIC_CONTROL, TOPIC_CONTROLLER_STATS, TOPIC_HELLO,
    TOPIC_INFO, TOPIC_LOGGED, TOPIC_STATE, TOPIC_TICK, TOPIC_TORQUE,
};
use drain::Drain;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use join::Refusals;
use liveness::{Liveness, Processes};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// How often the logger drains its queues; the queues hold [`LOGGER_BUFFER`] samples each.
const POLL: Duration = Duration::from_millis(1);

pub struct Session {
    run: String,
    _node: Node<ipc::Service>,
    hello: Subscriber<ipc::Service, Hello, ()>,
    info: Subscriber<ipc::Service, PeerInfo, ()>,
    control: Publisher<ipc::Service, ControlCommand, ()>,
    /// Lockstep: tells the plant how far the log has got (its flow control).
    logged: Publisher<ipc::Service, LoggerProgress, ()>,
    state: Subscriber<ipc::Service, StateSample, ()>,
    torque: Subscriber<ipc::Service, TorqueSample, ()>,
    tick: Subscriber<ipc::Service, TickReport, ()>,
    /// Only the newest matters: each one holds the totals so far.
    controller_stats: Subscriber<ipc::Service, ControllerStats, ()>,
}

/// The two peers, as they introduced themselves.
pub struct Peers {
    pub plant: Hello,
    pub controller: Hello,
    /// Their self-descriptions ("not described" if a peer sends no `PeerInfo`).
    pub plant_info: String,
    pub controller_info: String,
    /// The plant's arm (l1, l2, m1, m2), if it described one.
    pub plant_arm: Option<[f64; 4]>,
    /// The controller says it applies gain changes ([`CAN_RETUNE`](protocol::CAN_RETUNE)).
    pub controller_retunes: bool,
    /// Hellos refused before Start: another process claimed a role these two have.
    pub refused: Refusals,
}

/// A peer's description when it sent none.
const NOT_DESCRIBED: &str = "(not described: the process sent no armrt.PeerInfo)";

impl Session {
    pub fn open(run: &str) -> Result<Self, protocol::Error> {
        let node = protocol::node("supervisor", run)?;
        protocol::claim_role(&node, "supervisor", run)?;
        Ok(Self {
            run: run.to_owned(),
            hello: protocol::subscriber(&node, run, TOPIC_HELLO, 64)?,
            info: protocol::subscriber(&node, run, TOPIC_INFO, 64)?,
            control: protocol::publisher(&node, run, TOPIC_CONTROL)?,
            logged: protocol::publisher(&node, run, TOPIC_LOGGED)?,
            state: protocol::subscriber(&node, run, TOPIC_STATE, LOGGER_BUFFER)?,
            torque: protocol::subscriber(&node, run, TOPIC_TORQUE, LOGGER_BUFFER)?,
            tick: protocol::subscriber(&node, run, TOPIC_TICK, LOGGER_BUFFER)?,
            controller_stats: protocol::subscriber(
                &node,
                run,
                TOPIC_CONTROLLER_STATS,
                LOGGER_BUFFER,
            )?,
            _node: node,
        })
    }

    fn send_control(&self, cmd: ControlCommand) -> Result<(), Failure> {
        protocol::send(&self.control, cmd)
            .map_err(|e| Failure::transport(format!("sending control command: {e:?}")))
    }

    /// Starts the run, records it until it ends, stops the peers and returns the report with what else
    /// ended or spoiled the run. A failure before Start is an error (the peers released); once the run has
    /// started, a failure of the supervisor's own ports ends it but not its report: the peers are stopped
    /// and the report holds everything counted so far.
    pub fn record(
        &mut self,
        args: &Args,
        peers: &Peers,
        live: Option<Live>,
        stop: &AtomicBool,
    ) -> Result<Recorded, Failure> {
        let plan = self.plan(args, peers)?;
        let mut recorder = self.open_log(args, peers, &plan)?;
        if let Some(live) = live {
            recorder.attach_live(live);
        }
        if let Some(arm) = peers.plant_arm {
            recorder.describe_arm(armrt::math::urdf::ArmGeometry::from_array(arm));
        }
        let replayed = self.replayed_changes(args, peers, &plan)?;
        let start_at_ns = self.start(args, peers, &plan, &replayed)?;
        let recording = Recording::new(args, peers, plan.ticks, start_at_ns);
        let mut run = Run {
            session: self,
            args,
            peers,
            plan,
            recorder,
            recording,
            stop,
        };
        run.hold_sent_changes(&replayed)?;
        let mut failures = Vec::new();
        let ended_by = match run.run_loop() {
            Ok(ended_by) => {
                // Whatever arrived before Stop is part of the run.
                if let Err(failure) = run.final_drain() {
                    failures.push(failure);
                }
                ended_by
            }
            Err(failure) => {
                // The other ports may still work: what they hold is counted too.
                let _ = run.drain();
                failures.push(failure);
                EndedBy::Error
            }
        };
        Ok(run.end(ended_by, failures))
    }
}

/// What [`Session::record`] leaves: the report, the write failure that stopped recording if there was
/// one (the run itself went on), the live view (the caller ends it once the report is out), and the
/// failures of the supervisor's own ports that ended the run or kept Stop from the peers.
pub struct Recorded {
    pub report: Report,
    pub log_failure: Option<String>,
    pub live: Option<Live>,
    pub failures: Vec<Failure>,
}

/// One run from Start on: what its phases share, each a method of it.
struct Run<'s> {
    /// The supervisor's ports, and the run's name.
    session: &'s Session,
    args: &'s Args,
    peers: &'s Peers,
    plan: Plan,
    recorder: Recorder,
    recording: Recording,
    /// Set by a signal: the run ends.
    stop: &'s AtomicBool,
}

/// The run the options and the plant ask for.
struct Plan {
    ticks: u64,
    period_ns: u64,
    rate_hz: f64,
    mode: &'static str,
}

/// Everything one run accumulates while it is recorded.
struct Recording {
    /// The ticks Start asked for: samples numbered 0 … ticks − 1 are the run's.
    ticks: u64,
    stats: RunStats,
    drain: Drain,
    pairing: Pairing,
    deaths: Vec<PeerDeath>,
    liveness: Liveness,
    processes: Processes,
    /// When the node list was last read by the look for dead peers.
    node_list_read_at: Instant,
    refused: Refusals,
    started: Instant,
    last_state_at: Option<Instant>,
    live_timing: LiveTiming,
    /// Tick 0's time (CLOCK_MONOTONIC, ns): realtime steering counts ticks from it.
    start_at_ns: u64,
    /// Lockstep: the last progress sent to the plant.
    progress_sent: u64,
    /// Ticks of the accepted changes not yet reached, per kind (the controller's queues are bounded).
    pending: std::collections::HashMap<std::mem::Discriminant<Change>, Vec<u64>>,
    /// Live requests decided in the current second, since when, and those refused unlogged beyond it.
    steer_in_window: u32,
    steer_window: Instant,
    steer_flooded: u64,
    /// The controller answering now, every controller of the run so far, and what they were sent.
    controllers: Controllers,
    /// Lockstep: the state the plant was asked to publish again for a new controller; the repeat is not
    /// logged twice.
    resumed: Option<u64>,
}

impl Recording {
    /// A change the controller holds from now until state `at`.
    fn queued(&mut self, change: &Change, at: u64) {
        self.controllers
            .sent(at, *change, self.drain.newest_state_seq);
        self.pending
            .entry(std::mem::discriminant(change))
            .or_default()
            .push(at);
    }

    fn new(args: &Args, peers: &Peers, ticks: u64, start_at_ns: u64) -> Self {
        let remote = crate::report::Remote {
            plant: args.remote.contains(&Peer::Plant),
            controller: args.remote.contains(&Peer::Controller),
        };
        let rate_hz = 1e9 / peers.plant.period_ns as f64;
        let changes: Vec<u64> = args
            .setpoints
            .iter()
            .map(|&(at, _)| (at * rate_hz).round() as u64)
            .collect();
        Self {
            ticks,
            stats: RunStats::new(
                peers.plant.period_ns,
                peers.plant.deadline_ns,
                ticks,
                remote,
            ),
            drain: Drain::default(),
            pairing: Pairing::new(changes),
            deaths: Vec::new(),
            liveness: Liveness::default(),
            processes: Processes::default(),
            node_list_read_at: Instant::now(),
            refused: Refusals {
                list: peers.refused.list.clone(),
            },
            started: Instant::now(),
            last_state_at: None,
            live_timing: LiveTiming::new(remote.any()),
            start_at_ns,
            progress_sent: 0,
            pending: Default::default(),
            steer_in_window: 0,
            steer_window: Instant::now(),
            steer_flooded: 0,
            controllers: Controllers::new(
                peers.controller,
                peers.controller_info.clone(),
                peers.controller_retunes,
            ),
            resumed: None,
        }
    }
}

/// What the supervisor does when a peer dies mid-run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnPeerDeath {
    /// Keep recording (a dead controller leaves the plant braking in safe mode); exit status 3 at the end.
    Continue,
    /// End the run at once; exit status 3.
    End,
}
