//! The wire contract between plant, controller and supervisor (docs/protocol.md is its prose form).
//!
//! Payloads are fixed-size `#[repr(C)]` structs with explicit padding and an explicit iceoryx2 type name
//! that carries the protocol version: a peer built against another layout or version is refused by
//! iceoryx2 when it opens the service (`IncompatibleTypes`), it cannot silently misread the bytes.

mod names;
mod payload;
mod ports;
mod role;

pub use names::*;
pub use payload::*;
pub use ports::*;
pub use role::*;

/// Bumped whenever a payload layout or the tick protocol changes. Each type name carries the version of
/// its own layout (`armrt.Control.v2`): version 2 added gain changes to the control command and the arm's
/// geometry and the peer's capabilities to the peer description.
pub const PROTOCOL_VERSION: u32 = 2;

pub type Error = Box<dyn std::error::Error + Send + Sync>;
