//! One tick of a run log turned into Foxglove messages ([`SceneBuilder`]): the one place
//! that decides what a run looks like in Foxglove, used by the MCAP export and by the live
//! server alike.
//!
//! Per robot `i`, one scene entity `robot<i>` in frame `world` with:
//! - its body: a sphere (3-D models) or a flat cylinder (planar models) of diameter
//!   `sim.collision_radius`, so that two bodies touch exactly when the pair is at the
//!   collision distance;
//! - the repulsion radius `cost.radius` R as a translucent disc (planar) or sphere (3-D) of
//!   radius R around it: a neighbour whose centre is inside is repelled;
//! - its id as a text label, its goal as a cube, a trail of its last [`TRAIL_TICKS`]
//!   positions fading into the past;
//! - its planned trajectory of the tick (the logged plan rolled out through the planning
//!   model from the true state; absent with `--no-plans` and for unsolved ticks);
//! - lines to the players it selected this tick.
//!
//! Besides the scene: a `world -> robot<i>` transform per robot (position and orientation),
//! a [`RobotStatus`] per robot for the plot panel, and `foxglove.Log` lines when a robot's
//! status or its safety filter's outcome changes (and at the start and end of a run).

use std::collections::VecDeque;

use anyhow::{Context, Result, ensure};
use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, Log,
    Point3, Pose, Quaternion, SceneEntity, SceneEntityDeletion, SceneUpdate, SpherePrimitive,
    TextPrimitive, Timestamp, Vector3, line_primitive, log, scene_entity_deletion,
};
use planner::Model;
use planner::{Dynamics, RobotModel};
use runlog::{AgentRecord, AgentStatus, EndRecord, FilterRecord, LogHeader, TickRecord};
use scenario::Scenario;

/// How many past positions a robot's trail shows.
pub const TRAIL_TICKS: usize = 20;

/// In how many strips of decreasing opacity the trail fades.
pub const TRAIL_STEPS: usize = 4;

/// Index in a robot entity's `lines` of its plan (a line strip, no points without a plan);
/// [`LINE_SELECTED`] is its lines to the selected players (a line list), and the trail's
/// strips follow.
pub const LINE_PLAN: usize = 0;
/// See [`LINE_PLAN`].
pub const LINE_SELECTED: usize = 1;

/// The frame every entity is drawn in.
pub const WORLD_FRAME: &str = "world";

/// The frame of robot `i` (child of [`WORLD_FRAME`]).
pub fn robot_frame(i: usize) -> String {
    format!("robot{i}")
}

/// One robot's tick for the plot panel: `/robot<i>/status`.
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub struct RobotStatus {
    /// The tick.
    pub tick: u64,
    /// The robot.
    pub robot: u32,
    /// Solver status name (`converged`, `fallback`, ...; `end` for the final state).
    pub status: String,
    /// Index of the status in `runlog::AgentStatus::ALL` (converged = 0); -1 for `end`.
    pub status_code: i32,
    /// Newton iterations.
    pub iterations: u32,
    /// Residual of the first-order conditions (NaN when nothing was solved).
    pub residual: f64,
    /// Safety filter outcome: `off`, `unchanged`, `modified` or `infeasible`.
    pub filter: String,
    /// Whether the filter changed the control (modified or infeasible): 0 or 1, plottable.
    pub filter_active: u32,
    /// Norm of the filter's change of the control.
    pub filter_change: f64,
    /// Whether the control was clipped to the limits.
    pub clipped: bool,
    /// Number of players selected.
    pub players: u32,
    /// Robots within the communication radius.
    pub candidates: u32,
    /// Distance from the robot's position to its goal, m.
    pub goal_distance: f64,
}

/// Everything one tick (or the final state) sends, stamped `time_ns`.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Log time of every message of the frame, ns.
    pub time_ns: u64,
    /// `/scene`.
    pub scene: SceneUpdate,
    /// `/tf`.
    pub transforms: FrameTransforms,
    /// `/robot<i>/status`, one per robot (none for the final state).
    pub status: Vec<RobotStatus>,
    /// `/log`.
    pub logs: Vec<Log>,
}

