//! The coordinator's tick step without processes: given the controls that arrived for a tick
//! (and which agents are alive), decide every robot's applied control (the fallback policy),
//! produce the tick's log record and the faults it shows, and integrate the true dynamics.
//! The tick loop ([`crate::run`]) only adds IPC, the clock and the files around it.
//!
//! The fallback policy, per robot:
//!
//! | what arrived | applied | status |
//! |---|---|---|
//! | a control with finite values | it | the agent's status (a rejected solve shows as a `solver_fallback` fault) |
//! | a control with a non-finite value | the model's fallback (brake / hover) | `fallback`, fault `solver_fallback` |
//! | nothing, agent alive | the model's fallback | `missed`, fault `deadline_missed` |
//! | nothing, agent dead | the model's fallback | `dead` |
//!
//! With `[limits]`, the applied control is then saturated as real actuators would: each
//! input clipped to its bounds (the fallback brake is scaled into the box, keeping its
//! direction), and for the double integrator the acceleration along the velocity reduced so
//! that the speed at the end of the tick does not exceed `speed_max`. A changed control is
//! logged as `clipped` and counted in `summary.json`.
//!
//! **Inert marks** (`messages::RobotTick::inert`, protocol v7): the tick state of tick `k`
//! marks robot `j` when its status was `dead` at a tick before `k`, or when none of its
//! controls of the last [`messages::INERT_AFTER_MISSES`] ticks was applied (`missed`, or a
//! non-finite control); an accepted control clears the second cause at the next tick. The
//! marks depend on the earlier ticks' records only, so a lockstep run stays reproducible;
//! they are logged per tick ([`TickRecord::inert`]).
//!
//! The simulator also measures the continuous-time safety of every tick
//! ([`crate::metrics::ContinuousMetrics`]): exactly for the double integrator, at every
//! substep and a finer sampling for the quadrotor.

use messages::{ControlMsg, TickState};
use planner::{Dynamics, Model, RobotModel};
use runlog::{
    AgentRecord, AgentStatus, AgentTiming, ControlSource, FallbackCause, FaultKind, FilterRecord,
    TickRecord,
};
use scenario::Scenario;

use crate::metrics::{ContinuousMetrics, FINE_SAMPLES, ObstacleMetrics};

/// What arrived for one tick.
#[derive(Debug, Clone, Copy)]
pub struct TickInputs<'a> {
    /// Tick `k`.
    pub tick: u64,
    /// Per robot: its control message of tick `k`, if it arrived before the deadline.
    pub controls: &'a [Option<Box<ControlMsg>>],
    /// Per robot: whether its agent process is still running.
    pub live: &'a [bool],
    /// How long the coordinator waited for the controls, ms (the detection time of a miss).
    pub waited_ms: f64,
    /// The lockstep deadline of the scenario, ms (named in the fault record).
    pub deadline_ms: u64,
}

/// A fault a tick showed.
#[derive(Debug, Clone, PartialEq)]
pub struct TickFault {
    /// What happened.
    pub kind: FaultKind,
    /// The robot.
    pub robot: u32,
    /// Details for the fault record.
    pub detail: String,
    /// Detection time, ms, when known.
    pub detection_ms: Option<f64>,
}

/// The result of one tick step.
#[derive(Debug, Clone, PartialEq)]
pub struct TickStep {
    /// The tick's record of `log.bin` (states at the start of the tick, applied controls).
    pub record: TickRecord,
    /// Per robot: the timings of its message, if one arrived.
    pub timings: Vec<Option<AgentTiming>>,
    /// Per robot: whether the agent's own control was applied (it arrived and was finite).
    pub accepted: Vec<bool>,
    /// The faults of this tick, in robot order.
    pub faults: Vec<TickFault>,
}

