//! The filter's conic program in Clarabel's form `min 1/2 z'Pz + c'z`, `Az + s = b`,
//! `s in K`, over `z = (u_x, u_y, q, x_1, r_1, ..., x_K, r_K)`, `w = v + u dt`:
//!
//! - nonnegative cone: the box `+-u_c <= bound`; `q <= v_max^2` (the speed limit, with the
//!   cone below); per pair `x_k >= -m_k'w`, `x_k >= 0` (so `x_k >= (-m_k'w)_+`),
//!   `x_k <= v_max`, `r_k <= v_max^2`, and the row with `Phi` replaced by its convex bound:
//!   `r_k / (4 alpha c) + c q / (4 alpha) + x_k dt/2 - (dt^2/2) m_k'u <= rhs_k` while the
//!   brake closes in, `x_k (v_max / (2 alpha) + dt/2) - (dt^2/2) m_k'u <= rhs_k` otherwise;
//! - `q >= |w|^2`: `(q + 1, 2 w, q - 1)` in a second-order cone of dimension 4;
//! - `r_k >= x_k^2`: `(r_k + 1, 2 x_k, r_k - 1)` in one of dimension 3.
//!
//! Every row is monotone in the auxiliary variables, so the projection on `u` is the set of
//! controls that meet the bounded rows, a convex subset of the exact rows' set that contains
//! the brake (both bounds are tight there). The upper bounds on `x_k`, `r_k`, `q` cut nothing
//! off (the speed limit implies them) and keep the interior-point iterates bounded.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT, SolverStatus,
};

use super::FilterParams;
use super::barrier::{Bound, PairRow, Robot};

/// Column of `q`; the pair variables follow from column 3.
const Q: usize = 2;

/// Sparse rows of `A` and the entries of `b`, built in cone order.
struct Rows {
    triplets: Vec<(usize, usize, f64)>,
    b: Vec<f64>,
}

impl Rows {
    fn push(&mut self, entries: &[(usize, f64)], b: f64) {
        let r = self.b.len();
        self.triplets.extend(
            entries
                .iter()
                .filter(|e| e.1 != 0.0)
                .map(|&(c, v)| (r, c, v)),
        );
        self.b.push(b);
    }
}

/// Solves the program; `None` when Clarabel has no finite candidate (the brake is then the
/// answer).
pub(super) fn solve(
    ego: &Robot,
    rows: &[PairRow],
    params: &FilterParams,
    dt: f64,
    settings: &DefaultSettings<f64>,
    u_des: &[f64],
) -> Option<[f64; 2]> {
    let nv = 3 + 2 * rows.len();
    let mut a = Rows {
        triplets: Vec::with_capacity(8 + 12 * rows.len()),
        b: Vec::with_capacity(9 + 8 * rows.len()),
    };
    let linear = linear_rows(&mut a, ego, rows, params, dt);
    // (q + 1, 2 w, q - 1): s = b - A z.
    a.push(&[(Q, -1.0)], 1.0);
    a.push(&[(0, -2.0 * dt)], 2.0 * ego.v[0]);
    a.push(&[(1, -2.0 * dt)], 2.0 * ego.v[1]);
    a.push(&[(Q, -1.0)], -1.0);
    for k in 0..rows.len() {
        let (x, r) = (3 + 2 * k, 4 + 2 * k);
        a.push(&[(r, -1.0)], 1.0);
        a.push(&[(x, -2.0)], 0.0);
        a.push(&[(r, -1.0)], -1.0);
    }
    let mut cones = vec![NonnegativeConeT(linear), SecondOrderConeT(4)];
    cones.extend(std::iter::repeat_n(SecondOrderConeT(3), rows.len()));

    let p = CscMatrix::new(
        nv,
        nv,
        std::iter::once(0)
            .chain((1..=nv).map(|c| c.min(2)))
            .collect(),
        vec![0, 1],
        vec![1.0, 1.0],
    );
    let mut q = vec![0.0; nv];
    q[0] = -u_des[0];
    q[1] = -u_des[1];
    let a_csc = to_csc(a.b.len(), nv, &mut a.triplets);
    let mut solver = DefaultSolver::new(&p, &q, &a_csc, &a.b, &cones, settings.clone()).ok()?;
    solver.solve();
    // Any finite answer is a candidate: the caller checks it against the exact rows and pulls
    // it toward the brake until it meets them. Near-degenerate sets (a robot almost at rest
    // against a nearly tight row) end `InsufficientProgress` a few 1e-5 from the optimum.
    let x = &solver.solution.x;
    let usable = !matches!(
        solver.solution.status,
        SolverStatus::PrimalInfeasible | SolverStatus::DualInfeasible | SolverStatus::Unsolved
    );
    (usable && x[..2].iter().all(|v| v.is_finite())).then(|| [x[0], x[1]])
}

/// The nonnegative-cone rows; returns their number.
fn linear_rows(
    a: &mut Rows,
    ego: &Robot,
    rows: &[PairRow],
    params: &FilterParams,
    dt: f64,
) -> usize {
    let (lo, hi) = &params.control_bounds;
    let (alpha, vmax) = (params.braking(), params.speed_limit);
    let half = 0.5 * dt * dt;
    for c in 0..2 {
        a.push(&[(c, 1.0)], hi[c]);
        a.push(&[(c, -1.0)], -lo[c]);
    }
    a.push(&[(Q, 1.0)], vmax * vmax);
    for (k, row) in rows.iter().enumerate() {
        let (x, r) = (3 + 2 * k, 4 + 2 * k);
        let m = row.m;
        // -m'(v + u dt) - x <= 0.
        a.push(
            &[(0, -dt * m[0]), (1, -dt * m[1]), (x, -1.0)],
            m[0] * ego.v[0] + m[1] * ego.v[1],
        );
        a.push(&[(x, -1.0)], 0.0);
        a.push(&[(x, 1.0)], vmax);
        a.push(&[(r, 1.0)], vmax * vmax);
        let slope = [(0, -half * m[0]), (1, -half * m[1])];
        match row.bound {
            Bound::Closing(c) => a.push(
                &[
                    slope[0],
                    slope[1],
                    (Q, c / (4.0 * alpha)),
                    (x, 0.5 * dt),
                    (r, 1.0 / (4.0 * alpha * c)),
                ],
                row.rhs,
            ),
            Bound::Opening => a.push(
                &[slope[0], slope[1], (x, vmax / (2.0 * alpha) + 0.5 * dt)],
                row.rhs,
            ),
        }
    }
    a.b.len()
}

/// Column-compressed form of `(row, col, value)` triplets (sorted here by column, then row).
fn to_csc(nrows: usize, ncols: usize, triplets: &mut [(usize, usize, f64)]) -> CscMatrix<f64> {
    triplets.sort_unstable_by_key(|&(r, c, _)| (c, r));
    let mut colptr = vec![0; ncols + 1];
    for &(_, c, _) in triplets.iter() {
        colptr[c + 1] += 1;
    }
    for c in 0..ncols {
        colptr[c + 1] += colptr[c];
    }
    let rowval = triplets.iter().map(|t| t.0).collect();
    let nzval = triplets.iter().map(|t| t.2).collect();
    CscMatrix::new(nrows, ncols, colptr, rowval, nzval)
}
