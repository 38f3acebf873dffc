//! Small dense linear algebra on nalgebra matrices, allocation-free (the solver's hot path).
//!
//! nalgebra's `LU` takes its matrix by value; the solver factors one matrix per stage per
//! Newton iteration, so an in-place factorization into a workspace matrix avoids an
//! allocation per stage.

use nalgebra::{DMatrix, DVector};

/// The matrix was numerically singular (a pivot below the threshold).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Singular;

/// LU factorization with partial pivoting, in place: on return `a` holds `L` (unit lower,
/// below the diagonal) and `U` (on and above), and `piv[k]` the row swapped with row `k`.
pub fn lu_factor(a: &mut DMatrix<f64>, piv: &mut [usize]) -> Result<(), Singular> {
    let n = a.nrows();
    debug_assert_eq!(a.ncols(), n);
    let scale = a
        .iter()
        .fold(0.0_f64, |s, v| s.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    let tiny = scale * 1e-14;
    for k in 0..n {
        let mut p = k;
        let mut best = a[(k, k)].abs();
        for r in k + 1..n {
            let v = a[(r, k)].abs();
            if v > best {
                best = v;
                p = r;
            }
        }
        // Also catches NaN pivots.
        if best.is_nan() || best <= tiny {
            return Err(Singular);
        }
        piv[k] = p;
        if p != k {
            a.swap_rows(k, p);
        }
        let inv = 1.0 / a[(k, k)];
        for r in k + 1..n {
            a[(r, k)] *= inv;
        }
        // Column-major: update column by column so the inner loop is contiguous.
        for c in k + 1..n {
            let f = a[(k, c)];
            if f != 0.0 {
                for r in k + 1..n {
                    let l = a[(r, k)];
                    a[(r, c)] -= l * f;
                }
            }
        }
    }
    Ok(())
}

/// Solves `A X = B` in place (`b` becomes `X`) with the factors from [`lu_factor`].
pub fn lu_solve(lu: &DMatrix<f64>, piv: &[usize], b: &mut DMatrix<f64>) {
    let n = lu.nrows();
    for k in 0..n {
        if piv[k] != k {
            b.swap_rows(k, piv[k]);
        }
    }
    let f = lu.as_slice();
    for col in b.as_mut_slice().chunks_exact_mut(n) {
        for k in 0..n {
            let v = col[k];
            if v != 0.0 {
                let lk = &f[k * n..(k + 1) * n];
                for r in k + 1..n {
                    col[r] -= lk[r] * v;
                }
            }
        }
        for k in (0..n).rev() {
            let lk = &f[k * n..(k + 1) * n];
            let v = col[k] / lk[k];
            col[k] = v;
            if v != 0.0 {
                for r in 0..k {
                    col[r] -= lk[r] * v;
                }
            }
        }
    }
}

/// `out[:, oc..oc + b.ncols()] = x[:, xc..xc + b.nrows()] b` for a small block `b`.
///
/// The Newton step multiplies the joint matrices by the robots' Jacobians block by block;
/// nalgebra sends products of dynamically sized views to a packing GEMM, which costs more than
/// the arithmetic at these sizes. Exact zeros of `b` are skipped: the Jacobians are sparse
/// (the double integrator's `A` has 6 nonzeros of 16, its `B` 4 of 8).
pub fn mul_block_cols(
    out: &mut DMatrix<f64>,
    oc: usize,
    x: &DMatrix<f64>,
    xc: usize,
    b: &DMatrix<f64>,
) {
    let rows = x.nrows();
    debug_assert_eq!(out.nrows(), rows);
    let (xs, bs, br) = (x.as_slice(), b.as_slice(), b.nrows());
    let os = out.as_mut_slice();
    for c in 0..b.ncols() {
        let o = &mut os[(oc + c) * rows..(oc + c + 1) * rows];
        o.fill(0.0);
        for (l, &v) in bs[c * br..(c + 1) * br].iter().enumerate() {
            if v != 0.0 {
                let src = &xs[(xc + l) * rows..(xc + l + 1) * rows];
                for (o, s) in o.iter_mut().zip(src) {
                    *o += v * s;
                }
            }
        }
    }
}

/// `out[or..or + b.ncols(), :] (+)= b' x[xr..xr + b.nrows(), :]` for a small block `b`
/// (accumulating when `accumulate`, overwriting otherwise).
///
/// The block sizes of the shipped models (4 x 2, 4 x 4, 12 x 4, 12 x 12) get a kernel with
/// compile-time sizes: with run-time sizes of 2 to 4 the loop overhead costs more than the
/// arithmetic.
pub fn mul_block_rows_t(
    out: &mut DMatrix<f64>,
    or: usize,
    b: &DMatrix<f64>,
    x: &DMatrix<f64>,
    xr: usize,
    accumulate: bool,
) {
    debug_assert_eq!(out.ncols(), x.ncols());
    let job = RowsT {
        out,
        or,
        b,
        x,
        xr,
        accumulate,
    };
    match (b.nrows(), b.ncols()) {
        (4, 2) => job.fixed::<4, 2>(),
        (4, 4) => job.fixed::<4, 4>(),
        (12, 4) => job.fixed::<12, 4>(),
        (12, 12) => job.fixed::<12, 12>(),
        _ => job.any(),
    }
}

/// The arguments of one [`mul_block_rows_t`], for its kernels.
struct RowsT<'a> {
    out: &'a mut DMatrix<f64>,
    or: usize,
    b: &'a DMatrix<f64>,
    x: &'a DMatrix<f64>,
    xr: usize,
    accumulate: bool,
}

