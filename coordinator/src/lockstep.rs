//! The lockstep tick loop of `coordinator run`, one named step per phase of a tick: check
//! whether the run ends, publish the tick state, collect the controls, apply and log them,
//! observe the new states.
//!
//! The loop owns no policy of its own: what a tick does to the states is
//! [`Simulator::apply_tick`], how controls are accepted is [`collect_controls`] and
//! [`crate::ipc::CoordinatorPorts`]; this file only orders them and keeps the tallies that
//! end in `summary.json`.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use messages::{ControlMsg, TickState};
use planner::Dynamics;
use runlog::{
    AgentStatus, EndReason, EndRecord, FilterSummary, LogWriter, RealtimeSummary, Samples,
    TimingRecord,
};
use scenario::Scenario;

use crate::ipc::Collected;
use crate::metrics::{
    CommsMetrics, ContinuousMetrics, ObstacleMetrics, SafetyMetrics, StuckMetrics,
};
use crate::observer::TickObserver;
use crate::progress::Progress;
use crate::realtime::RealtimeClock;
use crate::session::{Session, collect_controls, record_fault};
use crate::sim::{Simulator, TickInputs};

/// What the tick loop produced.
pub(crate) struct SimResult {
    pub(crate) ticks: u64,
    pub(crate) reason: EndReason,
    pub(crate) safety: SafetyMetrics,
    pub(crate) comms: Option<CommsMetrics>,
    pub(crate) reached: Vec<bool>,
    pub(crate) first_reached: Vec<Option<u64>>,
    pub(crate) stuck: StuckMetrics,
    pub(crate) obstacles: Option<ObstacleMetrics>,
    pub(crate) statuses: Vec<Vec<AgentStatus>>,
    pub(crate) latency_all: Samples,
    pub(crate) latency_agent: Vec<Samples>,
    pub(crate) round_trip: Samples,
    pub(crate) realtime: Option<RealtimeSummary>,
    pub(crate) continuous: ContinuousMetrics,
    pub(crate) clipped: u64,
    pub(crate) filter: FilterSummary,
    pub(crate) compute_cpu: Samples,
    pub(crate) error: Option<String>,
}

/// The lockstep tick loop: runs until every robot is at its goal, the tick limit, an
/// interrupt, or an error that ends the run (which is then in [`SimResult::error`]).
pub(crate) fn simulate(
    sc: &Scenario,
    session: &mut Session,
    writer: &mut LogWriter,
    progress: &Progress,
    realtime: bool,
    observer: Option<&mut dyn TickObserver>,
) -> Result<SimResult> {
    let mut run = Lockstep::new(sc, session, writer, progress, realtime);
    run.observer = observer;
    let mut tick: u64 = 0;
    let reason = loop {
        if let Some(reason) = run.end_before(tick)? {
            break reason;
        }
        // Debug logging (LOCALGAMES_LOG=debug): a span per tick, an event per phase; with
        // the default level each macro is one check of a cached level, nothing is formatted.
        let _tick_span = tracing::debug_span!("tick", tick).entered();
        let published = run.publish(tick)?;
        let rt = match run.collect(tick, &published)? {
            Some(rt) => rt,
            None => break EndReason::Interrupted,
        };
        run.apply_and_log(tick, &published, rt)?;
        tick += 1;
        if let Some(reason) = run.observe(tick) {
            break reason;
        }
    };
    run.finish(tick, reason)
}

/// When and how a tick's state went out.
struct Published {
    /// Realtime: the tick's wall-clock boundary.
    boundary: Option<Instant>,
    /// Realtime: how late the publication was against the boundary.
    start_lag_ns: u64,
    /// The publication on the monotonic clock the agents compare with.
    published_at_ns: u64,
    /// The publication, for the round trip.
    sent: Instant,
    /// Until when the tick's controls are collected.
    deadline: Instant,
}

