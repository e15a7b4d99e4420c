//! `rop autopilot`: the neural-network adaptive autopilot as a process.
//!
//! Per tick: take the latest sensor state and trajectory command published before the
//! tick, compute surface and throttle commands, publish them and the vehicle state as
//! `ExtMan0`. Its inputs are timed by when they arrive, on the tick clock, through the
//! failsafe state machine ([`rop_sitl::failsafe`], settings from the scenario's
//! `[failsafe]`): stale commands hold, then loiter, then return home; lost sensors hold
//! the surfaces wings-level; a datalink lost too long returns home; every command keeps
//! the terrain floor. Each transition is logged and listed in the report.

use nalgebra::Vector3;
use rop_sitl::autopilot::{ActuatorCommands, TrajectoryCommand, VehicleEstimate};
use rop_sitl::failsafe::{Aircraft, Failsafe, Mode};
use rop_sitl::glue::new_autopilot;
use serde_json::json;

use super::{Ctx, ProcArgs, inputs};
use rop_contracts::msg::{ActuatorCmd, CommandSource, ExtMan0, ExtMan1, SensorState};
use rop_contracts::names::{ACTUATORS, EXTMAN0, EXTMAN1, LINK_STATUS, SENSORS};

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
    let mut links = rop_bus::passive::subscribe(&ctx.bus, &LINK_STATUS)?;
    let mut link_up: Vec<(u64, bool)> = Vec::new();
    let mut last_cmd: Option<ExtMan1> = None;
    let mut last_state: Option<SensorState> = None;
    let mut last_out: Option<ActuatorCommands> = None;
    let mut initialised = false;
    let (mut updates, mut failsafe_ticks) = (0u64, 0u64);
    let mut failsafe = Failsafe::new(
        sc.file.failsafe,
        [v.start_north_m, v.start_east_m],
        airspeed,
        0.0,
    )?;
    while let Some(tick) = ticker.next(&ctx.shutdown)? {
        let now = tick.time_s();
        inputs(&mut sensors, &tick, realtime, &mut ss)?;
        inputs(&mut commands, &tick, realtime, &mut cs)?;
        if let Some((_, c)) = cs.iter().rev().find(|(_, c)| c.valid == 1) {
            last_cmd = Some(*c);
            failsafe.command_received(now);
        }
        let fresh = ss.last().map(|(_, s)| *s);
        if let Some(s) = fresh {
            last_state = Some(s);
            failsafe.sensors_received(now);
        }
        // One status per link (per bridge): the datalink counts as lost while any link
        // that was heard of is down (a lost ground, or a lost half of the aircraft).
        let mut heard = false;
        while let Some(l) = links.receive()? {
            let source = l.header().source;
            let up = l.payload().up == 1;
            if let Some(i) = link_up.iter().position(|(s, _)| *s == source) {
                link_up[i].1 = up;
            } else if link_up.len() < rop_bus::raw::MAX_SOURCES {
                link_up.push((source, up));
            }
            heard = true;
        }
        if heard {
            failsafe.link(now, link_up.iter().all(|(_, up)| *up));
        }
        let Some(s) = last_state else {
            ctx.jitter.delay();
            ctx.beat.tick(&tick, ticker.deadline_misses())?;
            ticker.done()?;
            continue;
        };
        let here = Aircraft {
            north_m: s.pos_ned_m[0],
            east_m: s.pos_ned_m[1],
            heading_rad: s.euler_rad[2],
            alt_m: s.alt_m,
        };
        for t in failsafe.update(now, &here) {
            tracing::warn!(
                at_s = t.at_s,
                from = t.from.name(),
                to = t.to.name(),
                cause = t.cause.name(),
                "failsafe"
            );
        }
        if failsafe.mode() != Mode::Normal {
            failsafe_ticks += 1;
        }
        // The autopilot runs on each new sensor sample; without sensors it holds the
        // surfaces wings-level, elevator and throttle as last set, every tick.
        let out = if failsafe.mode() == Mode::SensorLoss {
            let last = last_out.unwrap_or(trim_inputs);
            Some(ActuatorCommands {
                aileron_rad: 0.0,
                rudder_rad: 0.0,
                ..last
            })
        } else if let Some(s) = fresh {
            let est = estimate(&s);
            if !initialised {
                ap.initialise(&est, &trim_inputs);
                initialised = true;
            }
            let terrain = ctx.scenario.terrain.sample(here.north_m, here.east_m).f;
            let cmd = failsafe
                .command(last_cmd.as_ref().map(to_command), &here, terrain)
                .unwrap_or_else(|| TrajectoryCommand::hold(here.heading_rad, here.alt_m, airspeed));
            Some(ap.update(dt, &cmd, &est))
        } else {
            None
        };
        if let Some(out) = out {
            last_out = Some(out);
            act_pub.send(
                tick.stamp(),
                &ActuatorCmd {
                    time_s: now,
                    elevator_rad: out.elevator_rad,
                    aileron_rad: out.aileron_rad,
                    rudder_rad: out.rudder_rad,
                    throttle: out.throttle,
                },
            )?;
        }
        if let Some(s) = fresh {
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
    let transitions: Vec<serde_json::Value> = failsafe
        .transitions()
        .iter()
        .map(|t| {
            json!({"at_s": t.at_s, "from": t.from.name(), "to": t.to.name(), "cause": t.cause.name()})
        })
        .collect();
    ctx.report(
        &json!({
            "updates": updates,
            "failsafe": {
                "mode": failsafe.mode().name(),
                "ticks_not_normal": failsafe_ticks,
                "transitions_total": failsafe.transition_count(),
                "transitions": transitions,
            },
            "deadline_misses": ticker.deadline_misses(),
            "network": ap.status().weight_norms,
        }),
        &[&sensors, &commands],
    )
}
