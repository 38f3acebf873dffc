//! One robot's receding-horizon planning step, free of IPC: selection of `p` players among
//! the robots within the communication radius (in broadcast mode: among those heard,
//! [`Heard`]), the local `(p+1)`-player game with warm start,
//! the solve, the fallbacks, and (with `[safety] filter = "cbf"`) the safety filter of the
//! control against every robot within the sensing radius ([`planner::filter`]).
//!
//! **Inert robots** ([`TickInput::inert`], the tick state's `messages::RobotTick::inert`:
//! agent dead or unresponsive, so the coordinator brakes it) are static obstacles: the
//! selection sees them at rest (position kept, every other state entry zero: zero velocity,
//! for the quadrotor also level, i.e. hovering; zero last control; previous state equal to the
//! current one), and in the game such a robot is a *fixed* player (`Problem::fixed`) at that
//! rest state with zero controls, so its predicted trajectory is its position held still.
//! Fixed rather than an optimizing player with its goal at its position: an optimizing
//! player would still dodge the ego (it is a player of the game), which a braking robot does
//! not; a fixed player has no first-order conditions and no second-order check, so the
//! solver's equilibrium and its Nash certificate are those of the game among the live
//! players, with the inert robot's trajectory as given data in their collision costs, which
//! is exactly the situation. The safety filter gets the mask with the true states (the robot
//! is braking to rest, not yet at rest).
//! [`LocalPlanner::plan`] is deterministic: the same inputs give the same outputs bit for bit.

use planner::RobotModel;
use std::collections::BTreeMap;
use std::time::Instant;

use planner::selection::Ranked;
use planner::solver::shift_controls;
use planner::{
    Dynamics, GameParams, Model, PlannerError, PlayerCost, SelectionParams, Settings, SolveStatus,
    Solver,
};
use planner::{FilterOutcome, SafetyFilter};
use runlog::{AgentStatus, FilterRecord};
use scenario::{PlanMethod, Scenario};

/// Reads robot `j`'s planned controls from tick `k-1` (`T * m`, step-major) into the buffer
/// and says whether it had a usable one (see the determinism rule in the `messages` crate);
/// the buffer is left untouched otherwise. Called only for the selected players: the agent's
/// work per tick grows with `p`, not with `N`.
pub type PlanSource<'a> = &'a dyn Fn(usize, &mut [f64]) -> bool;

/// No plans at all (tests, and the agent's first tick).
pub fn no_plans(_: usize, _: &mut [f64]) -> bool {
    false
}

/// Everything the agent knows at tick `k` (slices of all `N` robots, row-major).
#[derive(Clone, Copy)]
pub struct TickInput<'a> {
    /// Tick `k`.
    pub tick: u64,
    /// True states at tick `k`, `N * n`.
    pub states: &'a [f64],
    /// Controls applied over tick `k-1`, `N * m`.
    pub last_controls: &'a [f64],
    /// True states at tick `k-1`, if this agent saw that tick.
    pub prev_states: Option<&'a [f64]>,
    /// Robot `j`'s planned controls from tick `k-1`, read on demand.
    pub plans: PlanSource<'a>,
    /// Broadcast mode (`[comms]`): what this agent heard. `None` (global mode): every robot
    /// is known and `states` are the true states.
    pub heard: Option<Heard<'a>>,
    /// Per robot: marked inert in the tick state (see the module documentation); empty when
    /// no robot is. The ego's own entry is ignored.
    pub inert: &'a [bool],
}

/// The broadcast-mode view of a tick ([`crate::comms::Knowledge`]): `TickInput::states`,
/// `last_controls` and `prev_states` then hold the last heard broadcasts, and these say which
/// entries are valid.
#[derive(Debug, Clone, Copy)]
pub struct Heard<'a> {
    /// Whether robot `j` was ever heard; unknown robots are never candidates.
    pub known: &'a [bool],
    /// Whether `prev_states[j]` is valid (`j` heard at two consecutive ticks).
    pub prev_known: &'a [bool],
    /// True states (`N * n`) for the safety filter, whose sensing is the robot's own
    /// sensors, not communication.
    pub sensed_states: &'a [f64],
}

impl std::fmt::Debug for TickInput<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TickInput")
            .field("tick", &self.tick)
            .finish_non_exhaustive()
    }
}

