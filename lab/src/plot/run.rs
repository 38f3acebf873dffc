//! The figures of one run: snapshots (2-D, or a projected 3-D view for quadrotors) and the
//! animated GIF.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use plotters::coord::Shift;
use plotters::prelude::*;
use runlog::RunLog;
use runlog::files::{ANIMATION_SUFFIX, SNAPSHOTS_SUFFIX};
use scenario::PlanMethod;

use super::{EGO, IGNORED, PlotArgs, SELECTED, de, method_label};

mod animation;

pub use animation::animate;

/// A run read back for drawing.
#[derive(Debug, Clone)]
pub struct RunData {
    /// Scenario name.
    pub name: String,
    /// Method.
    pub method: PlanMethod,
    /// `p`.
    pub players: usize,
    /// Seed.
    pub seed: u64,
    /// Position dimension (2 or 3).
    pub dim: usize,
    /// Tick length, s.
    pub dt: f64,
    /// Repulsion radius R, m.
    pub radius: f64,
    /// Positions per state index (ticks, then the final state), per robot (z = 0 in 2-D).
    pub pos: Vec<Vec<[f64; 3]>>,
    /// Goal positions.
    pub goals: Vec<[f64; 3]>,
    /// Selected players per tick, per robot.
    pub selected: Vec<Vec<Vec<u32>>>,
    /// Bounding box of all positions and goals.
    pub lo: [f64; 3],
    /// Upper corner of the bounding box.
    pub hi: [f64; 3],
    /// The scenario's static obstacles, as outlines in the x-y plane (drawn in 2-D panels).
    pub obstacles: Vec<Vec<(f64, f64)>>,
}

impl RunData {
    /// Reads `log.bin` of a run directory.
    pub fn load(dir: &Path) -> Result<Self> {
        let log = RunLog::read(dir)?;
        let h = &log.header;
        let sc = h.scenario().context("the scenario in the log header")?;
        let (n, nx, pd) = (h.n_robots, h.state_dim, h.pos_dim.min(3));
        let to_pos = |states: &[f64]| -> Vec<[f64; 3]> {
            (0..n)
                .map(|i| {
                    let mut p = [0.0; 3];
                    p[..pd].copy_from_slice(&states[i * nx..i * nx + pd]);
                    p
                })
                .collect()
        };
        let mut pos: Vec<Vec<[f64; 3]>> = log.ticks.iter().map(|t| to_pos(&t.states)).collect();
        if let Some(end) = &log.end {
            pos.push(to_pos(&end.final_states));
        }
        ensure!(!pos.is_empty(), "{}: the log has no tick", dir.display());
        let goals: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let g = sc.goal_state(i);
                let mut p = [0.0; 3];
                p[..pd].copy_from_slice(&g[..pd]);
                p
            })
            .collect();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in pos.iter().flatten().chain(goals.iter()) {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        Ok(Self {
            name: sc.name.clone(),
            method: sc.planning.method,
            players: sc.planning.players,
            seed: sc.seed,
            dim: pd,
            dt: h.dt,
            radius: sc.cost.radius,
            pos,
            goals,
            selected: log
                .ticks
                .iter()
                .map(|t| t.agents.iter().map(|a| a.selected.clone()).collect())
                .collect(),
            lo,
            hi,
            obstacles: sc.obstacles.iter().map(obstacle_outline).collect(),
        })
    }

    /// Number of robots.
    pub fn n(&self) -> usize {
        self.goals.len()
    }

    /// The file-name stem `<name>-<method>-p<p>-s<seed>`.
    pub fn stem(&self) -> String {
        format!(
            "{}-{}-p{}-s{}",
            self.name, self.method, self.players, self.seed
        )
    }

    /// The players `ego` selected at state index `k` (the last tick's for the final state).
    pub fn selected_at(&self, k: usize, ego: usize) -> &[u32] {
        let k = k.min(self.selected.len().saturating_sub(1));
        self.selected
            .get(k)
            .and_then(|t| t.get(ego))
            .map_or(&[], Vec::as_slice)
    }

    fn color(&self, k: usize, j: usize, ego: Option<usize>) -> RGBColor {
        match ego {
            Some(e) if e == j => EGO,
            Some(e) if self.selected_at(k, e).contains(&(j as u32)) => SELECTED,
            Some(_) => IGNORED,
            None => robot_color(j),
        }
    }

    /// A square (cube) view: the box of the starts and goals with a margin of a quarter of
    /// its extent (at least R), grown where the trajectories leave it. Runs of the same
    /// scenario (e.g. two methods compared side by side) therefore get the same axes unless a
    /// robot strays beyond that margin.
    fn view(&self) -> ([f64; 3], f64) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in self.goals.iter().chain(self.pos[0].iter()) {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let ext = (0..self.dim).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
        let margin = (0.25 * ext).max(self.radius);
        for a in 0..self.dim {
            lo[a] = (lo[a] - margin).min(self.lo[a] - 0.5 * self.radius);
            hi[a] = (hi[a] + margin).max(self.hi[a] + 0.5 * self.radius);
        }
        let mut c = [0.0; 3];
        let mut half: f64 = 0.0;
        for a in 0..self.dim {
            c[a] = 0.5 * (lo[a] + hi[a]);
            half = half.max(0.5 * (hi[a] - lo[a]));
        }
        (c, half)
    }
}

