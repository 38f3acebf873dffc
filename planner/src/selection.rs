//! Player selection (Sec. IV): rank the other robots by interaction significance and keep
//! the `p` most significant.
//!
//! For the ego robot `i` and another robot `j`, with `d = p_i - p_j` (positions are
//! `state[0..pos_dim]`), `v`/`a` the world-frame velocity/acceleration given by the
//! [`Dynamics`] trait, `mu`, `R`, `kappa` from [`SelectionParams`]:
//!
//! | [`Method`] | score of `j` | most significant |
//! |---|---|---|
//! | `NearestNeighbor` | `||d||` | smallest |
//! | `CostEvolution` (eq. `costevo`) | `mu/||d_k||^2 - mu/||d_{k-1}||^2` | largest |
//! | `Jacobian` | `||dC/du_j||` | largest |
//! | `Hessian` | `||d^2 C/du_i du_j||_F` | largest |
//! | `BarrierFunction` | `hdot + kappa h` | smallest |
//! | `ControlBarrierFunction` | `hddot + 2 kappa hdot + kappa^2 h` | smallest |
//! | `FullGame` | `||d||` (everyone is kept) | smallest |
//!
//! with `h = ||d||^2 - R^2`, `hdot = 2 d'(v_i - v_j)`,
//! `hddot = 2 [(v_i - v_j)'(v_i - v_j) + d'(a_i - a_j)]` and `a = dynamics.acceleration(x, u)`.
//!
//! **Cost evolution, first step.** When either robot has no `prev_state`, the previous
//! distance is taken as infinite, so `f_CE = mu/||d_k||^2`: on the first step cost evolution
//! ranks exactly like nearest neighbour.
//!
//! **Jacobian and Hessian.** `C(u_i, u_j) = mu/||P_i(u_i) - P_j(u_j)||^2` is the pairwise term
//! of the collision-cost proxy (eq. `colcos`, the only term that depends on `u_j`), where
//! `P_k(u) = dynamics.step(x_k, u)[0..pos_dim]` propagates robot `k` one step from its current
//! state. Derivatives are taken at the last applied controls (`Observation::control`) by
//! central finite differences: `dC/du_j[c] = (C(u_j + h e_c) - C(u_j - h e_c)) / 2h`, and the
//! mixed second difference
//! `(C(++) - C(+-) - C(-+) + C(--)) / (4 h_a h_b)` for `d^2 C / du_i[a] du_j[b]`.
//!
//! *Finite-difference step.* What limits the accuracy is the position displacement `e` a
//! perturbation causes relative to the propagated distance `r`: truncation error grows like
//! `(e/r)^2`, rounding error like `eps (1 + |p|/r) / (e/r)` for the first difference and
//! `/ (e/r)^2` for the mixed second difference. A step fixed in control units gives
//! `e = dt^2/2 h` for the double integrator, far too small for the Hessian at usual `dt` and
//! large `r` (with `h = 1e-4 max(1, |u|)` the Hessian is off by ~5e-5 relative at `dt = 0.02`,
//! `r = 50`). The step is therefore chosen per robot, control component and pair so that the
//! one-step displacement is `e = rel r`, `rel = 1e-5` (Jacobian) or `3e-5` (Hessian):
//! `h_c = clamp(rel r / s_c, 1e-3 h0_c, 1e6 h0_c)`, with the control-scale base step
//! `h0_c = 1e-4 max(1, |u_c|)` and the measured one-step position sensitivity
//! `s_c = ||P(u + h0_c e_c) - P(u)|| / h0_c` (one extra step per component); if `s_c` is zero
//! (the position does not depend on `u_c` within one step) `h_c = h0_c`. For the double
//! integrator (exactly linear in `u`) this gives better than `1e-6` relative for
//! `dt in [0.02, 0.5]`, `r in [0.01, 50]`, `|p| <= 1000` (tested to `1e-5`). For a model whose
//! one-step position is nonlinear in `u`, the step in control units `rel r / s_c` also
//! incurs the model's own curvature error `O(h^2)`; it is harmless for models that are nearly
//! linear in `u` over one step (the quadrotor: thrust enters the acceleration linearly, the
//! torques only through the attitude, at higher order in `dt`), but a saturating model at small
//! `dt` and large `r` can be off by tens of percent for far robots.
//!
//! **Coincident robots.** Distances in denominators are clamped to
//! [`MIN_DIST`], so no score is NaN, and coincidence is maximally
//! critical: a robot within `MIN_DIST` of the ego gets the cost-evolution score `f64::MAX`
//! (`mu/0 - ...`; the clamped formula would give `0` if they also coincided one step earlier),
//! and one whose *propagated* position coincides with the ego's gets the Jacobian/Hessian score
//! `f64::MAX` (the central differences of a radial function vanish there by symmetry). Nearest
//! neighbour gives it distance `0`; BF/CBF need no clamping and keep their formula values
//! (`h = -R^2`, `hdot = 0`), which are minimal up to the velocity terms.
//!
//! **Ties** are broken deterministically, by smaller current distance `||d||`, then by smaller
//! id, so the output does not depend on the order of `others`. (Scores of `+0.0` and `-0.0`
//! tie; a NaN score, only possible through overflow of astronomically large inputs, ranks
//! last.)
//!
//! **Cost.** `select` does not allocate beyond `out` in steady state: the per-call ranking
//! buffer is a thread-local that is reused, and all per-robot vectors live on the stack
//! (models must have `state_dim <= MAX_STATE_DIM`, `control_dim <= MAX_CONTROL_DIM`,
//! `pos_dim <= MAX_POS_DIM`). Steps of the dynamics per other robot: none for NN, CE, BF, CBF,
//! full game; `3m + 1` for Jacobian; `5m + 1` for Hessian (`m` = control dimension), plus one
//! (Jacobian) or `m + 1` (Hessian) for the ego per call.

