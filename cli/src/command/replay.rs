//! armrt replay: a controller driven by a recorded run. It plays the plant's and the supervisor's part over
//! the run protocol (the controller cannot tell it from a run), feeds exactly the states the recorded
//! controller answered, in lockstep, with every setpoint and gain change at its recorded tick, and compares
//! each torque with the recorded one: a regression test of a controller on yesterday's run.

use armrt::log::pairing;

use armrt::cli::{report_failure, Failure};
use armrt::log::codec::Codec;
use armrt::log::read::{self as logread, Recorded};
use armrt::log::recorder::{Chunking, NoTap, Recorder, Split};
use armrt::node::clock::monotonic_ns;
use armrt::node::handshake;
use armrt::node::plant::{PlantPorts, Timing};
use armrt::node::transport::{Bell, Doorbell, Iceoryx2, Inbox, Outbox, Transport};
use armrt::protocol::{
    validate_run_name, ControlCommand, ControllerStats, Hello, PeerInfo, StateSample, TorqueSample,
    CAN_RETUNE, CONTROL_GAINS, CONTROL_SETPOINT, CONTROL_START, CONTROL_STOP, FLAG_LAST,
    PROTOCOL_VERSION, ROLE_CONTROLLER, TOPIC_CONTROL, TOPIC_CONTROLLER_STATS, TOPIC_HELLO,
    TOPIC_INFO,
};
use clap::Parser;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Replays a recorded run into a controller and compares its torques with the recorded ones (exit 0: they
/// agree, 1: they differ, 2: bad input or a log it cannot replay, 3: the controller failed, 4: a file
/// that is not an armrt log).
#[derive(Debug, Parser)]
#[command(
    name = "armrt replay",
    version,
    after_help = "Examples:\n  armrt replay runs/demo.mcap --controller target/release/armrt-controller\n  \
                  armrt replay runs/demo.mcap --controller \"python3 my_controller.py --gain 3\" --tolerance 1e-9\n\n\
                  CMD gets --run NAME --scenario i --theta0 A,B [--theta-d C,D] appended, as scripts/run.sh \
                  gives a --controller command (A,B: the recorded first state; C,D: the recorded first reference, \
                  left out for a moving reference, which CMD must then give itself)."
)]
struct Args {
    /// The recorded run (an armrt MCAP log with torques).
    log: PathBuf,
    /// The controller to replay it into: a command line, which may carry its own options.
    #[arg(long)]
    controller: String,
    /// Largest |recorded − replayed| that still counts as equal (default 0: bit for bit).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    tolerance: f64,
    /// Replay into a controller whose law or nominal model differs from the recorded one (the report then
    /// shows where they part).
    #[arg(long)]
    allow_different: bool,
    /// Run name for the replay's services and log (default: replay-<pid>).
    #[arg(long)]
    run: Option<String>,
    /// Folder for the replay log, <out>/<run>.mcap.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// Also retune the controller at tick SEQ to v = k3 θd − k1 θ − k2 θ̇ ("SEQ:K1,K2,K3", repeatable): what
    /// the recorded run would have given with that change (it differs from SEQ on).
    #[arg(long = "gains", value_parser = parse_gains)]
    gains: Vec<(u64, [f64; 3])>,
    /// How long to wait for the controller's hello and for each answer, s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    peer_timeout: f64,
}

pub fn main(argv: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    let (args, _) = armrt::cli::config::parse_args::<Args>("replay", &argv);
    match replay(&args) {
        Ok(Verdict::Agree) => std::process::ExitCode::SUCCESS,
        Ok(Verdict::Differ) => std::process::ExitCode::from(1),
        Err(failure) => report_failure("armrt replay", Err(failure)),
    }
}

enum Verdict {
    Agree,
    Differ,
}

