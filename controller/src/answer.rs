//! The controller's tick: wait for a state, answer it. Allocation-free inside the loop.

use armrt::cli::Failure;
use armrt::protocol::{
    self, ControlCommand, Hello, StateSample, TorqueSample, CONTROL_SETPOINT, CONTROL_STOP,
    EVENT_STATE, EVENT_TORQUE, TOPIC_CONTROL, TOPIC_HELLO, TOPIC_STATE, TOPIC_TORQUE,
};
use armrt::timing::monotonic_ns;
use armrt::{Controller, Joint, JointState};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Longest single wait: bounds how long a Stop or a signal can go unnoticed.
const WAIT_SLICE: Duration = Duration::from_millis(20);

pub struct Ports {
    pub state: Subscriber<ipc::Service, StateSample, ()>,
    pub torque: Publisher<ipc::Service, TorqueSample, ()>,
    pub control: Subscriber<ipc::Service, ControlCommand, ()>,
    pub hello: Publisher<ipc::Service, Hello, ()>,
    pub state_ready: Listener<ipc::Service>,
    pub torque_ready: Notifier<ipc::Service>,
}

impl Ports {
    pub fn open(node: &Node<ipc::Service>, run: &str) -> Result<Self, protocol::Error> {
        Ok(Self {
            state: protocol::subscriber(node, run, TOPIC_STATE, 16)?,
            torque: protocol::publisher(node, run, TOPIC_TORQUE)?,
            control: protocol::subscriber(node, run, TOPIC_CONTROL, 16)?,
            hello: protocol::publisher(node, run, TOPIC_HELLO)?,
            state_ready: protocol::listener(node, run, EVENT_STATE)?,
            torque_ready: protocol::notifier(node, run, EVENT_TORQUE)?,
        })
    }
}

pub struct Answerer {
    controller: Controller,
    theta_d: Joint,
    /// A setpoint change that takes effect at a given state (deterministic in lockstep).
    pending_setpoint: Option<(u64, Joint)>,
    pub rejected_states: u64,
}

impl Answerer {
    pub fn new(controller: Controller, theta_d: Joint) -> Self {
        Self {
            controller,
            theta_d,
            pending_setpoint: None,
            rejected_states: 0,
        }
    }

    /// Answers states until Stop (returns true) or a signal (returns false).
    pub fn serve(&mut self, ports: &Ports, stop: &AtomicBool) -> Result<bool, Failure> {
        loop {
            protocol::wait_event(&ports.state_ready, WAIT_SLICE)
                .map_err(|e| Failure::transport(format!("waiting for state: {e:?}")))?;
            // Answer every state in order; in steady state there is exactly one.
            loop {
                let received = ports
                    .state
                    .receive()
                    .map_err(|e| Failure::transport(format!("receiving state: {e:?}")))?;
                let Some(sample) = received else { break };
                let state = *sample.payload();
                drop(sample);
                self.answer(ports, &state)?;
            }
            if self.poll_control(ports) {
                return Ok(true);
            }
            if stop.load(Ordering::Relaxed) {
                return Ok(false);
            }
        }
    }

    fn answer(&mut self, ports: &Ports, state: &StateSample) -> Result<(), Failure> {
        let receive_ns = monotonic_ns();
        let x = JointState::new(Joint::from(state.theta), Joint::from(state.omega));
        if !x.is_finite() {
            self.rejected_states += 1;
            return Ok(());
        }
        if let Some((from_seq, theta_d)) = self.pending_setpoint {
            if state.seq >= from_seq {
                self.theta_d = theta_d;
                self.pending_setpoint = None;
            }
        }
        let cmd = self.controller.command(&x, &self.theta_d);
        let torque = TorqueSample {
            seq: state.seq,
            state_stamp_ns: state.stamp_ns,
            receive_ns,
            stamp_ns: monotonic_ns(),
            tau: cmd.tau.into(),
            v: cmd.v.into(),
            theta_d: self.theta_d.into(),
        };
        protocol::send(&ports.torque, torque)
            .map_err(|e| Failure::transport(format!("publishing torque {}: {e:?}", state.seq)))?;
        ports
            .torque_ready
            .notify()
            .map_err(|e| Failure::transport(format!("notifying torque {}: {e:?}", state.seq)))?;
        Ok(())
    }

    /// Applies setpoint commands; true on Stop.
    fn poll_control(&mut self, ports: &Ports) -> bool {
        while let Ok(Some(sample)) = ports.control.receive() {
            let cmd = *sample.payload();
            match cmd.kind {
                CONTROL_STOP => return true,
                CONTROL_SETPOINT if cmd.theta_d.iter().all(|t| t.is_finite()) => {
                    self.pending_setpoint = Some((cmd.apply_at_seq, Joint::from(cmd.theta_d)));
                }
                _ => {}
            }
        }
        false
    }
}
