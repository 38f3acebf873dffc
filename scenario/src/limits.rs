//! The optional `[limits]` (actuator and speed limits, hard separation) and `[safety]` (the
//! agent's safety filter) sections. Absent, a scenario behaves as the paper's experiments:
//! unbounded controls, no filter.

use std::collections::HashMap;

use planner::Dynamics;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::Scenario;
use crate::ScenarioError;
use crate::validate::invalid;

/// Actuator and speed limits, enforced by the planner (hard constraints of the game's
/// augmented Lagrangian), by the safety filter, and by the coordinator's true dynamics
/// (saturation, counted in `summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Lower bound of every control input (length `m`): acceleration, m/s^2, for the double
    /// integrator; motor input relative to hover for the quadrotor. Must be `<= 0` (so that
    /// "no acceleration" / hover is admissible), given together with `control_max`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_min: Option<Vec<f64>>,
    /// Upper bound of every control input (length `m`), `>= 0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_max: Option<Vec<f64>>,
    /// Speed limit `||v|| <= speed_max`, m/s: a constraint of the planner and of the filter;
    /// the double integrator's true dynamics also cap the speed reached at the end of a tick
    /// (by reducing the acceleration along the velocity, counted as a clipping).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_max: Option<f64>,
    /// Whether the game's planner also constrains the speed (default `true`). With `false`
    /// the speed limit is left to the safety filter (exact, every tick) and the true
    /// dynamics: as a constraint of every planned step it is the costliest of the limits
    /// (`crossing.toml` with the filter: a median of 16 Newton iterations per solve with it,
    /// 7 without; see EXPERIMENTS.md).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub game_speed_limit: bool,
    /// Hard minimum separation of the planner's game, m (`||p_i - p_j|| >= min_separation` at
    /// every planned step). Off when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_separation: Option<f64>,
    /// Hard obstacle clearance of the planner's game, m (the distance of every planned
    /// position to every obstacle in the game at least this). Off when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacle_clearance: Option<f64>,
}

fn yes() -> bool {
    true
}

fn is_true(v: &bool) -> bool {
    *v
}

/// The safety filter of the agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterKind {
    /// No filter: the game's first control is published as it is (the paper's setting).
    None,
    /// The minimal change of the game's first control that keeps every pair within the
    /// sensing radius in the can-still-stop set of the braking barrier (planner::filter),
    /// under the box and the speed limit; always feasible (the brake is in the set).
    Cbf,
}

/// `[safety]`: the decentralized safety layer applied by each agent to its control before it
/// is published (planner::filter: a braking barrier, safe by construction; the double
/// integrator only, and it needs `[limits]` control bounds and `speed_max`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// `none` or `cbf`. Default `none`.
    #[serde(default = "default_filter")]
    pub filter: FilterKind,
    /// Safety distance `D_s` of the barrier `h = ||p_i - p_j|| - D_s - sigma(|v_i|) -
    /// sigma(|v_j|)` at the ticks, metres. Between ticks a pair can close in by
    /// `dt^2 (alpha/4 + u_max)` more (0.05 m with dt = 0.1 s and a +-3 m/s^2 box), so it must
    /// be at least `sim.collision_radius` plus that (validated). Default `0.25`.
    #[serde(default = "default_safety_radius")]
    pub radius: f64,
    /// Decay rate `kappa` of the barrier condition `h+ >= (1 - kappa dt) h`, 1/s, with
    /// `kappa dt <= 1`: how fast a pair may use up its margin. Default `2.0`.
    #[serde(default = "default_safety_kappa")]
    pub kappa: f64,
    /// The filter constrains the control against every robot whose position is within this
    /// distance, metres; at least `radius + 2 sigma(speed_max) + 2 speed_max dt + u_max dt^2`
    /// (validated: no pair can then get from outside it to `h < 0` in one tick). Default
    /// `4.0`.
    #[serde(default = "default_sensing_radius")]
    pub sensing_radius: f64,
}

