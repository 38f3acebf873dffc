//! The 12-state quadrotor of the paper (Sec. V-B). TO BE IMPLEMENTED (helper).

use super::Dynamics;
use nalgebra::DMatrix;

/// Physical parameters of the quadrotor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadrotorParams {
    /// Mass, kg.
    pub mass: f64,
    /// Gravity, m/s^2.
    pub gravity: f64,
    /// Diagonal inertia, kg m^2.
    pub inertia: [f64; 3],
    /// Motor force constant `k_f`.
    pub k_f: f64,
    /// Motor torque constant `k_m`.
    pub k_m: f64,
    /// Distance between the motors (arm length) `L`, m.
    pub arm: f64,
}

/// 12-state quadrotor integrated with RK4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quadrotor {
    /// Physical parameters.
    pub params: QuadrotorParams,
    /// Time step, seconds.
    pub dt: f64,
}

impl Dynamics for Quadrotor {
    fn state_dim(&self) -> usize {
        12
    }
    fn control_dim(&self) -> usize {
        4
    }
    fn pos_dim(&self) -> usize {
        3
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn is_linear(&self) -> bool {
        false
    }
    fn step(&self, _x: &[f64], _u: &[f64], _x_next: &mut [f64]) {
        todo!()
    }
    fn jacobians(&self, _x: &[f64], _u: &[f64], _a: &mut DMatrix<f64>, _b: &mut DMatrix<f64>) {
        todo!()
    }
    fn velocity(&self, x: &[f64], out: &mut [f64]) {
        out[..3].copy_from_slice(&x[6..9]);
    }
    fn acceleration(&self, _x: &[f64], _u: &[f64], _out: &mut [f64]) {
        todo!()
    }
    fn fallback_control(&self, _x: &[f64], out: &mut [f64]) {
        out[..4].fill(0.0);
    }
}
