//! The log format: which message goes on which MCAP channel ([`format`]), its CDR encoding ([`cdr`]), and
//! recording it ([`recorder`], through [`mcap_writer`], compressed by [`codec`]) and reading it back ([`read`]).

pub mod cdr;
pub mod codec;
pub mod format;
pub mod mcap_writer;
pub mod pairing;
pub mod read;
pub mod recorder;
