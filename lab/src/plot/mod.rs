//! `coordinator plot`: figures from saved runs and sweeps (plotters; SVG, PNG, GIF and APNG).
//!
//! - A **sweep** directory ([`crate::sweep`], tables from [`crate::tables`]): the tables are rebuilt from the run
//!   directories, and `<scenario>-min-distance.{svg,png}` shows the mean normalized minimum
//!   distance versus `p`, one line per method (bars: ± one standard error of the mean), the
//!   full game as a dashed horizontal line when present (the paper's Figs. 2, 4 and 6).
//! - A **run** directory: `<run>-snapshots.{svg,png}`, four equally spaced snapshots (robots as
//!   filled circles of diameter `R`, so two circles touch when the repulsion starts to act;
//!   the last `--trace` ticks as lines; goals as crosses). With `--ego K` robot `K` is blue,
//!   the players it selected at that tick orange and the ignored ones grey (the paper's
//!   Fig. 3, in the Okabe-Ito colours that colour-blind readers tell apart).
//!   Quadrotor runs are drawn in a 3-D projected view with labelled x/y/z axes. Robots carry
//!   their ids; without an ego they are coloured from 27 distinct colours; axes are in metres
//!   and runs of one scenario share their axes. `<run>-animation.gif` (and the same frames as
//!   an APNG, `<run>-animation.png`) is the whole run.
//!
//! Nothing is rerun: everything comes from `summary.json`, `failed.json` and `log.bin`.
//! Text is rendered with plotters' `ttf` feature, which finds a system sans-serif font through
//! fontconfig (the DejaVu fonts on this project's machines).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail, ensure};
use clap::Parser;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use planner::Method;
use scenario::PlanMethod;

use crate::tables::{self, FULL, ResultRow, SummaryRow};

mod run;

pub use run::{RunData, animate, plot_run};

// The default figure directory inside a run or sweep directory.
use runlog::files::FIGURES_DIR;

/// `coordinator plot` options.
#[derive(Debug, Clone, Parser)]
pub struct PlotArgs {
    /// A run directory (with log.bin) or a sweep directory (with runs/).
    pub dir: PathBuf,
    /// Where to write the figures, and for a sweep also the tables (results.csv, summary.csv,
    /// summary.md) [default: figures in DIR/figures, a sweep's tables in DIR].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Snapshots from this robot's point of view: ego blue, its selected players orange, the
    /// ignored robots grey.
    #[arg(long)]
    pub ego: Option<usize>,
    /// Ticks of trace behind each robot.
    #[arg(long, default_value_t = 10)]
    pub trace: usize,
    /// Up to four snapshot times in seconds, comma-separated, each within the run [default:
    /// 1/5, 2/5, 3/5, 4/5 of the run].
    #[arg(long)]
    pub times: Option<String>,
    /// No animation (GIF and APNG) for a run.
    #[arg(long)]
    pub no_animation: bool,
}

fn de<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e}")
}

// The colours of every figure are the Okabe-Ito palette, which readers with any common
// colour-vision deficiency tell apart (no red against green).
/// The ego robot of the ego view: blue.
const EGO: RGBColor = RGBColor(0, 114, 178);
/// Its selected players: vermillion.
const SELECTED: RGBColor = RGBColor(213, 94, 0);
/// The robots it ignored: grey.
const IGNORED: RGBColor = RGBColor(150, 150, 150);

/// Colour of a method's line (a `match` without a default, so that a new selection scheme
/// needs its colour here); every method has its own colour, and the full game (black) is the
/// only black line.
pub fn method_color(m: PlanMethod) -> RGBColor {
    match m {
        PlanMethod::Game(g) => match g {
            Method::NearestNeighbor => RGBColor(213, 94, 0),
            Method::CostEvolution => RGBColor(86, 180, 233),
            Method::Jacobian => RGBColor(204, 121, 167),
            Method::Hessian => RGBColor(230, 159, 0),
            Method::BarrierFunction => RGBColor(0, 158, 115),
            Method::ControlBarrierFunction => RGBColor(0, 114, 178),
            Method::FullGame => RGBColor(0, 0, 0),
        },
        PlanMethod::None => RGBColor(150, 150, 150),
    }
}

/// A method's name in legends and titles.
pub fn method_label(m: PlanMethod) -> &'static str {
    match m {
        PlanMethod::Game(g) => match g {
            Method::NearestNeighbor => "nearest neighbour",
            Method::CostEvolution => "cost evolution",
            Method::Jacobian => "Jacobian",
            Method::Hessian => "Hessian",
            Method::BarrierFunction => "BF",
            Method::ControlBarrierFunction => "CBF",
            Method::FullGame => "full game",
        },
        PlanMethod::None => "no game (PD)",
    }
}

