//! The recommended real-time configuration (docs/timing.md, "The recommended configuration"): plant and
//! controller on the last CPU under SCHED_FIFO, the plant (the clock master) above the controller so that
//! an overrunning controller cannot keep it from waking, mlock, only that CPU polling when idle; the
//! supervisor on CPU 0 at normal priority.

use super::options::RtChoice;
use armrt::cli::Failure;

/// The plant's SCHED_FIFO priority: the clock master that applies the fallback and runs the watchdog.
pub const PLANT_PRIORITY: u8 = 81;
/// The controller's, below the plant's on their shared CPU.
pub const CONTROLLER_PRIORITY: u8 = 80;
/// A process locks about 14 MB; the limit an unprivileged user needs for mlockall, kB.
const MLOCK_NEEDED_KB: u64 = 65_536;

/// Where the processes of a run go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Placement {
    /// The recommended configuration; plant and controller on `cpu`.
    RealTime { cpu: usize },
    /// Normal priority, no pinning, no mlock; `why` says why not real-time when it was not asked for.
    Plain { why: Option<String> },
}

impl Placement {
    /// What `choice` gives on this machine for this user.
    pub fn choose(choice: RtChoice) -> Result<Self, Failure> {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let permitted = permitted(cpus);
        match (choice, permitted) {
            (RtChoice::Off, _) => Ok(Self::Plain { why: None }),
            (_, Ok(())) => Ok(Self::RealTime { cpu: cpus - 1 }),
            (RtChoice::Auto, Err(why)) => Ok(Self::Plain { why: Some(why) }),
            (RtChoice::Insist, Err(why)) => Err(Failure::bad_input(format!(
                "--rt is not permitted here ({why}); run as root, or use --no-rt"
            ))),
        }
    }

    /// The launcher's first line: how this run is placed, and what that costs.
    pub fn describe(&self) -> String {
        match self {
            Self::RealTime { cpu } => format!(
                "real-time configuration: plant and controller on CPU {cpu} under SCHED_FIFO \
                 {PLANT_PRIORITY} (plant) / {CONTROLLER_PRIORITY} (controller) with mlock and idle polling on \
                 that CPU, supervisor on CPU 0 (--no-rt for a plain run; a --plant or --controller command gets \
                 none of it unless given in --plant-args/--controller-args)"
            ),
            Self::Plain { why: Some(why) } => format!(
                "unprivileged run ({why}): no SCHED_FIFO, pinning or mlock, so the OS may wake the plant late \
                 and a few deadline misses are likely (docs/timing.md); run as root (or with CAP_SYS_NICE and \
                 CAP_IPC_LOCK) for the real-time configuration"
            ),
            Self::Plain { why: None } => {
                "plain run (--no-rt): normal priority, no pinning, no mlock".to_owned()
            }
        }
    }

    /// The built-in plant's real-time options.
    pub fn plant_options(&self) -> Vec<String> {
        match self {
            Self::RealTime { cpu } => words(&format!(
                "--cpu {cpu} --priority {PLANT_PRIORITY} --mlock --cpu-resume-latency 0"
            )),
            Self::Plain { .. } => Vec::new(),
        }
    }

    /// The built-in controller's real-time options.
    pub fn controller_options(&self) -> Vec<String> {
        match self {
            Self::RealTime { cpu } => words(&format!(
                "--cpu {cpu} --priority {CONTROLLER_PRIORITY} --mlock"
            )),
            Self::Plain { .. } => Vec::new(),
        }
    }

    /// The supervisor's CPU, if it is pinned.
    pub fn supervisor_cpu(&self) -> Option<usize> {
        match self {
            Self::RealTime { .. } => Some(0),
            Self::Plain { .. } => None,
        }
    }

    /// The real-time CPU's resume-latency file and its value now: the plant writes the old value back
    /// when it exits, and the launcher does if the plant was killed.
    pub fn resume_latency(&self) -> Option<ResumeLatency> {
        let Self::RealTime { cpu } = self else {
            return None;
        };
        let file = format!("/sys/devices/system/cpu/cpu{cpu}/power/pm_qos_resume_latency_us");
        let before = std::fs::read_to_string(&file).ok()?.trim().to_owned();
        Some(ResumeLatency { file, before })
    }
}

/// A CPU's PM QoS resume latency as it was before the run.
#[derive(Debug)]
pub struct ResumeLatency {
    file: String,
    before: String,
}

impl ResumeLatency {
    /// Writes the value back if something (a killed plant) left it changed.
    pub fn restore(&self) {
        let now = std::fs::read_to_string(&self.file).unwrap_or_default();
        if now.trim() != self.before {
            let _ = std::fs::write(&self.file, &self.before);
        }
    }
}

fn words(text: &str) -> Vec<String> {
    text.split_whitespace().map(str::to_owned).collect()
}

/// May this user run the recommended configuration? Two CPUs, SCHED_FIFO at the plant's priority, and
/// enough lockable memory for mlockall.
fn permitted(cpus: usize) -> Result<(), String> {
    if cpus < 2 {
        return Err("one CPU only".into());
    }
    if !fifo_permitted(PLANT_PRIORITY) {
        return Err("SCHED_FIFO not permitted".into());
    }
    if has_ipc_lock() {
        return Ok(());
    }
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes into the struct given.
    if unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut limit) } != 0 {
        return Err("mlock limit unknown".into());
    }
    if limit.rlim_cur == libc::RLIM_INFINITY || limit.rlim_cur / 1024 >= MLOCK_NEEDED_KB {
        Ok(())
    } else {
        Err(format!("mlock limit {} kB", limit.rlim_cur / 1024))
    }
}

/// Tries SCHED_FIFO on a thread of its own, which then ends: the launcher itself stays as it was.
fn fifo_permitted(priority: u8) -> bool {
    std::thread::spawn(move || {
        let param = libc::sched_param {
            sched_priority: i32::from(priority),
        };
        // SAFETY: sets this short-lived thread's own scheduling policy.
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) == 0 }
    })
    .join()
    .unwrap_or(false)
}

/// CAP_IPC_LOCK (bit 14 of the effective capabilities; root has it) lifts the mlock limit.
fn has_ipc_lock() -> bool {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .is_some_and(|caps| caps >> 14 & 1 == 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plant_is_placed_above_the_controller_on_their_shared_cpu() {
        let placement = Placement::RealTime { cpu: 1 };
        let plant = placement.plant_options();
        let controller = placement.controller_options();
        let priority = |options: &[String]| {
            let at = options
                .iter()
                .position(|o| o == "--priority")
                .expect("--priority");
            options[at + 1].parse::<u8>().expect("a number")
        };
        assert!(priority(&plant) > priority(&controller));
        assert_eq!(plant[..2], controller[..2], "the same --cpu");
        assert!(placement
            .describe()
            .contains("SCHED_FIFO 81 (plant) / 80 (controller)"));
    }

    #[test]
    fn a_plain_run_asked_for_says_so_and_gives_no_real_time_option() {
        let placement = Placement::choose(RtChoice::Off).expect("always possible");
        assert_eq!(placement, Placement::Plain { why: None });
        assert!(placement.plant_options().is_empty() && placement.controller_options().is_empty());
        assert!(placement.describe().starts_with("plain run (--no-rt)"));
    }
}
