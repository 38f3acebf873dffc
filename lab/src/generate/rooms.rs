//! The families with static obstacles (issue 27): `corridor`, `doorway`, `pillars`. Planar
//! scenes in a closed room (four walls 0.2 m thick); pure functions of their parameters and
//! a seed, rounded as [`geometry`](super::geometry) rounds.

use planner::Obstacle;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

use super::geometry::{GeometryError, Placement, check_count, check_positive, round};

/// Thickness of the generated walls, m.
pub const WALL: f64 = 0.2;
/// Distance between neighbouring robots of the rows of `corridor` and `doorway`, m.
pub const ROW_SPACING: f64 = 1.0;
/// Rows of `corridor` and `doorway` have this many robots across (y), at most.
pub const ROW: usize = 5;
/// Least distance of a generated pillar to every start, goal, wall and other pillar, m.
pub const PILLAR_CLEARANCE: f64 = 0.6;

/// Robots and obstacles of a scene.
pub type Rooms = (Placement, Vec<Obstacle>);

/// The rooms of `starts` jittered by `jitter` (seeded) going to `goals` exactly.
fn placed(
    starts: &[[f64; 2]],
    goals: &[[f64; 2]],
    jitter: f64,
    seed: u64,
    obstacles: Vec<Obstacle>,
) -> Rooms {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let start = jittered(starts, jitter, &mut rng);
    (
        Placement {
            start,
            goal: exact(goals),
        },
        obstacles,
    )
}

fn wall(a: [f64; 2], b: [f64; 2]) -> Obstacle {
    Obstacle::Wall {
        from: a.iter().map(|v| round(*v)).collect(),
        to: b.iter().map(|v| round(*v)).collect(),
        thickness: WALL,
    }
}

/// The four walls of a room whose inner faces are at `x = +-hx`, `y = +-hy`.
fn room(hx: f64, hy: f64) -> Vec<Obstacle> {
    let (ox, oy) = (hx + 0.5 * WALL, hy + 0.5 * WALL);
    vec![
        wall([-ox, oy], [ox, oy]),
        wall([-ox, -oy], [ox, -oy]),
        wall([-ox, -oy], [-ox, oy]),
        wall([ox, -oy], [ox, oy]),
    ]
}

/// `n` starts in rows of [`ROW`] across y (spacing [`ROW_SPACING`]), the first column at
/// `x0`, the next ones `step` further each, moved by up to `jitter` (seeded).
fn rows(n: usize, x0: f64, step: f64) -> Vec<[f64; 2]> {
    let across = ROW.min(n.max(1));
    let y0 = -0.5 * (across - 1) as f64 * ROW_SPACING;
    (0..n)
        .map(|k| {
            let (col, row) = (k / across, k % across);
            [x0 + step * col as f64, y0 + ROW_SPACING * row as f64]
        })
        .collect()
}

fn jittered(points: &[[f64; 2]], jitter: f64, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    points
        .iter()
        .map(|p| {
            p.iter()
                .map(|c| {
                    round(
                        c + if jitter > 0.0 {
                            rng.random_range(-jitter..=jitter)
                        } else {
                            0.0
                        },
                    )
                })
                .collect()
        })
        .collect()
}

fn exact(points: &[[f64; 2]]) -> Vec<Vec<f64>> {
    points
        .iter()
        .map(|p| p.iter().map(|c| round(*c)).collect())
        .collect()
}

/// `corridor`: `n` robots on each side of a wall swap sides through a gap `gap` wide and
/// `length` long (two boxes), in a room 2.5 m plus the rows beyond each end of the corridor.
pub fn corridor(
    n: usize,
    gap: f64,
    length: f64,
    jitter: f64,
    seed: u64,
) -> Result<Rooms, GeometryError> {
    check_count("n", 2 * n)?;
    check_positive("gap", gap)?;
    check_positive("length", length)?;
    let cols = n.div_ceil(ROW);
    let x0 = 0.5 * length + 2.5;
    let left = rows(n, -x0, -ROW_SPACING);
    let starts: Vec<[f64; 2]> = left
        .iter()
        .copied()
        .chain(left.iter().map(|p| [-p[0], p[1]]))
        .collect();
    let goals: Vec<[f64; 2]> = starts.iter().map(|p| [-p[0], p[1]]).collect();
    let hx = x0 + (cols - 1) as f64 * ROW_SPACING + 2.0;
    let hy = (0.5 * (ROW - 1) as f64 * ROW_SPACING + 2.0).max(0.5 * gap + 2.0);
    let mut obstacles = room(hx, hy);
    let half = 0.5 * length;
    for (lo, hi) in [
        ([-half, 0.5 * gap], [half, hy]),
        ([-half, -hy], [half, -0.5 * gap]),
    ] {
        obstacles.push(Obstacle::Box {
            min: lo.iter().map(|v| round(*v)).collect(),
            max: hi.iter().map(|v| round(*v)).collect(),
        });
    }
    Ok(placed(&starts, &goals, jitter, seed, obstacles))
}

