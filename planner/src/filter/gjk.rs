//! The direction that best separates two point sets (their convex hulls), by the
//! Gilbert-Johnson-Keerthi distance iteration on the Minkowski difference, with the closest
//! point of each simplex found by trying every face (at most 15 for a tetrahedron): short
//! and robust, and the sets here are a few dozen points.
//!
//! Only the direction matters to the filter: it evaluates the separation along it exactly
//! from the points, so a direction that is slightly off only costs margin, never soundness.

/// A point in 3-D.
pub(super) type P3 = [f64; 3];

fn dot(a: &P3, b: &P3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: &P3, b: &P3) -> P3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The point of `set` farthest along `d`.
fn support(set: &[P3], d: &P3) -> P3 {
    let mut best = set[0];
    let mut val = dot(&best, d);
    for p in &set[1..] {
        let v = dot(p, d);
        if v > val {
            val = v;
            best = *p;
        }
    }
    best
}

/// The closest point to the origin of the hull of `simplex` (1 to 4 points); keeps in
/// `simplex` only the points of the face it lies on.
fn closest_on_simplex(simplex: &mut Vec<P3>) -> P3 {
    let k = simplex.len();
    let mut best: Option<(f64, P3, u32)> = None;
    for mask in 1u32..(1 << k) {
        let pts: Vec<P3> = (0..k)
            .filter(|i| mask & (1 << i) != 0)
            .map(|i| simplex[i])
            .collect();
        let Some((lambda, point)) = affine_closest(&pts) else {
            continue;
        };
        if lambda.iter().any(|&l| l < -1e-12) {
            continue;
        }
        let d2 = dot(&point, &point);
        if best.is_none_or(|(b, _, _)| d2 < b) {
            best = Some((d2, point, mask));
        }
    }
    // The single points are always candidates, so `best` is set.
    let (_, point, mask) = best.unwrap_or((0.0, simplex[0], 1));
    let kept: Vec<P3> = (0..k)
        .filter(|i| mask & (1 << i) != 0)
        .map(|i| simplex[i])
        .collect();
    *simplex = kept;
    point
}

/// The closest point to the origin of the affine hull of `pts` and its barycentric
/// coordinates; `None` when the points are affinely dependent.
fn affine_closest(pts: &[P3]) -> Option<(Vec<f64>, P3)> {
    let y0 = pts[0];
    let d: Vec<P3> = pts[1..].iter().map(|p| sub(p, &y0)).collect();
    let s = d.len();
    // Normal equations G mu = -D' y0 (at most 3 x 3), by Gaussian elimination.
    let mut g = [[0.0; 4]; 3];
    for r in 0..s {
        for c in 0..s {
            g[r][c] = dot(&d[r], &d[c]);
        }
        g[r][3] = -dot(&d[r], &y0);
    }
    for col in 0..s {
        let piv = (col..s).max_by(|&a, &b| g[a][col].abs().total_cmp(&g[b][col].abs()))?;
        let scale = g[col][col].abs().max(g[piv][col].abs());
        if scale < 1e-14 * (1.0 + dot(&d[col], &d[col])) {
            return None;
        }
        g.swap(col, piv);
        for r in 0..s {
            if r != col {
                let f = g[r][col] / g[col][col];
                for c in col..4 {
                    g[r][c] -= f * g[col][c];
                }
            }
        }
    }
    let mu: Vec<f64> = (0..s).map(|r| g[r][3] / g[r][r]).collect();
    let mut point = y0;
    for (m, dk) in mu.iter().zip(&d) {
        for a in 0..3 {
            point[a] += m * dk[a];
        }
    }
    let mut lambda = Vec::with_capacity(s + 1);
    lambda.push(1.0 - mu.iter().sum::<f64>());
    lambda.extend(mu);
    Some((lambda, point))
}

/// The unit direction `n` (from `b` toward `a`) that approximately maximizes
/// `min_a n'a - max_b n'b`, or `None` when the hulls (nearly) touch. Both sets non-empty.
pub(super) fn separating_direction(a: &[P3], b: &[P3]) -> Option<P3> {
    let mut v = sub(&a[0], &b[0]);
    let mut simplex = vec![v];
    for _ in 0..64 {
        let vv = dot(&v, &v);
        if vv < 1e-20 {
            return None;
        }
        let neg = [-v[0], -v[1], -v[2]];
        let w = sub(&support(a, &neg), &support(b, &v));
        // |v| >= distance >= v'w / |v|: stop when the bounds meet.
        if vv - dot(&v, &w) <= 1e-10 * vv || simplex.contains(&w) {
            break;
        }
        simplex.push(w);
        v = closest_on_simplex(&mut simplex);
    }
    let norm = dot(&v, &v).sqrt();
    (norm > 1e-10).then(|| [v[0] / norm, v[1] / norm, v[2] / norm])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Separation of the two sets along `n`.
    fn gap(a: &[P3], b: &[P3], n: &P3) -> f64 {
        let lo = a.iter().map(|p| dot(p, n)).fold(f64::INFINITY, f64::min);
        let hi = b
            .iter()
            .map(|p| dot(p, n))
            .fold(f64::NEG_INFINITY, f64::max);
        lo - hi
    }

    #[test]
    fn segments_in_3d_are_separated_by_their_true_distance() {
        // Two skew segments: x-axis at z = 0 and y-axis at z = 1, 1 apart along z.
        let a: Vec<P3> = (0..=10)
            .map(|k| [-1.0 + 0.2 * f64::from(k), 0.0, 0.0])
            .collect();
        let b: Vec<P3> = (0..=10)
            .map(|k| [0.3, -1.0 + 0.2 * f64::from(k), 1.0])
            .collect();
        let n = separating_direction(&a, &b).expect("separated");
        assert!((gap(&a, &b, &n) - 1.0).abs() < 1e-9, "{n:?}");
        // Reversed order: exactly the opposite direction is found.
        let m = separating_direction(&b, &a).expect("separated");
        assert!((gap(&b, &a, &m) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn random_clouds_match_brute_force_over_directions() {
        // Brute force: the best of many directions can only be below the hull distance, and
        // GJK's direction must reach it to 1e-6.
        let mut seed = 7_u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for case in 0..50 {
            let a: Vec<P3> = (0..8).map(|_| [rnd(), rnd(), rnd()]).collect();
            let off = [2.0 + rnd(), rnd(), rnd()];
            let b: Vec<P3> = (0..8)
                .map(|_| [off[0] + rnd(), off[1] + rnd(), off[2] + rnd()])
                .collect();
            let n = separating_direction(&b, &a).expect("separated");
            let found = gap(&b, &a, &n);
            let mut brute = f64::NEG_INFINITY;
            for i in 0..60 {
                for j in 0..30 {
                    let (t, p) = (
                        std::f64::consts::TAU * f64::from(i) / 60.0,
                        std::f64::consts::PI * (f64::from(j) + 0.5) / 30.0,
                    );
                    let d = [p.sin() * t.cos(), p.sin() * t.sin(), p.cos()];
                    brute = brute.max(gap(&b, &a, &d));
                }
            }
            assert!(
                found >= brute - 1e-6,
                "case {case}: gjk {found} < brute {brute}"
            );
        }
    }

    #[test]
    fn touching_sets_have_no_direction() {
        let a: Vec<P3> = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let b: Vec<P3> = vec![[0.5, -1.0, 0.0], [0.5, 1.0, 0.0]];
        assert!(separating_direction(&a, &b).is_none());
    }
}
