//! `rop plan`: solves a planning scenario offline and prints the result (one JSON object
//! with `--json`); `--out DIR` also writes the trajectory as CSV and an SVG plot.

mod plot;

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use rop_planner::{Extremal, Problem, Solution, solve};

/// Arguments of `rop plan`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario file (TOML; format in config/README.md).
    pub scenario: PathBuf,
    /// Print one JSON object instead of a text summary.
    #[arg(long)]
    pub json: bool,
    /// Also write trajectory.csv and plot.svg into this directory (created if needed).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Runs `rop plan`.
///
/// # Errors
/// The scenario cannot be read or is invalid, or the outputs cannot be written.
pub fn run(args: Args) -> anyhow::Result<()> {
    let loaded = rop_mission::plan::load(&args.scenario)?;
    if loaded.extended.is_some() {
        return run_extended(&args, &loaded);
    }
    let problem = Problem {
        formulation: loaded.scenario.formulation.pseudo(),
        terrain: loaded.terrain.as_ref(),
        threats: &loaded.threats,
        wind: &loaded.wind,
        cost: loaded.cost,
        start_north_m: loaded.start_m.0,
        start_east_m: loaded.start_m.1,
        target: loaded.target,
        clearance_m: loaded.clearance_m,
        integration: loaded.integration,
    };
    // The one wall-clock read of the offline tool: it reports how long the solve took.
    // The planner library itself has no clock; lockstep processes never come here.
    #[allow(clippy::disallowed_methods)]
    let t0 = std::time::Instant::now();
    let solution = solve(&problem, &loaded.search)
        .map_err(|e| anyhow::anyhow!("scenario {}: {e}", args.scenario.display()))?;
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    let report = summary(&loaded, &solution, solve_ms);
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", serde_json::to_string(&report)?)?;
    } else {
        write_text(&mut out, &report)?;
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let shown = solution.best.as_ref().or(solution.fallback.as_ref());
        if let Some(e) = shown {
            write_csv(&dir.join("trajectory.csv"), &loaded, &e.trajectory)?;
        }
        let mut drawn: Vec<plot::Drawn> = solution
            .others
            .iter()
            .chain(solution.fallback.iter())
            .map(|e| plot::Drawn {
                label: None,
                trajectory: &e.trajectory,
                vehicle: 0,
                main: false,
            })
            .collect();
        if let Some(b) = &solution.best {
            drawn.push(plot::Drawn {
                label: Some("planned path".into()),
                trajectory: &b.trajectory,
                vehicle: 0,
                main: true,
            });
        }
        let tf = solution.best.as_ref().map_or(0.0, |e| e.tf_s);
        let title = title(&loaded, solution.best.as_ref().map(|b| (b.tf_s, b.cost)));
        let svg = dir.join("plot.svg");
        plot::write_svg(
            &svg,
            problem.terrain,
            &loaded,
            &drawn,
            &[loaded.target.position(tf)],
            &[],
            tf,
            &title,
        )
        .with_context(|| format!("writing {}", svg.display()))?;
    }
    Ok(())
}

fn title(loaded: &rop_mission::plan::Loaded, best: Option<(f64, f64)>) -> String {
    format!(
        "{} — {:?}, K = {}{}",
        loaded.scenario.name,
        loaded.scenario.formulation,
        loaded.scenario.k.0,
        best.map_or(" (no valid solution)".to_string(), |(tf, c)| format!(
            ", tf = {tf:.2} s, cost = {c:.4}"
        ))
    )
}

fn write_csv(
    path: &std::path::Path,
    loaded: &rop_mission::plan::Loaded,
    tr: &rop_planner::Trajectory,
) -> anyhow::Result<()> {
    let o = &loaded.scenario.output;
    let tr = tr
        .resample(o.resample_dt_s.0)
        .smoothed(o.smoothing_half_window);
    std::fs::write(path, trajectory_csv(&tr)).with_context(|| format!("writing {}", path.display()))
}

