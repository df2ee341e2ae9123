//! One supervised run: handshake, Start, drain and record, Stop.

use crate::recorder::Recorder;
use crate::report::{Report, ReportHead, RunStats};
use crate::Args;
use armrt::cdr::{JointError, Setpoint, TickTiming};
use armrt::cli::Failure;
use armrt::protocol::{
    self, ControlCommand, ControllerStats, Hello, LoggerProgress, PeerInfo, StateSample,
    TickReport, TorqueSample, CONTROL_SETPOINT, CONTROL_START, CONTROL_STOP, FLAG_LAST,
    LOGGER_BUFFER, MODE_LOCKSTEP, MODE_REALTIME, PROTOCOL_VERSION, ROLE_CONTROLLER, ROLE_PLANT,
    TOPIC_CONTROL, TOPIC_CONTROLLER_STATS, TOPIC_HELLO, TOPIC_INFO, TOPIC_LOGGED, TOPIC_STATE,
    TOPIC_TICK, TOPIC_TORQUE,
};
use iceoryx2::node::NodeView;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often the supervisor looks for dead peers in iceoryx2's node list.
const LIVENESS_EVERY: Duration = Duration::from_millis(100);

/// How often the logger drains its queues; the queues hold [`LOGGER_BUFFER`] samples each.
const POLL: Duration = Duration::from_millis(1);

/// Tick 0 is this far after Start: peers look for Start every 2 ms, so all are in their loops by then.
const START_LEAD: Duration = Duration::from_millis(50);

/// After the last state, how long to wait for its torque and tick report before closing the log.
const LAST_TORQUE_GRACE: Duration = Duration::from_millis(500);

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
}

const NOT_DESCRIBED: &str = "(not described: the process sent no armrt.PeerInfo)";

