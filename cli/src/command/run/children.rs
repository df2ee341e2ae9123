//! The run's processes as the launcher sees them: started, watched until they end, stopped on a signal.
//! The processes keep the safety design themselves (docs/protocol.md, "When a process dies"); the
//! launcher only decides when the others must be stopped and what the run's exit status is.

use armrt::cli::{exit, Failure};
use std::io::{BufRead, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// After the supervisor has ended a run (it sent Stop), the others get this long to finish.
const GRACE: Duration = Duration::from_secs(6);
/// SIGTERM, then SIGKILL after this long.
const TERM_GRACE: Duration = Duration::from_secs(2);
/// How often the launcher looks at its children: it is no real-time process.
const POLL: Duration = Duration::from_millis(20);

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    Exit(i32),
    Signal(i32),
}

impl Ended {
    /// "exit 3" or "killed by SIGKILL".
    pub fn describe(self) -> String {
        match self {
            Self::Exit(code) => format!("exit {code}"),
            Self::Signal(signal) => format!("killed by {}", signal_name(signal)),
        }
    }

    /// Bad input, or a command that cannot be run: the run cannot happen, nobody need wait for it.
    fn refused(self) -> bool {
        matches!(self, Self::Exit(2 | 126 | 127))
    }
}

fn signal_name(signal: i32) -> String {
    let name = match signal {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGALRM => "SIGALRM",
        libc::SIGTERM => "SIGTERM",
        libc::SIGUSR1 => "SIGUSR1",
        libc::SIGUSR2 => "SIGUSR2",
        _ => return format!("SIG{signal}"),
    };
    name.to_owned()
}

/// One child: its role's name ("supervisor", "controller", "plant", "link") and how it ended.
pub struct Process {
    pub name: &'static str,
    child: Child,
    pub ended: Option<Ended>,
}

impl Process {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Looks without waiting.
    fn poll(&mut self) -> Option<Ended> {
        if self.ended.is_none() {
            if let Ok(Some(status)) = self.child.try_wait() {
                self.ended = Some(match status.signal() {
                    Some(signal) => Ended::Signal(signal),
                    None => Ended::Exit(status.code().unwrap_or(1)),
                });
            }
        }
        self.ended
    }

    fn signal(&self, signal: i32) {
        if self.ended.is_none() {
            // SAFETY: kill(2) on a child of this process that has not been reaped (its pid is still ours).
            unsafe { libc::kill(self.child.id() as i32, signal) };
        }
    }
}

