//! The quadrotor's brake: a time-invariant cascaded feedback law that brings the robot to
//! rest (hover, level, yaw zero) from any moderate state, held for a whole tick like every
//! control. It is the model's fallback (what the coordinator applies to a dead, late or
//! rejected robot) and the backup controller of the safety filter (`planner::filter`), which
//! predicts where a braking robot goes by simulating exactly this law.
//!
//! Hover (`u = 0`) is not a brake: a tilted quadrotor at hover thrust keeps accelerating
//! sideways and sinks. The law:
//!
//! 1. **Velocity loop:** the wanted acceleration `a_d = -K_V v`, its horizontal part capped
//!    at `g tan(TILT_MAX)` and its vertical part at [`MAX_VERTICAL`].
//! 2. **Thrust direction:** `f = a_d + g e_z`; the wanted roll and pitch put the body's
//!    z axis along `f` (at the current yaw), each capped at [`TILT_MAX`]; the collective
//!    thrust is `f`'s component along the current body z axis.
//! 3. **Attitude loop:** per axis, the angular acceleration `-k1 e - k2 w` on the Euler-angle
//!    error `e` (roll and pitch to their wanted values, yaw to zero) and the body rate `w`,
//!    with gains that place both poles of the tick-sampled double integrator at
//!    `z = max(0.3, exp(-12 dt))` (deadbeat-like at `dt = 0.1`, gentler for short ticks);
//!    the torque adds the gyroscopic term `w x I w`.
//! 4. **Mixer:** the exact inverse of the model's thrust and torque map.
//!
//! At hover the law returns exactly zero, so a robot at rest stays at rest.

use super::{M, Quadrotor};

/// Velocity gain of the brake, 1/s.
pub const K_V: f64 = 2.0;
/// Largest tilt the brake commands, rad (20 degrees).
pub const TILT_MAX: f64 = 0.35;
/// Largest vertical acceleration the brake commands, m/s^2.
pub const MAX_VERTICAL: f64 = 4.0;

/// The attitude gains `(k1, k2)` for tick `dt`: both poles of the sampled double integrator
/// `e+ = e + w dt + a dt^2/2`, `w+ = w + a dt` under `a = -k1 e - k2 w` at `z`, i.e.
/// `k1 = (1 - z)^2 / dt^2`, `k2 = (1 - z)(3 + z) / (2 dt)`.
pub fn attitude_gains(dt: f64) -> (f64, f64) {
    let z = (-12.0 * dt).exp().max(0.3);
    (
        (1.0 - z).powi(2) / (dt * dt),
        (1.0 - z) * (3.0 + z) / (2.0 * dt),
    )
}

/// Wraps an angle into `(-pi, pi]`.
fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI { r - t } else { r }
}

impl Quadrotor {
    /// The brake at state `x` (length 12), written into `out` (length 4, deviation from
    /// hover); see the module docs.
    pub fn brake_control(&self, x: &[f64], out: &mut [f64]) {
        let p = &self.params;
        let g = p.gravity;
        let (phi, theta, psi) = (x[3], x[4], x[5]);
        let (w, v) = ([x[9], x[10], x[11]], [x[6], x[7], x[8]]);
        // 1. Velocity loop.
        let mut a = v.map(|c| -K_V * c);
        let horiz = a[0].hypot(a[1]);
        let cap = g * TILT_MAX.tan();
        if horiz > cap {
            a[0] *= cap / horiz;
            a[1] *= cap / horiz;
        }
        a[2] = a[2].clamp(-MAX_VERTICAL, MAX_VERTICAL);
        // 2. Thrust direction in the yaw frame: body z = [c_phi s_th, -s_phi, c_phi c_th].
        let f = [a[0], a[1], a[2] + g];
        let (spsi, cpsi) = psi.sin_cos();
        let fx = cpsi * f[0] + spsi * f[1];
        let fy = -spsi * f[0] + cpsi * f[1];
        let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        let phi_d = (-fy / norm)
            .clamp(-1.0, 1.0)
            .asin()
            .clamp(-TILT_MAX, TILT_MAX);
        let theta_d = fx.atan2(f[2]).clamp(-TILT_MAX, TILT_MAX);
        let (sphi, cphi) = phi.sin_cos();
        let (sth, cth) = theta.sin_cos();
        let b3 = [
            cpsi * sth * cphi + spsi * sphi,
            spsi * sth * cphi - cpsi * sphi,
            cth * cphi,
        ];
        let thrust = (f[0] * b3[0] + f[1] * b3[1] + f[2] * b3[2]).max(0.0);
        // 3. Attitude loop.
        let (k1, k2) = attitude_gains(self.dt);
        let err = [phi - phi_d, theta - theta_d, wrap(psi)];
        let alpha: [f64; 3] = std::array::from_fn(|c| -k1 * err[c] - k2 * w[c]);
        let i = p.inertia;
        let iw = [i[0] * w[0], i[1] * w[1], i[2] * w[2]];
        let gyro = [
            w[1] * iw[2] - w[2] * iw[1],
            w[2] * iw[0] - w[0] * iw[2],
            w[0] * iw[1] - w[1] * iw[0],
        ];
        let tau: [f64; 3] = std::array::from_fn(|c| i[c] * alpha[c] + gyro[c]);
        // 4. Mixer: S = sum u, A = u2 - u4, B = u3 - u1, C = u1 - u2 + u3 - u4.
        let s = p.mass * (thrust - g) / p.k_f;
        let ta = tau[0] / (p.arm * p.k_f);
        let tb = tau[1] / (p.arm * p.k_f);
        let tc = tau[2] / p.k_m;
        let (odd, even) = ((s + tc) / 2.0, (s - tc) / 2.0);
        let u = [
            (odd - tb) / 2.0,
            (even + ta) / 2.0,
            (odd + tb) / 2.0,
            (even - ta) / 2.0,
        ];
        // `+ 0.0` turns a -0.0 into 0.0: at hover the brake is exactly the zero control.
        out[..M].copy_from_slice(&u.map(|c| c + 0.0));
    }
}
