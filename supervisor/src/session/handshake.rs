//! The handshake: the peers' hellos and descriptions, checked, until both are there; Stop that releases
//! them when the run is refused before Start.

use super::{Peers, Refusals, Session, NOT_DESCRIBED};
use armrt::cli::Failure;
use armrt::protocol::Role;
use armrt::protocol::{
    ControlCommand, Hello, PeerInfo, CAN_RETUNE, CONTROL_STOP, MODE_LOCKSTEP, MODE_REALTIME,
    PROTOCOL_VERSION, ROLE_CONTROLLER,
};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A Stop that releases the peers before Start is sent this many times (see `release_peers`).
const RELEASE_REPEATS: u32 = 5;

impl Session {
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
        let mut heard = Heard::default();
        loop {
            // Descriptions first: a peer sends its description before each hello.
            heard.descriptions(&self.info)?;
            heard.receive_hellos(&self.run, &self.hello)?;
            // A hello read above may have come after the descriptions were read: its own description,
            // sent before it, is queued now. Across hosts a description can also arrive after its hello (two
            // services, two paths through the link): a peer repeats both every 20 ms, so one that has said
            // hello three times without a description sends none.
            let described = heard.descriptions(&self.info)?;
            let settled = (0..2).all(|role| described[role] || heard.hellos[role] >= 3);
            if let (Some(plant), Some(controller), true) = (heard.plant, heard.controller, settled)
            {
                if let Some(what) = announced(&plant) {
                    return Err(Failure::peer(format!(
                        "the plant (pid {}) announced {what}: not a run docs/protocol.md allows",
                        plant.pid
                    )));
                }
                return Ok(Some(Peers {
                    plant,
                    controller,
                    plant_info: heard.plant_info.unwrap_or_else(|| NOT_DESCRIBED.to_owned()),
                    controller_info: heard
                        .controller_info
                        .unwrap_or_else(|| NOT_DESCRIBED.to_owned()),
                    plant_arm: heard.plant_arm,
                    controller_retunes: heard.controller_retunes,
                    refused: heard.refused,
                }));
            }
            if stop.load(Ordering::SeqCst) {
                return Ok(None);
            }
            if began.elapsed() > timeout {
                let missing: Vec<&str> = [
                    ("plant (armrt-plant)", heard.plant.is_none()),
                    ("controller (armrt-controller)", heard.controller.is_none()),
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

    /// Nothing has started: Stop releases the peers instead of leaving them waiting for Start. Sent a few
    /// times, 20 ms apart: iceoryx2 makes a connection it cannot make at once a warning, not an error, and a
    /// peer whose control subscriber was not connected at the first send would wait for its own timeout (a
    /// fresh-clone run of the suite saw it once). A peer takes the first Stop; the others are never read.
    pub(super) fn release_peers(&self) {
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
}

/// What the handshake has heard so far.
#[derive(Default)]
struct Heard {
    plant: Option<Hello>,
    controller: Option<Hello>,
    refused: Refusals,
    plant_info: Option<String>,
    controller_info: Option<String>,
    plant_arm: Option<[f64; 4]>,
    controller_retunes: bool,
    /// Hellos heard from the kept plant and controller.
    hellos: [u32; 2],
}

impl Heard {
    /// Takes the queued descriptions; which peers (plant, controller) have described themselves.
    fn descriptions(
        &mut self,
        info_port: &Subscriber<ipc::Service, PeerInfo, ()>,
    ) -> Result<[bool; 2], Failure> {
        while let Some(sample) = info_port
            .receive()
            .map_err(|e| Failure::transport(format!("receiving peer descriptions: {e:?}")))?
        {
            let info = sample.payload();
            match Role::from_wire(info.role) {
                Some(Role::Plant) => {
                    self.plant_info = Some(info.description());
                    self.plant_arm = info.arm();
                }
                Some(Role::Controller) => {
                    self.controller_info = Some(info.description());
                    self.controller_retunes = info.capabilities & CAN_RETUNE != 0;
                }
                _ => {}
            }
        }
        Ok([self.plant_info.is_some(), self.controller_info.is_some()])
    }

    /// Takes the queued hellos: a hello of another protocol version or of an unknown role refuses the run.
    fn receive_hellos(
        &mut self,
        run: &str,
        hello_port: &Subscriber<ipc::Service, Hello, ()>,
    ) -> Result<(), Failure> {
        while let Some(sample) = hello_port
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
            let slot = match Role::from_wire(hello.role) {
                Some(Role::Plant) => &mut self.plant,
                Some(Role::Controller) => &mut self.controller,
                _ => {
                    return Err(Failure::peer(format!(
                        "process {} introduced itself with unknown role {}",
                        hello.pid, hello.role
                    )))
                }
            };
            match *slot {
                None => *slot = Some(hello),
                Some(first) if first.pid == hello.pid => *slot = Some(hello),
                Some(first) => {
                    self.refused.refuse(run, &hello, first.pid);
                }
            }
            let role = usize::from(hello.role == ROLE_CONTROLLER);
            if slot.is_some_and(|kept| kept.pid == hello.pid) {
                self.hellos[role] += 1;
            }
        }
        Ok(())
    }
}

/// What armrt-plant would refuse as bad input: a rate outside 0.1 Hz … 1 MHz, a deadline of 0 or longer
/// than the period, a mode that is neither realtime nor lockstep.
fn announced(plant: &Hello) -> Option<String> {
    if !(1_000..=10_000_000_000).contains(&plant.period_ns) {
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
    }
}