/// The outline (pixel offsets) of marker `kind`: 0 circle, 1 triangle, 2 square, 3 diamond.
fn marker_shape(kind: usize) -> Vec<(i32, i32)> {
    let r = 5.5f64;
    let (n, phase, scale) = match kind % 4 {
        0 => (16, 0.0, 1.0),
        1 => (3, -std::f64::consts::FRAC_PI_2, 1.2),
        2 => (4, std::f64::consts::FRAC_PI_4, 1.15),
        _ => (4, 0.0, 1.25),
    };
    (0..n)
        .map(|i| {
            let a = phase + i as f64 * std::f64::consts::TAU / n as f64;
            (
                (r * scale * a.cos()).round() as i32,
                (r * scale * a.sin()).round() as i32,
            )
        })
        .collect()
}

/// `coordinator plot`'s `main`.
pub fn main_plot(args: &PlotArgs) -> Result<()> {
    for f in plot(args)? {
        println!("figure    {}", f.display());
    }
    Ok(())
}

/// Draws the figures of a run or sweep directory; returns the files written.
pub fn plot(args: &PlotArgs) -> Result<Vec<PathBuf>> {
    let dir = &args.dir;
    let out = args.out.clone().unwrap_or_else(|| dir.join(FIGURES_DIR));
    if dir.join(runlog::LOG_FILE).is_file() {
        plot_run(dir, &out, args)
    } else if tables::is_sweep_dir(dir) {
        let rows = tables::collect(dir)?;
        // With --out everything goes there, the tables too; the sweep directory is not
        // written to.
        let tables_dir = args.out.as_deref().unwrap_or(dir);
        std::fs::create_dir_all(tables_dir)
            .with_context(|| format!("creating {}", tables_dir.display()))?;
        tables::write_tables(tables_dir, &rows)?;
        plot_sweep(dir, &out, &rows)
    } else {
        bail!(
            "{} is neither a run directory (log.bin) nor a sweep directory (runs/, sweep.json)",
            dir.display()
        )
    }
}

/// The sweep figure (mean min distance / R versus p) as SVG and PNG in `out`.
pub fn plot_sweep(dir: &Path, out: &Path, rows: &[ResultRow]) -> Result<Vec<PathBuf>> {
    runlog::output::ensure_dir(out).with_context(|| format!("creating {}", out.display()))?;
    let summary = tables::aggregate(rows);
    ensure!(
        summary.iter().any(|r| r.runs > 0),
        "{}: no complete run to plot",
        dir.display()
    );
    let name = rows
        .iter()
        .find_map(|r| r.summary.as_ref().map(|s| s.scenario.clone()))
        .unwrap_or_else(|| "sweep".into());
    let svg = out.join(format!("{name}-min-distance.svg"));
    let png = out.join(format!("{name}-min-distance.png"));
    runlog::output::check_all_regular_or_missing(&[&svg, &png]).context("writing the figure")?;
    let size = (800, 560);
    draw_sweep(
        &SVGBackend::new(&svg, size).into_drawing_area(),
        &name,
        &summary,
    )?;
    draw_sweep(
        &BitMapBackend::new(&png, size).into_drawing_area(),
        &name,
        &summary,
    )?;
    Ok(vec![svg, png])
}

/// The sweep figure's chart: p on x (with a margin for the error bars), min distance / R on y.
type SweepChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// What the sweep figure shows: the methods' lines, the full game's levels and the axes.
struct SweepLayout<'a> {
    lines: Vec<&'a SummaryRow>,
    full: Vec<&'a SummaryRow>,
    pmin: usize,
    pmax: usize,
    ymax: f64,
    runs: usize,
}

/// A method's (p, mean, sem) points.
type Points = Vec<(usize, f64, f64)>;

/// An error bar's half height: the standard error of the mean.
fn sem(r: &SummaryRow) -> f64 {
    r.min_distance_normalized.1 / (r.runs as f64).sqrt().max(1.0)
}