/// A colour-blind-safe palette (Okabe and Ito), cycled over the robot ids.
const PALETTE: [[f64; 3]; 7] = [
    [0.902, 0.624, 0.0],
    [0.337, 0.706, 0.914],
    [0.0, 0.620, 0.451],
    [0.941, 0.894, 0.259],
    [0.0, 0.447, 0.698],
    [0.835, 0.369, 0.0],
    [0.800, 0.475, 0.655],
];

fn color(i: usize, a: f64) -> Color {
    let [r, g, b] = PALETTE[i % PALETTE.len()];
    Color { r, g, b, a }
}

fn grey(a: f64) -> Color {
    Color {
        r: 0.5,
        g: 0.5,
        b: 0.5,
        a,
    }
}

/// Turns a run's records into [`Frame`]s, keeping the trails across ticks.
pub struct SceneBuilder {
    model: Model,
    n: usize,
    nx: usize,
    nu: usize,
    spatial: bool,
    collision: f64,
    repulsion: f64,
    goals: Vec<[f64; 3]>,
    trails: Vec<VecDeque<Point3>>,
    last_status: Vec<Option<(AgentStatus, &'static str)>>,
    name: String,
    obstacles: Vec<planner::Obstacle>,
    /// Top of the obstacles drawn in 3-D: 2 m above the highest goal.
    ceiling: f64,
}

impl SceneBuilder {
    /// A builder for the run of `header` (its scenario is read from the header).
    pub fn new(header: &LogHeader) -> Result<Self> {
        let sc = header
            .scenario()
            .context("reading the scenario in the log header")?;
        Self::of_scenario(&sc, header)
    }

    fn of_scenario(sc: &Scenario, header: &LogHeader) -> Result<Self> {
        let model = sc.model();
        let n = header.n_robots;
        ensure!(
            model.state_dim() == header.state_dim && model.control_dim() == header.control_dim,
            "the log header's state/control dimensions {}/{} are not the {} model's",
            header.state_dim,
            header.control_dim,
            sc.dynamics.model.name()
        );
        let goals = (0..n)
            .map(|i| model.pose(&sc.goal_state(i)).0)
            .collect::<Vec<_>>();
        Ok(Self {
            nx: model.state_dim(),
            nu: model.control_dim(),
            spatial: model.pos_dim() == 3,
            model,
            n,
            collision: sc.sim.collision_radius,
            repulsion: sc.cost.radius,
            trails: vec![VecDeque::with_capacity(TRAIL_TICKS + 1); n],
            last_status: vec![None; n],
            name: sc.name.clone(),
            obstacles: sc.obstacles.clone(),
            ceiling: goals.iter().map(|g| g[2]).fold(0.0, f64::max) + 2.0,
            goals,
        })
    }

    /// The number of robots.
    pub fn robots(&self) -> usize {
        self.n
    }

    /// The scene update that clears everything drawn before (a sweep's next run) and the
    /// log line that names the run.
    pub fn start(&self, time_ns: u64, run: &str) -> (SceneUpdate, Log) {
        let scene = SceneUpdate {
            deletions: vec![SceneEntityDeletion {
                timestamp: Some(stamp(time_ns)),
                r#type: scene_entity_deletion::Type::All as i32,
                id: String::new(),
            }],
            entities: Vec::new(),
        };
        let msg = format!("run {run}: scenario {}, {} robots", self.name, self.n);
        (scene, log_line(time_ns, log::Level::Info, msg))
    }