/// The true state of all robots and the rules that move it.
#[derive(Debug, Clone)]
pub struct Simulator {
    /// `sim.log_plans`: the accepted plans go into the records.
    log_plans: bool,
    plan_model: Model,
    true_model: Model,
    substeps: u32,
    n: usize,
    nx: usize,
    m: usize,
    states: Vec<f64>,
    controls: Vec<f64>,
    reported: Vec<bool>,
    /// Per robot: its agent was found dead at an earlier tick.
    dead: Vec<bool>,
    /// Per robot: consecutive ticks up to the last one without an applied own control.
    unaccepted: Vec<u32>,
    /// Per robot: the inert mark of the next tick state (module documentation).
    inert: Vec<bool>,
    goals: Vec<Vec<f64>>,
    scratch: Vec<f64>,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
    speed_max: Option<f64>,
    dt: f64,
    /// Model with step `dt / (substeps * FINE_SAMPLES)` for the sampled continuous check.
    fine_model: Model,
    continuous: ContinuousMetrics,
    /// Robot-obstacle clearance (scenarios with obstacles).
    obstacles: Option<ObstacleMetrics>,
    clipped_total: u64,
    /// Scratch of the continuous-time check: positions, velocities, accelerations (`N * pd`).
    pos: Vec<f64>,
    vel: Vec<f64>,
    acc: Vec<f64>,
    fine: Vec<f64>,
    /// Copies of the states integrated with the finer step (quadrotor check), `N * n`.
    fine_states: Vec<f64>,
}

impl Simulator {
    /// All robots at rest at their starts (a resolved scenario).
    pub fn new(sc: &Scenario) -> Self {
        let n = sc.n_robots();
        let plan_model = sc.model();
        let (nx, m) = (plan_model.state_dim(), plan_model.control_dim());
        let pd = plan_model.pos_dim();
        let fine_dt = sc.dynamics.dt / (f64::from(sc.dynamics.substeps) * f64::from(FINE_SAMPLES));
        let states: Vec<f64> = (0..n).flat_map(|i| sc.start_state(i)).collect();
        let mut continuous = ContinuousMetrics::new(pd, sc.sim.collision_radius);
        let pos: Vec<f64> = (0..n)
            .flat_map(|i| states[i * nx..i * nx + pd].to_vec())
            .collect();
        continuous.observe_positions(0, 0.0, &pos);
        let mut obstacles = ObstacleMetrics::of(&sc.obstacles, pd, sc.sim.collision_radius);
        if let Some(o) = &mut obstacles {
            o.observe_positions(0, 0.0, &pos);
        }
        Self {
            obstacles,
            bounds: sc.control_bounds(),
            speed_max: sc.speed_limit(),
            dt: sc.dynamics.dt,
            fine_model: sc.dynamics.model.model(fine_dt),
            continuous,
            clipped_total: 0,
            pos,
            vel: vec![0.0; n * pd],
            acc: vec![0.0; n * pd],
            fine: vec![0.0; nx],
            fine_states: vec![0.0; n * nx],
            true_model: sc.substep_model(),
            substeps: sc.dynamics.substeps,
            n,
            nx,
            m,
            states,
            controls: vec![0.0; n * m],
            reported: vec![false; n],
            dead: vec![false; n],
            unaccepted: vec![0; n],
            inert: vec![false; n],
            goals: (0..n).map(|i| sc.goal_state(i)).collect(),
            scratch: vec![0.0; nx],
            plan_model,
            log_plans: sc.sim.log_plans,
        }
    }

    /// True states, `N * n`, robot-major.
    pub fn states(&self) -> &[f64] {
        &self.states
    }

    /// The robot-obstacle metrics so far (scenarios with obstacles).
    pub fn obstacles(&self) -> Option<&ObstacleMetrics> {
        self.obstacles.as_ref()
    }

    /// The continuous-time safety metrics so far.
    pub fn continuous(&self) -> &ContinuousMetrics {
        &self.continuous
    }

    /// Agent-ticks whose control the limits changed.
    pub fn clipped_total(&self) -> u64 {
        self.clipped_total
    }

    /// Robot `i`'s goal state.
    pub fn goal(&self, i: usize) -> &[f64] {
        &self.goals[i]
    }

    /// Fills the tick state of tick `tick`: true states, last applied controls and whether
    /// each robot's last control was accepted.
    pub fn pack_tick_state(&self, tick: u64, ts: &mut TickState) {
        let (nx, m) = (self.nx, self.m);
        ts.set_robots(self.n);
        ts.tick = tick;
        ts.state_dim = nx as u32;
        ts.control_dim = m as u32;
        for (j, r) in ts.robots.iter_mut().enumerate() {
            r.state[..nx].copy_from_slice(&self.states[j * nx..(j + 1) * nx]);
            r.last_control[..m].copy_from_slice(&self.controls[j * m..(j + 1) * m]);
            r.reported = u32::from(self.reported[j]);
            r.inert = u32::from(self.inert[j]);
        }
    }

