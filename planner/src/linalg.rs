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
    for c in 0..b.ncols() {
        let mut col = b.column_mut(c);
        for k in 0..n {
            let v = col[k];
            if v != 0.0 {
                for r in k + 1..n {
                    col[r] -= lu[(r, k)] * v;
                }
            }
        }
        for k in (0..n).rev() {
            let v = col[k] / lu[(k, k)];
            col[k] = v;
            if v != 0.0 {
                for r in 0..k {
                    col[r] -= lu[(r, k)] * v;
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
    fn singular_is_reported() {
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        let mut piv = vec![0; 2];
        assert_eq!(lu_factor(&mut a, &mut piv), Err(Singular));
    }
}
