//! Safety metrics of a run, observed tick by tick: the minimum pairwise distance (the
//! paper's metric) and collisions.

use std::collections::BTreeSet;

/// Pairwise distances over a run: the minimum (the paper's metric) and collisions.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyMetrics {
    n: usize,
    pd: usize,
    collision_radius: f64,
    /// Smallest pairwise distance seen.
    pub min_distance: f64,
    /// The pair `(i, j)`, `i < j`, at the minimum.
    pub min_pair: (u32, u32),
    /// The tick (state index) of the minimum.
    pub min_tick: u64,
    /// Pairs that were ever closer than the collision radius.
    pub collision_pairs: BTreeSet<(u32, u32)>,
    /// Number of ticks with at least one collision.
    pub collision_ticks: u64,
}

impl SafetyMetrics {
    /// For states of `n` values per robot, the first `pd` being the position.
    pub fn new(n: usize, pd: usize, collision_radius: f64) -> Self {
        Self {
            n,
            pd,
            collision_radius,
            min_distance: f64::INFINITY,
            min_pair: (0, 0),
            min_tick: 0,
            collision_pairs: BTreeSet::new(),
            collision_ticks: 0,
        }
    }

    /// Accounts for the joint state `states` (robot-major) at state index `tick`.
    pub fn observe(&mut self, tick: u64, states: &[f64]) {
        let robots = states.len() / self.n;
        let mut collided = false;
        for i in 0..robots {
            for j in i + 1..robots {
                let d = pair_distance(states, self.n, self.pd, i, j);
                if d < self.min_distance {
                    self.min_distance = d;
                    self.min_pair = (i as u32, j as u32);
                    self.min_tick = tick;
                }
                if d < self.collision_radius {
                    self.collision_pairs.insert((i as u32, j as u32));
                    collided = true;
                }
            }
        }
        if collided {
            self.collision_ticks += 1;
        }
    }
}

/// Distance between the positions of robots `i` and `j`.
pub fn pair_distance(states: &[f64], n: usize, pd: usize, i: usize, j: usize) -> f64 {
    (0..pd)
        .map(|a| (states[i * n + a] - states[j * n + a]).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_distance_and_collisions() {
        let mut m = SafetyMetrics::new(2, 2, 0.2);
        m.observe(0, &[0.0, 0.0, 1.0, 0.0, 0.0, 2.0]);
        assert_eq!(m.min_distance, 1.0);
        assert_eq!(m.min_pair, (0, 1));
        m.observe(1, &[0.0, 0.0, 0.1, 0.0, 0.0, 2.0]);
        assert!((m.min_distance - 0.1).abs() < 1e-12);
        assert_eq!(m.min_tick, 1);
        assert_eq!(m.collision_pairs.len(), 1);
        assert_eq!(m.collision_ticks, 1);
    }
}