    /// The frame of one tick record.
    pub fn tick(&mut self, rec: &TickRecord, time_ns: u64) -> Frame {
        let positions = self.positions(&rec.states);
        let mut logs = Vec::new();
        let mut status = Vec::with_capacity(self.n);
        let mut entities = Vec::with_capacity(self.n);
        for i in 0..self.n {
            let a = &rec.agents[i];
            self.push_trail(i, &positions[i]);
            let plan = self.plan_line(i, &rec.states, a);
            let selected = selected_lines(i, &positions, &a.selected);
            entities.push(self.entity(i, &rec.states, time_ns, [plan, selected]));
            status.push(self.status(i, rec.tick, a, &positions[i]));
            if let Some(l) = self.status_change(i, rec.tick, a, time_ns) {
                logs.push(l);
            }
        }
        self.frame(time_ns, entities, &rec.states, status, logs)
    }

    /// The frame of the final states (no plans, no selections, no status).
    pub fn end(&mut self, end: &EndRecord, time_ns: u64) -> Frame {
        let mut entities = Vec::with_capacity(self.n);
        for i in 0..self.n {
            let p = self.position(&end.final_states, i);
            self.push_trail(i, &p);
            let none = [
                self.plan_line(i, &end.final_states, &runlog::AFTER_END),
                selected_lines(i, &[], &[]),
            ];
            entities.push(self.entity(i, &end.final_states, time_ns, none));
        }
        let reached = end.reached.iter().filter(|&&r| r).count();
        let msg = format!(
            "run ended after {} ticks ({:?}): {reached}/{} robots at their goals",
            end.ticks, end.reason, self.n
        );
        let logs = vec![log_line(time_ns, log::Level::Info, msg)];
        self.frame(time_ns, entities, &end.final_states, Vec::new(), logs)
    }

    /// A frame of the robots' `entities` and the obstacles at `states`.
    fn frame(
        &self,
        time_ns: u64,
        mut entities: Vec<SceneEntity>,
        states: &[f64],
        status: Vec<RobotStatus>,
        logs: Vec<Log>,
    ) -> Frame {
        entities.extend(self.obstacles_entity(time_ns));
        Frame {
            time_ns,
            scene: SceneUpdate {
                deletions: Vec::new(),
                entities,
            },
            transforms: self.transforms(states, time_ns),
            status,
            logs,
        }
    }

    /// The scenario's obstacles, in every frame: a live viewer that joins late sees them too.
    fn obstacles_entity(&self, time_ns: u64) -> Option<SceneEntity> {
        super::obstacles::entity(&self.obstacles, self.spatial, self.ceiling, time_ns)
    }

    fn position(&self, states: &[f64], i: usize) -> Point3 {
        let [x, y, z] = self.model.pose(&states[i * self.nx..(i + 1) * self.nx]).0;
        Point3 { x, y, z }
    }

    fn positions(&self, states: &[f64]) -> Vec<Point3> {
        (0..self.n).map(|i| self.position(states, i)).collect()
    }

    fn push_trail(&mut self, i: usize, p: &Point3) {
        let t = &mut self.trails[i];
        t.push_back(*p);
        while t.len() > TRAIL_TICKS {
            t.pop_front();
        }
    }

    /// Robot `i`'s body, repulsion disc, label, goal, and its lines: `plan_selected` (see
    /// [`LINE_PLAN`]) and the trail.
    fn entity(
        &self,
        i: usize,
        states: &[f64],
        time_ns: u64,
        plan_selected: [LinePrimitive; 2],
    ) -> SceneEntity {
        let (pos, q) = self.model.pose(&states[i * self.nx..(i + 1) * self.nx]);
        let (rc, r) = (self.collision, self.repulsion);
        let body = pose(pos, q);
        let mut e = SceneEntity {
            timestamp: Some(stamp(time_ns)),
            frame_id: WORLD_FRAME.into(),
            id: robot_frame(i),
            ..Default::default()
        };
        if self.spatial {
            e.spheres.push(SpherePrimitive {
                pose: Some(body),
                size: Some(vec3(rc, rc, rc)),
                color: Some(color(i, 0.95)),
            });
            e.spheres.push(SpherePrimitive {
                pose: Some(body),
                size: Some(vec3(2.0 * r, 2.0 * r, 2.0 * r)),
                color: Some(color(i, 0.08)),
            });
        } else {
            e.cylinders
                .push(cylinder(pos, rc, 0.5 * rc, color(i, 0.95)));
            e.cylinders
                .push(cylinder(pos, 2.0 * r, 0.01, color(i, 0.12)));
        }
        e.texts.push(TextPrimitive {
            pose: Some(pose([pos[0], pos[1], pos[2] + rc], IDENTITY)),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: Some(Color {
                r: 0.1,
                g: 0.1,
                b: 0.1,
                a: 1.0,
            }),
            text: i.to_string(),
        });
        let g = self.goals[i];
        e.cubes.push(CubePrimitive {
            pose: Some(pose(g, IDENTITY)),
            size: Some(vec3(0.5 * rc, 0.5 * rc, 0.5 * rc)),
            color: Some(color(i, 0.6)),
        });
        e.lines.extend(plan_selected);
        self.trail_lines(i, &mut e.lines);
        e
    }