/// The tallies of the run that end in the summary.
struct Tally {
    safety: SafetyMetrics,
    comms: Option<CommsMetrics>,
    reached: Vec<bool>,
    first_reached: Vec<Option<u64>>,
    stuck: StuckMetrics,
    statuses: Vec<Vec<AgentStatus>>,
    latency_all: Samples,
    latency_agent: Vec<Samples>,
    round_trip: Samples,
    filter: FilterSummary,
    compute_cpu: Samples,
}

/// The loop's state across ticks.
struct Lockstep<'a, 'o> {
    sc: &'a Scenario,
    session: &'a mut Session,
    writer: &'a mut LogWriter,
    progress: &'a Progress,
    sim: Simulator,
    tally: Tally,
    /// The tick state, reused every tick.
    ts: TickState,
    /// The controls accepted for the current tick, one slot per robot.
    slots: Vec<Option<Box<ControlMsg>>>,
    clock: Option<RealtimeClock>,
    /// The collection deadline of a tick.
    deadline: Duration,
    n: usize,
    nx: usize,
    error: Option<String>,
    /// Sees every record right after it is logged (`coordinator run --live`).
    observer: Option<&'o mut dyn TickObserver>,
}

impl<'a, 'o> Lockstep<'a, 'o> {
    fn new(
        sc: &'a Scenario,
        session: &'a mut Session,
        writer: &'a mut LogWriter,
        progress: &'a Progress,
        realtime: bool,
    ) -> Self {
        let n = sc.n_robots();
        let model = sc.model();
        let (nx, pd) = (model.state_dim(), model.pos_dim());
        let deadline = Duration::from_millis(sc.sim.deadline_ms);
        let sim = Simulator::new(sc);
        let mut safety = SafetyMetrics::new(nx, pd, sc.sim.collision_radius);
        safety.observe(0, sim.states());
        Self {
            sc,
            session,
            writer,
            progress,
            sim,
            tally: Tally {
                safety,
                comms: CommsMetrics::of(sc),
                reached: vec![false; n],
                first_reached: vec![None; n],
                stuck: StuckMetrics::new(n, nx, pd, sc.dynamics.dt),
                statuses: vec![Vec::new(); n],
                latency_all: Samples::new(),
                latency_agent: vec![Samples::new(); n],
                round_trip: Samples::new(),
                filter: FilterSummary::default(),
                compute_cpu: Samples::new(),
            },
            ts: TickState::with_robots(n),
            slots: vec![None; n],
            clock: realtime.then(|| RealtimeClock::new(sc.dynamics.dt, deadline)),
            deadline,
            n,
            nx,
            error: None,
            observer: None,
        }
    }

    /// Which robots are at their goals at `tick` (and since when).
    fn update_reached(&mut self, tick: u64) {
        let nx = self.nx;
        let t = &mut self.tally;
        for i in 0..self.n {
            t.reached[i] = self
                .sc
                .at_goal(&self.sim.states()[i * nx..(i + 1) * nx], self.sim.goal(i));
            if t.reached[i] && t.first_reached[i].is_none() {
                t.first_reached[i] = Some(tick);
            }
        }
    }

    /// Why the run ends before `tick` is published, if it does.
    fn end_before(&mut self, tick: u64) -> Result<Option<EndReason>> {
        self.update_reached(tick);
        // Once per tick state (`finish` may update `reached` again for the same state).
        let t = &mut self.tally;
        t.stuck.observe(self.sim.states(), &t.reached);
        if self.tally.reached.iter().all(|&r| r) {
            return Ok(Some(EndReason::AllReached));
        }
        if tick >= self.sc.sim.max_ticks {
            return Ok(Some(EndReason::MaxTicks));
        }
        if self.session.ports()?.interrupted() {
            return Ok(Some(EndReason::Interrupted));
        }
        if !self.session.live.iter().any(|&l| l) {
            self.error = Some(format!(
                "every agent process has exited (by tick {tick}): nothing plans any more; see the faults in summary.json and the agents' logs"
            ));
            return Ok(Some(EndReason::NoAgentAlive));
        }
        Ok(None)
    }