use std::cell::RefCell;
use std::cmp::Ordering;
use std::fmt;
use std::str::FromStr;

use crate::dynamics::Dynamics;
use crate::error::{PlannerError, check_finite, check_len};
use crate::game::MIN_DIST;

/// Largest state dimension `select` supports (stack buffers).
pub const MAX_STATE_DIM: usize = 16;
/// Largest control dimension `select` supports (stack buffers).
pub const MAX_CONTROL_DIM: usize = 8;
/// Largest position dimension `select` supports.
pub const MAX_POS_DIM: usize = 3;

/// Base finite-difference step relative to the control scale: `h0 = FD_BASE max(1, |u|)`.
const FD_BASE: f64 = 1e-4;
/// Target one-step position displacement of a perturbation, relative to the propagated
/// distance, for the first difference (Jacobian).
const FD_REL_JACOBIAN: f64 = 1e-5;
/// The same for the mixed second difference (Hessian), which needs a larger step.
const FD_REL_HESSIAN: f64 = 3e-5;
/// The adapted step stays within `[h0 * FD_MIN, h0 * FD_MAX]`.
const FD_MIN: f64 = 1e-3;
/// See [`FD_MIN`].
const FD_MAX: f64 = 1e6;

/// A player-selection scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Euclidean nearest neighbours.
    NearestNeighbor,
    /// Cost evolution `f_CE` (eq. `costevo`).
    CostEvolution,
    /// Jacobian norm of the collision-cost proxy (eq. `colcos`).
    Jacobian,
    /// Hessian Frobenius norm of the collision-cost proxy.
    Hessian,
    /// Barrier function `f_BF = hdot + kappa h`.
    BarrierFunction,
    /// Control barrier function `f_CBF = hddot + 2 kappa hdot + kappa^2 h`.
    ControlBarrierFunction,
    /// Everyone: the full game.
    FullGame,
}

impl Method {
    /// Every method, in declaration order.
    pub const ALL: [Method; 7] = [
        Method::NearestNeighbor,
        Method::CostEvolution,
        Method::Jacobian,
        Method::Hessian,
        Method::BarrierFunction,
        Method::ControlBarrierFunction,
        Method::FullGame,
    ];

