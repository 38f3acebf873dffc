//! Robot dynamics: a discrete-time step `x_{k+1} = f(x_k, u_k)` (eq. `dyna`) with exact
//! Jacobians, usable alone (the coordinator integrates the true motion with the same types).
//!
//! Every model stores the position first: `x[0..pos_dim()]` is the position used by the
//! collision cost, the selection schemes and the safety metrics.

mod double_integrator;
mod quadrotor;
mod unicycle;

pub use double_integrator::DoubleIntegrator;
pub use quadrotor::{Quadrotor, QuadrotorParams, quaternion_zyx};
pub use unicycle::Unicycle;

use nalgebra::DMatrix;

/// A discrete-time robot model.
///
/// Controls are always *deviations from the model's equilibrium input*, so that the zero
/// control is "no acceleration" for the double integrator and "hover" for the quadrotor,
/// and the control cost `u'Ru` of eq. `costex` penalises effort away from equilibrium.
pub trait Dynamics {
    /// The model's sizes, step and linearity, in one place ([`Dims`]); the five accessors
    /// below read it.
    fn dims(&self) -> Dims;
    /// State dimension `n`.
    fn state_dim(&self) -> usize {
        self.dims().state
    }
    /// Control dimension `m`.
    fn control_dim(&self) -> usize {
        self.dims().control
    }
    /// Number of position coordinates (2 or 3); the position is `x[0..pos_dim]`.
    fn pos_dim(&self) -> usize {
        self.dims().pos
    }
    /// Time step `dt` of one discrete step, seconds.
    fn dt(&self) -> f64 {
        self.dims().dt
    }
    /// Whether the Jacobians are constant (the solver then computes them once).
    fn is_linear(&self) -> bool {
        self.dims().linear
    }
    /// One discrete step: writes `f(x, u)` into `x_next`.
    ///
    /// Slices must have lengths `n`, `m`, `n`; implementations may panic otherwise
    /// (callers validate once at their boundary, not on every step of the hot path).
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]);
    /// Exact Jacobians `a = df/dx` (`n x n`) and `b = df/du` (`n x m`) at `(x, u)`.
    fn jacobians(&self, x: &[f64], u: &[f64], a: &mut DMatrix<f64>, b: &mut DMatrix<f64>);
    /// Second derivatives of `lambda' f(x, u)` for a fixed vector `lambda` (length `n`), the
    /// blocks of `h` ([`StepHessian`]). They turn the solver's Gauss-Newton step into an exact
    /// Newton step. The default writes zeros, which is exact for models whose step is affine
    /// in `(x, u)` (the double integrator).
    fn lagrangian_hessian(&self, x: &[f64], u: &[f64], lambda: &[f64], h: &mut StepHessian) {
        let _ = (x, u, lambda);
        h.clear();
    }
    /// World-frame linear velocity (length `pos_dim`), written into `out`.
    fn velocity(&self, x: &[f64], out: &mut [f64]);
    /// The state coordinates `x[o..o + len]`, returned as `(o, len)`, whose Euclidean norm
    /// is the robot's speed: the world-frame velocity of the double integrator and the
    /// quadrotor, the signed forward speed of the unicycle. The speed limit of the game is
    /// then `||x[o..o + len]||^2 <= v_max^2`, a convex function of the state.
    fn speed_coords(&self) -> (usize, usize);
    /// World-frame linear acceleration produced by control `u` at state `x` (length `pos_dim`);
    /// the `a^i` of the CBF second derivative `hddot` (Sec. IV-D).
    fn acceleration(&self, x: &[f64], u: &[f64], out: &mut [f64]);
    /// The documented safe fallback control at `x` (length `m`): brake to rest, `-v/dt` for
    /// the double integrator, the cascaded brake of `Quadrotor::brake_control` for the
    /// quadrotor (hover thrust alone keeps a tilted quadrotor accelerating).
    fn fallback_control(&self, x: &[f64], out: &mut [f64]);
}

