//! What this machine can hold, checked before anything is spawned: a run of N robots needs
//! N agent processes (each a kernel task, counted against `pid_max`), memory for them, and
//! shared memory (`/dev/shm`) for its iceoryx2 segments. Without the check a run too large
//! for the machine fails late and obscurely: a 4096 x 4096 grid ran 61 s and 3.7 GB before
//! an `EventCreateError`, and an agent on a 512 KiB `/dev/shm` died of SIGBUS with an empty
//! log. Each bound below is a measurement on this project's VM (given in the constant's
//! doc) with a margin, not a guarantee.

use std::path::Path;

use anyhow::{Context, Result, bail};

/// Shared memory a run needs besides its robots, bytes.
pub const SHM_BASE_BYTES: u64 = 256 << 10;
/// Shared memory per robot, bytes: the smallest `/dev/shm` (a private tmpfs) on which
/// lockstep runs with the shared-memory transport completed was between 256 and 512 KiB for
/// 9 robots, 512 and 768 KiB for 25 and 2 and 3 MiB for 100, i.e. about 30 KiB a robot;
/// this is that with a margin of about 1.6.
pub const SHM_PER_ROBOT_BYTES: u64 = 48 << 10;
/// Memory per agent process, bytes: an agent's proportional set size was 2.5 MB (RSS 10 MB,
/// mostly shared libraries) in a 100-robot run; this is that with a margin.
pub const MEMORY_PER_AGENT_BYTES: u64 = 4 << 20;
/// Kernel tasks (pids) kept free for everything else on the machine.
pub const SPARE_TASKS: u64 = 256;

/// Shared memory a run of `n` robots needs, bytes ([`SHM_BASE_BYTES`] and
/// [`SHM_PER_ROBOT_BYTES`] each).
pub fn shared_memory_needed(n: usize) -> u64 {
    SHM_BASE_BYTES.saturating_add(SHM_PER_ROBOT_BYTES.saturating_mul(n as u64))
}

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / f64::from(1 << 20))
}

/// Checks that this machine can start `n` agent processes: free kernel tasks, available
/// memory and, with `shared_memory`, free space in `shm_dir`. Errors say what is short and
/// by how much.
pub fn check(n: usize, shared_memory: bool, shm_dir: &Path) -> Result<()> {
    let n64 = n as u64;
    let (pid_max, tasks) = tasks()?;
    let free_tasks = pid_max.saturating_sub(tasks).saturating_sub(SPARE_TASKS);
    if n64 > free_tasks {
        bail!(
            "{n} robots need {n} agent processes, but this machine can start about \
             {free_tasks} more (kernel.pid_max {pid_max}, {tasks} tasks running, \
             {SPARE_TASKS} kept spare): use fewer robots"
        );
    }
    let available = memory_available()?;
    let memory = MEMORY_PER_AGENT_BYTES.saturating_mul(n64);
    if memory > available {
        bail!(
            "{n} robots need about {} of memory for their agent processes ({} each), but \
             {} is available: use fewer robots",
            mib(memory),
            mib(MEMORY_PER_AGENT_BYTES),
            mib(available)
        );
    }
    if shared_memory {
        let free = free_bytes(shm_dir)?;
        let needed = shared_memory_needed(n);
        if needed > free {
            bail!(
                "shared memory ({}) has {} free; a run of {n} robots needs about {} \
                 ({} and {} a robot): enlarge it (e.g. `mount -o remount,size=... {}`, or \
                 docker's --shm-size), use fewer robots or --transport zenoh",
                shm_dir.display(),
                mib(free),
                mib(needed),
                mib(SHM_BASE_BYTES),
                mib(SHM_PER_ROBOT_BYTES),
                shm_dir.display()
            );
        }
    }
    Ok(())
}

/// `kernel.pid_max` and the tasks (threads) running now (`/proc/loadavg`'s 4th field).
fn tasks() -> Result<(u64, u64)> {
    let pid_max: u64 = std::fs::read_to_string("/proc/sys/kernel/pid_max")
        .context("reading /proc/sys/kernel/pid_max")?
        .trim()
        .parse()
        .context("parsing /proc/sys/kernel/pid_max")?;
    let loadavg = std::fs::read_to_string("/proc/loadavg").context("reading /proc/loadavg")?;
    let tasks = loadavg
        .split_whitespace()
        .nth(3)
        .and_then(|f| f.split_once('/'))
        .and_then(|(_, total)| total.parse().ok())
        .with_context(|| format!("parsing /proc/loadavg: {loadavg:?}"))?;
    Ok((pid_max, tasks))
}

/// `MemAvailable` of `/proc/meminfo`, bytes.
fn memory_available() -> Result<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").context("reading /proc/meminfo")?;
    info.lines()
        .find_map(|l| l.strip_prefix("MemAvailable:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map(|kib| kib.saturating_mul(1024))
        .context("no MemAvailable in /proc/meminfo")
}

/// Bytes an unprivileged writer can still allocate in the file system of `dir`.
#[allow(unsafe_code)]
fn free_bytes(dir: &Path) -> Result<u64> {
    use std::os::unix::ffi::OsStrExt as _;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .with_context(|| format!("{}: a path with a NUL byte", dir.display()))?;
    let mut st = std::mem::MaybeUninit::<libc::statvfs>::zeroed();
    // SAFETY: `path` is NUL-terminated and `st` points to writable memory of the struct's
    // size; statvfs only writes into it, and it is read only when the call succeeded.
    let rc = unsafe { libc::statvfs(path.as_ptr(), st.as_mut_ptr()) };
    if rc != 0 {
        return Err(std::io::Error::last_os_error())
            .with_context(|| format!("statvfs {}", dir.display()));
    }
    // SAFETY: initialized by the successful call above.
    let st = unsafe { st.assume_init() };
    Ok(st.f_bavail.saturating_mul(st.f_frsize))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_machine_holds_a_small_run_and_no_huge_one() -> Result<()> {
        check(9, true, Path::new(crate::cleanup::SHM_DIR))?;
        let e = check(1 << 24, true, Path::new(crate::cleanup::SHM_DIR))
            .err()
            .context("16M robots were accepted")?;
        let msg = format!("{e:#}");
        assert!(
            msg.contains("16777216 robots") && msg.contains("fewer robots"),
            "{msg}"
        );
        assert!(free_bytes(Path::new("/")).is_ok_and(|b| b > 0));
        assert!(free_bytes(Path::new("/no/such/dir")).is_err());
        Ok(())
    }

    #[test]
    fn every_shared_memory_size_that_crashed_is_refused() {
        assert_eq!(shared_memory_needed(0), SHM_BASE_BYTES);
        // The largest private /dev/shm on which a run of n robots died of SIGBUS (see
        // SHM_PER_ROBOT_BYTES): the check asks for more.
        for (n, crashed) in [(9, 256u64 << 10), (25, 512 << 10), (100, 2 << 20)] {
            assert!(shared_memory_needed(n) > crashed, "{n}");
        }
        assert_eq!(shared_memory_needed(usize::MAX), u64::MAX);
    }
}
