//! Evaluation of a primal point: rollout, Jacobians, costates, the stacked first-order
//! conditions `G` and the potential `Phi`.

use super::al::{Multipliers, al_penalty};
use super::geometry::speed2;
use super::{Point, Problem};
use crate::dynamics::Dynamics;
use crate::game::{
    MIN_DIST, collision_derivatives, collision_penalty, obstacle_derivatives, obstacle_penalty,
    rollout,
};

/// Rolls out `pt.u` and evaluates the potential and, with `derivatives`, the Jacobians
/// (nonlinear dynamics), costates and the stacked first-order conditions `G` with their norms.
/// Without `derivatives` (the cheap test of a line-search trial) the norms are set to NaN.
#[allow(clippy::too_many_arguments)]
pub(super) fn evaluate<D: Dynamics>(
    dynamics: &D,
    problem: &Problem<'_>,
    fixed: &[bool],
    al: &Multipliers,
    t: usize,
    pt: &mut Point,
    stage_grad: &mut [f64],
    derivatives: bool,
) {
    let np = problem.costs.len();
    rollout(dynamics, np, t, problem.x0, &pt.u, &mut pt.x);
    if derivatives && !dynamics.is_linear() {
        linearize(dynamics, np, t, pt);
    }
    let game = Game {
        dynamics,
        problem,
        al,
        t,
    };
    // Stage-cost gradients with respect to each player's own state, and the potential.
    let mut sums = StageSums {
        grad: stage_grad,
        potential: 0.0,
    };
    for k in 1..=t {
        game.own_stage_terms(k, &pt.x, &mut sums);
        game.pair_stage_terms(k, &pt.x, &mut sums);
    }
    let (stage_grad, mut potential) = (sums.grad, sums.potential);
    // Costates and first-order conditions.
    let mut norms = Norms {
        norm2: 0.0,
        norm_inf: 0.0,
        scale: 0.0,
    };
    for i in 0..np {
        if !derivatives {
            if !fixed[i] {
                control_potentials(&game, i, &pt.u, &mut potential);
            }
            continue;
        }
        costates(&game, pt, stage_grad, i);
        first_order_conditions(&game, fixed, i, pt, &mut potential, &mut norms);
    }
    pt.potential = potential;
    if !derivatives {
        pt.norm2 = f64::NAN;
        pt.norm_inf = f64::NAN;
        return;
    }
    pt.norm2 = norms.norm2.sqrt();
    pt.scale = norms.scale;
    pt.norm_inf = if norms.norm2.is_finite() {
        norms.norm_inf
    } else {
        f64::INFINITY
    };
}

/// What every step of an evaluation reads: the model, the game, the multipliers, the horizon.
struct Game<'a, 'p, D> {
    dynamics: &'a D,
    problem: &'a Problem<'p>,
    al: &'a Multipliers,
    t: usize,
}

/// What the stage terms accumulate over the steps: the gradients of the stage costs with
/// respect to each player's own state, and the potential.
struct StageSums<'g> {
    grad: &'g mut [f64],
    potential: f64,
}

impl<D: Dynamics> Game<'_, '_, D> {
    /// Step `k`'s terms of each player's own: tracking, and the speed limit's `psi`. Writes the
    /// gradients with respect to the own state into `stage_grad`.
    #[inline]
    fn own_stage_terms(&self, k: usize, x: &[f64], out: &mut StageSums<'_>) {
        let (dynamics, problem, al, t) = (self.dynamics, self.problem, self.al, self.t);
        let (stage_grad, potential) = (&mut *out.grad, &mut out.potential);
        let n = dynamics.state_dim();
        let (vo, vl) = dynamics.speed_coords();
        let np = problem.costs.len();
        let params = problem.params;
        for i in 0..np {
            let c = &problem.costs[i];
            let w = if k == t { &c.qf } else { &c.q };
            let base = (i * (t + 1) + k) * n;
            for s in 0..n {
                let e = x[base + s] - c.goal[s];
                stage_grad[base + s] = 2.0 * w[s] * e;
                *potential += w[s] * e * e;
            }
            if let Some(vmax) = params.speed_limit {
                // psi(c), c = ||v||^2 - v_max^2: gradient psi'(c) 2 v on the velocity.
                let vb = base + vo;
                let v2 = speed2(x, i, k, t, n, vo, vl);
                let nu = al.speed[(k - 1) * np + i];
                let lin = nu + al.rho * (v2 - vmax * vmax);
                *potential += al_penalty(nu, lin, al.rho);
                if lin > 0.0 {
                    for a in 0..vl {
                        stage_grad[vb + a] += 2.0 * lin * x[vb + a];
                    }
                }
            }
        }
        if !params.obstacles.list.is_empty() {
            for i in 0..np {
                self.obstacle_terms(i, k, x, out);
            }
        }
    }

