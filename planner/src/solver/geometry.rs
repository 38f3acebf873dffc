//! Where a player's position and velocity sit in the stacked trajectory `x` (players
//! major, `t + 1` states each): the two geometric quantities the potential, the augmented
//! Lagrangian and the Newton step all read. Their own module so that `al` and `evaluate`
//! do not import each other.

/// Distance between players `i` and `j` at step `k` (positions `x[..pd]` of their states).
pub(super) fn dist(x: &[f64], i: usize, j: usize, k: usize, t: usize, n: usize, pd: usize) -> f64 {
    let xi = &x[(i * (t + 1) + k) * n..][..pd];
    let xj = &x[(j * (t + 1) + k) * n..][..pd];
    xi.iter()
        .zip(xj)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
        .max(0.0)
}

/// Squared speed of player `i` at step `k`: `||x[vo..vo + vl]||^2` of its state
/// (`Dynamics::speed_coords`).
pub(super) fn speed2(
    x: &[f64],
    i: usize,
    k: usize,
    t: usize,
    n: usize,
    vo: usize,
    vl: usize,
) -> f64 {
    let b = (i * (t + 1) + k) * n + vo;
    x[b..b + vl].iter().map(|v| v * v).sum()
}
