//! `rop sim`: flies the plant open loop from trim with surface and throttle increments read
//! from a CSV and writes the state history as CSV (for validating a plant against flight
//! data).

use std::path::PathBuf;

use anyhow::Context as _;
use rop_sitl::dynamics::Model;
use rop_sitl::openloop::{InputSchedule, SAMPLE_HEADER, fly_open_loop};
use rop_sitl::trim::{TrimRequest, trim};

use crate::aircraft::load_aircraft;

/// Arguments of `rop sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Aircraft file (TOML).
    #[arg(long)]
    pub aircraft: PathBuf,
    /// Airspeed of the initial level trim, m/s.
    #[arg(long)]
    pub trim_speed_mps: f64,
    /// Altitude of the initial trim, m.
    #[arg(long, default_value_t = 0.0)]
    pub altitude_m: f64,
    /// Input schedule: CSV `t_s,elevator_deg,aileron_deg,rudder_deg,throttle`, increments
    /// over trim, held between rows.
    #[arg(long)]
    pub inputs: PathBuf,
    /// Output state history (CSV).
    #[arg(long)]
    pub out: PathBuf,
    /// Simulated duration, s (default: the last input row's time, at least 1 s).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Interval between logged samples, s.
    #[arg(long, default_value_t = 0.01)]
    pub log_interval_s: f64,
}

/// Runs `rop sim`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let params = load_aircraft(&args.aircraft)?;
    let text = std::fs::read_to_string(&args.inputs)
        .with_context(|| format!("cannot read inputs {}", args.inputs.display()))?;
    let schedule = InputSchedule::from_csv_str(&text)
        .with_context(|| format!("inputs {} refused", args.inputs.display()))?;
    let model = Model::new(params);
    let t = trim(
        &model,
        &TrimRequest::level(args.trim_speed_mps, args.altitude_m),
    )
    .with_context(|| {
        format!(
            "no trim at {} m/s, {} m",
            args.trim_speed_mps, args.altitude_m
        )
    })?;
    let duration = args.duration_s.unwrap_or_else(|| schedule.end_s().max(1.0));
    let samples = fly_open_loop(model, &t, &schedule, duration, args.log_interval_s)?;
    let mut out = String::with_capacity(samples.len() * 200 + 300);
    out.push_str(SAMPLE_HEADER);
    out.push('\n');
    for s in &samples {
        s.csv_row(&mut out);
    }
    std::fs::write(&args.out, out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    Ok(())
}
