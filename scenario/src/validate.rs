//! [`Scenario::validate`]: every field checked, every error naming the file, the field and
//! the reason.

use std::path::Path;

use crate::{MAX_HORIZON, MAX_ROBOTS, Scenario, ScenarioError};

pub(crate) fn invalid(
    file: &Path,
    field: impl Into<String>,
    reason: impl Into<String>,
) -> ScenarioError {
    ScenarioError::Invalid {
        file: file.to_path_buf(),
        field: field.into(),
        reason: reason.into(),
    }
}

// Physical ranges of the numeric fields (issue 11): a value outside them is a typo or an
// attack, never an experiment, and each bound keeps every derived quantity finite (positions,
// durations, tick counts). docs/errors.md lists them.

/// Longest time step, s (`dynamics.dt`).
pub const MAX_DT: f64 = 10.0;
/// Shortest time step, s (`dynamics.dt`; also the shortest substep `dt / substeps`).
pub const MIN_DT: f64 = 1e-4;
/// Largest absolute position coordinate, m (origin, grid extent, explicit positions).
pub const MAX_COORDINATE: f64 = 1e4;
/// Largest grid spacing, m.
pub const MAX_SPACING: f64 = 1e3;
/// Largest cost weight (`cost.q`, `cost.qf`, `cost.r`, `cost.mu`).
pub const MAX_WEIGHT: f64 = 1e6;
/// Largest distance of a radius or tolerance, m (`cost.radius`, `planning.comm_radius`,
/// `sim.goal_tolerance`, `sim.speed_tolerance` in m/s).
pub const MAX_DISTANCE: f64 = 1e4;
/// Largest selection gain `planning.kappa`.
pub const MAX_KAPPA: f64 = 1e6;
/// Largest tick limit `sim.max_ticks`.
pub const MAX_TICKS: u64 = 10_000_000;
/// Longest per-tick deadline `sim.deadline_ms` (one hour).
pub const MAX_DEADLINE_MS: u64 = 3_600_000;
/// Largest value of the solver's tolerances and regularization / penalty bounds.
pub const MAX_SOLVER_VALUE: f64 = 1e15;

fn check_positive(file: &Path, field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            file,
            field,
            format!("must be a finite number > 0, got {v}"),
        ))
    }
}

/// `v` finite, `> 0` and at most `max` (`unit` names the unit in the message).
fn check_positive_max(
    file: &Path,
    field: &str,
    v: f64,
    max: f64,
    unit: &str,
) -> Result<(), ScenarioError> {
    check_positive(file, field, v)?;
    if v > max {
        return Err(invalid(
            file,
            field,
            format!("must be at most {max}{unit}, got {v}"),
        ));
    }
    Ok(())
}

fn check_weights(
    file: &Path,
    field: &str,
    v: &[f64],
    len: usize,
    strict: bool,
) -> Result<(), ScenarioError> {
    if v.len() != len {
        return Err(invalid(
            file,
            field,
            format!("needs {len} entries for this model, got {}", v.len()),
        ));
    }
    for (i, &w) in v.iter().enumerate() {
        if !w.is_finite() || w < 0.0 || (strict && w == 0.0) {
            let need = if strict { "> 0" } else { ">= 0" };
            return Err(invalid(
                file,
                format!("{field}[{i}]"),
                format!("must be finite and {need}, got {w}"),
            ));
        }
        if w > MAX_WEIGHT {
            return Err(invalid(
                file,
                format!("{field}[{i}]"),
                format!("must be at most {MAX_WEIGHT}, got {w}"),
            ));
        }
    }
    Ok(())
}

impl Scenario {
    /// Checks every field; errors name `file`, the field and the reason. The steps run in
    /// this order, and the first error found is the one reported.
    pub fn validate(&self, file: &Path) -> Result<(), ScenarioError> {
        self.validate_name(file)?;
        self.validate_dynamics(file)?;
        self.validate_grid(file)?;
        let count = self.validate_robots(file)?;
        self.validate_cost(file)?;
        self.validate_planning(file, count)?;
        self.validate_solver(file)?;
        self.validate_sim(file)?;
        self.validate_limits(file)?;
        self.validate_safety(file)?;
        self.validate_comms(file)?;
        // After the tables above, so that a file with several errors reports the same one
        // as it always has.
        self.validate_deadline_max(file)?;
        self.validate_positions(file)?;
        self.validate_obstacles(file)
    }

