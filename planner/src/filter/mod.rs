//! The decentralized safety filter: the smallest change of a robot's control (the first
//! control of its game plan) that keeps every pair of robots within the sensing radius in a
//! *can-still-stop* set, under the actuator box and the speed limit. It is safe by
//! construction: the constraint set always contains the robot's brake (the coordinator's
//! fallback), so it is never infeasible, and the applied controls keep every pair apart in
//! continuous time. Two forms, one per kind of model:
//!
//! - **Double integrator** (this module's docs below): the braking barrier on the distance
//!   of the two robots' braking segments, solved as a small conic program with Clarabel.
//! - **Quadrotor** (module `backup`): its acceleration is not its control (thrust points
//!   along the body axis, which takes ticks to tilt), so braking is not one tick away and
//!   has no closed form. Its brake is a cascaded feedback law
//!   (`Quadrotor::brake_control`); the filter simulates it with the coordinator's own
//!   integration and keeps the hulls of the committed braking paths apart (a backup-set
//!   filter), searching the segment from the game's control to the brake.
//!
//! # The barrier
//! Robots `i`, `j` with positions `p`, velocities `v`, control `u` (acceleration) in the box
//! `[lo, hi]`, tick `dt` (zero-order hold, exact motion `p+ = p + v dt + u dt^2/2`,
//! `v+ = v + u dt`). The *brake* `b(x)` is the model's fallback `-v/dt` scaled into the box
//! (direction kept): what the coordinator applies to a robot that is dead, missed its
//! deadline or sent a rejected control, so every faulty robot brakes. Its deceleration is at
//! least `alpha = min_c min(-lo_c, hi_c)` (or it stops within the tick), so while it brakes a
//! robot stays on the segment from `p` to `p + e`, `e = v (|v| / (2 alpha) + dt/2)`: its
//! braking distance is at most `sigma(s) = s^2 / (2 alpha) + s dt / 2` (the `dt` term is the
//! last, gentler tick of the zero-order-hold brake). The pair barrier (Wang, Ames and
//! Egerstedt's "can still stop" idea, arXiv 1609.00651, with the runtime's brake and a
//! discrete tick) is the distance of the two braking segments less `D_s`,
//!
//! `h = max_n h_n`,  `h_n = n'(p_i - p_j) - D_s - Phi_n(v_i) - Phi_{-n}(v_j)`,
//! `Phi_n(v) = (-n'v)_+ (|v| / (2 alpha) + dt/2)`
//!
//! (for a unit `n`, `Phi_n` bounds how far a braking robot moves against `n`; the best `n`
//! is the direction of the segments' closest points). Only approaching motion costs: a robot
//! moving away or alongside keeps its speed.
//!
//! **Braking keeps every `h_n` from decreasing.** In one tick of the brake a robot travels
//! `l` along its velocity while `sigma` drops by at least `l` (`l <= s dt - beta dt^2/2` and
//! `sigma` drops by `s dt` at deceleration `beta >= alpha`; `l = s dt / 2 <= sigma(s)` when it
//! stops within the tick), so its reach point `p + e` never moves against `n`.
//!
//! **The constraint, in the robot's own control.** Fix `n` to the maximizer at tick `k`.
//! `h(x+) >= h_n(x+) = H_0 + G_i(u_i) + G_j(u_j)` with `G_i(u) = (dt^2/2) n'u - Phi_n(v_i +
//! u dt)`. The pair requires `h_n(x+) >= (1 - kappa dt) h(x)`; with the slack `S = h_n(x+ of
//! both braking) - (1 - kappa dt) h(x) >= 0` each robot takes its share,
//!
//! `G_i(u_i) >= G_i(b_i) - w_i S`,  `w_i + w_j = 1`,
//!
//! and when both do the two add up to the pair's condition. `w_i = 1/2` (all robots have the
//! same limits, so the heterogeneous split `alpha_i / (alpha_i + alpha_j)` is a half), and
//! `w_i = 1` against a robot known to be inert (dead or unresponsive: it brakes, so
//! `G_j = G_j(b_j)` exactly and its share is free). A robot that brakes for any reason meets
//! its share (`S >= 0`), so a faulty neighbour never breaks the other's assumption.
//!
//! **Always feasible.** The brake satisfies every row (`w_i S >= 0`), the box (it is scaled
//! into it) and the speed limit (it only slows down), whatever the neighbours: the set is
//! never empty. `Phi_n` is not convex in `u`, so the conic program uses a convex upper bound
//! that is tight at the brake (module `qp`): its set is a convex subset of the exact one that
//! still contains the brake. If Clarabel fails numerically, or its answer misses an exact row
//! by more than roundoff, the control is pulled along the segment toward the brake until every
//! row holds, at worst the brake itself.
//!
//! **Continuous time.** If `h >= 0` at a tick, every robot stays within `dt^2 (u_max/2 +
//! alpha/8)` of its braking segment during the tick (the control's own part `|u| tau^2 / 2`,
//! and at most `s tau - sigma(s) <= alpha dt^2 / 8` past the segment's end), so every pair
//! stays at least `D_s - dt^2 (alpha/4 + u_max)` apart, `u_max` the largest control norm of the
//! box: [`FilterParams::guaranteed_clearance`]. Pairs farther than the sensing radius are
//! unconstrained, so it must exceed the distance from which one tick can bring a pair into
//! `h < 0`: [`FilterParams::min_sensing_radius`].
//!
//! **So:** with every pair at `h >= 0` at the start (robots at rest at least `D_s` apart),
//! every robot applying its filtered control or its brake, and the true dynamics those of the
//! model, every pair keeps `h >= 0` at every tick and at least `guaranteed_clearance` apart at
//! every instant. What the argument does not cover: roundoff (rows are met to 1e-12), robots
//! that sense stale states (`[comms] mode = "broadcast"` with loss or delay) and robots whose
//! control is not filtered (a foreign or malicious sender).
//!
//! # Static obstacles
//! A convex obstacle `O` (module [`crate::obstacle`], set with
//! [`SafetyFilter::with_obstacles`]) within the sensing radius gets one row of the same form,
//! with the robot taking the whole responsibility (the obstacle never moves: it is a robot
//! that always brakes, at rest, as an inert neighbour is). Its barrier is the distance of the
//! robot's braking segment `S = [p, p + e]` to `O` less `D_o = D_s / 2` (a robot keeps from a
//! wall half of what a pair keeps between them), `h_O = dist(S, O) - D_o`. With `y` the
//! point of `S` nearest `O`, `q` the point of `O` nearest `y` and `n` the outward normal
//! there, the half-plane `n'(z - q) <= 0` contains `O` (`O` is convex), so for every state
//!
//! `h_O(x) >= h_n(x) = n'(p - q) - D_o - Phi_n(v)`,  with equality at the current one.
//!
//! That is the pair's `h_n` against a robot at rest at `q` whose brake is zero, so the row
//! is the pair row with share 1 (`G_j = 0`, the slack all the ego's), and the pair argument
//! carries over word for word: braking keeps `h_n` from decreasing; the row asks `h_n(x+) >=
//! (1 - kappa dt) h_O(x)`, and then `h_O(x+) >= h_n(x+)`, so `h_O >= 0` is invariant.
//!
//! **Never pushed into a wall, never infeasible.** The brake meets every row, the pairs' and
//! the obstacles' alike, whatever the neighbours do, so the set is never empty; and every
//! control of the set meets every obstacle row, so no robot-robot row can buy its share of
//! a pair's margin with a wall's (a robot squeezed between a neighbour and a wall brakes). In
//! continuous time the robot stays within `dt^2 (u_max/2 + alpha/8)` of its braking segment,
//! so it keeps `D_o - dt^2 (u_max/2 + alpha/8)`, half the pairs' `guaranteed_clearance`, from
//! every obstacle ([`FilterParams::guaranteed_obstacle_clearance`]); as for pairs, the sensing
//! radius bounds from where an obstacle can be reached in a tick. The row's `n` comes from a
//! golden-section search for `y` (module `barrier`): any point of `S` gives a valid row, the
//! search only makes it the tightest. The quadrotor's and the unicycle's backup-set filter
//! has no obstacle rows yet (the scenario refuses obstacles with it).
//!
//! The program minimizes `||u - u_game||^2` over that set (module `qp`); when the game's
//! control already meets every exact row (the common case far from others) none is solved.

