//! The log format: which message goes on which MCAP channel ([`format`]), its CDR encoding ([`cdr`]), and
//! writing it ([`write`]) and reading it back ([`read`]).

pub mod cdr;
pub mod format;
pub mod read;
pub mod write;