/// The result of one planning step.
#[derive(Debug, Clone, PartialEq)]
pub struct TickOutput {
    /// Control to apply (length `m`).
    pub control: Vec<f64>,
    /// How it was obtained (never `missed` or `dead`: those are the coordinator's).
    pub status: AgentStatus,
    /// Newton iterations.
    pub iterations: u32,
    /// Residual at the returned point.
    pub residual: f64,
    /// Selected players (id, score), most significant first.
    pub selected: Vec<(u32, f64)>,
    /// Robots within the communication radius.
    pub candidates: u32,
    /// Selected players whose warm start came from their previous plan.
    pub warm_started: u32,
    /// Selection time, ns.
    pub selection_ns: u64,
    /// Game-building time, ns.
    pub build_ns: u64,
    /// Solve time, ns.
    pub solve_ns: u64,
    /// CPU time of this thread during the solve, ns (excludes time preempted).
    pub solve_cpu_ns: u64,
    /// What the safety filter did ([`FilterRecord::Off`] without a filter).
    pub filter: FilterRecord,
    /// Filter time, ns.
    pub filter_ns: u64,
}

/// The planning state of one robot, kept across ticks.
#[derive(Debug)]
pub struct LocalPlanner {
    me: usize,
    n_robots: usize,
    model: Model,
    n: usize,
    m: usize,
    pd: usize,
    horizon: usize,
    method: PlanMethod,
    players: usize,
    comm_radius: Option<f64>,
    costs: Vec<PlayerCost>,
    params: GameParams,
    selection: SelectionParams,
    settings: Settings,
    /// One solver per game size (re-used; created on first need).
    solvers: BTreeMap<usize, Solver<Model>>,
    /// Own planned controls from the last tick, `T * m`.
    own_plan: Vec<f64>,
    /// Whether `own_plan` holds a plan (an applied solve, or a shifted earlier one).
    have_plan: bool,
    /// Fault injection: ticks at which the solver's output is replaced by NaN.
    nan_ticks: std::ops::Range<u64>,
    ranked: Vec<Ranked>,
    x0: Vec<f64>,
    controls: Vec<f64>,
    /// The costs of the current game's players (overwritten in place each tick).
    game_costs: Vec<PlayerCost>,
    /// The current game's robots, ego first.
    ids: Vec<usize>,
    x_me: Vec<f64>,
    /// The safety filter, when the scenario has one.
    filter: Option<SafetyFilter>,
    /// With inert robots: the states and last controls with theirs at rest (`N * n`, `N * m`).
    rest_states: Vec<f64>,
    rest_controls: Vec<f64>,
    /// Per player of the current game: whether it is a fixed (inert) player.
    game_fixed: Vec<bool>,
    /// The right-hand rule for jams ([`crate::detour`]).
    detour: crate::detour::Detour,
    /// Every obstacle of the scenario, and `planning.obstacle_range` (`None`: all are in
    /// the game).
    obstacles: Vec<planner::Obstacle>,
    obstacle_range: Option<f64>,
    /// The indices of the obstacles now in the game's `params`, and a buffer for the next.
    sensed: Vec<usize>,
    sensing: Vec<usize>,
    /// Guidance around the obstacles (planar scenarios with obstacles).
    guide: Option<guide::Guide>,
    /// How close the ego's game lets it come to an inert robot: the filter's radius plus
    /// 1 cm, or the collision radius plus 10 cm without a filter.
    inert_keep: f64,
    /// The state at which `own_plan`'s first control was applied (`n`).
    plan_origin: Vec<f64>,
    /// The filter changed the last applied control of a nonlinear robot: the next warm start
    /// re-tracks the plan ([`LocalPlanner::retrack_own_plan`]).
    retrack: bool,
}

fn nanos(since: Instant) -> u64 {
    u64::try_from(since.elapsed().as_nanos()).unwrap_or(u64::MAX)
}

