//! The 12-state quadrotor of the paper (Sec. V-B, "Quadrotor dynamics"; after Hoffmann et al.
//! 2007), integrated with classical RK4 under a zero-order hold on the control.
//!
//! # State
//!
//! `x = [x, y, z, phi, theta, psi, vx, vy, vz, wx, wy, wz]`:
//! world-frame position (m), ZYX Euler angles roll/pitch/yaw (rad), world-frame linear
//! velocity (m/s) and *body-frame* angular rates (rad/s). The body-to-world rotation is
//! `R(phi, theta, psi) = Rz(psi) Ry(theta) Rx(phi)`.
//!
//! # Control: a deviation from hover
//!
//! The control `u = [u1, u2, u3, u4]` handed to [`Dynamics`] is the **deviation of the four
//! motor inputs from the hover input**: the motors receive `w_i = w_hover + u_i` with
//! `w_hover = m g / (4 k_f)` (see [`Quadrotor::hover_input`]). Hence `u = 0` is hover: at zero
//! attitude, velocity and rates the quadrotor stays exactly at rest, and the control cost
//! `u'Ru` penalises effort away from hover (the convention of [`Dynamics`]).
//!
//! # Continuous dynamics
//!
//! ```text
//! xdot     = v
//! qdot     = W(phi, theta) omega
//! vdot     = F / m,        F   = m g + R(phi, theta, psi) [0, 0, k_f (w1 + w2 + w3 + w4)],  g = [0, 0, -g]
//! omegadot = I^-1 (tau - omega x (I omega)),
//!                          tau = [L k_f (w2 - w4), L k_f (w3 - w1), k_m (w1 - w2 + w3 - w4)]
//! ```
//!
//! The paper writes `qdot = R(phi, theta, psi) omega`, loosely reusing the symbol of the
//! rotation matrix. Mapping body rates to Euler-angle rates actually needs the ZYX Euler-rate
//! kinematic matrix (singular at `theta = +-pi/2`, which planning never approaches):
//!
//! ```text
//!              [ 1   sin(phi) tan(theta)   cos(phi) tan(theta) ]
//! W(phi, th) = [ 0   cos(phi)             -sin(phi)            ]
//!              [ 0   sin(phi) / cos(th)    cos(phi) / cos(th)  ]
//! ```
//!
//! which is what is implemented (it satisfies `Rdot = R [omega]_x`).
//!
//! Because `w_i = w_hover + u_i`, the hover input cancels exactly in every torque difference,
//! and the total thrust per unit mass is `g + (k_f / m) (u1 + u2 + u3 + u4)`; the code uses
//! these algebraically identical forms so that hover is an exact floating-point equilibrium.
//!
//! # Jacobians
//!
//! The continuous dynamics and the RK4 step are written once, generic over a
//! [`num_dual::DualNum`] scalar. The `f64` instance is [`Dynamics::step`]; the instance over the
//! forward-mode vector dual number `DualSVec64<10>` gives the exact Jacobians of the *discrete*
//! RK4 step in one pass, with no heap allocation.
//!
//! Only 10 derivative directions are propagated (the 3 angles, the 3 body rates and the 4
//! controls): position and velocity enter `f_c` only through `xdot = v`, so for the RK4 step
//! `d x+ / d p = [I; 0]` and `d x+ / d v = [dt I; I; 0]` exactly (the position rows, the velocity
//! rows and the rest); those columns are written in closed form.

use super::Dynamics;
use nalgebra::DMatrix;
use num_dual::{Dual2SVec64, DualNum, DualSVec64};

/// State dimension.
const N: usize = 12;
/// Control dimension.
const M: usize = 4;
/// Number of propagated derivative directions: angles, body rates, controls.
const NDIR: usize = 10;
/// Forward-mode dual number carrying the derivative w.r.t. the `NDIR` directions.
type Jet = DualSVec64<NDIR>;

/// The dual-number direction of state `s`, or `None` for position and velocity (whose
/// Jacobian columns are known in closed form).
#[inline]
fn state_direction(s: usize) -> Option<usize> {
    match s {
        3..=5 => Some(s - 3),
        9..=11 => Some(s - 6),
        _ => None,
    }
}

/// The dual-number direction of control `c`.
#[inline]
fn control_direction(c: usize) -> usize {
    6 + c
}

/// Physical parameters of the quadrotor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadrotorParams {
    /// Mass, kg.
    pub mass: f64,
    /// Gravity, m/s^2.
    pub gravity: f64,
    /// Diagonal inertia, kg m^2.
    pub inertia: [f64; 3],
    /// Motor force constant `k_f` (thrust per unit motor input, N per input unit).
    pub k_f: f64,
    /// Motor torque constant `k_m` (yaw torque per unit motor input, N m per input unit).
    pub k_m: f64,
    /// Distance between the motors (arm length) `L`, m.
    pub arm: f64,
}

