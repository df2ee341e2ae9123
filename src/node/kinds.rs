//! The node runtime's choices (how to wait, what a miss gets, whose clock): plain values, which the command
//! line (crate::cli::node_args) and the runtime both take.

/// How a node waits for its peer's next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Sleep on the peer's ready event (no CPU use while idle).
    Block,
    /// Poll the queue in a tight loop: lowest latency, one CPU fully busy.
    Spin,
}

/// What the plant applies when the torque for the last state missed its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fallback {
    /// Keep the last applied torque.
    Hold,
    /// Apply zero torque.
    Zero,
}

/// Realtime ticks on the clock, or lockstep on each torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Absolute-deadline periodic ticks on CLOCK_MONOTONIC.
    Realtime,
    /// Wait for each torque instead of the clock: deterministic, as fast as the processes go.
    Lockstep,
}

/// How the realtime plant waits for t_k.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// clock_nanosleep to t_k (absolute).
    Sleep,
    /// clock_nanosleep to t_k − spin margin, then spin on the clock to t_k: trades CPU for jitter.
    Hybrid,
}

/// Whose clock a torque's deadline is judged on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TorqueClock {
    /// The controller's publish stamp: one host, one CLOCK_MONOTONIC. The plant looks at the torque
    /// only when it wakes for the next tick.
    Controller,
    /// When the torque arrived here, on the plant's clock: the plant waits for each torque until its
    /// deadline. For a controller on another host, whose clock means nothing here.
    Arrival,
}

#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub enum MissKind {
    /// Nothing came: the fallback, and the watchdog's torque timeout runs on.
    #[default]
    Missing,
    /// It came after the deadline: the fallback, but the torque timeout sees an answer.
    Late,
}
