//! `summary.json`: what a run's metrics are ([`Summary`]), written by the coordinator at the
//! end of a run and read by the sweeps and tests, and the table printed after a run.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use scenario::PlanMethod;
use serde::{Deserialize, Serialize};

use crate::AgentStatus;
use crate::faults::{FaultKind, FaultRecord};
use crate::records::EndReason;
use crate::stats::LatencyStats;

/// Agent-ticks per status (`summary.json`: the status names as keys).
pub type StatusCounts = BTreeMap<AgentStatus, u64>;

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
    pub statuses: StatusCounts,
    /// Its longest time stuck (not moving and not at its goal; [`StuckSummary`]), seconds;
    /// 0 if never. Absent in summaries of older versions.
    #[serde(default)]
    pub longest_stuck_s: f64,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Selection method.
    pub method: PlanMethod,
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
    pub statuses: StatusCounts,
    /// Late or stray control messages the coordinator discarded.
    pub discarded_messages: u64,
    /// Messages the coordinator rejected, per [`RejectKind`] (kinds with a count only):
    /// foreign, forged, of another protocol version, non-finite. Never blamed on a robot.
    #[serde(default)]
    pub rejected_messages: RejectCounts,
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
    pub fault_counts: BTreeMap<FaultKind, u64>,
    /// The faults in the order they were noticed (at most
    /// [`crate::faults::MAX_FAULT_RECORDS`]).
    #[serde(default)]
    pub faults: Vec<FaultRecord>,
    /// `--realtime` only (`null` in lockstep): whether the run kept real time, i.e. no
    /// control missed its deadline and no tick overran its period.
    #[serde(default)]
    pub kept_realtime: Option<bool>,
    /// `--realtime` only: misses, overruns and start lags.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<RealtimeSummary>,
    /// Safety in continuous time, between the tick samples (the fields above are at the
    /// samples). Absent in summaries of older versions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub continuous: Option<ContinuousSummary>,
    /// Agent-ticks whose control the coordinator clipped to `[limits]` before applying it.
    #[serde(default)]
    pub clipped_controls: u64,
    /// What the agents' safety filter did (absent when the scenario has no filter).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub filter: Option<FilterSummary>,
    /// CPU time per agent-tick from reading the tick state to the control (selection, game,
    /// filter), over all agents and ticks with a control.
    #[serde(default)]
    pub compute_cpu: LatencyStats,
    /// `[comms] mode = "broadcast"` only: what the channel did to the broadcasts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub comms: Option<CommsSummary>,
    /// Robot-obstacle clearance and contacts in continuous time (scenarios with
    /// `[[obstacles]]` only; robot pairs are the fields above).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacles: Option<ObstacleSummary>,
    /// Robots that stood short of their goals. Absent in summaries of older versions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stuck: Option<StuckSummary>,
}

/// Robot-obstacle safety of a run (`summary.json` `obstacles`), in continuous time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleSummary {
    /// Number of obstacles.
    pub obstacles: usize,
    /// A robot touches an obstacle when its centre is closer than this to the surface
    /// (half of `collision_radius`: the robot's own radius), m.
    pub contact_distance: f64,
    /// Smallest distance of a robot's centre to an obstacle's surface at any time, m.
    pub min_clearance: f64,
    /// The robot and the obstacle (`[[obstacles]]` index) at the minimum.
    pub min_clearance_robot: u32,
    /// See `min_clearance_robot`.
    pub min_clearance_obstacle: u32,
    /// Its time, seconds from the start.
    pub min_clearance_time_s: f64,
    /// Number of `(robot, obstacle)` pairs ever in contact.
    pub contacts: usize,
    /// Those pairs, `[robot, obstacle]`.
    pub contact_pairs: Vec<[u32; 2]>,
}

