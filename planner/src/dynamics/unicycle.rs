//! The unicycle (differential-drive) model: the most common ground platform of real
//! multi-robot fleets.
//!
//! State `x = [px, py, theta, v]` (position, heading, signed forward speed), control
//! `u = [a, omega]` (forward acceleration, turn rate). The position is the robot's reference
//! point a distance `l` ([`Unicycle::offset`]) ahead of the wheel axle, on its heading (the
//! body centre of a robot whose wheels are at the back). The continuous dynamics
//!
//! `pxdot = v cos(theta) - l omega sin(theta)`, `pydot = v sin(theta) + l omega cos(theta)`,
//! `thetadot = omega`, `vdot = a`
//!
//! are integrated by one classical RK4 step per tick with `u` held, as the quadrotor's. The
//! zero control keeps the robot going straight at its speed (no acceleration), as for the
//! other models; the robot can reverse (`v < 0`).
//!
//! **Why the offset.** The axle point of a unicycle at rest cannot move sideways, and to
//! first order it cannot move at all under a turn: at `v = 0` its position does not depend
//! on `omega`, so "stand still" is a stationary point of every goal-tracking game even when
//! the goal is beside the robot (the game then parks robots 10-20 cm off their goals). The
//! point `l` ahead moves sideways at `l omega` when the robot turns in place, so both inputs
//! move it at first order from any state and the games converge onto the goal (the same
//! point the classic feedback-linearizing unicycle controllers steer).
//!
//! # Derivatives
//! The step is affine in the position (`d x+ / d(px, py)` is the identity on the position
//! rows), so the Jacobians and the Hessian of `lambda' f(x, u)` need derivatives along four
//! directions only: `theta, v, a, omega`. Both are exact, by forward-mode dual numbers over
//! the whole RK4 step (first order for [`Dynamics::jacobians`], second order for
//! [`Dynamics::lagrangian_hessian`]); tested against finite differences in
//! `planner/tests/unicycle.rs`.
//!
//! # Brake
//! The fallback is `a = -v / dt, omega = 0`: straight-line braking to rest within one tick,
//! which the coordinator scales into the actuator box (so with `|a| <= a_max` it takes
//! `|v| / a_max` seconds, along the current heading).

use super::{Dims, Dynamics, PD_KD, PD_KP, PD_MAX_ACCEL, RobotModel, StepHessian};
use nalgebra::DMatrix;
use num_dual::{Dual2SVec64, DualNum, DualSVec64};

/// State dimension.
const N: usize = 4;
/// Control dimension.
const M: usize = 2;
/// Directions of the derivatives: `theta, v, a, omega` (the step is affine in the position).
const NDIR: usize = 4;

/// Distance of the reference point ahead of the wheel axle by default, m.
pub const DEFAULT_OFFSET: f64 = 0.1;

/// Planar unicycle with acceleration and turn-rate inputs, integrated by RK4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unicycle {
    /// Time step, seconds.
    pub dt: f64,
    /// Distance `l` of the reference point (the state's position) ahead of the wheel axle,
    /// m; default [`DEFAULT_OFFSET`].
    pub offset: f64,
}

impl Unicycle {
    /// A unicycle with time step `dt` and the default offset.
    pub fn new(dt: f64) -> Self {
        Self {
            dt,
            offset: DEFAULT_OFFSET,
        }
    }

    /// The heading `theta` wrapped into `(-pi, pi]`.
    pub fn heading(x: &[f64]) -> f64 {
        let t = x[2].rem_euclid(std::f64::consts::TAU);
        if t > std::f64::consts::PI {
            t - std::f64::consts::TAU
        } else {
            t
        }
    }
}

/// `f_c(x, u)` with offset `l`, generic over the scalar (plain numbers or dual numbers).
#[inline]
fn continuous<D: DualNum<Primitive = f64> + Copy>(l: f64, x: &[D; N], u: &[D; M]) -> [D; N] {
    let (s, c) = x[2].sin_cos();
    let turn = u[1] * l;
    [x[3] * c - turn * s, x[3] * s + turn * c, u[1], u[0]]
}

