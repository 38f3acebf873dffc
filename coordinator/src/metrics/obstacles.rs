//! Robot-obstacle clearance in continuous time, and stuck robots (parent module docs).

use std::collections::BTreeSet;

use planner::Obstacle;

/// Instants per tick at which the double integrator's parabola is sampled before the
/// smallest sample is refined.
pub const OBSTACLE_SAMPLES: usize = 16;
/// Golden-section steps of the refinement (0.618^50 of two sample intervals).
const REFINE_STEPS: usize = 50;

/// Robot-obstacle clearance and contacts over a run (parent module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleMetrics {
    obstacles: Vec<Obstacle>,
    pd: usize,
    /// A robot touches an obstacle closer than this (half the collision radius), metres.
    pub contact_distance: f64,
    /// Smallest distance of a robot's centre to an obstacle's surface at any time, metres
    /// (negative: inside).
    pub min_clearance: f64,
    /// The robot and the obstacle (index in `[[obstacles]]`) at the minimum.
    pub min_robot: u32,
    /// See `min_robot`.
    pub min_obstacle: u32,
    /// The tick during which it occurred, and its time in seconds.
    pub min_tick: u64,
    /// See `min_tick`.
    pub min_time_s: f64,
    /// `(robot, obstacle)` pairs that were ever in contact.
    pub contacts: BTreeSet<(u32, u32)>,
}

impl ObstacleMetrics {
    /// For the obstacles of a scenario (`None` without any), positions of `pd` coordinates.
    pub fn of(obstacles: &[Obstacle], pd: usize, collision_radius: f64) -> Option<Self> {
        (!obstacles.is_empty()).then(|| Self {
            obstacles: obstacles.to_vec(),
            pd,
            contact_distance: 0.5 * collision_radius,
            min_clearance: f64::INFINITY,
            min_robot: 0,
            min_obstacle: 0,
            min_tick: 0,
            min_time_s: 0.0,
            contacts: BTreeSet::new(),
        })
    }

    fn account(&mut self, i: usize, o: usize, d: f64, tick: u64, time_s: f64) {
        if d < self.min_clearance {
            self.min_clearance = d;
            self.min_robot = i as u32;
            self.min_obstacle = o as u32;
            self.min_tick = tick;
            self.min_time_s = time_s;
        }
        if d < self.contact_distance {
            self.contacts.insert((i as u32, o as u32));
        }
    }

    /// One double-integrator tick of length `h` from `t0` seconds: positions, velocities and
    /// held accelerations, `N * pd` each.
    #[allow(clippy::too_many_arguments)]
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
        for i in 0..pos.len() / pd {
            let (p, v, a) = (
                &pos[i * pd..(i + 1) * pd],
                &vel[i * pd..(i + 1) * pd],
                &acc[i * pd..(i + 1) * pd],
            );
            let at = |tau: f64| {
                let mut q = [0.0; 3];
                for c in 0..pd {
                    q[c] = p[c] + v[c] * tau + 0.5 * a[c] * tau * tau;
                }
                q
            };
            // The robot moves at most this far within the tick.
            let reach = norm(v) * h + 0.5 * norm(a) * h * h;
            for o in 0..self.obstacles.len() {
                let shape = &self.obstacles[o];
                let start = shape.distance(p);
                if start - reach > self.min_clearance.max(self.contact_distance) {
                    continue;
                }
                let d = |tau: f64| shape.distance(&at(tau)[..pd]);
                let (dmin, tau) = sampled_minimum(d, h);
                self.account(i, o, dmin, tick, t0 + tau);
            }
        }
    }

    /// The lines of `summary.json` `obstacles`.
    pub fn summary(&self) -> runlog::ObstacleSummary {
        runlog::ObstacleSummary {
            obstacles: self.obstacles.len(),
            contact_distance: self.contact_distance,
            min_clearance: self.min_clearance,
            min_clearance_robot: self.min_robot,
            min_clearance_obstacle: self.min_obstacle,
            min_clearance_time_s: self.min_time_s,
            contacts: self.contacts.len(),
            contact_pairs: self.contacts.iter().map(|&(r, o)| [r, o]).collect(),
        }
    }

    /// Sampled positions (`N * pd`) at `time_s` within `tick`.
    pub fn observe_positions(&mut self, tick: u64, time_s: f64, pos: &[f64]) {
        let pd = self.pd;
        for i in 0..pos.len() / pd {
            for o in 0..self.obstacles.len() {
                let d = self.obstacles[o].distance(&pos[i * pd..(i + 1) * pd]);
                self.account(i, o, d, tick, time_s);
            }
        }
    }
}