impl<'a> SweepLayout<'a> {
    fn new(summary: &'a [SummaryRow]) -> Self {
        let lines: Vec<&SummaryRow> = summary
            .iter()
            .filter(|r| r.method != FULL && r.runs > 0)
            .collect();
        let full: Vec<&SummaryRow> = summary
            .iter()
            .filter(|r| r.method == FULL && r.runs > 0)
            .collect();
        let (pmin, pmax) = lines
            .iter()
            .map(|r| r.players)
            .fold((usize::MAX, 0), |(a, b), p| (a.min(p), b.max(p)));
        let (pmin, pmax) = if pmin > pmax { (1, 4) } else { (pmin, pmax) };
        let ymax = summary
            .iter()
            .filter(|r| r.runs > 0)
            .map(|r| r.min_distance_normalized.0 + sem(r))
            .fold(1.0f64, f64::max)
            * 1.05;
        let runs = summary.iter().map(|r| r.runs).max().unwrap_or(0);
        SweepLayout {
            lines,
            full,
            pmin,
            pmax,
            ymax,
            runs,
        }
    }

    /// The x axis: 0.3 beyond the outer values of p, so that the offset markers and error
    /// bars there stay inside the plot.
    fn x_range(&self) -> (f64, f64) {
        (self.pmin as f64 - 0.3, self.pmax as f64 + 0.3)
    }

    /// The methods in the order of their first row, and each one's (p, mean, sem) points.
    fn series(&self) -> (Vec<PlanMethod>, Vec<Points>) {
        let mut methods: Vec<PlanMethod> = Vec::new();
        for r in &self.lines {
            if !methods.contains(&r.method) {
                methods.push(r.method);
            }
        }
        let series = methods
            .iter()
            .map(|&m| {
                self.lines
                    .iter()
                    .filter(|r| r.method == m)
                    .map(|r| (r.players, r.min_distance_normalized.0, sem(r)))
                    .collect()
            })
            .collect();
        (methods, series)
    }
}

fn draw_sweep<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    name: &str,
    summary: &[SummaryRow],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(de)?;
    let layout = SweepLayout::new(summary);
    let mut chart = sweep_chart(root, name, &layout)?;
    let n_lines = layout
        .lines
        .iter()
        .map(|r| r.method)
        .collect::<std::collections::BTreeSet<_>>()
        .len()
        .max(1);
    // Methods with exactly the same points are drawn with different markers and dashes and
    // say so in the legend (otherwise the later line hides the earlier one).
    let (methods, series) = layout.series();
    for (i, &m) in methods.iter().enumerate() {
        // Small horizontal offsets keep the error bars of different methods apart.
        let dx = (i as f64 - (n_lines as f64 - 1.0) / 2.0) * 0.04;
        let pts: Vec<(f64, f64, f64)> = series[i]
            .iter()
            .map(|&(p, y, e)| (p as f64 + dx, y, e))
            .collect();
        let same: Vec<&str> = (0..methods.len())
            .filter(|&j| j != i && series[j] == series[i])
            .map(|j| method_label(methods[j]))
            .collect();
        let label = if same.is_empty() {
            method_label(m).to_string()
        } else {
            format!("{} (same values as {})", method_label(m), same.join(", "))
        };
        draw_method(&mut chart, i, m, &pts, label)?;
    }
    draw_full_games(&mut chart, &layout)?;
    draw_sweep_legend(&mut chart)?;
    root.present().map_err(de)?;
    Ok(())
}

/// The caption, the axes and the mesh.
fn sweep_chart<'a, DB: DrawingBackend + 'a>(
    root: &'a DrawingArea<DB, Shift>,
    name: &str,
    layout: &SweepLayout<'_>,
) -> Result<SweepChart<'a, DB>>
where
    DB::ErrorType: 'static,
{
    let (x0, x1) = layout.x_range();
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!(
                "{name}: mean normalized minimum distance ({} runs)",
                layout.runs
            ),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, 0.0..layout.ymax)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_labels(layout.pmax - layout.pmin + 1)
        .x_label_formatter(&|x| {
            if (x - x.round()).abs() < 1e-6 {
                format!("{}", x.round())
            } else {
                String::new()
            }
        })
        .x_desc("p (other players in each local game)")
        .y_desc("min distance / R")
        .label_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(de)?;
    Ok(chart)
}

/// Marker `kind`, filled, centred at the pixel (x, y) (in a legend entry).
fn legend_marker(kind: usize, x: i32, y: i32, color: RGBColor) -> Polygon<(i32, i32)> {
    Polygon::new(
        marker_shape(kind)
            .into_iter()
            .map(|(a, b)| (x + 10 + a, y + b))
            .collect::<Vec<_>>(),
        color.filled(),
    )
}

