//! Safety and performance metrics of a run, `summary.json`, and the table printed at the end.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use crate::log::{AgentStatus, EndReason};

/// Pairwise distances over a run: the minimum (the paper's metric) and collisions.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyMetrics {
    n: usize,
    pd: usize,
    collision_radius: f64,
    /// Smallest pairwise distance seen.
    pub min_distance: f64,
    /// The pair `(i, j)`, `i < j`, at the minimum.
    pub min_pair: (u32, u32),
    /// The tick (state index) of the minimum.
    pub min_tick: u64,
    /// Pairs that were ever closer than the collision radius.
    pub collision_pairs: BTreeSet<(u32, u32)>,
    /// Number of ticks with at least one collision.
    pub collision_ticks: u64,
}

impl SafetyMetrics {
    /// For states of `n` values per robot, the first `pd` being the position.
    pub fn new(n: usize, pd: usize, collision_radius: f64) -> Self {
        Self {
            n,
            pd,
            collision_radius,
            min_distance: f64::INFINITY,
            min_pair: (0, 0),
            min_tick: 0,
            collision_pairs: BTreeSet::new(),
            collision_ticks: 0,
        }
    }

    /// Accounts for the joint state `states` (robot-major) at state index `tick`.
    pub fn observe(&mut self, tick: u64, states: &[f64]) {
        let robots = states.len() / self.n;
        let mut collided = false;
        for i in 0..robots {
            for j in i + 1..robots {
                let d = pair_distance(states, self.n, self.pd, i, j);
                if d < self.min_distance {
                    self.min_distance = d;
                    self.min_pair = (i as u32, j as u32);
                    self.min_tick = tick;
                }
                if d < self.collision_radius {
                    self.collision_pairs.insert((i as u32, j as u32));
                    collided = true;
                }
            }
        }
        if collided {
            self.collision_ticks += 1;
        }
    }
}

