//! The 2-D double integrator `p'' = u`, state `[px, py, vx, vy]`, control `[ax, ay]`,
//! discretized exactly under a zero-order hold:
//! `p+ = p + dt v + dt^2/2 u`, `v+ = v + dt u`.

use super::Dynamics;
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
    fn state_dim(&self) -> usize {
        4
    }
    fn control_dim(&self) -> usize {
        2
    }
    fn pos_dim(&self) -> usize {
        2
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn is_linear(&self) -> bool {
        true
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
