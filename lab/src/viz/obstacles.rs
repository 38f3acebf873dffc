//! A scenario's static obstacles as one Foxglove scene entity (`obstacles`, frame `world`):
//! discs and vertical cylinders as cylinders, spheres as spheres, walls as boxes along their
//! centre line with round ends (a wall is the set within `thickness / 2` of its segment),
//! boxes as boxes. Planar scenes draw them [`PLANAR_HEIGHT`] tall; in 3-D, cylinders and
//! walls stand from the floor to `ceiling`.

use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, Pose, Quaternion, SceneEntity, SpherePrimitive,
    Vector3,
};
use planner::Obstacle;

use super::scene::{WORLD_FRAME, stamp};

/// The entity id of the obstacles.
pub const OBSTACLES_ID: &str = "obstacles";
/// Height of an obstacle drawn in a planar scene, m.
pub const PLANAR_HEIGHT: f64 = 0.4;

const WALL: Color = Color {
    r: 0.35,
    g: 0.35,
    b: 0.38,
    a: 0.9,
};

fn pose(p: [f64; 3], yaw: f64) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 {
            x: p[0],
            y: p[1],
            z: p[2],
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: (0.5 * yaw).sin(),
            w: (0.5 * yaw).cos(),
        }),
    })
}

fn size(x: f64, y: f64, z: f64) -> Option<Vector3> {
    Some(Vector3 { x, y, z })
}

fn at(v: &[f64], i: usize) -> f64 {
    v.get(i).copied().unwrap_or(0.0)
}

/// An upright cylinder of `radius` around `(x, y)` from the floor up to `height`.
fn column(x: f64, y: f64, radius: f64, height: f64) -> CylinderPrimitive {
    CylinderPrimitive {
        pose: pose([x, y, 0.5 * height], 0.0),
        size: size(2.0 * radius, 2.0 * radius, height),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(WALL),
    }
}

/// The entity drawing `obstacles` (`None` when there are none), stamped `time_ns`.
pub fn entity(
    obstacles: &[Obstacle],
    spatial: bool,
    ceiling: f64,
    time_ns: u64,
) -> Option<SceneEntity> {
    if obstacles.is_empty() {
        return None;
    }
    let height = if spatial { ceiling } else { PLANAR_HEIGHT };
    let mut e = SceneEntity {
        timestamp: Some(stamp(time_ns)),
        frame_id: WORLD_FRAME.into(),
        id: OBSTACLES_ID.into(),
        ..Default::default()
    };
    for o in obstacles {
        match o {
            Obstacle::Disc { center, radius } | Obstacle::Cylinder { center, radius } => e
                .cylinders
                .push(column(at(center, 0), at(center, 1), *radius, height)),
            Obstacle::Sphere { center, radius } => e.spheres.push(SpherePrimitive {
                pose: pose([at(center, 0), at(center, 1), at(center, 2)], 0.0),
                size: size(2.0 * radius, 2.0 * radius, 2.0 * radius),
                color: Some(WALL),
            }),
            Obstacle::Wall {
                from,
                to,
                thickness,
            } => {
                let (dx, dy) = (at(to, 0) - at(from, 0), at(to, 1) - at(from, 1));
                let mid = [at(from, 0) + 0.5 * dx, at(from, 1) + 0.5 * dy, 0.5 * height];
                e.cubes.push(CubePrimitive {
                    pose: pose(mid, dy.atan2(dx)),
                    size: size(dx.hypot(dy), *thickness, height),
                    color: Some(WALL),
                });
                for end in [from, to] {
                    e.cylinders
                        .push(column(at(end, 0), at(end, 1), 0.5 * thickness, height));
                }
            }
            Obstacle::Box { min, max } => {
                let (lo, hi) = if spatial {
                    (
                        [at(min, 0), at(min, 1), at(min, 2)],
                        [at(max, 0), at(max, 1), at(max, 2)],
                    )
                } else {
                    (
                        [at(min, 0), at(min, 1), 0.0],
                        [at(max, 0), at(max, 1), height],
                    )
                };
                e.cubes.push(CubePrimitive {
                    pose: pose(
                        [
                            0.5 * (lo[0] + hi[0]),
                            0.5 * (lo[1] + hi[1]),
                            0.5 * (lo[2] + hi[2]),
                        ],
                        0.0,
                    ),
                    size: size(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]),
                    color: Some(WALL),
                });
            }
        }
    }
    Some(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shape_is_drawn_where_it_is() {
        let obstacles = vec![
            Obstacle::Disc {
                center: vec![1.0, 2.0],
                radius: 0.5,
            },
            Obstacle::Wall {
                from: vec![0.0, 0.0],
                to: vec![0.0, 4.0],
                thickness: 0.2,
            },
            Obstacle::Box {
                min: vec![2.0, 2.0],
                max: vec![3.0, 5.0],
            },
        ];
        assert!(entity(&[], false, 0.0, 0).is_none());
        let e = entity(&obstacles, false, 0.0, 7).expect("an entity");
        assert_eq!((e.id.as_str(), e.frame_id.as_str()), ("obstacles", "world"));
        // The disc and the wall's two round ends.
        assert_eq!(e.cylinders.len(), 3);
        let disc = &e.cylinders[0];
        let p = disc
            .pose
            .as_ref()
            .and_then(|p| p.position.as_ref())
            .expect("pose");
        assert_eq!((p.x, p.y), (1.0, 2.0));
        assert_eq!(disc.size.as_ref().map(|s| s.x), Some(1.0));
        // The wall: 4 m long along +y (yaw 90 degrees), 0.2 m thick, centred at (0, 2).
        let wall = &e.cubes[0];
        let s = wall.size.as_ref().expect("size");
        assert!((s.x - 4.0).abs() < 1e-12 && (s.y - 0.2).abs() < 1e-12);
        let q = wall
            .pose
            .as_ref()
            .and_then(|p| p.orientation.as_ref())
            .expect("q");
        assert!((q.z - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        let c = wall
            .pose
            .as_ref()
            .and_then(|p| p.position.as_ref())
            .expect("p");
        assert!((c.x - 0.0).abs() < 1e-12 && (c.y - 2.0).abs() < 1e-12);
        // The box: 1 x 3 m centred at (2.5, 3.5).
        let b = &e.cubes[1];
        let c = b
            .pose
            .as_ref()
            .and_then(|p| p.position.as_ref())
            .expect("p");
        assert_eq!((c.x, c.y), (2.5, 3.5));
        assert_eq!(b.size.as_ref().map(|s| (s.x, s.y)), Some((1.0, 3.0)));
    }
}
