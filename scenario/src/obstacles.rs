//! `[[obstacles]]`: validation (every error names `obstacles[i]` and the field) and the
//! game's obstacle parameters. The shapes and their geometry are `planner::obstacle`'s.

use std::path::Path;

use planner::{Obstacle, ObstacleParams};

use crate::validate::invalid;
use crate::{MAX_COORDINATE, MAX_DISTANCE, MAX_WEIGHT, Scenario, ScenarioError};

/// Largest number of obstacles of a scenario (every robot's game and filter reads each one
/// within range every tick; a room of walls and pillars needs a few dozen).
pub const MAX_OBSTACLES: usize = 4096;

impl Scenario {
    /// The game's obstacle terms: the obstacles, `mu_o` and `R_o` of `[cost]` (defaults
    /// there), the hard clearance of `[limits]`.
    pub fn obstacle_params(&self) -> ObstacleParams {
        ObstacleParams {
            list: self.obstacles.clone(),
            mu: self.cost.obstacle_mu.unwrap_or(self.cost.mu),
            radius: self.cost.obstacle_radius.unwrap_or(0.5 * self.cost.radius),
            clearance: self.limits.as_ref().and_then(|l| l.obstacle_clearance),
        }
    }

    /// `[[obstacles]]` and the obstacle fields of `[cost]`, `[planning]` and `[limits]`: the
    /// shape fits the model, every size is finite and positive, no obstacle swallows the
    /// arena (the bounding box of the starts and goals), and every start and goal is at least
    /// `sim.collision_radius` from every obstacle.
    pub(crate) fn validate_obstacles(&self, file: &Path) -> Result<(), ScenarioError> {
        let fields = [
            ("cost.obstacle_mu", self.cost.obstacle_mu, MAX_WEIGHT, true),
            (
                "cost.obstacle_radius",
                self.cost.obstacle_radius,
                MAX_DISTANCE,
                false,
            ),
            (
                "planning.obstacle_range",
                self.planning.obstacle_range,
                MAX_DISTANCE,
                false,
            ),
            (
                "limits.obstacle_clearance",
                self.limits.as_ref().and_then(|l| l.obstacle_clearance),
                MAX_DISTANCE,
                false,
            ),
        ];
        for (field, v, max, zero_ok) in fields {
            if let Some(v) = v
                && !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0)) && v <= max)
            {
                let low = if zero_ok { ">= 0" } else { "> 0" };
                return Err(invalid(
                    file,
                    field,
                    format!("must be finite, {low} and at most {max}, got {v}"),
                ));
            }
        }
        if self.obstacles.len() > MAX_OBSTACLES {
            return Err(invalid(
                file,
                "obstacles",
                format!(
                    "{} obstacles; at most {MAX_OBSTACLES}",
                    self.obstacles.len()
                ),
            ));
        }
        let pd = self.pos_dim();
        for (i, o) in self.obstacles.iter().enumerate() {
            validate_shape(file, i, o, pd)?;
        }
        if !self.obstacles.is_empty()
            && self.filter_on()
            && self.dynamics.model != crate::ModelKind::DoubleIntegrator
        {
            return Err(invalid(
                file,
                "safety.filter",
                format!(
                    "the {} model's backup-set filter has no obstacle rows yet (the braking barrier of the double integrator has); use filter = \"none\" with obstacles",
                    self.dynamics.model.name()
                ),
            ));
        }
        self.validate_obstacle_clearance(file)
    }

    /// No obstacle covers the arena; every start and goal is clear of every obstacle.
    fn validate_obstacle_clearance(&self, file: &Path) -> Result<(), ScenarioError> {
        if self.obstacles.is_empty() {
            return Ok(());
        }
        let cr = self.sim.collision_radius;
        // Before resolution the starts are the grid's moved by up to the jitter per axis.
        let (lists, slack) = match &self.robots {
            Some(r) => (
                vec![
                    ("robots.start", r.start.clone()),
                    ("robots.goal", r.goal.clone()),
                ],
                0.0,
            ),
            None => {
                let grid = self.grid_positions();
                let jitter = self.grid.as_ref().map_or(0.0, |g| g.jitter);
                (
                    vec![("grid", grid)],
                    jitter * (self.pos_dim() as f64).sqrt(),
                )
            }
        };
        let pd = self.pos_dim();
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in lists.iter().flat_map(|(_, l)| l) {
            for a in 0..pd.min(p.len()) {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if lo[0].is_finite() && o.covers_box(&lo[..pd], &hi[..pd]) {
                return Err(invalid(
                    file,
                    format!("obstacles[{i}]"),
                    format!(
                        "the {} covers the whole arena (every start and goal, the box {:?} to {:?})",
                        o.kind(),
                        &lo[..pd],
                        &hi[..pd]
                    ),
                ));
            }
            for (field, list) in &lists {
                for (j, p) in list.iter().enumerate() {
                    let d = o.distance(&p[..pd.min(p.len())]);
                    if d < cr + slack {
                        let where_ = if d < 0.0 {
                            "inside it".to_owned()
                        } else {
                            format!("{d:.3} m from it")
                        };
                        return Err(invalid(
                            file,
                            format!("obstacles[{i}]"),
                            format!(
                                "{field}[{j}] = {p:?} is {where_}; starts and goals must be at least sim.collision_radius = {cr} m{} from every obstacle",
                                if slack > 0.0 {
                                    " (plus the grid's jitter)"
                                } else {
                                    ""
                                }
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

/// One obstacle: a shape of the model's dimension, with coordinates of the right length and
/// finite, positive sizes.
fn validate_shape(file: &Path, i: usize, o: &Obstacle, pd: usize) -> Result<(), ScenarioError> {
    let field = |f: &str| format!("obstacles[{i}].{f}");
    let kind = o.kind();
    let planar_only = matches!(o, Obstacle::Disc { .. });
    let spatial_only = matches!(o, Obstacle::Sphere { .. } | Obstacle::Cylinder { .. });
    if (planar_only && pd != 2) || (spatial_only && pd != 3) {
        let (dims, instead) = if planar_only {
            ("planar models", "a sphere or a cylinder")
        } else {
            ("the quadrotor (3-D)", "a disc")
        };
        return Err(invalid(
            file,
            field("kind"),
            format!("a {kind} is for {dims}; use {instead}"),
        ));
    }
    let points: Vec<(&str, &Vec<f64>, usize)> = match o {
        Obstacle::Disc { center, .. } | Obstacle::Sphere { center, .. } => {
            vec![("center", center, pd)]
        }
        Obstacle::Cylinder { center, .. } => vec![("center", center, 2)],
        Obstacle::Wall { from, to, .. } => vec![("from", from, 2), ("to", to, 2)],
        Obstacle::Box { min, max } => vec![("min", min, pd), ("max", max, pd)],
    };
    for (name, v, len) in points {
        if v.len() != len {
            return Err(invalid(
                file,
                field(name),
                format!("a {kind}'s {name} has {len} coordinates, got {}", v.len()),
            ));
        }
        for (a, c) in v.iter().enumerate() {
            if !(c.is_finite() && c.abs() <= MAX_COORDINATE) {
                return Err(invalid(
                    file,
                    format!("obstacles[{i}].{name}[{a}]"),
                    format!("must be finite and at most {MAX_COORDINATE} in magnitude, got {c}"),
                ));
            }
        }
    }
    let size = match o {
        Obstacle::Disc { radius, .. }
        | Obstacle::Sphere { radius, .. }
        | Obstacle::Cylinder { radius, .. } => Some(("radius", *radius)),
        Obstacle::Wall { thickness, .. } => Some(("thickness", *thickness)),
        Obstacle::Box { .. } => None,
    };
    if let Some((name, v)) = size
        && !(v.is_finite() && v > 0.0 && v <= MAX_DISTANCE)
    {
        return Err(invalid(
            file,
            field(name),
            format!("must be finite, > 0 and at most {MAX_DISTANCE} m, got {v}"),
        ));
    }
    if let Obstacle::Box { min, max } = o
        && let Some(a) = (0..pd).find(|&a| min[a] >= max[a])
    {
        return Err(invalid(
            file,
            format!("obstacles[{i}].max[{a}]"),
            format!("must be above min[{a}] = {}, got {}", min[a], max[a]),
        ));
    }
    Ok(())
}