    /// Per robot: whether the next tick state marks it inert (module documentation).
    pub fn inert(&self) -> &[bool] {
        &self.inert
    }

    /// Applies the controls of one tick (the fallback policy of the module documentation),
    /// then integrates the true dynamics over the tick.
    pub fn apply_tick(&mut self, input: &TickInputs<'_>) -> TickStep {
        let (n, nx, m) = (self.n, self.nx, self.m);
        let mut agents = Vec::with_capacity(n);
        let mut timings = Vec::with_capacity(n);
        let mut faults = Vec::new();
        let mut accepted = vec![false; n];
        for i in 0..n {
            let x = &self.states[i * nx..(i + 1) * nx];
            let u = &mut self.controls[i * m..(i + 1) * m];
            let msg = input.controls[i].as_deref();
            timings.push(msg.map(AgentTiming::from));
            let mut rec = match msg {
                Some(msg) if msg.control[..m].iter().all(|v| v.is_finite()) => {
                    u.copy_from_slice(&msg.control[..m]);
                    accepted[i] = true;
                    AgentRecord {
                        status: msg
                            .status()
                            .map_or(AgentStatus::Fallback, AgentStatus::from_wire),
                        iterations: msg.iterations,
                        residual: msg.residual,
                        selected: msg.selected_ids(),
                        scores: msg.selected_scores(),
                        candidates: msg.n_candidates,
                        warm_started: msg.n_warm_started,
                        filter: FilterRecord::from_wire(msg.filter, msg.filter_change),
                        clipped: false,
                        plan: if self.log_plans {
                            plan_of(msg, m)
                        } else {
                            Vec::new()
                        },
                    }
                }
                other => {
                    self.plan_model.fallback_control(x, u);
                    let status = if other.is_some() {
                        AgentStatus::Fallback
                    } else if input.live[i] {
                        AgentStatus::Missed
                    } else {
                        AgentStatus::Dead
                    };
                    AgentRecord::unsolved(status)
                }
            };
            rec.clipped = saturate(
                &self.plan_model,
                self.bounds.as_ref(),
                self.speed_max,
                x,
                u,
                accepted[i],
            );
            self.clipped_total += u64::from(rec.clipped);
            if let Some(f) = fault_of(rec.status, i as u32, input) {
                faults.push(f);
            }
            self.reported[i] = msg.is_some();
            agents.push(rec);
        }
        let record = TickRecord {
            tick: input.tick,
            states: self.states.clone(),
            controls: self.controls.clone(),
            inert: self.inert.clone(),
            agents,
        };
        self.update_inert(&record.agents, &accepted);
        self.observe_continuous(input.tick);
        for i in 0..n {
            let x = &mut self.states[i * nx..(i + 1) * nx];
            for _ in 0..self.substeps {
                self.true_model
                    .step(x, &self.controls[i * m..(i + 1) * m], &mut self.scratch);
                x.copy_from_slice(&self.scratch);
            }
        }
        TickStep {
            record,
            timings,
            accepted,
            faults,
        }
    }
}

/// The plan a control carries (`plan_len` steps of `m` values, step-major), or nothing when
/// the message's control dimension is not the model's.
fn plan_of(msg: &ControlMsg, m: usize) -> Vec<f64> {
    let steps = (msg.plan_len as usize).min(messages::MAX_HORIZON);
    if msg.control_dim as usize != m {
        return Vec::new();
    }
    msg.plan[..steps]
        .iter()
        .flat_map(|u| u[..m].iter().copied())
        .collect()
}

impl Simulator {
    /// The inert marks of the next tick state, from this tick's statuses and acceptances.
    fn update_inert(&mut self, agents: &[AgentRecord], accepted: &[bool]) {
        for (i, (a, &ok)) in agents.iter().zip(accepted).enumerate() {
            self.dead[i] |= a.status == AgentStatus::Dead;
            self.unaccepted[i] = if ok {
                0
            } else {
                self.unaccepted[i].saturating_add(1)
            };
            self.inert[i] = self.dead[i] || self.unaccepted[i] >= messages::INERT_AFTER_MISSES;
        }
    }

