//! The game step of [`LocalPlanner::plan`] in its named stages: selection of the players,
//! the game with its warm start, the solve and the verdict on it (the fallbacks).

use std::time::Instant;

use planner::selection::{Observation, select};
use planner::solver::{Problem, shift_controls};
use planner::{Dynamics, Method, PlannerError, SolveReport, Solver};
use runlog::{AgentStatus, FilterRecord};
use scenario::PlanMethod;

use super::{LocalPlanner, TickInput, TickOutput, copy_cost, judge_solve, nanos, other_inert};

/// A solve's result and the verdict on it ([`judge_solve`]: `Err` with the reason to reject).
type Judged = (Result<SolveReport, PlannerError>, Result<(), String>);

impl LocalPlanner {
    /// The planning step without the safety filter: the game (or the `none` baseline) and
    /// the fallbacks when its solve is rejected.
    pub(super) fn plan_unfiltered(
        &mut self,
        input: &TickInput<'_>,
    ) -> Result<TickOutput, PlannerError> {
        let (n, m, nr) = (self.n, self.m, self.n_robots);
        if input.states.len() != nr * n || input.last_controls.len() != nr * m {
            return Err(PlannerError::Dimension {
                what: "TickInput",
                expected: nr * n,
                got: input.states.len(),
            });
        }
        self.x_me.clear();
        self.x_me
            .extend_from_slice(&input.states[self.me * n..(self.me + 1) * n]);

        let method = match self.method {
            PlanMethod::None => return Ok(self.pd_control()),
            PlanMethod::Game(method) => method,
        };

        let start = Instant::now();
        let any_inert = self.fill_rest_view(input);
        let (selected, candidates) = self.select_players(input, method, any_inert)?;
        let selection_ns = nanos(start);

        let start = Instant::now();
        let np = 1 + selected.len();
        let warm_started = self.build_game(input, &selected, any_inert)?;
        let build_ns = nanos(start);

        let start = Instant::now();
        let cpu_start = messages::clock::thread_cpu_ns();
        let (result, verdict) = self.solve_game(input.tick, np)?;
        let solve_ns = nanos(start);
        let solve_cpu_ns = messages::clock::thread_cpu_ns().saturating_sub(cpu_start);

        let mut out = TickOutput {
            control: vec![0.0; m],
            status: AgentStatus::Fallback,
            iterations: 0,
            residual: f64::NAN,
            selected,
            candidates,
            warm_started,
            selection_ns,
            build_ns,
            solve_ns,
            solve_cpu_ns,
            filter: FilterRecord::Off,
            filter_ns: 0,
        };
        self.apply_verdict(input.tick, verdict, &result, &mut out);
        Ok(out)
    }

    /// Selection among the robots within the communication radius (inert ones at rest):
    /// the selected players (id, score), most significant first, and the number of
    /// candidates.
    fn select_players(
        &mut self,
        input: &TickInput<'_>,
        method: Method,
        any_inert: bool,
    ) -> Result<(Vec<(u32, f64)>, u32), PlannerError> {
        let (n, m, nr) = (self.n, self.m, self.n_robots);
        let (states, last_controls) = if any_inert {
            (&self.rest_states[..], &self.rest_controls[..])
        } else {
            (input.states, input.last_controls)
        };
        let me = self.me;
        let inert = |j: usize| any_inert && other_inert(input.inert, me, j);
        let heard = input.heard;
        let known = |j: usize| heard.is_none_or(|h| h.known.get(j).copied() == Some(true));
        let prev_known =
            |j: usize| heard.is_none_or(|h| h.prev_known.get(j).copied() == Some(true));
        let obs = |j: usize| {
            let state = &states[j * n..(j + 1) * n];
            Observation {
                id: j as u32,
                state,
                prev_state: match input.prev_states.filter(|_| prev_known(j)) {
                    Some(_) if inert(j) => Some(state),
                    p => p.map(|p| &p[j * n..(j + 1) * n]),
                },
                control: &last_controls[j * m..(j + 1) * m],
            }
        };
        let others: Vec<Observation<'_>> = (0..nr)
            .filter(|&j| j != self.me && known(j) && self.in_range(input.states, j))
            .map(obs)
            .collect();
        let candidates = others.len() as u32;
        let p = if method == Method::FullGame {
            others.len()
        } else {
            self.players.min(others.len())
        };
        self.ranked.clear();
        if p > 0 {
            select(
                method,
                &self.model,
                &self.selection,
                &obs(self.me),
                &others,
                p,
                &mut self.ranked,
            )?;
        }
        self.ranked.truncate(p);
        let selected: Vec<(u32, f64)> = self.ranked.iter().map(|r| (r.id, r.score)).collect();
        Ok((selected, candidates))
    }

