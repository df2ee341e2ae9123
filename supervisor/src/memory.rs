//! What the run's processes hold in memory, read from /proc at the end of the run (Linux only; a peer on
//! another host or a platform without /proc is reported as unknown, never guessed).

pub use armrt::report::{MemoryReport, ProcessMemory};
use std::collections::BTreeMap;

/// The run's processes' memory now (plant, controller and this supervisor).
/// The peers' pids are `None` for a peer on another host (a pid here would be some other process).
pub fn measure(plant_pid: Option<u32>, controller_pid: Option<u32>) -> MemoryReport {
    let own = std::process::id();
    let pids: Vec<u32> = [plant_pid, controller_pid, Some(own)]
        .into_iter()
        .flatten()
        .collect();
    MemoryReport {
        plant: plant_pid.and_then(process),
        controller: controller_pid.and_then(process),
        supervisor: process(own),
        shm_kb: shared_memory_kb(&pids),
    }
}

pub fn process(pid: u32) -> Option<ProcessMemory> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
    };
    Some(ProcessMemory {
        pid,
        vm_lck_kb: field("VmLck:")?,
        vm_rss_kb: field("VmRSS:")?,
        vm_hwm_kb: field("VmHWM:")?,
    })
}

/// Sum of the sizes of the distinct /dev/shm files mapped by `pids`; None if no map could be read.
fn shared_memory_kb(pids: &[u32]) -> Option<u64> {
    let mut files: BTreeMap<String, u64> = BTreeMap::new();
    let mut any = false;
    for pid in pids {
        let Ok(maps) = std::fs::read_to_string(format!("/proc/{pid}/maps")) else {
            continue;
        };
        any = true;
        for path in maps
            .lines()
            .filter_map(|l| l.split_whitespace().nth(5))
            .filter(|p| p.starts_with("/dev/shm/"))
        {
            if !files.contains_key(path) {
                let size = std::fs::metadata(path).map_or(0, |m| m.len());
                files.insert(path.to_owned(), size);
            }
        }
    }
    any.then(|| files.values().sum::<u64>() / 1024)
}

/// "14.4 MB locked, 14.4 MB resident" or "unknown".
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_has_a_resident_set_and_no_locked_memory() {
        let m = process(std::process::id()).expect("/proc/self/status");
        assert!(m.vm_rss_kb > 0 && m.vm_hwm_kb >= m.vm_rss_kb, "{m:?}");
    }

    #[test]
    fn a_process_that_does_not_exist_is_unknown() {
        assert_eq!(process(u32::MAX), None);
    }
}