    /// Player `i`'s obstacle terms at step `k` (own terms: its position alone): the penalty
    /// `mu_o/2 max(0, R_o - d)^2` and the clearance's `psi(clearance - d)`.
    #[inline]
    fn obstacle_terms(&self, i: usize, k: usize, x: &[f64], out: &mut StageSums<'_>) {
        let (dynamics, problem, al, t) = (self.dynamics, self.problem, self.al, self.t);
        let n = dynamics.state_dim();
        let pd = dynamics.pos_dim();
        let np = problem.costs.len();
        let obs = &problem.params.obstacles;
        let base = (i * (t + 1) + k) * n;
        let mut grad = [0.0; 3];
        let mut h = [0.0; 9];
        for (o, shape) in obs.list.iter().enumerate() {
            let prox = shape.proximity(&x[base..base + pd]);
            out.potential += obstacle_penalty(obs.mu, obs.radius, prox.distance);
            if obstacle_derivatives(obs.mu, obs.radius, &prox, pd, &mut grad, &mut h, false) {
                for a in 0..pd {
                    out.grad[base + a] += grad[a];
                }
            }
            if let Some(clear) = obs.clearance {
                let nu = al.obstacle[((k - 1) * np + i) * obs.list.len() + o];
                let lin = nu + al.rho * (clear - prox.distance);
                out.potential += al_penalty(nu, lin, al.rho);
                if lin > 0.0 {
                    for a in 0..pd {
                        out.grad[base + a] -= lin * prox.normal[a];
                    }
                }
            }
        }
    }

    /// Step `k`'s pairwise terms: the collision penalty of eq. `costex` and the minimum
    /// separation's `psi`, added to both players' gradients (opposite signs: `d = p_i - p_j`).
    #[inline]
    fn pair_stage_terms(&self, k: usize, x: &[f64], out: &mut StageSums<'_>) {
        let (dynamics, problem, al, t) = (self.dynamics, self.problem, self.al, self.t);
        let (stage_grad, potential) = (&mut *out.grad, &mut out.potential);
        let n = dynamics.state_dim();
        let pd = dynamics.pos_dim();
        let np = problem.costs.len();
        let params = problem.params;
        let pairs = np * (np.max(1) - 1) / 2;
        let mut dvec = [0.0; 3];
        let mut grad = [0.0; 3];
        let mut h = [0.0; 9];
        let mut pair = 0;
        for i in 0..np {
            for j in i + 1..np {
                let bi = (i * (t + 1) + k) * n;
                let bj = (j * (t + 1) + k) * n;
                for a in 0..pd {
                    dvec[a] = x[bi + a] - x[bj + a];
                }
                *potential += collision_penalty(params.mu, params.radius, &dvec[..pd]);
                if collision_derivatives(
                    params.mu,
                    params.radius,
                    &dvec[..pd],
                    &mut grad,
                    &mut h,
                    false,
                ) {
                    for a in 0..pd {
                        stage_grad[bi + a] += grad[a];
                        stage_grad[bj + a] -= grad[a];
                    }
                }
                if let Some(rmin) = params.min_separation {
                    let d2: f64 = dvec[..pd]
                        .iter()
                        .map(|v| v * v)
                        .sum::<f64>()
                        .max(MIN_DIST * MIN_DIST);
                    let nu = al.sep[(k - 1) * pairs + pair];
                    let lin = nu + al.rho * (rmin * rmin - d2);
                    *potential += al_penalty(nu, lin, al.rho);
                    if lin > 0.0 {
                        for a in 0..pd {
                            stage_grad[bi + a] += -2.0 * lin * dvec[a];
                            stage_grad[bj + a] -= -2.0 * lin * dvec[a];
                        }
                    }
                }
                pair += 1;
            }
        }
    }
}

/// Running sums of the first-order conditions: `||G||_2^2`, `||G||_inf` and the scale of the
/// relative stop ([`Point::scale`]).
struct Norms {
    norm2: f64,
    norm_inf: f64,
    scale: f64,
}

/// The Jacobians `A_{i,k}`, `B_{i,k}` of nonlinear dynamics along the rolled-out trajectory.
#[inline]
fn linearize<D: Dynamics>(dynamics: &D, np: usize, t: usize, pt: &mut Point) {
    let n = dynamics.state_dim();
    let m = dynamics.control_dim();
    for i in 0..np {
        for k in 0..t {
            let x = &pt.x[(i * (t + 1) + k) * n..][..n];
            let u = &pt.u[(i * t + k) * m..][..m];
            let ik = i * t + k;
            dynamics.jacobians(x, u, &mut pt.a[ik], &mut pt.b[ik]);
        }
    }
}

