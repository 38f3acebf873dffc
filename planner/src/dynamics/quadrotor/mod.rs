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
//! small scalar trait. The `f64` instance is [`Dynamics::step`]; the instance over the
//! forward-mode jet `Jet` (10 directions) gives the exact Jacobians of the *discrete*
//! RK4 step in one pass, with no heap allocation. The Hessian of `lambda' f` (exact Newton
//! steps and the second-order Nash certificate) combines those jets with a closed-form
//! Hessian of the continuous dynamics in a second-order adjoint of RK4.
//!
//! Only 10 derivative directions are propagated (the 3 angles, the 3 body rates and the 4
//! controls): position and velocity enter `f_c` only through `xdot = v`, so for the RK4 step
//! `d x+ / d p = [I; 0]` and `d x+ / d v = [dt I; I; 0]` exactly (the position rows, the velocity
//! rows and the rest); those columns are written in closed form.

mod brake;
mod robot;

pub use robot::quaternion_zyx;

use super::{Dims, Dynamics, StepHessian};
use nalgebra::DMatrix;
use num_dual::{Dual2SVec64, DualNum};
use std::ops::{Add, Div, Mul, Sub};

/// State dimension.
const N: usize = 12;
/// Control dimension.
const M: usize = 4;
/// Number of propagated derivative directions: angles, body rates, controls.
const NDIR: usize = 10;
/// Forward-mode jet: a value and its derivatives along the `NDIR` directions. Written here
/// rather than taken from `num-dual` (whose `DualSVec64` keeps the derivative optional, a
/// branch per operation): the Jacobians and the Hessian's forward pass are the quadrotor's
/// hot path, and this plain fixed-size form measured about twice as fast.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Jet {
    re: f64,
    d: [f64; NDIR],
}

impl Jet {
    #[inline]
    fn constant(re: f64) -> Self {
        Self { re, d: [0.0; NDIR] }
    }
    #[inline]
    fn variable(re: f64, dir: usize) -> Self {
        let mut d = [0.0; NDIR];
        d[dir] = 1.0;
        Self { re, d }
    }
    #[inline]
    fn map(self, re: f64, slope: f64) -> Self {
        Self {
            re,
            d: self.d.map(|v| v * slope),
        }
    }
}

impl Add for Jet {
    type Output = Jet;
    #[inline]
    fn add(self, o: Jet) -> Jet {
        Jet {
            re: self.re + o.re,
            d: std::array::from_fn(|i| self.d[i] + o.d[i]),
        }
    }
}
impl Sub for Jet {
    type Output = Jet;
    #[inline]
    fn sub(self, o: Jet) -> Jet {
        Jet {
            re: self.re - o.re,
            d: std::array::from_fn(|i| self.d[i] - o.d[i]),
        }
    }
}
impl Mul for Jet {
    type Output = Jet;
    // The product rule: the derivative of a product is a sum.
    #[allow(clippy::suspicious_arithmetic_impl)]
    #[inline]
    fn mul(self, o: Jet) -> Jet {
        Jet {
            re: self.re * o.re,
            d: std::array::from_fn(|i| self.d[i] * o.re + self.re * o.d[i]),
        }
    }
}
impl Add<f64> for Jet {
    type Output = Jet;
    #[inline]
    fn add(self, o: f64) -> Jet {
        Jet {
            re: self.re + o,
            d: self.d,
        }
    }
}
impl Sub<f64> for Jet {
    type Output = Jet;
    #[inline]
    fn sub(self, o: f64) -> Jet {
        Jet {
            re: self.re - o,
            d: self.d,
        }
    }
}
impl Mul<f64> for Jet {
    type Output = Jet;
    #[inline]
    fn mul(self, o: f64) -> Jet {
        self.map(self.re * o, o)
    }
}
impl Div<f64> for Jet {
    type Output = Jet;
    #[inline]
    fn div(self, o: f64) -> Jet {
        let inv = 1.0 / o;
        self.map(self.re * inv, inv)
    }
}

/// The arithmetic the model needs, for `f64`, [`Jet`] and the second-order duals of the
/// reference Hessian.
trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    fn sin_cos(self) -> (Self, Self);
    fn recip(self) -> Self;
}