impl LocalPlanner {
    /// A planner for robot `me` of the (resolved) scenario.
    pub fn new(scenario: &Scenario, me: usize) -> Result<Self, PlannerError> {
        let n_robots = scenario.n_robots();
        if me >= n_robots {
            return Err(PlannerError::InvalidParameter {
                what: "robot id",
                reason: format!("{me} is not below the number of robots {n_robots}"),
            });
        }
        let model = scenario.model();
        let costs: Vec<PlayerCost> = (0..n_robots).map(|i| scenario.player_cost(i)).collect();
        let mut params = scenario.game_params();
        params.validate(model.control_dim())?;
        let obstacle_range = scenario.planning.obstacle_range;
        if obstacle_range.is_some() {
            // Filled by `sense_obstacles` from the robot's position, tick by tick.
            params.obstacles.list.clear();
        }
        for c in &costs {
            c.validate(model.state_dim(), model.control_dim())?;
        }
        let horizon = scenario.planning.horizon;
        let m = model.control_dim();
        let filter_params = scenario.filter_params();
        // How close the ego's game lets it come to an inert robot (see the field's docs).
        let inert_keep = filter_params
            .as_ref()
            .map_or(scenario.sim.collision_radius + 0.1, |f| f.radius + 0.01);
        let filter = match filter_params {
            Some(params) => Some(
                SafetyFilter::new(model.clone(), params)?
                    .with_obstacles(scenario.obstacles.clone())?,
            ),
            None => None,
        };
        Ok(Self {
            filter,
            me,
            n_robots,
            n: model.state_dim(),
            m,
            pd: model.pos_dim(),
            model,
            horizon,
            method: scenario.planning.method,
            players: scenario.planning.players,
            comm_radius: scenario.planning.comm_radius,
            costs,
            params,
            selection: scenario.selection_params(),
            settings: scenario.solver_settings(),
            solvers: BTreeMap::new(),
            own_plan: vec![0.0; horizon * m],
            have_plan: false,
            nan_ticks: 0..0,
            ranked: Vec::new(),
            x0: Vec::new(),
            controls: Vec::new(),
            game_costs: Vec::new(),
            ids: Vec::new(),
            x_me: Vec::new(),
            rest_states: Vec::new(),
            rest_controls: Vec::new(),
            game_fixed: Vec::new(),
            detour: crate::detour::Detour::default(),
            obstacles: scenario.obstacles.clone(),
            obstacle_range,
            sensed: Vec::new(),
            sensing: Vec::new(),
            guide: guide::Guide::of(scenario),
            inert_keep,
            plan_origin: Vec::new(),
            retrack: false,
        })
    }

    /// Own planned control trajectory after the last [`LocalPlanner::plan`] (`T * m`).
    pub fn own_plan(&self) -> &[f64] {
        &self.own_plan
    }

    /// Fault injection (tests): at the ticks in `ticks` the solver's output is replaced by
    /// NaN, which exercises the fallback of [`judge_solve`].
    pub fn inject_non_finite(&mut self, ticks: std::ops::Range<u64>) {
        self.nan_ticks = ticks;
    }

    /// Horizon `T`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Own goal state.
    pub fn goal(&self) -> &[f64] {
        &self.costs[self.me].goal
    }

