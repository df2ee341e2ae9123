//! The live view: a Foxglove WebSocket server (the `foxglove` crate's) on the supervisor's side, never in
//! a real-time loop. Every message the recorder writes goes to it too, on the same topic, schema and log
//! time (k·T) as in the MCAP. Each client has its own bounded queue on the server's threads, and a client
//! too slow to keep up loses its own oldest messages: logging to it never waits. Clients may publish
//! changes on [`STEER_TOPIC`] (JSON); the session decides on each and answers the client.

use armrt::log::format::{Channel, CHANNELS, ROBOT_DESCRIPTION};
use foxglove::websocket::{Capability, ChannelView, Client, ClientChannel, ServerListener, Status};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Where clients publish changes: `{"theta_d": [θ1, θ2]}`, `{"zeta": ζ, "omega0": ω0}` or
/// `{"k1": k1, "k2": k2}` (k3 = k1 unless given), as JSON.
pub const STEER_TOPIC: &str = "/armrt/steer";

/// Messages per client the server holds before it drops that client's oldest: 2 s of a 1 kHz run's
/// per-tick channels.
const BACKLOG: usize = 16_384;

/// Requests from all clients waiting for the session, at most: three seconds' worth of its 20 a second.
/// The session takes none while it waits for its peers or after the run, so a client flooding then is
/// refused at once instead of growing the supervisor's memory.
pub const REQUEST_QUEUE: usize = 64;

/// The largest request taken, bytes: a change is a line of JSON.
pub const MAX_REQUEST_BYTES: usize = 4096;

/// One message a client published, for the session to decide on.
pub struct Request {
    pub client: Client,
    /// The client's channel topic (only [`STEER_TOPIC`] is taken).
    pub topic: String,
    pub payload: Vec<u8>,
}

impl Request {
    pub fn source(&self) -> String {
        format!("foxglove client {}", self.client.id())
    }

    /// Answers the client that sent this request.
    pub fn answer(&self, accepted: bool, message: &str) {
        let status = if accepted {
            Status::info(message)
        } else {
            Status::error(message)
        };
        self.client.send_status(status);
    }
}

/// How long the end of a run waits for the server to close its connections: a client that reads nothing
/// cannot take its close frame, and must not hold the supervisor's exit.
const STOP_WAIT: Duration = Duration::from_secs(1);

/// The encoded URDF and its log time, shared with the server's listener.
type SharedUrdf = Arc<Mutex<Option<(Vec<u8>, u64)>>>;

struct Listener {
    requests: mpsc::SyncSender<Request>,
    /// Requests refused before the session saw them (queue full or too large).
    turned_away: Arc<AtomicU64>,
    /// The encoded URDF (`/robot_description`) and its log time, once the plant described its arm: a
    /// client that subscribes gets it at once, whenever it connected.
    arm: SharedUrdf,
    robot_description: Arc<RawChannel>,
}

impl ServerListener for Listener {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.topic() != ROBOT_DESCRIPTION.topic {
            return;
        }
        if let Ok(arm) = self.arm.lock() {
            if let Some((data, log_time)) = arm.as_ref() {
                self.robot_description.log_with_meta_to_sink(
                    data,
                    PartialMetadata {
                        log_time: Some(*log_time),
                    },
                    client.sink_id(),
                );
            }
        }
    }

    fn on_message_data(&self, client: Client, channel: &ClientChannel, payload: &[u8]) {
        if payload.len() > MAX_REQUEST_BYTES {
            self.turned_away.fetch_add(1, Ordering::Relaxed);
            client.send_status(Status::error(format!(
                "refused: {} bytes, more than {MAX_REQUEST_BYTES} for a change (not logged)",
                payload.len()
            )));
            return;
        }
        let request = Request {
            client,
            topic: channel.topic.clone(),
            payload: payload.to_vec(),
        };
        match self.requests.try_send(request) {
            Ok(()) => {}
            Err(mpsc::TrySendError::Full(request)) => {
                self.turned_away.fetch_add(1, Ordering::Relaxed);
                request.answer(
                    false,
                    &format!(
                        "refused: {REQUEST_QUEUE} requests already wait for the supervisor (not logged)"
                    ),
                );
            }
            // The session has ended when nobody receives: the request has no run to change.
            Err(mpsc::TrySendError::Disconnected(_)) => {}
        }
    }
}