/// What a model is made of: state dimension `n`, control dimension `m`, the number of
/// position coordinates, the step `dt` (seconds) and whether the step is affine in `(x, u)`
/// (constant Jacobians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dims {
    /// State dimension `n`.
    pub state: usize,
    /// Control dimension `m`.
    pub control: usize,
    /// Position coordinates, `x[0..pos]`.
    pub pos: usize,
    /// Step, seconds.
    pub dt: f64,
    /// Constant Jacobians.
    pub linear: bool,
}

impl Dims {
    /// A nonlinear model with `state` states, `control` controls, `pos` position coordinates
    /// and step `dt`.
    pub const fn new(state: usize, control: usize, pos: usize, dt: f64) -> Self {
        Self {
            state,
            control,
            pos,
            dt,
            linear: false,
        }
    }
    /// The same, with a step affine in `(x, u)`.
    pub const fn affine(self) -> Self {
        Self {
            linear: true,
            ..self
        }
    }
}

/// The second derivatives of `lambda' f(x, u)` of one step: `xx` (`n x n`), `xu` (`n x m`)
/// and `uu` (`m x m`).
#[derive(Debug, Clone, PartialEq)]
pub struct StepHessian {
    /// `d^2 (lambda' f) / dx^2`.
    pub xx: DMatrix<f64>,
    /// `d^2 (lambda' f) / dx du`.
    pub xu: DMatrix<f64>,
    /// `d^2 (lambda' f) / du^2`.
    pub uu: DMatrix<f64>,
}

impl StepHessian {
    /// Zero blocks for `n` states and `m` controls.
    pub fn zeros(n: usize, m: usize) -> Self {
        Self {
            xx: DMatrix::zeros(n, n),
            xu: DMatrix::zeros(n, m),
            uu: DMatrix::zeros(m, m),
        }
    }

    /// Sets every block to zero.
    pub fn clear(&mut self) {
        self.xx.fill(0.0);
        self.xu.fill(0.0);
        self.uu.fill(0.0);
    }
}

/// What the runtime needs to know of a robot platform beyond its step: the names and pose
/// the export writes, the speed clamp of the coordinator's true dynamics, how the backup-set
/// safety filter recognises rest, and the no-game baseline controller. Each model answers
/// in its own file, so the coordinator, the filter and the export never branch on the model.
pub trait RobotModel: Dynamics + Sized {
    /// Names of the state coordinates (export column headers), `state_dim` of them.
    fn state_names(&self) -> &'static [&'static str];
    /// Names of the control inputs, `control_dim` of them.
    fn control_names(&self) -> &'static [&'static str];
    /// World position (`z = 0` for planar models) and orientation quaternion `[x, y, z, w]`
    /// of state `x` (a planar model without heading faces +x).
    fn pose(&self, x: &[f64]) -> ([f64; 3], [f64; 4]);
    /// The coordinator's speed clamp: removes from control `u` at state `x` what would take
    /// the speed after one tick above `v_max`; returns whether it changed `u` (the caller
    /// clamps to the actuator box again). A model whose speed is not an input's integral
    /// (the quadrotor's thrust tilts first) leaves `u` and says why in its docs.
    fn limit_speed(&self, x: &[f64], u: &mut [f64], v_max: f64) -> bool;
    /// Whether state `x` is at rest to within `tol` (speed, and whatever else still moves
    /// the robot under its brake).
    fn at_rest(&self, x: &[f64], tol: f64) -> bool;
    /// Writes into `out` (length `n`) a state at the origin moving at `speed` along +x, at
    /// equilibrium otherwise: the start of the longest brake within a speed limit.
    fn cruising_state(&self, speed: f64, out: &mut [f64]);
    /// The same model with time step `dt` (the coordinator's substep model).
    fn with_dt(&self, dt: f64) -> Self;
    /// Whether the position is exactly quadratic in time within a tick under a held control
    /// (then the continuous-time metric is exact; otherwise it samples finer steps).
    fn quadratic_within_tick(&self) -> bool;
    /// The largest world-frame acceleration the box `[lo, hi]` allows at speeds up to
    /// `v_max`, m/s^2 (bounds how far a path bends between two samples).
    fn max_acceleration(&self, lo: &[f64], hi: &[f64], v_max: f64) -> f64;
    /// The no-game baseline controller toward `goal` (the `none` planning method).
    fn baseline_control(&self, x: &[f64], goal: &[f64], out: &mut [f64]);
}

