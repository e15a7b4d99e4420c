//! `rop autopilot`: the neural-network adaptive autopilot as a process.
//!
//! Per tick: take the latest sensor state and trajectory command published before the
//! tick, compute surface and throttle commands, publish them and the vehicle state as
//! `ExtMan0`. When commands go stale (none for [`STALE_S`]) it holds the current heading,
//! altitude and the scenario's airspeed.

use nalgebra::Vector3;
use rop_sitl::autopilot::{ActuatorCommands, TrajectoryCommand, VehicleEstimate};
use rop_sitl::glue::new_autopilot;
use serde_json::json;

use super::{Ctx, ProcArgs, inputs};
use rop_contracts::msg::{ActuatorCmd, CommandSource, ExtMan0, ExtMan1, SensorState};
use rop_contracts::names::{ACTUATORS, EXTMAN0, EXTMAN1, SENSORS};

/// A command older than this (simulated seconds) is stale.
pub const STALE_S: f64 = 1.0;

/// Maps a bus command onto the autopilot's command.
pub fn to_command(c: &ExtMan1) -> TrajectoryCommand {
    let pos = Vector3::from(c.pos_ned_m);
    let vel = Vector3::from(c.vel_ned_mps);
    let follow = matches!(
        CommandSource::from_u32(c.source),
        Some(CommandSource::Planner | CommandSource::Waypoint)
    ) && vel.xy().norm() > 1.0;
    TrajectoryCommand {
        position_ned_m: follow.then_some(pos),
        velocity_ned_mps: follow.then_some(vel),
        acceleration_ned_mps2: Vector3::from(c.acc_ned_mps2),
        heading_rad: c.heading_rad,
        heading_rate_rps: c.heading_rate_radps,
        altitude_m: c.alt_m,
        altitude_rate_mps: -c.vel_ned_mps[2],
        airspeed_mps: c.airspeed_mps,
    }
}

fn estimate(s: &SensorState) -> VehicleEstimate {
    VehicleEstimate {
        position_ned_m: Vector3::from(s.pos_ned_m),
        velocity_ned_mps: Vector3::from(s.vel_ned_mps),
        euler_rad: s.euler_rad,
        rates_body_rps: Vector3::from(s.rates_radps),
        airspeed_mps: s.airspeed_mps,
        alpha_rad: s.alpha_rad,
        beta_rad: s.beta_rad,
    }
}

/// Runs `rop autopilot`.
pub fn run(args: ProcArgs) -> anyhow::Result<()> {
    let mut ctx = Ctx::new("autopilot", args)?;
    let sc = &ctx.scenario;
    let v = &sc.file.vehicle;
    let tr = sc.start_trim;
    let trim_inputs = ActuatorCommands {
        elevator_rad: tr.elevator_rad,
        aileron_rad: 0.0,
        rudder_rad: 0.0,
        throttle: tr.throttle,
    };
    let airspeed = v.airspeed_mps;
    let mut ap = new_autopilot(&sc.aircraft);
    let dt = sc.tick_ns() as f64 * 1e-9;
    let mut sensors = ctx.bus.subscriber(&SENSORS)?;
    let mut commands = ctx.bus.subscriber(&EXTMAN1)?;
    let mut act_pub = ctx.bus.publisher(&ACTUATORS)?;
    let mut ext0 = ctx.bus.publisher(&EXTMAN0)?;
    let realtime = ctx.args.realtime;
    let mut ticker = ctx.ticker()?;
    let (mut ss, mut cs) = (Vec::new(), Vec::new());
    let mut last_cmd: Option<ExtMan1> = None;
    let mut initialised = false;
    let (mut updates, mut stale_ticks) = (0u64, 0u64);
    while let Some(tick) = ticker.next(&ctx.shutdown)? {
        inputs(&mut sensors, &tick, realtime, &mut ss)?;
        inputs(&mut commands, &tick, realtime, &mut cs)?;
        if let Some((_, c)) = cs.last() {
            last_cmd = Some(*c);
        }
        if let Some((_, s)) = ss.last() {
            let est = estimate(s);
            if !initialised {
                ap.initialise(&est, &trim_inputs);
                initialised = true;
            }
            let cmd = match last_cmd.filter(|c| c.valid == 1 && s.time_s - c.time_s <= STALE_S) {
                Some(c) => to_command(&c),
                None => {
                    stale_ticks += 1;
                    TrajectoryCommand::hold(s.euler_rad[2], s.alt_m, airspeed)
                }
            };
            let out = ap.update(dt, &cmd, &est);
            act_pub.send(
                tick.stamp(),
                &ActuatorCmd {
                    time_s: tick.time_s(),
                    elevator_rad: out.elevator_rad,
                    aileron_rad: out.aileron_rad,
                    rudder_rad: out.rudder_rad,
                    throttle: out.throttle,
                },
            )?;
            let (maneuver, maneuver_type) = last_cmd
                .map(|c| (c.maneuver, c.maneuver_type))
                .unwrap_or((0, 0));
            ext0.send(
                tick.stamp(),
                &ExtMan0 {
                    time_s: s.time_s,
                    pos_ned_m: s.pos_ned_m,
                    vel_ned_mps: s.vel_ned_mps,
                    euler_rad: s.euler_rad,
                    rates_radps: s.rates_radps,
                    airspeed_mps: s.airspeed_mps,
                    alt_m: s.alt_m,
                    agl_m: f64::NAN,
                    maneuver,
                    maneuver_type,
                },
            )?;
            updates += 1;
        }
        ctx.jitter.delay();
        ctx.beat.tick(&tick, ticker.deadline_misses())?;
        ticker.done()?;
    }
    ctx.report(
        &json!({
            "updates": updates,
            "stale_ticks": stale_ticks,
            "deadline_misses": ticker.deadline_misses(),
            "network": ap.status().weight_norms,
        }),
        &[&sensors, &commands],
    )
}
