//! `coordinator generate FAMILY [options] --out FILE.toml`: writes a scenario of one of the
//! standard families (`grid`, `circle`, `box`, `streams`, [`Family`]) filled with the shipped
//! settings of its model, so that no generated scene is tuned on its own.
//!
//! The robots come from [`geometry`] (pure, seeded); everything else is the text of the
//! model's settings file, `scenarios/settings/double_integrator.toml` or
//! `scenarios/settings/quadrotor.toml`, embedded in the binary with `include_str!` (so the
//! command works from any directory) and copied as it is, comments included, not parsed and
//! re-serialized: a field of a section this program does not know about (the safety filter's
//! fields change) goes through unchanged. The only value added to it is `[sim] max_ticks`,
//! scaled to the scene by [`max_ticks`].
//!
//! The file starts with a comment header giving the exact command that wrote it. It is parsed
//! and validated with [`scenario::Scenario::parse`] before it is written, and the same
//! arguments always write the same bytes.

pub mod geometry;
pub mod rooms;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use clap::{Parser, Subcommand, ValueEnum};
use scenario::{ModelKind, Scenario};

use geometry::{GeometryError, Placement};
use planner::Dynamics;

/// The shipped settings of the planar double integrator.
pub const DOUBLE_INTEGRATOR_SETTINGS: &str =
    include_str!("../../../scenarios/settings/double_integrator.toml");
/// The shipped settings of the quadrotor.
pub const QUADROTOR_SETTINGS: &str = include_str!("../../../scenarios/settings/quadrotor.toml");
/// The shipped unicycle settings (`scenarios/settings/unicycle.toml`).
pub const UNICYCLE_SETTINGS: &str = include_str!("../../../scenarios/settings/unicycle.toml");
/// The speed at which [`max_ticks`] lets a robot cover its way to the goal, m/s: well below
/// the speed limit (1.5 m/s), because robots wait for each other in the crowd. With it the
/// shipped scenes' limits come out as they were set by hand (crossing: 8 m, 400 ticks;
/// grid16x16: 21 m, 1000 ticks).
pub const MODEST_SPEED: f64 = 0.2;
/// The least simulated time [`max_ticks`] gives a scene, s (small scenes: the first ticks
/// from rest and the final approach dominate).
pub const MIN_SIM_TIME_S: f64 = 30.0;
/// The altitude of the planar families' robots for the quadrotor, m (the altitude of
/// scenarios/grid3x3x3.toml's lowest layer).
pub const ALTITUDE: f64 = 1.0;

/// `coordinator generate` options.
#[derive(Debug, Clone, Parser)]
pub struct GenerateArgs {
    /// The family of the scene.
    #[command(subcommand)]
    pub family: Family,
}

/// The standard families.
#[derive(Debug, Clone, Subcommand)]
pub enum Family {
    /// Robots on a grid swap to a seeded random permutation of the grid positions (a [grid]
    /// table: `coordinator run --seed` draws another permutation).
    Grid(GridArgs),
    /// Antipodal circle: robot k goes to the opposite point of the circle.
    Circle(CircleArgs),
    /// A seeded random permutation of random positions in a square box.
    #[command(name = "box")]
    RandomBox(BoxArgs),
    /// Two single-file streams crossing at right angles.
    Streams(StreamsArgs),
    /// Two groups swap sides through one corridor in a wall (static obstacles).
    Corridor(CorridorArgs),
    /// One group crosses into the next room through one door (static obstacles).
    Doorway(DoorwayArgs),
    /// A ring swap in a closed room through seeded pillars (static obstacles).
    Pillars(PillarsArgs),
}

/// The robot model of a generated scene (its shipped settings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    /// Planar double integrator (scenarios/settings/double_integrator.toml).
    #[value(name = "double_integrator")]
    DoubleIntegrator,
    /// 12-state quadrotor (scenarios/settings/quadrotor.toml); the planar families fly at 1 m.
    #[value(name = "quadrotor")]
    Quadrotor,
    /// Planar unicycle, differential drive (scenarios/settings/unicycle.toml).
    #[value(name = "unicycle")]
    Unicycle,
}

impl ModelArg {
    fn kind(self) -> ModelKind {
        match self {
            ModelArg::DoubleIntegrator => ModelKind::DoubleIntegrator,
            ModelArg::Quadrotor => ModelKind::Quadrotor,
            ModelArg::Unicycle => ModelKind::Unicycle,
        }
    }