fn replay(args: &Args) -> Result<Verdict, Failure> {
    let (run, peer_timeout, recorded, plan) = prepare(args)?;
    let stop = handshake::install_stop_flag()?;

    let plant = Iceoryx2::open("plant", &run).map_err(Failure::open_ports)?;
    let ports = PlantPorts::open(&plant, &Timing::lockstep(recorded.period_ns))
        .map_err(Failure::open_ports)?;
    let supervisor = Iceoryx2::open("supervisor", &run).map_err(Failure::open_ports)?;
    let (hello, info, control, stats) = supervisor_ports(&supervisor)?;

    let mut child = Controller::launch(&args.controller, &run, &plan)?;
    let described = match child.await_hello(&hello, &info, peer_timeout, &stop) {
        Ok(d) => d,
        Err(f) => {
            let _ = control.send(command(CONTROL_STOP));
            child.end();
            return Err(f);
        }
    };
    let refusal = check_description(&recorded, &described, args.allow_different)
        .or_else(|| {
            (!plan.changes.iter().all(|c| c.kind == CONTROL_SETPOINT) && !described.retunes).then(|| {
                "the log has gain changes and this controller takes none (it does not say CAN_RETUNE)"
                    .to_owned()
            })
        });
    if let Some(refusal) = refusal {
        let _ = control.send(command(CONTROL_STOP));
        child.end();
        return Err(Failure::bad_input(refusal));
    }

    let base = args.out.join(&run);
    let mut log = ReplayLog::create(&base, &recorded, &args.log, &described)?;
    ports.connect_now().map_err(Failure::transport)?;
    let ticks = recorded
        .metadata
        .get("ticks")
        .and_then(|t| t.parse::<u64>().ok())
        .unwrap_or(plan.fed.last().map_or(1, |s| s.seq + 1));
    let start_at_ns = monotonic_ns() + 50_000_000;
    control
        .send(ControlCommand {
            kind: CONTROL_START,
            ticks,
            start_at_ns,
            ..Default::default()
        })
        .map_err(Failure::transport)?;
    armrt::node::clock::sleep_until_ns(start_at_ns);

    let fed_from = Instant::now();
    let answers = feed(
        &plan,
        &ports,
        &control,
        &stats,
        &mut child,
        &mut log,
        peer_timeout,
        &stop,
    );
    let _ = control.send(command(CONTROL_STOP));
    let exited = child.end();
    let answers = answers?;
    let fed_s = fed_from.elapsed().as_secs_f64();
    let comparison = Comparison::of(&plan, &answers, args.tolerance);
    let path = log.finish(&comparison)?;
    print!(
        "{}",
        comparison.report(&args.log, &recorded, &plan, &answers)
    );
    say_pace(answers.len(), fed_s, &path, exited);
    Ok(if comparison.agree() {
        Verdict::Agree
    } else {
        Verdict::Differ
    })
}

/// The replay's pace (the controller's loop and this process's, in lockstep: scripts/bench.py sets it beside
/// the lockstep run's), its log, and a controller that failed after it.
fn say_pace(answers: usize, fed_s: f64, path: &std::path::Path, exited: Option<ExitStatus>) {
    println!(
        "replayed {answers} ticks in {fed_s:.3} s: {:.0} ticks/s",
        answers as f64 / fed_s.max(1e-9)
    );
    println!("replay log: {}", path.display());
    if let Some(status) = exited.filter(|s| !s.success()) {
        eprintln!("armrt replay: the controller exited with {status} after the replay");
    }
}

/// The options checked, the run's name, and what the log asks to be fed.
fn prepare(args: &Args) -> Result<(String, Duration, logread::Recorded, Plan), Failure> {
    if !(args.tolerance.is_finite() && args.tolerance >= 0.0) {
        return Err(Failure::bad_input(format!(
            "--tolerance {} must be a finite number ≥ 0",
            args.tolerance
        )));
    }
    let peer_timeout = armrt::cli::timeout("--peer-timeout", args.peer_timeout)?;
    let run = args
        .run
        .clone()
        .unwrap_or_else(|| format!("replay-{}", std::process::id()));
    validate_run_name(&run).map_err(|e| Failure::bad_input(format!("--run: {e}")))?;
    let recorded = logread::read_recorded(&args.log).map_err(Failure::io)?;
    let mut plan = Plan::of(&recorded, &args.log)?;
    plan.changes
        .extend(args.gains.iter().map(|&(seq, gains)| ControlCommand {
            kind: CONTROL_GAINS,
            gains,
            apply_at_seq: seq,
            ..Default::default()
        }));
    plan.changes.sort_by_key(|c| c.apply_at_seq);
    std::fs::create_dir_all(&args.out)
        .map_err(|e| Failure::io(format!("cannot create {}: {e}", args.out.display())))?;
    Ok((run, peer_timeout, recorded, plan))
}