impl Session {
    pub fn open(run: &str) -> Result<Self, protocol::Error> {
        let node = protocol::node("supervisor", run)?;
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

    /// Waits until both the plant and the controller have said hello; `None` on a signal.
    pub fn await_peers(
        &mut self,
        timeout: Duration,
        stop: &AtomicBool,
    ) -> Result<Option<Peers>, Failure> {
        let began = Instant::now();
        let (mut plant, mut controller) = (None, None);
        let (mut plant_info, mut controller_info) = (None, None);
        loop {
            // Descriptions first: a peer sends its description before each hello.
            while let Some(sample) = self
                .info
                .receive()
                .map_err(|e| Failure::transport(format!("receiving peer descriptions: {e:?}")))?
            {
                let info = sample.payload();
                match info.role {
                    ROLE_PLANT => plant_info = Some(info.description()),
                    ROLE_CONTROLLER => controller_info = Some(info.description()),
                    _ => {}
                }
            }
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
                match hello.role {
                    ROLE_PLANT => plant = Some(hello),
                    ROLE_CONTROLLER => controller = Some(hello),
                    other => {
                        return Err(Failure::peer(format!(
                            "process {} introduced itself with unknown role {other}",
                            hello.pid
                        )))
                    }
                }
            }
            if let (Some(plant), Some(controller)) = (plant, controller) {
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
                    self.release_peers();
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

    /// Peers of this run whose process died without cleaning up (SIGKILL): their nodes are `Dead` in
    /// iceoryx2's node list. Their stale resources are removed, so a restarted peer finds a clean run.
    fn dead_peers(&self) -> Vec<(&'static str, &'static str)> {
        let plant = format!("armrt-plant-{}", self.run);
        let controller = format!("armrt-controller-{}", self.run);
        let role_of = |name: &str| {
            (name == plant)
                .then_some("plant")
                .or((name == controller).then_some("controller"))
        };
        let (mut alive, mut dead) = (Vec::new(), Vec::new());
        let listed = Node::<ipc::Service>::list(Config::global_config(), |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(role) = view
                        .details()
                        .as_ref()
                        .and_then(|d| role_of(d.name().as_str()))
                    {
                        alive.push(role);
                    }
                }
                NodeState::Dead(view) => {
                    if let Some(role) = view
                        .details()
                        .as_ref()
                        .and_then(|d| role_of(d.name().as_str()))
                    {
                        dead.push(role);
                        let _ = view.try_remove_stale_resources();
                    }
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        if listed.is_err() {
            return Vec::new();
        }
        // A peer stays alive until the supervisor's Stop, so a node that is gone means its process ended:
        // dead (SIGKILL), or dead and already cleaned up by another process's new node.
        ["plant", "controller"]
            .into_iter()
            .filter(|role| !alive.contains(role))
            .map(|role| {
                let how = if dead.contains(&role) {
                    "died (its iceoryx2 node is dead; its stale resources were removed)"
                } else {
                    "is gone (its iceoryx2 node disappeared: the process ended without the supervisor's Stop)"
                };
                (role, how)
            })
            .collect()
    }

    /// Nothing has started: Stop releases the peers instead of leaving them waiting for Start.
    fn release_peers(&self) {
        let _ = self.send_control(ControlCommand {
            kind: CONTROL_STOP,
            ..Default::default()
        });
    }

    fn send_control(&self, cmd: ControlCommand) -> Result<(), Failure> {
        protocol::send(&self.control, cmd)
            .map_err(|e| Failure::transport(format!("sending control command: {e:?}")))
    }

    /// Starts the run, records it until it ends, stops the peers and returns the report, and the write
    /// failure that stopped recording, if there was one (the run itself went on).
    pub fn record(
        &mut self,
        args: &Args,
        peers: &Peers,
        stop: &AtomicBool,
    ) -> Result<(Report, Option<String>), Failure> {
        let period_ns = peers.plant.period_ns;
        let rate_hz = 1e9 / period_ns as f64;
        let ticks = (args.duration * 1e9 / period_ns as f64).round();
        if ticks < 1.0 {
            // Nothing has started: release the peers instead of leaving them waiting for Start.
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
        let log_base = args.out.join(&self.run);
        let metadata = BTreeMap::from([
            ("run".to_owned(), self.run.clone()),
            ("mode".to_owned(), mode.to_owned()),
            ("period_ns".to_owned(), period_ns.to_string()),
            (
                "deadline_ns".to_owned(),
                peers.plant.deadline_ns.to_string(),
            ),
            ("ticks".to_owned(), ticks.to_string()),
            ("plant_pid".to_owned(), peers.plant.pid.to_string()),
            (
                "controller_pid".to_owned(),
                peers.controller.pid.to_string(),
            ),
            ("protocol_version".to_owned(), PROTOCOL_VERSION.to_string()),
            ("plant".to_owned(), peers.plant_info.clone()),
            ("controller".to_owned(), peers.controller_info.clone()),
        ]);
        let recorder = if args.no_record {
            Ok(Recorder::disabled(period_ns))
        } else {
            Recorder::create(&log_base, period_ns, metadata, args.split()?)
        };
        let mut recorder = match recorder {
            Ok(r) => r,
            Err(e) => {
                self.release_peers();
                return Err(Failure::io(format!("{e}; the run was not started")));
            }
        };

        for &(at, theta_d) in &args.setpoints {
            self.send_control(ControlCommand {
                kind: CONTROL_SETPOINT,
                theta_d,
                apply_at_seq: (at * rate_hz).round() as u64,
                ..Default::default()
            })?;
        }
        self.send_control(ControlCommand {
            kind: CONTROL_START,
            ticks,
            start_at_ns: armrt::timing::monotonic_ns() + START_LEAD.as_nanos() as u64,
            ..Default::default()
        })?;
        if !args.quiet {
            eprintln!(
                "armrt-supervisor: run {} started: {mode}, {rate_hz} Hz, {ticks} ticks (plant pid {}, controller pid {})",
                self.run, peers.plant.pid, peers.controller.pid
            );
        }

        let mut stats = RunStats::new(period_ns, peers.plant.deadline_ns);
        let started = Instant::now();
        let mut drain = Drain::default();
        let mut last_progress = Instant::now();
        let mut last_state_at: Option<Instant> = None;
        let peer_timeout = Duration::from_secs_f64(args.peer_timeout);
        let mut status = StatusLine::new(!args.quiet);
        let mut last_liveness = Instant::now();
        let mut deaths: Vec<PeerDeath> = Vec::new();
        let ended_by = loop {
            if last_liveness.elapsed() >= LIVENESS_EVERY {
                last_liveness = Instant::now();
                for (role, how) in self.dead_peers() {
                    if deaths.iter().any(|d| d.peer == role) {
                        continue;
                    }
                    let death = PeerDeath {
                        peer: role,
                        detected_after_s: started.elapsed().as_secs_f64(),
                        last_tick_seen: stats.state.received.checked_sub(1),
                    };
                    eprintln!(
                        "armrt-supervisor: the {role} of run {} {how}, {:.3} s into the run, after tick {}",
                        self.run,
                        death.detected_after_s,
                        death.last_tick_seen.map_or("none".into(), |k| k.to_string())
                    );
                    deaths.push(death);
                }
                let plant_dead = deaths.iter().any(|d| d.peer == "plant");
                if plant_dead || (!deaths.is_empty() && args.on_peer_death == OnPeerDeath::End) {
                    break "peer-died";
                }
            }
            let progressed = self.drain(&mut recorder, &mut stats, &mut drain)?;
            if peers.plant.mode == MODE_LOCKSTEP && progressed {
                self.report_progress(&drain)?;
            }
            recorder.flush_if_due().map_err(Failure::io)?;
            status.maybe_show(|| stats.status(ticks, period_ns, started.elapsed().as_secs_f64()));
            if progressed {
                last_progress = Instant::now();
            }
            if drain.last_state_seen && last_state_at.is_none() {
                last_state_at = Some(Instant::now());
            }
            if let Some(at) = last_state_at {
                // A plant may publish the last tick report after the last state (the Python plant does).
                let answered = drain.last_torque_seq == Some(ticks - 1);
                // A controller that sends ControllerStats sends them for the last torque too.
                let stats_done = drain.last_stats_seq.is_none_or(|seq| seq == ticks - 1);
                if (answered && drain.last_tick_seen && stats_done)
                    || at.elapsed() > LAST_TORQUE_GRACE
                {
                    break "completed";
                }
            }
            if stop.load(Ordering::SeqCst) {
                break "signal";
            }
            if last_progress.elapsed() > peer_timeout {
                break "plant-stopped";
            }
            std::thread::sleep(POLL);
        };
        status.finish();
        // Whatever arrived before Stop is part of the run.
        self.drain(&mut recorder, &mut stats, &mut drain)?;
        // While the peers are still alive (they exit on Stop).
        let memory = crate::memory::MemoryReport::measure(peers.plant.pid, peers.controller.pid);
        self.send_control(ControlCommand {
            kind: CONTROL_STOP,
            ..Default::default()
        })?;

        let head = ReportHead {
            run: self.run.clone(),
            mode: mode.to_owned(),
            rate_hz,
            period_ns,
            ticks_expected: ticks,
            ended_by: ended_by.to_owned(),
            mcap: if args.no_record {
                String::new()
            } else {
                recorder
                    .files()
                    .first()
                    .map_or(String::new(), |p| p.display().to_string())
            },
            wall_s: wall_s(started, last_state_at),
            dead_peers: deaths
                .iter()
                .map(|d| {
                    serde_json::json!({
                        "peer": d.peer,
                        "detected_after_s": d.detected_after_s,
                        "last_tick_seen": d.last_tick_seen,
                    })
                })
                .collect(),
            plant: peers.plant_info.clone(),
            controller: peers.controller_info.clone(),
        };
        let mut report = stats.report(head, memory);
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
            ("ended_by".to_owned(), ended_by.to_owned()),
        ]);
        report.mcap_files = recorder
            .files()
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        let log_failure = recorder.finish(summary).err();
        Ok((report, log_failure))
    }

    /// Lockstep flow control: the ticks whose state, tick report and torque are all in the log.
    fn report_progress(&self, drain: &Drain) -> Result<(), Failure> {
        let logged = [
            drain.last_state_seq,
            drain.last_tick_seq,
            drain.last_torque_seq,
        ]
        .into_iter()
        .map(|seq| seq.map_or(0, |k| k + 1))
        .min()
        .unwrap_or(0);
        protocol::send(
            &self.logged,
            LoggerProgress {
                ticks_logged: logged,
            },
        )
        .map_err(|e| Failure::transport(format!("publishing the logger's progress: {e:?}")))
    }

    /// Moves everything queued into the log and the statistics; true if anything arrived.
    fn drain(
        &self,
        recorder: &mut Recorder,
        stats: &mut RunStats,
        drain: &mut Drain,
    ) -> Result<bool, Failure> {
        let mut progressed = false;
        let rx = |what: &str, e: iceoryx2::port::ReceiveError| {
            Failure::transport(format!("receiving {what}: {e:?}"))
        };
        while let Some(sample) = self
            .controller_stats
            .receive()
            .map_err(|e| rx("controller stats", e))?
        {
            stats.on_controller_stats(sample.payload());
            drain.last_stats_seq = Some(sample.payload().seq);
            recorder
                .mpc(sample.payload(), armrt::timing::monotonic_ns())
                .map_err(Failure::io)?;
        }
        while let Some(sample) = self.tick.receive().map_err(|e| rx("tick reports", e))? {
            let timing = TickTiming::from_report(sample.payload());
            stats.on_tick(sample.payload(), armrt::timing::monotonic_ns());
            drain.last_tick_seen |= sample.payload().flags & FLAG_LAST != 0;
            drain.last_tick_seq = Some(sample.payload().seq);
            recorder.tick(&timing).map_err(Failure::io)?;
            progressed = true;
        }
        while let Some(sample) = self.state.receive().map_err(|e| rx("states", e))? {
            let state = *sample.payload();
            stats.on_state(&state, armrt::timing::monotonic_ns());
            recorder.state(&state).map_err(Failure::io)?;
            let slot = (state.seq % RECENT as u64) as usize;
            drain.recent_theta[slot] = Some((state.seq, state.theta));
            // Its torque may have been drained first (published between the two drain loops).
            if let Some((seq, theta_d, stamp_ns)) = drain.waiting_ref[slot].take() {
                if seq == state.seq {
                    let error = [theta_d[0] - state.theta[0], theta_d[1] - state.theta[1]];
                    stats.on_error(&error);
                    recorder
                        .error(&JointError { seq, error }, stamp_ns)
                        .map_err(Failure::io)?;
                }
            }
            drain.last_state_seen |= state.flags & FLAG_LAST != 0;
            drain.last_state_seq = Some(state.seq);
            progressed = true;
        }
        while let Some(sample) = self.torque.receive().map_err(|e| rx("torques", e))? {
            let torque = *sample.payload();
            stats.on_torque(&torque, armrt::timing::monotonic_ns());
            if drain.theta_d != Some(torque.theta_d) {
                drain.theta_d = Some(torque.theta_d);
                let setpoint = Setpoint {
                    from_seq: torque.seq,
                    theta_d: torque.theta_d,
                };
                recorder
                    .setpoint(&setpoint, torque.stamp_ns)
                    .map_err(Failure::io)?;
            }
            recorder.torque(&torque).map_err(Failure::io)?;
            let slot = (torque.seq % RECENT as u64) as usize;
            match drain.recent_theta[slot] {
                Some((seq, theta)) if seq == torque.seq => {
                    let error = [torque.theta_d[0] - theta[0], torque.theta_d[1] - theta[1]];
                    stats.on_error(&error);
                    let error = JointError {
                        seq: torque.seq,
                        error,
                    };
                    recorder
                        .error(&error, torque.stamp_ns)
                        .map_err(Failure::io)?;
                }
                _ => drain.waiting_ref[slot] = Some((torque.seq, torque.theta_d, torque.stamp_ns)),
            }
            drain.last_torque_seq = Some(torque.seq);
            progressed = true;
        }
        Ok(progressed)
    }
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

/// A peer found dead during the run.
struct PeerDeath {
    peer: &'static str,
    detected_after_s: f64,
    last_tick_seen: Option<u64>,
}

/// What the supervisor does when a peer dies mid-run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnPeerDeath {
    /// Keep recording (a dead controller leaves the plant braking in safe mode); exit status 3 at the end.
    Continue,
    /// End the run at once; exit status 3.
    End,
}

/// (seq, θ) of a state seen.
type Seen = (u64, [f64; 2]);
/// (seq, θd, stamp) of a torque still waiting for its state.
type Waiting = (u64, [f64; 2], u64);

/// States kept for pairing with their torque. A drain takes every queued state before the torques, so a
/// logger that lags by up to a whole subscriber queue (LOGGER_BUFFER samples, more is lost and counted) still
/// finds each torque's state: with a shorter window a lockstep run whose logger fell 1024 ticks behind lost
/// error samples.
const RECENT: usize = LOGGER_BUFFER;

/// What the drain loop has seen so far that decides when the run is over.
struct Drain {
    last_state_seen: bool,
    last_tick_seen: bool,
    last_torque_seq: Option<u64>,
    last_state_seq: Option<u64>,
    last_tick_seq: Option<u64>,
    /// `seq` of the newest ControllerStats (constrained law only).
    last_stats_seq: Option<u64>,
    theta_d: Option<[f64; 2]>,
    /// θ of recent states by seq % RECENT, to log e = θd − θ when their torque arrives.
    recent_theta: Box<[Option<Seen>]>,
    /// (seq, θd, stamp) of torques that arrived before their state.
    waiting_ref: Box<[Option<Waiting>]>,
}

impl Default for Drain {
    fn default() -> Self {
        Self {
            last_state_seen: false,
            last_tick_seen: false,
            last_torque_seq: None,
            last_state_seq: None,
            last_tick_seq: None,
            last_stats_seq: None,
            theta_d: None,
            recent_theta: vec![None; RECENT].into_boxed_slice(),
            waiting_ref: vec![None; RECENT].into_boxed_slice(),
        }
    }
}