/// Robots not moving and not at their goals (`summary.json` `stuck`): a robot is stuck at a
/// tick when it is not at its goal and moved less than `distance_m` over the last
/// `window_s`; an episode counts from the start of that window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StuckSummary {
    /// The movement threshold, m.
    pub distance_m: f64,
    /// The window, s.
    pub window_s: f64,
    /// Robots ever stuck.
    pub robots: usize,
    /// Episodes over all robots.
    pub episodes: u64,
    /// Stuck robot-seconds (ticks stuck times `dt`, beyond each episode's first window).
    pub total_s: f64,
    /// The longest episode, s (0 if none), and its robot.
    pub longest_s: f64,
    /// See `longest_s`.
    pub longest_robot: u32,
}

/// The broadcast channel of a run (`summary.json` `comms`), counted by the coordinator with
/// the agents' channel model over the ordered (sender, receiver) pairs of every published
/// tick state (the tick a broadcast was sent; with a delay the last `delay_ticks` ticks'
/// broadcasts are counted although the run ended before they arrived).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommsSummary {
    /// `broadcast`.
    pub mode: String,
    /// Drop probability of the scenario.
    pub drop: f64,
    /// Delay of the scenario, ticks.
    pub delay_ticks: u64,
    /// Ordered pairs within `planning.comm_radius` at the sending tick (all pairs without a
    /// radius).
    pub links: u64,
    /// Of those, lost by the channel: `dropped / links` is the realized drop rate.
    pub dropped: u64,
    /// Ordered pairs out of range.
    pub out_of_range: u64,
}

/// Continuous-time safety of a run (`summary.json` `continuous`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContinuousSummary {
    /// `exact` (double integrator: the minimum over each tick in closed form) or `sampled`
    /// (quadrotor: every substep and a finer sampling).
    pub method: String,
    /// Minimum pairwise distance at any time, m.
    pub min_distance: f64,
    /// `min_distance / R`.
    pub min_distance_normalized: f64,
    /// The pair at the minimum.
    pub min_distance_pair: [u32; 2],
    /// The tick during which it occurred.
    pub min_distance_tick: u64,
    /// Its time, seconds from the start.
    pub min_distance_time_s: f64,
    /// Number of pairs that were ever closer than `collision_radius`.
    pub collisions: usize,
    /// Those pairs.
    pub collision_pairs: Vec<[u32; 2]>,
}

/// Safety-filter activity over all agent-ticks with a control (`summary.json` `filter`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct FilterSummary {
    /// The game's control was published unchanged.
    pub unchanged: u64,
    /// The filter's QP changed it.
    pub modified: u64,
    /// The QP was infeasible: braking fallback.
    pub infeasible: u64,
    /// Mean `||u_published - u_game||` over the modified and infeasible agent-ticks.
    pub mean_change: f64,
    /// Largest change.
    pub max_change: f64,
}

impl FilterSummary {
    /// Accounts for one agent-tick.
    pub fn add(&mut self, f: crate::FilterRecord) {
        use crate::FilterRecord as F;
        let acted = self.modified + self.infeasible;
        match f {
            F::Off => return,
            F::Unchanged => self.unchanged += 1,
            F::Modified { .. } => self.modified += 1,
            F::Infeasible { .. } => self.infeasible += 1,
        }
        if self.modified + self.infeasible > acted {
            let c = f.change();
            self.mean_change += (c - self.mean_change) / (acted + 1) as f64;
            self.max_change = self.max_change.max(c);
        }
    }

    /// Agent-ticks the filter saw.
    pub fn total(&self) -> u64 {
        self.unchanged + self.modified + self.infeasible
    }
}

/// Why the coordinator rejected a message (`summary.json` `rejected_messages`). Rejected
/// messages are never applied and never fatal; they are not faults of any robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RejectKind {
    /// A protocol version other than the coordinator's.
    WrongProtocol,
    /// The run's secret was missing or wrong (a process outside the run).
    BadSecret,
    /// Sent by a publisher that did not register at the startup handshake, or a control for
    /// a robot from another robot's publisher.
    UnknownPublisher,
    /// A robot id outside the run.
    BadRobot,
    /// A control for a robot already declared dead (a dead robot stays dead).
    DeadRobot,
    /// An unknown message kind code.
    UnknownKind,
    /// A second ready message for a robot (or one after startup).
    DuplicateReady,
    /// A control with a NaN or infinite value (the fallback is applied instead).
    NonFiniteControl,
    /// A control with an entry beyond [`MAX_CONTROL_MAGNITUDE`] (the fallback is applied).
    ControlOutOfRange,
    /// Tick states and plan entries the agents discarded (without the run's secret, or a tick
    /// state from another publisher than the coordinator's), as they last reported.
    ByAgents,
}

