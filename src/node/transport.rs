//! The transport seam: what a node needs from the wire, and its two implementations. iceoryx2 carries a
//! run between processes; [`crate::node::memory`] carries it inside one process with the same ordering,
//! so the same node code runs in a process and in a unit test.

use crate::protocol::{self, Error};
use core::fmt::Debug;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::Duration;

/// A fixed-size wire payload (docs/protocol.md).
pub trait Payload: Debug + ZeroCopySend + Copy + 'static {}
impl<T: Debug + ZeroCopySend + Copy + 'static> Payload for T {}

/// Sends one topic's samples by copy. Never blocks: a full subscriber loses its oldest sample.
pub trait Outbox<P> {
    fn send(&self, value: P) -> Result<(), Error>;
}

/// Receives one topic's samples in order, oldest first; `None` when none is waiting.
pub trait Inbox<P> {
    fn receive(&self) -> Result<Option<P>, Error>;
}

/// Tells a sleeping peer that a sample is waiting.
pub trait Doorbell {
    fn ring(&self) -> Result<(), Error>;
}

/// Sleeps (bounded) until a peer rings.
pub trait Bell {
    fn wait(&self, timeout: Duration) -> Result<(), Error>;
    /// [`Bell::wait`] whose timeout ends on time, to the microsecond: for a wait that ends at a deadline.
    fn wait_precisely(&self, timeout: Duration) -> Result<(), Error> {
        self.wait(timeout)
    }
}

/// Opens a run's ports. Each port knows how to connect itself before the loop (iceoryx2 connects
/// lazily, and connecting allocates).
pub trait Transport {
    type Out<P: Payload>: Outbox<P> + Connect;
    type In<P: Payload>: Inbox<P> + Connect;
    type Ring: Doorbell + Connect;
    type Wait: Bell;
    fn publisher<P: Payload>(&self, topic: &str) -> Result<Self::Out<P>, Error>;
    fn subscriber<P: Payload>(&self, topic: &str, buffer: usize) -> Result<Self::In<P>, Error>;
    fn notifier(&self, event: &str) -> Result<Self::Ring, Error>;
    fn listener(&self, event: &str) -> Result<Self::Wait, Error>;
    /// The clock of the samples' stamps: CLOCK_MONOTONIC, except in-process (the in-memory transport).
    fn now_ns() -> u64
    where
        Self: Sized,
    {
        crate::node::clock::monotonic_ns()
    }
}

/// Establishes a port's connections now, outside the tick loop.
pub trait Connect {
    fn connect_now(&self) -> Result<(), Error>;
}

/// A run's iceoryx2 services (armrt/<run>/<topic>) with the QoS of [`protocol::topic_qos`].
pub struct Iceoryx2 {
    pub node: Node<ipc::Service>,
    pub run: String,
}

impl Iceoryx2 {
    /// A node named for `role` in `run` (checks /dev/shm has room first). A plant or controller refuses to
    /// join a run whose role another live process has already ([`protocol::RoleTaken`]), before it opens a
    /// port: it would not replace that one, only disturb its run.
    pub fn open(role: &str, run: &str) -> Result<Self, Error> {
        let node = protocol::node(role, run)?;
        if protocol::Role::from_name(role).is_some() {
            protocol::claim_role(&node, role, run)?;
        }
        Ok(Self {
            node,
            run: run.to_owned(),
        })
    }
}

impl Transport for Iceoryx2 {
    type Out<P: Payload> = Publisher<ipc::Service, P, ()>;
    type In<P: Payload> = Subscriber<ipc::Service, P, ()>;
    type Ring = Notifier<ipc::Service>;
    type Wait = Listener<ipc::Service>;
    fn publisher<P: Payload>(&self, topic: &str) -> Result<Self::Out<P>, Error> {
        protocol::publisher(&self.node, &self.run, topic)
    }
    fn subscriber<P: Payload>(&self, topic: &str, buffer: usize) -> Result<Self::In<P>, Error> {
        protocol::subscriber(&self.node, &self.run, topic, buffer)
    }
    fn notifier(&self, event: &str) -> Result<Self::Ring, Error> {
        protocol::notifier(&self.node, &self.run, event)
    }
    fn listener(&self, event: &str) -> Result<Self::Wait, Error> {
        protocol::listener(&self.node, &self.run, event)
    }
}

impl<P: Payload> Outbox<P> for Publisher<ipc::Service, P, ()> {
    #[inline]
    fn send(&self, value: P) -> Result<(), Error> {
        protocol::send(self, value).map_err(|e| format!("{e:?}").into())
    }
}

impl<P: Payload> Inbox<P> for Subscriber<ipc::Service, P, ()> {
    #[inline]
    fn receive(&self) -> Result<Option<P>, Error> {
        match Subscriber::<ipc::Service, P, ()>::receive(self) {
            Ok(sample) => Ok(sample.map(|s| *s.payload())),
            Err(e) => Err(format!("{e:?}").into()),
        }
    }
}

impl Doorbell for Notifier<ipc::Service> {
    #[inline]
    fn ring(&self) -> Result<(), Error> {
        self.notify()
            .map(|_| ())
            .map_err(|e| format!("{e:?}").into())
    }
}

impl Bell for Listener<ipc::Service> {
    #[inline]
    fn wait(&self, timeout: Duration) -> Result<(), Error> {
        protocol::wait_event(self, timeout).map_err(|e| format!("{e:?}").into())
    }

    /// iceoryx2's timed wait is a socket receive timeout (SO_RCVTIMEO), which the kernel rounds up to
    /// its tick (4 ms at 250 Hz, seen as a 5 ms wait ending 4.4 ms late): ppoll(2) on the listener's
    /// descriptor ends on a high-resolution timer instead, then the notifications are drained.
    fn wait_precisely(&self, timeout: Duration) -> Result<(), Error> {
        use iceoryx2::prelude::FileDescriptorBased;
        // SAFETY: the descriptor stays the listener's, open, for the call; ppoll only reads it.
        let fd = unsafe { self.file_descriptor().native_handle() };
        let mut poll = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let time = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let ready = unsafe { libc::ppoll(&mut poll, 1, &time, core::ptr::null()) };
        if ready < 0 && std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
            return Err(
                format!("ppoll on the listener: {}", std::io::Error::last_os_error()).into(),
            );
        }
        if ready > 0 {
            self.try_wait(|_| {}).map_err(|e| format!("{e:?}"))?;
        }
        Ok(())
    }
}

impl<P: Payload> Connect for Publisher<ipc::Service, P, ()> {
    fn connect_now(&self) -> Result<(), Error> {
        protocol::connect_now(&[self])
    }
}

impl<P: Payload> Connect for Subscriber<ipc::Service, P, ()> {
    fn connect_now(&self) -> Result<(), Error> {
        protocol::connect_now(&[self])
    }
}

impl Connect for Notifier<ipc::Service> {
    fn connect_now(&self) -> Result<(), Error> {
        protocol::connect_now(&[self])
    }
}
