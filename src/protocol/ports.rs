//! Opening a run's services and ports over iceoryx2: nodes, publishers, subscribers, events, and the
//! refusals a peer gets (another payload type, a signal while opening, no room in /dev/shm).

use super::*;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;

/// The run's service name for `topic`, as text (for messages) and as iceoryx2's type.
fn iceoryx2_service_name(run: &str, topic: &str) -> Result<(String, ServiceName), Error> {
    let name = service_name(run, topic);
    let parsed = name
        .as_str()
        .try_into()
        .map_err(|e| format!("service name {name:?}: {e:?}"))?;
    Ok((name, parsed))
}

/// Publishers per publish-subscribe service: the topic's own (plant, controller or supervisor) and one
/// more (a link or a monitor).
pub const MAX_PUBLISHERS: usize = 2;

/// Opens (or creates) one run's publish-subscribe service with the QoS every armrt process uses.
///
/// Every peer must ask for the same settings or lower: iceoryx2 treats them as minimum requirements.
pub fn open_topic<S: iceoryx2::service::Service, T: Debug + ZeroCopySend + 'static>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Result<PubSubFactory<S, T, ()>, Error> {
    let (name, service_name) = iceoryx2_service_name(run, topic)?;
    let qos = topic_qos(topic);
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(qos.subscriber_max_buffer)
        .subscriber_max_borrowed_samples(4)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(8)
        .open_or_create()
        .map_err(|e| {
            use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError;
            use iceoryx2::service::builder::publish_subscribe::{
                PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
            };
            match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes,
                ) => {
                    let mismatch: Error =
                        Box::new(TypeMismatch(type_mismatch::<T>(&name, &service_name)));
                    return mismatch;
                }
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::Interrupt,
                )
                | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                    PublishSubscribeCreateError::Interrupt,
                ) => return Box::new(Interrupted),
                _ => {}
            }
            format!(
                "cannot open service {name:?} for {}: {e:?}",
                core::any::type_name::<T>()
            )
            .into()
        })
}

/// SIGINT or SIGTERM came while the service was being opened: the process was told to stop before its
/// run started, which is no error of its own.
#[derive(Debug, Clone, Copy, thiserror::Error)]
#[error(
    "stopped by SIGINT or SIGTERM while opening its shared-memory services, before the run started"
)]
pub struct Interrupted;

/// A service exists with another payload type: a peer of another protocol version or layout.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{0}")]
pub struct TypeMismatch(pub String);

/// Explains an `IncompatibleTypes` refusal: which payload or header differs from what this process
/// expects, read from the existing service's static configuration.
fn type_mismatch<T: ZeroCopySend>(name: &str, service_name: &ServiceName) -> String {
    use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
    let expected_payload = TypeDetail::new::<T>(TypeVariant::FixedSize);
    let expected_header = TypeDetail::new::<()>(TypeVariant::FixedSize);
    let describe = |d: &TypeDetail| {
        format!(
            "{:?} ({} bytes, alignment {}{})",
            d.type_name().to_string(),
            d.size(),
            d.alignment(),
            if d.variant() == TypeVariant::Dynamic {
                ", dynamic slice"
            } else {
                ""
            }
        )
    };
    let found = <ipc::Service as iceoryx2::service::Service>::details(
        service_name,
        Config::global_config(),
        iceoryx2::service::messaging_pattern::MessagingPattern::PublishSubscribe,
    );
    let mut diffs = Vec::new();
    if let Ok(Some(details)) = found {
        let existing = details
            .static_details
            .publish_subscribe()
            .message_type_details();
        for (what, theirs, ours) in [
            ("payload", &existing.payload, &expected_payload),
            ("user header", &existing.user_header, &expected_header),
        ] {
            if theirs != ours {
                let mut how = Vec::new();
                if theirs.type_name() != ours.type_name() {
                    how.push("type name");
                }
                if theirs.size() != ours.size() {
                    how.push("size");
                }
                if theirs.alignment() != ours.alignment() {
                    how.push("alignment");
                }
                if theirs.variant() != ours.variant() {
                    how.push("fixed-size/slice");
                }
                diffs.push(format!(
                    "its {what} is {}, this process expects {} (differs in {})",
                    describe(theirs),
                    describe(ours),
                    how.join(", ")
                ));
            }
        }
    }
    if diffs.is_empty() {
        diffs.push(format!(
            "this process expects the payload {}",
            describe(&expected_payload)
        ));
    }
    format!(
        "service {name:?} exists with another message type: {}. A peer built against another armrt protocol \
         version or payload layout created it; see docs/protocol.md for the types of protocol version {PROTOCOL_VERSION}",
        diffs.join("; ")
    )
}