    /// Publishes the true states of `tick` (in realtime mode at the tick's wall-clock
    /// boundary; the kill fault, if due, just before).
    fn publish(&mut self, tick: u64) -> Result<Published> {
        self.sim.pack_tick_state(tick, &mut self.ts);
        if let Some(c) = &mut self.tally.comms {
            c.observe(tick, self.sim.states());
        }
        self.session.last_tick = tick;
        // Realtime: publish at the tick's wall-clock boundary, collect until
        // min(dt, deadline) after it.
        let (boundary, start_lag_ns) = match &mut self.clock {
            Some(c) => {
                let (b, lag) = c.wait_for_tick(tick);
                (Some(b), lag)
            }
            None => (None, 0),
        };
        let published_at_ns = messages::clock::monotonic_ns();
        let sent = Instant::now();
        let deadline = match (&self.clock, boundary) {
            (Some(c), Some(b)) => c.deadline(b, sent + self.deadline),
            _ => sent + self.deadline,
        };
        let session = &mut *self.session;
        if let Some(robot) = session.faults.kill_agent
            && tick == session.faults.at_tick
            && session.agents.kill_robot(robot)
        {
            tracing::warn!(robot, tick, "fault injection: SIGKILL sent to the agent");
            session.killed_at = Some((robot, Instant::now()));
        }
        let reached_subs = session.ports()?.publish_tick(&mut self.ts)?;
        if reached_subs < self.n {
            tracing::warn!(
                tick,
                reached_subs,
                "tick state reached fewer agents than expected"
            );
        }
        tracing::debug!(phase = "publish", reached_subs, "tick state published");
        Ok(Published {
            boundary,
            start_lag_ns,
            published_at_ns,
            sent,
            deadline,
        })
    }

    /// Collects the controls of `tick` (anything of another tick is discarded) and writes
    /// the accepted plans; the round trip in ns, or `None` when the run was interrupted.
    fn collect(&mut self, tick: u64, published: &Published) -> Result<Option<u64>> {
        let collected = collect_controls(self.session, tick, published.deadline, &mut self.slots)?;
        let rt = u64::try_from(published.sent.elapsed().as_nanos()).unwrap_or(u64::MAX);
        // Before the next tick is published: the plans its agents may read.
        self.session.ports()?.write_plans(tick, &self.slots)?;
        self.tally.round_trip.record(rt);
        tracing::debug!(
            phase = "collect",
            round_trip_us = rt / 1000,
            controls = self.slots.iter().filter(|s| s.is_some()).count(),
            outcome = ?collected,
            "controls collected"
        );
        if collected == Collected::Deadline {
            let missing: Vec<usize> = (0..self.n).filter(|&i| self.slots[i].is_none()).collect();
            tracing::warn!(
                tick,
                ?missing,
                "deadline passed; fallback controls for the missing robots"
            );
        }
        Ok((collected != Collected::Interrupted).then_some(rt))
    }

    /// Applies the controls of `tick` (the agent's if it arrived and is finite, the
    /// fallback otherwise), integrates, records the faults and writes the tick's records.
    fn apply_and_log(&mut self, tick: u64, published: &Published, rt: u64) -> Result<()> {
        let waited = published.deadline.saturating_duration_since(published.sent);
        let step = self.sim.apply_tick(&TickInputs {
            tick,
            controls: &self.slots,
            live: &self.session.live,
            waited_ms: waited.as_secs_f64() * 1e3,
            deadline_ms: self.sc.sim.deadline_ms,
        });
        tracing::debug!(
            phase = "integrate",
            faults = step.faults.len(),
            "controls applied, dynamics integrated"
        );
        for f in step.faults {
            record_fault(
                &mut self.session.fault_log,
                f.kind,
                f.robot,
                tick,
                f.detail,
                f.detection_ms,
            );
        }
        let t = &mut self.tally;
        for (i, timing) in step.timings.iter().enumerate() {
            if let Some(timing) = timing
                && step.accepted[i]
            {
                t.latency_all.record(timing.latency_ns);
                t.latency_agent[i].record(timing.latency_ns);
                t.compute_cpu.record(timing.phases.compute_cpu_ns);
            }
            t.statuses[i].push(step.record.agents[i].status);
            t.filter.add(step.record.agents[i].filter);
        }
        let timing = TimingRecord {
            tick,
            round_trip_ns: rt,
            published_at_ns: published.published_at_ns,
            start_lag_ns: published.start_lag_ns,
            agents: step.timings,
        };
        self.writer.tick(&step.record, &timing).context(
            "writing the run log (the run was stopped; log.bin is readable up to the last complete tick)",
        )?;
        tracing::debug!(phase = "log", "tick record written");
        if let Some(o) = self.observer.as_deref_mut() {
            o.tick(&step.record);
        }
        if let (Some(c), Some(b)) = (&mut self.clock, published.boundary) {
            c.end_tick(b, self.slots.iter().filter(|s| s.is_none()).count() as u64);
        }
        Ok(())
    }