    /// The shipped settings text and the path it was embedded from.
    fn settings(self) -> (&'static str, &'static str) {
        match self {
            ModelArg::DoubleIntegrator => (
                DOUBLE_INTEGRATOR_SETTINGS,
                "scenarios/settings/double_integrator.toml",
            ),
            ModelArg::Quadrotor => (QUADROTOR_SETTINGS, "scenarios/settings/quadrotor.toml"),
            ModelArg::Unicycle => (UNICYCLE_SETTINGS, "scenarios/settings/unicycle.toml"),
        }
    }
}

/// Options of every family.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Robot model.
    #[arg(long, value_enum, default_value_t = ModelArg::DoubleIntegrator)]
    pub model: ModelArg,
    /// Seed of the random draws (and the scenario's `seed`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scenario name [default: the family and its size, e.g. circle16, grid10x10].
    #[arg(long)]
    pub name: Option<String>,
    /// The scenario file to write (replaced if it exists; missing directories are created).
    #[arg(long, value_name = "FILE.toml")]
    pub out: PathBuf,
}

/// The spacing of the families that place robots on a lattice (`grid`, `streams`).
#[derive(Debug, Clone, clap::Args)]
pub struct LatticeArgs {
    /// Distance between neighbouring robots (grid points, or robots of a stream), m.
    #[arg(long, default_value_t = 1.0)]
    pub spacing: f64,
    /// Seeded start offset of up to this many metres per coordinate (as the shipped grids).
    #[arg(long, default_value_t = 0.02)]
    pub jitter: f64,
}

