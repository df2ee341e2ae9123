//! The look for dead peers: iceoryx2's node list, /proc, and on another host the samples' arrival.

use super::{OnPeerDeath, Run, Session};
use crate::report::{Peer, PeerDeath};
use armrt::cdr::PeerEvent;
use armrt::cli::Failure;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// How often the supervisor looks for dead peers: in /proc first, in iceoryx2's node list when /proc does
/// not show both alive.
pub(super) const LIVENESS_EVERY: Duration = Duration::from_millis(100);

/// With both peers running as /proc shows them, the node list is read only this often: a peer whose node
/// is gone while its process runs on is no peer any more, and is found within about two of these.
const NODE_LIST_EVERY: Duration = Duration::from_secs(1);

/// A peer is reported dead only after this many reads of the node list in a row did not find it alive
/// (dead, missing, or its node unreadable): one read can miss a live node, whose details file iceoryx2
/// reads without retrying. A death is therefore seen within this many [`LIVENESS_EVERY`] periods.
const LIVENESS_MISSES: u32 = 2;

impl Session {
    /// What one read of iceoryx2's node list shows of the plant and the controller (in that order), or
    /// `None` if the list could not be read (which says nothing about them). A dead peer's stale resources
    /// are removed, so a restarted peer finds a clean run.
    pub(super) fn sight_peers(&self, controller_pid: u32) -> Option<[Sighting; 2]> {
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
}

impl Run<'_> {
    /// Notes peers that died since the last look (and says so at once); true if the run must end: the
    /// plant died, or any peer under `--on-peer-death end`.
    pub(super) fn watch_peers(&mut self) -> Result<bool, Failure> {
        let read = self.read_peers();
        for (peer, how) in self.gone(read) {
            self.note_gone(peer, how)?;
        }
        let (run, on_death) = (&self.recording, self.args.on_peer_death);
        let plant_dead = run.deaths.iter().any(|d| d.peer == Peer::Plant);
        Ok(plant_dead || (!run.deaths.is_empty() && on_death == OnPeerDeath::End))
    }

    /// This look's read of the peers: from /proc while both run here as the node list last saw them
    /// (and the list is not due), from the node list otherwise.
    fn read_peers(&mut self) -> Option<[Sighting; 2]> {
        let (args, plant_pid, run) = (self.args, self.peers.plant.pid, &mut self.recording);
        // The node list costs about 1 240 allocations a read (iceoryx2 0.10); read on every look, ten a
        // second, it was nearly all of the supervisor's allocations. Both peers running on this host as
        // /proc shows them is the common case: the list is then read once a second. Anything else (a
        // process gone, a zombie, a pid of another namespace, a peer on another host, a list that last
        // missed a peer) is decided by the list on every look, as before.
        let local = args.remote.is_empty() && run.controllers.present;
        let controller_pid = run.controllers.hello.pid;
        let list_due = run.node_list_read_at.elapsed() >= NODE_LIST_EVERY;
        if local && !list_due && run.processes.both_alive(plant_pid, controller_pid) {
            Some([Sighting::Alive; 2])
        } else {
            let read = self.session.sight_peers(controller_pid);
            run.node_list_read_at = Instant::now();
            if local && read == Some([Sighting::Alive; 2]) {
                run.processes.confirm(plant_pid, controller_pid);
            } else {
                // Until a read finds both alive again, every look reads the list (two in a row decide).
                run.processes = Processes::default();
            }
            read
        }
    }

    /// The peers that this read, with the ones before it, shows gone (a peer on another host: silent for
    /// `--remote-timeout`), and how.
    fn gone(&mut self, read: Option<[Sighting; 2]>) -> Vec<(Peer, &'static str)> {
        let (args, run) = (self.args, &mut self.recording);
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
        gone
    }

    /// A peer found gone: said at once and noted (a controller's leave also logged), unless noticed before.
    fn note_gone(&mut self, peer: Peer, how: &str) -> Result<(), Failure> {
        let run = &mut self.recording;
        let noticed = match peer {
            // A controller can leave more than once: each one that was answering.
            Peer::Controller => !run.controllers.present,
            Peer::Plant | Peer::Supervisor => run.deaths.iter().any(|d| d.peer == peer),
        };
        if noticed {
            return Ok(());
        }
        let death = PeerDeath {
            peer,
            detected_after_s: run.started.elapsed().as_secs_f64(),
            last_tick_seen: run.drain.newest_state_seq,
        };
        eprintln!(
            "armrt-supervisor: the {peer} of run {} {how}, {:.3} s into the run, after tick {}",
            self.session.run,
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
            self.recorder
                .peer_event(&event, armrt::node::clock::monotonic_ns())
                .map_err(Failure::io)?;
        }
        Ok(())
    }
}

/// What one read of iceoryx2's node list showed of a peer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Sighting {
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
pub(super) struct Processes {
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
pub(super) struct Liveness {
    misses: [u32; 2],
    /// Whether one of those reads saw its node dead (then cleaned up: the next read misses it).
    seen_dead: [bool; 2],
}

impl Liveness {
    /// A new process has the role: the reads before it say nothing about it.
    pub(super) fn forget(&mut self, peer: Peer) {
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
