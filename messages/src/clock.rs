//! Clocks shared by the agent and the coordinator for latency profiling.
//!
//! [`monotonic_ns`] is `CLOCK_MONOTONIC`, one system-wide clock, so a timestamp taken in an
//! agent and one taken in the coordinator can be subtracted (the wake-up latency of a tick).
//! [`thread_cpu_ns`] is `CLOCK_THREAD_CPUTIME_ID`: the CPU time the calling thread has
//! consumed, which does not advance while the thread is preempted. With more agents than
//! cores, wall-clock solve time includes waiting for a core; the CPU time does not.

/// `CLOCK_MONOTONIC` in nanoseconds (0 if the clock cannot be read).
pub fn monotonic_ns() -> u64 {
    read(libc::CLOCK_MONOTONIC)
}

/// CPU time consumed by the calling thread, nanoseconds (0 if the clock cannot be read).
pub fn thread_cpu_ns() -> u64 {
    read(libc::CLOCK_THREAD_CPUTIME_ID)
}

#[allow(unsafe_code)]
fn read(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one `timespec` into the valid, exclusively borrowed `ts`.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    if rc != 0 {
        return 0;
    }
    u64::try_from(ts.tv_sec)
        .unwrap_or(0)
        .saturating_mul(1_000_000_000)
        .saturating_add(u64::try_from(ts.tv_nsec).unwrap_or(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clocks_advance() {
        let (a, c) = (monotonic_ns(), thread_cpu_ns());
        let mut x = 0u64;
        for i in 0..200_000u64 {
            x = x.wrapping_mul(31).wrapping_add(i);
        }
        std::hint::black_box(x);
        assert!(monotonic_ns() > a && a > 0);
        assert!(thread_cpu_ns() > c);
    }
}
