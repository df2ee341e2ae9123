//! armrt: a two-link planar arm under feedback linearization + one-step MPC, run as a real-time
//! pipeline of separate processes over iceoryx2 shared memory.
//!
//! Each folder names its layer (docs/layout.md):
//! - [`math`]: the seed report's model and laws, pure functions with no I/O (re-exported at the top:
//!   `armrt::model`, `armrt::control`, …), so every process and the in-process reference run the same code;
//!   and the arm as a 3D viewer draws it ([`math::urdf`]);
//! - [`protocol`]: the wire payloads and services, the contract of docs/protocol.md;
//! - [`node`]: the node runtime a plant or controller process is built on (transport seam, handshake,
//!   clock master, newest-state rule, real-time set-up, the allocation window, the clock);
//! - [`log`]: the supervisor's MCAP log: how each message is encoded, the recorder, the reader;
//! - [`report`]: the run's report as types (the supervisor writes it, tests and tools read it back) and its
//!   latency statistics;
//! - [`study`]: the in-process reference loop, sweep points, a run's score, laws compared;
//! - [`cli`]: options, exit statuses and TOML configuration shared by every process, and the command lines
//!   of armrt's own plant and controller.

pub mod cli;
pub mod log;
pub mod math;
pub mod node;
pub mod protocol;
pub mod report;
pub mod study;

pub use log::cdr;
pub use math::{box_qp, control, law, model, mpc, plant_model, scenario, trajectory};
pub use node::{alloc_count, rt};

pub use control::{Command, Controller, GainDesign, GainError, Gains};
pub use model::{ArmParams, Joint, JointState, ParamError};
pub use study::sim::{Scenario, SimConfig, TickRecord};
