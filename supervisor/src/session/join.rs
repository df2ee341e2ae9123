//! Hellos during the run: the run's own peers repeating theirs, a controller that takes the place of one
//! that left, and the refusals of any other process that claims a role.

use super::liveness::Sighting;
use super::start::START_LEAD;
use super::{Run, Session, NOT_DESCRIBED};
use crate::report::{Peer, RefusedHello, REFUSALS_LISTED};
use armrt::cdr::PeerEvent;
use armrt::cli::Failure;
use armrt::protocol::Role;
use armrt::protocol::{
    ControlCommand, Hello, CAN_RETUNE, CONTROL_RESUME, CONTROL_START, MODE_LOCKSTEP,
    PROTOCOL_VERSION, ROLE_CONTROLLER, ROLE_PLANT,
};

impl Run<'_> {
    /// Hellos that came after Start: the run's own peers repeating theirs are nothing; a controller after
    /// the run's controller left takes its place; any other process claiming a role is refused (said,
    /// reported and logged), the run goes on with its peers.
    pub(super) fn hellos_during_run(&mut self) -> Result<(), Failure> {
        let (session, args, peers) = (self.session, self.args, self.peers);
        // One read of the node list per look, however many hellos are queued.
        let mut sighted: Option<Option<[Sighting; 2]>> = None;
        while let Ok(Some(sample)) = session.hello.receive() {
            let hello = *sample.payload();
            let run = &mut self.recording;
            let refused = match Role::from_wire(hello.role) {
                Some(Role::Plant) if hello.pid == peers.plant.pid => continue,
                Some(Role::Plant) => run.refused.refuse(&session.run, &hello, peers.plant.pid),
                Some(Role::Controller) if hello.pid == run.controllers.hello.pid => continue,
                Some(Role::Controller) if run.controllers.present => {
                    // Its predecessor may have just died, unnoticed yet: only a controller seen alive now
                    // keeps the role against it (the newcomer repeats its hello until it is noticed).
                    let alive = sighted
                        .get_or_insert_with(|| session.sight_peers(run.controllers.hello.pid))
                        .is_none_or(|sighted| sighted[1] == Sighting::Alive);
                    if !alive {
                        continue;
                    }
                    run.refused
                        .refuse(&session.run, &hello, run.controllers.hello.pid)
                }
                Some(Role::Controller) if args.remote.contains(&Peer::Controller) => run.refused.add(
                    &session.run,
                    &hello,
                    "a controller on another host is not replaced during the run".into(),
                ),
                Some(Role::Controller) if hello.protocol_version != PROTOCOL_VERSION => {
                    run.refused.add(
                        &session.run,
                        &hello,
                        format!(
                            "it speaks armrt protocol version {}, this supervisor version {PROTOCOL_VERSION}",
                            hello.protocol_version
                        ),
                    )
                }
                Some(Role::Controller) => {
                    self.join(hello)?;
                    continue;
                }
                _ => run.refused.refuse_role(&session.run, &hello),
            };
            if let Some(reason) = refused {
                let event = PeerEvent {
                    after_tick: run.drain.newest_state_seq.unwrap_or(0),
                    event: "refused".into(),
                    role: Role::from_wire(hello.role)
                        .unwrap_or(Role::Controller)
                        .name()
                        .into(),
                    pid: hello.pid,
                    description: String::new(),
                    reason,
                };
                self.recorder
                    .peer_event(&event, armrt::node::clock::monotonic_ns())
                    .map_err(Failure::io)?;
            }
        }
        Ok(())
    }

    /// A controller takes the place of the one that left: it is sent the changes its predecessor held and
    /// Start; a lockstep plant, waiting for the torque of its newest state, publishes that state again.
    fn join(&mut self, hello: Hello) -> Result<(), Failure> {
        // The predecessor's torques first: the newcomer numbers its own from 0 again.
        self.drain()?;
        let (session, peers, run) = (self.session, self.peers, &mut self.recording);
        let (description, retunes) = session.newest_controller_info()?;
        let newest = run.drain.newest_state_seq;
        let changes = run
            .controllers
            .for_replacement(newest.unwrap_or(0), retunes);
        for (from_seq, change) in &changes {
            session.send_control(change.command(*from_seq))?;
        }
        run.stats.controller_joined();
        let lockstep = peers.plant.mode == MODE_LOCKSTEP;
        session.send_control(ControlCommand {
            kind: CONTROL_START,
            ticks: run.ticks,
            start_at_ns: armrt::node::clock::monotonic_ns() + START_LEAD.as_nanos() as u64,
            start_delay_us: START_LEAD.as_micros() as u32,
            ..Default::default()
        })?;
        if lockstep && newest.is_some() {
            run.resumed = newest;
            session.send_control(ControlCommand {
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
            session.run,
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
        self.recorder
            .peer_event(&event, armrt::node::clock::monotonic_ns())
            .map_err(Failure::io)
    }
}

impl Session {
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
}

/// Hellos refused because their role was another process's, one entry per process and role.
#[derive(Default)]
pub struct Refusals {
    pub(super) list: Vec<RefusedHello>,
}

impl Refusals {
    /// `hello` claims a role that process `kept` has: said once, and listed; the reason if it is new.
    pub(super) fn refuse(&mut self, run: &str, hello: &Hello, kept: u32) -> Option<String> {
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
