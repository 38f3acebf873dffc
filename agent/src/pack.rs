//! The agent's side of the wire format without IPC: what it reads from a [`TickState`], and
//! how it fills its [`ControlMsg`] (with its plan, which the coordinator relays to the
//! agents that select this robot).

use messages::{ControlMsg, PhaseTimings, TickState};

use crate::planning::TickOutput;

/// Buffers of everything the agent reads each tick, sized once for the scenario.
#[derive(Debug, Clone)]
pub struct Inbox {
    n_robots: usize,
    n: usize,
    m: usize,
    /// True states of the current tick, `N * n`.
    pub states: Vec<f64>,
    /// True states of the previous tick.
    pub prev_states: Vec<f64>,
    /// Controls applied over the previous tick, `N * m`.
    pub last_controls: Vec<f64>,
    /// Per robot: marked inert in the tick state (`messages::RobotTick::inert`).
    pub inert: Vec<bool>,
}

impl Inbox {
    /// Buffers for `n_robots` robots with state and control dimensions `n`, `m`.
    pub fn new(n_robots: usize, n: usize, m: usize) -> Self {
        Self {
            n_robots,
            n,
            m,
            states: vec![0.0; n_robots * n],
            prev_states: vec![0.0; n_robots * n],
            last_controls: vec![0.0; n_robots * m],
            inert: vec![false; n_robots],
        }
    }

    /// Reads the states and last controls of a tick (the previous states move to
    /// [`Inbox::prev_states`]).
    pub fn read_tick(&mut self, ts: &TickState) {
        let (n, m) = (self.n, self.m);
        std::mem::swap(&mut self.states, &mut self.prev_states);
        for (j, r) in ts.robots.iter().enumerate().take(self.n_robots) {
            self.states[j * n..(j + 1) * n].copy_from_slice(&r.state[..n]);
            self.last_controls[j * m..(j + 1) * m].copy_from_slice(&r.last_control[..m]);
            self.inert[j] = r.is_inert();
        }
    }
}

/// Fills `c` with the control message of tick `tick`: the planning step's result, the planned
/// controls (`plan`, `T * m`), its latency and the phase timings (`sent_at_ns` is set right
/// before sending).
pub fn pack_control(
    c: &mut ControlMsg,
    robot: u32,
    tick: u64,
    out: &TickOutput,
    plan: &[f64],
    latency_ns: u64,
    timings: PhaseTimings,
) {
    let m = out.control.len();
    c.control_dim = m as u32;
    c.plan_len = (plan.len() / m.max(1)).min(messages::MAX_HORIZON) as u32;
    for (s, step) in plan
        .chunks_exact(m.max(1))
        .take(messages::MAX_HORIZON)
        .enumerate()
    {
        c.plan[s][..m].copy_from_slice(step);
    }
    c.robot = robot;
    c.tick = tick;
    // An agent never reports the coordinator's statuses; if it did, the coordinator would
    // read the unknown code as `fallback`.
    c.status = out.status.to_wire().map_or(u32::MAX, |s| s as u32);
    c.iterations = out.iterations;
    c.residual = out.residual;
    c.control[..m].copy_from_slice(&out.control);
    (c.filter, c.filter_change) = out.filter.to_wire();
    c.set_selection(out.selected.iter().copied());
    c.n_candidates = out.candidates;
    c.n_warm_started = out.warm_started;
    c.latency_ns = latency_ns;
    c.timings = timings;
}

#[cfg(test)]
mod tests {
    use super::*;
    use messages::{ControlStatus, FilterCode};
    use runlog::{AgentStatus, FilterRecord};

    fn output() -> TickOutput {
        TickOutput {
            control: vec![0.25, -0.5],
            status: AgentStatus::ShiftedPlan,
            iterations: 4,
            residual: 1e-3,
            selected: vec![(3, 0.5), (7, 0.75)],
            candidates: 8,
            warm_started: 1,
            selection_ns: 1,
            build_ns: 2,
            solve_ns: 3,
            solve_cpu_ns: 4,
            filter: FilterRecord::Modified { change: 0.125 },
            filter_ns: 5,
        }
    }

    #[test]
    fn control_message_carries_the_planning_result() {
        let mut c = ControlMsg::zeroed();
        let timings = PhaseTimings {
            solve_ns: 3,
            ..PhaseTimings::default()
        };
        pack_control(&mut c, 2, 9, &output(), &[], 77, timings);
        assert_eq!((c.robot, c.tick, c.iterations), (2, 9, 4));
        assert_eq!(c.status(), Some(ControlStatus::ShiftedPlan));
        assert_eq!(c.control[..2], [0.25, -0.5]);
        assert_eq!(c.selected_ids(), [3, 7]);
        assert_eq!(c.selected_scores(), [0.5, 0.75]);
        assert_eq!((c.n_candidates, c.n_warm_started, c.latency_ns), (8, 1, 77));
        assert_eq!(c.timings, timings);
        assert_eq!(c.filter, FilterCode::Modified as u32);
        assert_eq!(
            FilterRecord::from_wire(c.filter, c.filter_change),
            FilterRecord::Modified { change: 0.125 }
        );
        let mut missed = output();
        missed.status = AgentStatus::Missed;
        pack_control(&mut c, 2, 9, &missed, &[], 77, timings);
        assert_eq!(c.status(), None);
    }

    #[test]
    fn plans_round_trip_through_the_control_and_the_plan_entry() {
        let (n, m, t) = (4, 2, 3);
        let plan: Vec<f64> = (0..t * m).map(|v| v as f64).collect();
        let mut c = ControlMsg::zeroed();
        pack_control(&mut c, 1, 5, &output(), &plan, 0, PhaseTimings::default());
        assert_eq!((c.plan_len, c.control_dim), (3, 2));
        assert_eq!(c.plan[2][..2], [4.0, 5.0]);
        let secret = messages::RunSecret([7, 9]);
        let e = messages::PlanEntry::from_control(&c, &secret);
        assert!(e.is_plan_of(1, 5, &secret));
        assert!(
            !e.is_plan_of(1, 3, &secret),
            "a plan of another tick (same parity)"
        );
        assert!(!e.is_plan_of(0, 5, &secret), "another robot's plan");
        assert!(
            !e.is_plan_of(1, 5, &messages::RunSecret([7, 8])),
            "another run"
        );
        assert!(!messages::PlanEntry::empty().is_plan_of(0, 0, &messages::RunSecret::default()));
        let mut out = vec![-1.0; t * m];
        assert!(e.copy_plan_of(1, 5, &secret, (t, m), &mut out));
        assert_eq!(out, plan, "the plan comes back step-major");
        let mut other = vec![-1.0; 2 * m];
        assert!(
            !e.copy_plan_of(1, 5, &secret, (2, m), &mut other),
            "another horizon"
        );
        assert!(
            !e.copy_plan_of(1, 3, &secret, (t, m), &mut out),
            "another tick"
        );
        assert!(other.iter().all(|&v| v == -1.0), "untouched when refused");

        let mut ts = TickState::with_robots(2);
        ts.robots[1].state[..4].copy_from_slice(&[1.0, 2.0, 3.0, 4.0]);
        ts.robots[0].last_control[..2].copy_from_slice(&[0.5, 0.5]);
        let mut inbox = Inbox::new(2, n, m);
        inbox.read_tick(&ts);
        ts.robots[1].state[0] = 9.0;
        inbox.read_tick(&ts);
        assert_eq!(inbox.states[4..8], [9.0, 2.0, 3.0, 4.0]);
        assert_eq!(inbox.prev_states[4..8], [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(inbox.last_controls[..2], [0.5, 0.5]);
    }
}
