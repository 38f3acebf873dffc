//! Safety metrics of a run: the minimum pairwise distance (the paper's metric) and
//! collisions, both at the tick samples ([`SafetyMetrics`]) and in continuous time, between
//! the samples ([`ContinuousMetrics`]): two robots can pass through each other within one
//! tick while both samples show them apart.
//!
//! For the double integrator the continuous minimum is exact: over a tick the control is
//! held, so the relative position `r(t) = r0 + v t + a t^2 / 2` is quadratic in time and the
//! minimum of `|r(t)|^2` over `[0, dt]` is at an end or at a real root of the cubic
//! `r(t)'r'(t)`, found by bisection on the cubic's monotone pieces. For the quadrotor the
//! positions are checked at every integration substep and at a finer sampling of each substep
//! ([`FINE_SAMPLES`] points, integrated with a step that many times shorter).
//!
//! Static obstacles are measured apart from the pairs ([`ObstacleMetrics`]): the clearance
//! of a robot's centre to an obstacle's surface, and contacts (closer than half the
//! collision radius: a robot is a disc of that radius, two of them collide at the collision
//! radius). For the double integrator each tick's parabola is sampled at
//! [`OBSTACLE_SAMPLES`] instants and the smallest sample refined by a golden-section search
//! between its neighbours; robot-obstacle pairs that cannot come within reach in the tick
//! are skipped by a bound. Robots that stop short of their goals are counted by
//! [`StuckMetrics`].

use std::collections::BTreeSet;

pub use obstacles::{
    OBSTACLE_SAMPLES, ObstacleMetrics, STUCK_DISTANCE, STUCK_WINDOW_S, StuckMetrics,
};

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

mod obstacles;

/// Samples per integration substep of the sampled continuous-time check (quadrotor).
pub const FINE_SAMPLES: u32 = 8;

/// The continuous-time minimum distance and collisions (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousMetrics {
    pd: usize,
    collision_radius: f64,
    /// Smallest pairwise distance at any time.
    pub min_distance: f64,
    /// The pair `(i, j)`, `i < j`, at the minimum.
    pub min_pair: (u32, u32),
    /// The tick during which (from its start) the minimum occurred.
    pub min_tick: u64,
    /// Time of the minimum, seconds from the start of the run.
    pub min_time_s: f64,
    /// Pairs that were ever closer than the collision radius.
    pub collision_pairs: BTreeSet<(u32, u32)>,
}

impl ContinuousMetrics {
    /// For positions of `pd` coordinates.
    pub fn new(pd: usize, collision_radius: f64) -> Self {
        Self {
            pd,
            collision_radius,
            min_distance: f64::INFINITY,
            min_pair: (0, 0),
            min_tick: 0,
            min_time_s: 0.0,
            collision_pairs: BTreeSet::new(),
        }
    }

    fn account(&mut self, i: usize, j: usize, d: f64, tick: u64, time_s: f64) {
        if d < self.min_distance {
            self.min_distance = d;
            self.min_pair = (i as u32, j as u32);
            self.min_tick = tick;
            self.min_time_s = time_s;
        }
        if d < self.collision_radius {
            self.collision_pairs.insert((i as u32, j as u32));
        }
    }

    /// Exact check of one double-integrator tick of length `h` starting at `t0` seconds:
    /// `pos`, `vel`, `acc` are `N * pd` (robot-major) positions, velocities and the held
    /// accelerations.
    pub fn observe_quadratic(
        &mut self,
        tick: u64,
        t0: f64,
        h: f64,
        pos: &[f64],
        vel: &[f64],
        acc: &[f64],
    ) {
        let pd = self.pd;
        let robots = pos.len() / pd;
        for i in 0..robots {
            for j in i + 1..robots {
                let mut r0 = [0.0; 3];
                let mut v = [0.0; 3];
                let mut a = [0.0; 3];
                for c in 0..pd {
                    r0[c] = pos[i * pd + c] - pos[j * pd + c];
                    v[c] = vel[i * pd + c] - vel[j * pd + c];
                    a[c] = acc[i * pd + c] - acc[j * pd + c];
                }
                // Skip pairs that cannot get below both the running minimum and the radius.
                let bound = norm(&r0[..pd]) - norm(&v[..pd]) * h - 0.5 * norm(&a[..pd]) * h * h;
                if bound > self.min_distance.max(self.collision_radius) {
                    continue;
                }
                let (d, tau) = min_distance_quadratic(&r0[..pd], &v[..pd], &a[..pd], h);
                self.account(i, j, d, tick, t0 + tau);
            }
        }
    }