/// One vehicle in the extended report.
#[derive(Debug, serde::Serialize)]
struct VehicleReport {
    tf_s: f64,
    cost: f64,
    miss_m: f64,
    waypoint_miss_m: Vec<f64>,
    heading0_deg: f64,
    gamma0_deg: f64,
    max_turn_rate_dps: f64,
    min_clearance_m: Option<f64>,
    final_speed_mps: Option<f64>,
    path_length_m: f64,
}

/// The JSON object `rop plan --json` prints for an extended scenario.
#[derive(Debug, serde::Serialize)]
struct ExtendedReport {
    scenario: String,
    formulation: rop_mission::plan::PlanFormulation,
    k: f64,
    length_unit: &'static str,
    valid: bool,
    tf_s: Option<f64>,
    cost: Option<f64>,
    miss_m: Option<f64>,
    min_separation_m: Option<f64>,
    solve_ms: f64,
    shots: usize,
    method: rop_planner::extended::ExtendedMethod,
    unknowns: usize,
    generations: usize,
    rejected_runs: std::collections::BTreeMap<rop_planner::extended::RunEnd, usize>,
    failure: Option<rop_planner::solve::SolveFailure>,
    other_costs: Vec<f64>,
    vehicles: Vec<VehicleReport>,
}

fn run_extended(args: &Args, loaded: &rop_mission::plan::Loaded) -> anyhow::Result<()> {
    let Some(x) = &loaded.extended else {
        anyhow::bail!("not an extended scenario");
    };
    let problem = rop_planner::ExtendedProblem {
        formulation: loaded.scenario.formulation.pseudo(),
        terrain: loaded.terrain.as_ref(),
        threats: &loaded.threats,
        wind: &loaded.wind,
        k: loaded.cost.k,
        penalty_per_m: loaded.cost.penalty_per_m,
        clearance_m: loaded.clearance_m,
        altitude_weight_w: x.altitude_weight_w,
        vehicles: &x.vehicles,
        separation: x.separation,
        integration: loaded.integration,
    };
    // The offline tool's one wall-clock read (see `run`).
    #[allow(clippy::disallowed_methods)]
    let t0 = std::time::Instant::now();
    let s = rop_planner::solve_extended(&problem, &x.search)
        .map_err(|e| anyhow::anyhow!("scenario {}: {e}", args.scenario.display()))?;
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    let vehicles: Vec<VehicleReport> = s
        .vehicles
        .iter()
        .map(|v| VehicleReport {
            tf_s: v.tf_s,
            cost: v.cost,
            miss_m: v.miss_m,
            waypoint_miss_m: v.waypoint_miss_m.clone(),
            heading0_deg: v
                .trajectory
                .samples
                .first()
                .map_or(f64::NAN, |p| p.heading_rad.to_degrees()),
            gamma0_deg: v.initial.gamma_rad.to_degrees(),
            max_turn_rate_dps: v.max_turn_rate_rps.to_degrees(),
            min_clearance_m: v.min_clearance_m.is_finite().then_some(v.min_clearance_m),
            final_speed_mps: v.run.nodes.last().map(|n| n.eval.speed_mps),
            path_length_m: v.trajectory.length_m(),
        })
        .collect();
    let d = &s.diagnostics;
    let report = ExtendedReport {
        scenario: loaded.scenario.name.clone(),
        formulation: loaded.scenario.formulation,
        k: loaded.scenario.k.0,
        length_unit: loaded.scenario.length_unit.symbol(),
        valid: s.valid,
        tf_s: s
            .valid
            .then(|| vehicles.iter().map(|v| v.tf_s).fold(0.0, f64::max)),
        cost: s.valid.then_some(s.cost),
        miss_m: s
            .valid
            .then(|| vehicles.iter().map(|v| v.miss_m).fold(0.0, f64::max)),
        min_separation_m: s.min_separation_m.is_finite().then_some(s.min_separation_m),
        solve_ms,
        shots: d.shots,
        method: d.method,
        unknowns: d.unknowns,
        generations: d.generations,
        rejected_runs: d.rejected_runs.clone(),
        failure: d.failure.clone(),
        other_costs: s.other_costs.clone(),
        vehicles,
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", serde_json::to_string(&report)?)?;
    } else {
        writeln!(
            out,
            "scenario {} ({:?}, K = {}, {} vehicle(s))",
            report.scenario,
            report.formulation,
            report.k,
            report.vehicles.len()
        )?;
        match (report.tf_s, report.cost) {
            (Some(tf), Some(c)) => writeln!(out, "valid: tf = {tf:.4} s, cost = {c:.4}")?,
            _ => writeln!(out, "no valid solution: {:?}", report.failure)?,
        }
        for (i, v) in report.vehicles.iter().enumerate() {
            writeln!(
                out,
                "  vehicle {i}: tf = {:.4} s, cost = {:.4}, miss = {:.2e} m, waypoints missed by {:?} m",
                v.tf_s, v.cost, v.miss_m, v.waypoint_miss_m
            )?;
        }
        writeln!(
            out,
            "{} shots ({:?}), rejected {:?}, solved in {:.2} ms",
            report.shots, report.method, report.rejected_runs, report.solve_ms
        )?;
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (i, v) in s.vehicles.iter().enumerate() {
            let name = if i == 0 {
                "trajectory.csv".to_string()
            } else {
                format!("trajectory_v{i}.csv")
            };
            write_csv(&dir.join(name), loaded, &v.trajectory)?;
        }
        let drawn: Vec<plot::Drawn> = s
            .vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| plot::Drawn {
                label: Some(if s.vehicles.len() > 1 {
                    format!("vehicle {i}, tf = {:.2} s", v.tf_s)
                } else {
                    "planned path".into()
                }),
                trajectory: &v.trajectory,
                vehicle: i,
                main: s.valid,
            })
            .collect();
        let targets: Vec<(f64, f64)> = x
            .vehicles
            .iter()
            .map(|v| (v.target_north_m, v.target_east_m))
            .collect();
        let wps: Vec<(f64, f64)> = x
            .vehicles
            .iter()
            .flat_map(|v| v.waypoints.clone())
            .collect();
        let tf = report.tf_s.unwrap_or(0.0);
        let title = title(loaded, report.tf_s.zip(report.cost));
        let svg = dir.join("plot.svg");
        plot::write_svg(
            &svg,
            problem.terrain,
            loaded,
            &drawn,
            &targets,
            &wps,
            tf,
            &title,
        )
        .with_context(|| format!("writing {}", svg.display()))?;
    }
    Ok(())
}