    /// The states at the start of `tick` (after the previous tick's step): a non-finite true
    /// state ends the run (its metrics would be meaningless: NaN distances count as no
    /// collision); otherwise the safety metrics and the progress line see them.
    fn observe(&mut self, tick: u64) -> Option<EndReason> {
        if let Some(detail) = non_finite_states(self.sim.states(), self.nx) {
            self.error = Some(format!(
                "the true state became non-finite after tick {}: {detail}; the run was stopped (log.bin holds the ticks up to it)",
                tick - 1
            ));
            return Some(EndReason::NonFiniteState);
        }
        let t = &mut self.tally;
        t.safety.observe(tick, self.sim.states());
        self.progress.update(
            tick,
            format!(
                "{} at goal, min d/R {:.2}",
                t.reached.iter().filter(|&&r| r).count(),
                t.safety.min_distance / self.sc.cost.radius
            ),
        );
        None
    }

    /// Writes the end record after `ticks` ticks and hands over the tallies.
    fn finish(mut self, ticks: u64, reason: EndReason) -> Result<SimResult> {
        if reason != EndReason::AllReached {
            self.update_reached(ticks);
        }
        let t = self.tally;
        let end = EndRecord {
            ticks,
            final_states: self.sim.states().to_vec(),
            reached: t.reached.clone(),
            first_reached: t.first_reached.clone(),
            reason,
        };
        self.writer.end(&end).context("closing the run log")?;
        if let Some(o) = self.observer.as_deref_mut() {
            o.end(&end);
        }
        Ok(SimResult {
            ticks,
            reason,
            safety: t.safety,
            comms: t.comms,
            reached: t.reached,
            first_reached: t.first_reached,
            stuck: t.stuck,
            obstacles: self.sim.obstacles().cloned(),
            statuses: t.statuses,
            latency_all: t.latency_all,
            latency_agent: t.latency_agent,
            round_trip: t.round_trip,
            realtime: self.clock.map(|c| c.summary()),
            continuous: self.sim.continuous().clone(),
            clipped: self.sim.clipped_total(),
            filter: t.filter,
            compute_cpu: t.compute_cpu,
            error: self.error,
        })
    }
}

/// `None` when every state is finite, else which robots are not (for the error message).
fn non_finite_states(states: &[f64], nx: usize) -> Option<String> {
    if states.iter().all(|v| v.is_finite()) {
        return None;
    }
    let bad: Vec<usize> = states
        .chunks(nx.max(1))
        .enumerate()
        .filter(|(_, x)| x.iter().any(|v| !v.is_finite()))
        .map(|(i, _)| i)
        .collect();
    Some(format!("robot(s) {bad:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_true_states_are_found_and_named() {
        assert_eq!(non_finite_states(&[0.0, 1.0, 2.0, 3.0], 2), None);
        assert_eq!(
            non_finite_states(&[0.0, 1.0, f64::NAN, 3.0, 4.0, f64::INFINITY], 2),
            Some("robot(s) [1, 2]".to_owned())
        );
    }
}