/// Distance between the positions of robots `i` and `j`.
pub fn pair_distance(states: &[f64], n: usize, pd: usize, i: usize, j: usize) -> f64 {
    (0..pd)
        .map(|a| (states[i * n + a] - states[j * n + a]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Median, 99th percentile and maximum of a latency distribution, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyStats {
    /// Number of samples.
    pub count: u64,
    /// Median, ms.
    pub median_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Maximum, ms.
    pub max_ms: f64,
}

/// A latency histogram in nanoseconds (1 ns .. 1 h, 3 significant digits).
#[derive(Debug, Clone)]
pub struct Latency(Option<Histogram<u64>>);

impl Default for Latency {
    fn default() -> Self {
        Self(Histogram::new_with_bounds(1, 3_600_000_000_000, 3).ok())
    }
}

impl Latency {
    /// Records one sample (clamped into the histogram's range).
    pub fn record(&mut self, ns: u64) {
        if let Some(h) = &mut self.0 {
            h.saturating_record(ns.max(1));
        }
    }

    /// The statistics.
    pub fn stats(&self) -> LatencyStats {
        let Some(h) = &self.0 else {
            return LatencyStats::default();
        };
        if h.is_empty() {
            return LatencyStats::default();
        }
        let ms = |ns: u64| ns as f64 / 1e6;
        LatencyStats {
            count: h.len(),
            median_ms: ms(h.value_at_quantile(0.5)),
            p99_ms: ms(h.value_at_quantile(0.99)),
            max_ms: ms(h.max()),
        }
    }
}

/// One agent's line of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentSummary {
    /// Robot id.
    pub robot: u32,
    /// Whether it is at its goal at the end.
    pub reached: bool,
    /// First tick at its goal.
    pub first_reached_tick: Option<u64>,
    /// Planning latency (tick state read → control ready).
    pub latency: LatencyStats,
    /// Ticks per status.
    pub statuses: BTreeMap<String, u64>,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Selection method.
    pub method: String,
    /// `p`.
    pub players: usize,
    /// Seed.
    pub seed: u64,
    /// Number of robots.
    pub robots: usize,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks run times `dt`, seconds.
    pub simulated_time_s: f64,
    /// Why the run ended.
    pub end_reason: EndReason,
    /// Robots at their goal at the end.
    pub goals_reached: usize,
    /// Whether every robot is at its goal at the end.
    pub all_reached: bool,
    /// Number of robot pairs that ever came closer than `collision_radius`.
    pub collisions: usize,
    /// Those pairs.
    pub collision_pairs: Vec<[u32; 2]>,
    /// Ticks with at least one collision.
    pub collision_ticks: u64,
    /// The collision radius, m.
    pub collision_radius: f64,
    /// Minimum pairwise distance over the run (all ticks and the final state), m.
    pub min_distance: f64,
    /// The pair at the minimum.
    pub min_distance_pair: [u32; 2],
    /// State index (tick) of the minimum.
    pub min_distance_tick: u64,
    /// Repulsion radius `R`, m.
    pub repulsion_radius: f64,
    /// `min_distance / R` (the paper's metric).
    pub min_distance_normalized: f64,
    /// Agent-ticks per status (`converged`, `max_iterations`, `fallback`, `missed`, ...).
    pub statuses: BTreeMap<String, u64>,
    /// Late or stray control messages the coordinator discarded.
    pub discarded_messages: u64,
    /// Planning latency over all agents and ticks.
    pub latency: LatencyStats,
    /// Coordinator round trip per tick (publish → all controls in).
    pub tick_round_trip: LatencyStats,
    /// Per agent.
    pub agents: Vec<AgentSummary>,
    /// Wall-clock time of the whole run, seconds.
    pub wall_time_s: f64,
    /// Run id (names the iceoryx2 services and files).
    pub run_id: String,
    /// Faults per kind (`agent_exited`, `deadline_missed`, `solver_fallback`); see
    /// [`crate::faults`].
    #[serde(default)]
    pub fault_counts: BTreeMap<String, u64>,
    /// The faults in the order they were noticed (at most
    /// [`crate::faults::MAX_FAULT_RECORDS`]).
    #[serde(default)]
    pub faults: Vec<crate::faults::FaultRecord>,
    /// `--realtime` only (`null` in lockstep): whether the run kept real time, i.e. no
    /// control missed its deadline and no tick overran its period.
    #[serde(default)]
    pub kept_realtime: Option<bool>,
    /// `--realtime` only: misses, overruns and start lags.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<crate::profile::RealtimeSummary>,
}

/// Counts statuses into a name → count map.
pub fn count_statuses(statuses: impl IntoIterator<Item = AgentStatus>) -> BTreeMap<String, u64> {
    let mut m = BTreeMap::new();
    for s in statuses {
        *m.entry(s.name().to_owned()).or_insert(0) += 1;
    }
    m
}

impl Summary {
    /// The table printed on stdout at the end of a run.
    pub fn table(&self, out_dir: &std::path::Path) -> String {
        let mut t = String::new();
        let slowest = self
            .agents
            .iter()
            .max_by(|a, b| a.latency.median_ms.total_cmp(&b.latency.median_ms));
        let _ = writeln!(
            t,
            "run {} — method {}, p = {}, seed {}",
            self.scenario, self.method, self.players, self.seed
        );
        let _ = writeln!(t, "  robots                    {}", self.robots);
        let _ = writeln!(
            t,
            "  ticks                     {} ({:.1} s simulated, {})",
            self.ticks,
            self.simulated_time_s,
            match self.end_reason {
                EndReason::AllReached => "all robots at their goals",
                EndReason::MaxTicks => "tick limit",
                EndReason::Interrupted => "interrupted",
            }
        );
        let _ = writeln!(
            t,
            "  goals reached             {}/{}",
            self.goals_reached, self.robots
        );
        let _ = writeln!(
            t,
            "  collisions                {} pair(s) closer than {} m",
            self.collisions, self.collision_radius
        );
        let _ = writeln!(
            t,
            "  min pairwise distance     {:.3} m (robots {} and {}, tick {})",
            self.min_distance,
            self.min_distance_pair[0],
            self.min_distance_pair[1],
            self.min_distance_tick
        );
        let _ = writeln!(
            t,
            "  min distance / R          {:.3} (R = {} m)",
            self.min_distance_normalized, self.repulsion_radius
        );
        let _ = writeln!(
            t,
            "  planning latency          median {:.2} ms, p99 {:.2} ms, max {:.2} ms (all agents)",
            self.latency.median_ms, self.latency.p99_ms, self.latency.max_ms
        );
        if let Some(a) = slowest {
            let _ = writeln!(
                t,
                "  slowest agent             robot {}: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
                a.robot, a.latency.median_ms, a.latency.p99_ms, a.latency.max_ms
            );
        }
        let statuses: Vec<String> = self
            .statuses
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        let _ = writeln!(t, "  solver status             {}", statuses.join(", "));
        let _ = writeln!(
            t,
            "  tick round trip           median {:.2} ms, max {:.2} ms",
            self.tick_round_trip.median_ms, self.tick_round_trip.max_ms
        );
        if let Some(rt) = &self.realtime {
            let _ = writeln!(
                t,
                "  realtime                  {} (dt {:.0} ms, deadline {:.0} ms: {} missed controls in {} ticks, {} overruns, start lag p99 {:.2} ms)",
                if rt.kept_realtime {
                    "kept real time"
                } else {
                    "did NOT keep real time"
                },
                rt.period_ms,
                rt.deadline_ms,
                rt.missed_controls,
                rt.ticks_with_misses,
                rt.overruns,
                rt.start_lag.p99_ms
            );
        }
        if self.fault_counts.is_empty() {
            let _ = writeln!(t, "  faults                    none");
        } else {
            let counts: Vec<String> = self
                .fault_counts
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            let _ = writeln!(t, "  faults                    {}", counts.join(", "));
            for f in self
                .faults
                .iter()
                .filter(|f| f.kind == crate::faults::FaultKind::AgentExited)
                .chain(
                    self.faults
                        .iter()
                        .filter(|f| f.kind != crate::faults::FaultKind::AgentExited)
                        .take(5),
                )
            {
                let latency = f
                    .detection_ms
                    .map(|ms| format!(", noticed after {ms:.1} ms"))
                    .unwrap_or_default();
                let _ = writeln!(
                    t,
                    "    {:<23} robot {} at tick {}: {}{latency}",
                    f.kind.name(),
                    f.robot,
                    f.tick,
                    f.detail
                );
            }
        }
        let _ = writeln!(t, "  wall time                 {:.1} s", self.wall_time_s);
        let _ = writeln!(t, "  output                    {}", out_dir.display());
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_distance_and_collisions() {
        let mut m = SafetyMetrics::new(2, 2, 0.2);
        m.observe(0, &[0.0, 0.0, 1.0, 0.0, 0.0, 2.0]);
        assert_eq!(m.min_distance, 1.0);
        assert_eq!(m.min_pair, (0, 1));
        m.observe(1, &[0.0, 0.0, 0.1, 0.0, 0.0, 2.0]);
        assert!((m.min_distance - 0.1).abs() < 1e-12);
        assert_eq!(m.min_tick, 1);
        assert_eq!(m.collision_pairs.len(), 1);
        assert_eq!(m.collision_ticks, 1);
    }

    #[test]
    fn latency_quantiles() {
        let mut l = Latency::default();
        for ms in 1..=100u64 {
            l.record(ms * 1_000_000);
        }
        let s = l.stats();
        assert_eq!(s.count, 100);
        assert!((s.median_ms - 50.0).abs() < 0.1, "{s:?}");
        assert!((s.p99_ms - 99.0).abs() < 0.1, "{s:?}");
        assert!((s.max_ms - 100.0).abs() < 0.1, "{s:?}");
        assert_eq!(Latency::default().stats(), LatencyStats::default());
    }
}
