//! The log format: how the supervisor's MCAP log encodes each message.

pub mod cdr;
