//! The start and goal positions of the generated families: pure functions of their
//! parameters and a seed (ChaCha8, as `scenario`'s grid permutation), so that the same
//! arguments always give the same scene.
//!
//! Coordinates are rounded to 0.1 mm ([`DECIMALS`]) before anything checks them, so that
//! what the tests and the rejection sampling see is exactly what the file says.

use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// Decimals of every written coordinate (0.1 mm).
pub const DECIMALS: usize = 4;
/// Candidates drawn per robot by the rejection sampling of [`random_box`] before it gives up.
pub const MAX_ATTEMPTS: usize = 10_000;
/// Coverage (the robots' disks of diameter `min_separation` over the box area) above which
/// random sequential placement jams: about 0.547 for disks; quoted in the error.
pub const JAMMING_COVERAGE: f64 = 0.547;

/// A family's parameters are out of range, or its robots cannot be placed.
#[derive(Debug, Error, PartialEq)]
pub enum GeometryError {
    /// An option has an invalid value.
    #[error("--{option}: {reason}")]
    Invalid {
        /// The command-line option (without `--`).
        option: &'static str,
        /// Why.
        reason: String,
    },
    /// The rejection sampling of a box found no free place for a robot.
    #[error(
        "cannot place robot {robot} of {n} at least {min_separation} m from the others in a \
         {side:.3} m box after {MAX_ATTEMPTS} attempts (coverage {coverage:.3}; random \
         placement jams near {JAMMING_COVERAGE}): lower --density or --min-separation"
    )]
    Crowded {
        /// The robot that found no place (0-based).
        robot: usize,
        /// Robots asked for.
        n: usize,
        /// The separation asked for, m.
        min_separation: f64,
        /// Side of the box, m.
        side: f64,
        /// `density * pi * min_separation^2 / 4`.
        coverage: f64,
    },
}

/// Explicit start and goal positions (one entry of `pos_dim` numbers per robot).
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// Start positions.
    pub start: Vec<Vec<f64>>,
    /// Goal positions.
    pub goal: Vec<Vec<f64>>,
}

impl Placement {
    /// The longest straight move of a robot from its start to its goal, m: the distance the
    /// slowest robot must at least cross.
    pub fn longest_move(&self) -> f64 {
        self.start
            .iter()
            .zip(&self.goal)
            .map(|(s, g)| dist_sq(s, g))
            .fold(0.0, f64::max)
            .sqrt()
    }

    /// The same placement at altitude `z` (a third coordinate): planar families for the
    /// quadrotor.
    pub fn lifted(mut self, z: f64) -> Self {
        for p in self.start.iter_mut().chain(self.goal.iter_mut()) {
            p.push(z);
        }
        self
    }
}

/// Rounds to [`DECIMALS`] (and turns `-0` into `0`, so that files do not say `-0.0000`).
pub fn round(v: f64) -> f64 {
    let scale = 10f64.powi(DECIMALS as i32);
    (v * scale).round() / scale + 0.0
}

/// Checks that `value` is a finite number above zero.
pub fn check_positive(option: &'static str, value: f64) -> Result<(), GeometryError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(GeometryError::Invalid {
            option,
            reason: format!("must be a finite number above 0, got {value}"),
        })
    }
}

/// Checks a robot count: at least 2 (a scene of one robot has nothing to avoid).
pub fn check_count(option: &'static str, n: usize) -> Result<(), GeometryError> {
    if (2..=scenario::MAX_ROBOTS).contains(&n) {
        Ok(())
    } else {
        Err(GeometryError::Invalid {
            option,
            reason: format!("must be in 2..={}, got {n}", scenario::MAX_ROBOTS),
        })
    }
}

/// Checks a jitter: `0 <= jitter < spacing / 4` (the bound of `scenario`'s `grid.jitter`, so
/// that a perturbation never moves a robot halfway to its neighbour).
pub fn check_jitter(jitter: f64, spacing: f64) -> Result<(), GeometryError> {
    if jitter.is_finite() && jitter >= 0.0 && jitter < 0.25 * spacing {
        Ok(())
    } else {
        Err(GeometryError::Invalid {
            option: "jitter",
            reason: format!(
                "must be >= 0 and below a quarter of --spacing {spacing}, got {jitter}"
            ),
        })
    }
}

/// The antipodal circle: `n` robots on a circle centred at the origin whose neighbours are
/// `spacing` apart along the circle (radius `n * spacing / (2 pi)`); robot `k` starts at angle
/// `2 pi k / n` and goes to the antipodal point. With `jitter > 0` each start coordinate moves
/// by a uniform offset in `[-jitter, jitter]` m and each goal moves along the circle by an arc
/// uniform in `[-jitter, jitter]` m (drawn per robot: start x, start y, goal arc), which
/// breaks the exact symmetry of the swap; with `jitter = 0` every goal is exactly minus its
/// start.
pub fn circle(n: usize, spacing: f64, jitter: f64, seed: u64) -> Result<Placement, GeometryError> {
    check_count("n", n)?;
    check_positive("spacing", spacing)?;
    check_jitter(jitter, spacing)?;
    let radius = n as f64 * spacing / std::f64::consts::TAU;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let offset = |rng: &mut ChaCha8Rng| {
        if jitter > 0.0 {
            rng.random_range(-jitter..=jitter)
        } else {
            0.0
        }
    };
    let (mut start, mut goal) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n {
        let angle = std::f64::consts::TAU * k as f64 / n as f64;
        let (dx, dy) = (offset(&mut rng), offset(&mut rng));
        let goal_angle = angle + offset(&mut rng) / radius;
        start.push(vec![
            round(radius * angle.cos() + dx),
            round(radius * angle.sin() + dy),
        ]);
        // Minus the (perturbed) start direction: exactly antipodal when nothing is perturbed.
        goal.push(vec![
            round(-radius * goal_angle.cos()),
            round(-radius * goal_angle.sin()),
        ]);
    }
    Ok(Placement { start, goal })
}

