//! Guidance around static obstacles: the shortest way to a goal around the walls, as a
//! waypoint for the local game.
//!
//! The game's horizon (2 s) sees a wall between a robot and its goal as a cost to push
//! against: a robot whose goal is straight through a wall stops at the wall (a local minimum
//! of its cost), and no selection of players or right-hand rule gets it to the door. So each
//! robot's game goal is, while its straight line to the goal is blocked, a *waypoint* on the
//! shortest path around the obstacles: a [`DistanceField`] of the path length to the goal is
//! computed once per goal (Dijkstra on an 8-connected grid of [`CELL`] metres over the arena,
//! cells within the inflation distance of an obstacle blocked), and the waypoint is the
//! farthest point of the field's descent from the robot, within `reach` of path length, that
//! the robot sees with that clearance. Where the straight line to the goal is clear the goal
//! itself is used, so open space is unchanged. Planar (the x-y plane); a pure function of
//! the obstacles, the goal and the position, so runs stay reproducible.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::obstacle::Obstacle;

/// Grid cell of the distance field, metres (at most [`MAX_CELLS`] cells: coarser beyond).
pub const CELL: f64 = 0.1;
/// Largest number of cells of a field.
pub const MAX_CELLS: usize = 250_000;
/// Spacing of the clearance checks along a line of sight, metres.
const SIGHT_STEP: f64 = 0.05;

/// The path length to one goal around the obstacles, on a grid (module docs).
#[derive(Debug, Clone)]
pub struct DistanceField {
    lo: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    /// Path length to the goal per cell (`INFINITY`: blocked or unreachable).
    dist: Vec<f64>,
    goal: [f64; 2],
    inflate: f64,
}

#[derive(PartialEq)]
struct Entry(f64, usize);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        // A min-heap on the distance.
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

impl DistanceField {
    /// The field of `goal` over the box `[lo, hi]` (x-y), cells within `inflate` of an
    /// obstacle blocked.
    pub fn new(
        obstacles: &[Obstacle],
        goal: [f64; 2],
        lo: [f64; 2],
        hi: [f64; 2],
        inflate: f64,
    ) -> Self {
        let (w, h) = ((hi[0] - lo[0]).max(CELL), (hi[1] - lo[1]).max(CELL));
        let cell = CELL.max((w * h / MAX_CELLS as f64).sqrt());
        let (nx, ny) = (
            (w / cell).ceil() as usize + 1,
            (h / cell).ceil() as usize + 1,
        );
        let mut field = Self {
            lo,
            cell,
            nx,
            ny,
            dist: vec![f64::INFINITY; nx * ny],
            goal,
            inflate,
        };
        let blocked: Vec<bool> = (0..nx * ny)
            .map(|c| {
                let p = field.center(c);
                obstacles.iter().any(|o| o.distance(&p) < inflate)
            })
            .collect();
        let mut heap = BinaryHeap::new();
        let start = field.index(goal);
        field.dist[start] = 0.0;
        heap.push(Entry(0.0, start));
        let diag = std::f64::consts::SQRT_2 * cell;
        while let Some(Entry(d, c)) = heap.pop() {
            if d > field.dist[c] {
                continue;
            }
            let (cx, cy) = ((c % nx) as isize, (c / nx) as isize);
            for (dx, dy) in NEIGHBOURS {
                let (x, y) = (cx + dx, cy + dy);
                if x < 0 || y < 0 || x >= nx as isize || y >= ny as isize {
                    continue;
                }
                let next = y as usize * nx + x as usize;
                if blocked[next] {
                    continue;
                }
                let nd = d + if dx != 0 && dy != 0 { diag } else { cell };
                if nd < field.dist[next] {
                    field.dist[next] = nd;
                    heap.push(Entry(nd, next));
                }
            }
        }
        field
    }

    fn center(&self, c: usize) -> [f64; 2] {
        [
            self.lo[0] + (c % self.nx) as f64 * self.cell,
            self.lo[1] + (c / self.nx) as f64 * self.cell,
        ]
    }

    fn index(&self, p: [f64; 2]) -> usize {
        let x = ((p[0] - self.lo[0]) / self.cell)
            .round()
            .clamp(0.0, (self.nx - 1) as f64);
        let y = ((p[1] - self.lo[1]) / self.cell)
            .round()
            .clamp(0.0, (self.ny - 1) as f64);
        y as usize * self.nx + x as usize
    }

