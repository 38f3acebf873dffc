//! The profile's figures, each as SVG and PNG (plotters). Fonts as in [`crate::plot`]:
//! plotters' `ttf` feature finds a system sans-serif font through fontconfig (offline; SVG
//! keeps the text as text, PNG rasterizes it).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;

use super::{Hists, PHASES, Profile, Quantiles, Samples};

fn pe<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e:?}")
}

/// `(bin centre in µs, share of samples)` of a histogram on log-spaced bins (10 per decade,
/// the first from 0 to 126 ns).
fn log_bins(h: &Samples) -> Vec<(f64, f64)> {
    let v = h.sorted();
    let total = v.len() as f64;
    let step = 10f64.powf(0.1);
    let mut out = Vec::new();
    let (mut lower, mut i) = (100.0f64, 0);
    while i < v.len() {
        let upper = lower * step;
        let start = i;
        while i < v.len() && (v[i] as f64) < upper {
            i += 1;
        }
        out.push(((lower * upper).sqrt() / 1e3, (i - start) as f64 / total));
        lower = upper;
    }
    out
}

fn range(series: &[Vec<(f64, f64)>]) -> (f64, f64, f64) {
    let (mut lo, mut hi, mut ymax) = (f64::INFINITY, 0.0f64, 0.0f64);
    for s in series {
        for &(x, y) in s {
            if y > 0.0 {
                lo = lo.min(x);
                hi = hi.max(x);
                ymax = ymax.max(y);
            }
        }
    }
    if !lo.is_finite() {
        return (0.1, 10.0, 1.0);
    }
    (lo.max(0.01) / 1.5, hi * 1.5, ymax * 1.1)
}

/// One histogram panel over the latency range `lo..hi` (shared by the panels of a figure, so
/// that they can be compared) and the shares `0..ymax`.
fn histogram_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    (lo, hi, ymax): (f64, f64, f64),
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d((lo..hi).log_scale(), 0f64..ymax)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("latency [µs] (log)")
        .y_desc("share of samples per bin")
        .draw()
        .map_err(pe)?;
    for (i, (name, pts)) in series.iter().enumerate() {
        if pts.iter().all(|p| p.1 == 0.0) {
            continue;
        }
        let color = SOLVE_COLORS[i % SOLVE_COLORS.len()].to_rgba();
        chart
            .draw_series(LineSeries::new(
                pts.iter().copied().filter(|p| p.0 >= lo && p.0 <= hi),
                color.stroke_width(2),
            ))
            .map_err(pe)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(pe)?;
    Ok(())
}

/// Draws `draw` into `<stem>.svg` and `<stem>.png`; returns both paths.
pub fn svg_and_png(
    stem: &Path,
    size: (u32, u32),
    draw: impl Fn(&DrawingArea<SVGBackend<'_>, plotters::coord::Shift>) -> Result<()>,
    draw_png: impl Fn(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<()>,
) -> Result<Vec<PathBuf>> {
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    // plotters opens the files itself: refuse links, devices and FIFOs first.
    runlog::output::check_all_regular_or_missing(&[&svg, &png]).context("writing the figures")?;
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw(&root)?;
        root.present().map_err(pe)?;
    }
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw_png(&root)?;
        root.present().map_err(pe)?;
    }
    Ok(vec![svg, png])
}

/// `<stem>.{svg,png}`: histograms of the agents' phases (left) and of the per-tick numbers
/// (right).
pub fn latency_histograms(h: &Hists, p: &Profile, stem: &Path) -> Result<Vec<PathBuf>> {
    svg_and_png(
        stem,
        (1300, 520),
        |root| draw_histograms(root, h, p),
        |root| draw_histograms(root, h, p),
    )
}

fn draw_histograms<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    h: &Hists,
    p: &Profile,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(pe)?;
    let areas = root.split_evenly((1, 2));
    let phase = |name: &str| {
        PHASES
            .iter()
            .position(|(n, _)| *n == name)
            .and_then(|i| h.phases.get(i))
            .map(log_bins)
            .unwrap_or_default()
    };
    let left: Vec<(&str, Vec<(f64, f64)>)> = [
        "wait_neighbours",
        "selection",
        "build",
        "solve",
        "solve_cpu",
        "publish",
    ]
    .into_iter()
    .map(|n| (n, phase(n)))
    .collect();
    let right = vec![
        ("agent latency", phase("latency")),
        ("tick round trip", log_bins(&h.round_trip)),
        ("transport (rt - slowest agent)", log_bins(&h.transport)),
    ];
    // One x range (and y range) for both panels.
    let all: Vec<Vec<(f64, f64)>> = left.iter().chain(&right).map(|s| s.1.clone()).collect();
    let ranges = range(&all);
    histogram_panel(
        &areas[0],
        &format!(
            "{} ({} robots, {}, p = {}): agent phases",
            p.scenario, p.robots, p.method, p.players
        ),
        &left,
        ranges,
    )?;
    histogram_panel(&areas[1], "per tick", &right, ranges)?;
    Ok(())
}