/// 27 clearly different colours (Kelly's colours of maximum contrast without white, and six
/// more), so that a 3x3x3 run repeats none; beyond 27 the robot ids next to the discs tell
/// robots apart.
pub const ROBOT_COLORS: [RGBColor; 27] = [
    RGBColor(0xBE, 0x00, 0x32),
    RGBColor(0x00, 0x67, 0xA5),
    RGBColor(0x00, 0x88, 0x56),
    RGBColor(0xF3, 0x84, 0x00),
    RGBColor(0x87, 0x56, 0x92),
    RGBColor(0xF3, 0xC3, 0x00),
    RGBColor(0x22, 0x22, 0x22),
    RGBColor(0xA1, 0xCA, 0xF1),
    RGBColor(0xC2, 0xB2, 0x80),
    RGBColor(0x84, 0x84, 0x82),
    RGBColor(0xE6, 0x8F, 0xAC),
    RGBColor(0xF9, 0x93, 0x79),
    RGBColor(0x60, 0x4E, 0x97),
    RGBColor(0xF6, 0xA6, 0x00),
    RGBColor(0xB3, 0x44, 0x6C),
    RGBColor(0xDC, 0xD3, 0x00),
    RGBColor(0x88, 0x2D, 0x17),
    RGBColor(0x8D, 0xB6, 0x00),
    RGBColor(0x65, 0x45, 0x22),
    RGBColor(0xE2, 0x58, 0x22),
    RGBColor(0x2B, 0x3D, 0x26),
    RGBColor(0x00, 0x00, 0x80),
    RGBColor(0x00, 0x9B, 0x9B),
    RGBColor(0xD4, 0x00, 0xD4),
    RGBColor(0x5A, 0x5A, 0xFF),
    RGBColor(0x7F, 0x7F, 0x00),
    RGBColor(0x00, 0xD0, 0x00),
];

/// The fill of the static obstacles.
const OBSTACLE: RGBColor = RGBColor(120, 120, 120);

/// An obstacle's outline in the x-y plane (a 48-gon for round shapes, a capsule for a wall,
/// the rectangle of a box's x-y extent).
pub fn obstacle_outline(o: &planner::Obstacle) -> Vec<(f64, f64)> {
    use planner::Obstacle;
    use std::f64::consts::PI;
    let arc = |c: (f64, f64), r: f64, from: f64, span: f64, k: usize| {
        (0..=k).map(move |s| {
            let a = from + span * s as f64 / k as f64;
            (c.0 + r * a.cos(), c.1 + r * a.sin())
        })
    };
    match o {
        Obstacle::Disc { center, radius }
        | Obstacle::Sphere { center, radius }
        | Obstacle::Cylinder { center, radius } => {
            arc((center[0], center[1]), *radius, 0.0, 2.0 * PI, 48).collect()
        }
        Obstacle::Wall {
            from,
            to,
            thickness,
        } => {
            let (a, b) = ((from[0], from[1]), (to[0], to[1]));
            let dir = (b.1 - a.1).atan2(b.0 - a.0);
            let half = 0.5 * thickness;
            arc(b, half, dir - 0.5 * PI, PI, 12)
                .chain(arc(a, half, dir + 0.5 * PI, PI, 12))
                .collect()
        }
        Obstacle::Box { min, max } => vec![
            (min[0], min[1]),
            (max[0], min[1]),
            (max[0], max[1]),
            (min[0], max[1]),
        ],
    }
}