/// Largest absolute control entry the coordinator accepts from an agent; larger (garbage)
/// values get the fallback (actuator limits proper are the scenario's business).
pub const MAX_CONTROL_MAGNITUDE: f64 = 1e6;

impl RejectKind {
    /// Every kind, in order.
    pub const ALL: [RejectKind; 10] = [
        RejectKind::WrongProtocol,
        RejectKind::BadSecret,
        RejectKind::UnknownPublisher,
        RejectKind::BadRobot,
        RejectKind::DeadRobot,
        RejectKind::UnknownKind,
        RejectKind::DuplicateReady,
        RejectKind::NonFiniteControl,
        RejectKind::ControlOutOfRange,
        RejectKind::ByAgents,
    ];

    /// The name in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            RejectKind::WrongProtocol => "wrong_protocol",
            RejectKind::BadSecret => "bad_secret",
            RejectKind::UnknownPublisher => "unknown_publisher",
            RejectKind::BadRobot => "bad_robot",
            RejectKind::DeadRobot => "dead_robot",
            RejectKind::UnknownKind => "unknown_kind",
            RejectKind::DuplicateReady => "duplicate_ready",
            RejectKind::NonFiniteControl => "non_finite_control",
            RejectKind::ControlOutOfRange => "control_out_of_range",
            RejectKind::ByAgents => "by_agents",
        }
    }
}

/// Rejected messages per kind (`summary.json`: the kind names as keys).
pub type RejectCounts = BTreeMap<RejectKind, u64>;

/// Fixed-size rejection counters for the hot path (no allocation per message).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Rejections([u64; RejectKind::ALL.len()]);

impl Rejections {
    /// Counts one rejected message.
    pub fn count(&mut self, kind: RejectKind) {
        let i = kind as usize;
        self.0[i] = self.0[i].saturating_add(1);
    }

    /// The count of one kind.
    pub fn get(&self, kind: RejectKind) -> u64 {
        self.0[kind as usize]
    }

    /// The total.
    pub fn total(&self) -> u64 {
        self.0.iter().fold(0u64, |a, &b| a.saturating_add(b))
    }

    /// The kinds with a count, for `summary.json`.
    pub fn to_counts(&self) -> RejectCounts {
        RejectKind::ALL
            .into_iter()
            .filter(|&k| self.get(k) > 0)
            .map(|k| (k, self.get(k)))
            .collect()
    }
}

/// Fewest samples for which a 99th percentile is shown (below it the p99 is the maximum).
pub const MIN_SAMPLES_FOR_P99: u64 = 100;

/// `median M ms, p99 P ms, max X ms (N <what>)`; the p99 is left out below
/// [`MIN_SAMPLES_FOR_P99`] samples.
pub fn latency_text(l: &LatencyStats, what: &str) -> String {
    if l.count >= MIN_SAMPLES_FOR_P99 {
        format!(
            "median {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} {what})",
            l.median_ms, l.p99_ms, l.max_ms, l.count
        )
    } else {
        format!(
            "median {:.2} ms, max {:.2} ms ({} {what}, too few for a p99)",
            l.median_ms, l.max_ms, l.count
        )
    }
}

/// Counts statuses.
pub fn count_statuses(statuses: impl IntoIterator<Item = AgentStatus>) -> StatusCounts {
    let mut m = StatusCounts::new();
    for s in statuses {
        *m.entry(s).or_insert(0) += 1;
    }
    m
}

