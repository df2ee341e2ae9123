//! The tests that launch no process and need no tests/common, in one test binary: the model, the law and the
//! node runtime over the in-memory transport. scripts/mutants.sh runs this binary on every mutant.

mod control;
mod model;
mod mpc_prediction;
mod node_runtime;
mod parsing_props;
mod plant_model;
mod reference;
mod trajectory;
