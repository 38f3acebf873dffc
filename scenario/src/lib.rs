//! # scenario — the localgames scenario file
//!
//! A scenario (`scenarios/*.toml`) describes one experiment: the robots' start and goal
//! positions (a grid whose goals are a seeded random permutation of the grid positions, or
//! explicit lists), the dynamics, the cost weights of eq. `costex`, the player selection, the
//! solver settings and the simulation limits. The same type is used three ways:
//!
//! 1. [`Scenario::load`] parses a file (serde + TOML, unknown fields rejected) and
//!    [validates](Scenario::validate) it, naming the file, the field and the reason of any
//!    error;
//! 2. the coordinator applies command-line [`Overrides`] and [resolves](Scenario::resolve)
//!    it: the goal permutation is drawn from the seed and written as explicit
//!    [`Robots`] lists;
//! 3. the resolved scenario is written into the run directory ([`Scenario::to_toml`]) and
//!    every agent loads that file, so all processes plan with identical parameters.
//!
//! The broadcast channel model of `[comms] mode = "broadcast"` ([`channel`]: a pure function
//! of seed, tick, sender and receiver) lives here too, beside the section it models, so
//! agents, coordinator and analyses draw the same losses.
//!
//! Everything that has a default is documented at its field. See `scenarios/grid3x3.toml`
//! for an annotated example.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use planner::{
    DoubleIntegrator, Dynamics, GameParams, Method, Model, PlayerCost, Quadrotor, SelectionParams,
    Settings, Unicycle,
};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Largest number of robots of a scenario: 2^24 (16.8 million). Not a capacity: every
/// run's shared-memory payloads are sized for its own N, so memory and time are what limit
/// a run (a 256-robot run is shipped and measured). The bound only keeps N inside the real
/// limits of the formats: robot ids and plan keys (`2N`) are u32, and the Zenoh encoding
/// of a tick state has a u32 body length, which caps N at about 31.6 million
/// (`messages::MAX_ROBOTS`; the coordinator asserts at compile time that this bound is
/// below it).
pub const MAX_ROBOTS: usize = 1 << 24;
/// Largest planning horizon `T` of a scenario (a broadcast plan carries `T` controls).
pub const MAX_HORIZON: usize = 40;
/// Largest scenario file [`Scenario::load`] reads (1 MiB; the shipped ones are below 4 KiB).
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;

/// Errors of loading or validating a scenario.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario {}: {cause}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The cause (part of the message, deliberately not an error `source`, so that a
        /// printed error chain does not repeat it).
        cause: std::io::Error,
    },
    /// The file is not valid TOML or does not match the scenario format.
    #[error("cannot parse scenario {}: {message}", file.display())]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A field has an invalid value.
    #[error("invalid scenario {}: field `{field}`: {reason}", file.display())]
    Invalid {
        /// The file (or a description such as `<command line>`).
        file: PathBuf,
        /// The field, as a dotted TOML path.
        field: String,
        /// Why it is invalid.
        reason: String,
    },
    /// The path is not a regular file, or the file is larger than [`MAX_SCENARIO_BYTES`]
    /// (a FIFO, a device such as `/dev/zero`, a directory, a huge file): refused before
    /// anything is read from it.
    #[error("cannot read scenario {}: {reason}", file.display())]
    File {
        /// The file.
        file: PathBuf,
        /// Why it is refused.
        reason: String,
    },
    /// The scenario could not be serialized (should not happen).
    #[error("cannot serialize scenario: {0}")]
    Serialize(String),
}

/// How robots plan: a player-selection method of the local game, or no game at all.
///
/// The order (derived: [`Method`]'s declaration order, then `none`) is the order of tables
/// and figure legends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PlanMethod {
    /// Local `(p+1)`-player game with this player selection ([`Method`] names:
    /// `nn`, `ce`, `jacobian`, `hessian`, `bf`, `cbf`, `full`).
    Game(Method),
    /// `none`: no game, no selection; a PD controller toward the goal (brake/hover for the
    /// quadrotor). A baseline and a transport benchmark.
    None,
}