impl Default for QuadrotorParams {
    /// The quadrotor of ALGAMES / TrajectoryOptimization.jl (`RobotZoo.Quadrotor`):
    /// mass 0.5 kg, inertia `diag(0.0023, 0.0023, 0.004)` kg m^2, arm length 0.175 m,
    /// `k_f = 1.0` (so a motor input is directly its thrust in N), `k_m = 0.0245` N m per input
    /// unit, `g = 9.81` m/s^2. The hover input is then `w_hover = 0.5 * 9.81 / 4 = 1.22625`.
    fn default() -> Self {
        Self {
            mass: 0.5,
            gravity: 9.81,
            inertia: [0.0023, 0.0023, 0.004],
            k_f: 1.0,
            k_m: 0.0245,
            arm: 0.1750,
        }
    }
}

impl QuadrotorParams {
    /// The per-motor input that exactly balances gravity, `w_hover = m g / (4 k_f)`.
    pub fn hover_input(&self) -> f64 {
        self.mass * self.gravity / (4.0 * self.k_f)
    }
}

/// 12-state quadrotor integrated with RK4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quadrotor {
    /// Physical parameters.
    pub params: QuadrotorParams,
    /// Time step, seconds.
    pub dt: f64,
}

impl Quadrotor {
    /// A quadrotor with the [default](QuadrotorParams::default) parameters and step `dt` (s).
    pub fn new(dt: f64) -> Self {
        Self::with_params(QuadrotorParams::default(), dt)
    }

    /// A quadrotor with the given parameters and step `dt` (s).
    pub fn with_params(params: QuadrotorParams, dt: f64) -> Self {
        Self { params, dt }
    }

    /// The per-motor hover input `w_hover = m g / (4 k_f)`; the motors receive
    /// `w_hover + u_i` for a control `u`.
    pub fn hover_input(&self) -> f64 {
        self.params.hover_input()
    }

    /// The continuous-time state derivative `xdot = f_c(x, u)` (lengths 12, 4, 12), with `u`
    /// the deviation from hover as everywhere else.
    pub fn state_derivative(&self, x: &[f64], u: &[f64], xdot: &mut [f64]) {
        let d = continuous(&self.params, &to_array::<N>(x), &to_array::<M>(u));
        xdot[..N].copy_from_slice(&d);
    }
}

/// Copies the first `K` entries of a slice into an array (panics if it is shorter).
#[inline]
fn to_array<const K: usize>(s: &[f64]) -> [f64; K] {
    std::array::from_fn(|i| s[i])
}

/// Continuous dynamics `f_c(x, u)`, generic over the scalar (f64 or a dual number).
#[inline]
fn continuous<D: DualNum<Primitive = f64> + Copy>(
    p: &QuadrotorParams,
    x: &[D; N],
    u: &[D; M],
) -> [D; N] {
    let (sphi, cphi) = x[3].sin_cos();
    let (sth, cth) = x[4].sin_cos();
    let (spsi, cpsi) = x[5].sin_cos();
    let (wx, wy, wz) = (x[9], x[10], x[11]);

    // Euler-rate kinematics qdot = W(phi, theta) omega (ZYX, body rates).
    let a = sphi * wy + cphi * wz;
    let inv_cth = cth.recip();
    let phi_dot = wx + a * sth * inv_cth;
    let theta_dot = cphi * wy - sphi * wz;
    let psi_dot = a * inv_cth;

    // Thrust per unit mass: k_f (4 w_hover + sum u) / m = g + (k_f / m) sum u.
    let t = (u[0] + u[1] + u[2] + u[3]) * (p.k_f / p.mass) + p.gravity;
    // Third column of R = Rz(psi) Ry(theta) Rx(phi).
    let ax = t * (cpsi * sth * cphi + spsi * sphi);
    let ay = t * (spsi * sth * cphi - cpsi * sphi);
    let az = t * (cth * cphi) - p.gravity;

    // Torques (the hover input cancels in every difference).
    let lk = p.arm * p.k_f;
    let tau_x = (u[1] - u[3]) * lk;
    let tau_y = (u[2] - u[0]) * lk;
    let tau_z = (u[0] - u[1] + u[2] - u[3]) * p.k_m;
    // Euler's equation with diagonal I: omega x (I omega) =
    // [(I3 - I2) wy wz, (I1 - I3) wz wx, (I2 - I1) wx wy].
    let [i1, i2, i3] = p.inertia;
    let wx_dot = (tau_x - wy * wz * (i3 - i2)) / i1;
    let wy_dot = (tau_y - wz * wx * (i1 - i3)) / i2;
    let wz_dot = (tau_z - wx * wy * (i2 - i1)) / i3;

    [
        x[6], x[7], x[8], phi_dot, theta_dot, psi_dot, ax, ay, az, wx_dot, wy_dot, wz_dot,
    ]
}

/// `x + h k`, elementwise.
#[inline]
fn axpy<D: DualNum<Primitive = f64> + Copy>(x: &[D; N], h: f64, k: &[D; N]) -> [D; N] {
    std::array::from_fn(|i| x[i] + k[i] * h)
}

