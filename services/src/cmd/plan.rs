//! `rop plan`: solves a planning scenario offline and prints the result (one JSON object
//! with `--json`); `--out DIR` also writes the trajectory as CSV and an SVG plot.

mod plot;
pub mod scenario;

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
    let loaded = scenario::load(&args.scenario)?;
    let problem = Problem {
        formulation: loaded.scenario.formulation,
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
            let o = &loaded.scenario.output;
            let tr = e
                .trajectory
                .resample(o.resample_dt_s.0)
                .smoothed(o.smoothing_half_window);
            let csv = dir.join("trajectory.csv");
            std::fs::write(&csv, trajectory_csv(&tr))
                .with_context(|| format!("writing {}", csv.display()))?;
        }
        let svg = dir.join("plot.svg");
        plot::write_svg(&svg, &problem, &loaded, &solution)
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
    formulation: rop_planner::Formulation,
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
}

fn summary(loaded: &scenario::Loaded, s: &Solution, solve_ms: f64) -> Report {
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