/// Robot `j`'s colour when no ego is chosen.
pub fn robot_color(j: usize) -> RGBColor {
    ROBOT_COLORS[j % ROBOT_COLORS.len()]
}

/// Drawing options of one panel.
struct Panel<'a> {
    caption: &'a str,
    ego: Option<usize>,
    trace: usize,
    font: u32,
}

/// A robot: a filled disc of radius `r_px` pixels with a thin outline.
fn robot_disc<C: Clone>(p: C, r_px: i32, color: RGBColor) -> [Circle<C, i32>; 2] {
    [
        Circle::new(p.clone(), r_px, color.mix(0.85).filled()),
        Circle::new(p, r_px, BLACK.mix(0.5).stroke_width(1)),
    ]
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    d: &RunData,
    k: usize,
    o: &Panel,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let k = k.min(d.pos.len() - 1);
    let (c, half) = d.view();
    let from = k.saturating_sub(o.trace);
    if d.dim == 3 {
        return draw_panel_3d(area, d, k, from, c, half, o);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(o.caption, ("sans-serif", o.font))
        .margin(6)
        .x_label_area_size(2 * o.font + 10)
        .y_label_area_size(2 * o.font + 22)
        .build_cartesian_2d((c[0] - half)..(c[0] + half), (c[1] - half)..(c[1] + half))
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_labels(5)
        .y_labels(5)
        .x_desc("x [m]")
        .y_desc("y [m]")
        .axis_desc_style(("sans-serif", o.font.saturating_sub(2).max(8)))
        .label_style(("sans-serif", o.font.saturating_sub(4).max(8)))
        .max_light_lines(1)
        .light_line_style(RGBColor(242, 242, 242))
        .draw()
        .map_err(de)?;
    let grey = RGBColor(170, 170, 170);
    chart
        .draw_series(
            d.obstacles
                .iter()
                .map(|o| Polygon::new(o.clone(), OBSTACLE.filled())),
        )
        .map_err(de)?;
    chart
        .draw_series(
            d.goals
                .iter()
                .map(|g| Cross::new((g[0], g[1]), 4, grey.stroke_width(1))),
        )
        .map_err(de)?;
    for j in 0..d.n() {
        let color = d.color(k, j, o.ego);
        chart
            .draw_series(LineSeries::new(
                (from..=k).map(|t| (d.pos[t][j][0], d.pos[t][j][1])),
                color.stroke_width(2),
            ))
            .map_err(de)?;
    }
    // Circles of diameter R: touching circles mean the repulsion is about to act.
    let (px0, _) = chart.backend_coord(&(c[0], c[1]));
    let (px1, _) = chart.backend_coord(&(c[0] + 0.5 * d.radius, c[1]));
    let r_px = (px1 - px0).abs().max(2);
    for j in 0..d.n() {
        let color = d.color(k, j, o.ego);
        let p = (d.pos[k][j][0], d.pos[k][j][1]);
        chart.draw_series(robot_disc(p, r_px, color)).map_err(de)?;
    }
    let font = id_font(o.font);
    chart
        .draw_series((0..d.n()).map(|j| {
            let p = (d.pos[k][j][0], d.pos[k][j][1]);
            EmptyElement::at(p) + Text::new(j.to_string(), (r_px - 1, -r_px - 4), font.clone())
        }))
        .map_err(de)?;
    Ok(())
}

/// The font of the robot ids.
fn id_font(panel_font: u32) -> TextStyle<'static> {
    ("sans-serif", panel_font.saturating_sub(3).max(10))
        .into_font()
        .color(&BLACK)
}