/// One classical RK4 step of length `dt` with `u` held constant, generic over the scalar.
#[inline]
fn rk4<D: DualNum<Primitive = f64> + Copy>(
    p: &QuadrotorParams,
    dt: f64,
    x: &[D; N],
    u: &[D; M],
) -> [D; N] {
    let k1 = continuous(p, x, u);
    let k2 = continuous(p, &axpy(x, 0.5 * dt, &k1), u);
    let k3 = continuous(p, &axpy(x, 0.5 * dt, &k2), u);
    let k4 = continuous(p, &axpy(x, dt, &k3), u);
    let h = dt / 6.0;
    std::array::from_fn(|i| x[i] + (k1[i] + (k2[i] + k3[i]) * 2.0 + k4[i]) * h)
}

impl Dynamics for Quadrotor {
    fn state_dim(&self) -> usize {
        N
    }
    fn control_dim(&self) -> usize {
        M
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
    fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) {
        let next = rk4(&self.params, self.dt, &to_array::<N>(x), &to_array::<M>(u));
        x_next[..N].copy_from_slice(&next);
    }
    /// Exact Jacobians of the RK4 step by forward-mode dual numbers (one pass, 10 directions;
    /// the position and velocity columns in closed form, see the module documentation).
    fn jacobians(&self, x: &[f64], u: &[f64], a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        debug_assert_eq!(a.shape(), (N, N));
        debug_assert_eq!(b.shape(), (N, M));
        let xd: [Jet; N] = std::array::from_fn(|s| match state_direction(s) {
            Some(d) => Jet::from_re(x[s]).derivative(d),
            None => Jet::from_re(x[s]),
        });
        let ud: [Jet; M] =
            std::array::from_fn(|c| Jet::from_re(u[c]).derivative(control_direction(c)));
        let next = rk4(&self.params, self.dt, &xd, &ud);
        for (r, out) in next.iter().enumerate() {
            let eps = out.eps.0.as_ref();
            let dir = |d: usize| eps.map_or(0.0, |e| e[d]);
            for c in 0..N {
                a[(r, c)] = match (state_direction(c), c) {
                    (Some(d), _) => dir(d),
                    // d x+ / d p = [I; 0].
                    (None, 0..=2) => {
                        if r == c {
                            1.0
                        } else {
                            0.0
                        }
                    }
                    // d x+ / d v = [dt I; I; 0].
                    (None, _) => {
                        if r == c {
                            1.0
                        } else if r + 6 == c {
                            self.dt
                        } else {
                            0.0
                        }
                    }
                };
            }
            for c in 0..M {
                b[(r, c)] = dir(control_direction(c));
            }
        }
    }
    /// Exact Hessian of `lambda' f(x, u)` by second-order vector duals over the same 10
    /// directions as the Jacobians: the step is affine in position and velocity, so every
    /// second derivative involving them is zero.
    fn lagrangian_hessian(
        &self,
        x: &[f64],
        u: &[f64],
        lambda: &[f64],
        hxx: &mut DMatrix<f64>,
        hxu: &mut DMatrix<f64>,
        huu: &mut DMatrix<f64>,
    ) {
        type Jet2 = Dual2SVec64<NDIR>;
        let xd: [Jet2; N] = std::array::from_fn(|s| match state_direction(s) {
            Some(d) => Jet2::from_re(x[s]).derivative(d),
            None => Jet2::from_re(x[s]),
        });
        let ud: [Jet2; M] =
            std::array::from_fn(|c| Jet2::from_re(u[c]).derivative(control_direction(c)));
        let next = rk4(&self.params, self.dt, &xd, &ud);
        let mut l = Jet2::from_re(0.0);
        for (r, v) in next.iter().enumerate() {
            l += *v * lambda[r];
        }
        hxx.fill(0.0);
        hxu.fill(0.0);
        huu.fill(0.0);
        let Some(h) = l.v2.0 else { return };
        for r in 0..N {
            let Some(dr) = state_direction(r) else {
                continue;
            };
            for c in 0..N {
                if let Some(dc) = state_direction(c) {
                    hxx[(r, c)] = h[(dr, dc)];
                }
            }
            for c in 0..M {
                hxu[(r, c)] = h[(dr, control_direction(c))];
            }
        }
        for r in 0..M {
            for c in 0..M {
                huu[(r, c)] = h[(control_direction(r), control_direction(c))];
            }
        }
    }
    fn velocity(&self, x: &[f64], out: &mut [f64]) {
        out[..3].copy_from_slice(&x[6..9]);
    }
    /// World-frame `F / m = g + R(phi, theta, psi) [0, 0, k_f sum(w_i)] / m` at `(x, u)`.
    fn acceleration(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        let d = continuous(&self.params, &to_array::<N>(x), &to_array::<M>(u));
        out[..3].copy_from_slice(&d[6..9]);
    }
    /// Hover: the zero deviation from the hover input.
    fn fallback_control(&self, _x: &[f64], out: &mut [f64]) {
        out[..M].fill(0.0);
    }
}
