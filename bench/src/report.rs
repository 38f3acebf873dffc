//! What a run reports: [`RunResult`] (one JSON line each), the progress line of a run and
//! the summary table over the rounds.

use std::fmt::Write as _;

use lab::profile::fmt_us;
use runlog::Quantiles;
use serde::{Deserialize, Serialize};

use crate::wire::{Plans, Wake, plans_name, wake_name};

/// One run's numbers (µs quantiles over the ticks after the warm-up).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    /// Robots.
    pub robots: usize,
    /// Wake-up variant.
    pub wake: Wake,
    /// Plan-read variant.
    pub plans: Plans,
    /// Round of the run.
    pub repeat: usize,
    /// Ticks measured.
    pub ticks: u64,
    /// `uptime`'s 1-minute load when the run started.
    pub load1: f64,
    /// Publish → the last agent holds the tick sample.
    pub last_wake: Quantiles,
    /// Publish → the first agent holds it.
    pub first_wake: Quantiles,
    /// Publish → the last reply received (the tick round trip).
    pub round_trip: Quantiles,
    /// Per agent and tick: CPU of the wake-up (wait, drain, relay).
    pub wake_cpu: Quantiles,
    /// Per tick: the coordinator's CPU of publish + notify.
    pub notify_cpu: Quantiles,
    /// Per tick: the coordinator's CPU of writing the N plans.
    pub write_cpu: Quantiles,
    /// Per tick: the coordinator's CPU of the whole tick (writes, publish, collection).
    pub coordinator_tick_cpu: Quantiles,
    /// Per tick: agents' wake-up CPU summed.
    pub sum_wake_cpu: Quantiles,
    /// Per tick: agents' whole-tick CPU summed.
    pub sum_tick_cpu: Quantiles,
    /// Per agent and tick: plan read, wall (ticks that opened a service included).
    pub read: Quantiles,
    /// Per agent and tick: plan read, CPU.
    pub read_cpu: Quantiles,
    /// Opening a plan service and its subscriber (only `services`), wall.
    pub open: Quantiles,
    /// Plan reads that found no plan of the previous tick.
    pub missed_reads: u64,
    /// Plan reads.
    pub reads: u64,
    /// Spawn → every agent ready, ms.
    pub startup_ms: f64,
}

fn us(q: &Quantiles) -> String {
    fmt_us(q.median_us)
}

pub(crate) fn row(r: &RunResult) -> String {
    format!(
        "N={:<4}{:>9}{:>11} r{} load {:.2}: last wake {} (p99 {}), rt {} (p99 {}), wake CPU/agent {}, notify CPU {}, read {} (p99 {}), open {} (n {}), missed {}/{}",
        r.robots,
        wake_name(r.wake),
        plans_name(r.plans),
        r.repeat,
        r.load1,
        us(&r.last_wake),
        fmt_us(r.last_wake.p99_us),
        us(&r.round_trip),
        fmt_us(r.round_trip.p99_us),
        us(&r.wake_cpu),
        us(&r.notify_cpu),
        us(&r.read),
        fmt_us(r.read.p99_us),
        us(&r.open),
        r.open.count,
        r.missed_reads,
        r.reads
    )
}

/// The summary table: per (N, wake, plans), the median over the rounds of each run's
/// median (and of its p99).
pub fn table(results: &[RunResult]) -> String {
    let mut keys: Vec<(usize, Wake, Plans)> = Vec::new();
    for r in results {
        if !keys.contains(&(r.robots, r.wake, r.plans)) {
            keys.push((r.robots, r.wake, r.plans));
        }
    }
    let mut t = String::new();
    let _ = writeln!(
        t,
        "| N | wake | plans | runs | last wake med | last wake p99 | round trip med | round trip p99 | wake CPU/agent med | notify CPU med | sum agent CPU/tick med | coord CPU/tick med | plan write CPU med | read med | read p99 | open med | opens | missed reads |"
    );
    let _ = writeln!(t, "|{}", "---|".repeat(18));
    for (n, w, p) in keys {
        let rs: Vec<&RunResult> = results
            .iter()
            .filter(|r| (r.robots, r.wake, r.plans) == (n, w, p))
            .collect();
        let med = |f: &dyn Fn(&RunResult) -> f64| {
            let mut v: Vec<f64> = rs.iter().map(|r| f(r)).collect();
            v.sort_by(f64::total_cmp);
            let m = v.len() / 2;
            if v.len() % 2 == 1 {
                v[m]
            } else {
                (v[m - 1] + v[m]) / 2.0
            }
        };
        let f = |x: f64| fmt_us(x);
        let _ = writeln!(
            t,
            "| {n} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            wake_name(w),
            plans_name(p),
            rs.len(),
            f(med(&|r| r.last_wake.median_us)),
            f(med(&|r| r.last_wake.p99_us)),
            f(med(&|r| r.round_trip.median_us)),
            f(med(&|r| r.round_trip.p99_us)),
            f(med(&|r| r.wake_cpu.median_us)),
            f(med(&|r| r.notify_cpu.median_us)),
            f(med(&|r| r.sum_tick_cpu.median_us)),
            f(med(&|r| r.coordinator_tick_cpu.median_us)),
            f(med(&|r| r.write_cpu.median_us)),
            f(med(&|r| r.read.median_us)),
            f(med(&|r| r.read.p99_us)),
            f(med(&|r| r.open.median_us)),
            med(&|r| r.open.count as f64),
            rs.iter().map(|r| r.missed_reads).sum::<u64>(),
        );
    }
    t
}
