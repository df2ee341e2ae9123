//! The two directions of the link. Out: wake on the host's events (or every poll), take what the local
//! roles published and put it on Zenoh. In: take what the other hosts put and publish it into this host's
//! iceoryx2, ringing the topic's event. A sample crosses as its payload's bytes, tagged with the payload's
//! type name (`armrt.StateSample.v1`): a peer of another protocol version or layout is refused by name
//! and size, as iceoryx2 refuses it on one host.

use crate::routes::Route;
use armrt::cli::{exit, Failure};
use armrt::node::transport::{Connect, Iceoryx2, Inbox, Payload, Transport};
use armrt::protocol::{
    ControlCommand, ControllerStats, Hello, LoggerProgress, PeerInfo, StateSample, TickReport,
    TorqueSample, CONTROL_BUFFER, LOGGER_BUFFER, TOPIC_CONTROL, TOPIC_CONTROLLER_STATS,
    TOPIC_HELLO, TOPIC_INFO, TOPIC_LOGGED, TOPIC_STATE, TOPIC_TICK, TOPIC_TORQUE,
};
use iceoryx2::prelude::*;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::sample::Locality;
use zenoh::Wait;

/// A protocol payload, carried as its bytes. Only the protocol's own types are: each is `#[repr(C)]`
/// with explicit padding (no byte is uninitialized) and made of integers, floats and byte arrays (every
/// bit pattern is a value), so the byte view and its reverse are sound. `tests::payloads_have_no_padding`
/// keeps the first promise checked.
///
/// # Safety
/// Implement only for a type with both properties.
pub unsafe trait Wire: Payload {}
unsafe impl Wire for StateSample {}
unsafe impl Wire for TorqueSample {}
unsafe impl Wire for TickReport {}
unsafe impl Wire for ControllerStats {}
unsafe impl Wire for ControlCommand {}
unsafe impl Wire for Hello {}
unsafe impl Wire for PeerInfo {}
unsafe impl Wire for LoggerProgress {}

fn bytes_of<P: Wire>(value: &P) -> &[u8] {
    // SAFETY: `Wire` (no uninitialized bytes); the slice borrows `value`.
    unsafe { std::slice::from_raw_parts((value as *const P).cast::<u8>(), size_of::<P>()) }
}

fn from_bytes<P: Wire>(bytes: &[u8]) -> Option<P> {
    // SAFETY: `Wire` (every bit pattern is a value); the length is checked, alignment not needed.
    (bytes.len() == size_of::<P>()).then(|| unsafe { bytes.as_ptr().cast::<P>().read_unaligned() })
}

/// The tag a sample crosses with: its payload's iceoryx2 type name.
fn type_name<P: Wire>() -> &'static str {
    // SAFETY: only reads the name the protocol's derive gave the type.
    unsafe { <P as ZeroCopySend>::type_name() }
}

fn encoding<P: Wire>() -> Encoding {
    Encoding::APPLICATION_OCTET_STREAM.with_schema(type_name::<P>())
}

/// Calls `$f::<Payload>($args)` with the payload type of `$topic`.
macro_rules! with_payload {
    ($topic:expr, $f:ident, $($args:expr),*) => {
        match $topic {
            TOPIC_STATE => $f::<StateSample>($($args),*),
            TOPIC_TORQUE => $f::<TorqueSample>($($args),*),
            TOPIC_TICK => $f::<TickReport>($($args),*),
            TOPIC_CONTROLLER_STATS => $f::<ControllerStats>($($args),*),
            TOPIC_CONTROL => $f::<ControlCommand>($($args),*),
            TOPIC_HELLO => $f::<Hello>($($args),*),
            TOPIC_INFO => $f::<PeerInfo>($($args),*),
            TOPIC_LOGGED => $f::<LoggerProgress>($($args),*),
            other => unreachable!("no route for topic {other}"),
        }
    };
}

/// The link's queue on a topic: deep on the per-tick ones (a lockstep burst up to the logger's lead
/// loses nothing), the protocol's own elsewhere.
fn buffer(topic: &str) -> usize {
    match topic {
        TOPIC_CONTROL => CONTROL_BUFFER,
        TOPIC_LOGGED => 1,
        TOPIC_HELLO | TOPIC_INFO => 64,
        _ => LOGGER_BUFFER,
    }
}

