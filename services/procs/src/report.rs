//! Plots of a closed-loop run, from its `history.csv` and the ground station's report:
//! `map.svg` (terrain contours, obstacle cores, waypoints, planned and flown paths: the
//! report's Figures 6.6 and 6.8) and `tracking.svg` (commanded position and response over
//! time: Figures 6.7 and 6.9).

use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

use rop_contracts::msg::Obstacle;
use rop_mission::{Scenario, core_radius_m};

struct Row {
    t: f64,
    cmd: (f64, f64, f64),
    flown: (f64, f64, f64),
}

fn read_history(path: &Path) -> anyhow::Result<Vec<Row>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<f64> = line
            .split(',')
            .take(12)
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        if f.len() < 12 {
            anyhow::bail!("{} line {}: expected 12 columns", path.display(), i + 1);
        }
        rows.push(Row {
            t: f[0],
            cmd: (f[3], f[4], f[5]),
            flown: (f[7], f[8], f[9]),
        });
    }
    Ok(rows)
}

/// Writes `map.svg` and `tracking.svg` into `out`.
pub fn write_plots(out: &Path, sc: &Scenario) -> anyhow::Result<()> {
    let rows = read_history(&out.join("history.csv"))?;
    let gcs: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("gcs.json"))?)?;
    let obstacles: Vec<Obstacle> =
        serde_json::from_value(gcs["obstacles"].clone()).unwrap_or_default();
    let plans: Vec<(bool, Vec<(f64, f64)>)> = gcs["plans"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|p| {
                    let path = p["path"]
                        .as_array()
                        .map(|v| {
                            v.iter()
                                .filter_map(|q| Some((q[0].as_f64()?, q[1].as_f64()?)))
                                .collect()
                        })
                        .unwrap_or_default();
                    (p["followed"].as_bool().unwrap_or(false), path)
                })
                .collect()
        })
        .unwrap_or_default();
    map(&out.join("map.svg"), sc, &rows, &obstacles, &plans)?;
    tracking(&out.join("tracking.svg"), &rows)?;
    Ok(())
}

