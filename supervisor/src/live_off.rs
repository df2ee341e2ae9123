//! The live view when armrt-supervisor is built without it (the `live` feature, which brings the Foxglove
//! server and its async runtime): `--live` is refused with the command that builds it, and nothing else of
//! the supervisor changes. `scripts/run.sh --live` builds with the feature.

use armrt::log::format::Channel;

/// Where clients publish changes (as in the live build, so the session's code is one).
pub const STEER_TOPIC: &str = "/armrt/steer";

/// A request no client can send here: this build serves none.
pub struct Request {
    pub topic: String,
    pub payload: Vec<u8>,
    never: std::convert::Infallible,
}

impl Request {
    pub fn source(&self) -> String {
        match self.never {}
    }

    pub fn answer(&self, _accepted: bool, _message: &str) {
        match self.never {}
    }
}

/// Never made: [`Live::start`] refuses.
pub struct Live {
    never: std::convert::Infallible,
}

impl Live {
    pub fn start(host: &str, port: u16) -> Result<Self, String> {
        Err(format!(
            "--live {host}:{port}: this armrt-supervisor was built without the live view; build it with \
             `cargo build --release -p armrt-supervisor --features live` (scripts/run.sh --live does)"
        ))
    }

    pub fn set_arm(&self, _data: &[u8], _log_time_ns: u64) {
        match self.never {}
    }

    pub fn port(&self) -> u16 {
        match self.never {}
    }

    pub fn log(&self, _channel: &Channel, _data: &[u8], _log_time_ns: u64) {
        match self.never {}
    }

    pub fn requests(&self) -> std::iter::Empty<Request> {
        match self.never {}
    }
}

impl Drop for Live {
    /// As the live build's: the server stops where the session drops it.
    fn drop(&mut self) {
        match self.never {}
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
