//! `rop trim`: trims the fixed-wing plant for steady wings-level flight and prints the trim
//! and the linear modes.

use std::path::PathBuf;

use anyhow::Context as _;
use rop_sitl::dynamics::Model;

use crate::aircraft::load_aircraft;
use rop_sitl::trim::{TrimRequest, linearise, modes, trim};

/// Arguments of `rop trim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Aircraft file (TOML), e.g. config/aircraft/pioneer_gt.toml.
    #[arg(long)]
    pub aircraft: PathBuf,
    /// True airspeed, m/s.
    #[arg(long)]
    pub speed_mps: f64,
    /// Altitude, m.
    #[arg(long, default_value_t = 0.0)]
    pub altitude_m: f64,
    /// Rate of climb, m/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub climb_mps: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `rop trim`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let params = load_aircraft(&args.aircraft)?;
    let name = params.name.clone();
    let model = Model::new(params);
    let req = TrimRequest {
        airspeed_mps: args.speed_mps,
        altitude_m: args.altitude_m,
        climb_rate_mps: args.climb_mps,
        heading_rad: 0.0,
    };
    let t = trim(&model, &req).with_context(|| {
        format!(
            "no trim at {} m/s, {} m, climb {} m/s",
            args.speed_mps, args.altitude_m, args.climb_mps
        )
    })?;
    let md = modes(&linearise(&model, &t.state, &t.effectors)).context("linear modes")?;
    if args.json {
        let v = serde_json::json!({
            "aircraft": name,
            "speed_mps": args.speed_mps,
            "altitude_m": args.altitude_m,
            "climb_mps": args.climb_mps,
            "alpha_deg": t.alpha_rad.to_degrees(),
            "elevator_deg": t.elevator_rad.to_degrees(),
            "thrust_n": t.thrust_n,
            "throttle": t.throttle,
            "theta_deg": t.theta_rad.to_degrees(),
            "gamma_deg": t.gamma_rad.to_degrees(),
            "short_period": { "wn": md.short_period.wn, "zeta": md.short_period.zeta },
            "phugoid": { "wn": md.phugoid.wn, "zeta": md.phugoid.zeta },
            "dutch_roll": { "wn": md.dutch_roll.wn, "zeta": md.dutch_roll.zeta },
            "roll_tau_s": md.roll_tau_s,
            "spiral_lambda": md.spiral_lambda,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "trim {name}: V {} m/s, h {} m, climb {} m/s",
            args.speed_mps, args.altitude_m, args.climb_mps
        );
        println!(
            "  alpha {:.4} deg  elevator {:.4} deg  thrust {:.3} N (throttle {:.3})  theta {:.4} deg",
            t.alpha_rad.to_degrees(),
            t.elevator_rad.to_degrees(),
            t.thrust_n,
            t.throttle,
            t.theta_rad.to_degrees()
        );
        println!(
            "  short period wn {:.3} rad/s zeta {:.3}; phugoid wn {:.4} zeta {:.4}",
            md.short_period.wn, md.short_period.zeta, md.phugoid.wn, md.phugoid.zeta
        );
        println!(
            "  dutch roll wn {:.3} zeta {:.3}; roll tau {:.4} s; spiral lambda {:+.4} 1/s",
            md.dutch_roll.wn, md.dutch_roll.zeta, md.roll_tau_s, md.spiral_lambda
        );
    }
    Ok(())
}
