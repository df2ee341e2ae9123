//! armrt: a two-link planar arm under feedback linearization + one-step MPC, run as a real-time
//! pipeline of separate processes over iceoryx2 shared memory.
//!
//! The layout says what each part is:
//! - [`math`]: the seed report's model and laws, pure functions with no I/O (re-exported at the top:
//!   `armrt::model`, `armrt::control`, …), so every process and the in-process reference run the same code;
//! - [`node`]: the node runtime a plant or controller process is built on (transport seam, handshake,
//!   clock master, newest-state rule, real-time set-up, the allocation window);
//! - [`protocol`]: the wire payloads and services, the contract of docs/protocol.md;
//! - [`log`]: the supervisor's MCAP log: how each message is encoded, the recorder, the reader;
//! - [`cli`], [`config`]: options, exit statuses and TOML configuration shared by every process;
//! - [`report`]: the run's report as types (the supervisor writes it, tests and tools read it back);
//! - [`setup`]: the command lines of armrt's own plant and controller (their physics and law options);
//! - [`sim`], [`compare`], [`metrics`]: the in-process reference loop, the figures compared across laws, and a
//!   run's score (tracking error, settling, misses) that the sweep tabulates;
//! - [`timing`]: the clock and latency statistics everything above uses;
//! - [`urdf`]: the arm as a 3D viewer draws it (its URDF and link frames).

pub mod cli;
pub mod compare;
pub mod config;
pub mod log;
pub mod math;
pub mod metrics;
pub mod node;
pub mod protocol;
pub mod report;
pub mod setup;
pub mod sim;
pub mod sweep;
pub mod timing;
pub mod urdf;

pub use log::cdr;
pub use math::{box_qp, control, law, model, mpc, plant_model, scenario, trajectory};
pub use node::{alloc_count, rt};

pub use control::{Command, Controller, GainDesign, GainError, Gains};
pub use model::{ArmParams, Joint, JointState, ParamError};
pub use sim::{Scenario, SimConfig, TickRecord};