fn map(
    path: &Path,
    sc: &Scenario,
    rows: &[Row],
    obstacles: &[Obstacle],
    plans: &[(bool, Vec<(f64, f64)>)],
) -> anyhow::Result<()> {
    let mut pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.flown.0, r.flown.1)).collect();
    pts.extend(sc.file.waypoints.iter().map(|w| (w.north_m, w.east_m)));
    pts.push((sc.file.vehicle.start_north_m, sc.file.vehicle.start_east_m));
    let (mut n0, mut n1, mut e0, mut e1) = pts.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), &(n, e)| (a.min(n), b.max(n), c.min(e), d.max(e)),
    );
    let span = (n1 - n0).max(e1 - e0).max(10.0);
    let m = 0.08 * span;
    (n0, n1, e0, e1) = (n0 - m, n1 + m, e0 - m, e1 + m);
    let (w, h) = (e1 - e0, n1 - n0);
    if w < h {
        e0 -= 0.5 * (h - w);
        e1 += 0.5 * (h - w);
    } else {
        n0 -= 0.5 * (w - h);
        n1 += 0.5 * (w - h);
    }
    let root = SVGBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{}: planned and flown paths", sc.file.name),
            ("sans-serif", 18),
        )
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
    // Contours of terrain plus every obstacle seen during the run.
    const G: usize = 120;
    let (dx, dy) = ((e1 - e0) / (G - 1) as f64, (n1 - n0) / (G - 1) as f64);
    let mut vals = Vec::with_capacity(G * G);
    for i in 0..G {
        for j in 0..G {
            let (n, e) = (n0 + i as f64 * dy, e0 + j as f64 * dx);
            let base = sc.terrain.sample(n, e).f;
            let obs: f64 = obstacles
                .iter()
                .map(|o| {
                    o.height_m
                        * (-((n - o.north_m).powi(2) + (e - o.east_m).powi(2)) / o.b_m2).exp()
                })
                .sum();
            vals.push(base + obs);
        }
    }
    let (lo, hi) = vals
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if hi - lo > 1e-6 {
        let levels: Vec<f64> = (1..10).map(|k| lo + (hi - lo) * k as f64 / 10.0).collect();
        let lines = contour::ContourBuilder::new(G, G, true)
            .x_origin(e0)
            .y_origin(n0)
            .x_step(dx)
            .y_step(dy)
            .lines(&vals, &levels)?;
        for (k, line) in lines.iter().enumerate() {
            let shade = 210 - (k * 110 / levels.len().max(1)) as u8;
            let style = RGBColor(shade, shade.saturating_add(25), shade);
            for ls in &line.geometry().0 {
                chart.draw_series(LineSeries::new(ls.0.iter().map(|c| (c.x, c.y)), style))?;
            }
        }
    }
    for (i, o) in obstacles.iter().enumerate() {
        let r = core_radius_m(o);
        let circle: Vec<(f64, f64)> = (0..=64)
            .map(|k| {
                let q = k as f64 / 64.0 * std::f64::consts::TAU;
                (o.east_m + r * q.sin(), o.north_m + r * q.cos())
            })
            .collect();
        let s = chart.draw_series(LineSeries::new(circle, RED.stroke_width(2)))?;
        if i == 0 {
            s.label("obstacle core (above half height)")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        }
    }
    let mut labelled = false;
    for (followed, p) in plans {
        let style = if *followed {
            BLUE.stroke_width(2)
        } else {
            BLUE.mix(0.3).stroke_width(1)
        };
        let s = chart.draw_series(LineSeries::new(p.iter().map(|(n, e)| (*e, *n)), style))?;
        if *followed && !labelled {
            labelled = true;
            s.label("planned segment")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        }
    }
    chart
        .draw_series(LineSeries::new(
            rows.iter().map(|r| (r.cmd.1, r.cmd.0)),
            CYAN.mix(0.8),
        ))?
        .label("commanded (ExtMan1)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], CYAN));
    chart
        .draw_series(LineSeries::new(
            rows.iter().map(|r| (r.flown.1, r.flown.0)),
            BLACK.stroke_width(1),
        ))?
        .label("flown (ExtMan0)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
    chart
        .draw_series(
            sc.file
                .waypoints
                .iter()
                .map(|w| Circle::new((w.east_m, w.north_m), 5, GREEN.filled())),
        )?
        .label("waypoints")
        .legend(|(x, y)| Circle::new((x + 10, y), 4, GREEN.filled()));
    chart.draw_series([TriangleMarker::new(
        (sc.file.vehicle.start_east_m, sc.file.vehicle.start_north_m),
        8,
        BLACK.filled(),
    )])?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

fn tracking(path: &Path, rows: &[Row]) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((3, 1));
    let t1 = rows.last().map(|r| r.t).unwrap_or(1.0).max(1.0);
    type Pick = fn(&Row) -> (f64, f64);
    let series: [(&str, Pick); 3] = [
        ("north, m", |r| (r.cmd.0, r.flown.0)),
        ("east, m", |r| (r.cmd.1, r.flown.1)),
        ("altitude, m", |r| (r.cmd.2, r.flown.2)),
    ];
    for (area, (label, f)) in panels.iter().zip(series) {
        let (lo, hi) = rows
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
                let (c, y) = f(r);
                (a.min(c).min(y), b.max(c).max(y))
            });
        // No rows (a run shorter than a tick) leave the fold at (inf, -inf): plotters would
        // look for key points on an infinite axis for ever.
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (0.0, 1.0) };
        let pad = ((hi - lo) * 0.05).max(1.0);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t1, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("time, s")
            .y_desc(label)
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                rows.iter().map(|r| (r.t, f(r).0)),
                BLUE.stroke_width(2),
            ))?
            .label("command")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        chart
            .draw_series(LineSeries::new(rows.iter().map(|r| (r.t, f(r).1)), RED))?
            .label("response")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_without_rows_still_plots() {
        // A run shorter than a tick has no history rows; the tracking plot's axes were
        // infinite then, and plotters looked for their key points for ever.
        let dir = std::env::temp_dir().join(format!("rop-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("tracking.svg");
        let (tx, rx) = std::sync::mpsc::channel();
        let p = path.clone();
        std::thread::spawn(move || {
            let _ = tx.send(tracking(&p, &[]).map_err(|e| e.to_string()));
        });
        let done = rx
            .recv_timeout(std::time::Duration::from_secs(60))
            .expect("plotting an empty run must finish");
        assert_eq!(done, Ok(()));
        assert!(std::fs::metadata(&path).expect("written").len() > 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