pub fn publisher<S: iceoryx2::service::Service, T: Debug + ZeroCopySend + 'static>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Result<Publisher<S, T, ()>, Error> {
    let service = open_topic::<_, T>(node, run, topic)?;
    service
        .publisher_builder()
        .max_loaned_samples(2)
        .create()
        .map_err(|e| -> Error {
            use iceoryx2::port::publisher::PublisherCreateError;
            if matches!(e, PublisherCreateError::ExceedsMaxSupportedPublishers) {
                // iceoryx2's limit is the protocol's: on hello, the run's plant and controller.
                return Box::new(RoleTaken(format!(
                    "cannot create a publisher on {}: it has the {MAX_PUBLISHERS} publishers a run allows \
                     already (is another plant or controller in run {run}?)",
                    service_name(run, topic)
                )));
            }
            format!("cannot create publisher on {topic}: {e:?}").into()
        })
}

pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    run: &str,
    topic: &str,
    buffer: usize,
) -> Result<Subscriber<ipc::Service, T, ()>, Error> {
    let service = open_topic::<_, T>(node, run, topic)?;
    service
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| format!("cannot create subscriber on {topic}: {e:?}").into())
}

fn open_event<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, Error> {
    let (name, service_name) = iceoryx2_service_name(run, topic)?;
    node.service_builder(&service_name)
        .event()
        .max_notifiers(4)
        .max_listeners(4)
        .max_nodes(8)
        .open_or_create()
        .map_err(|e| format!("cannot open event service {name:?}: {e:?}").into())
}

pub fn notifier<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Result<Notifier<S>, Error> {
    open_event(node, run, topic)?
        .notifier_builder()
        .create()
        .map_err(|e| format!("cannot create notifier on {topic}: {e:?}").into())
}

pub fn listener(
    node: &Node<ipc::Service>,
    run: &str,
    topic: &str,
) -> Result<Listener<ipc::Service>, Error> {
    open_event(node, run, topic)?
        .listener_builder()
        .create()
        .map_err(|e| format!("cannot create listener on {topic}: {e:?}").into())
}

/// A node for one armrt process. Signal handling stays with the process (signal-hook), and iceoryx2 only
/// logs errors, so its start-up warning about a missing config file does not look like a fault.
pub fn node(role: &str, run: &str) -> Result<Node<ipc::Service>, Error> {
    node_of::<ipc::Service>(role, run)
}

/// [`node`] for another iceoryx2 service variant (the link's thread-safe ports: the same shared memory).
pub fn node_of<S: iceoryx2::service::Service>(role: &str, run: &str) -> Result<Node<S>, Error> {
    check_shared_memory_space(SHM_DIR, MIN_SHM_FREE_BYTES)?;
    set_log_level(LogLevel::Error);
    let name = format!("armrt-{role}-{run}");
    let node_name: NodeName = name
        .as_str()
        .try_into()
        .map_err(|e| format!("node name {name:?}: {e:?}"))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| {
            let why = unusable_iceoryx2_folder().unwrap_or_default();
            format!("cannot create iceoryx2 node {name:?}: {e:?}{why}").into()
        })
}