trait Source {
    fn take(&self) -> Result<Option<Vec<u8>>, Failure>;
}

struct Local<P, I> {
    inbox: I,
    payload: PhantomData<P>,
}

impl<P: Wire, I: Inbox<P>> Source for Local<P, I> {
    fn take(&self) -> Result<Option<Vec<u8>>, Failure> {
        self.inbox
            .receive()
            .map(|sample| sample.map(|value| bytes_of(&value).to_vec()))
            .map_err(|e| Failure::transport(format!("receiving a local sample: {e}")))
    }
}

fn source<P: Wire>(transport: &Iceoryx2, topic: &str) -> Result<Box<dyn Source>, Failure> {
    let inbox = transport
        .subscriber::<P>(topic, buffer(topic))
        .map_err(Failure::open_ports)?;
    inbox.connect_now().map_err(Failure::transport)?;
    Ok(Box::new(Local {
        inbox,
        payload: PhantomData::<P>,
    }))
}

/// This host's topics for roles elsewhere.
pub struct Exporter<'s> {
    routes: Vec<(
        &'static Route,
        Box<dyn Source>,
        zenoh::pubsub::Publisher<'s>,
    )>,
    listeners: Vec<iceoryx2::port::listener::Listener<ipc::Service>>,
}

fn declare_publisher<'s, P: Wire>(
    session: &'s zenoh::Session,
    key: String,
) -> zenoh::Result<zenoh::pubsub::Publisher<'s>> {
    session
        .declare_publisher(key)
        .encoding(encoding::<P>())
        // Lossless while the connection lasts; the plant never waits on the link, only this thread does.
        .congestion_control(CongestionControl::Block)
        // No batching: each sample leaves at once.
        .express(true)
        // Never to this link's own subscriber (it matches the run's every key): only other hosts'.
        .allowed_destination(Locality::Remote)
        .wait()
}

impl<'s> Exporter<'s> {
    pub fn open(
        transport: &Iceoryx2,
        session: &'s zenoh::Session,
        run: &str,
        routes: &[&'static Route],
    ) -> Result<Self, Failure> {
        let mut out = Vec::new();
        let mut listeners = Vec::new();
        for &route in routes {
            let source = with_payload!(route.topic, source, transport, route.topic)?;
            let key = route.key(run);
            let publisher = with_payload!(route.topic, declare_publisher, session, key.clone())
                .map_err(|e| Failure::transport(format!("declaring {key} on Zenoh: {e}")))?;
            if let Some(event) = route.event {
                listeners.push(transport.listener(event).map_err(Failure::open_ports)?);
            }
            out.push((route, source, publisher));
        }
        Ok(Self {
            routes: out,
            listeners,
        })
    }

    /// Forwards until `stop`; returns the samples sent.
    pub fn run(&self, poll: Duration, stop: &AtomicBool) -> Result<u64, Failure> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| Failure::transport(format!("creating the link's wait set: {e:?}")))?;
        let guards = self
            .listeners
            .iter()
            .map(|l| waitset.attach_notification(l))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| {
                Failure::transport(format!("attaching an event to the wait set: {e:?}"))
            })?;
        let mut batch: Vec<(usize, Vec<u8>)> = Vec::with_capacity(64);
        let mut sent = 0u64;
        while !stop.load(Ordering::Relaxed) {
            if guards.is_empty() {
                std::thread::sleep(poll);
            } else {
                waitset
                    .wait_and_process_once_with_timeout(|_| CallbackProgression::Stop, poll)
                    .map_err(|e| Failure::transport(format!("waiting for local samples: {e:?}")))?;
            }
            // The samples leave first; the rings, only wake-ups, are taken after (their system calls off
            // the sample's path). One published between the two rang a bell just taken: look once more.
            sent += self.forward(&mut batch)?;
            for listener in &self.listeners {
                let _ = listener.try_wait(|_| {});
            }
            sent += self.forward(&mut batch)?;
        }
        Ok(sent)
    }

    /// Sends what is queued here; returns how many.
    fn forward(&self, batch: &mut Vec<(usize, Vec<u8>)>) -> Result<u64, Failure> {
        // Read in the reverse of the protocol's causal order, send in that order: whatever a role
        // published before a sample read here is already queued when the earlier topics are read,
        // so it leaves first (a command before the progress and the state it applies to).
        for (i, (_, source, _)) in self.routes.iter().enumerate().rev() {
            while let Some(bytes) = source.take()? {
                batch.push((i, bytes));
            }
        }
        batch.sort_by_key(|(i, _)| *i);
        let mut sent = 0;
        for (i, bytes) in batch.drain(..) {
            let (route, _, publisher) = &self.routes[i];
            publisher.put(bytes).wait().map_err(|e| {
                Failure::transport(format!("sending {} over Zenoh: {e}", route.topic))
            })?;
            sent += 1;
        }
        Ok(sent)
    }
}

