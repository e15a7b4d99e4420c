//! The SVG plot of `rop plan --out`: terrain contours (marching squares by the `contour`
//! crate), threats, waypoints, targets, and every vehicle's path (the chosen extremal
//! bold, the others faint), in the scenario's length unit with equal axis scales.

use std::path::Path;

use plotters::prelude::*;
use rop_planner::{Terrain, Trajectory};

use rop_mission::plan::Loaded;

/// Contour grid resolution per side.
const GRID: usize = 120;
/// Plot size, px.
const SIZE: (u32, u32) = (900, 900);
/// Label areas and margin, px.
const X_LABELS: u32 = 45;
const Y_LABELS: u32 = 70;
const MARGIN: u32 = 15;
const CAPTION: u32 = 30;

/// One path to draw.
pub struct Drawn<'a> {
    /// Legend label (`None`: not in the legend).
    pub label: Option<String>,
    /// The path.
    pub trajectory: &'a Trajectory,
    /// Vehicle index (colour).
    pub vehicle: usize,
    /// Bold (chosen) or faint (other extremal, closest shot).
    pub main: bool,
}

fn colour(v: usize) -> RGBColor {
    const C: [RGBColor; 6] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
    ];
    C[v % C.len()]
}

/// Draws the plot into an SVG file: east to the right, north up.
#[allow(clippy::too_many_lines)]
#[allow(clippy::too_many_arguments)]
pub fn write_svg(
    path: &Path,
    terrain: &dyn Terrain,
    loaded: &Loaded,
    drawn: &[Drawn],
    targets_m: &[(f64, f64)],
    waypoints_m: &[(f64, f64)],
    tf_s: f64,
    summary: &str,
) -> anyhow::Result<()> {
    let lu = loaded.scenario.length_unit.metres();
    let unit = loaded.scenario.length_unit.symbol();
    // bounds in metres: starts, targets, waypoints, paths, threats, hills, with a margin
    let mut pts: Vec<(f64, f64)> = vec![loaded.start_m];
    pts.extend_from_slice(targets_m);
    pts.extend_from_slice(waypoints_m);
    if let Some(x) = &loaded.extended {
        pts.extend(x.vehicles.iter().map(|v| (v.start_north_m, v.start_east_m)));
    }
    for d in drawn {
        pts.extend(d.trajectory.samples.iter().map(|p| (p.north_m, p.east_m)));
    }
    pts.push(loaded.target.position(tf_s));
    for th in &loaded.threats {
        pts.push(th.centre(0.0));
        pts.push(th.centre(tf_s));
    }
    for h in &loaded.hills {
        pts.push((h.north_m, h.east_m));
    }
    let (mut n0, mut n1, mut e0, mut e1) = pts.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), &(n, e)| (a.min(n), b.max(n), c.min(e), d.max(e)),
    );
    let span = (n1 - n0).max(e1 - e0).max(1.0);
    let m = 0.12 * span;
    (n0, n1, e0, e1) = (n0 - m, n1 + m, e0 - m, e1 + m);
    if let Some(ex) = terrain.extent() {
        n0 = n0.max(ex.north_min_m);
        n1 = n1.min(ex.north_max_m);
        e0 = e0.max(ex.east_min_m);
        e1 = e1.min(ex.east_max_m);
    }
    // equal scales: match the ranges to the plotting area's pixel aspect
    let pw = f64::from(SIZE.0 - 2 * MARGIN - Y_LABELS);
    let ph = f64::from(SIZE.1 - 2 * MARGIN - X_LABELS - CAPTION);
    let (w, h) = (e1 - e0, n1 - n0);
    if w / pw < h / ph {
        let want = h / ph * pw;
        e0 -= 0.5 * (want - w);
        e1 += 0.5 * (want - w);
    } else {
        let want = w / pw * ph;
        n0 -= 0.5 * (want - h);
        n1 += 0.5 * (want - h);
    }
    let root = SVGBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(summary, ("sans-serif", 16))
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(e0 / lu..e1 / lu, n0 / lu..n1 / lu)?;
    chart
        .configure_mesh()
        .x_desc(format!("east, {unit}"))
        .y_desc(format!("north, {unit}"))
        .disable_mesh()
        .draw()?;
    // terrain contours, in the scenario's unit
    let (dx, dy) = ((e1 - e0) / (GRID - 1) as f64, (n1 - n0) / (GRID - 1) as f64);
    let mut vals = Vec::with_capacity(GRID * GRID);
    for i in 0..GRID {
        for j in 0..GRID {
            vals.push(terrain.sample(n0 + i as f64 * dy, e0 + j as f64 * dx).f / lu);
        }
    }
    let (lo, hi) = vals
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if hi - lo > 1e-6 {
        // round contour spacing: 1, 2 or 5 × 10^k, about ten levels
        let raw = (hi - lo) / 10.0;
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|k| k * mag)
            .find(|s| *s >= raw)
            .unwrap_or(10.0 * mag);
        let first = (lo / step).floor() * step + step;
        let levels: Vec<f64> = (0..)
            .map(|k| first + f64::from(k) * step)
            .take_while(|l| *l < hi)
            .collect();
        let lines = contour::ContourBuilder::new(GRID, GRID, true)
            .x_origin(e0 / lu)
            .y_origin(n0 / lu)
            .x_step(dx / lu)
            .y_step(dy / lu)
            .lines(&vals, &levels)?;
        for (k, line) in lines.iter().enumerate() {
            let shade = 190 - (k * 110 / levels.len().max(1)) as u8;
            let style = RGBColor(shade.saturating_sub(30), shade, shade.saturating_sub(60));
            for (q, ls) in line.geometry().0.iter().enumerate() {
                let s =
                    chart.draw_series(LineSeries::new(ls.0.iter().map(|c| (c.x, c.y)), style))?;
                if k == 0 && q == 0 {
                    s.label(format!("terrain contours every {step} {unit}"))
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
                }
            }
        }
    }
    // threats: circle of radius √b at t_f and the track
    for (i, th) in loaded.threats.iter().enumerate() {
        let (a, b) = (th.centre(0.0), th.centre(tf_s));
        let r = th.width_b_m2.sqrt();
        let circle: Vec<(f64, f64)> = (0..=48)
            .map(|k| {
                let q = f64::from(k) / 48.0 * std::f64::consts::TAU;
                ((b.1 + r * q.sin()) / lu, (b.0 + r * q.cos()) / lu)
            })
            .collect();
        let s = chart.draw_series(LineSeries::new(circle, BLACK.mix(0.7).stroke_width(2)))?;
        if i == 0 {
            s.label("threat at t_f (radius √b)").legend(|(x, y)| {
                PathElement::new([(x, y), (x + 20, y)], BLACK.mix(0.7).stroke_width(2))
            });
        }
        chart.draw_series(LineSeries::new(
            [(a.1 / lu, a.0 / lu), (b.1 / lu, b.0 / lu)],
            BLACK.mix(0.4),
        ))?;
    }
    // paths: faint first, bold on top
    for d in drawn.iter().filter(|d| !d.main) {
        chart.draw_series(LineSeries::new(
            d.trajectory
                .samples
                .iter()
                .map(|p| (p.east_m / lu, p.north_m / lu)),
            colour(d.vehicle).mix(0.35).stroke_width(1),
        ))?;
    }
    for d in drawn.iter().filter(|d| d.main) {
        let c = colour(d.vehicle);
        let s = chart.draw_series(LineSeries::new(
            d.trajectory
                .samples
                .iter()
                .map(|p| (p.east_m / lu, p.north_m / lu)),
            c.stroke_width(3),
        ))?;
        if let Some(l) = &d.label {
            s.label(l.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(3)));
        }
    }
    // waypoints
    if !waypoints_m.is_empty() {
        chart
            .draw_series(
                waypoints_m
                    .iter()
                    .map(|&(n, e)| Cross::new((e / lu, n / lu), 7, BLACK.stroke_width(2))),
            )?
            .label("waypoint")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
    }
    // starts and targets (a moving target with its track)
    if loaded.target.is_moving() {
        let tg0 = (loaded.target.north_m, loaded.target.east_m);
        let tg1 = loaded.target.position(tf_s);
        chart.draw_series(LineSeries::new(
            [(tg0.1 / lu, tg0.0 / lu), (tg1.1 / lu, tg1.0 / lu)],
            GREEN.mix(0.6),
        ))?;
    }
    chart
        .draw_series(
            targets_m
                .iter()
                .map(|&(n, e)| Circle::new((e / lu, n / lu), 6, GREEN.filled())),
        )?
        .label("target")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, GREEN.filled()));
    let starts: Vec<(f64, f64)> = match &loaded.extended {
        Some(x) => x
            .vehicles
            .iter()
            .map(|v| (v.start_north_m, v.start_east_m))
            .collect(),
        None => vec![loaded.start_m],
    };
    chart
        .draw_series(
            starts
                .iter()
                .map(|&(n, e)| TriangleMarker::new((e / lu, n / lu), 8, BLACK.filled())),
        )?
        .label("start")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 5, BLACK.filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