/// iceoryx2's folder in /tmp is made by the first user to run (mode 0750): after a run as root, another user
/// cannot create a node, and iceoryx2 says only `InternalError`. What to do, when that is the cause.
fn unusable_iceoryx2_folder() -> Option<String> {
    use std::os::unix::fs::MetadataExt as _;
    const FOLDER: &str = "/tmp/iceoryx2";
    let meta = std::fs::metadata(FOLDER).ok()?;
    let path = std::ffi::CString::new(FOLDER).ok()?;
    // SAFETY: access(2) reads a NUL-terminated path and nothing else.
    if unsafe { libc::access(path.as_ptr(), libc::W_OK | libc::X_OK) } == 0 {
        return None;
    }
    Some(format!(
        ": iceoryx2's folder {FOLDER} (owner uid {}, mode {:o}) is not writable by this user, so an earlier run \
         as another user made it; run as that user, or remove the folder while no run is going on \
         (sudo rm -rf {FOLDER})",
        meta.uid(),
        meta.mode() & 0o7777
    ))
}

/// Where iceoryx2 0.10 keeps its shared memory on Linux.
const SHM_DIR: &str = "/dev/shm";

/// Free space a process needs on /dev/shm: a whole 1 kHz run touched 7.3 MB of it here (`du -sk /dev/shm`
/// during a run), one process alone less than 4 MB.
pub const MIN_SHM_FREE_BYTES: u64 = 8 << 20;

/// iceoryx2 sizes its segments with ftruncate, which succeeds on a full tmpfs; the first write to a page
/// that has no room then kills the process with SIGBUS, without a word. Refuse to start instead.
pub fn check_shared_memory_space(dir: &str, needed: u64) -> Result<(), Error> {
    let path = std::ffi::CString::new(dir).map_err(|e| format!("{dir}: {e}"))?;
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a valid C string and a statvfs struct to fill.
    if unsafe { libc::statvfs(path.as_ptr(), &mut stat) } != 0 {
        // Not there (another platform layout): nothing to check; iceoryx2 reports what it cannot create.
        return Ok(());
    }
    // u64 on 64-bit Linux, narrower on some other targets.
    #[allow(clippy::useless_conversion)]
    let free = u64::from(stat.f_bavail).saturating_mul(u64::from(stat.f_frsize));
    if free < needed {
        return Err(format!(
            "{dir} has {} kB free, and an armrt process needs about {} kB of shared memory: free some \
             (stale iox2_* files of dead runs?) or enlarge it",
            free / 1024,
            needed / 1024
        )
        .into());
    }
    Ok(())
}

/// Establishes every pending connection now, before the tick loop, so that connection set-up (which
/// allocates and maps memory) is not paid inside the first ticks.
pub fn connect_now(
    ports: &[&dyn iceoryx2::port::update_connections::UpdateConnections],
) -> Result<(), Error> {
    for port in ports {
        port.update_connections()
            .map_err(|e| format!("cannot connect to the peers' ports: {e:?}"))?;
    }
    Ok(())
}

/// Publishes one sample by copy (the payloads are small and `Copy`); no allocation.
#[inline]
pub fn send<T: Debug + ZeroCopySend + Copy + 'static>(
    publisher: &Publisher<ipc::Service, T, ()>,
    value: T,
) -> Result<(), iceoryx2::port::SendError> {
    publisher.send_copy(value).map(|_| ())
}

/// Waits (bounded) for an event and drains it. A signal interrupting the wait is a normal wake-up:
/// the caller's loop then sees its stop flag.
#[inline]
pub fn wait_event(
    listener: &Listener<ipc::Service>,
    timeout: core::time::Duration,
) -> Result<(), iceoryx2::port::listener::ListenerWaitError> {
    use iceoryx2::port::listener::ListenerWaitError;
    match listener.timed_wait(|_| {}, timeout) {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(e),
    }
}