    fn state<'a>(&self, all: &'a [f64], j: usize) -> &'a [f64] {
        &all[j * self.n..(j + 1) * self.n]
    }

    fn in_range(&self, states: &[f64], j: usize) -> bool {
        let Some(r) = self.comm_radius else {
            return true;
        };
        let a = self.state(states, self.me);
        let b = self.state(states, j);
        let d2: f64 = (0..self.pd).map(|c| (a[c] - b[c]).powi(2)).sum();
        d2.sqrt() <= r
    }

    /// With inert robots: fills `rest_states` and `rest_controls` with the
    /// input's, those of the inert robots at rest (module documentation); returns whether
    /// there was any (when not, the buffers are untouched and the input is used as it is).
    fn fill_rest_view(&mut self, input: &TickInput<'_>) -> bool {
        let (n, m, pd) = (self.n, self.m, self.pd);
        let me = self.me;
        let inert = |j: usize| other_inert(input.inert, me, j);
        if !(0..self.n_robots).any(inert) {
            return false;
        }
        self.rest_states.clear();
        self.rest_states.extend_from_slice(input.states);
        self.rest_controls.clear();
        self.rest_controls.extend_from_slice(input.last_controls);
        for j in (0..self.n_robots).filter(|&j| inert(j)) {
            self.rest_states[j * n + pd..(j + 1) * n].fill(0.0);
            self.rest_controls[j * m..(j + 1) * m].fill(0.0);
        }
        true
    }

    /// One planning step: the game (or the `none` baseline), then the safety filter if the
    /// scenario has one. Returns an error only for inputs of the wrong size.
    pub fn plan(&mut self, input: &TickInput<'_>) -> Result<TickOutput, PlannerError> {
        let mut out = self.plan_unfiltered(input)?;
        if let Some(filter) = &mut self.filter {
            let start = Instant::now();
            let mut wanted = [0.0; messages::MAX_CONTROL];
            let m = out.control.len().min(messages::MAX_CONTROL);
            wanted[..m].copy_from_slice(&out.control[..m]);
            let sensed = input.heard.map_or(input.states, |h| h.sensed_states);
            // Inert robots brake (the coordinator's fallback): the ego takes their pair's
            // whole margin (planner::filter docs).
            let report =
                filter.filter(self.me, sensed, input.inert, &wanted[..m], &mut out.control)?;
            self.retrack = report.outcome != FilterOutcome::Unchanged
                && !self.model.is_linear()
                && self.have_plan;
            self.plan_origin.clone_from(&self.x_me);
            out.filter = match report.outcome {
                FilterOutcome::Unchanged => FilterRecord::Unchanged,
                FilterOutcome::Modified => FilterRecord::Modified {
                    change: report.change,
                },
                FilterOutcome::Infeasible => {
                    tracing::debug!(
                        tick = input.tick,
                        neighbours = report.neighbours,
                        "safety filter: the conic program failed numerically; braking"
                    );
                    FilterRecord::Infeasible {
                        change: report.change,
                    }
                }
            };
            out.filter_ns = nanos(start);
        }
        Ok(out)
    }

    /// Shifts `own_plan` by one step for a robot whose last control the filter changed. The
    /// plain shift would replay the plan open loop from a state it was not made for, and a
    /// quadrotor diverges from it within the horizon (the game's single shooting then starts
    /// from residuals of 1e7 and more: 4x4x4 seed 3, robot 48). Instead the plan's states
    /// `xref` are tracked with the brake's own feedback, `u'_k = u_{k+1} + b(x_k) -
    /// b(xref_{k+1})` (exactly the shift when the robot is on its plan).
    fn retrack_own_plan(&mut self) {
        let (n, m, t) = (self.n, self.m, self.horizon);
        let old = self.own_plan.clone();
        let mut xref = self.plan_origin.clone();
        let mut x = self.x_me.clone();
        let mut next = vec![0.0; n];
        let (mut b, mut bref, mut u) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        self.model.step(&xref, &old[..m], &mut next);
        xref.copy_from_slice(&next);
        for k in 0..t.saturating_sub(1) {
            let planned = (k + 1) * m..(k + 2) * m;
            self.model.fallback_control(&x, &mut b);
            self.model.fallback_control(&xref, &mut bref);
            for c in 0..m {
                u[c] = old[planned.start + c] + b[c] - bref[c];
            }
            self.model.step(&xref, &old[planned], &mut next);
            xref.copy_from_slice(&next);
            self.model.step(&x, &u, &mut next);
            x.copy_from_slice(&next);
            self.own_plan[k * m..(k + 1) * m].copy_from_slice(&u);
        }
        if !self.own_plan.iter().all(|v| v.is_finite()) {
            self.own_plan.copy_from_slice(&old);
            shift_controls(&mut self.own_plan, 1, t, m);
        }
    }

    /// A fixed (inert) player is a static obstacle whose position is known, so the ego's game
    /// keeps it only [`Self::inert_keep`] away instead of the repulsion radius `R` (which
    /// leaves room for the uncertain motion of live players): the fixed player is placed
    /// `R - keep` farther from the ego along their line, so eq. `costex`'s penalty starts at
    /// `keep` there (exactly at the current positions, approximately along the horizon).
    /// Safety stays with the filter, which sees the true state. Without it a goal within
    /// `R` = 0.6 m of a dead robot was out of reach (grid5x5_safe kills: 10 of 25).
    fn shrink_inert_margins(&mut self) {
        let (n, pd) = (self.n, self.pd);
        let shift = self.params.radius - self.inert_keep;
        if shift <= 0.0 {
            return;
        }
        let mut ego = [0.0; 3];
        ego[..pd].copy_from_slice(&self.x0[..pd]);
        let ego = &ego[..pd];
        for slot in (1..self.ids.len()).filter(|&s| self.game_fixed[s]) {
            let p = &mut self.x0[slot * n..slot * n + pd];
            let dist = p
                .iter()
                .zip(ego)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
            if dist > 1e-9 {
                for (c, e) in p.iter_mut().zip(ego) {
                    *c += (*c - e) / dist * shift;
                }
            }
        }
    }

    /// The obstacles of the ego's game (every player's cost has them; they are never
    /// players): those whose surface is within `planning.obstacle_range` of the ego's
    /// position. When the set changes the solvers' multipliers restart, since theirs are per
    /// obstacle.
    fn sense_obstacles(&mut self) {
        let Some(range) = self.obstacle_range else {
            return;
        };
        let p = &self.x_me[..self.pd];
        self.sensing.clear();
        let obstacles = &self.obstacles;
        self.sensing
            .extend((0..obstacles.len()).filter(|&o| obstacles[o].distance(p) <= range));
        if self.sensing == self.sensed {
            return;
        }
        std::mem::swap(&mut self.sensing, &mut self.sensed);
        self.params.obstacles.list.clear();
        self.params
            .obstacles
            .list
            .extend(self.sensed.iter().map(|&o| self.obstacles[o].clone()));
        for solver in self.solvers.values_mut() {
            solver.reset_multipliers();
        }
    }

    /// Guidance around the obstacles ([`guide`]): every player of the game whose straight
    /// line home is blocked gets a waypoint as its game goal.
    fn apply_guidance(&mut self) {
        let Some(g) = &mut self.guide else {
            return;
        };
        let n = self.n;
        for (slot, &j) in self.ids.iter().enumerate() {
            let x = &self.x0[slot * n..slot * n + 2];
            if let Some(w) = g.waypoint(j, [x[0], x[1]]) {
                self.game_costs[slot].goal[..2].copy_from_slice(&w);
            }
        }
    }

    /// The right-hand rule: while the ego detours, its game goal is the detour waypoint.
    fn apply_detour(&mut self) {
        let pd = self.pd;
        let mut vel = [0.0; 3];
        self.model.velocity(&self.x_me, &mut vel[..pd]);
        // The game goal: the real one, or the guidance's waypoint.
        let goal = &self.game_costs[0].goal[..pd];
        if let Some(w) = self.detour.update(&self.x_me[..pd], &vel[..pd], goal) {
            self.game_costs[0].goal[..pd].copy_from_slice(&w[..pd]);
        }
    }

    /// The `none` method: the model's baseline controller toward the goal (PD for the double
    /// integrator, hover for the quadrotor). No game, no selection.
    fn pd_control(&mut self) -> TickOutput {
        let start = Instant::now();
        let cpu_start = messages::clock::thread_cpu_ns();
        let mut u = vec![0.0; self.m];
        self.model
            .baseline_control(&self.x_me, &self.costs[self.me].goal, &mut u);
        // The plan is the PD control held over the horizon (a warm start for nobody).
        for k in 0..self.horizon {
            self.own_plan[k * self.m..(k + 1) * self.m].copy_from_slice(&u);
        }
        TickOutput {
            control: u,
            status: AgentStatus::NoGame,
            iterations: 0,
            residual: 0.0,
            selected: Vec::new(),
            candidates: 0,
            warm_started: 0,
            selection_ns: 0,
            build_ns: 0,
            solve_ns: nanos(start),
            solve_cpu_ns: messages::clock::thread_cpu_ns().saturating_sub(cpu_start),
            filter: FilterRecord::Off,
            filter_ns: 0,
        }
    }
}

