//! # planner — the planning mathematics of localgames
//!
//! Everything one robot needs to plan, and nothing about processes or IPC:
//!
//! - [`dynamics`]: the [`Dynamics`] trait (discrete step + exact Jacobians), the exactly
//!   discretized 2-D double integrator and the 12-state quadrotor of the paper (Sec. V-B).
//! - [`game`]: the player cost of eq. `costex`
//!   `(x-x_f)'Q(x-x_f) + u'Ru + sum_j mu/2 max(0, R - ||p_i - p_j||)^2`
//!   and the open-loop generalized Nash equilibrium problem (eq. `gnep`).
//! - [`solver`]: an ALGAMES-style solver: the stacked first-order conditions of all players,
//!   Newton's method with a backtracking line search on a merit function (by default the
//!   game's potential, [`Merit::Potential`]; ALGAMES' residual norm is [`Merit::Residual`]),
//!   an augmented Lagrangian outer loop for inequality constraints, and a time-banded
//!   (Riccati-like) elimination of the Newton system so that a solve costs `O(T (N n)^3)`.
//! - [`selection`]: the player-selection schemes of Sec. IV (nearest neighbour, cost evolution
//!   eq. `costevo`, Jacobian and Hessian of eq. `colcos`, BF and CBF) plus the full game.
//! - [`obstacle`]: static obstacles (discs, spheres, cylinders, walls, boxes) and their
//!   signed distance, normal and Hessian: the one geometry of the game's obstacle term, the
//!   filter's obstacle barrier and the coordinator's clearance metric.
//! - [`guidance`]: the shortest way around the static obstacles (a grid distance field per
//!   goal), as a waypoint for the game goal while the straight line is blocked.
//! - [`filter`]: the optional safety filter: the minimal change of a control subject to the
//!   pairwise high-order CBF constraints of Sec. IV-D against every nearby robot (a QP solved
//!   with Clarabel), a speed barrier and the actuator limits.
//!
//! Conventions used throughout: player 0 of a game is the ego robot; controls of a game are
//! stored player-major, `u[(i * T + k) * m + c]` for player `i`, step `k in 0..T`; states are
//! stored `x[(i * (T + 1) + k) * n + s]` with `k = 0` the initial state.

pub mod dynamics;
pub mod error;
pub mod filter;
pub mod game;
pub mod guidance;
pub mod linalg;
pub mod obstacle;
pub mod selection;
pub mod solver;

pub use dynamics::{
    Dims, DoubleIntegrator, Dynamics, Model, Quadrotor, QuadrotorParams, RobotModel, StepHessian,
    Unicycle,
};
pub use error::PlannerError;
pub use filter::{FilterOutcome, FilterParams, FilterReport, SafetyFilter};
pub use game::{GameParams, ObstacleParams, PlayerCost};
pub use obstacle::{Obstacle, Proximity};
pub use selection::{Method, Observation, SelectionParams};
pub use solver::{Curvature, Merit, Settings, SolveReport, SolveStatus, Solver};
