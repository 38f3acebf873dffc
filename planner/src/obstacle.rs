//! Static obstacles and the one geometry of them: the signed distance of a point to each
//! shape, its gradient (the outward unit normal at the closest surface point) and its
//! Hessian. The game's obstacle penalty and clearance constraint, the safety filter's
//! obstacle barrier, the scenario's validation and the coordinator's continuous-time metric
//! all read this module, so "how far is a robot from a wall" has one definition.
//!
//! Every shape is convex, which the safety filter's argument needs (the closest-point
//! direction separates a convex obstacle from a point or a segment) and which makes the
//! signed distance convex (its Hessian positive semidefinite outside the shape).
//!
//! Shapes (`pos_dim` is 2 for planar models, 3 for the quadrotor):
//! - `disc` (2-D) / `sphere` (3-D): `center` (`pos_dim` numbers), `radius`;
//! - `cylinder` (3-D): a vertical cylinder from floor to ceiling, `center` (x, y), `radius`
//!   (its distance is the disc's in the x-y plane; in 2-D it is a disc);
//! - `wall`: a segment `from` -> `to` (x, y) of `thickness` (a capsule: the points within
//!   `thickness / 2` of the segment); in 3-D it is vertical, floor to ceiling;
//! - `box`: axis-aligned, `min` and `max` corners (`pos_dim` numbers each).

use serde::{Deserialize, Serialize};

/// Smallest distance used where a normal divides by a distance (a point on a disc's centre
/// or a wall's centre line: far inside, where any unit normal will do).
const TINY: f64 = 1e-12;

/// One static obstacle (`[[obstacles]]` of a scenario; field meanings in the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Obstacle {
    /// A disc (planar models): centre (2 numbers) and radius, metres.
    Disc {
        /// Centre.
        center: Vec<f64>,
        /// Radius (> 0).
        radius: f64,
    },
    /// A sphere (the quadrotor): centre (3 numbers) and radius, metres.
    Sphere {
        /// Centre.
        center: Vec<f64>,
        /// Radius (> 0).
        radius: f64,
    },
    /// A vertical cylinder, floor to ceiling: centre (x, y) and radius, metres.
    Cylinder {
        /// Centre in the x-y plane.
        center: Vec<f64>,
        /// Radius (> 0).
        radius: f64,
    },
    /// A wall segment of a thickness (floor to ceiling in 3-D): end points (x, y), metres.
    Wall {
        /// One end of the centre line.
        from: Vec<f64>,
        /// The other end.
        to: Vec<f64>,
        /// Thickness (> 0): the wall is the set within `thickness / 2` of the segment.
        thickness: f64,
    },
    /// An axis-aligned box: its lower and upper corners (`pos_dim` numbers each).
    Box {
        /// Lower corner.
        min: Vec<f64>,
        /// Upper corner (each coordinate above `min`'s).
        max: Vec<f64>,
    },
}

/// A point's relation to an obstacle: the signed distance `d` (negative inside), its
/// gradient `n` (the outward unit normal at the closest surface point, `closest = p - d n`)
/// and its Hessian `H` (row-major `dim x dim`; zero where the surface is flat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proximity {
    /// Signed distance, metres (negative inside).
    pub distance: f64,
    /// Gradient of the signed distance (unit length), first `dim` entries used.
    pub normal: [f64; 3],
    /// Hessian of the signed distance, row-major `dim x dim` in the first `dim * dim`.
    pub hessian: [f64; 9],
}

impl Proximity {
    /// The closest point of the obstacle's surface to `p` (`p - d n`).
    pub fn closest(&self, p: &[f64]) -> [f64; 3] {
        let mut q = [0.0; 3];
        for (a, pa) in p.iter().enumerate().take(3) {
            q[a] = pa - self.distance * self.normal[a];
        }
        q
    }
}

impl Obstacle {
    /// The shape's name in a scenario file.
    pub fn kind(&self) -> &'static str {
        match self {
            Obstacle::Disc { .. } => "disc",
            Obstacle::Sphere { .. } => "sphere",
            Obstacle::Cylinder { .. } => "cylinder",
            Obstacle::Wall { .. } => "wall",
            Obstacle::Box { .. } => "box",
        }
    }

    /// Signed distance, normal and Hessian at point `p` (`p.len()` is the position
    /// dimension, 2 or 3; the scenario's validation guarantees matching lengths).
    pub fn proximity(&self, p: &[f64]) -> Proximity {
        let dim = p.len().min(3);
        match self {
            Obstacle::Disc { center, radius } | Obstacle::Sphere { center, radius } => {
                round(p, center, dim.min(center.len()), *radius, dim)
            }
            Obstacle::Cylinder { center, radius } => round(p, center, 2, *radius, dim),
            Obstacle::Wall {
                from,
                to,
                thickness,
            } => wall(p, from, to, 0.5 * thickness, dim),
            Obstacle::Box { min, max } => cuboid(p, min, max, dim),
        }
    }

    /// Signed distance of `p` to the obstacle (negative inside).
    pub fn distance(&self, p: &[f64]) -> f64 {
        self.proximity(p).distance
    }

    /// Whether the obstacle covers every point of the axis-aligned box `[lo, hi]` (the
    /// scenario refuses an obstacle that swallows the whole arena). Exact for every shape:
    /// they are convex, so a box is inside when its corners are.
    pub fn covers_box(&self, lo: &[f64], hi: &[f64]) -> bool {
        let dim = lo.len().min(hi.len()).min(3);
        (0..1usize << dim).all(|corner| {
            let mut p = [0.0; 3];
            for a in 0..dim {
                p[a] = if corner >> a & 1 == 1 { hi[a] } else { lo[a] };
            }
            self.distance(&p[..dim]) <= 0.0
        })
    }
}