mod backup;
mod barrier;
mod gjk;
mod qp;

use clarabel::solver::{DefaultSettings, DefaultSettingsBuilder};

use crate::PlannerError;
use crate::dynamics::{Dynamics, Model, RobotModel};
use crate::obstacle::Obstacle;
use barrier::{PairRow, Robot};

/// Parameters of the filter; every field is required (the guarantee needs them all).
#[derive(Debug, Clone, PartialEq)]
pub struct FilterParams {
    /// Safety distance `D_s` of the barrier at the ticks, metres; the continuous-time
    /// clearance is this less [`FilterParams::intra_tick_margin`].
    pub radius: f64,
    /// Decay rate `kappa` of the discrete barrier condition `h+ >= (1 - kappa dt) h` (1/s),
    /// `0 < kappa dt <= 1`: how fast a pair may use up its margin.
    pub kappa: f64,
    /// Robots within this distance are constrained against, metres; at least
    /// [`FilterParams::min_sensing_radius`].
    pub sensing_radius: f64,
    /// Control bounds `(lower, upper)`, each of length `m`, with `lower < 0 < upper`: the
    /// brake's deceleration `alpha` is the smallest of their magnitudes.
    pub control_bounds: (Vec<f64>, Vec<f64>),
    /// Speed limit `v_max`, m/s: exact at every tick for the double integrator; for the
    /// quadrotor it sets the reach cap (the brake's path from level flight at `v_max`).
    pub speed_limit: f64,
    /// Integration substeps per tick of the coordinator's true motion (the quadrotor filter
    /// predicts braking with them; the double integrator's motion is exact either way).
    pub substeps: u32,
}