fn default_filter() -> FilterKind {
    FilterKind::None
}
fn default_safety_radius() -> f64 {
    0.25
}
fn default_safety_kappa() -> f64 {
    2.0
}
fn default_sensing_radius() -> f64 {
    4.0
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            filter: default_filter(),
            radius: default_safety_radius(),
            kappa: default_safety_kappa(),
            sensing_radius: default_sensing_radius(),
        }
    }
}

/// A finite, positive number below `max` (a physical range), or an error naming the field.
fn check_range(file: &Path, field: &str, v: f64, max: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(invalid(
            file,
            field,
            format!("must be a finite number in (0, {max}], got {v}"),
        ))
    }
}

impl Scenario {
    /// The control bounds `(lower, upper)` of `[limits]`, if any.
    pub fn control_bounds(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        let l = self.limits.as_ref()?;
        Some((l.control_min.clone()?, l.control_max.clone()?))
    }

    /// The speed limit of `[limits]`, m/s, if any.
    pub fn speed_limit(&self) -> Option<f64> {
        self.limits.as_ref().and_then(|l| l.speed_max)
    }

    /// The `[safety]` section (defaults, filter off, when absent).
    pub fn safety_config(&self) -> SafetyConfig {
        self.safety.clone().unwrap_or_default()
    }

    /// The planner's safety-filter parameters: `[safety]` with the control bounds and speed
    /// limit of `[limits]`; `None` when the filter is off or those limits are missing (which
    /// validation refuses with the filter on).
    pub fn filter_params(&self) -> Option<planner::FilterParams> {
        if !self.filter_on() {
            return None;
        }
        let s = self.safety_config();
        Some(planner::FilterParams {
            radius: s.radius,
            kappa: s.kappa,
            sensing_radius: s.sensing_radius,
            control_bounds: self.control_bounds()?,
            speed_limit: self.speed_limit()?,
            substeps: self.dynamics.substeps,
        })
    }

    /// Whether the agents run the safety filter.
    pub fn filter_on(&self) -> bool {
        self.safety_config().filter != FilterKind::None
    }