pub struct Live {
    /// The server holds its context weakly: it must live as long as the server.
    _context: Arc<Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    /// By [`Channel::index`].
    channels: Vec<Arc<RawChannel>>,
    requests: mpsc::Receiver<Request>,
    turned_away: Arc<AtomicU64>,
    arm: SharedUrdf,
}

impl Live {
    /// Listens on `host:port` (port 0: any free one, see [`Self::port`]).
    pub fn start(host: &str, port: u16) -> Result<Self, String> {
        let context = Context::new();
        let channels = CHANNELS
            .iter()
            .map(|c| {
                context
                    .channel_builder(c.topic)
                    .message_encoding("cdr")
                    .schema(Schema::new(c.schema_name, "ros2msg", c.schema.as_bytes()))
                    .build_raw()
                    .map_err(|e| format!("live channel {}: {e}", c.topic))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let (tx, requests) = mpsc::sync_channel(REQUEST_QUEUE);
        let arm = Arc::new(Mutex::new(None));
        let turned_away = Arc::new(AtomicU64::new(0));
        let listener = Listener {
            requests: tx,
            turned_away: Arc::clone(&turned_away),
            arm: Arc::clone(&arm),
            robot_description: Arc::clone(&channels[ROBOT_DESCRIPTION.index]),
        };
        let server = WebSocketServer::new()
            .name("armrt")
            .bind(host, port)
            .context(&context)
            .capabilities([Capability::ClientPublish])
            .supported_encodings(["json"])
            .message_backlog_size(BACKLOG)
            .listener(Arc::new(listener))
            .start_blocking()
            .map_err(|e| format!("cannot start the live view on {host}:{port}: {e}"))?;
        Ok(Self {
            _context: context,
            server: Some(server),
            channels,
            requests,
            turned_away,
            arm,
        })
    }

    /// The encoded URDF at `log_time_ns`: sent to every client as it subscribes to `/robot_description`.
    pub fn set_arm(&self, data: &[u8], log_time_ns: u64) {
        if let Ok(mut arm) = self.arm.lock() {
            *arm = Some((data.to_vec(), log_time_ns));
        }
    }

    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, |s| s.port())
    }

    /// Streams one encoded message to every client subscribed to its channel.
    pub fn log(&self, channel: &Channel, data: &[u8], log_time_ns: u64) {
        if let Some(raw) = self.channels.get(channel.index) {
            raw.log_with_meta(
                data,
                PartialMetadata {
                    log_time: Some(log_time_ns),
                },
            );
        }
    }

    /// The requests clients sent since the last call.
    pub fn requests(&self) -> impl Iterator<Item = Request> + '_ {
        self.requests.try_iter()
    }
}

impl Drop for Live {
    /// Stops the server and waits up to [`STOP_WAIT`] for its connections to close.
    fn drop(&mut self) {
        let turned_away = self.turned_away.load(Ordering::Relaxed);
        if turned_away > 0 {
            eprintln!(
                "armrt-supervisor: {turned_away} live requests refused unqueued (not logged): {REQUEST_QUEUE} were waiting, or one was over {MAX_REQUEST_BYTES} bytes"
            );
        }
        if let Some(server) = self.server.take() {
            let shutdown = server.stop();
            let (done, closed) = mpsc::channel();
            std::thread::spawn(move || {
                shutdown.wait_blocking();
                let _ = done.send(());
            });
            let _ = closed.recv_timeout(STOP_WAIT);
        }
    }
}

impl armrt::log::recorder::Tap for Live {
    fn log(&self, channel: &Channel, data: &[u8], log_time_ns: u64) {
        Live::log(self, channel, data, log_time_ns);
    }
    fn set_arm(&self, data: &[u8], log_time_ns: u64) {
        Live::set_arm(self, data, log_time_ns);
    }
}