impl FilterParams {
    /// The brake's guaranteed deceleration `alpha = min_c min(-lo_c, hi_c)`, m/s^2.
    pub fn braking(&self) -> f64 {
        let (lo, hi) = &self.control_bounds;
        lo.iter()
            .zip(hi)
            .map(|(l, h)| (-l).min(*h))
            .fold(f64::INFINITY, f64::min)
    }

    /// The largest control norm in the box `u_max`, m/s^2.
    pub fn max_control_norm(&self) -> f64 {
        let (lo, hi) = &self.control_bounds;
        crate::dynamics::box_norm(lo, hi)
    }

    /// How far below `D_s` a pair can dip between two ticks: `dt^2 (alpha/4 + u_max)` for
    /// the double integrator (module docs, *Continuous time*); for the backup-set filter
    /// `a_max h_s^2 / 4` plus twice the motion of a settled brake (module `backup`).
    pub fn intra_tick_margin(&self, model: &Model) -> f64 {
        let dt = model.dt();
        if uses_barrier(model) {
            return dt * dt * (self.braking() / 4.0 + self.max_control_norm());
        }
        let h = dt / f64::from(self.substeps.max(1));
        let (lo, hi) = &self.control_bounds;
        model.max_acceleration(lo, hi, self.speed_limit) * h * h / 4.0 + 2.0 * backup::SETTLED_TAIL
    }

    /// The distance every pair keeps at every instant, `D_s` less
    /// [`FilterParams::intra_tick_margin`].
    pub fn guaranteed_clearance(&self, model: &Model) -> f64 {
        self.radius - self.intra_tick_margin(model)
    }

    /// The distance `D_o = D_s / 2` of the obstacle barrier at the ticks (module docs,
    /// *Static obstacles*).
    pub fn obstacle_distance(&self) -> f64 {
        0.5 * self.radius
    }

    /// The distance every robot keeps from every obstacle at every instant: `D_o` less the
    /// motion of one robot within a tick, `dt^2 (u_max/2 + alpha/8)`, i.e. half of
    /// [`FilterParams::guaranteed_clearance`].
    pub fn guaranteed_obstacle_clearance(&self, model: &Model) -> f64 {
        0.5 * self.guaranteed_clearance(model)
    }

    /// The smallest sensing radius for which a pair outside it cannot reach `h < 0` within a
    /// tick: `D_s + 2 sigma(v_max) + 2 v_max dt + u_max dt^2` for the double integrator,
    /// `D_s + 2 L` for the backup-set filter (`L` the reach cap, module `backup`).
    pub fn min_sensing_radius(&self, model: &Model) -> f64 {
        let dt = model.dt();
        if uses_barrier(model) {
            let v = self.speed_limit;
            return self.radius
                + 2.0 * barrier::sigma(v, self.braking(), dt)
                + 2.0 * v * dt
                + self.max_control_norm() * dt * dt;
        }
        self.radius + 2.0 * backup::BackupFilter::new(model, self).reach
    }