/// The minimum of `f` over `[0, h]`: the smallest of [`OBSTACLE_SAMPLES`] + 1 samples,
/// refined by golden section between its neighbours. Returns the value and its time.
fn sampled_minimum(f: impl Fn(f64) -> f64, h: f64) -> (f64, f64) {
    let step = h / OBSTACLE_SAMPLES as f64;
    let mut best = (f(0.0), 0.0);
    for s in 1..=OBSTACLE_SAMPLES {
        let tau = step * s as f64;
        let v = f(tau);
        if v < best.0 {
            best = (v, tau);
        }
    }
    let (mut lo, mut hi) = ((best.1 - step).max(0.0), (best.1 + step).min(h));
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..REFINE_STEPS {
        if fc <= fd {
            hi = d;
            (d, fd) = (c, fc);
            c = hi - g * (hi - lo);
            fc = f(c);
        } else {
            lo = c;
            (c, fc) = (d, fd);
            d = lo + g * (hi - lo);
            fd = f(d);
        }
    }
    let mid = 0.5 * (lo + hi);
    let v = f(mid);
    if v < best.0 { (v, mid) } else { best }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// A robot that moved less than this over the last [`STUCK_WINDOW_S`] and is not at its
/// goal is stuck, metres.
pub const STUCK_DISTANCE: f64 = 0.1;
/// The window of [`STUCK_DISTANCE`], seconds.
pub const STUCK_WINDOW_S: f64 = 2.0;

/// Robots not moving and not at their goals (parent module docs): a robot is stuck at a
/// tick when it is not at its goal and has moved less than [`STUCK_DISTANCE`] since the state
/// [`STUCK_WINDOW_S`] earlier; an episode lasts from the start of that window to the last
/// stuck tick (so it is at least the window long).
#[derive(Debug, Clone, PartialEq)]
pub struct StuckMetrics {
    nx: usize,
    pd: usize,
    window: usize,
    dt: f64,
    /// The last `window + 1` position sets, oldest first (a ring of `N * pd` blocks).
    history: Vec<f64>,
    head: usize,
    filled: usize,
    /// Per robot: consecutive stuck ticks so far.
    run: Vec<u64>,
    /// Per robot: the longest episode, seconds (0: never stuck).
    pub longest_s: Vec<f64>,
    /// Episodes (of all robots).
    pub episodes: u64,
    /// Robot-ticks stuck, times `dt`: robot-seconds.
    pub total_s: f64,
}

impl StuckMetrics {
    /// For `n` robots of state dimension `nx`, position dimension `pd`, tick `dt`.
    pub fn new(n: usize, nx: usize, pd: usize, dt: f64) -> Self {
        let window = ((STUCK_WINDOW_S / dt).round() as usize).max(1);
        Self {
            nx,
            pd,
            window,
            dt,
            history: vec![0.0; (window + 1) * n * pd],
            head: 0,
            filled: 0,
            run: vec![0; n],
            longest_s: vec![0.0; n],
            episodes: 0,
            total_s: 0.0,
        }
    }

    /// The states at a tick (`N * nx`) and which robots are at their goals.
    pub fn observe(&mut self, states: &[f64], reached: &[bool]) {
        let (nx, pd, n) = (self.nx, self.pd, self.run.len());
        let block = n * pd;
        let slots = self.window + 1;
        let cur = self.head;
        for i in 0..n {
            self.history[cur * block + i * pd..cur * block + (i + 1) * pd]
                .copy_from_slice(&states[i * nx..i * nx + pd]);
        }
        self.filled = (self.filled + 1).min(slots);
        self.head = (self.head + 1) % slots;
        if self.filled < slots {
            return;
        }
        // The oldest block is the one the next observation overwrites.
        let old = self.head;
        for i in 0..n {
            let moved = (0..pd)
                .map(|c| {
                    let a = self.history[cur * block + i * pd + c];
                    let b = self.history[old * block + i * pd + c];
                    (a - b) * (a - b)
                })
                .sum::<f64>()
                .sqrt();
            if moved < STUCK_DISTANCE && !reached[i] {
                if self.run[i] == 0 {
                    self.episodes += 1;
                }
                self.run[i] += 1;
                self.total_s += self.dt;
                let len = (self.window as u64 + self.run[i] - 1) as f64 * self.dt;
                self.longest_s[i] = self.longest_s[i].max(len);
            } else {
                self.run[i] = 0;
            }
        }
    }

    /// The lines of `summary.json` `stuck`.
    pub fn summary(&self) -> runlog::StuckSummary {
        let (longest_s, longest_robot) = self.longest();
        runlog::StuckSummary {
            distance_m: STUCK_DISTANCE,
            window_s: STUCK_WINDOW_S,
            robots: self.robots(),
            episodes: self.episodes,
            total_s: self.total_s,
            longest_s,
            longest_robot,
        }
    }

    /// Robots that were ever stuck.
    pub fn robots(&self) -> usize {
        self.longest_s.iter().filter(|&&s| s > 0.0).count()
    }

    /// The longest episode of any robot, seconds, and that robot.
    pub fn longest(&self) -> (f64, u32) {
        self.longest_s.iter().enumerate().fold(
            (0.0, 0),
            |b, (i, &s)| if s > b.0 { (s, i as u32) } else { b },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_grazing_a_pillar_between_samples_is_found() {
        // Passing a pillar at 4 m/s; the closest approach (0.05 m, a contact) is mid-tick,
        // both ends are 0.12 m clear.
        let pillar = vec![Obstacle::Disc {
            center: vec![0.0, 0.0],
            radius: 0.2,
        }];
        let mut m = ObstacleMetrics::of(&pillar, 2, 0.2).expect("a pillar");
        let (p, v, a) = ([-0.2, 0.25], [4.0, 0.0], [0.0, 0.0]);
        m.observe_quadratic(0, 0.0, 0.1, &p, &v, &a);
        assert!((m.min_clearance - 0.05).abs() < 1e-9, "{}", m.min_clearance);
        assert!((m.min_time_s - 0.05).abs() < 1e-6);
        assert!(m.contacts.contains(&(0, 0)));
        // The samples at the tick ends alone see no contact.
        let mut ends = ObstacleMetrics::of(&pillar, 2, 0.2).expect("a pillar");
        ends.observe_positions(0, 0.0, &p);
        ends.observe_positions(0, 0.1, &[p[0] + 0.4, p[1]]);
        assert!(ends.contacts.is_empty());
    }

    #[test]
    fn a_robot_standing_short_of_its_goal_is_stuck_for_its_whole_stop() {
        let mut s = StuckMetrics::new(2, 4, 2, 0.1);
        // Robot 0 stands still for 5 s, then moves; robot 1 stands at its goal.
        for tick in 0..80 {
            let x0 = if tick < 50 {
                0.0
            } else {
                0.1 * (tick - 50) as f64
            };
            s.observe(&[x0, 0.0, 0.0, 0.0, 3.0, 3.0, 0.0, 0.0], &[false, true]);
        }
        assert_eq!(s.episodes, 1);
        assert_eq!(s.robots(), 1);
        let (longest, robot) = s.longest();
        assert_eq!(robot, 0);
        assert!((longest - 5.0).abs() < 0.15, "{longest}");
    }
}