#[allow(clippy::too_many_arguments)]
fn draw_panel_3d<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    d: &RunData,
    k: usize,
    from: usize,
    c: [f64; 3],
    half: f64,
    o: &Panel,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, _) = area.dim_in_pixel();
    // World (x, y, z) is drawn as plotters' (x, z, y): plotters' second axis is vertical.
    let r = |a: usize| (c[a] - half)..(c[a] + half);
    let mut chart = ChartBuilder::on(area)
        .caption(o.caption, ("sans-serif", o.font))
        .margin(4)
        .build_cartesian_3d(r(0), r(2), r(1))
        .map_err(de)?;
    chart.with_projection(|mut p| {
        p.yaw = 0.65;
        p.pitch = 0.35;
        p.scale = 0.8;
        p.into_matrix()
    });
    chart
        .configure_axes()
        .light_grid_style(RGBColor(235, 235, 235))
        .max_light_lines(2)
        .label_style(("sans-serif", o.font.saturating_sub(6).max(8)))
        .draw()
        .map_err(de)?;
    let p3 = |p: &[f64; 3]| (p[0], p[2], p[1]);
    let grey = RGBColor(170, 170, 170);
    chart
        .draw_series(
            d.goals
                .iter()
                .map(|g| Cross::new(p3(g), 3, grey.stroke_width(1))),
        )
        .map_err(de)?;
    for j in 0..d.n() {
        let color = d.color(k, j, o.ego);
        chart
            .draw_series(LineSeries::new(
                (from..=k).map(|t| p3(&d.pos[t][j])),
                color.stroke_width(2),
            ))
            .map_err(de)?;
    }
    let r_px = ((0.5 * d.radius / (2.0 * half)) * f64::from(w) * 0.4).max(2.0) as i32;
    // Far robots first (painter's order along the view direction, roughly).
    let mut order: Vec<usize> = (0..d.n()).collect();
    order.sort_by(|&a, &b| {
        let depth = |j: usize| d.pos[k][j][0] + d.pos[k][j][1];
        depth(b).total_cmp(&depth(a))
    });
    for j in order {
        let color = d.color(k, j, o.ego);
        let p = p3(&d.pos[k][j]);
        chart.draw_series(robot_disc(p, r_px, color)).map_err(de)?;
    }
    let font = id_font(o.font);
    chart
        .draw_series((0..d.n()).map(|j| {
            EmptyElement::at(p3(&d.pos[k][j]))
                + Text::new(j.to_string(), (r_px - 1, -r_px - 4), font.clone())
        }))
        .map_err(de)?;
    // Axis names beside the edges that carry the tick labels (with this projection: x along
    // the lower left edge, y along the lower right one, z up the left one); plotters' 3-D
    // axes have no descriptions of their own.
    let axis_font = ("sans-serif", o.font.saturating_sub(2).max(9))
        .into_font()
        .color(&BLACK);
    let (lo, hi) = (|a: usize| c[a] - half, |a: usize| c[a] + half);
    let fs = o.font as i32;
    for (name, at, offset) in [
        ("x [m]", (c[0], lo(2), hi(1)), (-3 * fs, fs + 8)),
        ("y [m]", (hi(0), lo(2), c[1]), (fs + 8, fs + 8)),
        ("z [m]", (lo(0), hi(2), hi(1)), (-fs, -fs - 6)),
    ] {
        chart
            .draw_series(std::iter::once(
                EmptyElement::at(at) + Text::new(name, offset, axis_font.clone()),
            ))
            .map_err(de)?;
    }
    Ok(())
}

/// The most snapshot panels a figure has (`--times`).
pub const MAX_SNAPSHOTS: usize = 4;

