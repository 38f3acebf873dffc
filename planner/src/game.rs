//! The game: player costs (eq. `costex`) and shared parameters.
//!
//! Player `i`'s cost over horizon `T` (states `x_1..x_T`, controls `u_0..u_{T-1}`):
//!
//! ```text
//! J_i = sum_{k=1}^{T-1} [(x_k^i - x_f^i)' Q_i (x_k^i - x_f^i)] + (x_T^i - x_f^i)' Qf_i (x_T^i - x_f^i)
//!     + sum_{k=0}^{T-1} u_k^i' R_i u_k^i
//!     + sum_{k=1}^{T} sum_{j != i} mu/2 max(0, R - ||p_k^i - p_k^j||)^2
//!     + sum_{k=1}^{T} sum_{o}      mu_o/2 max(0, R_o - d_o(p_k^i))^2
//! ```
//!
//! The last term is the static obstacles' (issue 27): `d_o` is the signed distance of the
//! position to obstacle `o` ([`crate::obstacle`]), `mu_o` and `R_o` their own weight and
//! radius ([`ObstacleParams`]). It has the shape of the robot-robot term but depends on the
//! player's own state alone, so it is one more own term: the game stays an exact potential
//! game (module `solver`), obstacles are never players and never selected.
//!
//! `Q`, `Qf` and `R` are diagonal (given as vectors); `Qf` is the terminal term.
//!
//! ## Smoothing at contact
//! `max(0, R - ||d||)^2` has a cone at `d = 0`: its gradient jumps by `2 mu R` there, so the
//! stacked first-order conditions are discontinuous and Newton's method stalls whenever an
//! iterate passes two robots through each other. We therefore use the smoothed distance
//! `r_eps = sqrt(||d||^2 + eps^2)` with `eps = SMOOTHING * R` in the penalty. This changes the
//! cost by at most `mu R eps` near contact and moves the activation radius by a relative
//! `SMOOTHING^2 / 2` (about 0.1 %).

use crate::dynamics::Dynamics;
use crate::error::{PlannerError, check_finite, check_len};
use crate::obstacle::{Obstacle, Proximity};

/// One player's objective: goal state and diagonal weights.
#[derive(Debug, Clone, PartialEq)]
pub struct PlayerCost {
    /// Goal state `x_f` (length `n`).
    pub goal: Vec<f64>,
    /// Diagonal of the stage state weight `Q` (length `n`, non-negative).
    pub q: Vec<f64>,
    /// Diagonal of the terminal state weight `Qf` (length `n`, non-negative).
    pub qf: Vec<f64>,
    /// Diagonal of the control weight `R` (length `m`, positive).
    pub r: Vec<f64>,
}

impl PlayerCost {
    /// Checks the lengths against `(n, m)`, finiteness and signs.
    pub fn validate(&self, n: usize, m: usize) -> Result<(), PlannerError> {
        check_len("PlayerCost::goal", n, self.goal.len())?;
        check_len("PlayerCost::q", n, self.q.len())?;
        check_len("PlayerCost::qf", n, self.qf.len())?;
        check_len("PlayerCost::r", m, self.r.len())?;
        check_finite("PlayerCost::goal", &self.goal)?;
        for (what, v, strict) in [
            ("PlayerCost::q", &self.q, false),
            ("PlayerCost::qf", &self.qf, false),
            ("PlayerCost::r", &self.r, true),
        ] {
            check_finite(what, v)?;
            if v.iter().any(|&w| w < 0.0 || (strict && w == 0.0)) {
                return Err(PlannerError::InvalidParameter {
                    what,
                    reason: if strict {
                        "weights must be > 0".into()
                    } else {
                        "weights must be >= 0".into()
                    },
                });
            }
        }
        Ok(())
    }
}