/// `doorway`: `n` robots cross from one room to the other through one door `door` wide in
/// the wall between them; the robots nearest the door go farthest (the first through do not
/// block it).
pub fn doorway(n: usize, door: f64, jitter: f64, seed: u64) -> Result<Rooms, GeometryError> {
    check_count("n", n)?;
    check_positive("door", door)?;
    let cols = n.div_ceil(ROW);
    let starts = rows(n, -3.0, -ROW_SPACING);
    let far = 3.0 + (cols - 1) as f64 * ROW_SPACING;
    // Column c (c = 0 nearest the door) goes to the column c farthest from it on the other side.
    let goals: Vec<[f64; 2]> = starts.iter().map(|p| [far - (-p[0] - 3.0), p[1]]).collect();
    let hx = far + 2.0;
    let hy = (0.5 * (ROW - 1) as f64 * ROW_SPACING + 2.0).max(0.5 * door + 2.0);
    let mut obstacles = room(hx, hy);
    let end = 0.5 * door + 0.5 * WALL;
    obstacles.push(wall([0.0, end], [0.0, hy]));
    obstacles.push(wall([0.0, -end], [0.0, -hy]));
    Ok(placed(&starts, &goals, jitter, seed, obstacles))
}

/// `pillars`: `n` robots on a square ring 0.8 m inside the walls of a `room` x `room` room
/// swap to the opposite point of the ring through `count` pillars of `radius` at seeded
/// places (at least [`PILLAR_CLEARANCE`] from every start, goal, wall and pillar).
pub fn pillars(
    n: usize,
    room_side: f64,
    count: usize,
    radius: f64,
    jitter: f64,
    seed: u64,
) -> Result<Rooms, GeometryError> {
    check_count("n", n)?;
    check_positive("room", room_side)?;
    check_positive("pillar-radius", radius)?;
    let h = 0.5 * room_side;
    let side = h - 0.8;
    let per = 8.0 * side;
    let ring: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let s = per * k as f64 / n as f64;
            if s < 2.0 * side {
                [-side + s, -side]
            } else if s < 4.0 * side {
                [side, -side + (s - 2.0 * side)]
            } else if s < 6.0 * side {
                [side - (s - 4.0 * side), side]
            } else {
                [-side, side - (s - 6.0 * side)]
            }
        })
        .collect();
    let goals: Vec<[f64; 2]> = (0..n).map(|k| ring[(k + n / 2) % n]).collect();
    let mut obstacles = room(h, h);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut placed: Vec<[f64; 2]> = Vec::new();
    let inner = h - radius - PILLAR_CLEARANCE;
    for _ in 0..count {
        let mut found = None;
        for _ in 0..super::geometry::MAX_ATTEMPTS {
            let c = [
                round(rng.random_range(-inner..=inner)),
                round(rng.random_range(-inner..=inner)),
            ];
            let far = |p: &[f64; 2], need: f64| (c[0] - p[0]).hypot(c[1] - p[1]) >= need;
            if ring.iter().all(|p| far(p, radius + PILLAR_CLEARANCE))
                && placed
                    .iter()
                    .all(|p| far(p, 2.0 * radius + PILLAR_CLEARANCE))
            {
                found = Some(c);
                break;
            }
        }
        let c = found.ok_or_else(|| GeometryError::Invalid {
            option: "pillars",
            reason: format!(
                "no room for pillar {} of {count} (radius {radius} m) at least \
                 {PILLAR_CLEARANCE} m from the robots and the other pillars",
                placed.len()
            ),
        })?;
        placed.push(c);
        obstacles.push(Obstacle::Disc {
            center: c.to_vec(),
            radius,
        });
    }
    let start = jittered(&ring, jitter, &mut rng);
    Ok((
        Placement {
            start,
            goal: exact(&goals),
        },
        obstacles,
    ))
}