/// Starts `command` as the child `name`: SIGINT and SIGPIPE as a fresh process has them (a launcher
/// started in the background by a non-interactive shell has SIGINT ignored, and children inherit that),
/// and pinned to `cpu` if given.
pub fn spawn(
    name: &'static str,
    mut command: Command,
    cpu: Option<usize>,
    stderr: Stdio,
) -> Result<Process, Failure> {
    command.stdin(Stdio::null()).stderr(stderr);
    // SAFETY: only async-signal-safe calls (signal, sched_setaffinity) between fork and exec.
    unsafe {
        command.pre_exec(move || {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
            if let Some(cpu) = cpu {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    let program = format!("{:?}", command.get_program());
    let child = command
        .spawn()
        .map_err(|e| Failure::bad_input(format!("cannot start the {name} ({program}): {e}")))?;
    Ok(Process {
        name,
        child,
        ended: None,
    })
}

/// Copies the supervisor's stderr to the launcher's, line by line, and notes when the run has started
/// (its "run R started:" line): a peer that fails before then never connected.
pub fn forward_supervisor(process: &mut Process, run: &str) -> Arc<AtomicBool> {
    let started = Arc::new(AtomicBool::new(false));
    let Some(stderr) = process.child.stderr.take() else {
        return started;
    };
    let flag = Arc::clone(&started);
    let needle = format!("run {run} started: ");
    std::thread::spawn(move || {
        let mut out = std::io::stderr();
        for line in std::io::BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if line.contains(&needle) {
                flag.store(true, Ordering::SeqCst);
            }
            let _ = writeln!(out, "{line}");
        }
    });
    started
}

/// Why the launcher stopped watching.
#[derive(Debug, PartialEq, Eq)]
pub enum Watched {
    /// Every child ended by itself (or after the supervisor's grace).
    Ended,
    /// SIGINT or SIGTERM to the launcher.
    Interrupted,
}

/// Watches the children until they have all ended. A child's death stops nobody (the processes keep the
/// safety design) except: a refusal (nothing can run), a plant or controller that fails before the run
/// started (it never connected), or the supervisor ending without ending the run (nothing records).
pub fn watch(
    children: &mut [Process],
    run: &str,
    started: &AtomicBool,
    interrupted: &AtomicBool,
    say: &dyn Fn(&str),
) -> Watched {
    let mut grace_until: Option<Instant> = None;
    loop {
        if interrupted.load(Ordering::SeqCst) {
            stop_all(children);
            return Watched::Interrupted;
        }
        let mut stop = false;
        for child in children.iter_mut() {
            let was_running = child.ended.is_none();
            let Some(ended) = child.poll() else { continue };
            if !was_running {
                continue;
            }
            if ended != Ended::Exit(0) {
                say(&format!("the {} ended: {}", child.name, ended.describe()));
            }
            let early = !started.load(Ordering::SeqCst)
                && matches!(child.name, "plant" | "controller")
                && ended != Ended::Exit(0);
            if early {
                say(&format!(
                    "the {} failed before run {run} started: stopping the run",
                    child.name
                ));
                stop = true;
            } else if ended.refused() {
                stop = true;
            } else if child.name == "supervisor" {
                // It sends Stop when it ends a run (0) and after a dead peer (3), a full disk (4) or a blown
                // budget (6); after anything else (killed, transport failure, crash) the others are on their own.
                if matches!(ended, Ended::Exit(0 | 3 | 4 | 6)) {
                    grace_until = Some(Instant::now() + GRACE);
                } else {
                    say(&format!(
                        "nothing records or ends run {run} without the supervisor: stopping the plant and the controller"
                    ));
                    stop = true;
                }
            }
        }
        if stop {
            stop_all(children);
            return Watched::Ended;
        }
        if children.iter().all(|c| c.ended.is_some()) {
            return Watched::Ended;
        }
        if grace_until.is_some_and(|at| Instant::now() >= at) {
            say(&format!(
                "still running {} s after the supervisor ended: stopping them",
                GRACE.as_secs()
            ));
            stop_all(children);
            return Watched::Ended;
        }
        std::thread::sleep(POLL);
    }
}

/// SIGTERM to every child still running, then SIGKILL to whoever is left after [`TERM_GRACE`]; waits for
/// them all.
pub fn stop_all(children: &mut [Process]) {
    stop_with(children, libc::SIGTERM);
}

/// As [`stop_all`], with `first` instead of SIGTERM (the link stops on SIGINT).
pub fn stop_with(children: &mut [Process], first: i32) {
    for child in children.iter() {
        child.signal(first);
    }
    let began = Instant::now();
    while children.iter_mut().any(|c| c.poll().is_none()) {
        if began.elapsed() >= TERM_GRACE {
            for child in children.iter() {
                child.signal(libc::SIGKILL);
            }
            for child in children.iter_mut() {
                if child.ended.is_none() {
                    let _ = child.child.wait();
                    let _ = child.poll();
                    child.ended.get_or_insert(Ended::Signal(libc::SIGKILL));
                }
            }
            return;
        }
        std::thread::sleep(POLL);
    }
}

/// The run's exit status: 2 if any process refused its input (nothing ran); otherwise the first failure
/// in launch order (the supervisor's names the run's outcome), a death by a signal counting as a dead
/// peer (3). Also the failures, as "controller (killed by SIGKILL)".
pub fn status(children: &[Process]) -> (u8, Vec<String>) {
    let ended: Vec<(&str, Ended)> = children
        .iter()
        .map(|c| (c.name, c.ended.unwrap_or(Ended::Signal(libc::SIGKILL))))
        .collect();
    let failed: Vec<String> = ended
        .iter()
        .filter(|(_, e)| *e != Ended::Exit(0))
        .map(|(name, e)| format!("{name} ({})", e.describe()))
        .collect();
    if ended.iter().any(|(_, e)| e.refused()) {
        return (exit::BAD_INPUT, failed);
    }
    let first = ended.iter().find_map(|(_, e)| match e {
        Ended::Exit(0) => None,
        Ended::Exit(code) => Some(u8::try_from(*code).unwrap_or(1)),
        Ended::Signal(_) => Some(exit::PEER),
    });
    (first.unwrap_or(0), failed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ended(name: &'static str, how: Ended) -> Process {
        let mut child = Command::new("true").spawn().expect("true");
        let _ = child.wait();
        Process {
            name,
            child,
            ended: Some(how),
        }
    }

    #[test]
    fn a_refusal_anywhere_is_status_2_whatever_the_supervisor_said() {
        let children = [
            ended("supervisor", Ended::Exit(3)),
            ended("controller", Ended::Exit(0)),
            ended("plant", Ended::Exit(2)),
        ];
        assert_eq!(status(&children).0, 2);
    }

    #[test]
    fn the_supervisors_status_names_the_run_and_a_signal_death_is_a_dead_peer() {
        let children = [
            ended("supervisor", Ended::Exit(6)),
            ended("controller", Ended::Signal(libc::SIGKILL)),
            ended("plant", Ended::Exit(0)),
        ];
        let (code, failed) = status(&children);
        assert_eq!(code, 6);
        assert_eq!(
            failed,
            ["supervisor (exit 6)", "controller (killed by SIGKILL)"]
        );
        let killed = [ended("supervisor", Ended::Signal(libc::SIGKILL))];
        assert_eq!(status(&killed).0, 3);
        assert_eq!(status(&[ended("plant", Ended::Exit(0))]).0, 0);
    }
}
