//! armrt: a two-link planar arm under feedback linearization + one-step MPC, run as a real-time
//! pipeline of separate processes over iceoryx2 shared memory.
//!
//! The math lives here with no I/O, so the plant and controller processes and the in-process
//! reference ([`sim`]) run the same functions and can be compared bit for bit.

pub mod alloc_count;
pub mod box_qp;
pub mod cdr;
pub mod cli;
pub mod compare;
pub mod config;
pub mod control;
pub mod model;
pub mod mpc;
pub mod peer;
pub mod plant_model;
pub mod protocol;
pub mod rt;
pub mod sim;
pub mod timing;
pub mod trajectory;

pub use control::{Command, Controller, GainDesign, GainError, Gains};
pub use model::{ArmParams, Joint, JointState, ParamError};
pub use sim::{Scenario, SimConfig, TickRecord};