/// One extremal in the report.
#[derive(Debug, serde::Serialize)]
struct ExtremalReport {
    cost: f64,
    tf_s: f64,
    miss_m: f64,
    heading0_deg: f64,
    h0: f64,
    h_residual: f64,
    path_length_m: f64,
}

fn extremal_report(e: &Extremal) -> ExtremalReport {
    ExtremalReport {
        cost: e.cost,
        tf_s: e.tf_s,
        miss_m: e.miss_m,
        heading0_deg: e.heading0_rad.to_degrees(),
        h0: e.h0,
        h_residual: e.h_residual,
        path_length_m: e.trajectory.length_m(),
    }
}

/// The JSON object `rop plan --json` prints.
#[derive(Debug, serde::Serialize)]
struct Report {
    scenario: String,
    formulation: rop_mission::plan::PlanFormulation,
    k: f64,
    length_unit: &'static str,
    cost_unit: String,
    valid: bool,
    tf_s: Option<f64>,
    cost: Option<f64>,
    miss_m: Option<f64>,
    heading0_deg: Option<f64>,
    h0: Option<f64>,
    path_length_m: Option<f64>,
    solve_ms: f64,
    shots: usize,
    method: rop_planner::solve::Method,
    unknowns: usize,
    generations: usize,
    rejected_runs: std::collections::BTreeMap<rop_planner::EndReason, usize>,
    failure: Option<rop_planner::solve::SolveFailure>,
    others: Vec<ExtremalReport>,
    closest_shot: Option<ExtremalReport>,
    /// Every extremal (the chosen one marked), initial costates, the grid's global value
    /// and the gap to it.
    #[serde(flatten)]
    global: rop_planner::summary::SolveSummary,
}

