//! Studies of the control law, in-process: the reference loop (sim), a sweep point run from its axes
//! (sweep), a run's score (metrics), and the figures compared across laws (compare).

pub mod compare;
pub mod metrics;
pub mod sim;
pub mod sweep;
