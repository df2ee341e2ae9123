//! Real-time set-up of a process: SCHED_FIFO priority, CPU affinity, locked memory.
//!
//! Every request either takes effect or is an error that says why: a silent downgrade would make a
//! benchmark lie about the configuration it measured.

pub use crate::cli::node_args::RtArgs;
use crate::cli::Failure;

fn os_error(what: &str) -> String {
    format!("{what}: {}", std::io::Error::last_os_error())
}

/// Number of CPUs this process may run on (the affinity mask, not the machine's total).
pub fn available_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Pins the calling process to one CPU.
pub fn pin_to_cpu(cpu: usize) -> Result<(), Failure> {
    // SAFETY: sysconf has no preconditions.
    let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if cpu >= online.max(1) as usize || cpu >= libc::CPU_SETSIZE as usize {
        return Err(Failure::bad_input(format!(
            "--cpu {cpu}: this machine has CPUs 0 to {}",
            online.max(1) - 1
        )));
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET stays within it (checked above).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(Failure::bad_input(os_error(&format!(
                "--cpu {cpu}: sched_setaffinity refused"
            ))));
        }
    }
    Ok(())
}

/// Switches the calling process to SCHED_FIFO at `priority` (1-99).
pub fn set_fifo_priority(priority: i32) -> Result<(), Failure> {
    if !(1..=99).contains(&priority) {
        return Err(Failure::bad_input(format!(
            "--priority {priority}: SCHED_FIFO priorities are 1 to 99"
        )));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: valid sched_param for pid 0 (this process).
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(Failure::bad_input(os_error(&format!(
            "--priority {priority}: SCHED_FIFO refused (needs root or CAP_SYS_NICE, or an RLIMIT_RTPRIO of at least {priority})"
        ))));
    }
    Ok(())
}

/// One malloc arena for the whole process, set before any thread starts. glibc gives each new thread that
/// allocates an arena of its own with 64 MB of address space reserved; under `--mlock` (MCL_FUTURE) that
/// reservation counted as 64 MB locked (VmLck) per process for a signal-handling thread that barely
/// allocates. Nothing here allocates on the tick path, so the shared arena costs no contention there.
pub fn one_malloc_arena() {
    // SAFETY: mallopt only changes allocator tuning. armrt's processes call it before they have a second
    // thread (the node runtime's `run` again, harmlessly); a kit user's main should not start threads first.
    #[cfg(target_env = "gnu")]
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
        // A fixed threshold: large buffers (a log file's chunk and compression buffers) stay mmapped and go
        // back to the OS when freed, instead of glibc raising the threshold and fragmenting the heap with them.
        libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
    }
}

/// Locks all current and future pages in RAM so that no tick waits for a page fault.
pub fn lock_memory() -> Result<(), Failure> {
    // SAFETY: mlockall has no memory-safety preconditions.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(Failure::bad_input(os_error(
            "--mlock: mlockall refused (needs CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK)",
        )));
    }
    Ok(())
}

/// Keeps real-time settings that last while the guard lives: the PM QoS request file, and the CPU's
/// resume latency, written back on drop.
#[derive(Debug)]
pub struct RtGuard {
    _dma_latency: Option<std::fs::File>,
    resume_latency: Option<ResumeLatency>,
}

/// One CPU's `pm_qos_resume_latency_us` as it was before this process changed it.
#[derive(Debug)]
struct ResumeLatency {
    path: std::path::PathBuf,
    previous: String,
}

impl Drop for RtGuard {
    fn drop(&mut self) {
        if let Some(r) = &self.resume_latency {
            // Nothing to do about a failure here: the process is ending.
            let _ = std::fs::write(&r.path, &r.previous);
        }
    }
}

/// Sets `cpu`'s PM QoS resume latency to `us` (0: "n/a", idle states beyond polling are off).
fn hold_cpu_resume_latency(cpu: usize, us: u32) -> Result<ResumeLatency, Failure> {
    let path = std::path::PathBuf::from(format!(
        "/sys/devices/system/cpu/cpu{cpu}/power/pm_qos_resume_latency_us"
    ));
    let what = |e: std::io::Error| {
        Failure::bad_input(format!(
            "--cpu-resume-latency {us}: cannot use {}: {e}",
            path.display()
        ))
    };
    let previous = std::fs::read_to_string(&path).map_err(what)?;
    // In this file "0" means no constraint and "n/a" means no resume latency at all.
    let value = if us == 0 {
        "n/a".to_owned()
    } else {
        us.to_string()
    };
    std::fs::write(&path, value).map_err(what)?;
    Ok(ResumeLatency {
        path,
        previous: previous.trim().to_owned(),
    })
}

/// Opens a PM QoS request for at most `us` µs of CPU wake-up latency; it holds while the file is open.
pub fn hold_cpu_dma_latency(us: u32) -> Result<std::fs::File, Failure> {
    use std::io::Write;
    let path = "/dev/cpu_dma_latency";
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(|e| {
            Failure::bad_input(format!("--cpu-dma-latency {us}: cannot open {path}: {e}"))
        })?;
    let value = i32::try_from(us)
        .map_err(|_| Failure::bad_input(format!("--cpu-dma-latency {us}: too large")))?;
    file.write_all(&value.to_ne_bytes()).map_err(|e| {
        Failure::bad_input(format!("--cpu-dma-latency {us}: cannot write {path}: {e}"))
    })?;
    Ok(file)
}

impl RtArgs {
    /// Applies the options in an order that cannot half-succeed silently: affinity, memory, idle
    /// states, priority. Keep the guard for as long as the settings should hold.
    pub fn apply(&self) -> Result<RtGuard, Failure> {
        if let Some(cpu) = self.cpu {
            pin_to_cpu(cpu)?;
        }
        if self.mlock {
            lock_memory()?;
        }
        let dma_latency = self.cpu_dma_latency.map(hold_cpu_dma_latency).transpose()?;
        let resume_latency = match (self.cpu, self.cpu_resume_latency) {
            (Some(cpu), Some(us)) => Some(hold_cpu_resume_latency(cpu, us)?),
            _ => None,
        };
        let guard = RtGuard {
            _dma_latency: dma_latency,
            resume_latency,
        };
        if let Some(priority) = self.priority {
            set_fifo_priority(priority)?;
        }
        Ok(guard)
    }

    /// A short description for the report ("fifo:80 cpu:1 mlock" or "default").
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some(p) = self.priority {
            parts.push(format!("fifo:{p}"));
        }
        if let Some(c) = self.cpu {
            parts.push(format!("cpu:{c}"));
        }
        if self.mlock {
            parts.push("mlock".to_owned());
        }
        if let Some(us) = self.cpu_dma_latency {
            parts.push(format!("dma-latency:{us}us"));
        }
        if let Some(us) = self.cpu_resume_latency {
            parts.push(format!("resume-latency:{us}us"));
        }
        if parts.is_empty() {
            "default".to_owned()
        } else {
            parts.join(" ")
        }
    }
}