impl Scalar for f64 {
    #[inline]
    fn sin_cos(self) -> (f64, f64) {
        f64::sin_cos(self)
    }
    #[inline]
    fn recip(self) -> f64 {
        1.0 / self
    }
}

impl Scalar for Jet {
    #[inline]
    fn sin_cos(self) -> (Jet, Jet) {
        let (s, c) = self.re.sin_cos();
        (self.map(s, c), self.map(c, -s))
    }
    #[inline]
    fn recip(self) -> Jet {
        let r = 1.0 / self.re;
        self.map(r, -r * r)
    }
}

impl Scalar for Dual2SVec64<NDIR> {
    fn sin_cos(self) -> (Self, Self) {
        DualNum::sin_cos(&self)
    }
    fn recip(self) -> Self {
        DualNum::recip(&self)
    }
}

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

    /// Hessian of `lambda' f(x, u)` by second-order vector duals over the whole RK4 step:
    /// the slow (about 56 us), independent reference for [`Dynamics::lagrangian_hessian`].
    pub fn lagrangian_hessian_duals(
        &self,
        x: &[f64],
        u: &[f64],
        lambda: &[f64],
        out: &mut StepHessian,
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
        let mut total = [[0.0; NDIR]; NDIR];
        if let Some(h) = l.v2.0 {
            for a in 0..NDIR {
                for b in 0..NDIR {
                    total[a][b] = h[(a, b)];
                }
            }
        }
        write_hessian(&total, out);
    }
}

/// Scatters a Hessian over the 10 nonlinear directions into the `(x, u)` blocks (zeros for
/// position and velocity, in which the step is affine).
fn write_hessian(h: &[[f64; NDIR]; NDIR], out: &mut StepHessian) {
    out.clear();
    let StepHessian {
        xx: hxx,
        xu: hxu,
        uu: huu,
    } = out;
    for r in 0..N {
        let Some(dr) = state_direction(r) else {
            continue;
        };
        for c in 0..N {
            if let Some(dc) = state_direction(c) {
                hxx[(r, c)] = h[dr][dc];
            }
        }
        for c in 0..M {
            hxu[(r, c)] = h[dr][control_direction(c)];
        }
    }
    for r in 0..M {
        for c in 0..M {
            huu[(r, c)] = h[control_direction(r)][control_direction(c)];
        }
    }
}

