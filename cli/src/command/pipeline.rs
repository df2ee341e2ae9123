//! `armrt plant|controller|supervisor|link ARGS…`: the pipeline's own programs, each a small executable
//! that carries nothing it does not use. The front door replaces itself with the one beside it (an
//! installed copy finds its siblings in its own folder), or the one on PATH.

use armrt::cli::exit;
use std::ffi::OsString;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::ExitCode;

pub fn plant(args: Vec<OsString>) -> ExitCode {
    exec("armrt-plant", args)
}

pub fn controller(args: Vec<OsString>) -> ExitCode {
    exec("armrt-controller", args)
}

pub fn supervisor(args: Vec<OsString>) -> ExitCode {
    exec("armrt-supervisor", args)
}

pub fn link(args: Vec<OsString>) -> ExitCode {
    exec("armrt-link", args)
}

/// Where `program` is: beside this executable, else on PATH.
pub fn sibling(program: &str) -> Option<PathBuf> {
    let beside = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|dir| dir.join(program)))
        .filter(|path| path.is_file());
    beside.or_else(|| {
        std::env::var_os("PATH").and_then(|path| {
            std::env::split_paths(&path)
                .map(|dir| dir.join(program))
                .find(|candidate| candidate.is_file())
        })
    })
}

/// Replaces this process with `program` (its pid, signals and exit status are the program's own).
fn exec(program: &str, args: Vec<OsString>) -> ExitCode {
    let Some(path) = sibling(program) else {
        eprintln!(
            "armrt: error: {program} is neither beside this executable nor on PATH \
             (build it: cargo build --release -p {program})"
        );
        return ExitCode::from(exit::BAD_INPUT);
    };
    let error = std::process::Command::new(&path)
        .arg0(program)
        .args(args.into_iter().skip(1))
        .exec();
    eprintln!("armrt: error: cannot run {}: {error}", path.display());
    ExitCode::from(exit::BAD_INPUT)
}
