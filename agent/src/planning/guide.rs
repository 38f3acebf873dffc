//! Guidance around the static obstacles ([`planner::guidance`]): while a player's straight
//! line to its goal is blocked, its goal in the ego's game is a waypoint on the shortest way
//! around the obstacles, at most [`GUIDE_REACH`] of path ahead. Applied to every player of
//! the game (the ego predicts that the others go around the walls as it does), before the
//! right-hand rule of [`crate::detour`], which then turns relative to the waypoint. Planar
//! models only; a scenario without obstacles is untouched.

use std::collections::BTreeMap;

use planner::Obstacle;
use planner::guidance::DistanceField;
use scenario::Scenario;

/// Path length ahead of the robot of its waypoint, m (about the game's 2 s of look-ahead at
/// cruising speed).
pub const GUIDE_REACH: f64 = 2.0;
/// Margin of the arena (the grid of the distance fields) around every start, goal and
/// obstacle, m.
const ARENA_MARGIN: f64 = 1.0;

/// The fields of the goals met so far (computed on first need), and what they need.
#[derive(Debug)]
pub(super) struct Guide {
    obstacles: Vec<Obstacle>,
    goals: Vec<[f64; 2]>,
    lo: [f64; 2],
    hi: [f64; 2],
    inflate: f64,
    fields: BTreeMap<usize, DistanceField>,
}

impl Guide {
    /// The guide of a scenario: `None` without obstacles or for a 3-D model.
    pub(super) fn of(sc: &Scenario) -> Option<Self> {
        if sc.obstacles.is_empty() || sc.pos_dim() != 2 {
            return None;
        }
        let goals: Vec<[f64; 2]> = (0..sc.n_robots())
            .map(|i| {
                let g = sc.goal_state(i);
                [g[0], g[1]]
            })
            .collect();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let mut grow = |p: &[f64], r: f64| {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a] - r);
                hi[a] = hi[a].max(p[a] + r);
            }
        };
        for i in 0..sc.n_robots() {
            grow(&sc.start_state(i), 0.0);
            grow(&sc.goal_state(i), 0.0);
        }
        for o in &sc.obstacles {
            match o {
                Obstacle::Disc { center, radius }
                | Obstacle::Sphere { center, radius }
                | Obstacle::Cylinder { center, radius } => grow(center, *radius),
                Obstacle::Wall {
                    from,
                    to,
                    thickness,
                } => {
                    grow(from, 0.5 * thickness);
                    grow(to, 0.5 * thickness);
                }
                Obstacle::Box { min, max } => {
                    grow(min, 0.0);
                    grow(max, 0.0);
                }
            }
        }
        let params = sc.obstacle_params();
        Some(Self {
            obstacles: sc.obstacles.clone(),
            goals,
            lo: [lo[0] - ARENA_MARGIN, lo[1] - ARENA_MARGIN],
            hi: [hi[0] + ARENA_MARGIN, hi[1] + ARENA_MARGIN],
            inflate: params.radius.max(sc.sim.collision_radius),
            fields: BTreeMap::new(),
        })
    }

    /// The game goal position of robot `j` at position `p` (x, y), when it is a waypoint.
    pub(super) fn waypoint(&mut self, j: usize, p: [f64; 2]) -> Option<[f64; 2]> {
        let (obstacles, goals, lo, hi, inflate) =
            (&self.obstacles, &self.goals, self.lo, self.hi, self.inflate);
        let field = self
            .fields
            .entry(j)
            .or_insert_with(|| DistanceField::new(obstacles, goals[j], lo, hi, inflate));
        field.waypoint(obstacles, p, GUIDE_REACH)
    }
}