    /// Checks signs, finiteness, lengths and the sensing radius for `model`.
    pub fn validate(&self, model: &Model) -> Result<(), PlannerError> {
        let (m, dt) = (model.control_dim(), model.dt());
        let bad =
            |what: &'static str, reason: String| PlannerError::InvalidParameter { what, reason };
        for (what, v) in [
            ("FilterParams::radius", self.radius),
            ("FilterParams::kappa", self.kappa),
            ("FilterParams::sensing_radius", self.sensing_radius),
            ("FilterParams::speed_limit", self.speed_limit),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(what, format!("must be finite and > 0, got {v}")));
            }
        }
        if self.kappa * dt > 1.0 {
            return Err(bad(
                "FilterParams::kappa",
                format!("kappa * dt must be <= 1, got {} * {dt}", self.kappa),
            ));
        }
        let (lo, hi) = &self.control_bounds;
        if lo.len() != m
            || hi.len() != m
            || lo
                .iter()
                .zip(hi)
                .any(|(l, h)| !(l.is_finite() && h.is_finite() && *l < 0.0 && *h > 0.0))
        {
            return Err(bad(
                "FilterParams::control_bounds",
                format!("need {m} finite pairs with lower < 0 < upper (the brake must fit)"),
            ));
        }
        if !(1..=1000).contains(&self.substeps) {
            return Err(bad(
                "FilterParams::substeps",
                format!("must be in 1..=1000, got {}", self.substeps),
            ));
        }
        let need = self.min_sensing_radius(model);
        if self.sensing_radius < need {
            return Err(bad(
                "FilterParams::sensing_radius",
                format!(
                    "must be at least {need:.3} m (D_s + 2 sigma(v_max) + 2 v_max dt + u_max dt^2), got {}",
                    self.sensing_radius
                ),
            ));
        }
        Ok(())
    }
}

/// Whether `model` gets the braking barrier (its control is its acceleration, so braking is
/// one tick away and has a closed form) rather than the backup-set filter.
fn uses_barrier(model: &Model) -> bool {
    matches!(model, Model::DoubleIntegrator(_))
}

/// What the filter did to a control.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FilterOutcome {
    /// The control satisfied every constraint; published as it was.
    Unchanged,
    /// The conic program's solution (pulled toward the brake if it missed a row), which
    /// differs from the input.
    Modified,
    /// Clarabel failed numerically and the brake was published (the constraint set always
    /// contains the brake, so this is never a true infeasibility).
    Infeasible,
}

/// The result of one filter call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterReport {
    /// What was done.
    pub outcome: FilterOutcome,
    /// `||u_out - u_in||`.
    pub change: f64,
    /// Pairwise barrier rows (robots within the sensing radius).
    pub neighbours: u32,
}

/// The filter of one robot, with its reusable buffers.
#[derive(Debug)]
pub struct SafetyFilter {
    model: Model,
    params: FilterParams,
    /// The planar filter's conic program settings and rows.
    settings: DefaultSettings<f64>,
    rows: Vec<PairRow>,
    /// The quadrotor's backup-set filter (module `backup`), in place of the planar one.
    backup: Option<Box<backup::BackupFilter>>,
    /// The static obstacles (module docs, *Static obstacles*).
    obstacles: Vec<Obstacle>,
}