/// Parameters shared by all players of a game.
#[derive(Debug, Clone, PartialEq)]
pub struct GameParams {
    /// Collision weight `mu` of eq. `costex` (>= 0).
    pub mu: f64,
    /// Repulsion radius `R` of eq. `costex` (> 0), metres.
    pub radius: f64,
    /// Optional hard control bounds `(lower, upper)`, each of length `m`
    /// (handled by the augmented Lagrangian). `None` by default.
    pub control_bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Optional hard minimum separation `r_min`: `||p_i - p_j|| >= r_min` at every step
    /// (augmented Lagrangian). `None` (off) by default.
    pub min_separation: Option<f64>,
    /// Optional hard speed limit `v_max`: `||v_i|| <= v_max` at every step of every player
    /// (augmented Lagrangian on `||v||^2 - v_max^2`, convex in the state). `None` (off) by
    /// default.
    pub speed_limit: Option<f64>,
    /// The static obstacles of every player's cost (none by default).
    pub obstacles: ObstacleParams,
}

/// The static obstacles of a game and their terms: the penalty `mu_o/2 max(0, R_o - d)^2` of
/// each player's position (module docs) and an optional hard clearance `d >= clearance`
/// (augmented Lagrangian). The scenario's defaults are documented at `scenario::CostConfig`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ObstacleParams {
    /// The obstacles (empty: no obstacle term at all).
    pub list: Vec<Obstacle>,
    /// Weight `mu_o` (>= 0).
    pub mu: f64,
    /// Radius `R_o` (> 0 when there are obstacles), metres: the penalty is active below this
    /// distance to the obstacle's surface.
    pub radius: f64,
    /// Optional hard clearance, metres: `d_o(p_k^i) >= clearance` at every planned step.
    pub clearance: Option<f64>,
}

impl ObstacleParams {
    /// Checks signs and finiteness (the shapes are the scenario's to validate).
    pub fn validate(&self) -> Result<(), PlannerError> {
        if self.list.is_empty() {
            return Ok(());
        }
        if !(self.mu.is_finite() && self.mu >= 0.0) {
            return Err(PlannerError::InvalidParameter {
                what: "ObstacleParams::mu",
                reason: format!("must be finite and >= 0, got {}", self.mu),
            });
        }
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(PlannerError::InvalidParameter {
                what: "ObstacleParams::radius",
                reason: format!("must be finite and > 0, got {}", self.radius),
            });
        }
        if let Some(c) = self.clearance
            && !(c.is_finite() && c > 0.0)
        {
            return Err(PlannerError::InvalidParameter {
                what: "ObstacleParams::clearance",
                reason: format!("must be finite and > 0, got {c}"),
            });
        }
        Ok(())
    }

    /// Whether the hard clearance constraint is part of the game.
    pub fn is_constrained(&self) -> bool {
        self.clearance.is_some() && !self.list.is_empty()
    }
}

impl GameParams {
    /// Soft collision avoidance only: weight `mu`, radius `radius`, no hard constraints.
    pub fn new(mu: f64, radius: f64) -> Self {
        Self {
            mu,
            radius,
            control_bounds: None,
            min_separation: None,
            speed_limit: None,
            obstacles: ObstacleParams::default(),
        }
    }