type SupervisorPorts = (
    <Iceoryx2 as Transport>::In<Hello>,
    <Iceoryx2 as Transport>::In<PeerInfo>,
    <Iceoryx2 as Transport>::Out<ControlCommand>,
    <Iceoryx2 as Transport>::In<ControllerStats>,
);

/// The supervisor's side of the run: the controller's hello and description, Start/Stop/changes, and its
/// solver statistics.
fn supervisor_ports(supervisor: &Iceoryx2) -> Result<SupervisorPorts, Failure> {
    Ok((
        supervisor
            .subscriber::<Hello>(TOPIC_HELLO, 64)
            .map_err(Failure::open_ports)?,
        supervisor
            .subscriber::<PeerInfo>(TOPIC_INFO, 64)
            .map_err(Failure::open_ports)?,
        supervisor
            .publisher::<ControlCommand>(TOPIC_CONTROL)
            .map_err(Failure::open_ports)?,
        supervisor
            .subscriber::<ControllerStats>(TOPIC_CONTROLLER_STATS, 4096)
            .map_err(Failure::open_ports)?,
    ))
}

/// "N torques replayed", and what was not.
fn what_was_fed(recorded: &Recorded, plan: &Plan) -> String {
    format!(
        "{} torques replayed{}{}{}",
        plan.fed.len(),
        if plan.skipped > 0 {
            format!(
                ", the {} states the recorded controller skipped skipped again",
                plan.skipped
            )
        } else {
            String::new()
        },
        if plan.unfed > 0 {
            format!(
                ", {} torques not replayed (their state is not in the log)",
                plan.unfed
            )
        } else {
            String::new()
        },
        recorded
            .cut
            .as_ref()
            .map_or(String::new(), |c| format!("; the log is cut short ({c})")),
    )
}

/// A controller's compute time (answer stamp − state receipt) over `torques`: p50, p99, max.
fn compute_time(torques: &mut dyn Iterator<Item = &TorqueSample>) -> String {
    let mut ns: Vec<u64> = torques
        .map(|t| t.stamp_ns.saturating_sub(t.receive_ns))
        .collect();
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len().saturating_sub(1)) as f64 * q).round() as usize] as f64 / 1e3;
    if ns.is_empty() {
        "none".to_owned()
    } else {
        format!(
            "p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs ({} torques)",
            at(0.5),
            at(0.99),
            at(1.0),
            ns.len()
        )
    }
}

