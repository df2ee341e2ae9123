//! The log format: which message goes on which MCAP channel ([`format`]), its CDR encoding ([`cdr`]), and
//! writing it ([`write`], through [`mcap_writer`]) and reading it back ([`read`]).

pub mod cdr;
pub mod format;
pub mod mcap_writer;
pub mod pairing;
pub mod read;
pub mod write;