    /// Checks signs, finiteness and bound lengths against `m`.
    pub fn validate(&self, m: usize) -> Result<(), PlannerError> {
        if !(self.mu.is_finite() && self.mu >= 0.0) {
            return Err(PlannerError::InvalidParameter {
                what: "GameParams::mu",
                reason: format!("must be finite and >= 0, got {}", self.mu),
            });
        }
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(PlannerError::InvalidParameter {
                what: "GameParams::radius",
                reason: format!("must be finite and > 0, got {}", self.radius),
            });
        }
        if let Some((lo, hi)) = &self.control_bounds {
            check_len("GameParams::control_bounds.lower", m, lo.len())?;
            check_len("GameParams::control_bounds.upper", m, hi.len())?;
            if lo
                .iter()
                .zip(hi)
                .any(|(l, h)| l.is_nan() || h.is_nan() || l > h)
            {
                return Err(PlannerError::InvalidParameter {
                    what: "GameParams::control_bounds",
                    reason: "need lower <= upper".into(),
                });
            }
        }
        if let Some(r) = self.min_separation
            && !(r.is_finite() && r > 0.0)
        {
            return Err(PlannerError::InvalidParameter {
                what: "GameParams::min_separation",
                reason: format!("must be finite and > 0, got {r}"),
            });
        }
        if let Some(v) = self.speed_limit
            && !(v.is_finite() && v > 0.0)
        {
            return Err(PlannerError::InvalidParameter {
                what: "GameParams::speed_limit",
                reason: format!("must be finite and > 0, got {v}"),
            });
        }
        self.obstacles.validate()
    }

    /// Whether the game has hard constraints (handled by the augmented Lagrangian).
    pub fn is_constrained(&self) -> bool {
        self.control_bounds.is_some()
            || self.min_separation.is_some()
            || self.speed_limit.is_some()
            || self.obstacles.is_constrained()
    }
}

/// Relative smoothing `eps / R` of the distance in the collision penalty (see module docs).
pub const SMOOTHING: f64 = 0.05;

/// Smallest distance used in derivatives of the hard separation constraint.
pub const MIN_DIST: f64 = 1e-9;

/// Smoothed distance `sqrt(||d||^2 + eps^2)`, `eps = SMOOTHING * radius`.
fn smoothed_norm(radius: f64, d: &[f64]) -> f64 {
    let eps = SMOOTHING * radius;
    (d.iter().map(|x| x * x).sum::<f64>() + eps * eps).sqrt()
}

/// Pairwise collision penalty `mu/2 max(0, R - ||d||)^2` of eq. `costex` (with the smoothed
/// distance of the module docs).
pub fn collision_penalty(mu: f64, radius: f64, d: &[f64]) -> f64 {
    let r = smoothed_norm(radius, d);
    if r >= radius {
        0.0
    } else {
        0.5 * mu * (radius - r) * (radius - r)
    }
}

/// Gradient (length `dim`) and Hessian (`dim x dim`, row-major) of the collision penalty with
/// respect to the relative position `d = p_i - p_j`. Returns `false` (and writes zeros) when
/// the pair is outside the radius, so callers can skip the pair.
///
/// With `exact = false` the Hessian is the Gauss-Newton one, `mu d d' / r^2`: the penalty is
/// `mu/2 rho^2` with `rho = R - r`, and dropping `rho`'s own curvature leaves a positive
/// semidefinite matrix (the exact one has eigenvalues down to `-mu R / eps` near contact).
pub fn collision_derivatives(
    mu: f64,
    radius: f64,
    d: &[f64],
    grad: &mut [f64],
    hess: &mut [f64],
    exact: bool,
) -> bool {
    let dim = d.len();
    let r = smoothed_norm(radius, d);
    if r >= radius || mu == 0.0 {
        grad[..dim].fill(0.0);
        hess[..dim * dim].fill(0.0);
        return false;
    }
    let gap = radius - r;
    // phi = mu/2 (R - r)^2 with r = sqrt(|d|^2 + eps^2): grad = -mu (R - r) d/r;
    // hess = mu [ d d'/r^2 - (R - r)/r (I - d d'/r^2) ].
    for a in 0..dim {
        grad[a] = -mu * gap * d[a] / r;
        for b in 0..dim {
            let dd = d[a] * d[b] / (r * r);
            let eye = if a == b { 1.0 } else { 0.0 };
            hess[a * dim + b] = if exact {
                mu * (dd - gap / r * (eye - dd))
            } else {
                mu * dd
            };
        }
    }
    true
}

/// Obstacle penalty `mu_o/2 max(0, R_o - d)^2` of a signed distance `d`.
pub fn obstacle_penalty(mu: f64, radius: f64, d: f64) -> f64 {
    if d >= radius {
        0.0
    } else {
        0.5 * mu * (radius - d) * (radius - d)
    }
}