/// A disc, sphere or cylinder: distance to `center` over the first `axes` coordinates less
/// `radius`; Hessian `(I - n n') / r` on those axes.
fn round(p: &[f64], center: &[f64], axes: usize, radius: f64, dim: usize) -> Proximity {
    let mut v = [0.0; 3];
    for a in 0..axes {
        v[a] = p[a] - center[a];
    }
    point_like(&v, axes, radius, dim, &[])
}

/// The proximity to a point-like core at offset `v` (over `axes` coordinates) thickened by
/// `radius`; the Hessian of `|v|` is `(I - n n' - t t') / |v|` with `t` the unit vectors of
/// `flat` (directions along which the core extends, so the distance does not curve).
fn point_like(v: &[f64; 3], axes: usize, radius: f64, dim: usize, flat: &[[f64; 3]]) -> Proximity {
    let len = (0..axes).map(|a| v[a] * v[a]).sum::<f64>().sqrt();
    let mut normal = [0.0; 3];
    if len > TINY {
        for a in 0..axes {
            normal[a] = v[a] / len;
        }
    } else {
        normal[0] = 1.0;
    }
    let mut hessian = [0.0; 9];
    let l = len.max(TINY);
    for a in 0..axes {
        for b in 0..axes {
            let eye = if a == b { 1.0 } else { 0.0 };
            let along: f64 = flat.iter().map(|t| t[a] * t[b]).sum();
            hessian[a * dim + b] = (eye - normal[a] * normal[b] - along) / l;
        }
    }
    Proximity {
        distance: len - radius,
        normal,
        hessian,
    }
}