    /// The trail in [`TRAIL_STEPS`] strips, older ones fainter (a few colours instead of one
    /// per point keeps the messages small: the MCAP is not compressed).
    fn trail_lines(&self, i: usize, lines: &mut Vec<LinePrimitive>) {
        let points = &self.trails[i];
        let per = (TRAIL_TICKS / TRAIL_STEPS).max(1);
        let (mut end, mut age) = (points.len().saturating_sub(1), 0);
        while end > 0 {
            let start = end.saturating_sub(per);
            lines.push(LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                thickness: 2.0,
                scale_invariant: true,
                // Each strip begins where the older one ends: the trail is continuous.
                points: points.range(start..=end).copied().collect(),
                color: Some(color(i, 0.8 * (1.0 - age as f64 / TRAIL_STEPS as f64))),
                ..Default::default()
            });
            end = start;
            age += 1;
        }
    }

    /// The plan of the tick rolled out from the true state: `T + 1` points from the robot's
    /// position (no points when no plan was logged).
    fn plan_line(&self, i: usize, states: &[f64], a: &AgentRecord) -> LinePrimitive {
        let mut points = Vec::new();
        let steps = a.plan.len() / self.nu.max(1);
        if steps > 0 {
            let mut x = states[i * self.nx..(i + 1) * self.nx].to_vec();
            let mut next = vec![0.0; self.nx];
            points.reserve(steps + 1);
            points.push(to_point(self.model.pose(&x).0));
            for u in a.plan.chunks_exact(self.nu) {
                self.model.step(&x, u, &mut next);
                std::mem::swap(&mut x, &mut next);
                points.push(to_point(self.model.pose(&x).0));
            }
        }
        LinePrimitive {
            r#type: line_primitive::Type::LineStrip as i32,
            thickness: 3.0,
            scale_invariant: true,
            points,
            color: Some(color(i, 0.9)),
            ..Default::default()
        }
    }

    fn transforms(&self, states: &[f64], time_ns: u64) -> FrameTransforms {
        let transforms = (0..self.n)
            .map(|i| {
                let (p, q) = self.model.pose(&states[i * self.nx..(i + 1) * self.nx]);
                FrameTransform {
                    timestamp: Some(stamp(time_ns)),
                    parent_frame_id: WORLD_FRAME.into(),
                    child_frame_id: robot_frame(i),
                    translation: Some(vec3(p[0], p[1], p[2])),
                    rotation: Some(quat(q)),
                }
            })
            .collect();
        FrameTransforms { transforms }
    }

    fn status(&self, i: usize, tick: u64, a: &AgentRecord, p: &Point3) -> RobotStatus {
        let g = self.goals[i];
        let goal_distance =
            ((p.x - g[0]).powi(2) + (p.y - g[1]).powi(2) + (p.z - g[2]).powi(2)).sqrt();
        RobotStatus {
            tick,
            robot: i as u32,
            status: a.status.name().into(),
            status_code: status_code(a.status),
            iterations: a.iterations,
            residual: a.residual,
            filter: a.filter.name().into(),
            filter_active: u32::from(matches!(
                a.filter,
                FilterRecord::Modified { .. } | FilterRecord::Infeasible { .. }
            )),
            filter_change: a.filter.change(),
            clipped: a.clipped,
            players: a.selected.len() as u32,
            candidates: a.candidates,
            goal_distance,
        }
    }