impl PlanMethod {
    /// Every method: the selection schemes, the full game, `none`.
    pub fn all() -> impl Iterator<Item = PlanMethod> {
        Method::ALL
            .into_iter()
            .map(PlanMethod::Game)
            .chain([PlanMethod::None])
    }

    /// The paper's six selection schemes (what `--methods all` means).
    pub fn schemes() -> impl Iterator<Item = PlanMethod> {
        PlanMethod::all().filter(|m| m.is_scheme())
    }

    /// Whether this is a selection scheme of a local game (not `full`, not `none`).
    pub fn is_scheme(self) -> bool {
        match self {
            PlanMethod::Game(m) => match m {
                Method::NearestNeighbor
                | Method::CostEvolution
                | Method::Jacobian
                | Method::Hessian
                | Method::BarrierFunction
                | Method::ControlBarrierFunction => true,
                Method::FullGame => false,
            },
            PlanMethod::None => false,
        }
    }

    /// Canonical name (`none` or the [`Method::name`]).
    pub fn name(self) -> &'static str {
        match self {
            PlanMethod::Game(m) => m.name(),
            PlanMethod::None => "none",
        }
    }
}

impl fmt::Display for PlanMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PlanMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim().eq_ignore_ascii_case("none") {
            return Ok(PlanMethod::None);
        }
        s.parse::<Method>()
            .map(PlanMethod::Game)
            .map_err(|e| format!("{e}, or none"))
    }
}

impl TryFrom<String> for PlanMethod {
    type Error = String;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<PlanMethod> for String {
    fn from(m: PlanMethod) -> Self {
        m.name().to_owned()
    }
}

impl Serialize for PlanMethod {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for PlanMethod {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// The robot model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Planar double integrator, state `[px, py, vx, vy]`, control `[ax, ay]`.
    DoubleIntegrator,
    /// 12-state quadrotor (paper Sec. V-B), control = motor inputs relative to hover.
    Quadrotor,
    /// Planar unicycle (differential drive), state `[px, py, theta, v]`, control
    /// `[a, omega]`.
    Unicycle,
}

impl ModelKind {
    /// Every model.
    pub const ALL: [ModelKind; 3] = [
        ModelKind::DoubleIntegrator,
        ModelKind::Quadrotor,
        ModelKind::Unicycle,
    ];

    /// The planner's model with time step `dt` (its dimensions, fallback control and
    /// baseline controller are the planner's).
    pub fn model(self, dt: f64) -> Model {
        match self {
            ModelKind::DoubleIntegrator => Model::DoubleIntegrator(DoubleIntegrator::new(dt)),
            ModelKind::Quadrotor => Model::Quadrotor(Quadrotor::new(dt)),
            ModelKind::Unicycle => Model::Unicycle(Unicycle::new(dt)),
        }
    }

    /// The name in a scenario file.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::DoubleIntegrator => "double_integrator",
            ModelKind::Quadrotor => "quadrotor",
            ModelKind::Unicycle => "unicycle",
        }
    }
}

/// A scenario file. See the crate documentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (`[A-Za-z0-9_-]`), used in the default output directory name.
    pub name: String,
    /// Seed of the goal permutation (and of anything random added later). Default `0`.
    #[serde(default)]
    pub seed: u64,
    /// Robots on a grid; goals are a seeded random permutation of the grid positions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<Grid>,
    /// Explicit start/goal positions. Written by [`Scenario::resolve`]; when given in a file
    /// together with `[grid]`, the grid is ignored except for the robot count check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots: Option<Robots>,
    /// Dynamics model and time step.
    pub dynamics: DynamicsConfig,
    /// Cost of eq. `costex`.
    pub cost: CostConfig,
    /// Player selection and horizon.
    #[serde(default)]
    pub planning: PlanningConfig,
    /// Game solver settings: the planner's own [`Settings`] (every field optional, defaults
    /// from [`Settings::default`], unknown fields rejected).
    #[serde(default)]
    pub solver: Settings,
    /// Simulation limits and metrics.
    #[serde(default)]
    pub sim: SimConfig,
    /// Actuator and speed limits (absent: unlimited, as in the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits: Option<LimitsConfig>,
    /// The agents' safety filter (absent: off, as in the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetyConfig>,
    /// What an agent knows about the other robots (absent: global, as in the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub comms: Option<CommsConfig>,
    /// Static obstacles, `[[obstacles]]` tables (none by default, as in the paper): `kind =
    /// "disc"` (2-D) / `"sphere"` (3-D) with `center` and `radius`; `"cylinder"` (3-D,
    /// vertical, floor to ceiling) with `center = [x, y]` and `radius`; `"wall"` with `from`,
    /// `to` (x, y) and `thickness`; `"box"` with `min` and `max` corners
    /// ([`planner::obstacle`]). In every robot's game within `planning.obstacle_range`, in
    /// the safety filter within `safety.sensing_radius`; starts and goals must be at least
    /// `sim.collision_radius` from every obstacle.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<planner::Obstacle>,
}