/// The state indices of the snapshots: `times` in seconds (at most [`MAX_SNAPSHOTS`], each
/// within the run), or 1/5 .. 4/5 of the run.
fn snapshot_indices(d: &RunData, times: Option<&str>) -> Result<Vec<usize>> {
    let last = d.pos.len() - 1;
    let duration = last as f64 * d.dt;
    match times {
        Some(t) => {
            let values: Vec<&str> = t.split(',').map(str::trim).collect();
            ensure!(
                values.len() <= MAX_SNAPSHOTS,
                "--times {t}: at most {MAX_SNAPSHOTS} snapshot times, got {}",
                values.len()
            );
            values
                .iter()
                .map(|s| {
                    let v: f64 = s
                        .parse()
                        .ok()
                        .filter(|v: &f64| v.is_finite())
                        .with_context(|| format!("--times: '{s}' is not a number"))?;
                    ensure!(
                        (0.0..=duration + 1e-9).contains(&v),
                        "--times: {s} s is outside the run, which lasts 0 to {duration:.1} s"
                    );
                    Ok(((v / d.dt).round() as usize).min(last))
                })
                .collect()
        }
        None => Ok((1..=4)
            .map(|i| ((i as f64 * last as f64) / 5.0).round() as usize)
            .collect()),
    }
}

fn draw_snapshots<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    d: &RunData,
    ks: &[usize],
    args: &PlotArgs,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(de)?;
    let mut title = format!(
        "{}: {}, p = {}, seed {}",
        d.name,
        method_label(d.method),
        d.players,
        d.seed
    );
    if let Some(e) = args.ego {
        title += &format!(" — ego robot {e} (blue), its players (orange), ignored (grey)");
    }
    let root = root.titled(&title, ("sans-serif", 20)).map_err(de)?;
    let (legend, root) = root.split_vertically(22);
    legend
        .draw_text(
            &format!(
                "robots (numbered) as discs of diameter R = {} m; lines: their last {} ticks; crosses: goals",
                d.radius, args.trace
            ),
            &("sans-serif", 14).into_font().color(&RGBColor(90, 90, 90)),
            (12, 2),
        )
        .map_err(de)?;
    let cols = ks.len().clamp(1, 2);
    let rows = ks.len().div_ceil(cols);
    for (area, &k) in root.split_evenly((rows, cols)).iter().zip(ks) {
        let caption = format!("t = {:.1} s", k as f64 * d.dt);
        draw_panel(
            area,
            d,
            k,
            &Panel {
                caption: &caption,
                ego: args.ego,
                trace: args.trace,
                font: 16,
            },
        )?;
    }
    root.present().map_err(de)?;
    Ok(())
}