/// Gradient (length `dim`) and Hessian (`dim x dim`, row-major) of the obstacle penalty with
/// respect to the position, from the point's [`Proximity`]. Returns `false` (and writes zeros)
/// outside the radius.
///
/// `grad = -mu_o (R_o - d) n`; the exact Hessian is `mu_o [n n' - (R_o - d) H_d]`, the
/// Gauss-Newton one (`exact = false`) `mu_o n n'` (positive semidefinite; `H_d` is positive
/// semidefinite outside a convex obstacle, so dropping it only removes negative curvature).
pub fn obstacle_derivatives(
    mu: f64,
    radius: f64,
    prox: &Proximity,
    dim: usize,
    grad: &mut [f64],
    hess: &mut [f64],
    exact: bool,
) -> bool {
    let gap = radius - prox.distance;
    if gap <= 0.0 || mu == 0.0 {
        grad[..dim].fill(0.0);
        hess[..dim * dim].fill(0.0);
        return false;
    }
    let n = &prox.normal;
    for a in 0..dim {
        grad[a] = -mu * gap * n[a];
        for b in 0..dim {
            let curv = if exact {
                gap * prox.hessian[a * dim + b]
            } else {
                0.0
            };
            hess[a * dim + b] = mu * (n[a] * n[b] - curv);
        }
    }
    true
}

/// Euclidean norm.
pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Player `i`'s cost `J_i` (eq. `costex` summed over the horizon) for a joint trajectory.
///
/// `states` has layout `[(j * (T + 1) + k) * n + s]`, `controls` `[(j * T + k) * m + c]`.
pub fn player_cost<D: Dynamics>(
    dynamics: &D,
    params: &GameParams,
    costs: &[PlayerCost],
    i: usize,
    horizon: usize,
    states: &[f64],
    controls: &[f64],
) -> f64 {
    let n = dynamics.state_dim();
    let m = dynamics.control_dim();
    let pd = dynamics.pos_dim();
    let t = horizon;
    let np = costs.len();
    let c = &costs[i];
    let mut total = 0.0;
    let mut d = [0.0; 3];
    for k in 1..=t {
        let x = &states[(i * (t + 1) + k) * n..][..n];
        let w = if k == t { &c.qf } else { &c.q };
        for s in 0..n {
            let e = x[s] - c.goal[s];
            total += w[s] * e * e;
        }
        for j in 0..np {
            if j == i {
                continue;
            }
            let y = &states[(j * (t + 1) + k) * n..][..n];
            for a in 0..pd {
                d[a] = x[a] - y[a];
            }
            total += collision_penalty(params.mu, params.radius, &d[..pd]);
        }
        let obs = &params.obstacles;
        for o in &obs.list {
            total += obstacle_penalty(obs.mu, obs.radius, o.distance(&x[..pd]));
        }
    }
    for k in 0..t {
        let u = &controls[(i * t + k) * m..][..m];
        for a in 0..m {
            total += c.r[a] * u[a] * u[a];
        }
    }
    total
}

/// Rolls out every player's trajectory from `x0` (layout `[j * n + s]`) under `controls`.
pub fn rollout<D: Dynamics>(
    dynamics: &D,
    n_players: usize,
    horizon: usize,
    x0: &[f64],
    controls: &[f64],
    states: &mut [f64],
) {
    let n = dynamics.state_dim();
    let m = dynamics.control_dim();
    let t = horizon;
    for j in 0..n_players {
        let base = j * (t + 1) * n;
        states[base..base + n].copy_from_slice(&x0[j * n..(j + 1) * n]);
        for k in 0..t {
            let (done, rest) = states[base + k * n..].split_at_mut(n);
            dynamics.step(done, &controls[(j * t + k) * m..][..m], &mut rest[..n]);
        }
    }
}