    /// The continuous-time check of tick `tick` (states at its start, controls held).
    fn observe_continuous(&mut self, tick: u64) {
        let (n, nx, m) = (self.n, self.nx, self.m);
        let pd = self.plan_model.pos_dim();
        let t0 = tick as f64 * self.dt;
        if self.plan_model.quadratic_within_tick() {
            for i in 0..n {
                let x = &self.states[i * nx..(i + 1) * nx];
                self.pos[i * pd..(i + 1) * pd].copy_from_slice(&x[..pd]);
                self.plan_model
                    .velocity(x, &mut self.vel[i * pd..(i + 1) * pd]);
                self.plan_model.acceleration(
                    x,
                    &self.controls[i * m..(i + 1) * m],
                    &mut self.acc[i * pd..(i + 1) * pd],
                );
            }
            self.continuous
                .observe_quadratic(tick, t0, self.dt, &self.pos, &self.vel, &self.acc);
            if let Some(o) = &mut self.obstacles {
                o.observe_quadratic(tick, t0, self.dt, &self.pos, &self.vel, &self.acc);
            }
        } else {
            // Integrate copies with the finer step; sample after every fine step (the
            // substep ends included, up to the finer integration's accuracy).
            let steps = self.substeps * FINE_SAMPLES;
            let h = self.dt / f64::from(steps);
            self.fine_states.copy_from_slice(&self.states);
            for s in 1..=steps {
                for i in 0..n {
                    let x = &mut self.fine_states[i * nx..(i + 1) * nx];
                    self.fine_model
                        .step(x, &self.controls[i * m..(i + 1) * m], &mut self.fine);
                    x.copy_from_slice(&self.fine);
                    self.pos[i * pd..(i + 1) * pd].copy_from_slice(&x[..pd]);
                }
                self.continuous
                    .observe_positions(tick, t0 + h * f64::from(s), &self.pos);
                if let Some(o) = &mut self.obstacles {
                    o.observe_positions(tick, t0 + h * f64::from(s), &self.pos);
                }
            }
        }
    }
}

/// Saturates control `u` of a robot at state `x` to the limits; returns whether it changed
/// it. `own` says the control is the agent's (clipped per input, as an actuator saturates)
/// rather than the coordinator's fallback (scaled into the box, keeping its braking
/// direction).
fn saturate(
    model: &Model,
    bounds: Option<&(Vec<f64>, Vec<f64>)>,
    speed_max: Option<f64>,
    x: &[f64],
    u: &mut [f64],
    own: bool,
) -> bool {
    let before: [f64; 4] = std::array::from_fn(|c| u.get(c).copied().unwrap_or(0.0));
    let bounds = bounds.map(|(lo, hi)| (lo.as_slice(), hi.as_slice()));
    if own {
        planner::filter::actuate(model, x, u, bounds, speed_max);
    } else {
        if let Some((lo, hi)) = bounds {
            planner::filter::scale_into_box(u, lo, hi);
        }
        planner::filter::limit_speed_in_box(model, x, u, bounds, speed_max);
    }
    u.iter().zip(before).any(|(a, b)| *a != b)
}