impl RowsT<'_> {
    /// The pairs (column of `out`, column of `x`).
    fn columns(&mut self) -> impl Iterator<Item = (&mut [f64], &[f64])> {
        let (orows, xrows) = (self.out.nrows(), self.x.nrows());
        self.out
            .as_mut_slice()
            .chunks_exact_mut(orows)
            .zip(self.x.as_slice().chunks_exact(xrows))
    }

    /// The kernel of a `BR x BC` block.
    fn fixed<const BR: usize, const BC: usize>(mut self) {
        let (or, xr, accumulate) = (self.or, self.xr, self.accumulate);
        let mut bt = [[0.0; BR]; BC];
        for (r, col) in self.b.as_slice().chunks_exact(BR).enumerate() {
            bt[r].copy_from_slice(col);
        }
        for (o, xcol) in self.columns() {
            let xv: &[f64; BR] = xcol[xr..xr + BR].try_into().expect("block inside x");
            let o: &mut [f64; BC] = (&mut o[or..or + BC]).try_into().expect("block inside out");
            for (o, brow) in o.iter_mut().zip(&bt) {
                let mut acc = 0.0;
                for l in 0..BR {
                    acc += brow[l] * xv[l];
                }
                *o = if accumulate { *o + acc } else { acc };
            }
        }
    }

    /// The kernel of a block of any size.
    fn any(mut self) {
        let (or, xr, accumulate) = (self.or, self.xr, self.accumulate);
        let (bs, br) = (self.b.as_slice(), self.b.nrows());
        for (o, xcol) in self.columns() {
            let xcol = &xcol[xr..xr + br];
            for (r, bcol) in bs.chunks_exact(br).enumerate() {
                let acc: f64 = bcol.iter().zip(xcol).map(|(v, xv)| v * xv).sum();
                o[or + r] = if accumulate { o[or + r] + acc } else { acc };
            }
        }
    }
}

/// `out (+)= x v` for a small dense matrix and vector.
pub fn gemv_acc(out: &mut [f64], x: &DMatrix<f64>, v: &[f64], accumulate: bool) {
    let rows = x.nrows();
    debug_assert_eq!(out.len(), rows);
    if !accumulate {
        out.fill(0.0);
    }
    for (&a, xcol) in v.iter().zip(x.as_slice().chunks_exact(rows)) {
        if a != 0.0 {
            for (o, s) in out.iter_mut().zip(xcol) {
                *o += a * s;
            }
        }
    }
}