    /// Short name: `nn`, `ce`, `jacobian`, `hessian`, `bf`, `cbf`, `full` (what [`FromStr`]
    /// and [`Display`](fmt::Display) use).
    pub fn name(self) -> &'static str {
        match self {
            Method::NearestNeighbor => "nn",
            Method::CostEvolution => "ce",
            Method::Jacobian => "jacobian",
            Method::Hessian => "hessian",
            Method::BarrierFunction => "bf",
            Method::ControlBarrierFunction => "cbf",
            Method::FullGame => "full",
        }
    }

    /// Whether a larger score means a more significant robot (cost evolution, Jacobian,
    /// Hessian); otherwise smaller scores come first (distances and barrier values).
    pub fn higher_is_more_significant(self) -> bool {
        matches!(
            self,
            Method::CostEvolution | Method::Jacobian | Method::Hessian
        )
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Error of [`Method::from_str`]: the name is not one of the known methods.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown player-selection method {input:?}; valid names: nn, ce, jacobian, hessian, bf, cbf, full"
)]
pub struct ParseMethodError {
    /// The rejected input.
    pub input: String,
}

impl FromStr for Method {
    type Err = ParseMethodError;

    /// Accepts the short names of [`Method::name`] and long aliases (`nearest`,
    /// `nearest-neighbor`, `cost-evolution`, `barrier-function`,
    /// `control-barrier-function`, `full-game`, ...), ASCII case-insensitively, with `_` or
    /// spaces accepted in place of `-`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut buf = [0u8; 32];
        let t = s.trim();
        let err = || ParseMethodError {
            input: s.to_owned(),
        };
        if t.len() > buf.len() {
            return Err(err());
        }
        for (dst, &b) in buf.iter_mut().zip(t.as_bytes()) {
            *dst = match b {
                b'_' | b' ' => b'-',
                _ => b.to_ascii_lowercase(),
            };
        }
        let key = &buf[..t.len()];
        Ok(match key {
            b"nn" | b"nearest" | b"nearest-neighbor" | b"nearest-neighbour"
            | b"nearestneighbor" => Method::NearestNeighbor,
            b"ce" | b"cost-evolution" | b"costevolution" => Method::CostEvolution,
            b"jacobian" | b"jac" => Method::Jacobian,
            b"hessian" | b"hess" => Method::Hessian,
            b"bf" | b"barrier" | b"barrier-function" | b"barrierfunction" => {
                Method::BarrierFunction
            }
            b"cbf"
            | b"control-barrier"
            | b"control-barrier-function"
            | b"controlbarrierfunction" => Method::ControlBarrierFunction,
            b"full" | b"full-game" | b"fullgame" => Method::FullGame,
            _ => return Err(err()),
        })
    }
}

impl serde::Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Method {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let s = <std::borrow::Cow<'de, str> as serde::Deserialize>::deserialize(deserializer)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Parameters of the ranking schemes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectionParams {
    /// Collision weight `mu` of eqs. `colcos`/`costevo`.
    pub mu: f64,
    /// Repulsion radius `R` (in `h = ||dp||^2 - R^2`).
    pub radius: f64,
    /// Class-K gain `kappa` of BF/CBF (paper: 5).
    pub kappa: f64,
}

impl SelectionParams {
    /// Weight `mu`, radius `radius` and the paper's `kappa = 5`.
    pub fn new(mu: f64, radius: f64) -> Self {
        Self {
            mu,
            radius,
            kappa: 5.0,
        }
    }

    /// Checks `mu` finite and `>= 0`, `radius` and `kappa` finite and `> 0`.
    pub fn validate(&self) -> Result<(), PlannerError> {
        if !(self.mu.is_finite() && self.mu >= 0.0) {
            return Err(PlannerError::InvalidParameter {
                what: "SelectionParams::mu",
                reason: format!("must be finite and >= 0, got {}", self.mu),
            });
        }
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(PlannerError::InvalidParameter {
                what: "SelectionParams::radius",
                reason: format!("must be finite and > 0, got {}", self.radius),
            });
        }
        if !(self.kappa.is_finite() && self.kappa > 0.0) {
            return Err(PlannerError::InvalidParameter {
                what: "SelectionParams::kappa",
                reason: format!("must be finite and > 0, got {}", self.kappa),
            });
        }
        Ok(())
    }
}

