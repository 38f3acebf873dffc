//! The augmented Lagrangian of the hard constraints (control bounds, minimum separation,
//! speed limit, obstacle clearance `c = clearance - d_o(p) <= 0`):
//! `psi(c) = (max(0, nu + rho c)^2 - nu^2) / (2 rho)` in every involved player's cost, with the
//! outer updates `nu <- max(0, nu + rho c)`, `rho <- growth * rho`.

use super::geometry::{dist, speed2};
use super::{Problem, Solver};
use crate::dynamics::Dynamics;

/// Augmented-Lagrangian state.
#[derive(Debug, Clone)]
pub(super) struct Multipliers {
    /// Control bounds: `[(i*T + k)*m + c]` for the upper and lower bound.
    pub(super) upper: Vec<f64>,
    pub(super) lower: Vec<f64>,
    /// Minimum separation: `[(k - 1) * pairs + pair]` for `k in 1..=T`.
    pub(super) sep: Vec<f64>,
    /// Speed limit `||v||^2 - v_max^2 <= 0`: `[(k - 1) * players + i]` for `k in 1..=T`.
    pub(super) speed: Vec<f64>,
    /// Obstacle clearance: `[((k - 1) * players + i) * obstacles + o]` for `k in 1..=T`
    /// (sized by each solve to its game's obstacle count).
    pub(super) obstacle: Vec<f64>,
    pub(super) rho: f64,
}

impl Multipliers {
    /// Zero multipliers and penalty for `n_players` players, horizon `t`, `m` controls.
    pub(super) fn zeros(n_players: usize, t: usize, m: usize) -> Self {
        let pairs = n_players * (n_players - 1) / 2;
        Multipliers {
            upper: vec![0.0; n_players * t * m],
            lower: vec![0.0; n_players * t * m],
            sep: vec![0.0; t * pairs],
            speed: vec![0.0; t * n_players],
            obstacle: Vec::new(),
            rho: 0.0,
        }
    }
}

impl<D: Dynamics> Solver<D> {
    pub(super) fn violation(&self, problem: &Problem<'_>) -> f64 {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        let pd = self.dynamics.pos_dim();
        let mut worst = 0.0_f64;
        if let Some((lo, hi)) = &problem.params.control_bounds {
            for i in 0..np {
                for k in 0..t {
                    for c in 0..m {
                        let u = self.cur.u[(i * t + k) * m + c];
                        worst = worst.max(u - hi[c]).max(lo[c] - u);
                    }
                }
            }
        }
        if let Some(rmin) = problem.params.min_separation {
            for k in 1..=t {
                for i in 0..np {
                    for j in i + 1..np {
                        let d = dist(&self.cur.x, i, j, k, t, n, pd);
                        worst = worst.max(rmin - d);
                    }
                }
            }
        }
        if let Some(vmax) = problem.params.speed_limit {
            let (vo, vl) = self.dynamics.speed_coords();
            for k in 1..=t {
                for i in 0..np {
                    let v = speed2(&self.cur.x, i, k, t, n, vo, vl).sqrt();
                    worst = worst.max(v - vmax);
                }
            }
        }
        if let Some(clear) = problem.params.obstacles.clearance {
            let obs = &problem.params.obstacles.list;
            for k in 1..=t {
                for i in 0..np {
                    let p = &self.cur.x[(i * (t + 1) + k) * n..][..pd];
                    for o in obs {
                        worst = worst.max(clear - o.distance(p));
                    }
                }
            }
        }
        worst
    }

    pub(super) fn update_multipliers(&mut self, problem: &Problem<'_>) {
        let (np, t, n, m) = (self.n_players, self.horizon, self.n, self.m);
        let pd = self.dynamics.pos_dim();
        let rho = self.al.rho;
        if let Some((lo, hi)) = &problem.params.control_bounds {
            for i in 0..np {
                for k in 0..t {
                    for c in 0..m {
                        let idx = (i * t + k) * m + c;
                        let u = self.cur.u[idx];
                        self.al.upper[idx] = (self.al.upper[idx] + rho * (u - hi[c])).max(0.0);
                        self.al.lower[idx] = (self.al.lower[idx] + rho * (lo[c] - u)).max(0.0);
                    }
                }
            }
        }
        if let Some(rmin) = problem.params.min_separation {
            let pairs = np * (np - 1) / 2;
            for k in 1..=t {
                let mut pair = 0;
                for i in 0..np {
                    for j in i + 1..np {
                        let d = dist(&self.cur.x, i, j, k, t, n, pd);
                        let c = rmin * rmin - d * d;
                        let idx = (k - 1) * pairs + pair;
                        self.al.sep[idx] = (self.al.sep[idx] + rho * c).max(0.0);
                        pair += 1;
                    }
                }
            }
        }
        if let Some(vmax) = problem.params.speed_limit {
            let (vo, vl) = self.dynamics.speed_coords();
            for k in 1..=t {
                for i in 0..np {
                    let c = speed2(&self.cur.x, i, k, t, n, vo, vl) - vmax * vmax;
                    let idx = (k - 1) * np + i;
                    self.al.speed[idx] = (self.al.speed[idx] + rho * c).max(0.0);
                }
            }
        }
        if let Some(clear) = problem.params.obstacles.clearance {
            let obs = &problem.params.obstacles.list;
            for k in 1..=t {
                for i in 0..np {
                    let p = &self.cur.x[(i * (t + 1) + k) * n..][..pd];
                    for (o, shape) in obs.iter().enumerate() {
                        let idx = ((k - 1) * np + i) * obs.len() + o;
                        let c = clear - shape.distance(p);
                        self.al.obstacle[idx] = (self.al.obstacle[idx] + rho * c).max(0.0);
                    }
                }
            }
        }
        self.al.rho = (rho * self.settings.penalty_growth).min(self.settings.penalty_max);
    }
}

/// Augmented-Lagrangian term `psi = (max(0, nu + rho c)^2 - nu^2) / (2 rho)` given
/// `lin = nu + rho c`.
pub(super) fn al_penalty(nu: f64, lin: f64, rho: f64) -> f64 {
    if rho <= 0.0 {
        return 0.0;
    }
    let l = lin.max(0.0);
    (l * l - nu * nu) / (2.0 * rho)
}