fn summary(loaded: &rop_mission::plan::Loaded, s: &Solution, solve_ms: f64) -> Report {
    let b = s.best.as_ref().map(extremal_report);
    let unit = loaded.scenario.length_unit.symbol();
    Report {
        scenario: loaded.scenario.name.clone(),
        formulation: loaded.scenario.formulation,
        k: loaded.scenario.k.0,
        length_unit: unit,
        cost_unit: format!("s (1-K) + {unit}·s (K)"),
        valid: s.valid,
        tf_s: b.as_ref().map(|e| e.tf_s),
        cost: b.as_ref().map(|e| e.cost),
        miss_m: b.as_ref().map(|e| e.miss_m),
        heading0_deg: b.as_ref().map(|e| e.heading0_deg),
        h0: b.as_ref().map(|e| e.h0),
        path_length_m: b.as_ref().map(|e| e.path_length_m),
        solve_ms,
        shots: s.diagnostics.shots,
        method: s.diagnostics.method,
        unknowns: s.diagnostics.unknowns,
        generations: s.diagnostics.generations,
        rejected_runs: s.diagnostics.rejected_runs.clone(),
        failure: s.diagnostics.failure.clone(),
        others: s.others.iter().map(extremal_report).collect(),
        closest_shot: s.fallback.as_ref().map(extremal_report),
        global: rop_planner::summary::summary(s),
    }
}

fn write_text(out: &mut impl std::io::Write, r: &Report) -> std::io::Result<()> {
    writeln!(
        out,
        "scenario {} ({:?}, K = {})",
        r.scenario, r.formulation, r.k
    )?;
    match (r.tf_s, r.cost, r.miss_m) {
        (Some(tf), Some(c), Some(m)) => writeln!(
            out,
            "valid: tf = {tf:.4} s, cost = {c:.4} ({}), miss = {m:.2e} m, heading0 = {:.3} deg",
            r.cost_unit,
            r.heading0_deg.unwrap_or(f64::NAN)
        )?,
        _ => writeln!(out, "no valid solution: {:?}", r.failure)?,
    }
    for o in &r.others {
        writeln!(
            out,
            "  other extremal: tf = {:.4} s, cost = {:.4}, heading0 = {:.3} deg",
            o.tf_s, o.cost, o.heading0_deg
        )?;
    }
    if let Some(g) = &r.global.global {
        writeln!(
            out,
            "global stage: grid value {:.4}, corridor {:.4}, gap {:+.3} %, seeded {}",
            g.grid_value,
            g.corridor_cost,
            100.0 * g.gap.unwrap_or(f64::NAN),
            g.seeded
        )?;
    }
    writeln!(
        out,
        "{} shots ({:?}), rejected {:?}, solved in {:.2} ms",
        r.shots, r.method, r.rejected_runs, r.solve_ms
    )
}

fn trajectory_csv(tr: &rop_planner::Trajectory) -> String {
    let mut s = String::from("t_s,north_m,east_m,altitude_m,heading_deg,speed_mps\n");
    for p in &tr.samples {
        s.push_str(&format!(
            "{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}\n",
            p.t_s,
            p.north_m,
            p.east_m,
            p.altitude_m,
            p.heading_rad.to_degrees(),
            p.speed_mps
        ));
    }
    s
}
