//! The 2-D double integrator `p'' = u`, state `[px, py, vx, vy]`, control `[ax, ay]`,
//! discretized exactly under a zero-order hold:
//! `p+ = p + dt v + dt^2/2 u`, `v+ = v + dt u`.

use super::{Dims, Dynamics, PD_KD, PD_KP, PD_MAX_ACCEL, RobotModel};
use nalgebra::DMatrix;

/// Exactly discretized (zero-order hold) planar double integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoubleIntegrator {
    /// Time step, seconds.
    pub dt: f64,
}

impl DoubleIntegrator {
    /// A double integrator with step `dt` (seconds).
    pub fn new(dt: f64) -> Self {
        Self { dt }
    }
}

impl Dynamics for DoubleIntegrator {
    fn dims(&self) -> Dims {
        Dims::new(4, 2, 2, self.dt).affine()
    }
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        let dt = self.dt;
        let h = 0.5 * dt * dt;
        for d in 0..2 {
            x_next[d] = x[d] + dt * x[2 + d] + h * u[d];
            x_next[2 + d] = x[2 + d] + dt * u[d];
        }
    }
    fn jacobians(&self, _x: &[f64], _u: &[f64], a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        let dt = self.dt;
        a.fill(0.0);
        b.fill(0.0);
        for d in 0..2 {
            a[(d, d)] = 1.0;
            a[(2 + d, 2 + d)] = 1.0;
            a[(d, 2 + d)] = dt;
            b[(d, d)] = 0.5 * dt * dt;
            b[(2 + d, d)] = dt;
        }
    }
    fn velocity(&self, x: &[f64], out: &mut [f64]) {
        out[..2].copy_from_slice(&x[2..4]);
    }
    fn speed_coords(&self) -> (usize, usize) {
        (2, 2)
    }
    fn acceleration(&self, _x: &[f64], u: &[f64], out: &mut [f64]) {
        out[..2].copy_from_slice(&u[..2]);
    }
    /// Brakes to rest: the acceleration that cancels the velocity in one step.
    fn fallback_control(&self, x: &[f64], out: &mut [f64]) {
        for d in 0..2 {
            out[d] = -x[2 + d] / self.dt;
        }
    }
}

impl RobotModel for DoubleIntegrator {
    fn state_names(&self) -> &'static [&'static str] {
        &["x", "y", "vx", "vy"]
    }
    fn control_names(&self) -> &'static [&'static str] {
        &["ux", "uy"]
    }
    fn pose(&self, x: &[f64]) -> ([f64; 3], [f64; 4]) {
        ([x[0], x[1], 0.0], [0.0, 0.0, 0.0, 1.0])
    }
    /// `v+ = v + u dt`; where `|v+| > v_max`, removes the excess along `v+`.
    fn limit_speed(&self, x: &[f64], u: &mut [f64], v_max: f64) -> bool {
        let dt = self.dt;
        let (vx, vy) = (x[2] + u[0] * dt, x[3] + u[1] * dt);
        let speed = (vx * vx + vy * vy).sqrt();
        if speed <= v_max {
            return false;
        }
        let excess = (speed - v_max) / (speed * dt);
        u[0] -= excess * vx;
        u[1] -= excess * vy;
        true
    }
    fn at_rest(&self, x: &[f64], tol: f64) -> bool {
        (x[2] * x[2] + x[3] * x[3]).sqrt() < tol
    }
    fn cruising_state(&self, speed: f64, out: &mut [f64]) {
        out[..4].fill(0.0);
        out[2] = speed;
    }
    fn with_dt(&self, dt: f64) -> Self {
        Self::new(dt)
    }
    fn quadratic_within_tick(&self) -> bool {
        true
    }
    /// The control is the acceleration: the box's largest norm.
    fn max_acceleration(&self, lo: &[f64], hi: &[f64], _v_max: f64) -> f64 {
        super::box_norm(lo, hi)
    }
    /// A PD law on position and velocity, its acceleration clipped to [`PD_MAX_ACCEL`].
    fn baseline_control(&self, x: &[f64], goal: &[f64], out: &mut [f64]) {
        for a in 0..2 {
            out[a] = PD_KP * (goal[a] - x[a]) - PD_KD * x[2 + a];
        }
        let norm = out[..2].iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm > PD_MAX_ACCEL {
            for v in &mut out[..2] {
                *v *= PD_MAX_ACCEL / norm;
            }
        }
    }
}