impl SafetyFilter {
    /// A filter for robots of `model`: the braking barrier for the double integrator, the
    /// backup-set filter for the quadrotor.
    pub fn new(model: Model, params: FilterParams) -> Result<Self, PlannerError> {
        params.validate(&model)?;
        let backup =
            (!uses_barrier(&model)).then(|| Box::new(backup::BackupFilter::new(&model, &params)));
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .tol_gap_abs(1e-10)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10)
            .max_iter(100)
            .build()
            .map_err(|e| PlannerError::InvalidParameter {
                what: "SafetyFilter (conic program settings)",
                reason: e.to_string(),
            })?;
        Ok(Self {
            model,
            params,
            settings,
            rows: Vec::new(),
            backup,
            obstacles: Vec::new(),
        })
    }

    /// The filter with a row per static obstacle within the sensing radius (module docs,
    /// *Static obstacles*). The braking barrier only: the backup-set filter (quadrotor,
    /// unicycle) has no obstacle rows, so it refuses obstacles.
    pub fn with_obstacles(mut self, obstacles: Vec<Obstacle>) -> Result<Self, PlannerError> {
        if self.backup.is_some() && !obstacles.is_empty() {
            return Err(PlannerError::InvalidParameter {
                what: "SafetyFilter::with_obstacles",
                reason: "the backup-set filter (quadrotor, unicycle) has no obstacle rows".into(),
            });
        }
        self.obstacles = obstacles;
        Ok(self)
    }

    /// The parameters.
    pub fn params(&self) -> &FilterParams {
        &self.params
    }

    /// Filters `u_des` of robot `me` given every robot's state (`states`, `N * n`,
    /// robot-major) and writes the control to publish into `out`. `inert` is empty or has
    /// one entry per robot: `inert[j]` says robot `j` is known to brake (dead or
    /// unresponsive), so `me` takes the whole margin of their pair; if `inert[me]`, the
    /// brake is published (the others count on it).
    pub fn filter(
        &mut self,
        me: usize,
        states: &[f64],
        inert: &[bool],
        u_des: &[f64],
        out: &mut [f64],
    ) -> Result<FilterReport, PlannerError> {
        let (n, m) = (self.model.state_dim(), self.model.control_dim());
        let robots = states.len() / n;
        if u_des.len() != m || out.len() != m || !states.len().is_multiple_of(n) || me >= robots {
            return Err(PlannerError::Dimension {
                what: "SafetyFilter::filter",
                expected: m,
                got: u_des.len(),
            });
        }
        if !inert.is_empty() && inert.len() != robots {
            return Err(PlannerError::Dimension {
                what: "SafetyFilter::filter (inert)",
                expected: robots,
                got: inert.len(),
            });
        }
        if !u_des
            .iter()
            .chain(&states[me * n..(me + 1) * n])
            .all(|v| v.is_finite())
        {
            return Err(PlannerError::NonFinite {
                what: "SafetyFilter::filter (own state or control)",
            });
        }
        if let Some(b) = &mut self.backup {
            let (outcome, rows) = b.filter(me, states, inert, &self.params, u_des, out);
            return Ok(report(u_des, out, outcome, rows));
        }
        let ego = self.robot(&states[me * n..(me + 1) * n]);
        if inert.get(me).copied().unwrap_or(false) {
            // The others plan with this robot braking and take its pairs' whole margins, so
            // it must brake (a robot marked unresponsive that answers again).
            out.copy_from_slice(&ego.brake[..m]);
            let outcome = if out == u_des {
                FilterOutcome::Unchanged
            } else {
                FilterOutcome::Modified
            };
            return Ok(report(u_des, out, outcome, 0));
        }
        self.collect_rows(me, states, inert, &ego);
        let neighbours = self.rows.len() as u32;
        let dt = self.model.dt();
        // The coordinator clips a control into the box as an actuator would; clip first, so
        // that the rows are checked on the control that will be applied.
        let (lo, hi) = &self.params.control_bounds;
        let clipped = [u_des[0].clamp(lo[0], hi[0]), u_des[1].clamp(lo[1], hi[1])];
        let solved = if barrier::satisfies(&ego, &self.rows, &self.params, dt, &clipped) {
            Some(clipped)
        } else {
            qp::solve(&ego, &self.rows, &self.params, dt, &self.settings, u_des)
        };
        let outcome = match solved {
            Some(u) if u[..] == *u_des => {
                out.copy_from_slice(u_des);
                FilterOutcome::Unchanged
            }
            Some(u) => {
                barrier::pull_toward_brake(&ego, &self.rows, &self.params, dt, &u, out);
                FilterOutcome::Modified
            }
            None => {
                out.copy_from_slice(&ego.brake[..m]);
                FilterOutcome::Infeasible
            }
        };
        Ok(report(u_des, out, outcome, neighbours))
    }

    /// Fills `rows` with the ego's row against every robot within the sensing radius (half
    /// the pair's slack, all of it against an inert robot); robots with non-finite states
    /// are skipped.
    fn collect_rows(&mut self, me: usize, states: &[f64], inert: &[bool], ego: &Robot) {
        let n = self.model.state_dim();
        let dt = self.model.dt();
        self.rows.clear();
        for j in (0..states.len() / n).filter(|&j| j != me) {
            let xj = &states[j * n..(j + 1) * n];
            if !xj.iter().all(|v| v.is_finite()) || ego.distance(xj) > self.params.sensing_radius {
                continue;
            }
            let other = self.robot(xj);
            let share = if inert.get(j).copied().unwrap_or(false) {
                1.0
            } else {
                0.5
            };
            let row = barrier::pair_row(ego, &other, share, &self.params, dt);
            self.rows.push(row);
        }
        let d_o = self.params.obstacle_distance();
        for o in &self.obstacles {
            if o.distance(&ego.p) > self.params.sensing_radius {
                continue;
            }
            let (n, q) = barrier::nearest_obstacle_point(ego, o, &self.params, dt);
            let row = barrier::obstacle_row(ego, n, q, d_o, &self.params, dt);
            self.rows.push(row);
        }
    }

    /// A robot's position, velocity and brake (the model's fallback scaled into the box,
    /// as the coordinator applies it).
    fn robot(&self, x: &[f64]) -> Robot {
        let mut brake = [0.0; 2];
        self.model.fallback_control(x, &mut brake);
        let (lo, hi) = &self.params.control_bounds;
        scale_into_box(&mut brake, lo, hi);
        Robot {
            p: [x[0], x[1]],
            v: [x[2], x[3]],
            brake,
        }
    }
}

