//! The math of the seed report: arm model and integrator, gain design, feedback linearization, the
//! one-step and constrained MPC, reference trajectories. Pure functions and small structs with no I/O;
//! the one clock read is the constrained MPC's solve budget.

pub mod box_qp;
pub mod control;
pub mod law;
pub mod model;
pub mod mpc;
pub mod plant_model;
pub mod scenario;
pub mod trajectory;
pub mod urdf;