/// One classical RK4 step of length `dt` with `u` held.
#[inline]
fn rk4<D: DualNum<Primitive = f64> + Copy>(l: f64, dt: f64, x: &[D; N], u: &[D; M]) -> [D; N] {
    let axpy = |h: f64, k: &[D; N]| -> [D; N] { std::array::from_fn(|i| x[i] + k[i] * h) };
    let k1 = continuous(l, x, u);
    let k2 = continuous(l, &axpy(0.5 * dt, &k1), u);
    let k3 = continuous(l, &axpy(0.5 * dt, &k2), u);
    let k4 = continuous(l, &axpy(dt, &k3), u);
    let h = dt / 6.0;
    std::array::from_fn(|i| x[i] + (k1[i] + (k2[i] + k3[i]) * 2.0 + k4[i]) * h)
}

/// The state and control as dual numbers seeded along the four directions.
#[inline]
fn seeded<D: DualNum<Primitive = f64> + Copy>(
    x: &[f64],
    u: &[f64],
    var: impl Fn(f64, usize) -> D,
) -> ([D; N], [D; M]) {
    let c = |v: f64| D::from(v);
    (
        [c(x[0]), c(x[1]), var(x[2], 0), var(x[3], 1)],
        [var(u[0], 2), var(u[1], 3)],
    )
}

/// Where direction `d` sits in `(x, u)`: `Ok(state index)` or `Err(control index)`.
#[inline]
fn direction_slot(d: usize) -> Result<usize, usize> {
    match d {
        0 => Ok(2),
        1 => Ok(3),
        _ => Err(d - 2),
    }
}

impl Dynamics for Unicycle {
    fn dims(&self) -> Dims {
        Dims::new(N, M, 2, self.dt)
    }
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        let next = rk4(
            self.offset,
            self.dt,
            &[x[0], x[1], x[2], x[3]],
            &[u[0], u[1]],
        );
        x_next[..N].copy_from_slice(&next);
    }
    /// Exact Jacobians by first-order duals along `theta, v, a, omega`; the position columns
    /// of `a` are the identity's.
    fn jacobians(&self, x: &[f64], u: &[f64], a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        debug_assert_eq!(a.shape(), (N, N));
        debug_assert_eq!(b.shape(), (N, M));
        type J = DualSVec64<NDIR>;
        let (xd, ud) = seeded(x, u, |v, d| J::from_re(v).derivative(d));
        let next = rk4(self.offset, self.dt, &xd, &ud);
        a.fill(0.0);
        b.fill(0.0);
        for (r, out) in next.iter().enumerate() {
            if r < 2 {
                a[(r, r)] = 1.0;
            }
            let Some(eps) = out.eps.0 else { continue };
            for d in 0..NDIR {
                match direction_slot(d) {
                    Ok(s) => a[(r, s)] = eps[d],
                    Err(c) => b[(r, c)] = eps[d],
                }
            }
        }
    }
    /// Exact Hessian of `lambda' f(x, u)` by second-order duals along `theta, v, a, omega`
    /// (zero in every other direction: the step is affine in the position).
    fn lagrangian_hessian(&self, x: &[f64], u: &[f64], lambda: &[f64], out: &mut StepHessian) {
        type J2 = Dual2SVec64<NDIR>;
        let (xd, ud) = seeded(x, u, |v, d| J2::from_re(v).derivative(d));
        let next = rk4(self.offset, self.dt, &xd, &ud);
        let mut l = J2::from_re(0.0);
        for (r, v) in next.iter().enumerate() {
            l += *v * lambda[r];
        }
        out.clear();
        let Some(h) = l.v2.0 else { return };
        for i in 0..NDIR {
            for j in 0..NDIR {
                let v = h[(i, j)];
                match (direction_slot(i), direction_slot(j)) {
                    (Ok(si), Ok(sj)) => out.xx[(si, sj)] = v,
                    (Ok(si), Err(cj)) => out.xu[(si, cj)] = v,
                    (Err(ci), Err(cj)) => out.uu[(ci, cj)] = v,
                    (Err(_), Ok(_)) => {}
                }
            }
        }
    }
    /// The velocity the state alone gives, `v (cos, sin)`: the reference point's velocity
    /// while the robot does not turn (its turning part `l omega` is a control's).
    fn velocity(&self, x: &[f64], out: &mut [f64]) {
        let (s, c) = x[2].sin_cos();
        out[0] = x[3] * c;
        out[1] = x[3] * s;
    }
    fn speed_coords(&self) -> (usize, usize) {
        (3, 1)
    }
    /// `d/dt (v cos, v sin) = a (cos, sin) + v omega (-sin, cos)`.
    fn acceleration(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        let (s, c) = x[2].sin_cos();
        out[0] = u[0] * c - x[3] * u[1] * s;
        out[1] = u[0] * s + x[3] * u[1] * c;
    }
    /// Straight-line braking: `a = -v / dt`, `omega = 0` (the coordinator scales it into the
    /// box).
    fn fallback_control(&self, x: &[f64], out: &mut [f64]) {
        out[0] = -x[3] / self.dt;
        out[1] = 0.0;
    }
}