    pub(crate) fn validate_limits(&self, file: &Path) -> Result<(), ScenarioError> {
        let m = self.control_dim();
        if let Some(l) = &self.limits {
            match (&l.control_min, &l.control_max) {
                (None, None) => {}
                (Some(_), None) => {
                    return Err(invalid(
                        file,
                        "limits.control_max",
                        "missing: give control_min and control_max together",
                    ));
                }
                (None, Some(_)) => {
                    return Err(invalid(
                        file,
                        "limits.control_min",
                        "missing: give control_min and control_max together",
                    ));
                }
                (Some(lo), Some(hi)) => {
                    for (field, v) in [("limits.control_min", lo), ("limits.control_max", hi)] {
                        if v.len() != m {
                            return Err(invalid(
                                file,
                                field,
                                format!("needs {m} entries for this model, got {}", v.len()),
                            ));
                        }
                    }
                    for c in 0..m {
                        if !(lo[c].is_finite() && lo[c] <= 0.0 && lo[c] >= -1e6) {
                            return Err(invalid(
                                file,
                                format!("limits.control_min[{c}]"),
                                format!("must be finite, <= 0 and >= -1e6, got {}", lo[c]),
                            ));
                        }
                        if !(hi[c].is_finite() && hi[c] >= 0.0 && hi[c] <= 1e6) {
                            return Err(invalid(
                                file,
                                format!("limits.control_max[{c}]"),
                                format!("must be finite, >= 0 and <= 1e6, got {}", hi[c]),
                            ));
                        }
                        if lo[c] >= hi[c] {
                            return Err(invalid(
                                file,
                                format!("limits.control_min[{c}]"),
                                format!(
                                    "must be below limits.control_max[{c}] = {}, got {}",
                                    hi[c], lo[c]
                                ),
                            ));
                        }
                    }
                }
            }
            if let Some(v) = l.speed_max {
                check_range(file, "limits.speed_max", v, 1e3)?;
            }
            if let Some(r) = l.min_separation {
                check_range(file, "limits.min_separation", r, 1e3)?;
                if r >= self.cost.radius {
                    return Err(invalid(
                        file,
                        "limits.min_separation",
                        format!(
                            "must be below the repulsion radius cost.radius = {}, got {r}",
                            self.cost.radius
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// `[safety]`: ranges, and what the filter's guarantee needs (planner::filter docs): a
    /// model whose control is its acceleration, control bounds and a speed limit, a radius
    /// whose continuous-time clearance covers the collision radius, a sensing radius no pair
    /// can cross unseen within a tick, and starts at least the radius apart.
    pub(crate) fn validate_safety(&self, file: &Path) -> Result<(), ScenarioError> {
        let Some(s) = &self.safety else {
            return Ok(());
        };
        check_range(file, "safety.radius", s.radius, 1e3)?;
        check_range(file, "safety.kappa", s.kappa, 1e3)?;
        check_range(file, "safety.sensing_radius", s.sensing_radius, 1e6)?;
        if s.filter == FilterKind::None {
            return Ok(());
        }
        let model = self.model();
        let (Some(_), Some(_)) = (self.control_bounds(), self.speed_limit()) else {
            return Err(invalid(
                file,
                "safety.filter",
                "needs [limits] control_min, control_max and speed_max (the filter's brake and \
                 its sensing radius are derived from them)",
            ));
        };
        let Some(params) = self.filter_params() else {
            return Ok(());
        };
        let dt = model.dt();
        let dt_kappa = s.kappa * dt;
        if dt_kappa > 1.0 {
            return Err(invalid(
                file,
                "safety.kappa",
                format!("kappa * dynamics.dt must be at most 1, got {dt_kappa}"),
            ));
        }
        let margin = params.intra_tick_margin(&model);
        if params.guaranteed_clearance(&model) < self.sim.collision_radius {
            return Err(invalid(
                file,
                "safety.radius",
                format!(
                    "must be at least sim.collision_radius + {margin:.4} m = {:.4} m (how \
                     much closer a pair can get between ticks), got {}",
                    self.sim.collision_radius + margin,
                    s.radius
                ),
            ));
        }
        let need = params.min_sensing_radius(&model);
        if s.sensing_radius < need {
            return Err(invalid(
                file,
                "safety.sensing_radius",
                format!(
                    "must be at least {need:.3} m (safety.radius + twice the longest braking \
                     path at limits.speed_max, plus a tick of travel), got {}",
                    s.sensing_radius
                ),
            ));
        }
        self.validate_start_clearance(file, s.radius)
    }

    /// Robots start at rest, so the filter's barrier holds at the start iff every pair of
    /// starts is at least `safety.radius` apart (checked in cells of that size, so that a
    /// large scenario costs O(N)).
    fn validate_start_clearance(&self, file: &Path, radius: f64) -> Result<(), ScenarioError> {
        let resolved;
        let robots = match &self.robots {
            Some(r) => r,
            None => {
                resolved = self.clone().resolve();
                match &resolved.robots {
                    Some(r) => r,
                    None => return Ok(()),
                }
            }
        };
        let starts = &robots.start;
        let cell = |p: &[f64]| -> [i64; 3] {
            std::array::from_fn(|c| (p.get(c).copied().unwrap_or(0.0) / radius).floor() as i64)
        };
        let mut cells: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
        for (i, p) in starts.iter().enumerate() {
            cells.entry(cell(p)).or_default().push(i);
        }
        for (i, p) in starts.iter().enumerate() {
            let c = cell(p);
            for off in 0..27_i64 {
                let key = [
                    c[0] + off % 3 - 1,
                    c[1] + (off / 3) % 3 - 1,
                    c[2] + off / 9 - 1,
                ];
                for &j in cells.get(&key).into_iter().flatten().filter(|&&j| j > i) {
                    let d = p
                        .iter()
                        .zip(&starts[j])
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum::<f64>()
                        .sqrt();
                    if d < radius {
                        return Err(invalid(
                            file,
                            "safety.radius",
                            format!(
                                "robots {i} and {j} start {d:.3} m apart, closer than the \
                                 filter's radius {radius}: the guarantee needs every pair \
                                 outside it at the start"
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}