    /// A log line when robot `i`'s status, or whether its filter was infeasible, changed
    /// since its previous tick (the first tick counts as a change unless it converged).
    fn status_change(&mut self, i: usize, tick: u64, a: &AgentRecord, time_ns: u64) -> Option<Log> {
        let now = (a.status, infeasible_name(a.filter));
        let before = self.last_status[i].replace(now);
        let quiet_start = before.is_none()
            && matches!(a.status, AgentStatus::Converged | AgentStatus::NoGame)
            && now.1.is_empty();
        if before == Some(now) || quiet_start {
            return None;
        }
        let level = match a.status {
            AgentStatus::Converged | AgentStatus::NoGame => log::Level::Info,
            AgentStatus::Fallback | AgentStatus::Missed | AgentStatus::Dead => log::Level::Error,
            _ => log::Level::Warning,
        };
        let level = if now.1.is_empty() {
            level
        } else {
            level.max(log::Level::Warning)
        };
        let msg = format!(
            "tick {tick}: robot {i} {}{} (residual {:.3e}, {} iterations)",
            a.status.name(),
            now.1,
            a.residual,
            a.iterations
        );
        Some(log_line(time_ns, level, msg))
    }
}

fn infeasible_name(f: FilterRecord) -> &'static str {
    match f {
        FilterRecord::Infeasible { .. } => ", safety filter infeasible (braking)",
        _ => "",
    }
}

/// Index of `s` in [`AgentStatus::ALL`].
pub fn status_code(s: AgentStatus) -> i32 {
    AgentStatus::ALL
        .iter()
        .position(|&x| x == s)
        .map_or(-1, |p| p as i32)
}

/// Lines from robot `i` to each player it selected.
fn selected_lines(i: usize, positions: &[Point3], selected: &[u32]) -> LinePrimitive {
    let mut points = Vec::with_capacity(2 * selected.len());
    for &j in selected {
        if let Some(q) = positions.get(j as usize) {
            points.push(positions[i]);
            points.push(*q);
        }
    }
    LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        thickness: 1.0,
        scale_invariant: true,
        points,
        color: Some(grey(0.7)),
        ..Default::default()
    }
}

fn log_line(time_ns: u64, level: log::Level, message: String) -> Log {
    Log {
        timestamp: Some(stamp(time_ns)),
        level: level as i32,
        message,
        name: "localgames".into(),
        ..Default::default()
    }
}

const IDENTITY: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

/// A flat cylinder of `diameter` and `height` standing on the plane at the robot's position.
fn cylinder(pos: [f64; 3], diameter: f64, height: f64, color: Color) -> CylinderPrimitive {
    CylinderPrimitive {
        pose: Some(pose([pos[0], pos[1], pos[2] + 0.5 * height], IDENTITY)),
        size: Some(vec3(diameter, diameter, height)),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color),
    }
}