/// The inbound side publishes from Zenoh's receive callback, on Zenoh's thread: thread-safe iceoryx2
/// ports (the same shared memory as the processes' `ipc` ones), no hand-off to a thread of the link's.
type Shared = iceoryx2::service::ipc_threadsafe::Service;

trait Sink: Send + Sync {
    fn publish(&self, bytes: &[u8], encoding: &Encoding) -> Result<(), Failure>;
}

struct Remote<P: Wire> {
    topic: &'static str,
    outbox: iceoryx2::port::publisher::Publisher<Shared, P, ()>,
    ring: Option<iceoryx2::port::notifier::Notifier<Shared>>,
    encoding: Encoding,
}

impl<P: Wire + Send + Sync> Sink for Remote<P> {
    fn publish(&self, bytes: &[u8], encoding: &Encoding) -> Result<(), Failure> {
        let value = (encoding == &self.encoding)
            .then(|| from_bytes::<P>(bytes))
            .flatten()
            .ok_or_else(|| Failure {
                code: exit::PEER,
                message: format!(
                    "a sample on {} is {encoding} of {} bytes, this link expects {} of {} bytes: a peer of \
                     another armrt protocol version or payload layout (docs/protocol.md)",
                    self.topic,
                    bytes.len(),
                    self.encoding,
                    size_of::<P>()
                ),
            })?;
        self.outbox
            .send_copy(value)
            .map_err(|e| Failure::transport(format!("publishing {} here: {e:?}", self.topic)))?;
        if let Some(ring) = &self.ring {
            ring.notify()
                .map_err(|e| Failure::transport(format!("ringing {}: {e:?}", self.topic)))?;
        }
        Ok(())
    }
}

fn sink<P: Wire + Send + Sync>(
    node: &Node<Shared>,
    run: &str,
    route: &'static Route,
) -> Result<Box<dyn Sink>, Failure> {
    let outbox = armrt::protocol::publisher::<Shared, P>(node, run, route.topic)
        .map_err(Failure::open_ports)?;
    armrt::protocol::connect_now(&[&outbox]).map_err(Failure::transport)?;
    let ring = match route.event {
        Some(event) => Some(
            armrt::protocol::notifier::<Shared>(node, run, event).map_err(Failure::open_ports)?,
        ),
        None => None,
    };
    Ok(Box::new(Remote {
        topic: route.topic,
        outbox,
        ring,
        encoding: encoding::<P>(),
    }))
}

/// The other hosts' topics for roles here.
pub struct Importer {
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
    received: Arc<AtomicU64>,
    failure: Arc<Mutex<Option<Failure>>>,
    /// Declared after the subscriber: the ports in its callback go before their node.
    _node: Node<Shared>,
}