/// `generate grid`.
#[derive(Debug, Clone, clap::Args)]
pub struct GridArgs {
    /// Robots per axis: `10x10` (planar) or `3x3x3` (quadrotor).
    #[arg(long, value_parser = parse_size)]
    pub size: GridSize,
    /// Spacing and jitter.
    #[command(flatten)]
    pub lattice: LatticeArgs,
    /// Model, seed, name, output.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// `generate circle`.
#[derive(Debug, Clone, clap::Args)]
pub struct CircleArgs {
    /// Number of robots.
    #[arg(long = "n")]
    pub n: usize,
    /// Distance between neighbours along the circle, m (radius = n * spacing / (2 pi)).
    #[arg(long, default_value_t = 0.8)]
    pub spacing: f64,
    /// Perturbation, m: starts by up to this per coordinate, goals along the circle.
    #[arg(long, default_value_t = 0.0)]
    pub jitter: f64,
    /// Model, seed, name, output.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// `generate box`.
#[derive(Debug, Clone, clap::Args)]
pub struct BoxArgs {
    /// Number of robots.
    #[arg(long = "n")]
    pub n: usize,
    /// Robots per m^2 (box side = sqrt(n / density)).
    #[arg(long, default_value_t = 0.5)]
    pub density: f64,
    /// Least distance between two starts (and two goals), m.
    #[arg(long, default_value_t = 0.6)]
    pub min_separation: f64,
    /// Model, seed, name, output.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// `generate streams`.
#[derive(Debug, Clone, clap::Args)]
pub struct StreamsArgs {
    /// Robots per stream (the scene has 2n).
    #[arg(long = "n")]
    pub n: usize,
    /// Spacing and jitter.
    #[command(flatten)]
    pub lattice: LatticeArgs,
    /// Model, seed, name, output.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// What every obstacle family has: the start jitter and the obstacle-free twin.
#[derive(Debug, Clone, clap::Args)]
pub struct RoomArgs {
    /// Seeded start offset of up to this many metres per coordinate.
    #[arg(long, default_value_t = 0.02)]
    pub jitter: f64,
    /// The same robots without the obstacles (the time-to-goal reference of the scene).
    #[arg(long)]
    pub no_obstacles: bool,
}

/// `generate corridor`.
#[derive(Debug, Clone, clap::Args)]
pub struct CorridorArgs {
    /// Robots each way (the scene has 2n).
    #[arg(long = "n")]
    pub n: usize,
    /// Width of the corridor, m.
    #[arg(long, default_value_t = 2.0)]
    pub gap: f64,
    /// Length of the corridor, m.
    #[arg(long, default_value_t = 4.0)]
    pub length: f64,
    /// Jitter, obstacle-free twin.
    #[command(flatten)]
    pub room: RoomArgs,
    /// Model, seed, name, output.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// `generate doorway`.
#[derive(Debug, Clone, clap::Args)]
pub struct DoorwayArgs {
    /// Number of robots.
    #[arg(long = "n")]
    pub n: usize,
    /// Width of the door, m.
    #[arg(long, default_value_t = 1.5)]
    pub door: f64,
    /// Jitter, obstacle-free twin.
    #[command(flatten)]
    pub room: RoomArgs,
    /// Model, seed, name, output.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// `generate pillars`.
#[derive(Debug, Clone, clap::Args)]
pub struct PillarsArgs {
    /// Number of robots.
    #[arg(long = "n")]
    pub n: usize,
    /// Side of the square room (inner faces of its walls), m.
    #[arg(long, default_value_t = 10.0)]
    pub room_side: f64,
    /// Number of pillars (placed from the seed).
    #[arg(long, default_value_t = 12)]
    pub pillars: usize,
    /// Radius of a pillar, m.
    #[arg(long, default_value_t = 0.25)]
    pub pillar_radius: f64,
    /// Jitter, obstacle-free twin.
    #[command(flatten)]
    pub room: RoomArgs,
    /// Model, seed, name, output.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Robots per axis of a grid (`10x10`, `3x3x3`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GridSize(pub Vec<usize>);

fn parse_size(s: &str) -> Result<GridSize, String> {
    let axes: Result<Vec<usize>, _> = s.split(['x', 'X']).map(|a| a.trim().parse()).collect();
    match axes {
        Ok(axes) if (2..=3).contains(&axes.len()) && !axes.contains(&0) => Ok(GridSize(axes)),
        _ => Err(format!(
            "expected 2 or 3 positive counts separated by x (10x10, 3x3x3), got {s:?}"
        )),
    }
}

/// Where a scene's robots are: a `[grid]` table that `scenario` expands, or explicit lists.
#[derive(Debug, Clone, PartialEq)]
pub enum Layout {
    /// `[grid]`: size, spacing, jitter, origin.
    Grid {
        /// Robots per axis.
        size: Vec<usize>,
        /// Spacing, m.
        spacing: f64,
        /// Start jitter, m.
        jitter: f64,
        /// Grid point `[0, 0(, 0)]`, when not the origin.
        origin: Option<Vec<f64>>,
    },
    /// `[robots]`: explicit starts and goals.
    Robots(Placement),
}

/// A scene before it is written: what [`render`] needs besides the settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Default scenario name.
    pub name: String,
    /// One line saying what the scene is.
    pub description: String,
    /// The robots.
    pub layout: Layout,
    /// Number of robots.
    pub robots: usize,
    /// The longest start-to-goal distance of a robot, m (of a grid, whose permutation the
    /// run's seed draws: its largest possible value, the grid's diagonal).
    pub longest_move: f64,
    /// The static obstacles (`[[obstacles]]`).
    pub obstacles: Vec<planner::Obstacle>,
}

impl Scene {
    /// A scene of explicit starts and goals (`[robots]`) among `obstacles`.
    fn of_placement(
        name: String,
        description: String,
        placement: Placement,
        obstacles: Vec<planner::Obstacle>,
    ) -> Self {
        Scene {
            name,
            description,
            robots: placement.start.len(),
            longest_move: placement.longest_move(),
            layout: Layout::Robots(placement),
            obstacles,
        }
    }
}

impl Family {
    /// The options every family has.
    pub fn common(&self) -> &CommonArgs {
        match self {
            Family::Grid(a) => &a.common,
            Family::Circle(a) => &a.common,
            Family::RandomBox(a) => &a.common,
            Family::Streams(a) => &a.common,
            Family::Corridor(a) => &a.common,
            Family::Doorway(a) => &a.common,
            Family::Pillars(a) => &a.common,
        }
    }