/// The report of a filter call that published `out` for `u_des`.
fn report(u_des: &[f64], out: &[f64], outcome: FilterOutcome, neighbours: u32) -> FilterReport {
    let change = u_des
        .iter()
        .zip(out)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt();
    FilterReport {
        outcome,
        change,
        neighbours,
    }
}

/// How the true dynamics apply a robot's own control `u` at state `x`: each input clipped to
/// the box `bounds`, then the model's speed clamp for the next tick
/// (`RobotModel::limit_speed`), then the box again. The coordinator applies exactly this to
/// every accepted control, and the backup-set filter checks the motion of exactly this
/// control, so the two cannot drift apart.
pub fn actuate(
    model: &Model,
    x: &[f64],
    u: &mut [f64],
    bounds: Option<(&[f64], &[f64])>,
    speed_max: Option<f64>,
) {
    if let Some((lo, hi)) = bounds {
        clip(u, lo, hi);
    }
    limit_speed_in_box(model, x, u, bounds, speed_max);
}

/// The model's speed clamp for the next tick, then the box again where it changed `u`.
pub fn limit_speed_in_box(
    model: &Model,
    x: &[f64],
    u: &mut [f64],
    bounds: Option<(&[f64], &[f64])>,
    speed_max: Option<f64>,
) {
    if let Some(vmax) = speed_max
        && model.limit_speed(x, u, vmax)
        && let Some((lo, hi)) = bounds
    {
        clip(u, lo, hi);
    }
}

/// Clips every input of `u` into `[lo, hi]`.
fn clip(u: &mut [f64], lo: &[f64], hi: &[f64]) {
    for c in 0..u.len() {
        u[c] = u[c].clamp(lo[c], hi[c]);
    }
}

/// Scales `u` toward zero (keeping its direction) until it lies in `[lo, hi]`; needs
/// `lo <= 0 <= hi` (then zero is inside and the scaled vector exists).
pub fn scale_into_box(u: &mut [f64], lo: &[f64], hi: &[f64]) {
    let mut s = 1.0_f64;
    for c in 0..u.len() {
        if u[c] > hi[c] && u[c] > 0.0 {
            s = s.min(hi[c].max(0.0) / u[c]);
        } else if u[c] < lo[c] && u[c] < 0.0 {
            s = s.min(lo[c].min(0.0) / u[c]);
        }
    }
    for (c, v) in u.iter_mut().enumerate() {
        *v = (*v * s).clamp(lo[c].min(0.0), hi[c].max(0.0));
    }
}