/// Solves `X A' = Y` in place (`y` becomes `X = Y A^{-T}`) with the factors of `A` from
/// [`lu_factor`].
///
/// The same solve as [`lu_solve`] on `Y'`, but every operation combines whole columns of
/// `y`, which are contiguous: the Newton step needs `K' = -Qux' Quu^{-T}` with `Quu` small
/// (`N m`) and `Qux'` tall (`N n` rows), where column operations are long and row operations
/// would be short and strided.
pub fn lu_solve_right_t(lu: &DMatrix<f64>, piv: &[usize], y: &mut DMatrix<f64>) {
    let n = lu.nrows();
    let rows = y.nrows();
    debug_assert_eq!(y.ncols(), n);
    for k in 0..n {
        if piv[k] != k {
            y.swap_columns(k, piv[k]);
        }
    }
    let f = lu.as_slice();
    let ys = y.as_mut_slice();
    // Forward substitution with the unit lower factor: column r -= L[r, k] column k.
    for k in 0..n {
        let (head, tail) = ys.split_at_mut((k + 1) * rows);
        let yk = &head[k * rows..];
        for (r, yr) in tail.chunks_exact_mut(rows).enumerate() {
            let l = f[k * n + k + 1 + r];
            if l != 0.0 {
                for (a, b) in yr.iter_mut().zip(yk) {
                    *a -= l * b;
                }
            }
        }
    }
    // Back substitution with the upper factor.
    for k in (0..n).rev() {
        let (head, tail) = ys.split_at_mut(k * rows);
        let yk = &mut tail[..rows];
        let inv = 1.0 / f[k * n + k];
        for v in yk.iter_mut() {
            *v *= inv;
        }
        for (r, yr) in head.chunks_exact_mut(rows).enumerate() {
            let u = f[k * n + r];
            if u != 0.0 {
                for (a, b) in yr.iter_mut().zip(yk.iter()) {
                    *a -= u * b;
                }
            }
        }
    }
}

/// `out += x y'` for small dense column-major matrices.
pub fn gemm_nt_acc(out: &mut DMatrix<f64>, x: &DMatrix<f64>, y: &DMatrix<f64>) {
    let rows = x.nrows();
    debug_assert_eq!(out.nrows(), rows);
    debug_assert_eq!(x.ncols(), y.ncols());
    debug_assert_eq!(out.ncols(), y.nrows());
    let (xs, ys, yr) = (x.as_slice(), y.as_slice(), y.nrows());
    for (col, o) in out.as_mut_slice().chunks_exact_mut(rows).enumerate() {
        for (q, xcol) in xs.chunks_exact(rows).enumerate() {
            let v = ys[q * yr + col];
            if v != 0.0 {
                for (o, s) in o.iter_mut().zip(xcol) {
                    *o += v * s;
                }
            }
        }
    }
}

/// Solves `A x = b` for one vector in place.
pub fn lu_solve_vec(lu: &DMatrix<f64>, piv: &[usize], b: &mut DVector<f64>) {
    let n = lu.nrows();
    for k in 0..n {
        if piv[k] != k {
            b.swap((k, 0), (piv[k], 0));
        }
    }
    for k in 0..n {
        let v = b[k];
        if v != 0.0 {
            for r in k + 1..n {
                b[r] -= lu[(r, k)] * v;
            }
        }
    }
    for k in (0..n).rev() {
        let v = b[k] / lu[(k, k)];
        b[k] = v;
        if v != 0.0 {
            for r in 0..k {
                b[r] -= lu[(r, k)] * v;
            }
        }
    }
}