/// Whether robot `j`, not the ego `me`, is marked in `inert` (empty: nobody is).
fn other_inert(inert: &[bool], me: usize, j: usize) -> bool {
    j != me && inert.get(j).copied() == Some(true)
}

/// `dst = src.clone()` without allocating once `dst`'s vectors are large enough (the game's
/// costs are rebuilt every tick). Destructured, so that a new field of [`PlayerCost`] is a
/// compile error here rather than a stale copy.
fn copy_cost(dst: &mut PlayerCost, src: &PlayerCost) {
    let PlayerCost { goal, q, qf, r } = src;
    dst.goal.clone_from(goal);
    dst.q.clone_from(q);
    dst.qf.clone_from(qf);
    dst.r.clone_from(r);
}

/// Whether a solve's result may be applied; `Err` gives the reason to reject it.
///
/// - non-finite controls or residual: rejected;
/// - converged ([`SolveStatus::Converged`]): applied;
/// - any other status (iteration cap, time budget, stalled line search, an uncertified
///   stationary point [`SolveStatus::Saddle`]) with a finite
///   result: applied when its residual is no worse than the warm start's (`warm_residual`,
///   the residual of the previous plan shifted by one step together with the neighbours'
///   shifted plans), since the solver then improved on what the agent would fall back to;
///   rejected otherwise. A non-finite `warm_residual` never rejects a finite result;
/// - a finite result when the agent has no previous plan (`has_plan == false`): applied,
///   whatever its status. The alternative would be the brake/hover control, which makes no
///   progress, and with no plan the next tick would face the same choice: a game whose first
///   solve never beats its warm start (seen with the 9-player full game) would brake forever.
///   The solver's line search never increases the game's potential, so its best point is no
///   worse than the warm start in that sense.
///
/// A rejected solve makes the agent apply its previous plan shifted by one step
/// ([`AgentStatus::ShiftedPlan`]), or the brake/hover control when it has no plan yet
/// ([`AgentStatus::Fallback`]).
pub fn judge_solve(
    status: SolveStatus,
    residual: f64,
    finite: bool,
    warm_residual: f64,
    has_plan: bool,
) -> Result<(), String> {
    if !finite || !residual.is_finite() {
        return Err("non-finite controls or residual".into());
    }
    if status == SolveStatus::Converged
        || residual <= warm_residual
        || !warm_residual.is_finite()
        || !has_plan
    {
        return Ok(());
    }
    Err(format!(
        "{} with residual {residual:.3e}, worse than the warm start's {warm_residual:.3e}",
        status.name()
    ))
}