/// Player `i`'s control terms of the potential alone (no derivatives: a line-search trial).
#[inline]
fn control_potentials<D: Dynamics>(
    game: &Game<'_, '_, D>,
    i: usize,
    u: &[f64],
    potential: &mut f64,
) {
    let (problem, al, t) = (game.problem, game.al, game.t);
    // The model's (often constant) control dimension, not `r.len()`: the inner loops unroll.
    let m = game.dynamics.control_dim();
    let cost = &problem.costs[i];
    for k in 0..t {
        for c in 0..m {
            let idx = (i * t + k) * m + c;
            *potential += control_potential(cost.r[c], problem.params, al, idx, c, u[idx]);
        }
    }
}

/// Player `i`'s costates, backward: `lambda_T = grad l_T`, `lambda_k = grad l_k + A'
/// lambda_{k+1}`.
#[inline]
fn costates<D: Dynamics>(game: &Game<'_, '_, D>, pt: &mut Point, stage_grad: &[f64], i: usize) {
    // The model's state dimension (a constant for a concrete model: the products unroll).
    let n = game.dynamics.state_dim();
    let (linear, t) = (game.dynamics.is_linear(), game.t);
    let lb = |k: usize| (i * (t + 1) + k) * n;
    pt.lam[lb(t)..lb(t) + n].copy_from_slice(&stage_grad[lb(t)..lb(t) + n]);
    for k in (1..t).rev() {
        let a = pt.a[if linear { 0 } else { i * t + k }].as_slice();
        // lambda_k = grad + A' lambda_{k+1}: row r of A' is column r of A (contiguous).
        let (head, tail) = pt.lam.split_at_mut(lb(k + 1));
        let next = &tail[..n];
        for ((l, g), acol) in head[lb(k)..]
            .iter_mut()
            .zip(&stage_grad[lb(k)..lb(k) + n])
            .zip(a.chunks_exact(n))
        {
            *l = g + acol.iter().zip(next).map(|(x, y)| x * y).sum::<f64>();
        }
    }
}

/// Player `i`'s first-order conditions `G_{i,k} = 2 R_i u + B' lambda_{k+1}` (+ control-bound
/// terms) into `pt.g`, its control terms of the potential, and the running norms. A fixed
/// player's conditions are zero (and its controls are not part of the potential).
#[inline]
fn first_order_conditions<D: Dynamics>(
    game: &Game<'_, '_, D>,
    fixed: &[bool],
    i: usize,
    pt: &mut Point,
    potential: &mut f64,
    norms: &mut Norms,
) {
    let (problem, al, t) = (game.problem, game.al, game.t);
    let n = game.dynamics.state_dim();
    let linear = game.dynamics.is_linear();
    let lb = |k: usize| (i * (t + 1) + k) * n;
    let cost = &problem.costs[i];
    let m = game.dynamics.control_dim();
    let params = problem.params;
    for k in 0..t {
        let b = &pt.b[if linear { 0 } else { i * t + k }];
        for c in 0..m {
            let idx = (i * t + k) * m + c;
            if fixed[i] {
                pt.g[idx] = 0.0;
                continue;
            }
            let u = pt.u[idx];
            *potential += control_potential(cost.r[c], params, al, idx, c, u);
            let bcol = &b.as_slice()[c * n..(c + 1) * n];
            let next = &pt.lam[lb(k + 1)..lb(k + 1) + n];
            let own = 2.0 * cost.r[c] * u;
            let coupled = bcol.iter().zip(next).map(|(x, y)| x * y).sum::<f64>();
            norms.scale = norms.scale.max(own.abs()).max(coupled.abs());
            let mut g = own + coupled;
            if let Some((lo, hi)) = &params.control_bounds {
                g += (al.upper[idx] + al.rho * (u - hi[c])).max(0.0);
                g -= (al.lower[idx] + al.rho * (lo[c] - u)).max(0.0);
            }
            pt.g[idx] = g;
            norms.norm2 += g * g;
            norms.norm_inf = norms.norm_inf.max(g.abs());
        }
    }
}

/// One control's share of the potential: `r u^2` plus its control-bound terms.
fn control_potential(
    r: f64,
    params: &crate::game::GameParams,
    al: &Multipliers,
    idx: usize,
    c: usize,
    u: f64,
) -> f64 {
    let mut v = r * u * u;
    if let Some((lo, hi)) = &params.control_bounds {
        v += al_penalty(al.upper[idx], al.upper[idx] + al.rho * (u - hi[c]), al.rho);
        v += al_penalty(al.lower[idx], al.lower[idx] + al.rho * (lo[c] - u), al.rho);
    }
    v
}