/// Robots placed on a regular grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// Robots per axis: two entries for the double integrator (`[5, 5]`), three for the
    /// quadrotor (`[3, 3, 3]`).
    pub size: Vec<usize>,
    /// Distance between neighbouring grid points, metres.
    pub spacing: f64,
    /// Position of grid point `[0, 0(, 0)]`. Default: the origin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<Vec<f64>>,
    /// Each start coordinate is moved by a uniform random offset in `[-jitter, jitter]`
    /// metres, drawn from the seed after the goal permutation (so it never changes the
    /// goals). Breaks exact symmetry: two robots swapping head-on along a grid line are
    /// otherwise stuck in a symmetric equilibrium, facing each other at distance `R`.
    /// Default `0.0`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub jitter: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Explicit start and goal positions, one entry (of `pos_dim` numbers) per robot. Robots
/// start at rest (hover) and their goal state is rest (hover) at the goal position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robots {
    /// Start positions.
    pub start: Vec<Vec<f64>>,
    /// Goal positions.
    pub goal: Vec<Vec<f64>>,
}

/// Dynamics of every robot (the planning model and the true motion).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicsConfig {
    /// `double_integrator` or `quadrotor`.
    pub model: ModelKind,
    /// Planning and control time step, seconds (one tick).
    pub dt: f64,
    /// The coordinator integrates the true motion over one tick with `substeps` steps of a
    /// model with step `dt / substeps` under the same (held) control. Exact for the double
    /// integrator at any value; refines the quadrotor's RK4. Default `1`.
    #[serde(default = "default_substeps")]
    pub substeps: u32,
}

fn default_substeps() -> u32 {
    1
}

/// The player cost of eq. `costex`, the same for every robot (only the goal differs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostConfig {
    /// Diagonal of the stage state weight `Q` (length `n`).
    pub q: Vec<f64>,
    /// Diagonal of the terminal state weight `Qf` (length `n`).
    pub qf: Vec<f64>,
    /// Diagonal of the control weight `R` (length `m`, positive).
    pub r: Vec<f64>,
    /// Collision weight `mu`.
    pub mu: f64,
    /// Repulsion radius `R`, metres: the collision cost is active below this distance, and
    /// the safety metric is the minimum pairwise distance divided by it.
    pub radius: f64,
    /// Obstacle weight `mu_o` of the obstacle penalty `mu_o/2 max(0, R_o - d)^2` (`d` the
    /// distance of a robot's centre to an obstacle's surface). Default: `mu`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacle_mu: Option<f64>,
    /// Obstacle radius `R_o`, metres: the obstacle penalty is active below this distance to
    /// the surface. Default: `radius / 2` (a wall does not move, so a robot keeps half the
    /// distance it keeps from another robot, each of which keeps half).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacle_radius: Option<f64>,
}