impl Importer {
    /// A sample of a topic this host does not import (its own, or another's) is left alone; one of the
    /// wrong type ends the link (exit status 3), as a mismatched type ends an armrt process.
    pub fn open(
        session: &zenoh::Session,
        run: &str,
        routes: &[&'static Route],
        stop: Arc<AtomicBool>,
    ) -> Result<Self, Failure> {
        let node =
            armrt::protocol::node_of::<Shared>("link-in", run).map_err(Failure::transport)?;
        let mut sinks = Vec::new();
        for &route in routes {
            sinks.push((
                route.key(run),
                with_payload!(route.topic, sink, &node, run, route)?,
            ));
        }
        let received = Arc::new(AtomicU64::new(0));
        let failure = Arc::new(Mutex::new(None));
        let (count, failed) = (Arc::clone(&received), Arc::clone(&failure));
        // One subscriber for the run keeps the order the samples came in, across topics.
        let key = armrt::protocol::service_name(run, "*");
        let subscriber = session
            .declare_subscriber(key.clone())
            // What this host's own link sends is not for this host.
            .allowed_origin(Locality::Remote)
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let Some((_, sink)) = sinks.iter().find(|(k, _)| k == key) else {
                    return;
                };
                match sink.publish(&sample.payload().to_bytes(), sample.encoding()) {
                    Ok(()) => {
                        count.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        if let Ok(mut first) = failed.lock() {
                            first.get_or_insert(e);
                        }
                        stop.store(true, Ordering::Relaxed);
                    }
                }
            })
            .wait()
            .map_err(|e| Failure::transport(format!("subscribing to {key} on Zenoh: {e}")))?;
        Ok(Self {
            subscriber: Some(subscriber),
            received,
            failure,
            _node: node,
        })
    }

    /// Until `stop`; returns the samples received, or what ended the link.
    pub fn run(mut self, stop: &AtomicBool) -> Result<u64, Failure> {
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(20));
        }
        if let Some(subscriber) = self.subscriber.take() {
            subscriber
                .undeclare()
                .wait()
                .map_err(|e| Failure::transport(format!("undeclaring the subscriber: {e}")))?;
        }
        let failure = self.failure.lock().ok().and_then(|mut f| f.take());
        match failure {
            Some(failure) => Err(failure),
            None => Ok(self.received.load(Ordering::Relaxed)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payloads_have_no_padding() {
        // Field by field (docs/protocol.md): the sum of the fields' sizes is the type's size.
        assert_eq!(size_of::<StateSample>(), 4 * 8 + 3 * 16 + 2 * 4);
        assert_eq!(size_of::<TorqueSample>(), 4 * 8 + 3 * 16 + 2 * 8);
        assert_eq!(size_of::<TickReport>(), 6 * 8 + 16 + 2 * 4 + 8);
        assert_eq!(size_of::<ControlCommand>(), 2 * 4 + 8 + 16 + 2 * 8 + 24);
        assert_eq!(size_of::<LoggerProgress>(), 8);
        assert_eq!(size_of::<Hello>(), 4 * 4 + 2 * 8);
        assert_eq!(size_of::<ControllerStats>(), 2 * 8 + 2 * 4 + 8 + 2 * 4 + 8);
        assert_eq!(
            size_of::<PeerInfo>(),
            4 * 4 + 4 * 8 + armrt::protocol::PEER_INFO_TEXT
        );
    }

    #[test]
    fn a_sample_crosses_as_its_bytes_and_comes_back_equal() {
        let state = StateSample {
            seq: 7,
            stamp_ns: 11,
            nominal_ns: 13,
            sim_time: 0.007,
            theta: [0.1, -0.2],
            omega: [f64::MIN_POSITIVE, -0.0],
            tau_applied: [1.5, -2.5],
            flags: 3,
            reserved: 0,
        };
        assert_eq!(from_bytes::<StateSample>(bytes_of(&state)), Some(state));
    }

    #[test]
    fn bytes_of_another_length_are_refused() {
        let progress = LoggerProgress { ticks_logged: 9 };
        let mut bytes = bytes_of(&progress).to_vec();
        bytes.push(0);
        assert_eq!(from_bytes::<LoggerProgress>(&bytes), None);
        assert_eq!(from_bytes::<LoggerProgress>(&bytes[..4]), None);
    }

    #[test]
    fn the_tag_is_the_iceoryx2_type_name_with_its_version() {
        assert_eq!(
            encoding::<ControlCommand>().to_string(),
            "application/octet-stream;armrt.Control.v2"
        );
    }
}
