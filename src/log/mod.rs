//! The log format: which message goes on which MCAP channel ([`format`]), its CDR encoding ([`cdr`]), and
//! reading a log back ([`read`]).

pub mod cdr;
pub mod format;
pub mod read;