/// The dynamics models a scenario can choose, dispatched by `match` (no trait objects on
/// the hot path, and `Copy`-cheap to hand to a solver).
#[derive(Debug, Clone, PartialEq)]
pub enum Model {
    /// 2-D double integrator.
    DoubleIntegrator(DoubleIntegrator),
    /// 12-state quadrotor.
    Quadrotor(Quadrotor),
    /// Planar unicycle (differential drive).
    Unicycle(Unicycle),
}

macro_rules! delegate {
    ($self:ident, $m:ident ( $($arg:expr),* )) => {
        match $self {
            Model::DoubleIntegrator(d) => d.$m($($arg),*),
            Model::Quadrotor(q) => q.$m($($arg),*),
            Model::Unicycle(c) => c.$m($($arg),*),
        }
    };
}

impl Dynamics for Model {
    fn dims(&self) -> Dims {
        delegate!(self, dims())
    }
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        delegate!(self, step(x, u, x_next))
    }
    fn jacobians(&self, x: &[f64], u: &[f64], a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        delegate!(self, jacobians(x, u, a, b))
    }
    fn lagrangian_hessian(&self, x: &[f64], u: &[f64], lambda: &[f64], h: &mut StepHessian) {
        delegate!(self, lagrangian_hessian(x, u, lambda, h))
    }
    fn velocity(&self, x: &[f64], out: &mut [f64]) {
        delegate!(self, velocity(x, out))
    }
    fn speed_coords(&self) -> (usize, usize) {
        delegate!(self, speed_coords())
    }
    fn acceleration(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        delegate!(self, acceleration(x, u, out))
    }
    fn fallback_control(&self, x: &[f64], out: &mut [f64]) {
        delegate!(self, fallback_control(x, out))
    }
}

/// The largest norm of a vector in the box `[lo, hi]`: `||(max(|lo_c|, |hi_c|))_c||`.
pub(crate) fn box_norm(lo: &[f64], hi: &[f64]) -> f64 {
    lo.iter()
        .zip(hi)
        .map(|(l, h)| l.abs().max(h.abs()).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Position gain of the planar baseline controllers (1/s^2).
pub const PD_KP: f64 = 1.0;
/// Velocity gain of the PD law (1/s): critically damped with [`PD_KP`].
pub const PD_KD: f64 = 2.0;
/// Acceleration limit of the PD law, m/s^2.
pub const PD_MAX_ACCEL: f64 = 2.0;

impl RobotModel for Model {
    fn state_names(&self) -> &'static [&'static str] {
        delegate!(self, state_names())
    }
    fn control_names(&self) -> &'static [&'static str] {
        delegate!(self, control_names())
    }
    fn pose(&self, x: &[f64]) -> ([f64; 3], [f64; 4]) {
        delegate!(self, pose(x))
    }
    fn limit_speed(&self, x: &[f64], u: &mut [f64], v_max: f64) -> bool {
        delegate!(self, limit_speed(x, u, v_max))
    }
    fn at_rest(&self, x: &[f64], tol: f64) -> bool {
        delegate!(self, at_rest(x, tol))
    }
    fn cruising_state(&self, speed: f64, out: &mut [f64]) {
        delegate!(self, cruising_state(speed, out))
    }
    fn with_dt(&self, dt: f64) -> Self {
        match self {
            Model::DoubleIntegrator(d) => Model::DoubleIntegrator(d.with_dt(dt)),
            Model::Quadrotor(q) => Model::Quadrotor(q.with_dt(dt)),
            Model::Unicycle(c) => Model::Unicycle(c.with_dt(dt)),
        }
    }
    fn quadratic_within_tick(&self) -> bool {
        delegate!(self, quadratic_within_tick())
    }
    fn max_acceleration(&self, lo: &[f64], hi: &[f64], v_max: f64) -> f64 {
        delegate!(self, max_acceleration(lo, hi, v_max))
    }
    fn baseline_control(&self, x: &[f64], goal: &[f64], out: &mut [f64]) {
        delegate!(self, baseline_control(x, goal, out))
    }
}
