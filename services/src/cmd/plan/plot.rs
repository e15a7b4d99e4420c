//! The SVG plot of `rop plan --out`: terrain contours (marching squares by the `contour`
//! crate), threats with their tracks, the target, the chosen path and the other extremals.

use std::path::Path;

use plotters::prelude::*;
use rop_planner::{Problem, Solution};

use super::scenario::Loaded;

/// Contour grid resolution per side.
const GRID: usize = 120;

/// Draws the plot into an SVG file. East is to the right, north up, metres.
pub fn write_svg(
    path: &Path,
    problem: &Problem,
    loaded: &Loaded,
    s: &Solution,
) -> anyhow::Result<()> {
    let paths: Vec<&rop_planner::Trajectory> = s
        .best
        .iter()
        .chain(s.others.iter())
        .chain(s.fallback.iter())
        .map(|e| &e.trajectory)
        .collect();
    // bounds: start, target, paths, threats, with a margin
    let mut pts: Vec<(f64, f64)> = vec![
        loaded.start_m,
        (loaded.target.north_m, loaded.target.east_m),
    ];
    for tr in &paths {
        pts.extend(tr.samples.iter().map(|p| (p.north_m, p.east_m)));
    }
    let tf = s.best.as_ref().map_or(0.0, |e| e.tf_s);
    pts.push(loaded.target.position(tf));
    for th in &loaded.threats {
        pts.push(th.centre(0.0));
        pts.push(th.centre(tf));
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
    let m = 0.15 * span;
    (n0, n1, e0, e1) = (n0 - m, n1 + m, e0 - m, e1 + m);
    // equal scales: widen the narrower axis
    let (w, h) = (e1 - e0, n1 - n0);
    if w < h {
        e0 -= 0.5 * (h - w);
        e1 += 0.5 * (h - w);
    } else {
        n0 -= 0.5 * (w - h);
        n1 += 0.5 * (w - h);
    }
    if let Some(ex) = problem.terrain.extent() {
        n0 = n0.max(ex.north_min_m);
        n1 = n1.min(ex.north_max_m);
        e0 = e0.max(ex.east_min_m);
        e1 = e1.min(ex.east_max_m);
    }
    let root = SVGBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let title = format!(
        "{} — {:?}, K = {}{}",
        loaded.scenario.name,
        loaded.scenario.formulation,
        loaded.scenario.k.0,
        s.best
            .as_ref()
            .map_or(" (no valid solution)".to_string(), |b| format!(
                ", tf = {:.2} s, cost = {:.4}",
                b.tf_s, b.cost
            ))
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(e0..e1, n0..n1)?;
    chart
        .configure_mesh()
        .x_desc("east, m")
        .y_desc("north, m")
        .disable_mesh()
        .draw()?;
    // terrain contours
    let (dx, dy) = ((e1 - e0) / (GRID - 1) as f64, (n1 - n0) / (GRID - 1) as f64);
    let mut vals = Vec::with_capacity(GRID * GRID);
    for i in 0..GRID {
        for j in 0..GRID {
            vals.push(
                problem
                    .terrain
                    .sample(n0 + i as f64 * dy, e0 + j as f64 * dx)
                    .f,
            );
        }
    }
    let (lo, hi) = vals
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if hi - lo > 1e-9 {
        let levels: Vec<f64> = (1..12).map(|k| lo + (hi - lo) * k as f64 / 12.0).collect();
        let lines = contour::ContourBuilder::new(GRID, GRID, true)
            .x_origin(e0)
            .y_origin(n0)
            .x_step(dx)
            .y_step(dy)
            .lines(&vals, &levels)?;
        for (k, line) in lines.iter().enumerate() {
            let shade = 200 - (k * 120 / levels.len().max(1)) as u8;
            let style = RGBColor(shade, shade.saturating_add(20), shade);
            for ls in &line.geometry().0 {
                chart.draw_series(LineSeries::new(ls.0.iter().map(|c| (c.x, c.y)), style))?;
            }
        }
    }
    // threats: start circle of radius √b and the track to t_f
    for (i, th) in loaded.threats.iter().enumerate() {
        let (a, b) = (th.centre(0.0), th.centre(tf));
        let r = th.width_b_m2.sqrt();
        let circle: Vec<(f64, f64)> = (0..=48)
            .map(|k| {
                let q = k as f64 / 48.0 * std::f64::consts::TAU;
                (b.1 + r * q.sin(), b.0 + r * q.cos())
            })
            .collect();
        let s = chart.draw_series(LineSeries::new(circle, RED.stroke_width(2)))?;
        if i == 0 {
            s.label("threat at t_f (radius √b)")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        }
        chart.draw_series(LineSeries::new([(a.1, a.0), (b.1, b.0)], RED.mix(0.5)))?;
    }
    // other extremals and fallback
    for e in s.others.iter().chain(s.fallback.iter()) {
        chart.draw_series(LineSeries::new(
            e.trajectory.samples.iter().map(|p| (p.east_m, p.north_m)),
            BLUE.mix(0.35).stroke_width(1),
        ))?;
    }
    if let Some(b) = &s.best {
        chart
            .draw_series(LineSeries::new(
                b.trajectory.samples.iter().map(|p| (p.east_m, p.north_m)),
                BLUE.stroke_width(3),
            ))?
            .label("planned path")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(3)));
    }
    // start and target (with its track)
    let tg0 = (loaded.target.north_m, loaded.target.east_m);
    let tg1 = loaded.target.position(tf);
    if loaded.target.is_moving() {
        chart.draw_series(LineSeries::new(
            [(tg0.1, tg0.0), (tg1.1, tg1.0)],
            GREEN.mix(0.6),
        ))?;
    }
    chart
        .draw_series([Circle::new((tg1.1, tg1.0), 6, GREEN.filled())])?
        .label("target")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, GREEN.filled()));
    chart
        .draw_series([TriangleMarker::new(
            (loaded.start_m.1, loaded.start_m.0),
            8,
            BLACK.filled(),
        )])?
        .label("start")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 5, BLACK.filled()));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