fn parse_gains(s: &str) -> Result<(u64, [f64; 3]), String> {
    let (seq, gains) = s
        .split_once(':')
        .ok_or_else(|| format!("expected SEQ:K1,K2,K3, got {s:?}"))?;
    let seq = seq
        .trim()
        .parse()
        .map_err(|_| format!("{seq:?} is not a tick number"))?;
    let k: Vec<f64> = gains
        .split(',')
        .map(|k| k.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{gains:?} is not three numbers K1,K2,K3"))?;
    let k: [f64; 3] = k
        .try_into()
        .map_err(|_| format!("{gains:?} is not three numbers K1,K2,K3"))?;
    if !k.iter().all(|k| k.is_finite() && *k > 0.0) {
        return Err(format!("gains {gains:?} must be finite and above 0"));
    }
    Ok((seq, k))
}

fn command(kind: u32) -> ControlCommand {
    ControlCommand {
        kind,
        ..Default::default()
    }
}

/// What the replay feeds: the states the recorded controller answered, and the changes it was given.
struct Plan {
    /// The states to feed, in order, each with the torque recorded for it.
    fed: Vec<StateSample>,
    recorded: Vec<TorqueSample>,
    /// Recorded torques whose state the log does not have (the logger lost it): not fed.
    unfed: usize,
    /// Setpoint and gain changes by the tick they apply from.
    changes: Vec<ControlCommand>,
    /// States of the run the recorded controller skipped (a realtime run's newest-state rule).
    skipped: u64,
    /// θ of the first state and the first reference, for the controller's command line.
    theta0: [f64; 2],
    theta_d: [f64; 2],
    /// The reference moves between changes (a trajectory): the controller's own options give it.
    moving: bool,
}

impl Plan {
    fn of(recorded: &Recorded, path: &std::path::Path) -> Result<Self, Failure> {
        let name = path.display();
        if recorded.torques.is_empty() {
            return Err(Failure::bad_input(match &recorded.cut {
                Some(cut) => format!(
                    "{name} is cut short before its first torque ({cut}): nothing to replay"
                ),
                None => format!(
                    "{name} holds no torques (/armrt/torque): no controller answered in that run"
                ),
            }));
        }
        let mut fed = Vec::with_capacity(recorded.torques.len());
        let mut kept = Vec::with_capacity(recorded.torques.len());
        let mut unfed = 0;
        for torque in &recorded.torques {
            match recorded.states.get(&torque.seq) {
                // A torque answers one state; a second one for the same state would be a protocol breach.
                Some(state) if fed.last().is_none_or(|s: &StateSample| s.seq < torque.seq) => {
                    fed.push(*state);
                    kept.push(*torque);
                }
                _ => unfed += 1,
            }
        }
        let Some(first) = fed.first() else {
            return Err(Failure::bad_input(format!(
                "{name}: none of its torques has its state in the log: nothing to replay"
            )));
        };
        let theta0 = recorded
            .states
            .values()
            .next()
            .map_or(first.theta, |s| s.theta);
        let theta_d = recorded
            .setpoints
            .first()
            .map_or(kept[0].theta_d, |s| s.theta_d);
        let mut changes: Vec<ControlCommand> = recorded
            .setpoints
            .iter()
            .skip(1)
            .map(|s| ControlCommand {
                kind: CONTROL_SETPOINT,
                theta_d: s.theta_d,
                apply_at_seq: s.from_seq,
                ..Default::default()
            })
            .chain(
                recorded
                    .steering
                    .iter()
                    .filter(|(_, s)| s.kind == "gains")
                    .map(|(_, s)| ControlCommand {
                        kind: CONTROL_GAINS,
                        gains: s.gains,
                        apply_at_seq: s.from_seq,
                        ..Default::default()
                    }),
            )
            .collect();
        changes.sort_by_key(|c| c.apply_at_seq);
        let skipped = kept.last().map_or(0, |t| t.states_skipped);
        let changed_at: Vec<u64> = recorded.setpoints.iter().map(|s| s.from_seq).collect();
        let moving = kept.windows(2).any(|w| {
            w[0].theta_d.map(f64::to_bits) != w[1].theta_d.map(f64::to_bits)
                && !changed_at.contains(&w[1].seq)
        });
        Ok(Self {
            fed,
            recorded: kept,
            unfed,
            changes,
            skipped,
            theta0,
            theta_d,
            moving,
        })
    }
}

/// The controller process under test.
struct Controller {
    child: Child,
}

/// What the controller said of itself.
struct Described {
    text: String,
    retunes: bool,
    pid: u32,
}

impl Controller {
    /// Starts CMD as scripts/run.sh starts a --controller command: its own words, then the run's options.
    fn launch(cmd: &str, run: &str, plan: &Plan) -> Result<Self, Failure> {
        let pair = |v: [f64; 2]| format!("{},{}", v[0], v[1]);
        let mut appended = vec![
            "--run".to_owned(),
            run.to_owned(),
            "--scenario".to_owned(),
            "i".to_owned(),
            "--theta0".to_owned(),
            pair(plan.theta0),
        ];
        if !plan.moving {
            appended.extend(["--theta-d".to_owned(), pair(plan.theta_d)]);
        }
        let child = Command::new("bash")
            .arg("-c")
            .arg(format!("exec {cmd} \"$@\""))
            .arg("controller")
            .args(&appended)
            .spawn()
            .map_err(|e| Failure::bad_input(format!("cannot start --controller {cmd:?}: {e}")))?;
        Ok(Self { child })
    }

    /// Waits for the controller's hello (and its description), or for it to exit.
    fn await_hello(
        &mut self,
        hello: &impl Inbox<Hello>,
        info: &impl Inbox<PeerInfo>,
        timeout: Duration,
        stop: &AtomicBool,
    ) -> Result<Described, Failure> {
        let began = Instant::now();
        let mut description: Option<(String, bool)> = None;
        loop {
            while let Some(i) = info.receive().map_err(Failure::transport)? {
                if i.role == ROLE_CONTROLLER {
                    description = Some((i.description(), i.capabilities & CAN_RETUNE != 0));
                }
            }
            while let Some(h) = hello.receive().map_err(Failure::transport)? {
                if h.role != ROLE_CONTROLLER {
                    continue;
                }
                if h.protocol_version != PROTOCOL_VERSION {
                    return Err(Failure::peer(format!(
                        "the controller (pid {}) speaks armrt protocol version {}, armrt replay version \
                         {PROTOCOL_VERSION}",
                        h.pid, h.protocol_version
                    )));
                }
                // Its description is sent before each hello: it is queued now.
                while let Some(i) = info.receive().map_err(Failure::transport)? {
                    if i.role == ROLE_CONTROLLER {
                        description = Some((i.description(), i.capabilities & CAN_RETUNE != 0));
                    }
                }
                let (text, retunes) =
                    description.unwrap_or_else(|| (NOT_DESCRIBED.to_owned(), false));
                return Ok(Described {
                    text,
                    retunes,
                    pid: h.pid,
                });
            }
            if let Some(status) = self.exited() {
                return Err(exit_failure(status, "before it said hello"));
            }
            if stop.load(Ordering::SeqCst) {
                return Err(Failure::peer(
                    "interrupted before the controller said hello",
                ));
            }
            if began.elapsed() > timeout {
                return Err(Failure::peer(format!(
                    "the controller did not say hello within {:.1} s (--peer-timeout)",
                    timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Gives it 5 s to leave after Stop, then kills it.
    fn end(&mut self) -> Option<ExitStatus> {
        let began = Instant::now();
        while began.elapsed() < Duration::from_secs(5) {
            if let Some(status) = self.exited() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = self.child.kill();
        self.child.wait().ok()
    }
}

const NOT_DESCRIBED: &str = "(not described: the process sent no armrt.PeerInfo)";

/// A controller that exited on its own: bad arguments (2, 126, 127: it could not start) or a failure.
fn exit_failure(status: ExitStatus, when: &str) -> Failure {
    match status.code() {
        Some(code @ (2 | 126 | 127)) => Failure::bad_input(format!(
            "the controller exited with status {code} {when}: it refused its arguments or could not be started"
        )),
        _ => Failure::peer(format!("the controller exited ({status}) {when}")),
    }
}

/// What identifies a controller in its description: the program and law, and the nominal model it
/// cancels; its gains and reference may differ (the comparison shows what that does).
fn identity(description: &str) -> (String, String, String) {
    // "armrt-controller 0.1.0: FL + one-step MPC, k1 … ; nominal m1 1 kg, …": the program without its version.
    let (program, rest) = description.split_once(": ").unwrap_or(("", description));
    let program = program.split_whitespace().next().unwrap_or("").to_owned();
    let (law, nominal) = match rest.split_once("; nominal ") {
        Some((head, nominal)) => (head, nominal.to_owned()),
        None => (rest, String::new()),
    };
    let law = law.split(", k1 ").next().unwrap_or(law).to_owned();
    (program, law, nominal)
}

/// A refusal when the replayed controller is not the recorded one (unless asked for that comparison).
fn check_description(recorded: &Recorded, described: &Described, allow: bool) -> Option<String> {
    let before = recorded
        .metadata
        .get("controller")
        .map(String::as_str)
        .unwrap_or(NOT_DESCRIBED);
    if before.starts_with("(not described") {
        eprintln!(
            "armrt replay: note: the recorded controller did not describe itself: whether this one has its law \
             and nominal model is not checked"
        );
        return None;
    }
    let (p0, l0, n0) = identity(before);
    let (p1, l1, n1) = identity(&described.text);
    let what = if p0 != p1 {
        format!("program {p0:?} vs {p1:?}")
    } else if l0 != l1 {
        format!("law {l0:?} vs {l1:?}")
    } else if n0 != n1 {
        format!("nominal model {n0:?} vs {n1:?}")
    } else {
        if before != described.text {
            eprintln!("armrt replay: note: the controller describes itself as\n  {}\nthe recorded one as\n  {before}", described.text);
        }
        return None;
    };
    if allow {
        eprintln!("armrt replay: note: the controller differs from the recorded one ({what}); comparing anyway (--allow-different)");
        return None;
    }
    Some(format!(
        "the controller differs from the recorded one: {what} (--allow-different compares them anyway)"
    ))
}

/// The replayed controller's answer to one fed state.
struct Answer {
    torque: TorqueSample,
}

/// Feeds every planned state in lockstep: the changes due, the state, then a bounded wait for its torque.
#[allow(clippy::too_many_arguments)]
fn feed<T: Transport>(
    plan: &Plan,
    ports: &PlantPorts<T>,
    control: &impl Outbox<ControlCommand>,
    stats: &impl Inbox<ControllerStats>,
    child: &mut Controller,
    log: &mut ReplayLog,
    timeout: Duration,
    stop: &AtomicBool,
) -> Result<Vec<Answer>, Failure> {
    let mut answers = Vec::with_capacity(plan.fed.len());
    let mut changes = plan.changes.iter().peekable();
    let bell = ports
        .torque_ready
        .as_ref()
        .ok_or_else(|| Failure::transport("the lockstep ports have no torque-ready listener"))?;
    for (i, recorded_state) in plan.fed.iter().enumerate() {
        while let Some(change) = changes.next_if(|c| c.apply_at_seq <= recorded_state.seq) {
            control.send(*change).map_err(Failure::transport)?;
        }
        let mut state = *recorded_state;
        if i + 1 == plan.fed.len() {
            state.flags |= FLAG_LAST;
        }
        state.stamp_ns = monotonic_ns();
        ports.state.send(state).map_err(Failure::transport)?;
        ports.state_ready.ring().map_err(Failure::transport)?;
        let asked = Instant::now();
        let torque = loop {
            if let Some(t) = ports.torque.receive().map_err(Failure::transport)? {
                if t.seq == state.seq {
                    break t;
                }
                continue;
            }
            if let Some(status) = child.exited() {
                return Err(exit_failure(
                    status,
                    &format!("after answering {i} of {} states", plan.fed.len()),
                ));
            }
            if stop.load(Ordering::SeqCst) {
                return Err(Failure::peer(format!(
                    "interrupted after {i} of {} states",
                    plan.fed.len()
                )));
            }
            if asked.elapsed() > timeout {
                return Err(Failure::peer(format!(
                    "the controller did not answer state {} within {:.1} s (--peer-timeout)",
                    state.seq,
                    timeout.as_secs_f64()
                )));
            }
            bell.wait(Duration::from_millis(20))
                .map_err(Failure::transport)?;
        };
        while let Some(s) = stats.receive().map_err(Failure::transport)? {
            log.mpc(&s)?;
        }
        log.answer(recorded_state, &torque)?;
        answers.push(Answer { torque });
    }
    Ok(answers)
}

/// The replay's own log: the plant's part as recorded (states, tick reports, accepted changes) and the
/// replayed controller's torques, so that `armrt diff RECORDED REPLAY` shows where they part.
struct ReplayLog {
    recorder: Recorder<NoTap>,
    /// The run's rule for `/armrt/error` and `/armrt/setpoint`, on the replayed torques.
    pairing: pairing::Pairing,
}

impl ReplayLog {
    fn create(
        base: &std::path::Path,
        recorded: &Recorded,
        source: &std::path::Path,
        described: &Described,
    ) -> Result<Self, Failure> {
        let mut metadata = recorded.metadata.clone();
        metadata.insert("mode".into(), "replay".into());
        metadata.insert("replay_of".into(), source.display().to_string());
        metadata.insert("controller".into(), described.text.clone());
        metadata.insert("controller_pid".into(), described.pid.to_string());
        let chunking = Chunking {
            codec: Codec::None,
            ..Chunking::default()
        };
        let mut recorder = Recorder::create(
            base,
            recorded.period_ns,
            metadata,
            Split::default(),
            chunking,
        )
        .map_err(Failure::io)?;
        if let Some(arm) = logread::arm_of(&recorded.metadata) {
            recorder.describe_arm(arm);
        }
        // The plant's part is the recorded one: every state (fed or not) and tick report.
        for state in recorded.states.values() {
            recorder.state(state).map_err(Failure::io)?;
        }
        for tick in &recorded.ticks {
            recorder.tick(tick).map_err(Failure::io)?;
        }
        for (at, steering) in &recorded.steering {
            recorder.steering(steering, *at, 0).map_err(Failure::io)?;
        }
        // The ticks the recorded run's reference changes were meant for, as the session knew them.
        let mut pairing = pairing::Pairing::new(Vec::new());
        let setpoint_changes = recorded.setpoints.iter().skip(1).map(|s| s.from_seq);
        let steered = recorded
            .steering
            .iter()
            .filter(|(_, s)| s.kind == "setpoint")
            .map(|(_, s)| s.from_seq);
        for at in setpoint_changes.chain(steered) {
            pairing.expect_change(at);
        }
        Ok(Self { recorder, pairing })
    }

    /// A replayed torque, its error against the recorded state, and the reference change it starts.
    fn answer(&mut self, state: &StateSample, torque: &TorqueSample) -> Result<(), Failure> {
        // The state comes first here, so its error comes with the torque.
        let _ = self.pairing.state(state);
        let (setpoint, error) = self.pairing.torque(torque);
        if let Some(setpoint) = setpoint {
            self.recorder
                .setpoint(&setpoint, torque.stamp_ns)
                .map_err(Failure::io)?;
        }
        self.recorder.torque(torque).map_err(Failure::io)?;
        if let Some(error) = error {
            self.recorder
                .error(&error, torque.stamp_ns)
                .map_err(Failure::io)?;
        }
        self.recorder.flush_if_due().map_err(Failure::io)
    }

    fn mpc(&mut self, stats: &ControllerStats) -> Result<(), Failure> {
        self.recorder.mpc(stats, 0).map_err(Failure::io)
    }

    fn finish(self, comparison: &Comparison) -> Result<PathBuf, Failure> {
        let report = BTreeMap::from([
            ("compared".to_owned(), comparison.compared.to_string()),
            ("equal".to_owned(), comparison.equal.to_string()),
            ("max_abs_dtau".to_owned(), comparison.max_dtau.0.to_string()),
        ]);
        self.recorder.finish(report).map_err(Failure::io)
    }
}

/// Where the replayed torques part from the recorded ones.
struct Comparison {
    compared: usize,
    equal: usize,
    /// Per quantity (tau, v, theta_d): the first differing tick, field and values.
    first: [Option<(u64, &'static str, f64, f64)>; 3],
    /// Largest |Δτ| and where.
    max_dtau: (f64, u64, &'static str),
    tolerance: f64,
}

const QUANTITIES: [(&str, [&str; 2]); 3] = [
    ("tau", ["tau1", "tau2"]),
    ("v", ["v1", "v2"]),
    ("theta_d", ["theta_d1", "theta_d2"]),
];

/// Equal: the same bits (so −0.0 ≠ 0.0 and a NaN equals the same NaN), or within the tolerance.
fn same(a: f64, b: f64, tolerance: f64) -> bool {
    a.to_bits() == b.to_bits() || (tolerance > 0.0 && (a - b).abs() <= tolerance)
}

impl Comparison {
    fn of(plan: &Plan, answers: &[Answer], tolerance: f64) -> Self {
        let mut c = Self {
            compared: 0,
            equal: 0,
            first: [None; 3],
            max_dtau: (0.0, 0, "tau1"),
            tolerance,
        };
        for (recorded, answer) in plan.recorded.iter().zip(answers) {
            let replayed = &answer.torque;
            c.compared += 1;
            let mut all = true;
            let values = [
                (recorded.tau, replayed.tau),
                (recorded.v, replayed.v),
                (recorded.theta_d, replayed.theta_d),
            ];
            for (q, (a, b)) in values.iter().enumerate() {
                for j in 0..2 {
                    if !same(a[j], b[j], tolerance) {
                        all = false;
                        if c.first[q].is_none() {
                            c.first[q] = Some((recorded.seq, QUANTITIES[q].1[j], a[j], b[j]));
                        }
                    }
                }
            }
            for j in 0..2 {
                let d = (recorded.tau[j] - replayed.tau[j]).abs();
                if d > c.max_dtau.0 || (d.is_nan() && !c.max_dtau.0.is_nan()) {
                    c.max_dtau = (d, recorded.seq, QUANTITIES[0].1[j]);
                }
            }
            c.equal += usize::from(all);
        }
        c
    }

    fn agree(&self) -> bool {
        self.equal == self.compared
    }

    fn report(
        &self,
        path: &std::path::Path,
        recorded: &Recorded,
        plan: &Plan,
        answers: &[Answer],
    ) -> String {
        use std::fmt::Write;
        let mut out = String::new();
        let period = armrt::node::clock::period_s(recorded.period_ns);
        let mode = recorded.metadata.get("mode").map_or("?", String::as_str);
        let _ = writeln!(
            out,
            "armrt replay: {} ({mode}, {:.0} Hz): {}",
            path.display(),
            1.0 / period,
            what_was_fed(recorded, plan)
        );
        for (q, first) in self.first.iter().enumerate() {
            let name = QUANTITIES[q].0;
            match first {
                None => {
                    let _ = writeln!(out, "{name:<8} same ({} ticks)", self.compared);
                }
                Some((seq, field, a, b)) => {
                    let _ = writeln!(
                        out,
                        "{name:<8} differs from tick {seq} (t = {:.3} s): {field} {a:e} recorded vs {b:e} replayed (Δ {:e})",
                        armrt::node::clock::tick_time(*seq, period),
                        b - a
                    );
                }
            }
        }
        let _ = writeln!(
            out,
            "compared {} ticks: {} equal, {} differ{}; max |Δτ| {}",
            self.compared,
            self.equal,
            self.compared - self.equal,
            if self.tolerance > 0.0 {
                format!(" (tolerance {:e})", self.tolerance)
            } else {
                " (bit for bit)".to_owned()
            },
            match self.max_dtau {
                (0.0, _, _) => "0 N·m".to_owned(),
                (d, seq, field) => format!("{d:e} N·m (tick {seq}, {field})"),
            }
        );
        let _ = writeln!(
            out,
            "compute (replay):   {}",
            compute_time(&mut answers.iter().map(|a| &a.torque))
        );
        let _ = writeln!(
            out,
            "compute (recorded): {}",
            compute_time(&mut plan.recorded.iter())
        );
        out
    }
}
