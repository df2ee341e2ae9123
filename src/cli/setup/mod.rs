//! The command lines of armrt's own plant and controller, in the library: armrt-plant and armrt-controller parse
//! them, and so does armrt sim, which runs a sweep's points in-process with exactly the meaning the reproduce
//! command's processes give them.

pub mod law;
pub mod plant;