    /// Builds the game: ego first, then the selected players in ranking order, with the
    /// warm start and a solver of its size. Returns how many selected players were
    /// warm-started from their previous plan.
    fn build_game(
        &mut self,
        input: &TickInput<'_>,
        selected: &[(u32, f64)],
        any_inert: bool,
    ) -> Result<u32, PlannerError> {
        let (n, m, t) = (self.n, self.m, self.horizon);
        let states = if any_inert {
            &self.rest_states[..]
        } else {
            input.states
        };
        let me = self.me;
        let inert = |j: usize| any_inert && other_inert(input.inert, me, j);
        let np = 1 + selected.len();
        self.ids.clear();
        self.ids.push(self.me);
        self.ids.extend(selected.iter().map(|&(id, _)| id as usize));
        self.x0.clear();
        self.game_costs.truncate(np);
        self.game_fixed.clear();
        self.game_fixed.extend(self.ids.iter().map(|&j| inert(j)));
        for (slot, &j) in self.ids.iter().enumerate() {
            self.x0.extend_from_slice(&states[j * n..(j + 1) * n]);
            match self.game_costs.get_mut(slot) {
                Some(c) => copy_cost(c, &self.costs[j]),
                None => self.game_costs.push(self.costs[j].clone()),
            }
        }
        if any_inert {
            self.shrink_inert_margins();
        }
        self.sense_obstacles();
        self.apply_guidance();
        self.apply_detour();
        self.controls.clear();
        self.controls.resize(np * t * m, 0.0);
        // Own warm start: last plan shifted by one step (re-tracked after a filter change).
        if std::mem::take(&mut self.retrack) {
            self.retrack_own_plan();
        } else {
            shift_controls(&mut self.own_plan, 1, t, m);
        }
        self.controls[..t * m].copy_from_slice(&self.own_plan);
        // Neighbours: their plan of tick k-1, shifted by one step; zeros otherwise (and
        // always for a fixed, inert player: it stays at rest).
        let mut warm_started = 0;
        for (slot, &j) in self.ids.iter().enumerate().skip(1) {
            let block = &mut self.controls[slot * t * m..(slot + 1) * t * m];
            if !self.game_fixed[slot] && (input.plans)(j, block) {
                shift_controls(block, 1, t, m);
                warm_started += 1;
            }
        }
        if !self.solvers.contains_key(&np) {
            let solver = Solver::new(self.model.clone(), np, t, self.settings.clone())?;
            self.solvers.insert(np, solver);
        }
        Ok(warm_started)
    }

    /// Solves the built game of `np` players in place in `controls` and judges the result
    /// ([`judge_solve`]); at a fault-injection tick the output is replaced by NaN first.
    fn solve_game(&mut self, tick: u64, np: usize) -> Result<Judged, PlannerError> {
        let problem = Problem {
            x0: &self.x0,
            costs: &self.game_costs,
            params: &self.params,
            fixed: self
                .game_fixed
                .contains(&true)
                .then_some(&self.game_fixed[..]),
        };
        let Some(solver) = self.solvers.get_mut(&np) else {
            return Err(PlannerError::InvalidParameter {
                what: "solver cache",
                reason: "missing".into(),
            });
        };
        let mut result = solver.solve(&problem, &mut self.controls);
        if self.nan_ticks.contains(&tick) {
            self.controls.fill(f64::NAN);
            if let Ok(r) = &mut result {
                r.residual = f64::NAN;
            }
        }
        let finite = self.controls.iter().all(|v| v.is_finite());
        let verdict = match &result {
            Ok(report) => {
                // The solver reports the warm start's residual (it evaluates it anyway).
                judge_solve(
                    report.status,
                    report.residual,
                    finite,
                    report.initial_residual,
                    self.have_plan,
                )
            }
            Err(e) => Err(format!("solver error: {e}")),
        };
        Ok((result, verdict))
    }

    /// Applies the verdict on the solve to `out` and the own plan: the solution's first
    /// control, or the previous plan shifted by one step, or the model's braking fallback.
    fn apply_verdict(
        &mut self,
        tick: u64,
        verdict: Result<(), String>,
        result: &Result<SolveReport, PlannerError>,
        out: &mut TickOutput,
    ) {
        let (m, t) = (self.m, self.horizon);
        if let Ok(report) = result {
            out.iterations = u32::try_from(report.iterations).unwrap_or(u32::MAX);
            out.residual = report.residual;
        }
        match (verdict, result) {
            (Ok(()), Ok(report)) => {
                out.status = AgentStatus::from_solve(report.status);
                out.control.copy_from_slice(&self.controls[..m]);
                self.own_plan.copy_from_slice(&self.controls[..t * m]);
                self.have_plan = true;
            }
            (verdict, _) => {
                let reason = verdict.err().unwrap_or_default();
                if self.have_plan {
                    // `own_plan` already is the previous plan shifted by one step (the warm
                    // start); keep it as the plan and apply its first step.
                    out.status = AgentStatus::ShiftedPlan;
                    out.control.copy_from_slice(&self.own_plan[..m]);
                    tracing::warn!(tick = tick, %reason, "solve rejected; applying the previous plan shifted by one step");
                } else {
                    out.status = AgentStatus::Fallback;
                    self.model.fallback_control(&self.x_me, &mut out.control);
                    self.own_plan.fill(0.0);
                    tracing::warn!(tick = tick, %reason, "solve rejected and no previous plan; braking fallback control");
                }
            }
        }
    }
}