/// Derivatives of the weighted continuous dynamics `mu' f_c(z, u)`, in closed form: returns
/// its gradient with respect to the state `z` (the vector-Jacobian product `f_z' mu` that the
/// reverse sweep of RK4 needs) and writes its Hessian over the 10 nonlinear directions
/// (angles `phi, theta, psi`, body rates `p, q, r`, controls) into `hess`.
///
/// With `a = sin(phi) q + cos(phi) r` and `b = cos(phi) q - sin(phi) r` (so `a_phi = b`,
/// `b_phi = -a`): `phidot = p + a tan(theta)`, `thetadot = b`, `psidot = a sec(theta)`;
/// the acceleration is `T(u) g(phi, theta, psi)` with `g` the third column of the rotation,
/// `T` affine in `u`; Euler's equation is bilinear in the rates and affine in `u`.
fn weighted_derivatives(
    p: &QuadrotorParams,
    z: &[f64; N],
    u: &[f64; M],
    mu: &[f64; N],
    hess: &mut [[f64; NDIR]; NDIR],
) -> [f64; N] {
    let (sphi, cphi) = z[3].sin_cos();
    let (sth, cth) = z[4].sin_cos();
    let (spsi, cpsi) = z[5].sin_cos();
    let (wp, wq, wr) = (z[9], z[10], z[11]);
    let tth = sth / cth;
    let sec = 1.0 / cth;
    let a = sphi * wq + cphi * wr;
    let b = cphi * wq - sphi * wr;
    let (mphi, mth, mpsi) = (mu[3], mu[4], mu[5]);
    let (mx, my, mz) = (mu[6], mu[7], mu[8]);
    let (mp, mq, mr) = (mu[9], mu[10], mu[11]);
    let kt = p.k_f / p.mass;
    let thrust = (u[0] + u[1] + u[2] + u[3]) * kt + p.gravity;
    let [i1, i2, i3] = p.inertia;
    let (cp, cq, cr) = ((i3 - i2) / i1, (i1 - i3) / i2, (i2 - i1) / i3);

    // g = mx (cpsi sth cphi + spsi sphi) + my (spsi sth cphi - cpsi sphi) + mz cth cphi.
    let g_phi = mx * (-cpsi * sth * sphi + spsi * cphi) + my * (-spsi * sth * sphi - cpsi * cphi)
        - mz * cth * sphi;
    let g_th = mx * cpsi * cth * cphi + my * spsi * cth * cphi - mz * sth * cphi;
    let g_psi = mx * (-spsi * sth * cphi + cpsi * sphi) + my * (cpsi * sth * cphi + spsi * sphi);
    let g_phiphi = mx * (-cpsi * sth * cphi - spsi * sphi)
        + my * (-spsi * sth * cphi + cpsi * sphi)
        - mz * cth * cphi;
    let g_phith = -mx * cpsi * cth * sphi - my * spsi * cth * sphi + mz * sth * sphi;
    let g_phipsi = mx * (spsi * sth * sphi + cpsi * cphi) + my * (-cpsi * sth * sphi + spsi * cphi);
    let g_thth = -mx * cpsi * sth * cphi - my * spsi * sth * cphi - mz * cth * cphi;
    let g_thpsi = -mx * spsi * cth * cphi + my * cpsi * cth * cphi;
    let g_psipsi =
        mx * (-cpsi * sth * cphi - spsi * sphi) + my * (-spsi * sth * cphi + cpsi * sphi);

    // Kinematics K = mphi (p + a tan) + mth b + mpsi a sec.
    let sec2 = sec * sec;
    let k_phi = mphi * b * tth - mth * a + mpsi * b * sec;
    let k_th = mphi * a * sec2 + mpsi * a * sec * tth;
    let k_phiphi = -mphi * a * tth - mth * b - mpsi * a * sec;
    let k_phith = mphi * b * sec2 + mpsi * b * sec * tth;
    let k_thth = mphi * a * 2.0 * sec2 * tth + mpsi * a * sec * (tth * tth + sec2);
    let k_phiq = mphi * cphi * tth - mth * sphi + mpsi * cphi * sec;
    let k_phir = -mphi * sphi * tth - mth * cphi - mpsi * sphi * sec;
    let k_thq = mphi * sphi * sec2 + mpsi * sphi * sec * tth;
    let k_thr = mphi * cphi * sec2 + mpsi * cphi * sec * tth;

    let mut grad = [0.0; N];
    grad[6] = mu[0];
    grad[7] = mu[1];
    grad[8] = mu[2];
    grad[3] = k_phi + thrust * g_phi;
    grad[4] = k_th + thrust * g_th;
    grad[5] = thrust * g_psi;
    grad[9] = mphi - mq * cq * wr - mr * cr * wq;
    grad[10] = mphi * sphi * tth + mth * cphi + mpsi * sphi * sec - mp * cp * wr - mr * cr * wp;
    grad[11] = mphi * cphi * tth - mth * sphi + mpsi * cphi * sec - mp * cp * wq - mq * cq * wp;

    // Directions: 0 phi, 1 theta, 2 psi, 3 p, 4 q, 5 r, 6..9 controls.
    for row in hess.iter_mut() {
        row.fill(0.0);
    }
    let mut set = |i: usize, j: usize, v: f64| {
        hess[i][j] = v;
        hess[j][i] = v;
    };
    set(0, 0, k_phiphi + thrust * g_phiphi);
    set(0, 1, k_phith + thrust * g_phith);
    set(0, 2, thrust * g_phipsi);
    set(1, 1, k_thth + thrust * g_thth);
    set(1, 2, thrust * g_thpsi);
    set(2, 2, thrust * g_psipsi);
    set(0, 4, k_phiq);
    set(0, 5, k_phir);
    set(1, 4, k_thq);
    set(1, 5, k_thr);
    set(4, 5, -mp * cp);
    set(5, 3, -mq * cq);
    set(3, 4, -mr * cr);
    for c in 0..M {
        set(0, 6 + c, kt * g_phi);
        set(1, 6 + c, kt * g_th);
        set(2, 6 + c, kt * g_psi);
    }
    grad
}