/// The fault a status shows: a missed deadline, or a solve the agent rejected (the
/// `runlog::status` module's [`FallbackCause`]s; a dead robot was reported when it died).
fn fault_of(s: AgentStatus, robot: u32, input: &TickInputs<'_>) -> Option<TickFault> {
    match s.source() {
        ControlSource::Fallback(FallbackCause::Missed) => Some(TickFault {
            kind: FaultKind::DeadlineMissed,
            robot,
            detail: format!(
                "no control within the {} ms deadline; fallback control applied",
                input.deadline_ms
            ),
            detection_ms: Some(input.waited_ms),
        }),
        ControlSource::Fallback(FallbackCause::Rejected) => Some(TickFault {
            kind: FaultKind::SolverFallback,
            robot,
            detail: format!("solve rejected by the agent: {}", s.name()),
            detection_ms: None,
        }),
        ControlSource::Fallback(FallbackCause::Dead)
        | ControlSource::Game { .. }
        | ControlSource::Pd => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use messages::ControlStatus;
    use std::path::Path;

    fn grid3x3() -> Result<Scenario, scenario::ScenarioError> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3.toml");
        Ok(Scenario::load(&path)?.resolve())
    }

    fn msg(robot: u32, tick: u64, status: ControlStatus, u: [f64; 2]) -> Option<Box<ControlMsg>> {
        let mut c = ControlMsg::zeroed();
        c.robot = robot;
        c.tick = tick;
        c.status = status as u32;
        c.iterations = 3;
        c.control[..2].copy_from_slice(&u);
        c.latency_ns = 1000 + u64::from(robot);
        Some(Box::new(c))
    }

    fn inputs<'a>(controls: &'a [Option<Box<ControlMsg>>], live: &'a [bool]) -> TickInputs<'a> {
        TickInputs {
            tick: 0,
            controls,
            live,
            waited_ms: 150.0,
            deadline_ms: 150,
        }
    }

    #[test]
    fn accepted_controls_are_integrated_exactly() -> Result<(), Box<dyn std::error::Error>> {
        let sc = grid3x3()?;
        let mut sim = Simulator::new(&sc);
        let x0 = sim.states().to_vec();
        let controls: Vec<_> = (0..9)
            .map(|i| msg(i, 0, ControlStatus::Converged, [0.5, -0.25]))
            .collect();
        let step = sim.apply_tick(&inputs(&controls, &[true; 9]));
        assert_eq!(step.record.states, x0);
        assert_eq!(step.record.controls, [0.5, -0.25].repeat(9));
        assert!(step.faults.is_empty());
        assert!(
            step.record
                .agents
                .iter()
                .all(|a| a.status == AgentStatus::Converged && a.iterations == 3)
        );
        assert_eq!(step.timings[4].map(|t| t.latency_ns), Some(1004));
        // Double integrator from rest over dt: x += u dt^2 / 2, v += u dt.
        let dt = sc.dynamics.dt;
        let x = &sim.states()[..4];
        assert!((x[0] - (x0[0] + 0.5 * 0.5 * dt * dt)).abs() < 1e-12);
        assert!((x[3] - (-0.25 * dt)).abs() < 1e-12);
        let mut ts = TickState::zeroed();
        sim.pack_tick_state(1, &mut ts);
        assert_eq!((ts.tick, ts.n_robots, ts.state_dim), (1, 9, 4));
        assert_eq!(ts.robots.len(), 9);
        assert_eq!(ts.robots[8].last_control[..2], [0.5, -0.25]);
        assert!(ts.robots.iter().all(|r| r.reported == 1));
        Ok(())
    }

    #[test]
    fn fallback_policy_missed_dead_non_finite_and_rejected()
    -> Result<(), Box<dyn std::error::Error>> {
        let sc = grid3x3()?;
        let mut sim = Simulator::new(&sc);
        // Give every robot some speed so that the brake fallback is visible.
        let go: Vec<_> = (0..9)
            .map(|i| msg(i, 0, ControlStatus::Converged, [1.0, 1.0]))
            .collect();
        sim.apply_tick(&inputs(&go, &[true; 9]));
        let mut controls: Vec<_> = (0..9)
            .map(|i| msg(i, 1, ControlStatus::MaxIterations, [0.1, 0.1]))
            .collect();
        controls[1] = None; // alive: missed
        controls[2] = None; // dead
        controls[3] = msg(3, 1, ControlStatus::Converged, [f64::NAN, 0.0]);
        controls[4] = msg(4, 1, ControlStatus::ShiftedPlan, [0.2, 0.0]);
        let mut live = [true; 9];
        live[2] = false;
        let mut input = inputs(&controls, &live);
        input.tick = 1;
        let before = sim.states().to_vec();
        let step = sim.apply_tick(&input);
        let status: Vec<AgentStatus> = step.record.agents.iter().map(|a| a.status).collect();
        use AgentStatus::*;
        assert_eq!(
            status[..5],
            [MaxIterations, Missed, Dead, Fallback, ShiftedPlan]
        );
        // Brake: the double integrator's fallback opposes the velocity.
        let mut brake = [0.0; 2];
        sc.model().fallback_control(&before[4..8], &mut brake);
        assert_eq!(step.record.controls[2..4], brake);
        assert!(brake[0] < 0.0);
        for robot in 1..=3 {
            assert_eq!(step.record.controls[2 * robot..2 * robot + 2], brake);
        }
        assert_eq!(step.record.controls[8..10], [0.2, 0.0]);
        let kinds: Vec<(FaultKind, u32)> = step.faults.iter().map(|f| (f.kind, f.robot)).collect();
        assert_eq!(
            kinds,
            [
                (FaultKind::DeadlineMissed, 1),
                (FaultKind::SolverFallback, 3),
                (FaultKind::SolverFallback, 4)
            ]
        );
        assert_eq!(step.faults[0].detection_ms, Some(150.0));
        assert!(step.timings[1].is_none() && step.timings[3].is_some());
        assert_eq!(step.accepted[..5], [true, false, false, false, true]);
        assert!(step.record.agents[1].residual.is_nan());
        let mut ts = TickState::zeroed();
        sim.pack_tick_state(2, &mut ts);
        let reported: Vec<u32> = ts.robots[..5].iter().map(|r| r.reported).collect();
        assert_eq!(reported, [1, 0, 0, 1, 1]);
        Ok(())
    }

    #[test]
    fn dead_robots_are_marked_at_once_unresponsive_ones_after_k_misses()
    -> Result<(), Box<dyn std::error::Error>> {
        let sc = grid3x3()?;
        let mut sim = Simulator::new(&sc);
        let k = u64::from(messages::INERT_AFTER_MISSES);
        let mut live = [true; 9];
        live[2] = false;
        let mut ts = TickState::zeroed();
        // Robot 2 dead from tick 0, robot 1 misses ticks 0..k and answers at tick k.
        for tick in 0..=k + 1 {
            let mut controls: Vec<_> = (0..9)
                .map(|i| msg(i, tick, ControlStatus::Converged, [0.1, 0.0]))
                .collect();
            controls[2] = None;
            if tick < k {
                controls[1] = None;
            }
            let mut input = inputs(&controls, &live);
            input.tick = tick;
            let step = sim.apply_tick(&input);
            // The record holds the marks of this tick's state.
            assert_eq!(step.record.inert[2], tick > 0, "tick {tick}");
            assert_eq!(step.record.inert[1], tick == k, "tick {tick}");
            sim.pack_tick_state(tick + 1, &mut ts);
            let marked: Vec<usize> = (0..9).filter(|&j| ts.robots[j].is_inert()).collect();
            let want: Vec<usize> = if tick + 1 == k { vec![1, 2] } else { vec![2] };
            assert_eq!(marked, want, "tick state {}", tick + 1);
            assert!(sim.inert()[2]);
        }
        Ok(())
    }

    #[test]
    fn dead_quadrotor_hovers_and_substeps_give_the_exact_motion()
    -> Result<(), Box<dyn std::error::Error>> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3x3.toml");
        let sc = Scenario::load(&path)?.resolve();
        let n = sc.n_robots();
        let mut sim = Simulator::new(&sc);
        let x0 = sim.states().to_vec();
        let none: Vec<Option<Box<ControlMsg>>> = vec![None; n];
        let step = sim.apply_tick(&inputs(&none, &vec![false; n]));
        assert!(
            step.record
                .agents
                .iter()
                .all(|a| a.status == AgentStatus::Dead)
        );
        assert!(
            step.faults.is_empty(),
            "a dead robot is reported when it dies"
        );
        // Hover: zero control relative to hover keeps a hovering quadrotor where it is.
        assert!(step.record.controls.iter().all(|&u| u == 0.0));
        let drift = sim
            .states()
            .iter()
            .zip(&x0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(drift < 1e-9, "hovering quadrotors moved by {drift}");

        // The double integrator is discretized exactly, so two half steps are one step.
        let mut sc2 = grid3x3()?;
        let one = {
            let mut sim = Simulator::new(&sc2);
            let c: Vec<_> = (0..9)
                .map(|i| msg(i, 0, ControlStatus::Converged, [0.3, 0.7]))
                .collect();
            sim.apply_tick(&inputs(&c, &[true; 9]));
            sim.states().to_vec()
        };
        sc2.dynamics.substeps = 2;
        let mut sim = Simulator::new(&sc2);
        let c: Vec<_> = (0..9)
            .map(|i| msg(i, 0, ControlStatus::Converged, [0.3, 0.7]))
            .collect();
        sim.apply_tick(&inputs(&c, &[true; 9]));
        for (a, b) in sim.states().iter().zip(&one) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        Ok(())
    }
}