impl RobotModel for Unicycle {
    fn state_names(&self) -> &'static [&'static str] {
        &["x", "y", "theta", "v"]
    }
    fn control_names(&self) -> &'static [&'static str] {
        &["a", "omega"]
    }
    /// The heading as a rotation about +z.
    fn pose(&self, x: &[f64]) -> ([f64; 3], [f64; 4]) {
        let (s, c) = (0.5 * x[2]).sin_cos();
        let q = if s.is_finite() && c.is_finite() {
            [0.0, 0.0, s, c]
        } else {
            [0.0, 0.0, 0.0, 1.0]
        };
        ([x[0], x[1], 0.0], q)
    }
    /// `v+ = v + a dt`; where `|v+| > v_max`, the acceleration that lands on `+-v_max`.
    fn limit_speed(&self, x: &[f64], u: &mut [f64], v_max: f64) -> bool {
        let next = x[3] + u[0] * self.dt;
        if next.abs() <= v_max {
            return false;
        }
        u[0] = (v_max.copysign(next) - x[3]) / self.dt;
        true
    }
    /// Forward speed below `tol` (the brake holds the heading: `omega = 0`).
    fn at_rest(&self, x: &[f64], tol: f64) -> bool {
        x[3].abs() < tol
    }
    fn cruising_state(&self, speed: f64, out: &mut [f64]) {
        out[..N].fill(0.0);
        out[3] = speed;
    }
    fn with_dt(&self, dt: f64) -> Self {
        Self { dt, ..*self }
    }
    fn quadratic_within_tick(&self) -> bool {
        false
    }
    /// With `omega` held, the reference point accelerates by `(a - l omega^2)` along the
    /// heading and `v omega` across it: at most `|(a_max + l w_max^2, v_max w_max)|`.
    fn max_acceleration(&self, lo: &[f64], hi: &[f64], v_max: f64) -> f64 {
        let a = lo[0].abs().max(hi[0].abs());
        let w = lo[1].abs().max(hi[1].abs());
        (a + self.offset * w * w).hypot(v_max * w)
    }
    /// Feedback linearization of the reference point (it moves at `R(theta) [v, l omega]`):
    /// the velocity `PD_KP (goal - p)`, capped at 1 m/s, mapped back to a forward speed and
    /// a turn rate; the forward speed is tracked with gain [`PD_KD`], the acceleration
    /// clipped to [`PD_MAX_ACCEL`].
    fn baseline_control(&self, x: &[f64], goal: &[f64], out: &mut [f64]) {
        let (mut wx, mut wy) = (PD_KP * (goal[0] - x[0]), PD_KP * (goal[1] - x[1]));
        let norm = wx.hypot(wy);
        if norm > 1.0 {
            (wx, wy) = (wx / norm, wy / norm);
        }
        let (s, c) = x[2].sin_cos();
        let v_des = c * wx + s * wy;
        out[0] = (PD_KD * (v_des - x[3])).clamp(-PD_MAX_ACCEL, PD_MAX_ACCEL);
        out[1] = (-s * wx + c * wy) / self.offset.max(1e-3);
    }
}