mod guide;
mod step;

#[cfg(test)]
mod tests;

#[cfg(test)]
mod fault_tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn judge_solve_applies_good_results_and_rejects_bad_ones() {
        use SolveStatus::*;
        assert!(judge_solve(Converged, 1e-9, true, f64::NAN, true).is_ok());
        // Not converged but better than (or as good as) the warm start: applied.
        assert!(judge_solve(MaxIterations, 1e-3, true, 1e-2, true).is_ok());
        assert!(judge_solve(LineSearchStalled, 1e-2, true, 1e-2, true).is_ok());
        assert!(judge_solve(OutOfTime, 1e-3, true, f64::NAN, true).is_ok());
        assert!(judge_solve(Saddle, 1e-7, true, 1e-2, true).is_ok());
        assert!(judge_solve(Saddle, 1e-1, true, 1e-2, true).is_err());
        // Not converged and worse than the warm start: rejected when there is a plan to
        // shift, applied when the alternative is braking with no plan.
        let e = judge_solve(LineSearchStalled, 1.0, true, 1e-2, true).err();
        assert!(e.is_some_and(|e| e.contains("worse than the warm start")));
        assert!(judge_solve(MaxIterations, 15.1, true, 11.2, false).is_ok());
        // Non-finite: always rejected, even "converged", plan or not.
        assert!(judge_solve(Converged, f64::NAN, true, 1.0, true).is_err());
        assert!(judge_solve(Converged, 1e-9, false, 1.0, true).is_err());
        assert!(judge_solve(MaxIterations, f64::INFINITY, true, 1.0, false).is_err());
    }

    #[test]
    fn non_finite_solver_output_falls_back_to_the_shifted_plan()
    -> Result<(), Box<dyn std::error::Error>> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3.toml");
        let mut s = Scenario::load(&path)?;
        s.planning.horizon = 10;
        let s = s.resolve();
        let n = s.n_robots();
        let states: Vec<f64> = (0..n).flat_map(|i| s.start_state(i)).collect();
        let controls = vec![0.0; n * 2];
        let input = |tick| tests::plain_input(tick, &states, &controls);

        // No plan yet at tick 0: the braking fallback (at rest: zero).
        let mut lp = LocalPlanner::new(&s, 0)?;
        lp.inject_non_finite(0..1);
        let out = lp.plan(&input(0))?;
        assert_eq!(out.status, AgentStatus::Fallback);
        assert_eq!(out.control, vec![0.0, 0.0]);

        // With a plan from tick 0: tick 1 applies that plan's second step.
        let mut lp = LocalPlanner::new(&s, 0)?;
        lp.inject_non_finite(1..2);
        let first = lp.plan(&input(0))?;
        assert!(matches!(
            first.status,
            AgentStatus::Converged | AgentStatus::MaxIterations
        ));
        let plan0 = lp.own_plan().to_vec();
        let out = lp.plan(&input(1))?;
        assert_eq!(out.status, AgentStatus::ShiftedPlan);
        assert_eq!(out.control, plan0[2..4].to_vec());
        assert!(out.control.iter().all(|v| v.is_finite()));
        let mut shifted = plan0.clone();
        shift_controls(&mut shifted, 1, 10, 2);
        assert_eq!(lp.own_plan(), &shifted[..]);
        // And it keeps running: the next tick solves normally again.
        let out = lp.plan(&input(2))?;
        assert!(out.control.iter().all(|v| v.is_finite()));
        assert_ne!(out.status, AgentStatus::ShiftedPlan);
        Ok(())
    }
}