/// Copies the first `K` entries of a slice into an array (panics if it is shorter).
#[inline]
fn to_array<const K: usize>(s: &[f64]) -> [f64; K] {
    std::array::from_fn(|i| s[i])
}

/// Continuous dynamics `f_c(x, u)`, generic over the scalar (f64 or a dual number).
#[inline]
fn continuous<D: Scalar>(p: &QuadrotorParams, x: &[D; N], u: &[D; M]) -> [D; N] {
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
fn axpy<D: Scalar>(x: &[D; N], h: f64, k: &[D; N]) -> [D; N] {
    std::array::from_fn(|i| x[i] + k[i] * h)
}

/// One classical RK4 step of length `dt` with `u` held constant, generic over the scalar.
#[inline]
fn rk4<D: Scalar>(p: &QuadrotorParams, dt: f64, x: &[D; N], u: &[D; M]) -> [D; N] {
    let ([_, _, _, z4], [k1, k2, k3]) = rk4_stages(p, dt, x, u);
    let k4 = continuous(p, &z4, u);
    let h = dt / 6.0;
    std::array::from_fn(|i| x[i] + (k1[i] + (k2[i] + k3[i]) * 2.0 + k4[i]) * h)
}

/// The inputs `z_1..z_4` of the four RK4 stages and the first three stage outputs
/// `k_1..k_3` (`k_4 = f_c(z_4, u)`): shared by the step and the Hessian's forward pass,
/// which needs the stage inputs but not `k_4`.
#[inline]
fn rk4_stages<D: Scalar>(
    p: &QuadrotorParams,
    dt: f64,
    x: &[D; N],
    u: &[D; M],
) -> ([[D; N]; 4], [[D; N]; 3]) {
    let k1 = continuous(p, x, u);
    let z2 = axpy(x, 0.5 * dt, &k1);
    let k2 = continuous(p, &z2, u);
    let z3 = axpy(x, 0.5 * dt, &k2);
    let k3 = continuous(p, &z3, u);
    let z4 = axpy(x, dt, &k3);
    ([*x, z2, z3, z4], [k1, k2, k3])
}

/// `out += coef rows` (or `coef' rows` with `transpose`) for `NDIR x NDIR` blocks, skipping
/// the zero entries of `coef` (most of the stage Hessians and Jacobians are zero).
fn add_product(
    out: &mut [[f64; NDIR]; NDIR],
    coef: &[[f64; NDIR]; NDIR],
    rows: &[[f64; NDIR]; NDIR],
    transpose: bool,
) {
    for a in 0..NDIR {
        for b in 0..NDIR {
            let v = coef[a][b];
            if v != 0.0 {
                let (row, src) = if transpose { (b, a) } else { (a, b) };
                for d in 0..NDIR {
                    out[row][d] += v * rows[src][d];
                }
            }
        }
    }
}

impl Dynamics for Quadrotor {
    fn dims(&self) -> Dims {
        Dims::new(N, M, 3, self.dt)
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
            Some(d) => Jet::variable(x[s], d),
            None => Jet::constant(x[s]),
        });
        let ud: [Jet; M] = std::array::from_fn(|c| Jet::variable(u[c], control_direction(c)));
        let next = rk4(&self.params, self.dt, &xd, &ud);
        for (r, out) in next.iter().enumerate() {
            let dir = |d: usize| out.d[d];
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
    /// Exact Hessian of `lambda' f(x, u)` by the second-order adjoint of the RK4 step (see
    /// [`Quadrotor::lagrangian_hessian_duals`] for the slower reference it is tested against).
    ///
    /// The RK4 step is affine in everything but its four evaluations of `f_c`, so
    /// `d^2 (lambda' x+) = sum_s S_s' [d^2 (mu_s' f_c)(z_s, u)] S_s`, where `z_s` is the input of
    /// stage `s`, `S_s = d(z_s, u)/d(x, u)` its Jacobian (forward mode, the same 10-direction
    /// jets as [`Dynamics::jacobians`]) and `mu_s = d(lambda' x+)/d k_s` the adjoint of the
    /// stage's output (one reverse sweep of vector-Jacobian products). The Hessian of
    /// `mu' f_c` is written in closed form ([`weighted_derivatives`]). About 20x cheaper than
    /// second-order duals over the whole step.
    fn lagrangian_hessian(&self, x: &[f64], u: &[f64], lambda: &[f64], out: &mut StepHessian) {
        let p = &self.params;
        let h = self.dt;
        let xd: [Jet; N] = std::array::from_fn(|s| match state_direction(s) {
            Some(d) => Jet::variable(x[s], d),
            None => Jet::constant(x[s]),
        });
        let ud: [Jet; M] = std::array::from_fn(|c| Jet::variable(u[c], control_direction(c)));
        let uf = to_array::<M>(u);
        // Forward: the stage inputs z_1..z_4 with their derivatives.
        let (zs, _) = rk4_stages(p, h, &xd, &ud);
        let zf: [[f64; N]; 4] = zs.map(|z| z.map(|v| v.re));
        let lam = to_array::<N>(lambda);
        // Reverse: adjoints of the stage outputs, x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4),
        // z4 = x + h k3, z3 = x + h/2 k2, z2 = x + h/2 k1.
        let mut mu = [[0.0; N]; 4];
        let mut hess = [[[0.0; NDIR]; NDIR]; 4];
        let comb = |a: f64, b: f64, z: &[f64; N]| -> [f64; N] {
            std::array::from_fn(|i| a * lam[i] + b * z[i])
        };
        mu[3] = comb(h / 6.0, 0.0, &[0.0; N]);
        let zeta = weighted_derivatives(p, &zf[3], &uf, &mu[3], &mut hess[3]);
        mu[2] = comb(h / 3.0, h, &zeta);
        let zeta = weighted_derivatives(p, &zf[2], &uf, &mu[2], &mut hess[2]);
        mu[1] = comb(h / 3.0, 0.5 * h, &zeta);
        let zeta = weighted_derivatives(p, &zf[1], &uf, &mu[1], &mut hess[1]);
        mu[0] = comb(h / 6.0, 0.5 * h, &zeta);
        weighted_derivatives(p, &zf[0], &uf, &mu[0], &mut hess[0]);
        // Congruence with the stage Jacobians over the 10 directions.
        let mut total = [[0.0; NDIR]; NDIR];
        for (s, z) in zs.iter().enumerate() {
            // Row a of S_s: derivative of nonlinear variable a of (z_s, u) along each direction.
            let mut sm = [[0.0; NDIR]; NDIR];
            for a in 0..NDIR {
                if a < 6 {
                    let idx = if a < 3 { 3 + a } else { 6 + a };
                    sm[a] = z[idx].d;
                } else {
                    sm[a][a] = 1.0;
                }
            }
            // total += S' (hs S)
            let mut hsm = [[0.0; NDIR]; NDIR];
            add_product(&mut hsm, &hess[s], &sm, false);
            add_product(&mut total, &sm, &hsm, true);
        }
        write_hessian(&total, out);
    }
    fn velocity(&self, x: &[f64], out: &mut [f64]) {
        out[..3].copy_from_slice(&x[6..9]);
    }
    fn speed_coords(&self) -> (usize, usize) {
        (6, 3)
    }
    /// World-frame `F / m = g + R(phi, theta, psi) [0, 0, k_f sum(w_i)] / m` at `(x, u)`.
    fn acceleration(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        let d = continuous(&self.params, &to_array::<N>(x), &to_array::<M>(u));
        out[..3].copy_from_slice(&d[6..9]);
    }
    /// The brake ([`Quadrotor::brake_control`]); hover would not slow a tilted quadrotor.
    fn fallback_control(&self, x: &[f64], out: &mut [f64]) {
        self.brake_control(x, out);
    }
}