impl Summary {
    /// The obstacle and stuck lines (only for runs with obstacles or stuck robots).
    fn write_obstacles(&self, t: &mut String) {
        if let Some(o) = &self.obstacles {
            let _ = writeln!(
                t,
                "  obstacle contacts         {} (robot, obstacle) pair(s) closer than {} m in continuous time; min clearance {:.3} m (robot {}, obstacle {}, t = {:.2} s)",
                o.contacts,
                o.contact_distance,
                o.min_clearance,
                o.min_clearance_robot,
                o.min_clearance_obstacle,
                o.min_clearance_time_s
            );
        }
        if let Some(s) = self.stuck.as_ref().filter(|s| s.robots > 0) {
            let _ = writeln!(
                t,
                "  stuck                     {} robot(s), {} episode(s), longest {:.1} s (robot {})",
                s.robots, s.episodes, s.longest_s, s.longest_robot
            );
        }
    }

    /// The table printed on stdout at the end of a run.
    pub fn table(&self, out_dir: &std::path::Path) -> String {
        let mut t = String::new();
        self.write_outcome(&mut t);
        self.write_safety(&mut t);
        self.write_timing(&mut t);
        self.write_rejections_and_faults(&mut t);
        let _ = writeln!(t, "  wall time                 {:.1} s", self.wall_time_s);
        let _ = writeln!(t, "  output                    {}", out_dir.display());
        t
    }