    /// Check of sampled positions (`N * pd`, robot-major) at time `time_s` within `tick`.
    pub fn observe_positions(&mut self, tick: u64, time_s: f64, pos: &[f64]) {
        let pd = self.pd;
        let robots = pos.len() / pd;
        for i in 0..robots {
            for j in i + 1..robots {
                let d = pair_distance(pos, pd, pd, i, j);
                self.account(i, j, d, tick, time_s);
            }
        }
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// The minimum of `|r0 + v t + a t^2 / 2|` over `t in [0, h]` and its time: at an end of
/// the interval or at a real root of `f(t) = r(t)' r'(t)`, the cubic
/// `(a'a/2) t^3 + (3 v'a/2) t^2 + (v'v + r0'a) t + r0'v`, whose roots are bracketed by the
/// roots of its derivative and found by bisection to machine precision.
pub fn min_distance_quadratic(r0: &[f64], v: &[f64], a: &[f64], h: f64) -> (f64, f64) {
    let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>();
    let c3 = 0.5 * dot(a, a);
    let c2 = 1.5 * dot(v, a);
    let c1 = dot(v, v) + dot(r0, a);
    let c0 = dot(r0, v);
    let f = |t: f64| ((c3 * t + c2) * t + c1) * t + c0;
    let dist = |t: f64| {
        r0.iter()
            .zip(v)
            .zip(a)
            .map(|((r, v), a)| (r + v * t + 0.5 * a * t * t).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    // Breakpoints: 0, the real roots of f' = 3 c3 t^2 + 2 c2 t + c1 inside (0, h), h.
    let mut knots = [0.0; 4];
    let mut count = 1;
    let (qa, qb, qc) = (3.0 * c3, 2.0 * c2, c1);
    let mut crit = [f64::NAN; 2];
    if qa.abs() > 0.0 {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let s = disc.sqrt();
            // Numerically stable pair of roots.
            let q = -0.5 * (qb + qb.signum() * s);
            crit = [q / qa, if q != 0.0 { qc / q } else { -qb / (2.0 * qa) }];
        }
    } else if qb.abs() > 0.0 {
        crit[0] = -qc / qb;
    }
    crit.sort_by(f64::total_cmp);
    for c in crit {
        if c.is_finite() && c > 0.0 && c < h {
            knots[count] = c;
            count += 1;
        }
    }
    knots[count] = h;
    count += 1;
    let mut best = (dist(0.0), 0.0);
    let end = dist(h);
    if end < best.0 {
        best = (end, h);
    }
    for w in knots[..count].windows(2) {
        let (mut lo, mut hi) = (w[0], w[1]);
        let (flo, fhi) = (f(lo), f(hi));
        // A minimum of |r|^2 is where f crosses from negative to positive.
        if !(flo < 0.0 && fhi > 0.0) {
            continue;
        }
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if f(mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let t = 0.5 * (lo + hi);
        let d = dist(t);
        if d < best.0 {
            best = (d, t);
        }
    }
    best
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

    /// A deterministic stream of numbers in [-1, 1) (no RNG dependency needed).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn exact_minimum_matches_brute_force_fine_sampling() {
        let mut st = 7_u64;
        let h = 0.1;
        let mut below = 0;
        for case in 0..5000 {
            let pd = if case % 2 == 0 { 2 } else { 3 };
            let mut r0 = [0.0; 3];
            let mut v = [0.0; 3];
            let mut a = [0.0; 3];
            for c in 0..pd {
                r0[c] = 0.5 * lcg(&mut st);
                v[c] = 6.0 * lcg(&mut st);
                a[c] = 40.0 * lcg(&mut st);
            }
            let (d, tau) = min_distance_quadratic(&r0[..pd], &v[..pd], &a[..pd], h);
            assert!((0.0..=h).contains(&tau));
            let at = |t: f64| {
                (0..pd)
                    .map(|c| (r0[c] + v[c] * t + 0.5 * a[c] * t * t).powi(2))
                    .sum::<f64>()
                    .sqrt()
            };
            assert!((at(tau) - d).abs() < 1e-12);
            let samples = 20_000;
            let brute = (0..=samples)
                .map(|s| at(h * f64::from(s) / f64::from(samples)))
                .fold(f64::INFINITY, f64::min);
            // Never above the brute force (beyond roundoff), and below it only by what the
            // sampling can miss between two samples.
            assert!(
                d <= brute + 1e-12,
                "case {case}: exact {d} > sampled {brute}"
            );
            assert!(brute - d < 1e-6, "case {case}: exact {d}, sampled {brute}");
            if d < 0.9 * at(0.0).min(at(h)) {
                below += 1;
            }
        }
        // The cases must exercise interior minima, not only the ends.
        assert!(below > 500, "only {below} interior minima");
    }

    /// The metric over many robots (with the pair pruning of `observe_quadratic`): never
    /// above the minimum at the tick samples, and equal to a brute-force fine sampling of
    /// every pair over every tick. A pruning that skips a pair it must not skip reports a
    /// larger minimum than the samples show.
    #[test]
    fn continuous_minimum_of_many_robots_is_never_above_the_samples() {
        let mut st = 11_u64;
        let h = 0.1;
        for case in 0..200 {
            let pd = if case % 2 == 0 { 2 } else { 3 };
            let robots = 6;
            let mut pos: Vec<f64> = (0..robots * pd).map(|_| 1.5 * lcg(&mut st)).collect();
            let mut vel: Vec<f64> = (0..robots * pd).map(|_| 3.0 * lcg(&mut st)).collect();
            let mut m = ContinuousMetrics::new(pd, 0.2);
            let (mut sampled, mut brute) = (f64::INFINITY, f64::INFINITY);
            let all_pairs = |p: &[f64]| {
                let mut d = f64::INFINITY;
                for i in 0..robots {
                    for j in i + 1..robots {
                        d = d.min(pair_distance(p, pd, pd, i, j));
                    }
                }
                d
            };
            sampled = sampled.min(all_pairs(&pos));
            for tick in 0..5_u64 {
                let acc: Vec<f64> = (0..robots * pd).map(|_| 20.0 * lcg(&mut st)).collect();
                m.observe_quadratic(tick, tick as f64 * h, h, &pos, &vel, &acc);
                let at = |t: f64| -> Vec<f64> {
                    (0..robots * pd)
                        .map(|c| pos[c] + vel[c] * t + 0.5 * acc[c] * t * t)
                        .collect()
                };
                let samples = 2_000;
                for s in 0..=samples {
                    brute = brute.min(all_pairs(&at(h * f64::from(s) / f64::from(samples))));
                }
                pos = at(h);
                for c in 0..robots * pd {
                    vel[c] += acc[c] * h;
                }
                sampled = sampled.min(all_pairs(&pos));
            }
            assert!(
                m.min_distance <= sampled + 1e-12,
                "case {case}: continuous {} above the samples' {sampled}",
                m.min_distance
            );
            assert!(
                m.min_distance <= brute + 1e-12 && brute - m.min_distance < 1e-4,
                "case {case}: continuous {}, brute force {brute}",
                m.min_distance
            );
        }
    }

    #[test]
    fn a_fast_head_on_pass_is_a_collision_the_samples_miss() {
        // Robots 0.23 m either side of each other at the tick samples, passing through.
        let mut sampled = SafetyMetrics::new(4, 2, 0.2);
        let mut cont = ContinuousMetrics::new(2, 0.2);
        let (h, speed) = (0.1, 2.3);
        let pos = [-0.115, 0.011, 0.115, 0.0];
        let vel = [speed, 0.0, -speed, 0.0];
        let acc = [0.0; 4];
        sampled.observe(
            0,
            &[
                pos[0], pos[1], vel[0], vel[1], pos[2], pos[3], vel[2], vel[3],
            ],
        );
        cont.observe_quadratic(0, 0.0, h, &pos, &vel, &acc);
        let end = [pos[0] + speed * h, pos[1], pos[2] - speed * h, pos[3]];
        sampled.observe(1, &[end[0], end[1], 0.0, 0.0, end[2], end[3], 0.0, 0.0]);
        assert!(
            sampled.collision_pairs.is_empty(),
            "{}",
            sampled.min_distance
        );
        assert!(sampled.min_distance > 0.2);
        assert_eq!(cont.collision_pairs.len(), 1);
        assert!(
            (cont.min_distance - 0.011).abs() < 1e-9,
            "{}",
            cont.min_distance
        );
        assert!((cont.min_time_s - 0.05).abs() < 1e-9);
    }
}

/// `[comms] mode = "broadcast"`: what the channel did to the broadcasts of the published
/// tick states, counted with the agents' own channel model ([`planner::channel`], a pure
/// function of seed, tick, sender and receiver, so these are exactly the agents' draws).
/// `O(N^2)` per tick like [`SafetyMetrics`], and only in broadcast mode.
#[derive(Debug, Clone)]
pub struct CommsMetrics {
    n: usize,
    pd: usize,
    radius: Option<f64>,
    channel: scenario::channel::Channel,
    /// Ordered sender-receiver pairs within range, over the published ticks.
    pub links: u64,
    /// Of those, dropped by the channel.
    pub dropped: u64,
    /// Ordered pairs out of range.
    pub out_of_range: u64,
}

impl CommsMetrics {
    /// The counter of a broadcast-mode scenario (`None` in global mode).
    pub fn of(sc: &scenario::Scenario) -> Option<Self> {
        Some(Self {
            n: sc.state_dim(),
            pd: sc.pos_dim(),
            radius: sc.planning.comm_radius,
            channel: sc.broadcast_channel()?,
            links: 0,
            dropped: 0,
            out_of_range: 0,
        })
    }

    /// Counts the broadcasts of the tick state of tick `tick` (robot-major `states`).
    pub fn observe(&mut self, tick: u64, states: &[f64]) {
        let robots = states.len() / self.n;
        for j in 0..robots {
            for i in (0..robots).filter(|&i| i != j) {
                if self
                    .radius
                    .is_some_and(|r| pair_distance(states, self.n, self.pd, i, j) > r)
                {
                    self.out_of_range += 1;
                    continue;
                }
                self.links += 1;
                self.dropped += u64::from(self.channel.dropped(tick, j, i));
            }
        }
    }

    /// The `summary.json` record.
    pub fn summary(&self, sc: &scenario::Scenario) -> runlog::CommsSummary {
        runlog::CommsSummary {
            mode: sc.comms_config().mode.name().into(),
            drop: self.channel.drop,
            delay_ticks: self.channel.delay,
            links: self.links,
            dropped: self.dropped,
            out_of_range: self.out_of_range,
        }
    }
}