/// Cholesky factorization `A = L L'` in place (lower triangle of `a` becomes `L`; the strict
/// upper triangle is not read or written). Returns `false` unless `A` is positive definite
/// with margin: every pivot must exceed `rel_tol` times the largest diagonal entry of `A`.
pub fn cholesky_factor(a: &mut DMatrix<f64>, rel_tol: f64) -> bool {
    let n = a.nrows();
    let scale = (0..n).fold(0.0_f64, |s, i| s.max(a[(i, i)].abs()));
    let floor = rel_tol * scale;
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        // NaN pivots fail too.
        if d.is_nan() || d <= floor {
            return false;
        }
        let l = d.sqrt();
        a[(j, j)] = l;
        for i in j + 1..n {
            let mut v = a[(i, j)];
            for k in 0..j {
                v -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = v / l;
        }
    }
    true
}

/// Solves `A X = B` in place (`b` becomes `X`) with the factor from [`cholesky_factor`].
pub fn cholesky_solve(l: &DMatrix<f64>, b: &mut DMatrix<f64>) {
    let n = l.nrows();
    for c in 0..b.ncols() {
        for i in 0..n {
            let mut v = b[(i, c)];
            for k in 0..i {
                v -= l[(i, k)] * b[(k, c)];
            }
            b[(i, c)] = v / l[(i, i)];
        }
        for i in (0..n).rev() {
            let mut v = b[(i, c)];
            for k in i + 1..n {
                v -= l[(k, i)] * b[(k, c)];
            }
            b[(i, c)] = v / l[(i, i)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lu_matches_direct_product() {
        // A deterministic, non-symmetric, well-conditioned matrix that needs pivoting.
        let n = 7;
        let a = DMatrix::from_fn(n, n, |r, c| {
            ((r * 7 + c * 3) % 11) as f64 - 5.0 + if r == c { 0.5 } else { 0.0 }
        });
        let x_true = DMatrix::from_fn(n, 3, |r, c| (r as f64 + 1.0) * (c as f64 - 1.3));
        let mut b = &a * &x_true;
        let mut bv = DVector::from_iterator(n, (&a * x_true.column(1)).iter().copied());
        let mut lu = a.clone();
        let mut piv = vec![0; n];
        lu_factor(&mut lu, &mut piv).expect("non-singular");
        lu_solve(&lu, &piv, &mut b);
        lu_solve_vec(&lu, &piv, &mut bv);
        assert!((&b - &x_true).amax() < 1e-10, "{}", (&b - &x_true).amax());
        assert!((bv - x_true.column(1)).amax() < 1e-10);
    }

    #[test]
    fn right_transposed_solve_matches_product() {
        let n = 6;
        let a = DMatrix::from_fn(n, n, |r, c| {
            ((r * 5 + c * 3) % 7) as f64 - 3.0 + if r == c { 6.5 } else { 0.0 }
        });
        let x_true = DMatrix::from_fn(12, n, |r, c| (r as f64 - 4.0) * (c as f64 + 0.7));
        let mut y = &x_true * a.transpose();
        let mut lu = a.clone();
        let mut piv = vec![0; n];
        lu_factor(&mut lu, &mut piv).expect("non-singular");
        lu_solve_right_t(&lu, &piv, &mut y);
        assert!((&y - &x_true).amax() < 1e-10, "{}", (&y - &x_true).amax());
        let z = DMatrix::from_fn(5, n, |r, c| r as f64 * 0.5 - c as f64);
        let mut out = DMatrix::from_element(12, 5, 1.0);
        gemm_nt_acc(&mut out, &x_true, &z);
        let want = DMatrix::from_element(12, 5, 1.0) + &x_true * z.transpose();
        assert!((out - want).amax() < 1e-10);
    }

    #[test]
    fn singular_is_reported() {
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        let mut piv = vec![0; 2];
        assert_eq!(lu_factor(&mut a, &mut piv), Err(Singular));
    }

    /// A matrix with exact zeros in a fixed pattern (the kernels skip them).
    fn sparse(r: usize, c: usize, seed: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |i, j| {
            let h = (i * 31 + j * 17 + seed * 7) % 13;
            if h.is_multiple_of(3) {
                0.0
            } else {
                h as f64 / 4.0 - 1.5
            }
        })
    }

    #[test]
    fn block_kernels_match_nalgebra_products() {
        let (np, n, m) = (3, 4, 2);
        let p = sparse(np * n, np * n, 1);
        let b = sparse(n, m, 2);
        let a = sparse(n, n, 3);
        for j in 0..np {
            let mut out = DMatrix::from_element(np * n, np * m, 9.0);
            mul_block_cols(&mut out, j * m, &p, j * n, &b);
            let want = p.columns(j * n, n) * &b;
            assert!((out.columns(j * m, m) - want).amax() < 1e-12);
            // Other columns untouched.
            assert!(out.columns(0, j * m).iter().all(|&v| v == 9.0));

            let mut rows = DMatrix::from_element(np * m, np * n, 2.0);
            mul_block_rows_t(&mut rows, j * m, &b, &p, j * n, false);
            let want = b.transpose() * p.rows(j * n, n);
            assert!((rows.rows(j * m, m) - &want).amax() < 1e-12);
            mul_block_rows_t(&mut rows, j * m, &b, &p, j * n, true);
            assert!((rows.rows(j * m, m) - 2.0 * &want).amax() < 1e-12);

            let mut sq = p.clone();
            mul_block_rows_t(&mut sq, j * n, &a, &sparse(np * n, np * n, 4), j * n, true);
            let want = p.rows(j * n, n) + a.transpose() * sparse(np * n, np * n, 4).rows(j * n, n);
            assert!((sq.rows(j * n, n) - want).amax() < 1e-12);
        }
        // A size without a compile-time kernel.
        let odd = sparse(3, 5, 7);
        let mut rows = DMatrix::from_element(7, np * n, 1.0);
        mul_block_rows_t(&mut rows, 2, &odd, &p, 4, true);
        let want = DMatrix::from_element(5, np * n, 1.0) + odd.transpose() * p.rows(4, 3);
        assert!((rows.rows(2, 5) - want).amax() < 1e-12);
        let x = sparse(np * n, np * m, 5);
        let y = sparse(np * m, np * n, 6);
        let mut out = p.clone();
        gemm_nt_acc(&mut out, &x, &y.transpose());
        assert!((out - (&p + &x * &y)).amax() < 1e-12);
        let v = DVector::from_fn(np * m, |i, _| i as f64 - 2.0);
        let mut o = vec![1.0; np * n];
        gemv_acc(&mut o, &x, v.as_slice(), true);
        let want = DVector::from_element(np * n, 1.0) + &x * &v;
        assert!(
            o.iter()
                .zip(want.iter())
                .all(|(a, b)| (a - b).abs() < 1e-12)
        );
        gemv_acc(&mut o, &x, v.as_slice(), false);
        let want = &x * &v;
        assert!(
            o.iter()
                .zip(want.iter())
                .all(|(a, b)| (a - b).abs() < 1e-12)
        );
    }

    #[test]
    fn kernels_propagate_nan() {
        // A NaN in the block must reach the product (the solver rejects non-finite steps).
        let p = DMatrix::from_element(4, 4, 1.0);
        let mut b = DMatrix::zeros(4, 2);
        b[(1, 0)] = f64::NAN;
        let mut out = DMatrix::zeros(4, 2);
        mul_block_cols(&mut out, 0, &p, 0, &b);
        assert!(out.column(0).iter().all(|v| v.is_nan()));
        let mut rows = DMatrix::zeros(2, 4);
        mul_block_rows_t(&mut rows, 0, &b, &p, 0, false);
        assert!(rows.row(0).iter().all(|v| v.is_nan()));
    }
}
