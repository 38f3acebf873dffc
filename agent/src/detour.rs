//! Liveness in jams: a right-hand rule for the ego's goal in its own game.
//!
//! The safety filter keeps every pair able to stop apart, so a dense symmetric crowd (the
//! centre of an antipodal swap of 128 robots) can freeze: every robot's game pulls it
//! straight through the others and its filter holds it. A robot that has been *stalled* (slower
//! than [`STALL_SPEED`] while farther than [`STALL_DISTANCE`] from its goal) for [`STALL_TICKS`]
//! ticks steers for [`DETOUR_TICKS`] ticks toward a waypoint turned [`DETOUR_ANGLE`] to the
//! right of its goal direction (at most [`DETOUR_REACH`] away, in the horizontal plane). Every
//! robot turns the same way, so stalled neighbours circulate like traffic on a roundabout
//! instead of pushing against each other. The rule reads only the robot's own state (the
//! lockstep log stays reproducible) and changes only the ego's goal in its own game: safety
//! stays with the filter.

/// Speed below which a robot counts as not moving, m/s.
pub const STALL_SPEED: f64 = 0.1;
/// Distance to the goal beyond which a slow robot counts as stalled, m.
pub const STALL_DISTANCE: f64 = 0.5;
/// Consecutive stalled ticks before a detour.
pub const STALL_TICKS: u32 = 10;
/// Length of a detour, ticks.
pub const DETOUR_TICKS: u32 = 20;
/// Angle of the detour waypoint to the right of the goal direction, radians (60 degrees).
pub const DETOUR_ANGLE: f64 = std::f64::consts::FRAC_PI_3;
/// Largest distance of the detour waypoint, m.
pub const DETOUR_REACH: f64 = 2.0;

/// The rule's state for one robot.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Detour {
    stalled: u32,
    remaining: u32,
}

impl Detour {
    /// Updates the rule with the robot's position, velocity and goal position (2 or 3
    /// entries each) and returns the game goal position to use instead of the real one
    /// while a detour lasts.
    pub fn update(&mut self, pos: &[f64], vel: &[f64], goal: &[f64]) -> Option<[f64; 3]> {
        let to_goal: Vec<f64> = goal.iter().zip(pos).map(|(g, p)| g - p).collect();
        let dist = to_goal.iter().map(|d| d * d).sum::<f64>().sqrt();
        let speed = vel.iter().map(|v| v * v).sum::<f64>().sqrt();
        if dist > STALL_DISTANCE && speed < STALL_SPEED {
            self.stalled = self.stalled.saturating_add(1);
        } else {
            self.stalled = 0;
        }
        if self.remaining == 0 && self.stalled >= STALL_TICKS {
            self.remaining = DETOUR_TICKS;
            self.stalled = 0;
        }
        if self.remaining == 0 || dist <= STALL_DISTANCE {
            self.remaining = 0;
            return None;
        }
        self.remaining -= 1;
        let planar = to_goal[0].hypot(to_goal[1]);
        if planar <= f64::EPSILON {
            return None;
        }
        let reach = planar.min(DETOUR_REACH) / planar;
        let (s, c) = (-DETOUR_ANGLE).sin_cos();
        let (dx, dy) = (to_goal[0] * reach, to_goal[1] * reach);
        let mut out = [0.0; 3];
        out[0] = pos[0] + c * dx - s * dy;
        out[1] = pos[1] + s * dx + c * dy;
        if let (Some(g), Some(p)) = (goal.get(2), pos.get(2)) {
            out[2] = p + (g - p) * reach;
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stalled_robot_turns_right_for_a_while_then_heads_home() {
        let mut d = Detour::default();
        let (pos, still, goal) = ([0.0, 0.0], [0.0, 0.0], [4.0, 0.0]);
        for _ in 0..STALL_TICKS - 1 {
            assert_eq!(d.update(&pos, &still, &goal), None);
        }
        let w = d
            .update(&pos, &still, &goal)
            .expect("a detour after the stall");
        // 2 m toward the goal turned 60 degrees clockwise: (1, -sqrt(3)).
        assert!(
            (w[0] - 1.0).abs() < 1e-12 && (w[1] + 3f64.sqrt()).abs() < 1e-12,
            "{w:?}"
        );
        // It lasts DETOUR_TICKS ticks in all, even once the robot moves.
        let moving = [0.5, -0.5];
        for _ in 1..DETOUR_TICKS {
            assert!(d.update(&pos, &moving, &goal).is_some());
        }
        assert_eq!(d.update(&pos, &moving, &goal), None);
        // Moving robots and robots at their goal never detour.
        let mut e = Detour::default();
        for _ in 0..3 * STALL_TICKS {
            assert_eq!(e.update(&pos, &moving, &goal), None);
            assert_eq!(e.update(&goal, &still, &goal), None);
        }
    }
}