/// A wall: the segment `from -> to` in the x-y plane thickened by `half`.
fn wall(p: &[f64], from: &[f64], to: &[f64], half: f64, dim: usize) -> Proximity {
    let d = [to[0] - from[0], to[1] - from[1]];
    let dd = d[0] * d[0] + d[1] * d[1];
    let w = [p[0] - from[0], p[1] - from[1]];
    let s = if dd > 0.0 {
        ((w[0] * d[0] + w[1] * d[1]) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let v = [w[0] - s * d[0], w[1] - s * d[1], 0.0];
    let inner = s > 0.0 && s < 1.0;
    let len = dd.sqrt();
    let t = [d[0] / len.max(TINY), d[1] / len.max(TINY), 0.0];
    let along = [t];
    let mut prox = point_like(&v, 2, half, dim, if inner { &along } else { &[] });
    if (v[0] * v[0] + v[1] * v[1]).sqrt() <= TINY && len > 0.0 {
        // On the centre line: the normal is perpendicular to the wall.
        prox.normal = [-t[1], t[0], 0.0];
    }
    prox
}

/// An axis-aligned box: outside, the distance to the clamped point (curved only over the
/// axes where `p` is outside the slab); inside, the largest (negative) face distance.
fn cuboid(p: &[f64], min: &[f64], max: &[f64], dim: usize) -> Proximity {
    let mut v = [0.0; 3];
    let mut outside = false;
    for a in 0..dim {
        v[a] = p[a] - p[a].clamp(min[a], max[a]);
        outside |= v[a] != 0.0;
    }
    if outside {
        // Axes where p is inside the slab: the distance does not change along them.
        let mut flat = [[0.0; 3]; 3];
        let mut nflat = 0;
        for a in (0..dim).filter(|&a| v[a] == 0.0) {
            flat[nflat][a] = 1.0;
            nflat += 1;
        }
        return point_like(&v, dim, 0.0, dim, &flat[..nflat]);
    }
    let mut best = (f64::NEG_INFINITY, 0, 1.0);
    for a in 0..dim {
        for (gap, sign) in [(min[a] - p[a], -1.0), (p[a] - max[a], 1.0)] {
            if gap > best.0 {
                best = (gap, a, sign);
            }
        }
    }
    let mut normal = [0.0; 3];
    normal[best.1] = best.2;
    Proximity {
        distance: best.0,
        normal,
        hessian: [0.0; 9],
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a failed unwrap is the test failure
mod tests {
    use super::*;

    fn shapes2() -> Vec<Obstacle> {
        vec![
            Obstacle::Disc {
                center: vec![0.3, -0.2],
                radius: 0.5,
            },
            Obstacle::Wall {
                from: vec![-1.0, 0.0],
                to: vec![1.0, 0.5],
                thickness: 0.2,
            },
            Obstacle::Box {
                min: vec![-0.5, -0.3],
                max: vec![0.4, 0.6],
            },
            Obstacle::Cylinder {
                center: vec![0.1, 0.1],
                radius: 0.3,
            },
        ]
    }

    fn shapes3() -> Vec<Obstacle> {
        vec![
            Obstacle::Sphere {
                center: vec![0.3, -0.2, 1.0],
                radius: 0.5,
            },
            Obstacle::Cylinder {
                center: vec![0.1, 0.1],
                radius: 0.3,
            },
            Obstacle::Wall {
                from: vec![-1.0, 0.0],
                to: vec![1.0, 0.5],
                thickness: 0.2,
            },
            Obstacle::Box {
                min: vec![-0.5, -0.3, 0.0],
                max: vec![0.4, 0.6, 2.0],
            },
        ]
    }

    /// Gradient and Hessian against central differences at points on a grid around every
    /// shape (inside and outside), away from the sets where the distance is not smooth.
    fn check_fd(shapes: &[Obstacle], dim: usize) {
        let h = 1e-6;
        let mut checked = 0;
        for o in shapes {
            for idx in 0..7usize.pow(dim as u32) {
                let mut p = [0.0; 3];
                let mut r = idx;
                for c in p.iter_mut().take(dim) {
                    *c = -1.37 + 0.43 * (r % 7) as f64;
                    r /= 7;
                }
                if dim == 3 {
                    p[2] += 1.0;
                }
                let base = o.proximity(&p[..dim]);
                let n2: f64 = base.normal[..dim].iter().map(|v| v * v).sum();
                assert!((n2 - 1.0).abs() < 1e-12, "{o:?} normal not unit at {p:?}");
                let q = base.closest(&p[..dim]);
                assert!(
                    o.distance(&q[..dim]).abs() < 1e-9,
                    "closest point off the surface"
                );
                for a in 0..dim {
                    let (mut pp, mut pm) = (p, p);
                    pp[a] += h;
                    pm[a] -= h;
                    let (fp, fm) = (o.proximity(&pp[..dim]), o.proximity(&pm[..dim]));
                    let g = (fp.distance - fm.distance) / (2.0 * h);
                    // Skip kinks (a box's inside medial planes, a disc's centre).
                    let smooth = (0..dim).all(|b| {
                        (fp.normal[b] - fm.normal[b]).abs() < 1e-3
                            && (fp.normal[b] - base.normal[b]).abs() < 1e-3
                    });
                    if !smooth {
                        continue;
                    }
                    assert!(
                        (g - base.normal[a]).abs() < 1e-6,
                        "{o:?} at {p:?} axis {a}: gradient {} vs fd {g}",
                        base.normal[a]
                    );
                    for b in 0..dim {
                        let hd = (fp.normal[b] - fm.normal[b]) / (2.0 * h);
                        assert!(
                            (hd - base.hessian[a * dim + b]).abs() < 1e-4,
                            "{o:?} at {p:?} H[{a}{b}]: {} vs fd {hd}",
                            base.hessian[a * dim + b]
                        );
                    }
                    checked += 1;
                }
            }
        }
        assert!(
            checked > shapes.len() * 7usize.pow(dim as u32),
            "{checked} checks"
        );
    }

    #[test]
    fn planar_distances_match_finite_differences() {
        check_fd(&shapes2(), 2);
    }

    #[test]
    fn spatial_distances_match_finite_differences() {
        check_fd(&shapes3(), 3);
    }

    #[test]
    fn distances_have_the_right_values_and_signs() {
        let disc = &shapes2()[0];
        assert!((disc.distance(&[1.3, -0.2]) - 0.5).abs() < 1e-15);
        assert!((disc.distance(&[0.3, -0.2]) + 0.5).abs() < 1e-15);
        let wall = Obstacle::Wall {
            from: vec![0.0, 0.0],
            to: vec![2.0, 0.0],
            thickness: 0.4,
        };
        assert!((wall.distance(&[1.0, 1.0]) - 0.8).abs() < 1e-15);
        assert!((wall.distance(&[3.0, 0.0]) - 0.8).abs() < 1e-15);
        assert!((wall.distance(&[1.0, 0.0]) + 0.2).abs() < 1e-15);
        let b = &shapes2()[2];
        assert!((b.distance(&[1.4, 1.6]) - 2f64.sqrt()).abs() < 1e-12);
        assert!((b.distance(&[0.3, 0.0]) + 0.1).abs() < 1e-15);
        assert!(b.covers_box(&[-0.4, -0.2], &[0.3, 0.5]));
        assert!(!b.covers_box(&[-0.4, -0.2], &[0.5, 0.5]));
    }

    #[test]
    fn scenario_syntax_round_trips_and_rejects_unknown_fields() {
        let text = r#"kind = "wall"
from = [0.0, 0.0]
to = [1.0, 0.0]
thickness = 0.2
"#;
        let w: Obstacle = toml::from_str(text).unwrap();
        assert_eq!(w.kind(), "wall");
        let bad = format!("{text}height = 2.0\n");
        let err = toml::from_str::<Obstacle>(&bad).unwrap_err().to_string();
        assert!(err.contains("height"), "{err}");
    }
}
