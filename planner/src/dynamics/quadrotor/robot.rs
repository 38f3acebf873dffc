//! The quadrotor's answers to the runtime ([`RobotModel`]): export names, pose, rest and
//! the reach of its brake.

use super::{M, N, Quadrotor};
use crate::dynamics::RobotModel;

impl RobotModel for Quadrotor {
    fn state_names(&self) -> &'static [&'static str] {
        &[
            "x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "wx", "wy", "wz",
        ]
    }
    fn control_names(&self) -> &'static [&'static str] {
        &["u1", "u2", "u3", "u4"]
    }
    fn pose(&self, x: &[f64]) -> ([f64; 3], [f64; 4]) {
        ([x[0], x[1], x[2]], quaternion_zyx(x[3], x[4], x[5]))
    }
    /// No clamp: the motors set thrust along the body axis, so the speed of the next tick is
    /// not an input's integral (tilting takes ticks). The speed limit acts through the game
    /// (`game_speed_limit`) and the safety filter's reach cap.
    fn limit_speed(&self, _x: &[f64], _u: &mut [f64], _v_max: f64) -> bool {
        false
    }
    /// Speed, tilt and body rates below `tol` (yaw may stay anywhere).
    fn at_rest(&self, x: &[f64], tol: f64) -> bool {
        let speed = (x[6] * x[6] + x[7] * x[7] + x[8] * x[8]).sqrt();
        let rates = (x[9] * x[9] + x[10] * x[10] + x[11] * x[11]).sqrt();
        speed < tol && x[3].abs() < tol && x[4].abs() < tol && rates < tol
    }
    /// Level flight along +x.
    fn cruising_state(&self, speed: f64, out: &mut [f64]) {
        out[..N].fill(0.0);
        out[6] = speed;
    }
    fn with_dt(&self, dt: f64) -> Self {
        Quadrotor::with_params(self.params, dt)
    }
    fn quadratic_within_tick(&self) -> bool {
        false
    }
    /// Full thrust of the box's upper motor inputs plus gravity (thrust and gravity opposed
    /// at worst when upside down): `(g + k_f sum(hi) / m) + g`.
    fn max_acceleration(&self, _lo: &[f64], hi: &[f64], _v_max: f64) -> f64 {
        let p = &self.params;
        let thrust = p.gravity + p.k_f / p.mass * hi[..M].iter().sum::<f64>();
        thrust + p.gravity
    }
    /// The brake: a PD law on the attitude would need the cascade the brake already is.
    fn baseline_control(&self, x: &[f64], _goal: &[f64], out: &mut [f64]) {
        self.brake_control(x, out);
    }
}

/// The quaternion `[x, y, z, w]` of the rotation `Rz(psi) Ry(theta) Rx(phi)` (ZYX Euler
/// angles roll `phi`, pitch `theta`, yaw `psi`, as the quadrotor model defines them); the
/// identity when an angle is not finite.
pub fn quaternion_zyx(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let (sr, cr) = (phi / 2.0).sin_cos();
    let (sp, cp) = (theta / 2.0).sin_cos();
    let (sy, cy) = (psi / 2.0).sin_cos();
    let q = [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ];
    if q.iter().all(|v| v.is_finite()) {
        q
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}
