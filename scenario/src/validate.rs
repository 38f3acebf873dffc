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
    }
    Ok(())
}

impl Scenario {
    /// Checks every field; errors name `file`, the field and the reason.
    pub fn validate(&self, file: &Path) -> Result<(), ScenarioError> {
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
        let pd = self.pos_dim();
        let (n, m) = (self.state_dim(), self.control_dim());

        // Dynamics.
        check_positive(file, "dynamics.dt", self.dynamics.dt)?;
        if !(1..=1000).contains(&self.dynamics.substeps) {
            return Err(invalid(
                file,
                "dynamics.substeps",
                format!("must be in 1..=1000, got {}", self.dynamics.substeps),
            ));
        }

        // Robots.
        if self.grid.is_none() && self.robots.is_none() {
            return Err(invalid(
                file,
                "grid",
                "a scenario needs a [grid] or a [robots] section",
            ));
        }
        if let Some(g) = &self.grid {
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
            check_positive(file, "grid.spacing", g.spacing)?;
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
        }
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
                let grid_count: usize = g.size.iter().product();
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
                }
            }
        }

        // Cost.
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
        check_positive(file, "cost.radius", self.cost.radius)?;

        // Planning.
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
        if p.players + 1 > count {
            return Err(invalid(
                file,
                "planning.players",
                format!(
                    "p = {} needs at least {} robots, the scenario has {count}",
                    p.players,
                    p.players + 1
                ),
            ));
        }
        check_positive(file, "planning.kappa", p.kappa)?;
        if let Some(c) = p.comm_radius {
            check_positive(file, "planning.comm_radius", c)?;
        }

        // Solver: the planner's own checks, reported with the file's field names.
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

        // Simulation.
        let sim = &self.sim;
        if sim.max_ticks == 0 {
            return Err(invalid(file, "sim.max_ticks", "must be >= 1"));
        }
        check_positive(file, "sim.goal_tolerance", sim.goal_tolerance)?;
        check_positive(file, "sim.speed_tolerance", sim.speed_tolerance)?;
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
        self.validate_limits(file)?;
        self.validate_positions(file)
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