    /// `name`: 1-64 characters of A-Z, a-z, 0-9, '-', '_' (it names files and directories).
    fn validate_name(&self, file: &Path) -> Result<(), ScenarioError> {
        if self.name.is_empty()
            || self.name.len() > 64
            || !self
                .name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        {
            return Err(invalid(
                file,
                "name",
                "must be 1-64 characters of A-Z, a-z, 0-9, '-', '_'",
            ));
        }
        Ok(())
    }

    /// `[dynamics]`: the time step and the substeps.
    fn validate_dynamics(&self, file: &Path) -> Result<(), ScenarioError> {
        check_positive_max(file, "dynamics.dt", self.dynamics.dt, MAX_DT, " s")?;
        if !(1..=1000).contains(&self.dynamics.substeps) {
            return Err(invalid(
                file,
                "dynamics.substeps",
                format!("must be in 1..=1000, got {}", self.dynamics.substeps),
            ));
        }
        if self.dynamics.dt / f64::from(self.dynamics.substeps) < MIN_DT {
            return Err(invalid(
                file,
                "dynamics.dt",
                format!(
                    "dt / substeps must be at least {MIN_DT} s, got {} / {}",
                    self.dynamics.dt, self.dynamics.substeps
                ),
            ));
        }
        Ok(())
    }