/// Player selection and the local game.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanningConfig {
    /// Selection method: `nn`, `ce`, `jacobian`, `hessian`, `bf`, `cbf`, `full` (all other
    /// robots) or `none` (no game: PD toward the goal). Default `cbf`.
    #[serde(default = "default_method")]
    pub method: PlanMethod,
    /// Number `p` of other players in each local game (the game has `p + 1` players).
    /// Ignored by `full` and `none`. Default `2`.
    #[serde(default = "default_players")]
    pub players: usize,
    /// Planning horizon `T` in steps (at most 40). Default `20`.
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// Class-K gain `kappa` of the BF/CBF selection (paper: 5). Default `5.0`.
    #[serde(default = "default_kappa")]
    pub kappa: f64,
    /// Communication radius, metres: an agent only considers robots whose current position
    /// is within this distance. Default: unlimited.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub comm_radius: Option<f64>,
    /// Obstacle range, metres: an agent's game has the obstacles whose surface is within
    /// this distance of its current position (obstacles are never players and never
    /// selected). Default: unlimited (every obstacle).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacle_range: Option<f64>,
}

fn default_method() -> PlanMethod {
    PlanMethod::Game(Method::ControlBarrierFunction)
}
fn default_players() -> usize {
    2
}
fn default_horizon() -> usize {
    20
}
fn default_kappa() -> f64 {
    SelectionParams::default().kappa
}

impl Default for PlanningConfig {
    fn default() -> Self {
        Self {
            method: default_method(),
            players: default_players(),
            horizon: default_horizon(),
            kappa: default_kappa(),
            comm_radius: None,
            obstacle_range: None,
        }
    }
}

/// Simulation limits and metric thresholds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Largest number of ticks (simulated time `max_ticks * dt`). Default `200`.
    #[serde(default = "default_max_ticks")]
    pub max_ticks: u64,
    /// A robot has reached its goal when its position is within this distance of the goal,
    /// metres. Default `0.1`.
    #[serde(default = "default_goal_tolerance")]
    pub goal_tolerance: f64,
    /// ... and its speed below this, m/s. Default `0.1`.
    #[serde(default = "default_speed_tolerance")]
    pub speed_tolerance: f64,
    /// Two robots collide when their centres are closer than this, metres (the physical
    /// size; must be below the repulsion radius). Default `0.2`.
    #[serde(default = "default_collision_radius")]
    pub collision_radius: f64,
    /// How long the coordinator waits for all controls of one tick, milliseconds; a robot
    /// whose control misses it gets its fallback control for that tick, and its late control
    /// is discarded. Default `10000`.
    #[serde(default = "default_deadline_ms")]
    pub deadline_ms: u64,
    /// Whether `log.bin` holds every accepted agent's planned control trajectory of each tick
    /// (its equilibrium plan `u_k..u_{k+T-1}`, `T * m` values; about 330 KB a tick at
    /// N = 1024, T = 20, m = 2). Default `true`; `coordinator run --no-plans` leaves them out.
    #[serde(default = "default_log_plans")]
    pub log_plans: bool,
}

fn default_max_ticks() -> u64 {
    200
}
fn default_goal_tolerance() -> f64 {
    0.1
}
fn default_speed_tolerance() -> f64 {
    0.1
}
fn default_collision_radius() -> f64 {
    0.2
}
fn default_deadline_ms() -> u64 {
    10_000
}
fn default_log_plans() -> bool {
    true
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            max_ticks: default_max_ticks(),
            goal_tolerance: default_goal_tolerance(),
            speed_tolerance: default_speed_tolerance(),
            collision_radius: default_collision_radius(),
            deadline_ms: default_deadline_ms(),
            log_plans: default_log_plans(),
        }
    }
}