impl Default for SelectionParams {
    /// `mu = 1`, `R = 1`, `kappa = 5` (the paper's `kappa`; `mu` only scales the CE, Jacobian
    /// and Hessian scores and does not change their ranking).
    fn default() -> Self {
        Self::new(1.0, 1.0)
    }
}

/// What the ego knows about one robot (itself or another).
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Robot id.
    pub id: u32,
    /// Latest state (length `n`).
    pub state: &'a [f64],
    /// State one step earlier, if known (cost evolution needs it).
    pub prev_state: Option<&'a [f64]>,
    /// Last applied control (length `m`).
    pub control: &'a [f64],
}

/// One ranked robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ranked {
    /// Robot id.
    pub id: u32,
    /// The scheme's score for it.
    pub score: f64,
}

/// Ranks `others` for `ego` with `method` and writes the `p` most significant into `out`
/// (cleared first), most significant first. `FullGame` returns all of them.
///
/// Writes `min(p, others.len())` entries (all of them for `FullGame`, which ignores `p`),
/// each with its score (see the [module docs](self) for the scores, their direction, the
/// tie-breaking by distance then id, and the finite-difference steps).
///
/// # Errors
///
/// On error `out` is left empty.
/// - [`PlannerError::InvalidParameter`]: invalid `params` (see [`SelectionParams::validate`]),
///   `p == 0` (except for `FullGame`), duplicate ids among `others`, the ego's id among
///   `others`, or a model larger than [`MAX_STATE_DIM`]/[`MAX_CONTROL_DIM`]/[`MAX_POS_DIM`].
/// - [`PlannerError::Dimension`]: a `state`/`prev_state` not of length `state_dim()` or a
///   `control` not of length `control_dim()` (checked for every observation and method).
/// - [`PlannerError::NonFinite`]: NaN or infinity in any of those.
pub fn select<D: Dynamics>(
    method: Method,
    dynamics: &D,
    params: &SelectionParams,
    ego: &Observation<'_>,
    others: &[Observation<'_>],
    p: usize,
    out: &mut Vec<Ranked>,
) -> Result<(), PlannerError> {
    out.clear();
    params.validate()?;
    if p == 0 && method != Method::FullGame {
        return Err(PlannerError::InvalidParameter {
            what: "p",
            reason: "must be >= 1".into(),
        });
    }
    let dims = Dims::of(dynamics)?;
    dims.check(EGO_NAMES, ego)?;
    for o in others {
        dims.check(["others.state", "others.prev_state", "others.control"], o)?;
        if o.id == ego.id {
            return Err(PlannerError::InvalidParameter {
                what: "others",
                reason: format!("contains the ego id {}", ego.id),
            });
        }
    }
    let ctx = Ctx::new(method, dynamics, params, dims, ego);
    let keep = if method == Method::FullGame {
        others.len()
    } else {
        p.min(others.len())
    };
    rank_with_scratch(&ctx, others, keep, out)
}

/// The score of one robot `other` for `ego` under `method` (the value [`select`] reports for
/// it). Validates like [`select`].
pub fn score<D: Dynamics>(
    method: Method,
    dynamics: &D,
    params: &SelectionParams,
    ego: &Observation<'_>,
    other: &Observation<'_>,
) -> Result<f64, PlannerError> {
    params.validate()?;
    let dims = Dims::of(dynamics)?;
    dims.check(EGO_NAMES, ego)?;
    dims.check(["other.state", "other.prev_state", "other.control"], other)?;
    if other.id == ego.id {
        return Err(PlannerError::InvalidParameter {
            what: "other",
            reason: format!("has the ego id {}", ego.id),
        });
    }
    Ok(Ctx::new(method, dynamics, params, dims, ego).pair(other).0)
}

const EGO_NAMES: [&str; 3] = ["ego.state", "ego.prev_state", "ego.control"];

/// Model dimensions, checked against the stack buffers.
#[derive(Debug, Clone, Copy)]
struct Dims {
    n: usize,
    m: usize,
    pd: usize,
}

impl Dims {
    fn of<D: Dynamics>(dynamics: &D) -> Result<Self, PlannerError> {
        let (n, m, pd) = (
            dynamics.state_dim(),
            dynamics.control_dim(),
            dynamics.pos_dim(),
        );
        if n > MAX_STATE_DIM || m > MAX_CONTROL_DIM || pd > MAX_POS_DIM || pd > n || pd == 0 {
            return Err(PlannerError::InvalidParameter {
                what: "dynamics",
                reason: format!(
                    "selection supports 1 <= pos_dim <= min(state_dim, {MAX_POS_DIM}), \
                     state_dim <= {MAX_STATE_DIM}, control_dim <= {MAX_CONTROL_DIM}; \
                     got n = {n}, m = {m}, pos_dim = {pd}"
                ),
            });
        }
        Ok(Self { n, m, pd })
    }

    /// Checks one observation; `names` are the argument names of its state, previous state
    /// and control for the error.
    fn check(&self, names: [&'static str; 3], o: &Observation<'_>) -> Result<(), PlannerError> {
        let [state, prev, control] = names;
        check_len(state, self.n, o.state.len())?;
        check_finite(state, o.state)?;
        check_len(control, self.m, o.control.len())?;
        check_finite(control, o.control)?;
        if let Some(x) = o.prev_state {
            check_len(prev, self.n, x.len())?;
            check_finite(prev, x)?;
        }
        Ok(())
    }
}

type Pos = [f64; MAX_POS_DIM];

/// Everything about the ego a pairwise score needs, computed once per call.
struct Ctx<'a, D> {
    method: Method,
    dynamics: &'a D,
    params: &'a SelectionParams,
    dims: Dims,
    ego: &'a Observation<'a>,
    /// Current position.
    p: Pos,
    /// Previous position (cost evolution).
    prev: Option<Pos>,
    /// Velocity (BF, CBF).
    v: Pos,
    /// Acceleration (CBF).
    a: Pos,
    /// Position after one step under the last control (Jacobian, Hessian).
    next: Pos,
    /// One-step position sensitivities `s_c` (Hessian).
    sens: [f64; MAX_CONTROL_DIM],
}

impl<'a, D: Dynamics> Ctx<'a, D> {
    fn new(
        method: Method,
        dynamics: &'a D,
        params: &'a SelectionParams,
        dims: Dims,
        ego: &'a Observation<'a>,
    ) -> Self {
        let pd = dims.pd;
        let mut c = Self {
            method,
            dynamics,
            params,
            dims,
            ego,
            p: position(pd, ego.state),
            prev: ego.prev_state.map(|x| position(pd, x)),
            v: [0.0; MAX_POS_DIM],
            a: [0.0; MAX_POS_DIM],
            next: [0.0; MAX_POS_DIM],
            sens: [0.0; MAX_CONTROL_DIM],
        };
        match method {
            Method::BarrierFunction => dynamics.velocity(ego.state, &mut c.v[..pd]),
            Method::ControlBarrierFunction => {
                dynamics.velocity(ego.state, &mut c.v[..pd]);
                dynamics.acceleration(ego.state, ego.control, &mut c.a[..pd]);
            }
            Method::Jacobian => c.next = c.propagate(ego.state, ego.control),
            Method::Hessian => {
                c.next = c.propagate(ego.state, ego.control);
                c.sens = c.sensitivities(ego.state, ego.control, &c.next);
            }
            _ => {}
        }
        c
    }

    /// `(score, current distance)` of `other`.
    fn pair(&self, other: &Observation<'_>) -> (f64, f64) {
        let pd = self.dims.pd;
        let q = position(pd, other.state);
        let mut d = [0.0; MAX_POS_DIM];
        sub(pd, &self.p, &q, &mut d);
        let r2 = dot(pd, &d, &d);
        let dist = r2.sqrt();
        let mu = self.params.mu;
        let (radius, kappa) = (self.params.radius, self.params.kappa);
        let score = match self.method {
            Method::NearestNeighbor | Method::FullGame => dist,
            Method::CostEvolution if dist < MIN_DIST => f64::MAX,
            Method::CostEvolution => {
                let now = mu / r2.max(MIN_DIST * MIN_DIST);
                match (self.prev, other.prev_state) {
                    (Some(pi), Some(qx)) => {
                        let qj = position(pd, qx);
                        let mut dp = [0.0; MAX_POS_DIM];
                        sub(pd, &pi, &qj, &mut dp);
                        now - mu / dot(pd, &dp, &dp).max(MIN_DIST * MIN_DIST)
                    }
                    // First step: the previous distance is taken as infinite.
                    _ => now,
                }
            }
            Method::BarrierFunction | Method::ControlBarrierFunction => {
                let mut vj = [0.0; MAX_POS_DIM];
                self.dynamics.velocity(other.state, &mut vj[..pd]);
                let mut dv = [0.0; MAX_POS_DIM];
                sub(pd, &self.v, &vj, &mut dv);
                let h = r2 - radius * radius;
                let hdot = 2.0 * dot(pd, &d, &dv);
                if self.method == Method::BarrierFunction {
                    hdot + kappa * h
                } else {
                    let mut aj = [0.0; MAX_POS_DIM];
                    self.dynamics
                        .acceleration(other.state, other.control, &mut aj[..pd]);
                    let mut da = [0.0; MAX_POS_DIM];
                    sub(pd, &self.a, &aj, &mut da);
                    let hddot = 2.0 * (dot(pd, &dv, &dv) + dot(pd, &d, &da));
                    hddot + 2.0 * kappa * hdot + kappa * kappa * h
                }
            }
            Method::Jacobian => self.jacobian(other),
            Method::Hessian => self.hessian(other),
        };
        (score, dist)
    }

    /// `||dC/du_j||` by central differences.
    fn jacobian(&self, other: &Observation<'_>) -> f64 {
        let (pd, m) = (self.dims.pd, self.dims.m);
        let mu = self.params.mu;
        let Some((r, sens)) = self.apart(other) else {
            return f64::MAX;
        };
        let mut u = [0.0; MAX_CONTROL_DIM];
        u[..m].copy_from_slice(other.control);
        let mut sum = 0.0;
        let g = |q: &Pos| proxy(pd, mu, &self.next, q);
        for (c, &s) in sens[..m].iter().enumerate() {
            let (plus, minus, den) = self.perturbed(other.state, &mut u, c, s, r);
            let jc = (g(&plus) - g(&minus)) / den;
            sum += jc * jc;
        }
        sum.sqrt()
    }

    /// `||d^2 C / du_i du_j||_F` by mixed central second differences.
    fn hessian(&self, other: &Observation<'_>) -> f64 {
        let (pd, m) = (self.dims.pd, self.dims.m);
        let mu = self.params.mu;
        let Some((r, sens_j)) = self.apart(other) else {
            return f64::MAX;
        };
        let mut pi = [[[0.0; MAX_POS_DIM]; 2]; MAX_CONTROL_DIM];
        let mut pj = [[[0.0; MAX_POS_DIM]; 2]; MAX_CONTROL_DIM];
        let mut den_i = [0.0; MAX_CONTROL_DIM];
        let mut den_j = [0.0; MAX_CONTROL_DIM];
        let mut u = [0.0; MAX_CONTROL_DIM];
        u[..m].copy_from_slice(self.ego.control);
        for a in 0..m {
            let (plus, minus, den) = self.perturbed(self.ego.state, &mut u, a, self.sens[a], r);
            pi[a] = [plus, minus];
            den_i[a] = den;
        }
        u[..m].copy_from_slice(other.control);
        for b in 0..m {
            let (plus, minus, den) = self.perturbed(other.state, &mut u, b, sens_j[b], r);
            pj[b] = [plus, minus];
            den_j[b] = den;
        }
        let mut sum = 0.0;
        for a in 0..m {
            let [ip, im] = &pi[a];
            for b in 0..m {
                let [jp, jm] = &pj[b];
                let num = proxy(pd, mu, ip, jp) - proxy(pd, mu, ip, jm) - proxy(pd, mu, im, jp)
                    + proxy(pd, mu, im, jm);
                let hab = num / (den_i[a] * den_j[b]);
                sum += hab * hab;
            }
        }
        sum.sqrt()
    }

    /// The distance `r` between the ego's and `other`'s next positions, and the sensitivities
    /// of `other`'s next position to its controls; `None` when `r < MIN_DIST` (the caller's
    /// score is then `f64::MAX`).
    fn apart(&self, other: &Observation<'_>) -> Option<(f64, [f64; MAX_CONTROL_DIM])> {
        let next_j = self.propagate(other.state, other.control);
        let r = distance(self.dims.pd, &self.next, &next_j);
        if r < MIN_DIST {
            return None;
        }
        Some((r, self.sensitivities(other.state, other.control, &next_j)))
    }

    /// Positions after one step from `x` with `u[c]` raised and lowered by the adapted step,
    /// and the exact difference `(u_c + h) - (u_c - h)` of the perturbed controls. Restores
    /// `u[c]`.
    fn perturbed(
        &self,
        x: &[f64],
        u: &mut [f64; MAX_CONTROL_DIM],
        c: usize,
        sens: f64,
        r: f64,
    ) -> (Pos, Pos, f64) {
        let m = self.dims.m;
        let uc = u[c];
        let rel = if self.method == Method::Hessian {
            FD_REL_HESSIAN
        } else {
            FD_REL_JACOBIAN
        };
        let h = fd_step(uc, sens, r, rel);
        let (up, um) = (uc + h, uc - h);
        u[c] = up;
        let plus = self.propagate(x, &u[..m]);
        u[c] = um;
        let minus = self.propagate(x, &u[..m]);
        u[c] = uc;
        (plus, minus, up - um)
    }

    /// Position after one step of the dynamics.
    fn propagate(&self, x: &[f64], u: &[f64]) -> Pos {
        let n = self.dims.n;
        let mut next = [0.0; MAX_STATE_DIM];
        self.dynamics.step(x, u, &mut next[..n]);
        position(self.dims.pd, &next[..n])
    }

    /// One-step position sensitivities `s_c = ||P(u + h0 e_c) - P(u)|| / h0`.
    fn sensitivities(&self, x: &[f64], u: &[f64], nominal: &Pos) -> [f64; MAX_CONTROL_DIM] {
        let (pd, m) = (self.dims.pd, self.dims.m);
        let mut s = [0.0; MAX_CONTROL_DIM];
        let mut w = [0.0; MAX_CONTROL_DIM];
        w[..m].copy_from_slice(u);
        for c in 0..m {
            let uc = w[c];
            let up = uc + FD_BASE * uc.abs().max(1.0);
            w[c] = up;
            let q = self.propagate(x, &w[..m]);
            w[c] = uc;
            s[c] = distance(pd, &q, nominal) / (up - uc);
        }
        s
    }
}

/// Finite-difference step for control value `u` with one-step position sensitivity `sens`
/// at propagated distance `r`, aiming at a position displacement `rel * r` (see the module
/// docs).
fn fd_step(u: f64, sens: f64, r: f64, rel: f64) -> f64 {
    let h0 = FD_BASE * u.abs().max(1.0);
    if sens > 0.0 && sens.is_finite() {
        let h = rel * r / sens;
        if h.is_finite() {
            return h.clamp(h0 * FD_MIN, h0 * FD_MAX);
        }
    }
    h0
}

/// The pairwise collision-cost proxy `mu / ||p - q||^2` (eq. `colcos`), distance clamped.
fn proxy(pd: usize, mu: f64, p: &Pos, q: &Pos) -> f64 {
    let mut d = [0.0; MAX_POS_DIM];
    sub(pd, p, q, &mut d);
    mu / dot(pd, &d, &d).max(MIN_DIST * MIN_DIST)
}

fn position(pd: usize, x: &[f64]) -> Pos {
    let mut p = [0.0; MAX_POS_DIM];
    p[..pd].copy_from_slice(&x[..pd]);
    p
}

fn sub(pd: usize, a: &Pos, b: &Pos, out: &mut Pos) {
    for k in 0..pd {
        out[k] = a[k] - b[k];
    }
}

fn dot(pd: usize, a: &Pos, b: &Pos) -> f64 {
    (0..pd).map(|k| a[k] * b[k]).sum()
}

fn distance(pd: usize, a: &Pos, b: &Pos) -> f64 {
    let mut d = [0.0; MAX_POS_DIM];
    sub(pd, a, b, &mut d);
    dot(pd, &d, &d).sqrt()
}

/// One candidate during ranking.
#[derive(Debug, Clone, Copy)]
struct Entry {
    /// Sort key, smaller = more significant (`-score` for larger-first methods).
    key: f64,
    dist: f64,
    id: u32,
    score: f64,
}

/// The total order of significance: key, then distance, then id.
fn significance(a: &Entry, b: &Entry) -> Ordering {
    a.key
        .total_cmp(&b.key)
        .then(a.dist.total_cmp(&b.dist))
        .then(a.id.cmp(&b.id))
}

fn rank<D: Dynamics>(
    ctx: &Ctx<'_, D>,
    others: &[Observation<'_>],
    keep: usize,
    buf: &mut Vec<Entry>,
    out: &mut Vec<Ranked>,
) -> Result<(), PlannerError> {
    let higher = ctx.method.higher_is_more_significant();
    buf.clear();
    buf.reserve(others.len());
    for o in others {
        let (score, dist) = ctx.pair(o);
        // `+ 0.0` maps -0.0 to +0.0 so that equal scores tie under `total_cmp`.
        let mut key = if higher { -score } else { score } + 0.0;
        if key.is_nan() {
            key = f64::INFINITY;
        }
        buf.push(Entry {
            key,
            dist,
            id: o.id,
            score,
        });
    }
    buf.sort_unstable_by_key(|e| e.id);
    if let Some(w) = buf.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(PlannerError::InvalidParameter {
            what: "others",
            reason: format!("duplicate robot id {}", w[0].id),
        });
    }
    if keep == 0 {
        return Ok(());
    }
    if keep < buf.len() {
        buf.select_nth_unstable_by(keep - 1, significance);
    }
    let top = &mut buf[..keep];
    top.sort_unstable_by(significance);
    out.extend(top.iter().map(|e| Ranked {
        id: e.id,
        score: e.score,
    }));
    Ok(())
}

thread_local! {
    /// Reused ranking buffer, so that `select` does not allocate in steady state.
    static SCRATCH: RefCell<Vec<Entry>> = const { RefCell::new(Vec::new()) };
}

/// Ranks with the thread's reusable buffer, or a fresh one if it is unavailable (re-entrant
/// use from inside a `Dynamics` implementation, or thread teardown).
fn rank_with_scratch<D: Dynamics>(
    ctx: &Ctx<'_, D>,
    others: &[Observation<'_>],
    keep: usize,
    out: &mut Vec<Ranked>,
) -> Result<(), PlannerError> {
    let res = SCRATCH.try_with(|cell| match cell.try_borrow_mut() {
        Ok(mut buf) => rank(ctx, others, keep, &mut buf, out),
        Err(_) => rank(ctx, others, keep, &mut Vec::new(), out),
    });
    match res {
        Ok(r) => r,
        Err(_) => rank(ctx, others, keep, &mut Vec::new(), out),
    }
}