/// A message timestamp of `ns` nanoseconds since the epoch.
pub fn stamp(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

fn vec3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

fn quat(q: [f64; 4]) -> Quaternion {
    Quaternion {
        x: q[0],
        y: q[1],
        z: q[2],
        w: q[3],
    }
}

fn pose(p: [f64; 3], q: [f64; 4]) -> Pose {
    Pose {
        position: Some(vec3(p[0], p[1], p[2])),
        orientation: Some(quat(q)),
    }
}

fn to_point(p: [f64; 3]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> LogHeader {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3.toml");
        let sc = Scenario::load(&path).map(Scenario::resolve);
        let sc = sc.unwrap_or_else(|e| panic!("{e}"));
        let m = sc.model();
        LogHeader {
            format_version: runlog::FORMAT_VERSION,
            protocol_version: 0,
            scenario_toml: sc.to_toml().unwrap_or_else(|e| panic!("{e}")),
            n_robots: sc.n_robots(),
            state_dim: m.state_dim(),
            control_dim: m.control_dim(),
            pos_dim: m.pos_dim(),
            dt: sc.dynamics.dt,
        }
    }

    fn record(
        h: &LogHeader,
        tick: u64,
        x: f64,
        status: AgentStatus,
        plan_steps: usize,
    ) -> TickRecord {
        let n = h.n_robots;
        let mut states = vec![0.0; n * h.state_dim];
        for i in 0..n {
            states[i * h.state_dim] = x + i as f64;
        }
        let mut a = AgentRecord::unsolved(status);
        a.plan = vec![0.5; plan_steps * h.control_dim];
        a.selected = vec![1, 2];
        TickRecord {
            tick,
            states,
            controls: vec![0.0; n * h.control_dim],
            agents: vec![a; n],
            inert: vec![false; n],
        }
    }

    #[test]
    fn a_tick_draws_every_robot_with_its_plan_selection_and_trail() -> Result<()> {
        let h = header();
        let mut b = SceneBuilder::new(&h)?;
        let f = b.tick(&record(&h, 0, 1.0, AgentStatus::Converged, 10), 7);
        assert_eq!(f.scene.entities.len(), 9);
        assert_eq!(f.transforms.transforms.len(), 9);
        assert_eq!(f.status.len(), 9);
        // Converged on the first tick: nothing to say.
        assert!(f.logs.is_empty(), "{:?}", f.logs);
        let e = &f.scene.entities[3];
        assert_eq!(e.id, "robot3");
        let body = e.cylinders[0].pose.and_then(|p| p.position);
        assert_eq!(body.map(|p| p.x), Some(4.0));
        let plan = &e.lines[LINE_PLAN];
        assert_eq!(plan.points.len(), 11);
        assert_eq!(plan.points[0].x, 4.0);
        // A constant positive control moves the double integrator forward.
        assert!(plan.points[10].x > plan.points[1].x);
        assert_eq!(e.lines[LINE_SELECTED].points.len(), 4);
        // The repulsion disc has radius R.
        let r = e.cylinders[1].size.map(|s| s.x);
        assert_eq!(r, Some(2.0 * b.repulsion));
        Ok(())
    }

    #[test]
    fn trails_are_capped_and_continuous_and_status_changes_are_logged() -> Result<()> {
        let h = header();
        let mut b = SceneBuilder::new(&h)?;
        let mut last = None;
        for k in 0..(3 * TRAIL_TICKS as u64) {
            let status = if k == 5 {
                AgentStatus::Fallback
            } else {
                AgentStatus::Converged
            };
            let f = b.tick(&record(&h, k, k as f64, status, 0), k);
            let logs = f.logs.len();
            assert_eq!(logs, if k == 5 || k == 6 { 9 } else { 0 }, "tick {k}");
            last = Some(f);
        }
        let f = last.unwrap_or_else(|| panic!("no frame"));
        let trail = &f.scene.entities[0].lines[LINE_SELECTED + 1..];
        assert_eq!(trail.len(), TRAIL_STEPS);
        let points: usize = trail.iter().map(|l| l.points.len() - 1).sum();
        assert_eq!(points + 1, TRAIL_TICKS);
        for w in trail.windows(2) {
            // Newest first; each strip starts where the older one ends.
            assert_eq!(w[0].points.first(), w[1].points.last());
            assert!(w[0].color.map(|c| c.a) > w[1].color.map(|c| c.a));
        }
        // No plan logged: an empty plan line.
        assert!(f.scene.entities[0].lines[LINE_PLAN].points.is_empty());
        assert_eq!(status_code(AgentStatus::Converged), 0);
        Ok(())
    }
}