/// Method number `i`'s line (its [`dash_pattern`]), markers and error bars.
fn draw_method<'a, DB: DrawingBackend + 'a>(
    chart: &mut SweepChart<'a, DB>,
    i: usize,
    m: PlanMethod,
    pts: &[(f64, f64, f64)],
    label: String,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let color = method_color(m);
    let marker = i % 4;
    let style = color.stroke_width(2);
    let Some((dash, gap)) = dash_pattern(i) else {
        chart
            .draw_series(LineSeries::new(pts.iter().map(|&(x, y, _)| (x, y)), style))
            .map_err(de)?
            .label(label)
            .legend(move |(x, y)| {
                EmptyElement::at((0, 0))
                    + PathElement::new(vec![(x, y), (x + 20, y)], style)
                    + legend_marker(marker, x, y, color)
            });
        return draw_markers_and_bars(chart, marker, color, pts);
    };
    chart
        .draw_series(DashedLineSeries::new(
            pts.iter().map(|&(x, y, _)| (x, y)),
            dash,
            gap,
            style,
        ))
        .map_err(de)?
        .label(label)
        .legend(move |(x, y)| {
            EmptyElement::at((0, 0))
                + plotters::element::DashedPathElement::new(
                    vec![(x, y), (x + 20, y)],
                    dash.div_ceil(2),
                    gap.div_ceil(2),
                    style,
                )
                + legend_marker(marker, x, y, color)
        });
    draw_markers_and_bars(chart, marker, color, pts)
}

/// The line of the `i`-th method: solid (`None`) or dashes of `(length, gap)` pixels; the
/// first seven differ (with the four marker shapes, every method of a sweep looks different
/// without its colour).
fn dash_pattern(i: usize) -> Option<(u32, u32)> {
    const PATTERNS: [Option<(u32, u32)>; 7] = [
        None,
        Some((8, 4)),
        Some((3, 3)),
        Some((14, 4)),
        Some((2, 6)),
        Some((8, 2)),
        Some((5, 8)),
    ];
    PATTERNS[i % PATTERNS.len()]
}

/// A method's point markers and error bars.
fn draw_markers_and_bars<'a, DB: DrawingBackend + 'a>(
    chart: &mut SweepChart<'a, DB>,
    marker: usize,
    color: RGBColor,
    pts: &[(f64, f64, f64)],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart
        .draw_series(pts.iter().map(|&(x, y, _)| {
            EmptyElement::at((x, y)) + Polygon::new(marker_shape(marker), color.filled())
        }))
        .map_err(de)?;
    chart
        .draw_series(
            pts.iter().map(|&(x, y, e)| {
                ErrorBar::new_vertical(x, y - e, y, y + e, color.stroke_width(1), 6)
            }),
        )
        .map_err(de)?;
    Ok(())
}

/// The full game's mean, a dashed horizontal line across the figure per row.
fn draw_full_games<'a, DB: DrawingBackend + 'a>(
    chart: &mut SweepChart<'a, DB>,
    layout: &SweepLayout<'_>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (x0, x1) = layout.x_range();
    for r in &layout.full {
        let y = r.min_distance_normalized.0;
        chart
            .draw_series(DashedLineSeries::new(
                [(x0, y), (x1, y)],
                8,
                5,
                BLACK.stroke_width(2),
            ))
            .map_err(de)?
            .label(format!("full game ({} players)", r.players + 1))
            .legend(|(x, y)| {
                plotters::element::DashedPathElement::new(
                    vec![(x, y), (x + 20, y)],
                    4,
                    3,
                    BLACK.stroke_width(2),
                )
            });
    }
    Ok(())
}

/// The legend, with what the bars are as an entry of its own.
fn draw_sweep_legend<'a, DB: DrawingBackend + 'a>(chart: &mut SweepChart<'a, DB>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(de)?
        .label("bars: ± 1 standard error of the mean")
        .legend(|(x, y)| {
            PathElement::new(
                vec![(x + 10, y - 6), (x + 10, y + 6)],
                BLACK.stroke_width(1),
            )
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(de)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every method has its own colour (CBF and the full game were both black) and the
    /// first seven lines their own dash pattern.
    #[test]
    fn methods_differ_in_colour_and_line() {
        let mut all: Vec<PlanMethod> = Method::ALL.iter().map(|&m| PlanMethod::Game(m)).collect();
        all.push(PlanMethod::None);
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(method_color(*a), method_color(*b), "{a:?} {b:?}");
            }
        }
        let patterns: Vec<_> = (0..7).map(dash_pattern).collect();
        for (i, a) in patterns.iter().enumerate() {
            assert!(!patterns[i + 1..].contains(a), "{i}");
        }
    }
}