/// A random permutation in a box: `n` positions drawn uniformly in the square of side
/// `sqrt(n / density)` centred at the origin, each at least `min_separation` from every
/// earlier one (seeded rejection sampling, [`MAX_ATTEMPTS`] candidates per robot); the goals
/// are a seeded random permutation of the same positions (as `scenario`'s grid swap), so goals
/// are as far apart as starts.
pub fn random_box(
    n: usize,
    density: f64,
    min_separation: f64,
    seed: u64,
) -> Result<Placement, GeometryError> {
    check_count("n", n)?;
    check_positive("density", density)?;
    check_positive("min-separation", min_separation)?;
    let side = (n as f64 / density).sqrt();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let min_sq = min_separation * min_separation;
    let mut start: Vec<Vec<f64>> = Vec::with_capacity(n);
    for robot in 0..n {
        let mut placed = false;
        for _ in 0..MAX_ATTEMPTS {
            let p = vec![
                round(rng.random_range(-0.5 * side..=0.5 * side)),
                round(rng.random_range(-0.5 * side..=0.5 * side)),
            ];
            if start.iter().all(|q| dist_sq(q, &p) >= min_sq) {
                start.push(p);
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(GeometryError::Crowded {
                robot,
                n,
                min_separation,
                side,
                coverage: density * std::f64::consts::PI * min_sq / 4.0,
            });
        }
    }
    let mut perm: Vec<usize> = (0..n).collect();
    rand::seq::SliceRandom::shuffle(perm.as_mut_slice(), &mut rng);
    let goal = perm.iter().map(|&j| start[j].clone()).collect();
    Ok(Placement { start, goal })
}

/// Two streams crossing at right angles at the origin: `n` robots in single file on the x
/// axis travelling in +x (robots `0..n`) and `n` on the y axis travelling in +y (robots
/// `n..2n`), `spacing` apart within a stream. The front robot of each stream starts `spacing`
/// before the crossing; every stream moves as a whole by `(n + 1) * spacing`, so its front
/// robot ends `n * spacing` past the crossing and its last one `spacing` past it, and both
/// streams reach the crossing at the same time. Starts move by a seeded uniform offset in
/// `[-jitter, jitter]` m per coordinate.
pub fn streams(n: usize, spacing: f64, jitter: f64, seed: u64) -> Result<Placement, GeometryError> {
    check_count("n", n)?;
    check_positive("spacing", spacing)?;
    check_jitter(jitter, spacing)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut start, mut goal) = (Vec::with_capacity(2 * n), Vec::with_capacity(2 * n));
    for axis in 0..2 {
        for k in 0..n {
            let from = -(spacing + k as f64 * spacing);
            let to = from + (n + 1) as f64 * spacing;
            let mut s = [0.0; 2];
            let mut g = [0.0; 2];
            s[axis] = from;
            g[axis] = to;
            if jitter > 0.0 {
                for c in &mut s {
                    *c += rng.random_range(-jitter..=jitter);
                }
            }
            start.push(s.iter().map(|&c| round(c)).collect());
            goal.push(g.iter().map(|&c| round(c)).collect());
        }
    }
    Ok(Placement { start, goal })
}

