//! One supervised run: handshake, Start, drain and record, Stop.

use crate::handover::Controllers;
use crate::live::{Live, STEER_TOPIC};
use crate::live_timing::LiveTiming;
use crate::recorder::Recorder;
use crate::report::{
    EndedBy, Peer, PeerDeath, RefusedHello, Report, ReportHead, RunStats, REFUSALS_LISTED,
};
use crate::steering::{self, Change};
use crate::Args;
use armrt::cdr::PeerEvent;
use armrt::cdr::TickTiming;
use armrt::cli::Failure;
use armrt::log::pairing::Pairing;
use armrt::protocol::{
    self, ControlCommand, ControllerStats, Hello, LoggerProgress, PeerInfo, StateSample,
    TickReport, TorqueSample, CAN_RETUNE, CONTROL_RESUME, CONTROL_SETPOINT, CONTROL_START,
    CONTROL_STOP, FLAG_LAST, LOCKSTEP_LOGGER_LEAD, LOGGER_BUFFER, MAX_SETPOINTS, MODE_LOCKSTEP,
    MODE_REALTIME, PROTOCOL_VERSION, ROLE_CONTROLLER, ROLE_PLANT, TOPIC_CONTROL,
    TOPIC_CONTROLLER_STATS, TOPIC_HELLO, TOPIC_INFO, TOPIC_LOGGED, TOPIC_STATE, TOPIC_TICK,
    TOPIC_TORQUE,
};
use iceoryx2::node::NodeView;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often the supervisor looks for dead peers: in /proc first, in iceoryx2's node list when /proc does
/// not show both alive.
const LIVENESS_EVERY: Duration = Duration::from_millis(100);

/// With both peers running as /proc shows them, the node list is read only this often: a peer whose node
/// is gone while its process runs on is no peer any more, and is found within about two of these.
const NODE_LIST_EVERY: Duration = Duration::from_secs(1);

/// A peer is reported dead only after this many reads of the node list in a row did not find it alive
/// (dead, missing, or its node unreadable): one read can miss a live node, whose details file iceoryx2
/// reads without retrying. A death is therefore seen within this many [`LIVENESS_EVERY`] periods.
const LIVENESS_MISSES: u32 = 2;

/// A Stop that releases the peers before Start is sent this many times (see `release_peers`).
const RELEASE_REPEATS: u32 = 5;

/// With a remote peer, Stop is sent again this many times, this far apart.
const REMOTE_STOP_REPEATS: u32 = 10;
const REMOTE_STOP_EVERY: Duration = Duration::from_millis(50);

/// How often the logger drains its queues; the queues hold [`LOGGER_BUFFER`] samples each.
const POLL: Duration = Duration::from_millis(1);

/// Tick 0 is this far after Start: peers look for Start every 2 ms, so all are in their loops by then.
const START_LEAD: Duration = Duration::from_millis(50);

/// After the last state, how long to wait for its torque and tick report before closing the log.
const LAST_TORQUE_GRACE: Duration = Duration::from_millis(500);

/// After a stop, how long to wait for the tick reports of the states already logged: the plant publishes a
/// tick's state and then its report, and Ctrl-C under run.sh stops the plant and the supervisor at once, so
/// the supervisor's last drain can fall between the two (a fresh-clone run of the suite saw it once).
const REPORT_GRACE: Duration = Duration::from_millis(500);

/// Realtime: a live change applies this far after the tick now due, so that it reaches the controller
/// before the state it applies from (a control command takes microseconds; the supervisor's loop polls
/// every millisecond).
const STEER_LEAD: Duration = Duration::from_millis(20);