    /// The scene these options describe.
    pub fn scene(&self) -> Result<Scene, GeometryError> {
        let model = self.common().model;
        let seed = self.common().seed;
        let (name, description, placement) = match self {
            Family::Grid(a) => return grid_scene(a),
            Family::Corridor(_) | Family::Doorway(_) | Family::Pillars(_) => {
                return self.room_scene();
            }
            Family::Circle(a) => (
                format!("circle{}", a.n),
                format!(
                    "Antipodal circle: {} robots, neighbours {} m apart along a circle of radius \
                     {:.4} m, jitter {} m, seed {seed}.",
                    a.n,
                    a.spacing,
                    a.n as f64 * a.spacing / std::f64::consts::TAU,
                    a.jitter
                ),
                geometry::circle(a.n, a.spacing, a.jitter, seed)?,
            ),
            Family::RandomBox(a) => (
                format!("box{}", a.n),
                format!(
                    "Random permutation in a box: {} robots, {} robots/m^2 (side {:.4} m), starts \
                     (and goals) at least {} m apart, seed {seed}.",
                    a.n,
                    a.density,
                    (a.n as f64 / a.density).sqrt(),
                    a.min_separation
                ),
                geometry::random_box(a.n, a.density, a.min_separation, seed)?,
            ),
            Family::Streams(a) => (
                format!("streams{}", a.n),
                format!(
                    "Two streams crossing at right angles: 2 x {} robots in single file, {} m \
                     apart, jitter {} m, seed {seed}.",
                    a.n, a.lattice.spacing, a.lattice.jitter
                ),
                geometry::streams(a.n, a.lattice.spacing, a.lattice.jitter, seed)?,
            ),
        };
        let placement = match model {
            ModelArg::DoubleIntegrator | ModelArg::Unicycle => placement,
            ModelArg::Quadrotor => placement.lifted(ALTITUDE),
        };
        Ok(Scene::of_placement(
            name,
            description,
            placement,
            Vec::new(),
        ))
    }