/// One point of a solve-time-versus-p figure.
#[derive(Debug, Clone, PartialEq)]
pub struct SolvePoint {
    /// Label (e.g. `2` or `full (8)`).
    pub label: String,
    /// Other players in the game.
    pub players: f64,
    /// Wall-clock solve time.
    pub solve: Quantiles,
    /// Thread CPU time of the solve.
    pub solve_cpu: Quantiles,
}

/// The solve-time series' colours: the Okabe-Ito palette (blue, vermillion, bluish green,
/// orange), which colour-blind readers tell apart.
const SOLVE_COLORS: [RGBColor; 4] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(230, 159, 0),
];

/// The maximal runs of `data` (sorted by x) whose x values are consecutive integers.
fn consecutive_runs(data: &[(f64, f64)]) -> Vec<&[(f64, f64)]> {
    let mut runs = Vec::new();
    let mut start = 0;
    for i in 1..=data.len() {
        if i == data.len() || (data[i].0 - data[i - 1].0 - 1.0).abs() > 1e-9 {
            runs.push(&data[start..i]);
            start = i;
        }
    }
    runs
}

/// `<stem>.{svg,png}`: solve time (median and p99, wall clock and CPU) versus the number of
/// other players.
pub fn solve_vs_players(points: &[SolvePoint], title: &str, stem: &Path) -> Result<Vec<PathBuf>> {
    svg_and_png(
        stem,
        (900, 560),
        |root| draw_solve(root, points, title),
        |root| draw_solve(root, points, title),
    )
}

fn draw_solve<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    points: &[SolvePoint],
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(pe)?;
    let pts: Vec<&SolvePoint> = points.iter().filter(|p| p.solve.count > 0).collect();
    let xmin = pts.iter().map(|p| p.players).fold(f64::INFINITY, f64::min);
    let xmax = pts.iter().map(|p| p.players).fold(0.0, f64::max);
    let (xmin, xmax) = if xmin.is_finite() {
        (xmin - 0.5, xmax + 0.5)
    } else {
        (0.0, 1.0)
    };
    let ys = pts.iter().flat_map(|p| {
        [
            p.solve.median_us,
            p.solve.p99_us,
            p.solve_cpu.median_us,
            p.solve_cpu.p99_us,
        ]
    });
    let (ylo, yhi) = ys
        .filter(|v| *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let (ylo, yhi) = if ylo.is_finite() {
        (ylo / 1e3 / 2.0, yhi / 1e3 * 2.0)
    } else {
        (0.01, 1.0)
    };
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(xmin..xmax, (ylo..yhi).log_scale())
        .map_err(pe)?;
    // Integer labels at the tested p only (not 1.0 ... 8.0, not untested values).
    let tested: Vec<f64> = pts.iter().map(|p| p.players).collect();
    let label = |x: &f64| {
        let near = tested.iter().any(|t| (t - x).abs() < 1e-6);
        if near {
            format!("{}", x.round())
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .x_labels(((xmax - xmin).round() as usize).max(1) + 1)
        .x_label_formatter(&label)
        .x_desc("other players in the game p")
        .y_desc("solve time [ms] (log)")
        .draw()
        .map_err(pe)?;
    type Getter = fn(&SolvePoint) -> f64;
    let series: [(&str, Getter); 4] = [
        ("median, wall clock", |p| p.solve.median_us),
        ("p99, wall clock", |p| p.solve.p99_us),
        ("median, thread CPU", |p| p.solve_cpu.median_us),
        ("p99, thread CPU", |p| p.solve_cpu.p99_us),
    ];
    for (i, (name, get)) in series.iter().enumerate() {
        let color = SOLVE_COLORS[i % SOLVE_COLORS.len()].to_rgba();
        let data: Vec<(f64, f64)> = pts
            .iter()
            .map(|p| (p.players, get(p) / 1e3))
            .filter(|p| p.1 > 0.0)
            .collect();
        // Lines join neighbouring tested p only: nothing is drawn through untested values.
        for run in consecutive_runs(&data) {
            chart
                .draw_series(LineSeries::new(run.to_vec(), color.stroke_width(2)))
                .map_err(pe)?;
        }
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(pe)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        chart
            .draw_series(
                data.iter()
                    .map(|&(x, y)| Circle::new((x, y), 4, color.filled())),
            )
            .map_err(pe)?;
    }
    chart
        .draw_series(pts.iter().map(|p| {
            Text::new(
                p.label.clone(),
                (p.players, p.solve.p99_us / 1e3 * 1.25),
                ("sans-serif", 13),
            )
        }))
        .map_err(pe)?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(pe)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_join_neighbouring_tested_p_only() {
        let d = [(1.0, 5.0), (2.0, 6.0), (3.0, 7.0), (8.0, 9.0)];
        let runs = consecutive_runs(&d);
        assert_eq!(runs, vec![&d[..3], &d[3..]]);
        assert!(consecutive_runs(&[]).iter().all(|r| r.is_empty()));
    }
}