    /// `[grid]`, when there is one: its size, spacing, jitter and extent.
    fn validate_grid(&self, file: &Path) -> Result<(), ScenarioError> {
        let Some(g) = &self.grid else {
            return Ok(());
        };
        let pd = self.pos_dim();
        if g.size.len() != pd {
            return Err(invalid(
                file,
                "grid.size",
                format!(
                    "needs {pd} entries for the {} model, got {}",
                    self.dynamics.model.name(),
                    g.size.len()
                ),
            ));
        }
        if g.size.contains(&0) {
            return Err(invalid(file, "grid.size", "every entry must be >= 1"));
        }
        if let Some(&big) = g.size.iter().find(|&&s| s > MAX_ROBOTS) {
            return Err(invalid(
                file,
                "grid.size",
                format!(
                    "every entry must be <= {MAX_ROBOTS} (the number of robots is at most {MAX_ROBOTS}), got {big}"
                ),
            ));
        }
        check_positive_max(file, "grid.spacing", g.spacing, MAX_SPACING, " m")?;
        if !(g.jitter.is_finite() && g.jitter >= 0.0 && g.jitter < 0.25 * g.spacing) {
            return Err(invalid(
                file,
                "grid.jitter",
                format!(
                    "must be >= 0 and below a quarter of the spacing, got {}",
                    g.jitter
                ),
            ));
        }
        if let Some(o) = &g.origin
            && (o.len() != pd || o.iter().any(|v| !v.is_finite()))
        {
            return Err(invalid(
                file,
                "grid.origin",
                format!("needs {pd} finite numbers"),
            ));
        }
        let origin = g.origin.clone().unwrap_or_else(|| vec![0.0; pd]);
        for (a, (&o, &s)) in origin.iter().zip(&g.size).enumerate() {
            let far = o + (s - 1) as f64 * g.spacing;
            if o.abs() > MAX_COORDINATE || far.abs() > MAX_COORDINATE {
                return Err(invalid(
                    file,
                    "grid.origin",
                    format!(
                        "the grid spans [{o}, {far}] m along axis {a}; coordinates must be within +-{MAX_COORDINATE} m"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// A `[grid]` or `[robots]` section, the number of robots, and `[robots]`' positions;
    /// returns the number of robots.
    fn validate_robots(&self, file: &Path) -> Result<usize, ScenarioError> {
        if self.grid.is_none() && self.robots.is_none() {
            return Err(invalid(
                file,
                "grid",
                "a scenario needs a [grid] or a [robots] section",
            ));
        }
        let pd = self.pos_dim();
        let count = self.n_robots();
        if !(2..=MAX_ROBOTS).contains(&count) {
            return Err(invalid(
                file,
                if self.robots.is_some() {
                    "robots.start"
                } else {
                    "grid.size"
                },
                format!("the number of robots must be in 2..={MAX_ROBOTS}, got {count}"),
            ));
        }
        if let Some(r) = &self.robots {
            if r.goal.len() != r.start.len() {
                return Err(invalid(
                    file,
                    "robots.goal",
                    format!(
                        "needs one entry per robot ({}), got {}",
                        r.start.len(),
                        r.goal.len()
                    ),
                ));
            }
            if let Some(g) = &self.grid {
                let grid_count = crate::grid_count(&g.size);
                if grid_count != count {
                    return Err(invalid(
                        file,
                        "robots.start",
                        format!("{count} robots but the grid has {grid_count} positions"),
                    ));
                }
            }
            for (field, list) in [("robots.start", &r.start), ("robots.goal", &r.goal)] {
                for (i, p) in list.iter().enumerate() {
                    if p.len() != pd || p.iter().any(|v| !v.is_finite()) {
                        return Err(invalid(
                            file,
                            format!("{field}[{i}]"),
                            format!("needs {pd} finite coordinates, got {p:?}"),
                        ));
                    }
                    if p.iter().any(|v| v.abs() > MAX_COORDINATE) {
                        return Err(invalid(
                            file,
                            format!("{field}[{i}]"),
                            format!("coordinates must be within +-{MAX_COORDINATE} m, got {p:?}"),
                        ));
                    }
                }
            }
        }
        Ok(count)
    }

    /// `[cost]`: the weights (one per state or control component), `mu` and the radius.
    fn validate_cost(&self, file: &Path) -> Result<(), ScenarioError> {
        let (n, m) = (self.state_dim(), self.control_dim());
        check_weights(file, "cost.q", &self.cost.q, n, false)?;
        check_weights(file, "cost.qf", &self.cost.qf, n, false)?;
        check_weights(file, "cost.r", &self.cost.r, m, true)?;
        if !(self.cost.mu.is_finite() && self.cost.mu >= 0.0) {
            return Err(invalid(
                file,
                "cost.mu",
                format!("must be finite and >= 0, got {}", self.cost.mu),
            ));
        }
        if self.cost.mu > MAX_WEIGHT {
            return Err(invalid(
                file,
                "cost.mu",
                format!("must be at most {MAX_WEIGHT}, got {}", self.cost.mu),
            ));
        }
        check_positive_max(file, "cost.radius", self.cost.radius, MAX_DISTANCE, " m")?;
        Ok(())
    }

    /// `[planning]`: the horizon, the players (fewer than the `count` robots), kappa and the
    /// communication radius.
    fn validate_planning(&self, file: &Path, count: usize) -> Result<(), ScenarioError> {
        let p = &self.planning;
        if !(1..=MAX_HORIZON).contains(&p.horizon) {
            return Err(invalid(
                file,
                "planning.horizon",
                format!("must be in 1..={MAX_HORIZON}, got {}", p.horizon),
            ));
        }
        if p.players == 0 {
            return Err(invalid(
                file,
                "planning.players",
                "p must be >= 1 (method = \"none\" plans without a game)",
            ));
        }
        if p.players >= count {
            return Err(invalid(
                file,
                "planning.players",
                format!(
                    "p = {} needs at least {} robots, the scenario has {count}",
                    p.players,
                    p.players.saturating_add(1)
                ),
            ));
        }
        check_positive_max(file, "planning.kappa", p.kappa, MAX_KAPPA, "")?;
        if let Some(c) = p.comm_radius {
            check_positive_max(file, "planning.comm_radius", c, MAX_DISTANCE, " m")?;
        }
        Ok(())
    }

    /// `[solver]`.
    fn validate_solver(&self, file: &Path) -> Result<(), ScenarioError> {
        // The planner's own checks first, reported with the file's field names.
        if let Err(e) = self.solver.validate() {
            let (field, reason) = match &e {
                planner::PlannerError::InvalidParameter { what, reason } => (
                    format!("solver.{}", what.trim_start_matches("Settings::")),
                    reason.clone(),
                ),
                other => ("solver".to_string(), other.to_string()),
            };
            return Err(invalid(file, field, reason));
        }
        let sv = &self.solver;
        for (field, v) in [
            ("solver.tolerance", sv.tolerance),
            ("solver.constraint_tolerance", sv.constraint_tolerance),
            ("solver.penalty_initial", sv.penalty_initial),
            ("solver.penalty_growth", sv.penalty_growth),
            ("solver.penalty_max", sv.penalty_max),
            ("solver.regularization_initial", sv.regularization_initial),
            ("solver.regularization_max", sv.regularization_max),
        ] {
            check_positive_max(file, field, v, MAX_SOLVER_VALUE, "")?;
        }
        Ok(())
    }

    /// `[sim]`, except the upper bound of the deadline ([`Self::validate_deadline_max`]).
    fn validate_sim(&self, file: &Path) -> Result<(), ScenarioError> {
        let sim = &self.sim;
        if sim.max_ticks == 0 {
            return Err(invalid(file, "sim.max_ticks", "must be >= 1"));
        }
        if sim.max_ticks > MAX_TICKS {
            return Err(invalid(
                file,
                "sim.max_ticks",
                format!("must be at most {MAX_TICKS}, got {}", sim.max_ticks),
            ));
        }
        check_positive_max(
            file,
            "sim.goal_tolerance",
            sim.goal_tolerance,
            MAX_DISTANCE,
            " m",
        )?;
        check_positive_max(
            file,
            "sim.speed_tolerance",
            sim.speed_tolerance,
            MAX_DISTANCE,
            " m/s",
        )?;
        check_positive(file, "sim.collision_radius", sim.collision_radius)?;
        if sim.collision_radius >= self.cost.radius {
            return Err(invalid(
                file,
                "sim.collision_radius",
                format!(
                    "must be below the repulsion radius cost.radius = {} (the collision cost must act before a collision), got {}",
                    self.cost.radius, sim.collision_radius
                ),
            ));
        }
        if sim.deadline_ms == 0 {
            return Err(invalid(file, "sim.deadline_ms", "must be >= 1"));
        }
        Ok(())
    }

    /// `sim.deadline_ms` at most [`MAX_DEADLINE_MS`].
    fn validate_deadline_max(&self, file: &Path) -> Result<(), ScenarioError> {
        if self.sim.deadline_ms > MAX_DEADLINE_MS {
            return Err(invalid(
                file,
                "sim.deadline_ms",
                format!(
                    "must be at most {MAX_DEADLINE_MS} (one hour), got {}",
                    self.sim.deadline_ms
                ),
            ));
        }
        Ok(())
    }

    /// Positions: no two starts (or goals) closer than `sim.collision_radius` (they would
    /// collide at tick 0 or at their goals), and with both `[grid]` and `[robots]` every
    /// position inside the grid's bounding box (widened by the jitter).
    fn validate_positions(&self, file: &Path) -> Result<(), ScenarioError> {
        let cr = self.sim.collision_radius;
        if let Some(g) = &self.grid
            && g.size.iter().any(|&s| s > 1)
            && g.spacing - 2.0 * g.jitter < cr
        {
            return Err(invalid(
                file,
                "grid.spacing",
                format!(
                    "neighbouring starts would be closer than sim.collision_radius = {cr} (spacing {} minus twice the jitter {})",
                    g.spacing, g.jitter
                ),
            ));
        }
        let Some(r) = &self.robots else {
            return Ok(());
        };
        for (field, list) in [("robots.start", &r.start), ("robots.goal", &r.goal)] {
            for j in 1..list.len() {
                for i in 0..j {
                    let d = list[i]
                        .iter()
                        .zip(&list[j])
                        .map(|(a, b)| (a - b).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    if d < cr {
                        let what = if d == 0.0 {
                            "duplicate position".to_owned()
                        } else {
                            format!("{d:.3} m")
                        };
                        return Err(invalid(
                            file,
                            format!("{field}[{j}]"),
                            format!(
                                "{what}: {:?} is closer than sim.collision_radius = {cr} to {field}[{i}] = {:?}",
                                list[j], list[i]
                            ),
                        ));
                    }
                }
            }
        }
        if let Some(g) = &self.grid {
            let origin = g.origin.clone().unwrap_or_else(|| vec![0.0; g.size.len()]);
            let slack = g.jitter + 1e-9 * (1.0 + g.spacing);
            for (field, list) in [("robots.start", &r.start), ("robots.goal", &r.goal)] {
                for (i, p) in list.iter().enumerate() {
                    for (a, &v) in p.iter().enumerate() {
                        let lo = origin[a];
                        let hi = origin[a] + (g.size[a] - 1) as f64 * g.spacing;
                        if v < lo - slack || v > hi + slack {
                            return Err(invalid(
                                file,
                                format!("{field}[{i}]"),
                                format!(
                                    "{p:?} is outside the grid: coordinate {a} must be in [{lo}, {hi}] (grid.origin, grid.size, grid.spacing, grid.jitter)"
                                ),
                            ));
                        }
                    }
                }
            }
        }
        Ok(())
    }
}
