//! Where the processes of a run execute (`coupler run --placement`, docs/protocol.md §8).
//!
//! The solvers of a coupled step take turns (§4.2: the fluid computes while the grains wait, and
//! the other way round), so one CPU can carry both. Sharing it keeps that CPU busy through every
//! hand-over, where solvers on CPUs of their own each leave theirs idle half of the step; on a
//! VM an idle vCPU is given back to the host, and the solver that wakes on it computes slower
//! (the measured effect is in docs/performance.md). Placement changes timing only, never a
//! message.

use std::collections::BTreeMap;

/// Where the coupler puts the solver processes it launches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Placement {
    /// Both solvers on one CPU, the one that the fewest other processes are pinned to (several
    /// runs at once spread over the CPUs); the coupler on the others. With a single allowed CPU
    /// there is nothing to place. A solver's own threads (the fluid's rayon pool) then have one
    /// CPU: use `free` for a fluid mesh large enough to assemble in parallel.
    #[default]
    Shared,
    /// Wherever the kernel schedules them.
    Free,
}

/// The CPUs of a shared placement.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Cores {
    pub solvers: usize,
    pub coupler: Vec<usize>,
}

impl Cores {
    /// The shared placement among the CPUs this process may use, `None` with fewer than two.
    pub fn shared() -> Option<Self> {
        let allowed = cpus(&affinity(0)?);
        Self::choose(&allowed, &pinned_processes())
    }

    /// The solvers' CPU is the allowed one with the fewest processes pinned to it alone, the
    /// highest-numbered on a tie (CPU 0 takes most interrupts); the coupler gets the others.
    fn choose(allowed: &[usize], pinned: &BTreeMap<usize, usize>) -> Option<Self> {
        if allowed.len() < 2 {
            return None;
        }
        let solvers = *allowed.iter().rev().min_by_key(|c| pinned.get(c).copied().unwrap_or(0))?;
        Some(Self { solvers, coupler: allowed.iter().copied().filter(|&c| c != solvers).collect() })
    }
}

/// How many user processes are pinned to each single CPU (`Cpus_allowed_list` of
/// `/proc/PID/status` naming one CPU; kernel threads, with an empty command line, left out).
fn pinned_processes() -> BTreeMap<usize, usize> {
    let mut pinned = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir("/proc") else { return pinned };
    for entry in entries.flatten() {
        let dir = entry.path();
        if !entry.file_name().to_string_lossy().bytes().all(|b| b.is_ascii_digit()) || std::fs::read(dir.join("cmdline")).map_or(true, |c| c.is_empty()) {
            continue;
        }
        let Ok(status) = std::fs::read_to_string(dir.join("status")) else { continue };
        let cpu = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).and_then(|list| list.trim().parse::<usize>().ok());
        if let Some(cpu) = cpu {
            *pinned.entry(cpu).or_insert(0) += 1;
        }
    }
    pinned
}

/// The CPU set holding exactly `cpus`.
pub fn cpu_set(cpus: &[usize]) -> libc::cpu_set_t {
    // SAFETY: cpu_set_t is a plain bit array, valid when zeroed; CPU_SET only sets bits below
    // its capacity (it ignores larger indices).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        set
    }
}

fn cpus(set: &libc::cpu_set_t) -> Vec<usize> {
    // SAFETY: CPU_ISSET reads a bit of an initialised set, below its capacity.
    (0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, set) }).collect()
}

/// The CPU set of thread `tid` (0: the calling thread), `sched_getaffinity(2)`.
fn affinity(tid: libc::pid_t) -> Option<libc::cpu_set_t> {
    let mut set = cpu_set(&[]);
    // SAFETY: the kernel writes at most size_of::<cpu_set_t>() bytes into `set`.
    (unsafe { libc::sched_getaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } == 0).then_some(set)
}

/// Restricts the calling thread (and the threads and processes it starts afterwards) to `set`,
/// `sched_setaffinity(2)`; async-signal-safe, so usable between fork and exec.
pub fn pin(set: &libc::cpu_set_t) -> std::io::Result<()> {
    // SAFETY: the kernel only reads `set`.
    if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The calling thread's CPU set before [`Pinned::to`], given back on drop: the coupler's own
/// in-process work after the run (the dry comparison) and a later run choose afresh.
pub struct Pinned {
    before: libc::cpu_set_t,
}

impl Pinned {
    /// Pins the calling thread to `cpus`; `None` (and nothing changed) where that fails.
    pub fn to(cpus: &[usize]) -> Option<Self> {
        let before = affinity(0)?;
        pin(&cpu_set(cpus)).ok()?;
        Some(Self { before })
    }
}

impl Drop for Pinned {
    fn drop(&mut self) {
        let _ = pin(&self.before);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_solvers_take_the_least_pinned_cpu_and_the_highest_on_a_tie() {
        let none = BTreeMap::new();
        assert_eq!(Cores::choose(&[0, 1], &none), Some(Cores { solvers: 1, coupler: vec![0] }));
        assert_eq!(Cores::choose(&[0, 1, 2, 3], &BTreeMap::from([(3, 2), (2, 1), (0, 1)])), Some(Cores { solvers: 1, coupler: vec![0, 2, 3] }));
        // A second run at once, whose first run pinned its two solvers to CPU 1, its coupler to 0.
        assert_eq!(Cores::choose(&[0, 1], &BTreeMap::from([(1, 2), (0, 1)])), Some(Cores { solvers: 0, coupler: vec![1] }));
        assert_eq!(Cores::choose(&[3], &none), None);
    }

    #[test]
    fn pinning_is_undone_on_drop() {
        let before = cpus(&affinity(0).unwrap());
        {
            let _pinned = Pinned::to(&before[..1]).expect("pinning to an allowed CPU works");
            assert_eq!(cpus(&affinity(0).unwrap()), before[..1]);
        }
        assert_eq!(cpus(&affinity(0).unwrap()), before);
    }
}
