//! armrt: one front door. The log and study tools are its subcommands; the pipeline's own programs
//! (armrt-plant, armrt-controller, armrt-supervisor, armrt-link) stay small executables of their own, and
//! `armrt plant ARGS…` runs the one beside this executable, as iceoryx2's `iox2` reaches its `iox2-<cmd>`.

mod command;

fn main() -> std::process::ExitCode {
    armrt::cli::end_quietly_on_a_closed_pipe();
    command::dispatch(std::env::args_os().skip(1).collect())
}