/// Command-line overrides of a scenario (`None`: keep the file's value).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `--method`.
    pub method: Option<PlanMethod>,
    /// `--players`.
    pub players: Option<usize>,
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--max-ticks`.
    pub max_ticks: Option<u64>,
    /// `--deadline-ms`.
    pub deadline_ms: Option<u64>,
    /// `--no-plans` (`Some(false)`).
    pub log_plans: Option<bool>,
    /// `--paper`: the paper's configuration, without the scenario's `[limits]` and
    /// `[safety]` (no actuator or speed limits, no safety filter).
    pub paper: bool,
}

impl Scenario {
    /// Reads, parses and validates a scenario file.
    ///
    /// The path must name a regular file of at most [`MAX_SCENARIO_BYTES`]: it is opened
    /// without blocking (a FIFO without a writer does not hang), checked with `fstat` on the
    /// opened file, and read with a bound (a file that grows while it is read is cut off and
    /// refused, never read to its end).
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = read_text_file(path, "scenario")?;
        Self::parse(&text, path)
    }

    /// Parses and validates scenario text; `file` names the source in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        s.validate(file)?;
        Ok(s)
    }

    /// The resolved scenario as TOML (explicit robots; parses back to an equal scenario).
    pub fn to_toml(&self) -> Result<String, ScenarioError> {
        toml::to_string(self).map_err(|e| ScenarioError::Serialize(e.to_string()))
    }

    /// The model's state dimension `n`.
    pub fn state_dim(&self) -> usize {
        self.model().state_dim()
    }

    /// The model's control dimension `m`.
    pub fn control_dim(&self) -> usize {
        self.model().control_dim()
    }

    /// The model's position dimension.
    pub fn pos_dim(&self) -> usize {
        self.model().pos_dim()
    }

    /// Number of robots `N` (from `[robots]` if present, else from the grid).
    pub fn n_robots(&self) -> usize {
        if let Some(r) = &self.robots {
            r.start.len()
        } else if let Some(g) = &self.grid {
            grid_count(&g.size)
        } else {
            0
        }
    }

    /// Applies command-line overrides and re-validates (errors name `<command line>`).
    pub fn apply(&mut self, o: &Overrides) -> Result<(), ScenarioError> {
        if let Some(v) = o.method {
            self.planning.method = v;
        }
        if let Some(v) = o.players {
            self.planning.players = v;
        }
        if let Some(v) = o.seed {
            self.seed = v;
        }
        if let Some(v) = o.max_ticks {
            self.sim.max_ticks = v;
        }
        if let Some(v) = o.deadline_ms {
            self.sim.deadline_ms = v;
        }
        if let Some(v) = o.log_plans {
            self.sim.log_plans = v;
        }
        if o.paper {
            self.limits = None;
            self.safety = None;
        }
        self.validate(Path::new("<command line overrides>"))
    }

    /// The grid positions in robot order (x fastest, then y, then z).
    pub fn grid_positions(&self) -> Vec<Vec<f64>> {
        let Some(g) = &self.grid else {
            return Vec::new();
        };
        let pd = g.size.len();
        let count = grid_count(&g.size);
        let origin = g.origin.clone().unwrap_or_else(|| vec![0.0; pd]);
        (0..count)
            .map(|mut idx| {
                (0..pd)
                    .map(|a| {
                        let i = idx % g.size[a];
                        idx /= g.size[a];
                        origin[a] + i as f64 * g.spacing
                    })
                    .collect()
            })
            .collect()
    }

    /// Fills in `[robots]` when absent: goals are a random permutation of the grid positions
    /// drawn from `seed` (ChaCha8), starts the grid positions moved by the grid's `jitter`
    /// (drawn from the same stream, after the permutation). A scenario with explicit robots
    /// is returned unchanged, so resolving is idempotent. The full game is recorded as what it
    /// plays: `players = N - 1` (whatever `players` said), so its header, summary and default
    /// directory name say p = N - 1.
    pub fn resolve(mut self) -> Self {
        if self.planning.method == PlanMethod::Game(Method::FullGame) {
            self.planning.players = self.n_robots().saturating_sub(1).max(1);
        }
        if self.robots.is_none() {
            use rand::{Rng as _, SeedableRng as _};
            let grid = self.grid_positions();
            let mut perm: Vec<usize> = (0..grid.len()).collect();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
            rand::seq::SliceRandom::shuffle(perm.as_mut_slice(), &mut rng);
            let goal = perm.iter().map(|&j| grid[j].clone()).collect();
            let jitter = self.grid.as_ref().map_or(0.0, |g| g.jitter);
            let mut start = grid;
            if jitter > 0.0 {
                for c in start.iter_mut().flatten() {
                    *c += rng.random_range(-jitter..=jitter);
                }
            }
            self.robots = Some(Robots { start, goal });
        }
        self
    }

    fn robot_state(&self, pos: Option<&Vec<f64>>) -> Vec<f64> {
        let mut x = vec![0.0; self.state_dim()];
        if let Some(p) = pos {
            for (dst, src) in x.iter_mut().zip(p) {
                *dst = *src;
            }
        }
        x
    }

    /// Robot `i`'s start state (at rest at its start position). Needs a resolved scenario.
    pub fn start_state(&self, i: usize) -> Vec<f64> {
        self.robot_state(self.robots.as_ref().and_then(|r| r.start.get(i)))
    }

    /// Robot `i`'s goal state (at rest at its goal position). Needs a resolved scenario.
    pub fn goal_state(&self, i: usize) -> Vec<f64> {
        self.robot_state(self.robots.as_ref().and_then(|r| r.goal.get(i)))
    }

    /// The planning model with step `dt`.
    pub fn model(&self) -> Model {
        self.model_with_dt(self.dynamics.dt)
    }

    /// The model used to integrate the true motion: step `dt / substeps`.
    pub fn substep_model(&self) -> Model {
        self.model_with_dt(self.dynamics.dt / f64::from(self.dynamics.substeps))
    }

    fn model_with_dt(&self, dt: f64) -> Model {
        self.dynamics.model.model(dt)
    }

    /// Robot `i`'s player cost (the scenario's weights, its goal state).
    pub fn player_cost(&self, i: usize) -> PlayerCost {
        PlayerCost {
            goal: self.goal_state(i),
            q: self.cost.q.clone(),
            qf: self.cost.qf.clone(),
            r: self.cost.r.clone(),
        }
    }

    /// The shared game parameters: the soft collision cost, and the hard constraints of
    /// `[limits]` (control bounds, speed limit, minimum separation) when present.
    pub fn game_params(&self) -> GameParams {
        let mut g = GameParams::new(self.cost.mu, self.cost.radius);
        g.control_bounds = self.control_bounds();
        g.speed_limit = self
            .speed_limit()
            .filter(|_| self.limits.as_ref().is_some_and(|l| l.game_speed_limit));
        g.min_separation = self.limits.as_ref().and_then(|l| l.min_separation);
        g.obstacles = self.obstacle_params();
        g
    }

    /// The selection parameters.
    pub fn selection_params(&self) -> SelectionParams {
        SelectionParams {
            mu: self.cost.mu,
            radius: self.cost.radius,
            kappa: self.planning.kappa,
        }
    }

    /// The solver settings (`[solver]`, planner defaults for what it leaves out).
    pub fn solver_settings(&self) -> Settings {
        self.solver.clone()
    }

    /// Whether robot state `x` counts as at goal `goal` (position and speed tolerances).
    pub fn at_goal(&self, x: &[f64], goal: &[f64]) -> bool {
        let model = self.model();
        let pd = model.pos_dim();
        let mut v = [0.0; 3];
        model.velocity(x, &mut v[..pd]);
        let dist2: f64 = (0..pd).map(|a| (x[a] - goal[a]).powi(2)).sum();
        let speed2: f64 = v[..pd].iter().map(|c| c * c).sum();
        dist2.sqrt() <= self.sim.goal_tolerance && speed2.sqrt() <= self.sim.speed_tolerance
    }
}

pub mod channel;
mod comms;
mod limits;
/// The number of points of a grid of `size` (checked: `usize::MAX` when the product
/// overflows, which validation then rejects as too many robots).
pub fn grid_count(size: &[usize]) -> usize {
    size.iter()
        .try_fold(1usize, |acc, &s| acc.checked_mul(s))
        .unwrap_or(usize::MAX)
}

mod file;
pub use file::{file_kind, read_text_file};
mod obstacles;
mod validate;
pub use validate::{
    MAX_COORDINATE, MAX_DEADLINE_MS, MAX_DISTANCE, MAX_DT, MAX_KAPPA, MAX_SOLVER_VALUE,
    MAX_SPACING, MAX_TICKS, MAX_WEIGHT, MIN_DT,
};

pub use comms::{CommsConfig, CommsMode, MAX_DELAY_TICKS, MAX_PREDICT_TICKS};
pub use limits::{FilterKind, LimitsConfig, SafetyConfig};

#[cfg(test)]
mod tests;