/// Live requests decided (and logged) per second at most; beyond that a client that floods the steering
/// topic is answered with a refusal and counted, not logged, so it cannot grow the log without bound.
const STEER_PER_SECOND: u32 = 20;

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
    /// The controller says it applies gain changes ([`CAN_RETUNE`]).
    pub controller_retunes: bool,
    /// Hellos refused before Start: another process claimed a role these two have.
    pub refused: Refusals,
}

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

    /// Waits until both the plant and the controller have said hello; `None` on a signal. Whatever
    /// refuses the run here (a hello of another protocol version, role or run, no peer in time, a port
    /// that fails) releases the peers that came: Stop, instead of leaving them waiting for Start.
    pub fn await_peers(
        &mut self,
        timeout: Duration,
        stop: &AtomicBool,
    ) -> Result<Option<Peers>, Failure> {
        let heard = self.hear_peers(timeout, stop);
        if heard.is_err() {
            self.release_peers();
        }
        heard
    }

    fn hear_peers(
        &mut self,
        timeout: Duration,
        stop: &AtomicBool,
    ) -> Result<Option<Peers>, Failure> {
        let began = Instant::now();
        let (mut plant, mut controller): (Option<Hello>, Option<Hello>) = (None, None);
        let mut refused = Refusals::default();
        let (mut plant_info, mut controller_info) = (None, None);
        let (mut plant_arm, mut controller_retunes) = (None, false);
        // Hellos heard from the kept plant and controller.
        let mut hellos = [0u32; 2];
        let mut descriptions = |info_port: &Subscriber<ipc::Service, PeerInfo, ()>| {
            while let Some(sample) = info_port
                .receive()
                .map_err(|e| Failure::transport(format!("receiving peer descriptions: {e:?}")))?
            {
                let info = sample.payload();
                match info.role {
                    ROLE_PLANT => {
                        plant_info = Some(info.description());
                        plant_arm = info.arm();
                    }
                    ROLE_CONTROLLER => {
                        controller_info = Some(info.description());
                        controller_retunes = info.capabilities & CAN_RETUNE != 0;
                    }
                    _ => {}
                }
            }
            Ok::<[bool; 2], Failure>([plant_info.is_some(), controller_info.is_some()])
        };
        loop {
            // Descriptions first: a peer sends its description before each hello.
            descriptions(&self.info)?;
            while let Some(sample) = self
                .hello
                .receive()
                .map_err(|e| Failure::transport(format!("receiving hello: {e:?}")))?
            {
                let hello = *sample.payload();
                if hello.protocol_version != PROTOCOL_VERSION {
                    return Err(Failure::peer(format!(
                        "process {} speaks armrt protocol version {}, this supervisor version {PROTOCOL_VERSION}",
                        hello.pid, hello.protocol_version
                    )));
                }
                // The first hello of a role is the run's peer; another process's never replaces it.
                let slot = match hello.role {
                    ROLE_PLANT => &mut plant,
                    ROLE_CONTROLLER => &mut controller,
                    other => {
                        return Err(Failure::peer(format!(
                            "process {} introduced itself with unknown role {other}",
                            hello.pid
                        )))
                    }
                };
                match *slot {
                    None => *slot = Some(hello),
                    Some(first) if first.pid == hello.pid => *slot = Some(hello),
                    Some(first) => {
                        refused.refuse(&self.run, &hello, first.pid);
                    }
                }
                let role = usize::from(hello.role == ROLE_CONTROLLER);
                if slot.is_some_and(|kept| kept.pid == hello.pid) {
                    hellos[role] += 1;
                }
            }
            // A hello read above may have come after the descriptions were read: its own description,
            // sent before it, is queued now. Across hosts a description can also arrive after its hello (two
            // services, two paths through the link): a peer repeats both every 20 ms, so one that has said
            // hello three times without a description sends none.
            let described = descriptions(&self.info)?;
            let settled = (0..2).all(|role| described[role] || hellos[role] >= 3);
            if let (Some(plant), Some(controller), true) = (plant, controller, settled) {
                // What armrt-plant would refuse as bad input: a rate outside 0.1 Hz … 1 MHz, a deadline of 0
                // or longer than the period, a mode that is neither realtime nor lockstep.
                let announced = if !(1_000..=10_000_000_000).contains(&plant.period_ns) {
                    Some(format!("a tick period of {} ns", plant.period_ns))
                } else if plant.deadline_ns == 0 || plant.deadline_ns > plant.period_ns {
                    Some(format!(
                        "a deadline of {} ns for a period of {} ns",
                        plant.deadline_ns, plant.period_ns
                    ))
                } else if plant.mode != MODE_LOCKSTEP && plant.mode != MODE_REALTIME {
                    Some(format!("mode {}", plant.mode))
                } else {
                    None
                };
                if let Some(what) = announced {
                    return Err(Failure::peer(format!(
                        "the plant (pid {}) announced {what}: not a run docs/protocol.md allows",
                        plant.pid
                    )));
                }
                return Ok(Some(Peers {
                    plant,
                    controller,
                    plant_info: plant_info.unwrap_or_else(|| NOT_DESCRIBED.to_owned()),
                    controller_info: controller_info.unwrap_or_else(|| NOT_DESCRIBED.to_owned()),
                    plant_arm,
                    controller_retunes,
                    refused,
                }));
            }
            if stop.load(Ordering::SeqCst) {
                return Ok(None);
            }
            if began.elapsed() > timeout {
                let missing: Vec<&str> = [
                    ("plant (armrt-plant)", plant.is_none()),
                    ("controller (armrt-controller)", controller.is_none()),
                ]
                .into_iter()
                .filter_map(|(name, absent)| absent.then_some(name))
                .collect();
                return Err(Failure::peer(format!(
                    "no {} appeared for run {:?} within {:.1} s",
                    missing.join(" and no "),
                    self.run,
                    timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// What one read of iceoryx2's node list shows of the plant and the controller (in that order), or
    /// `None` if the list could not be read (which says nothing about them). A dead peer's stale resources
    /// are removed, so a restarted peer finds a clean run.
    fn sight_peers(&self, controller_pid: u32) -> Option<[Sighting; 2]> {
        let names = [
            format!("armrt-plant-{}", self.run),
            format!("armrt-controller-{}", self.run),
        ];
        // A controller that came to take the place of the run's one has the same node name: the run's
        // controller is the node of its pid (where iceoryx2 can tell the pid).
        let index_of = |view: &dyn NodeView| {
            let i = view
                .details()
                .as_ref()
                .and_then(|d| names.iter().position(|name| d.name().as_str() == name))?;
            let pid = view.id().pid::<ipc::Service>().ok().map(|p| p.value());
            let another = i == 1 && pid.is_some_and(|pid| pid as u32 != controller_pid);
            (!another).then_some(i)
        };
        // A node whose details cannot be read now (or that is not there) is missing from this read.
        let mut sighted = [Sighting::Missing; 2];
        let listed = Node::<ipc::Service>::list(Config::global_config(), |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(i) = index_of(&view) {
                        sighted[i] = Sighting::Alive;
                    }
                }
                NodeState::Dead(view) => {
                    if let Some(i) = index_of(&view) {
                        if sighted[i] != Sighting::Alive {
                            sighted[i] = Sighting::Dead;
                        }
                        let _ = view.try_remove_stale_resources();
                    }
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        listed.ok().map(|()| sighted)
    }

    /// Nothing has started: Stop releases the peers instead of leaving them waiting for Start. Sent a few
    /// times, 20 ms apart: iceoryx2 makes a connection it cannot make at once a warning, not an error, and a
    /// peer whose control subscriber was not connected at the first send would wait for its own timeout (a
    /// fresh-clone run of the suite saw it once). A peer takes the first Stop; the others are never read.
    fn release_peers(&self) {
        for repeat in 0..RELEASE_REPEATS {
            if repeat > 0 {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.send_control(ControlCommand {
                kind: CONTROL_STOP,
                ..Default::default()
            });
        }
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
        let mut run = Recording::new(args, peers, plan.ticks, start_at_ns);
        // The controller's queues already hold these: live changes count against the same bound.
        for &(at, theta_d) in &args.setpoints {
            run.queued(
                &Change::Setpoint(theta_d),
                (at * plan.rate_hz).round() as u64,
            );
        }
        for (from_seq, change) in &replayed {
            run.queued(change, *from_seq);
        }
        if let Some(path) = &args.steer_from {
            let source = format!("--steer-from {}", path.display());
            for (from_seq, change) in &replayed {
                if let Change::Setpoint(_) = change {
                    run.pairing.expect_change(*from_seq);
                }
                recorder
                    .steering(&change.record(Ok(*from_seq), &source), 0, 0)
                    .map_err(Failure::io)?;
            }
        }
        let mut failures = Vec::new();
        let ended_by = match self.run_loop(args, peers, &plan, &mut recorder, &mut run, stop) {
            Ok(ended_by) => {
                // Whatever arrived before Stop is part of the run.
                if let Err(failure) = self.final_drain(&mut recorder, &mut run) {
                    failures.push(failure);
                }
                ended_by
            }
            Err(failure) => {
                // The other ports may still work: what they hold is counted too.
                let _ = self.drain(&mut recorder, &mut run);
                failures.push(failure);
                EndedBy::Error
            }
        };
        // While the peers are still alive (they exit on Stop).
        let local = |peer: Peer, pid: u32| (!args.remote.contains(&peer)).then_some(pid);
        let memory = crate::memory::measure(
            local(Peer::Plant, peers.plant.pid),
            local(Peer::Controller, run.controllers.hello.pid),
        );
        let stop_command = ControlCommand {
            kind: CONTROL_STOP,
            ..Default::default()
        };
        let mut stopped = self.send_control(stop_command);
        if !args.remote.is_empty() {
            // A link may not have carried Stop before this process and its publisher are gone (seen with
            // iceoryx2's tunnel under load): repeat it for a while; a peer takes the first and ignores the rest.
            for _ in 0..REMOTE_STOP_REPEATS {
                std::thread::sleep(REMOTE_STOP_EVERY);
                stopped = stopped.and(self.send_control(stop_command));
            }
        }
        if let Err(failure) = stopped {
            failures.push(Failure {
                message: format!("{failure}: the peers may not have had Stop"),
                ..failure
            });
        }
        let ended = Ended {
            by: ended_by,
            recorder,
            run,
            memory,
        };
        let (report, log_failure, live) = self.outcome(args, peers, &plan, ended);
        Ok(Recorded {
            report,
            log_failure,
            live,
            failures,
        })
    }

    /// The run the options and the plant's hello ask for; a refusal releases the peers.
    fn plan(&self, args: &Args, peers: &Peers) -> Result<Plan, Failure> {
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
    fn open_log(&self, args: &Args, peers: &Peers, plan: &Plan) -> Result<Recorder, Failure> {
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

    /// `--steer-from`'s changes, checked against this run: inside it, gains only for a controller that
    /// takes them, no more than the controller can queue. A refusal releases the peers.
    fn replayed_changes(
        &self,
        args: &Args,
        peers: &Peers,
        plan: &Plan,
    ) -> Result<Vec<(u64, Change)>, Failure> {
        let Some(path) = &args.steer_from else {
            return Ok(Vec::new());
        };
        let refuse = |why: String| {
            self.release_peers();
            Failure::bad_input(format!("--steer-from {}: {why}", path.display()))
        };
        let changes = steering::from_log(path).map_err(&refuse)?;
        if let Some((at, _)) = changes.iter().find(|(at, _)| *at >= plan.ticks) {
            return Err(refuse(format!(
                "a change applies from tick {at}, after this run's last tick {}",
                plan.ticks - 1
            )));
        }
        let gains = changes
            .iter()
            .filter(|(_, c)| matches!(c, Change::Gains { .. }))
            .count();
        if gains > 0 && !peers.controller_retunes {
            return Err(refuse(format!(
                "it changes the gains {gains} times, and this controller takes no gain changes"
            )));
        }
        if gains > MAX_SETPOINTS || changes.len() - gains + args.setpoints.len() > MAX_SETPOINTS {
            return Err(refuse(format!(
                "more changes than the {MAX_SETPOINTS} of each kind a controller queues"
            )));
        }
        Ok(changes)
    }

    /// The setpoint and replayed changes first (the controller queues them by tick), then Start; returns
    /// tick 0's time.
    fn start(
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

    /// Drains and records until the run ends, and says how it ended.
    fn run_loop(
        &self,
        args: &Args,
        peers: &Peers,
        plan: &Plan,
        recorder: &mut Recorder,
        run: &mut Recording,
        stop: &AtomicBool,
    ) -> Result<EndedBy, Failure> {
        let mut last_progress = Instant::now();
        let peer_timeout = Duration::from_secs_f64(args.peer_timeout);
        let mut status = StatusLine::new(!args.quiet);
        let mut last_liveness = Instant::now();
        let last_tick = plan.ticks - 1;
        let ended_by = loop {
            self.steer(args, peers, plan, recorder, run)?;
            if let Some(summary) = run.live_timing.due(&run.stats, run.started) {
                recorder
                    .timing(&summary, armrt::node::clock::monotonic_ns())
                    .map_err(Failure::io)?;
            }
            if last_liveness.elapsed() >= LIVENESS_EVERY {
                last_liveness = Instant::now();
                if self.watch_peers(args, peers.plant.pid, recorder, run, args.on_peer_death)? {
                    break EndedBy::PeerDied;
                }
                self.hellos_during_run(args, peers, recorder, run)?;
            }
            let progressed = self.drain(recorder, run)?;
            if let Some(at) = args.inject_transport_failure {
                if run.drain.newest_state_seq.is_some_and(|k| k >= at) {
                    return Err(Failure::transport(format!(
                        "receiving states: a failure injected after tick {at} (--inject-transport-failure)"
                    )));
                }
            }
            if peers.plant.mode == MODE_LOCKSTEP && progressed {
                run.progress_sent = self.report_progress(&run.drain)?;
            }
            recorder.flush_if_due().map_err(Failure::io)?;
            status.maybe_show(|| {
                let elapsed = run.started.elapsed().as_secs_f64();
                run.stats.status(plan.ticks, plan.period_ns, elapsed)
            });
            if progressed {
                last_progress = Instant::now();
            }
            let drain = &run.drain;
            if drain.last_state_seen && run.last_state_at.is_none() {
                run.last_state_at = Some(Instant::now());
            }
            if let Some(at) = run.last_state_at {
                // A plant may publish the last tick report after the last state (the Python plant does).
                let answered = drain.last_torque_seq == Some(last_tick);
                // A controller that sends ControllerStats sends them for the last torque too.
                let stats_done = drain.last_stats_seq.is_none_or(|seq| seq == last_tick);
                if (answered && drain.last_tick_seen && stats_done)
                    || at.elapsed() > LAST_TORQUE_GRACE
                {
                    break EndedBy::Completed;
                }
            }
            if stop.load(Ordering::SeqCst) {
                break EndedBy::Signal;
            }
            if last_progress.elapsed() > peer_timeout {
                break EndedBy::PlantStopped;
            }
            std::thread::sleep(POLL);
        };
        status.finish();
        if run.steer_flooded > 0 {
            eprintln!(
                "armrt-supervisor: {} live requests refused without a log record: more than {STEER_PER_SECOND} a second",
                run.steer_flooded
            );
        }
        Ok(ended_by)
    }

    /// Notes peers that died since the last look (and says so at once); true if the run must end: the
    /// plant died, or any peer under `--on-peer-death end`.
    fn watch_peers(
        &self,
        args: &Args,
        plant_pid: u32,
        recorder: &mut Recorder,
        run: &mut Recording,
        on_death: OnPeerDeath,
    ) -> Result<bool, Failure> {
        // The node list costs about 1 240 allocations a read (iceoryx2 0.10); read on every look, ten a
        // second, it was nearly all of the supervisor's allocations. Both peers running on this host as
        // /proc shows them is the common case: the list is then read once a second. Anything else (a
        // process gone, a zombie, a pid of another namespace, a peer on another host, a list that last
        // missed a peer) is decided by the list on every look, as before.
        let local = args.remote.is_empty() && run.controllers.present;
        let controller_pid = run.controllers.hello.pid;
        let list_due = run.node_list_read_at.elapsed() >= NODE_LIST_EVERY;
        let read = if local && !list_due && run.processes.both_alive(plant_pid, controller_pid) {
            Some([Sighting::Alive; 2])
        } else {
            let read = self.sight_peers(controller_pid);
            run.node_list_read_at = Instant::now();
            if local && read == Some([Sighting::Alive; 2]) {
                run.processes.confirm(plant_pid, controller_pid);
            } else {
                // Until a read finds both alive again, every look reads the list (two in a row decide).
                run.processes = Processes::default();
            }
            read
        };
        let mut gone: Vec<(Peer, &str)> = run
            .liveness
            .after(read)
            .into_iter()
            .map(|(peer, seen_dead)| {
                let how = if seen_dead {
                    "died (its iceoryx2 node is dead; its stale resources were removed)"
                } else {
                    "is gone (its iceoryx2 node disappeared: the process ended without the supervisor's Stop)"
                };
                (peer, how)
            })
            .collect();
        // A peer on another host has no node here: it lives while its samples come.
        gone.retain(|(peer, _)| !args.remote.contains(peer));
        let silent = Duration::from_secs_f64(args.remote_timeout);
        let last_heard = |at: Option<Instant>| at.unwrap_or(run.started).elapsed() > silent;
        let ended = run.drain.last_state_seen;
        if !ended && args.remote.contains(&Peer::Controller) && last_heard(run.drain.torque_at) {
            gone.push((
                Peer::Controller,
                "on another host, stopped answering (no torque over the link for --remote-timeout)",
            ));
        }
        if !ended && args.remote.contains(&Peer::Plant) && last_heard(run.drain.state_at) {
            gone.push((
                Peer::Plant,
                "on another host, stopped publishing (no state over the link for --remote-timeout)",
            ));
        }
        for (peer, how) in gone {
            let noticed = match peer {
                Peer::Plant => run.deaths.iter().any(|d| d.peer == peer),
                // A controller can leave more than once: each one that was answering.
                Peer::Controller => !run.controllers.present,
            };
            if noticed {
                continue;
            }
            let death = PeerDeath {
                peer,
                detected_after_s: run.started.elapsed().as_secs_f64(),
                last_tick_seen: run.drain.newest_state_seq,
            };
            eprintln!(
                "armrt-supervisor: the {peer} of run {} {how}, {:.3} s into the run, after tick {}",
                self.run,
                death.detected_after_s,
                death
                    .last_tick_seen
                    .map_or("none".into(), |k| k.to_string())
            );
            run.deaths.push(death);
            if peer == Peer::Controller {
                run.controllers.left(how);
                let event = PeerEvent {
                    after_tick: run.drain.newest_state_seq.unwrap_or(0),
                    event: "leave".into(),
                    role: "controller".into(),
                    pid: run.controllers.hello.pid,
                    description: run.controllers.description.clone(),
                    reason: format!("it {how}"),
                };
                recorder
                    .peer_event(&event, armrt::node::clock::monotonic_ns())
                    .map_err(Failure::io)?;
            }
        }
        let plant_dead = run.deaths.iter().any(|d| d.peer == Peer::Plant);
        Ok(plant_dead || (!run.deaths.is_empty() && on_death == OnPeerDeath::End))
    }

    /// Hellos that came after Start: the run's own peers repeating theirs are nothing; a controller after
    /// the run's controller left takes its place; any other process claiming a role is refused (said,
    /// reported and logged), the run goes on with its peers.
    fn hellos_during_run(
        &self,
        args: &Args,
        peers: &Peers,
        recorder: &mut Recorder,
        run: &mut Recording,
    ) -> Result<(), Failure> {
        // One read of the node list per look, however many hellos are queued.
        let mut sighted: Option<Option<[Sighting; 2]>> = None;
        while let Ok(Some(sample)) = self.hello.receive() {
            let hello = *sample.payload();
            let refused = match hello.role {
                ROLE_PLANT if hello.pid == peers.plant.pid => continue,
                ROLE_PLANT => run.refused.refuse(&self.run, &hello, peers.plant.pid),
                ROLE_CONTROLLER if hello.pid == run.controllers.hello.pid => continue,
                ROLE_CONTROLLER if run.controllers.present => {
                    // Its predecessor may have just died, unnoticed yet: only a controller seen alive now
                    // keeps the role against it (the newcomer repeats its hello until it is noticed).
                    let alive = sighted
                        .get_or_insert_with(|| self.sight_peers(run.controllers.hello.pid))
                        .is_none_or(|sighted| sighted[1] == Sighting::Alive);
                    if !alive {
                        continue;
                    }
                    run.refused
                        .refuse(&self.run, &hello, run.controllers.hello.pid)
                }
                ROLE_CONTROLLER if args.remote.contains(&Peer::Controller) => run.refused.add(
                    &self.run,
                    &hello,
                    "a controller on another host is not replaced during the run".into(),
                ),
                ROLE_CONTROLLER if hello.protocol_version != PROTOCOL_VERSION => {
                    run.refused.add(
                        &self.run,
                        &hello,
                        format!(
                            "it speaks armrt protocol version {}, this supervisor version {PROTOCOL_VERSION}",
                            hello.protocol_version
                        ),
                    )
                }
                ROLE_CONTROLLER => {
                    self.join(peers, recorder, run, hello)?;
                    continue;
                }
                _ => run.refused.refuse_role(&self.run, &hello),
            };
            if let Some(reason) = refused {
                let event = PeerEvent {
                    after_tick: run.drain.newest_state_seq.unwrap_or(0),
                    event: "refused".into(),
                    role: if hello.role == ROLE_PLANT {
                        "plant"
                    } else {
                        "controller"
                    }
                    .into(),
                    pid: hello.pid,
                    description: String::new(),
                    reason,
                };
                recorder
                    .peer_event(&event, armrt::node::clock::monotonic_ns())
                    .map_err(Failure::io)?;
            }
        }
        Ok(())
    }

    /// A controller takes the place of the one that left: it is sent the changes its predecessor held and
    /// Start; a lockstep plant, waiting for the torque of its newest state, publishes that state again.
    fn join(
        &self,
        peers: &Peers,
        recorder: &mut Recorder,
        run: &mut Recording,
        hello: Hello,
    ) -> Result<(), Failure> {
        // The predecessor's torques first: the newcomer numbers its own from 0 again.
        self.drain(recorder, run)?;
        let (description, retunes) = self.newest_controller_info()?;
        let newest = run.drain.newest_state_seq;
        let changes = run
            .controllers
            .for_replacement(newest.unwrap_or(0), retunes);
        for (from_seq, change) in &changes {
            self.send_control(change.command(*from_seq))?;
        }
        run.stats.controller_joined();
        let lockstep = peers.plant.mode == MODE_LOCKSTEP;
        self.send_control(ControlCommand {
            kind: CONTROL_START,
            ticks: run.ticks,
            start_at_ns: armrt::node::clock::monotonic_ns() + START_LEAD.as_nanos() as u64,
            start_delay_us: START_LEAD.as_micros() as u32,
            ..Default::default()
        })?;
        if lockstep && newest.is_some() {
            run.resumed = newest;
            self.send_control(ControlCommand {
                kind: CONTROL_RESUME,
                ..Default::default()
            })?;
        }
        let note = if run.controllers.gains_changed() && !retunes {
            "it takes no gain changes: it answers with its own gains, not the run's".to_owned()
        } else {
            String::new()
        };
        let after_s = run.started.elapsed().as_secs_f64();
        run.controllers
            .joined(hello, description.clone(), retunes, after_s, newest);
        run.liveness.forget(Peer::Controller);
        let after = newest.map_or("before tick 0".into(), |k| format!("after tick {k}"));
        eprintln!(
            "armrt-supervisor: controller pid {} joined run {} {after} ({} changes sent{}{}): {description}",
            hello.pid,
            self.run,
            changes.len(),
            if note.is_empty() { "" } else { "; " },
            note
        );
        let event = PeerEvent {
            after_tick: newest.unwrap_or(0),
            event: "join".into(),
            role: "controller".into(),
            pid: hello.pid,
            description,
            reason: note,
        };
        recorder
            .peer_event(&event, armrt::node::clock::monotonic_ns())
            .map_err(Failure::io)
    }

    /// The newest controller description on the info topic (a peer sends one before each hello).
    fn newest_controller_info(&self) -> Result<(String, bool), Failure> {
        let mut newest = None;
        while let Some(sample) = self
            .info
            .receive()
            .map_err(|e| Failure::transport(format!("receiving peer descriptions: {e:?}")))?
        {
            let info = sample.payload();
            if info.role == ROLE_CONTROLLER {
                newest = Some((info.description(), info.capabilities & CAN_RETUNE != 0));
            }
        }
        Ok(newest.unwrap_or_else(|| (NOT_DESCRIBED.to_owned(), false)))
    }

    /// The report, and the log closed with its summary (or the write failure that stopped it).
    fn outcome(
        &self,
        args: &Args,
        peers: &Peers,
        plan: &Plan,
        ended: Ended,
    ) -> (Report, Option<String>, Option<Live>) {
        let Ended {
            by,
            mut recorder,
            run,
            memory,
        } = ended;
        let live = recorder.take_live();
        let head = ReportHead {
            run: self.run.clone(),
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

    /// Decides on every change the live view's clients sent since the last look: an accepted one goes to
    /// the controller with the tick it applies from; each is logged and answered.
    fn steer(
        &self,
        args: &Args,
        peers: &Peers,
        plan: &Plan,
        recorder: &mut Recorder,
        run: &mut Recording,
    ) -> Result<(), Failure> {
        let requests: Vec<_> = match recorder.live() {
            Some(live) => live.requests().collect(),
            None => return Ok(()),
        };
        for request in requests {
            if run.steer_window.elapsed() >= Duration::from_secs(1) {
                run.steer_window = Instant::now();
                run.steer_in_window = 0;
            }
            if run.steer_in_window >= STEER_PER_SECOND {
                run.steer_flooded += 1;
                request.answer(
                    false,
                    &format!("refused: more than {STEER_PER_SECOND} changes a second (not logged)"),
                );
                continue;
            }
            run.steer_in_window += 1;
            let source = request.source();
            let newest = run.drain.last_state_seq.unwrap_or(0);
            let decided = if request.topic != STEER_TOPIC {
                Err(format!(
                    "armrt takes changes on {STEER_TOPIC} only, not on {}",
                    request.topic
                ))
            } else {
                steering::parse(&request.payload)
            };
            let change = match decided {
                Ok(change) => change,
                Err(reason) => {
                    let record = steering::refused_message(&reason, &source);
                    recorder
                        .steering(&record, newest, armrt::node::clock::monotonic_ns())
                        .map_err(Failure::io)?;
                    self.say(args, &format!("{source}: refused: {reason}"));
                    request.answer(false, &format!("refused: {reason}"));
                    continue;
                }
            };
            let outcome = self.schedule(&change, peers, plan, run);
            let record = change.record(outcome.as_ref().copied().map_err(String::as_str), &source);
            match &outcome {
                Ok(from_seq) => {
                    self.send_control(change.command(*from_seq))?;
                    if let Change::Setpoint(_) = change {
                        run.pairing.expect_change(*from_seq);
                    }
                    let message = format!(
                        "accepted: {} from tick {from_seq} (t = {:.3} s)",
                        change.describe(),
                        *from_seq as f64 / plan.rate_hz
                    );
                    self.say(args, &format!("{source}: {message}"));
                    request.answer(true, &message);
                }
                Err(reason) => {
                    self.say(args, &format!("{source}: refused: {reason}"));
                    request.answer(false, &format!("refused: {reason}"));
                }
            }
            recorder
                .steering(&record, newest, armrt::node::clock::monotonic_ns())
                .map_err(Failure::io)?;
        }
        Ok(())
    }

    /// The tick a valid change applies from, or why it cannot apply. Realtime: [`STEER_LEAD`] after the
    /// tick now due by the clock. Lockstep: the first state the plant may not publish before the log's
    /// next progress report, which the supervisor sends only after this command.
    fn schedule(
        &self,
        change: &Change,
        peers: &Peers,
        plan: &Plan,
        run: &mut Recording,
    ) -> Result<u64, String> {
        if let Change::Gains { .. } = change {
            if !run.controllers.retunes {
                return Err(format!(
                    "this controller takes no gain changes ({})",
                    run.controllers.description
                ));
            }
        }
        let from_seq = if peers.plant.mode == MODE_LOCKSTEP {
            run.progress_sent.saturating_add(LOCKSTEP_LOGGER_LEAD)
        } else {
            let due =
                armrt::node::clock::monotonic_ns().saturating_sub(run.start_at_ns) / plan.period_ns;
            due + (STEER_LEAD.as_nanos() as u64)
                .div_ceil(plan.period_ns)
                .max(1)
        };
        if from_seq >= plan.ticks {
            return Err(format!(
                "the run ends at tick {} before the change could apply (tick {from_seq})",
                plan.ticks - 1
            ));
        }
        let newest = run.drain.last_state_seq.unwrap_or(0);
        let pending = run
            .pending
            .entry(std::mem::discriminant(change))
            .or_default();
        pending.retain(|&at| at > newest);
        if pending.len() >= MAX_SETPOINTS {
            return Err(format!(
                "{MAX_SETPOINTS} changes of this kind are still to apply: the controller queues no more"
            ));
        }
        run.queued(change, from_seq);
        Ok(from_seq)
    }

    fn say(&self, args: &Args, line: &str) {
        if !args.quiet {
            eprintln!("armrt-supervisor: {line}");
        }
    }

    /// Lockstep flow control: the ticks whose state, tick report and torque are all in the log; returns
    /// the count it sent.
    fn report_progress(&self, drain: &Drain) -> Result<u64, Failure> {
        let logged = [
            drain.last_state_seq,
            drain.last_tick_seq,
            drain.last_torque_seq,
        ]
        .into_iter()
        .map(|seq| seq.map_or(0, |k| k.saturating_add(1)))
        .min()
        .unwrap_or(0);
        protocol::send(
            &self.logged,
            LoggerProgress {
                ticks_logged: logged,
            },
        )
        .map_err(|e| Failure::transport(format!("publishing the logger's progress: {e:?}")))?;
        Ok(logged)
    }

    /// The last drain: also waits (at most [`REPORT_GRACE`]) for the tick report of the newest state, so
    /// that a log never ends on a state without its report because the stop came between the two.
    fn final_drain(&self, recorder: &mut Recorder, run: &mut Recording) -> Result<(), Failure> {
        let began = Instant::now();
        loop {
            self.drain(recorder, run)?;
            let drain = &run.drain;
            let report_pending = drain
                .newest_state_seq
                .is_some_and(|state| drain.last_tick_seq.is_none_or(|tick| tick < state));
            if !report_pending || began.elapsed() > REPORT_GRACE {
                return Ok(());
            }
            std::thread::sleep(POLL);
        }
    }

    /// Moves everything queued into the log and the statistics; true if anything arrived. A sample
    /// numbered past the run's last tick is counted as a contract violation and nothing else: it is not
    /// logged, paired, or taken as progress or as the end of the run.
    fn drain(&self, recorder: &mut Recorder, run: &mut Recording) -> Result<bool, Failure> {
        let (stats, drain, pairing) = (&mut run.stats, &mut run.drain, &mut run.pairing);
        let live_timing = &mut run.live_timing;
        let in_run = |seq: u64| seq < run.ticks;
        let mut progressed = false;
        let rx = |what: &str, e: iceoryx2::port::ReceiveError| {
            Failure::transport(format!("receiving {what}: {e:?}"))
        };
        let now = armrt::node::clock::monotonic_ns;
        while let Some(sample) = self
            .controller_stats
            .receive()
            .map_err(|e| rx("controller stats", e))?
        {
            stats.on_controller_stats(sample.payload());
            if !in_run(sample.payload().seq) {
                continue;
            }
            drain.last_stats_seq = Some(sample.payload().seq);
            recorder.mpc(sample.payload(), now()).map_err(Failure::io)?;
        }
        while let Some(sample) = self.tick.receive().map_err(|e| rx("tick reports", e))? {
            let report = sample.payload();
            stats.on_tick(report, now());
            if !in_run(report.seq) {
                continue;
            }
            progressed = true;
            drain.last_tick_seen |= report.flags & FLAG_LAST != 0;
            drain.last_tick_seq = Some(report.seq);
            let timing = TickTiming::from_report(report, stats.remote.any());
            live_timing.on_tick(&timing);
            recorder.tick(&timing).map_err(Failure::io)?;
        }
        let resumed = &mut run.resumed;
        while let Some(sample) = self.state.receive().map_err(|e| rx("states", e))? {
            let state = *sample.payload();
            if *resumed == Some(state.seq) && drain.last_state_seq == Some(state.seq) {
                // Published again for a new controller (CONTROL_RESUME): logged already.
                *resumed = None;
                continue;
            }
            stats.on_state(&state, now());
            if !in_run(state.seq) {
                continue;
            }
            progressed = true;
            recorder.state(&state).map_err(Failure::io)?;
            if let Some((error, stamp_ns)) = pairing.state(&state) {
                stats.on_error(&error.error);
                recorder.error(&error, stamp_ns).map_err(Failure::io)?;
            }
            drain.last_state_seen |= state.flags & FLAG_LAST != 0;
            drain.state_at = Some(Instant::now());
            drain.last_state_seq = Some(state.seq);
            drain.newest_state_seq = drain.newest_state_seq.max(Some(state.seq));
        }
        while let Some(sample) = self.torque.receive().map_err(|e| rx("torques", e))? {
            let torque = *sample.payload();
            stats.on_torque(&torque, now());
            if !in_run(torque.seq) {
                continue;
            }
            progressed = true;
            live_timing.on_torque(&torque);
            let (change, error) = pairing.torque(&torque);
            if let Some(setpoint) = change {
                recorder
                    .setpoint(&setpoint, torque.stamp_ns)
                    .map_err(Failure::io)?;
            }
            recorder.torque(&torque).map_err(Failure::io)?;
            if let Some(error) = error {
                stats.on_error(&error.error);
                recorder
                    .error(&error, torque.stamp_ns)
                    .map_err(Failure::io)?;
            }
            drain.last_torque_seq = Some(torque.seq);
            drain.torque_at = Some(Instant::now());
        }
        Ok(progressed)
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

/// Hellos refused because their role was another process's, one entry per process and role.
#[derive(Default)]
pub struct Refusals {
    list: Vec<RefusedHello>,
}

impl Refusals {
    /// `hello` claims a role that process `kept` has: said once, and listed; the reason if it is new.
    fn refuse(&mut self, run: &str, hello: &Hello, kept: u32) -> Option<String> {
        let role = if hello.role == ROLE_PLANT {
            "plant"
        } else {
            "controller"
        };
        self.add(
            run,
            hello,
            format!("it said it is the {role} of run {run}, whose {role} is pid {kept} (kept)"),
        )
    }

    /// After Start: a hello of a role the protocol does not have.
    fn refuse_role(&mut self, run: &str, hello: &Hello) -> Option<String> {
        let reason = format!(
            "it said it has role {} in run {run}, which has a plant (1) and a controller (2)",
            hello.role
        );
        self.add(run, hello, reason)
    }

    /// The reason, if this process and role were not refused before (and the list is not full).
    fn add(&mut self, run: &str, hello: &Hello, reason: String) -> Option<String> {
        let known = self
            .list
            .iter()
            .any(|r| r.pid == hello.pid && r.role == hello.role);
        if known || self.list.len() >= REFUSALS_LISTED {
            return None;
        }
        eprintln!(
            "armrt-supervisor: refused a hello from pid {} in run {run}: {reason}",
            hello.pid
        );
        self.list.push(RefusedHello {
            pid: hello.pid,
            role: hello.role,
            reason: reason.clone(),
        });
        Some(reason)
    }
}

/// What one read of iceoryx2's node list showed of a peer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sighting {
    Alive,
    /// Its node is there and dead: the process ended without cleaning up (SIGKILL).
    Dead,
    /// Not there, or not readable in this read.
    Missing,
}

/// The peers' processes as /proc shows them, as the node list last saw them alive: each pid with the start
/// time it had then, so that a pid the kernel gave to another process does not pass for the peer, and a
/// process whose node the list never found (a wrong node name) is never taken for alive by its pid alone.
#[derive(Debug, Default)]
struct Processes {
    /// (pid, start time in clock ticks since boot) of the plant and the controller.
    known: [Option<(u32, u64)>; 2],
}

impl Processes {
    /// Both peers still run as the processes the node list last saw alive.
    fn both_alive(&self, plant_pid: u32, controller_pid: u32) -> bool {
        same_process(plant_pid, self.known[0]) && same_process(controller_pid, self.known[1])
    }

    /// The node list has just seen both alive: their processes, for the reads /proc can spare.
    fn confirm(&mut self, plant_pid: u32, controller_pid: u32) {
        self.known = [running(plant_pid), running(controller_pid)];
    }
}

/// (pid, start time) of process `pid` if it runs (any state but zombie or dead).
fn running(pid: u32) -> Option<(u32, u64)> {
    let (state, start) = proc_stat(pid)?;
    (!matches!(state, b'Z' | b'X' | b'x')).then_some((pid, start))
}

fn same_process(pid: u32, known: Option<(u32, u64)>) -> bool {
    known.is_some_and(|known| running(pid) == Some(known))
}

/// (state, start time) from /proc/PID/stat: the fields after the command name, which is in parentheses
/// and may hold spaces and parentheses itself.
fn proc_stat(pid: u32) -> Option<(u8, u64)> {
    if pid == 0 {
        return None;
    }
    let stat = std::fs::read(format!("/proc/{pid}/stat")).ok()?;
    let after = stat.iter().rposition(|&b| b == b')')?;
    let mut fields = stat[after + 1..]
        .split(|b| b.is_ascii_whitespace())
        .filter(|f| !f.is_empty());
    let state = *fields.next()?.first()?;
    // Field 22 (starttime); the state is field 3.
    let start = std::str::from_utf8(fields.nth(18)?).ok()?.parse().ok()?;
    Some((state, start))
}

/// Each peer's reads in a row that did not find it alive.
#[derive(Debug, Default)]
struct Liveness {
    misses: [u32; 2],
    /// Whether one of those reads saw its node dead (then cleaned up: the next read misses it).
    seen_dead: [bool; 2],
}

impl Liveness {
    /// A new process has the role: the reads before it say nothing about it.
    fn forget(&mut self, peer: Peer) {
        let i = usize::from(peer == Peer::Controller);
        (self.misses[i], self.seen_dead[i]) = (0, false);
    }

    /// The peers (plant, controller) that this read, with the ones before it, shows dead: not alive in
    /// [`LIVENESS_MISSES`] reads in a row, and whether one of them saw the node dead. A read that failed
    /// (`None`) says nothing either way.
    fn after(&mut self, read: Option<[Sighting; 2]>) -> Vec<(Peer, bool)> {
        let Some(sighted) = read else {
            return Vec::new();
        };
        let mut gone = Vec::new();
        for (i, peer) in [Peer::Plant, Peer::Controller].into_iter().enumerate() {
            if sighted[i] == Sighting::Alive {
                self.misses[i] = 0;
                self.seen_dead[i] = false;
                continue;
            }
            self.misses[i] = self.misses[i].saturating_add(1);
            self.seen_dead[i] |= sighted[i] == Sighting::Dead;
            if self.misses[i] >= LIVENESS_MISSES {
                gone.push((peer, self.seen_dead[i]));
            }
        }
        gone
    }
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

/// A run that has ended: how, and what it left.
struct Ended {
    by: EndedBy,
    recorder: Recorder,
    run: Recording,
    memory: armrt::report::MemoryReport,
}

/// The live status: one updating line on a terminal, a plain line per second otherwise (stderr).
struct StatusLine {
    enabled: bool,
    terminal: bool,
    last: Option<Instant>,
    shown: bool,
}

impl StatusLine {
    fn new(enabled: bool) -> Self {
        use std::io::IsTerminal;
        Self {
            enabled,
            terminal: std::io::stderr().is_terminal(),
            last: None,
            shown: false,
        }
    }

    fn maybe_show(&mut self, line: impl FnOnce() -> String) {
        let every = if self.terminal {
            Duration::from_millis(250)
        } else {
            Duration::from_secs(1)
        };
        if !self.enabled || self.last.is_some_and(|t| t.elapsed() < every) {
            return;
        }
        if self.last.is_none() {
            // First call: start the clock, show nothing yet.
            self.last = Some(Instant::now());
            return;
        }
        self.last = Some(Instant::now());
        if self.terminal {
            eprint!("\r{}\x1b[K", line());
        } else {
            eprintln!("armrt-supervisor: {}", line());
        }
        self.shown = true;
    }

    fn finish(&self) {
        if self.enabled && self.terminal && self.shown {
            eprintln!();
        }
    }
}

/// From Start to the last state (the run itself, without the wait for the last torque).
fn wall_s(started: Instant, last_state_at: Option<Instant>) -> f64 {
    last_state_at
        .unwrap_or_else(Instant::now)
        .duration_since(started)
        .as_secs_f64()
}

/// What the supervisor does when a peer dies mid-run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnPeerDeath {
    /// Keep recording (a dead controller leaves the plant braking in safe mode); exit status 3 at the end.
    Continue,
    /// End the run at once; exit status 3.
    End,
}

/// What the drain loop has seen so far that decides when the run is over.
#[derive(Default)]
struct Drain {
    /// When the newest state and torque arrived (a remote peer's liveness).
    state_at: Option<Instant>,
    torque_at: Option<Instant>,
    last_state_seen: bool,
    last_tick_seen: bool,
    last_torque_seq: Option<u64>,
    last_state_seq: Option<u64>,
    /// The highest tick whose state arrived (the dead-peer report's "after tick").
    newest_state_seq: Option<u64>,
    last_tick_seq: Option<u64>,
    /// `seq` of the newest ControllerStats (constrained law only).
    last_stats_seq: Option<u64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALIVE: Option<[Sighting; 2]> = Some([Sighting::Alive; 2]);
    const PLANT_MISSING: Option<[Sighting; 2]> = Some([Sighting::Missing, Sighting::Alive]);

    #[test]
    fn a_process_the_node_list_saw_alive_is_alive_while_it_runs() {
        let me = std::process::id();
        let mut processes = Processes::default();
        assert!(
            !processes.both_alive(me, me),
            "before any read of the node list"
        );
        processes.confirm(me, me);
        assert!(processes.both_alive(me, me));
        assert!(
            !processes.both_alive(me, 0),
            "another pid than the one confirmed"
        );
    }

    #[test]
    fn a_zombie_an_unknown_pid_and_pid_0_do_not_run() {
        let mut child = std::process::Command::new("true")
            .spawn()
            .expect("spawn true");
        let pid = child.id();
        // Not reaped yet: a zombie, which kill(pid, 0) would still find.
        let waited = std::time::Instant::now();
        while proc_stat(pid).is_some_and(|(state, _)| state != b'Z') {
            assert!(
                waited.elapsed() < Duration::from_secs(10),
                "true never exited"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(running(pid), None);
        child.wait().expect("reap");
        assert_eq!(running(pid), None);
        assert_eq!(running(0), None);
    }

    #[test]
    fn a_pid_with_another_start_time_is_another_process() {
        let me = std::process::id();
        let (_, start) = running(me).expect("this process runs");
        assert!(same_process(me, Some((me, start))));
        assert!(!same_process(me, Some((me, start + 1))));
    }

    #[test]
    fn a_peer_missing_from_one_read_is_not_dead() {
        let mut liveness = Liveness::default();
        assert!(liveness.after(PLANT_MISSING).is_empty());
        assert!(liveness.after(ALIVE).is_empty());
        assert!(liveness.after(PLANT_MISSING).is_empty());
    }

    #[test]
    fn a_peer_missing_from_two_reads_in_a_row_is_dead_and_how_is_kept() {
        let mut liveness = Liveness::default();
        let dead = Some([Sighting::Dead, Sighting::Alive]);
        assert!(liveness.after(dead).is_empty());
        // Its stale resources were removed after the first read: the second misses it.
        assert_eq!(liveness.after(PLANT_MISSING), vec![(Peer::Plant, true)]);
    }

    #[test]
    fn a_node_list_that_cannot_be_read_says_nothing_either_way() {
        let mut liveness = Liveness::default();
        assert!(liveness.after(PLANT_MISSING).is_empty());
        assert!(liveness.after(None).is_empty());
        assert_eq!(liveness.after(PLANT_MISSING), vec![(Peer::Plant, false)]);
    }
}