/// Snapshots (SVG, PNG) and, unless `--no-animation`, the animated GIF of one run.
pub fn plot_run(dir: &Path, out: &Path, args: &PlotArgs) -> Result<Vec<PathBuf>> {
    let d = RunData::load(dir)?;
    if let Some(e) = args.ego {
        ensure!(e < d.n(), "--ego {e}: the run has {} robots", d.n());
    }
    runlog::output::ensure_dir(out).with_context(|| format!("creating {}", out.display()))?;
    let ks = snapshot_indices(&d, args.times.as_deref())?;
    ensure!(!ks.is_empty(), "--times: no time");
    let stem = match args.ego {
        Some(e) => format!("{}-ego{e}", d.stem()),
        None => d.stem(),
    };
    let svg = out.join(format!("{stem}{SNAPSHOTS_SUFFIX}.svg"));
    let png = out.join(format!("{stem}{SNAPSHOTS_SUFFIX}.png"));
    runlog::output::check_all_regular_or_missing(&[&svg, &png]).context("writing the figures")?;
    // Two panels per row; one row is half as high.
    let size = (900, if ks.len() > 2 { 940 } else { 500 });
    draw_snapshots(
        &SVGBackend::new(&svg, size).into_drawing_area(),
        &d,
        &ks,
        args,
    )?;
    draw_snapshots(
        &BitMapBackend::new(&png, size).into_drawing_area(),
        &d,
        &ks,
        args,
    )?;
    let mut files = vec![svg, png];
    if !args.no_animation {
        files.extend(animate(
            &d,
            &out.join(format!("{stem}{ANIMATION_SUFFIX}.gif")),
            args,
        )?);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two robots swapping places on a line.
    fn swap() -> RunData {
        let pos: Vec<Vec<[f64; 3]>> = (0..=30)
            .map(|k| {
                let s = k as f64 / 30.0;
                vec![[s, 0.1 * s, 0.0], [1.0 - s, -0.1 * s, 0.0]]
            })
            .collect();
        RunData {
            name: "t".into(),
            method: PlanMethod::Game(planner::Method::ControlBarrierFunction),
            players: 1,
            seed: 1,
            dim: 2,
            dt: 0.1,
            radius: 0.6,
            goals: vec![[1.0, 0.1, 0.0], [0.0, -0.1, 0.0]],
            selected: vec![vec![vec![1], vec![0]]; 30],
            pos,
            lo: [0.0, -0.1, 0.0],
            hi: [1.0, 0.1, 0.0],
            obstacles: vec![obstacle_outline(&planner::Obstacle::Wall {
                from: vec![0.5, 0.3],
                to: vec![0.5, 0.8],
                thickness: 0.1,
            })],
        }
    }

    #[test]
    fn robot_colors_do_not_repeat_for_27_robots() {
        let set: std::collections::HashSet<(u8, u8, u8)> = (0..27)
            .map(|j| {
                let c = robot_color(j);
                (c.0, c.1, c.2)
            })
            .collect();
        assert_eq!(set.len(), 27);
        assert!(!set.contains(&(255, 255, 255)));
    }

    #[test]
    fn animation_decodes_frame_by_frame() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("lg-plottest-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let args = PlotArgs {
            dir: dir.clone(),
            out: None,
            ego: Some(0),
            trace: 10,
            times: None,
            no_animation: false,
        };
        let paths = animate(&swap(), &dir.join("a.gif"), &args)?;
        let path = paths[0].clone();
        // The APNG: 31 frames of the same size.
        let dec = png::Decoder::new(std::fs::File::open(&paths[1])?);
        let reader = dec.read_info()?;
        let info = reader.info();
        assert_eq!((info.width, info.height), (400, 420));
        assert_eq!(info.animation_control.map(|a| a.num_frames), Some(31));
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::Indexed);
        let mut dec = opts.read_info(std::fs::File::open(&path)?)?;
        let (w, h) = (dec.width(), dec.height());
        assert_eq!((w, h), (400, 420));
        let mut frames = 0;
        let mut first_full = false;
        while let Some(f) = dec.read_next_frame()? {
            if frames == 0 {
                first_full = f.width == w && f.height == h && f.transparent.is_none();
            } else {
                assert_eq!(f.transparent, Some(255));
                assert!(f.left + f.width <= w && f.top + f.height <= h);
            }
            frames += 1;
        }
        assert!(first_full);
        assert_eq!(frames, 31);
        // Same starts and goals, different paths inside the margin: the same view.
        let mut other = swap();
        for (k, p) in other.pos.iter_mut().enumerate().skip(1) {
            p[0][1] += 0.2 * (k as f64 / 30.0 * std::f64::consts::PI).sin();
        }
        other.hi[1] = 0.3;
        assert_eq!(other.view(), swap().view());
        let ks = snapshot_indices(&swap(), None)?;
        assert_eq!(ks, vec![6, 12, 18, 24]);
        assert_eq!(snapshot_indices(&swap(), Some("0.5, 3"))?, vec![5, 30]);
        let err = |t: &str| {
            snapshot_indices(&swap(), Some(t))
                .err()
                .map(|e| format!("{e:#}"))
                .unwrap_or_default()
        };
        assert!(err("99").contains("99 s is outside the run, which lasts 0 to 3.0 s"));
        assert!(err("-1").contains("-1 s is outside"));
        assert!(err("1,2,3,1.5,2.5").contains("at most 4 snapshot times, got 5"));
        assert!(err("soon").contains("'soon' is not a number"));
        assert!(err("nan").contains("'nan' is not a number"));
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