    /// The scenes with obstacles ([`rooms`]): planar double integrators only (the other
    /// models' backup-set filter has no obstacle rows).
    fn room_scene(&self) -> Result<Scene, GeometryError> {
        let common = self.common();
        let seed = common.seed;
        if common.model != ModelArg::DoubleIntegrator {
            return Err(GeometryError::Invalid {
                option: "model",
                reason: "the obstacle families are planar double-integrator scenes (the other \
                         models' safety filter has no obstacle rows)"
                    .into(),
            });
        }
        let (name, description, (placement, obstacles), room) = match self {
            Family::Corridor(a) => (
                format!("corridor{}", a.n),
                format!(
                    "Corridor: 2 x {} robots swap sides through one corridor {} m wide and {} m \
                     long in a closed room, jitter {} m, seed {seed}.",
                    a.n, a.gap, a.length, a.room.jitter
                ),
                rooms::corridor(a.n, a.gap, a.length, a.room.jitter, seed)?,
                &a.room,
            ),
            Family::Doorway(a) => (
                format!("doorway{}", a.n),
                format!(
                    "Doorway: {} robots cross into the next room through one door {} m wide, \
                     jitter {} m, seed {seed}.",
                    a.n, a.door, a.room.jitter
                ),
                rooms::doorway(a.n, a.door, a.room.jitter, seed)?,
                &a.room,
            ),
            Family::Pillars(a) => (
                format!("pillars{}", a.n),
                format!(
                    "Pillars: {} robots on a square ring in a closed {} m room swap to the \
                     opposite point through {} pillars of radius {} m (placed from the seed), \
                     jitter {} m, seed {seed}.",
                    a.n, a.room_side, a.pillars, a.pillar_radius, a.room.jitter
                ),
                rooms::pillars(
                    a.n,
                    a.room_side,
                    a.pillars,
                    a.pillar_radius,
                    a.room.jitter,
                    seed,
                )?,
                &a.room,
            ),
            _ => unreachable!("room_scene is called for the obstacle families"),
        };
        let (name, description, obstacles) = if room.no_obstacles {
            (
                format!("{name}_bare"),
                format!("{description} Without its obstacles (the reference)."),
                Vec::new(),
            )
        } else {
            (name, description, obstacles)
        };
        Ok(Scene::of_placement(name, description, placement, obstacles))
    }
}

fn grid_scene(a: &GridArgs) -> Result<Scene, GeometryError> {
    let model = a.common.model;
    let axes = model.kind().model(0.1).pos_dim();
    let size = &a.size.0;
    let text = size.iter().map(usize::to_string).collect::<Vec<_>>();
    if size.len() != axes {
        return Err(GeometryError::Invalid {
            option: "size",
            reason: format!(
                "{} has {} axes; the {} grid needs {axes} (e.g. {})",
                text.join("x"),
                size.len(),
                model.kind().name(),
                if axes == 2 { "10x10" } else { "3x3x3" }
            ),
        });
    }
    geometry::check_positive("spacing", a.lattice.spacing)?;
    geometry::check_jitter(a.lattice.jitter, a.lattice.spacing)?;
    let robots = scenario::grid_count(size);
    geometry::check_count("size", robots)?;
    let longest_move = a.lattice.spacing
        * size
            .iter()
            .map(|&s| ((s - 1) as f64).powi(2))
            .sum::<f64>()
            .sqrt();
    Ok(Scene {
        name: format!("grid{}", text.join("x")),
        description: format!(
            "{} grid swap: {robots} robots {} m apart go to a random permutation of the grid \
             positions (drawn from the seed), start jitter {} m.",
            text.join("x"),
            a.lattice.spacing,
            a.lattice.jitter
        ),
        layout: Layout::Grid {
            size: size.clone(),
            spacing: a.lattice.spacing,
            jitter: a.lattice.jitter,
            // Lifted off the ground as scenarios/grid3x3x3.toml (cosmetic for the model).
            origin: (model == ModelArg::Quadrotor).then(|| vec![0.0, 0.0, ALTITUDE]),
        },
        robots,
        longest_move,
        obstacles: Vec::new(),
    })
}

/// The tick limit of a scene whose longest start-to-goal distance is `distance` (its
/// diameter for a circle, its diagonal for a grid): enough simulated time to cover it at
/// [`MODEST_SPEED`], and at least [`MIN_SIM_TIME_S`]: `ceil(max(30 s, D / 0.2 m/s) / dt)`.
/// A run ends earlier when every robot is at its goal; the limit only stops a deadlock.
pub fn max_ticks(distance: f64, dt: f64) -> u64 {
    let seconds = (distance / MODEST_SPEED).max(MIN_SIM_TIME_S);
    // Rounded first: 30 s / 0.1 s is 300, not 301, whatever the last bit of dt says.
    ((seconds / dt * 1e6).round() / 1e6).ceil() as u64
}

/// The settings text without its own header paragraph (the leading comment block up to the
/// first blank line, which describes the settings file and not the scenario), and its `dt`.
fn settings_body(text: &str, file: &str) -> Result<(String, f64)> {
    let table: toml::Table =
        toml::from_str(text).with_context(|| format!("the shipped settings {file}"))?;
    let dt = table
        .get("dynamics")
        .and_then(|d| d.get("dt"))
        .and_then(toml::Value::as_float)
        .with_context(|| format!("the shipped settings {file} have no [dynamics] dt"))?;
    let mut lines = text.lines().peekable();
    while lines.next_if(|l| l.starts_with('#')).is_some() {}
    while lines.next_if(|l| l.trim().is_empty()).is_some() {}
    Ok((lines.collect::<Vec<_>>().join("\n") + "\n", dt))
}

/// `body` with `max_ticks = ticks` (and why) inserted right below its one `[sim]` line.
fn with_max_ticks(body: &str, ticks: u64, why: &str, file: &str) -> Result<String> {
    let sims = body.lines().filter(|l| l.trim() == "[sim]").count();
    ensure!(
        sims == 1,
        "the shipped settings {file} need exactly one [sim] line, found {sims}"
    );
    let mut out = String::with_capacity(body.len() + 200);
    for line in body.lines() {
        out.push_str(line);
        out.push('\n');
        if line.trim() == "[sim]" {
            comment(&mut out, why);
            let _ = writeln!(out, "max_ticks = {ticks}");
        }
    }
    Ok(out)
}

/// `text` as `#` comment lines of at most about 95 characters (words are never split).
fn comment(out: &mut String, text: &str) {
    let mut line = String::from("#");
    for word in text.split_whitespace() {
        if line.len() > 1 && line.len() + 1 + word.len() > 95 {
            let _ = writeln!(out, "{line}");
            line = String::from("#");
        }
        line.push(' ');
        line.push_str(word);
    }
    let _ = writeln!(out, "{line}");
}

fn point(p: &[f64]) -> String {
    let c: Vec<String> = p.iter().map(|v| format!("{v:.4}")).collect();
    format!("[{}]", c.join(", "))
}

fn write_layout(out: &mut String, layout: &Layout) {
    match layout {
        Layout::Grid {
            size,
            spacing,
            jitter,
            origin,
        } => {
            let size: Vec<String> = size.iter().map(usize::to_string).collect();
            let _ = writeln!(
                out,
                "[grid]\nsize = [{}]\nspacing = {spacing:?}",
                size.join(", ")
            );
            let _ = writeln!(out, "jitter = {jitter:?}");
            if let Some(o) = origin {
                let o: Vec<String> = o.iter().map(|v| format!("{v:?}")).collect();
                let _ = writeln!(out, "origin = [{}]", o.join(", "));
            }
        }
        Layout::Robots(p) => {
            out.push_str("[robots]\n");
            for (key, points) in [("start", &p.start), ("goal", &p.goal)] {
                let _ = writeln!(out, "{key} = [");
                for q in points {
                    let _ = writeln!(out, "  {},", point(q));
                }
                out.push_str("]\n");
            }
        }
    }
}

/// The scenario text of `family`, headed by `command` (the command line that asked for it).
pub fn render(family: &Family, command: &str) -> Result<String> {
    let common = family.common();
    let scene = family.scene()?;
    let name = common.name.clone().unwrap_or(scene.name.clone());
    let (settings, file) = common.model.settings();
    let (body, dt) = settings_body(settings, file)?;
    let ticks = max_ticks(scene.longest_move, dt);
    let why = format!(
        "Written by coordinator generate: ceil(max({MIN_SIM_TIME_S} s, D / {MODEST_SPEED} m/s) / \
         dt), D = {:.3} m the longest start-to-goal distance.",
        scene.longest_move
    );
    let body = with_max_ticks(&body, ticks, &why, file)?;
    let mut out = String::with_capacity(body.len() + 64 * scene.robots + 1024);
    comment(&mut out, &scene.description);
    let _ = writeln!(out, "# Written by:  {command}");
    comment(
        &mut out,
        &format!(
            "Everything after the robots is the shipped {} settings ({file}), copied unchanged \
             but for [sim] max_ticks. Run it with:  coordinator run {}",
            common.model.kind().name(),
            common.out.display()
        ),
    );
    out.push('\n');
    let _ = writeln!(
        out,
        "name = {}\nseed = {}\n",
        toml_string(&name),
        common.seed
    );
    write_layout(&mut out, &scene.layout);
    out.push('\n');
    out.push_str(&body);
    write_obstacles(&mut out, &scene.obstacles)?;
    check(&out, &name, scene.robots, common)?;
    Ok(out)
}

/// The `[[obstacles]]` tables (after the settings, so the settings' tables stay as they are).
fn write_obstacles(out: &mut String, obstacles: &[planner::Obstacle]) -> Result<()> {
    #[derive(serde::Serialize)]
    struct Tables<'a> {
        obstacles: &'a [planner::Obstacle],
    }
    if obstacles.is_empty() {
        return Ok(());
    }
    out.push_str("\n# Static obstacles (issue 27): walls, boxes and pillars.\n");
    out.push_str(&toml::to_string(&Tables { obstacles }).context("writing the obstacles")?);
    Ok(())
}

/// Parses and validates the generated text as `coordinator run` will.
fn check(text: &str, name: &str, robots: usize, common: &CommonArgs) -> Result<()> {
    let named_ok = !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    ensure!(
        named_ok,
        "--name {name:?}: must be 1-64 characters of A-Z, a-z, 0-9, '-', '_'"
    );
    let s = Scenario::parse(text, &common.out).context(
        "the generated scenario does not validate (a bug of `coordinator generate` or of its \
         shipped settings; nothing was written)",
    )?;
    ensure!(
        s.n_robots() == robots && s.dynamics.model == common.model.kind(),
        "the generated scenario has {} robots of model {}, expected {robots} of {}",
        s.n_robots(),
        s.dynamics.model.name(),
        common.model.kind().name()
    );
    Ok(())
}

/// A TOML basic string (the name is checked to need no escapes; quoted for safety anyway).
fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_owned()).to_string()
}

/// `argv` as one shell command line starting with `coordinator`, each argument quoted when
/// it has characters a shell would interpret.
pub fn shell_command(argv: impl IntoIterator<Item = String>) -> String {
    let mut words = vec!["coordinator".to_owned()];
    for a in argv.into_iter().skip(1) {
        let plain = !a.is_empty()
            && a.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"-_./=:,+@%".contains(&b));
        words.push(if plain {
            a
        } else {
            format!("'{}'", a.replace('\'', r"'\''"))
        });
    }
    words.join(" ")
}

/// `coordinator generate`: renders, validates and writes the scenario file.
pub fn main_generate(args: &GenerateArgs) -> Result<()> {
    let common = args.family.common();
    let command = shell_command(std::env::args_os().map(|a| a.to_string_lossy().into_owned()));
    let text = render(&args.family, &command)?;
    write_file(&common.out, &text)?;
    println!("wrote {}", common.out.display());
    Ok(())
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    if path.is_dir() {
        bail!("--out {}: is a directory", path.display());
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests;
