//! The optional `[limits]` (actuator and speed limits, hard separation) and `[safety]` (the
//! agent's safety filter) sections. Absent, a scenario behaves as the paper's experiments:
//! unbounded controls, no filter.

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
    /// The minimal change of the game's first control subject to the pairwise high-order
    /// control-barrier-function constraints (paper Sec. IV-D: `hddot + 2 kappa hdot +
    /// kappa^2 h >= 0`) against every robot within the sensing radius, half the
    /// responsibility each, and the limits; solved as a QP.
    Cbf,
}

/// `[safety]`: the decentralized safety layer applied by each agent to its control before it
/// is published.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// `none` or `cbf`. Default `none`.
    #[serde(default = "default_filter")]
    pub filter: FilterKind,
    /// Safety radius `r_s` of the filter's barrier `h = ||p_i - p_j||^2 - r_s^2`, metres; at
    /// least `sim.collision_radius` (a margin above it absorbs the zero-order hold of the
    /// control over a tick). Default `0.25`.
    #[serde(default = "default_safety_radius")]
    pub radius: f64,
    /// Class-K gain `kappa` of the filter's constraint, 1/s. Default `2.0`: the paper's `5.0`
    /// (a ranking gain there) lets robots close in fast and then asks for more deceleration
    /// than bounded actuators have, so the QP turns infeasible late in an approach.
    #[serde(default = "default_safety_kappa")]
    pub kappa: f64,
    /// The filter constrains the control against every robot whose position is within this
    /// distance, metres. It must be large enough that a robot entering it is still inside the
    /// barrier's safe set (`hdot + kappa h >= 0`, closing speed at most about
    /// `kappa * sensing_radius / 2`). Default `4.0`.
    #[serde(default = "default_sensing_radius")]
    pub sensing_radius: f64,
    /// Gain of the filter's speed-limit barrier `h_v = v_max^2 - ||v||^2` (`hdot_v >= -gain
    /// h_v`), 1/s; used only with `limits.speed_max`. Default `5.0`.
    #[serde(default = "default_speed_gain")]
    pub speed_gain: f64,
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
fn default_speed_gain() -> f64 {
    5.0
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            filter: default_filter(),
            radius: default_safety_radius(),
            kappa: default_safety_kappa(),
            sensing_radius: default_sensing_radius(),
            speed_gain: default_speed_gain(),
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

    /// The planner's safety-filter parameters: `[safety]` (defaults when absent) with the
    /// control bounds and speed limit of `[limits]`.
    pub fn filter_params(&self) -> planner::FilterParams {
        let s = self.safety_config();
        planner::FilterParams {
            radius: s.radius,
            kappa: s.kappa,
            sensing_radius: s.sensing_radius,
            control_bounds: self.control_bounds(),
            speed_limit: self.speed_limit(),
            speed_gain: s.speed_gain,
        }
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
        if let Some(s) = &self.safety {
            check_range(file, "safety.radius", s.radius, 1e3)?;
            if s.radius < self.sim.collision_radius {
                return Err(invalid(
                    file,
                    "safety.radius",
                    format!(
                        "must be at least sim.collision_radius = {}, got {}",
                        self.sim.collision_radius, s.radius
                    ),
                ));
            }
            check_range(file, "safety.kappa", s.kappa, 1e3)?;
            check_range(file, "safety.sensing_radius", s.sensing_radius, 1e6)?;
            if s.sensing_radius <= s.radius {
                return Err(invalid(
                    file,
                    "safety.sensing_radius",
                    format!(
                        "must exceed safety.radius = {}, got {}",
                        s.radius, s.sensing_radius
                    ),
                ));
            }
            check_range(file, "safety.speed_gain", s.speed_gain, 1e3)?;
        }
        Ok(())
    }
}