    /// The path length from `p` to the goal (through the nearest reachable cell within two
    /// cells of `p`; `INFINITY` if none).
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        self.nearest_reachable(p)
            .map_or(f64::INFINITY, |c| self.dist[c])
    }

    fn nearest_reachable(&self, p: [f64; 2]) -> Option<usize> {
        let c = self.index(p);
        if self.dist[c].is_finite() {
            return Some(c);
        }
        let (cx, cy) = ((c % self.nx) as isize, (c / self.nx) as isize);
        let mut best: Option<(f64, usize)> = None;
        for dy in -3..=3isize {
            for dx in -3..=3isize {
                let (x, y) = (cx + dx, cy + dy);
                if x < 0 || y < 0 || x >= self.nx as isize || y >= self.ny as isize {
                    continue;
                }
                let n = y as usize * self.nx + x as usize;
                let d = self.dist[n];
                if d.is_finite() && best.is_none_or(|b| d < b.0) {
                    best = Some((d, n));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// The game goal position for a robot at `p` (module docs): `None` when the straight
    /// line to the goal keeps the sight clearance from every obstacle (or no path is known),
    /// else the farthest visible point of the descent within `reach` of path length. The
    /// sight clearance is the inflation distance, or the robot's own distance to the nearest
    /// obstacle when it is closer (a robot pressed against a wall still sees along it;
    /// without this, nothing would be visible from there and it slid along the wall of a
    /// doorway for the whole run).
    pub fn waypoint(&self, obstacles: &[Obstacle], p: [f64; 2], reach: f64) -> Option<[f64; 2]> {
        let own = obstacles
            .iter()
            .map(|o| o.distance(&p))
            .fold(f64::INFINITY, f64::min);
        let sight = self.inflate.min(own - 1e-9);
        if clear_line(obstacles, p, self.goal, sight) {
            return None;
        }
        let mut c = self.nearest_reachable(p)?;
        let mut travelled = 0.0;
        let (mut best, mut first) = (None, None);
        while travelled < reach && self.dist[c] > 0.0 {
            let (cx, cy) = ((c % self.nx) as isize, (c / self.nx) as isize);
            let next = NEIGHBOURS
                .iter()
                .filter_map(|(dx, dy)| {
                    let (x, y) = (cx + dx, cy + dy);
                    (x >= 0 && y >= 0 && x < self.nx as isize && y < self.ny as isize)
                        .then(|| y as usize * self.nx + x as usize)
                })
                .min_by(|a, b| self.dist[*a].total_cmp(&self.dist[*b]))?;
            if self.dist[next] >= self.dist[c] {
                break;
            }
            travelled += self.dist[c] - self.dist[next];
            c = next;
            let q = self.center(c);
            first = first.or(Some(q));
            if clear_line(obstacles, p, q, sight) {
                best = Some(q);
            }
        }
        // Nothing of the descent in sight (a robot in a corner): its first cell, next to it.
        best.or(first)
    }
}

const NEIGHBOURS: [(isize, isize); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// Whether every point of the segment `a -> b` is at least `clearance` from every obstacle
/// (checked every [`SIGHT_STEP`]).
pub fn clear_line(obstacles: &[Obstacle], a: [f64; 2], b: [f64; 2], clearance: f64) -> bool {
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    let steps = (len / SIGHT_STEP).ceil().max(1.0) as usize;
    (0..=steps).all(|s| {
        let t = s as f64 / steps as f64;
        let q = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
        obstacles.iter().all(|o| o.distance(&q) >= clearance)
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a failed unwrap is the test failure
mod tests {
    use super::*;

    /// A wall across the arena with a door at its top end.
    fn wall_with_door() -> Vec<Obstacle> {
        vec![Obstacle::Wall {
            from: vec![0.0, -5.0],
            to: vec![0.0, 2.0],
            thickness: 0.2,
        }]
    }

    #[test]
    fn a_blocked_robot_is_led_to_the_door_and_an_open_one_straight_home() {
        let obs = wall_with_door();
        let f = DistanceField::new(&obs, [3.0, 0.0], [-5.0, -5.0], [5.0, 5.0], 0.3);
        // Behind the wall: the path goes over its end (y > 2.1 + 0.3).
        let d = f.distance([-3.0, 0.0]);
        let around = (3.0f64.hypot(2.4)) * 2.0;
        assert!(
            d > around && d < around * 1.1,
            "path length {d} vs {around}"
        );
        let w = f.waypoint(&obs, [-3.0, 0.0], 2.0).unwrap();
        assert!(
            w[1] > 0.5 && w[0] > -3.0,
            "waypoint {w:?} heads for the door"
        );
        assert!(clear_line(&obs, [-3.0, 0.0], w, 0.3));
        // In sight of the goal: no waypoint.
        assert_eq!(f.waypoint(&obs, [1.0, -3.0], 2.0), None);
        // Pressed against the wall (closer than the inflation) below the door: it still sees
        // along the wall, and its waypoint is up toward the door's end, not through it.
        let w = f.waypoint(&obs, [-0.22, 0.5], 2.0).unwrap();
        assert!(w[1] > 1.0 && w[0] < -0.1, "waypoint {w:?} from the wall");
        // Following the waypoints gets there.
        let mut p = [-3.0, 0.0];
        for _ in 0..100 {
            match f.waypoint(&obs, p, 2.0) {
                Some(w) => {
                    let (dx, dy) = (w[0] - p[0], w[1] - p[1]);
                    let l = dx.hypot(dy).max(1e-9);
                    p = [p[0] + 0.2 * dx / l, p[1] + 0.2 * dy / l];
                }
                None => break,
            }
        }
        assert!(clear_line(&obs, p, [3.0, 0.0], 0.3), "stuck at {p:?}");
    }
}