    /// The run, its length and why it ended, the goals, the broadcast losses.
    fn write_outcome(&self, t: &mut String) {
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
                EndReason::NoAgentAlive => "no agent alive",
                EndReason::NonFiniteState => "a true state became non-finite",
            }
        );
        let _ = writeln!(
            t,
            "  goals reached             {}/{}",
            self.goals_reached, self.robots
        );
        if let Some(c) = &self.comms {
            let _ = writeln!(
                t,
                "  broadcasts                {} of {} lost ({:.1} %; drop {}, delay {} ticks, {} out of range)",
                c.dropped,
                c.links,
                100.0 * c.dropped as f64 / c.links.max(1) as f64,
                c.drop,
                c.delay_ticks,
                c.out_of_range
            );
        }
    }

    /// Collisions and the minimum distance (continuous time when measured), the safety
    /// filter's and the limits' interventions.
    fn write_safety(&self, t: &mut String) {
        self.write_obstacles(t);
        if let Some(c) = &self.continuous {
            let _ = writeln!(
                t,
                "  collisions                {} pair(s) closer than {} m in continuous time ({} at the tick samples)",
                c.collisions, self.collision_radius, self.collisions
            );
            let _ = writeln!(
                t,
                "  min pairwise distance     {:.3} m (robots {} and {}, t = {:.2} s; {}; {:.3} m at the samples)",
                c.min_distance,
                c.min_distance_pair[0],
                c.min_distance_pair[1],
                c.min_distance_time_s,
                c.method,
                self.min_distance
            );
            let _ = writeln!(
                t,
                "  min distance / R          {:.3} (R = {} m; {:.3} at the samples)",
                c.min_distance_normalized, self.repulsion_radius, self.min_distance_normalized
            );
        } else {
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
        }
        if let Some(f) = &self.filter {
            let total = f.total().max(1) as f64;
            let _ = writeln!(
                t,
                "  safety filter             changed {} of {} controls ({:.1} %, mean change {:.3}, max {:.3}), infeasible {} (braked)",
                f.modified + f.infeasible,
                f.total(),
                100.0 * (f.modified + f.infeasible) as f64 / total,
                f.mean_change,
                f.max_change,
                f.infeasible
            );
        }
        if self.clipped_controls > 0 {
            let _ = writeln!(
                t,
                "  clipped controls          {} agent-ticks clipped to [limits]",
                self.clipped_controls
            );
        }
    }

    /// Latencies, CPU, the slowest agent, the solver statuses, the round trip, realtime.
    fn write_timing(&self, t: &mut String) {
        // The slowest agent is the one with the worst tick (then the worst p99): a median can
        // hide a max many times the overall median.
        let slowest = self.agents.iter().max_by(|a, b| {
            a.latency
                .max_ms
                .total_cmp(&b.latency.max_ms)
                .then(a.latency.p99_ms.total_cmp(&b.latency.p99_ms))
        });
        let _ = writeln!(
            t,
            "  planning latency          {}",
            latency_text(&self.latency, "agent-ticks")
        );
        if self.compute_cpu.count > 0 {
            let _ = writeln!(
                t,
                "  planning CPU per tick     {}",
                latency_text(&self.compute_cpu, "agent-ticks")
            );
        }
        if let Some(a) = slowest {
            let _ = writeln!(
                t,
                "  slowest agent             robot {}: {}",
                a.robot,
                latency_text(&a.latency, "ticks")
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
    }

    /// Rejected messages and faults (every agent exit, then the first five others).
    fn write_rejections_and_faults(&self, t: &mut String) {
        if !self.rejected_messages.is_empty() {
            let counts: Vec<String> = self
                .rejected_messages
                .iter()
                .map(|(k, v)| format!("{} {v}", k.name()))
                .collect();
            let _ = writeln!(
                t,
                "  rejected messages         {} (foreign or invalid; none applied)",
                counts.join(", ")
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
                .filter(|f| f.kind == FaultKind::AgentExited)
                .chain(
                    self.faults
                        .iter()
                        .filter(|f| f.kind != FaultKind::AgentExited)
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
    }
}

/// The outcome of a realtime run (`summary.json`, field `realtime`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RealtimeSummary {
    /// Tick period `dt`, ms.
    pub period_ms: f64,
    /// Deadline per tick, ms: `min(dt, sim.deadline_ms)`, counted from the tick boundary.
    pub deadline_ms: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Agent-ticks whose control missed the deadline (fallback applied).
    pub missed_controls: u64,
    /// Ticks with at least one missed control.
    pub ticks_with_misses: u64,
    /// Ticks whose handling ended after the next boundary.
    pub overruns: u64,
    /// How late ticks were published after their boundary.
    pub start_lag: LatencyStats,
    /// From the tick boundary until the tick was handled completely.
    pub tick_busy: LatencyStats,
    /// No missed control and no overrun.
    pub kept_realtime: bool,
}

impl Summary {
    /// Agent-ticks that applied a fallback control ([`AgentStatus::is_fallback`]).
    pub fn fallbacks(&self) -> u64 {
        self.count_where(AgentStatus::is_fallback)
    }

    /// Agent-ticks whose local game did not converge ([`AgentStatus::is_non_converged`]).
    pub fn non_converged(&self) -> u64 {
        self.count_where(AgentStatus::is_non_converged)
    }

    fn count_where(&self, f: impl Fn(AgentStatus) -> bool) -> u64 {
        self.statuses
            .iter()
            .filter(|(s, _)| f(**s))
            .map(|(_, v)| v)
            .sum()
    }
}

#[cfg(test)]
mod latency_text_tests {
    use super::*;

    #[test]
    fn p99_only_with_enough_samples() {
        let l = |count| LatencyStats {
            count,
            median_ms: 1.0,
            p99_ms: 2.0,
            max_ms: 3.0,
        };
        assert_eq!(
            latency_text(&l(100), "ticks"),
            "median 1.00 ms, p99 2.00 ms, max 3.00 ms (100 ticks)"
        );
        assert_eq!(
            latency_text(&l(45), "ticks"),
            "median 1.00 ms, max 3.00 ms (45 ticks, too few for a p99)"
        );
    }
}

#[cfg(test)]
mod filter_summary_tests {
    use super::*;
    use crate::FilterRecord;

    #[test]
    fn counts_every_outcome_and_averages_the_changes() {
        let mut f = FilterSummary::default();
        for r in [
            FilterRecord::Off,
            FilterRecord::Unchanged,
            FilterRecord::Modified { change: 1.0 },
            FilterRecord::Infeasible { change: 4.0 },
            FilterRecord::Modified { change: 1.0 },
            FilterRecord::Unchanged,
        ] {
            f.add(r);
        }
        assert_eq!((f.unchanged, f.modified, f.infeasible), (2, 2, 1));
        assert_eq!(f.total(), 5, "`off` is not a filtered agent-tick");
        assert!((f.mean_change - 2.0).abs() < 1e-12, "{}", f.mean_change);
        assert_eq!(f.max_change, 4.0);
    }
}
