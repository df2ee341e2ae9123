//! Every test that uses tests/common, one module per file, in one test binary: tests/common and the link of
//! armrt, iceoryx2 and mcap happen once, not once per file. Test names keep their file as their first part
//! (`pipeline::…`, `faults::timing_sensitive::…`), so `cargo test --test integration pipeline::` runs one file.

mod common;

mod bad_input;
mod build_reuse;
mod config;
mod distributed;
mod faults;
mod launcher;
mod live_view;
mod log_diff;
mod log_readers;
mod log_split;
mod misses;
mod mujoco_plant;
mod pipeline;
mod plant_variants;
mod plot;
mod protocol;
mod python_kit;
mod readme;
mod replay;
mod rust_kit;
mod safety_net;
mod swap;
mod sweep;
mod timing;
mod urdf;