/// Squared distance of two positions.
pub fn dist_sq(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

/// The smallest distance between two of `points` (infinite for fewer than two).
pub fn min_separation(points: &[Vec<f64>]) -> f64 {
    let mut best = f64::INFINITY;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            best = best.min(dist_sq(a, b));
        }
    }
    best.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exact_circle_is_antipodal_with_the_asked_spacing() -> Result<(), GeometryError> {
        let p = circle(16, 0.8, 0.0, 1)?;
        assert_eq!((p.start.len(), p.goal.len()), (16, 16));
        for (s, g) in p.start.iter().zip(&p.goal) {
            assert_eq!(g, &vec![-s[0] + 0.0, -s[1] + 0.0], "goal is not antipodal");
        }
        let radius = 16.0 * 0.8 / std::f64::consts::TAU;
        // Neighbours 0.8 m apart along the circle: the chord is a little shorter.
        let chord = 2.0 * radius * (std::f64::consts::PI / 16.0).sin();
        assert!((min_separation(&p.start) - chord).abs() < 1e-3);
        assert!(chord > 0.79 && chord < 0.8);
        Ok(())
    }

    #[test]
    fn a_jittered_circle_moves_within_the_jitter_and_depends_on_the_seed()
    -> Result<(), GeometryError> {
        let exact = circle(32, 0.8, 0.0, 1)?;
        let a = circle(32, 0.8, 0.02, 1)?;
        assert_eq!(a, circle(32, 0.8, 0.02, 1)?, "not deterministic");
        assert_ne!(a, circle(32, 0.8, 0.02, 2)?, "the seed changes nothing");
        assert_ne!(a, exact);
        for (j, e) in a.start.iter().zip(&exact.start) {
            assert!(dist_sq(j, e).sqrt() <= 0.02 * 2f64.sqrt() + 1e-4);
        }
        for (j, e) in a.goal.iter().zip(&exact.goal) {
            assert!(dist_sq(j, e).sqrt() <= 0.02 + 1e-4);
        }
        Ok(())
    }

    #[test]
    fn a_box_keeps_the_separation_and_its_goals_permute_its_starts() -> Result<(), GeometryError> {
        let p = random_box(100, 1.0, 0.6, 3)?;
        assert_eq!((p.start.len(), p.goal.len()), (100, 100));
        assert!(min_separation(&p.start) >= 0.6);
        let side = 10.0;
        assert!(p.start.iter().flatten().all(|c| c.abs() <= side / 2.0));
        let mut s = p.start.clone();
        let mut g = p.goal.clone();
        s.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        g.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        assert_eq!(s, g, "goals are not a permutation of the starts");
        assert_ne!(p.start, p.goal, "the identity permutation");
        assert_eq!(p, random_box(100, 1.0, 0.6, 3)?, "not deterministic");
        assert_ne!(p, random_box(100, 1.0, 0.6, 4)?);
        Ok(())
    }

    #[test]
    fn a_box_too_crowded_for_the_separation_is_an_error() {
        // 4 robots per m^2 at 1 m apart: coverage 3.1, impossible.
        match random_box(50, 4.0, 1.0, 1) {
            Err(GeometryError::Crowded { n: 50, robot, .. }) => assert!(robot < 50),
            other => panic!("expected Crowded, got {other:?}"),
        }
    }

    #[test]
    fn streams_cross_at_right_angles_keeping_their_order() -> Result<(), GeometryError> {
        let p = streams(4, 1.0, 0.0, 1)?;
        assert_eq!(p.start.len(), 8);
        for k in 0..4 {
            let (a, b) = (k, 4 + k);
            // Stream A on the x axis going +x, stream B on the y axis going +y, 5 m each.
            assert_eq!(p.start[a][1], 0.0);
            assert_eq!(p.goal[a][1], 0.0);
            assert_eq!(p.goal[a][0] - p.start[a][0], 5.0);
            assert_eq!(p.start[b][0], 0.0);
            assert_eq!(p.goal[b][1] - p.start[b][1], 5.0);
            assert!(p.start[a][0] < 0.0 && p.start[b][1] < 0.0);
        }
        assert_eq!(p.start[0], vec![-1.0, 0.0]);
        assert_eq!(p.goal[3], vec![1.0, 0.0]);
        // Within a stream `spacing` apart; the two front robots sqrt(2) spacing apart.
        assert!((min_separation(&p.start) - 1.0).abs() < 1e-9);
        assert!((min_separation(&p.goal) - 1.0).abs() < 1e-9);
        assert!((dist_sq(&p.start[0], &p.start[4]) - 2.0).abs() < 1e-9);
        Ok(())
    }

    #[test]
    fn bad_parameters_name_the_option() {
        let option = |e: GeometryError| match e {
            GeometryError::Invalid { option, .. } => option,
            other => panic!("{other}"),
        };
        assert_eq!(circle(1, 0.8, 0.0, 1).map_err(option), Err("n"));
        assert_eq!(circle(8, -0.8, 0.0, 1).map_err(option), Err("spacing"));
        assert_eq!(circle(8, 0.8, 0.3, 1).map_err(option), Err("jitter"));
        assert_eq!(random_box(8, 0.0, 0.5, 1).map_err(option), Err("density"));
        assert_eq!(
            random_box(8, 1.0, f64::NAN, 1).map_err(option),
            Err("min-separation")
        );
        assert_eq!(streams(3, 1.0, -0.1, 1).map_err(option), Err("jitter"));
    }

    #[test]
    fn longest_move_and_lifting() -> Result<(), GeometryError> {
        let p = streams(2, 1.0, 0.0, 1)?;
        // Every robot of a stream moves (n + 1) spacing.
        assert_eq!(p.longest_move(), 3.0);
        let radius = 16.0 * 0.8 / std::f64::consts::TAU;
        assert!((circle(16, 0.8, 0.0, 1)?.longest_move() - 2.0 * radius).abs() < 1e-3);
        let q = p.lifted(1.0);
        assert!(
            q.start
                .iter()
                .chain(&q.goal)
                .all(|v| v.len() == 3 && v[2] == 1.0)
        );
        assert_eq!(round(-0.00001), 0.0);
        assert!(round(-0.00001).is_sign_positive());
        Ok(())
    }
}
