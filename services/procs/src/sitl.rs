//! `rop sitl`: the fixed-wing plant as a process, and in lockstep the clock master.
//!
//! Per tick k (one autopilot period): publish the clock tick, take the surface commands
//! published before k, publish the sensor state at t_k, then integrate the plant over
//! [t_k, t_k + dt] at its own rate. The run ends when the ground station reports the
//! mission complete (or asks to shut down), or at the scenario's duration.

use std::time::Duration;

use anyhow::Context;
use nalgebra::Vector3;
use rop_sitl::dynamics::Model;
use rop_sitl::math::quat_to_euler;
use rop_sitl::plant::{Atmosphere, Plant, PlantInputs};
use rop_sitl::turbulence::TurbulenceParams;
use serde_json::json;

use super::{Ctx, ProcArgs, inputs};
use rop_bus::clock::Pacer;
use rop_bus::lockstep::Master;
use rop_contracts::msg::{GcsCommandKind, SensorState};
use rop_contracts::names::{ACTUATORS, GCS_COMMANDS, SENSORS};

/// Runs `rop sitl`.
pub fn run(args: ProcArgs) -> anyhow::Result<()> {
    let mut ctx = Ctx::new("sitl", args)?;
    let sc = &ctx.scenario;
    let v = &sc.file.vehicle;
    let model = Model::new(sc.aircraft.clone());
    let tr = sc.start_trim;
    let atmosphere = Atmosphere {
        mean_wind_ned_mps: Vector3::new(v.wind_north_mps, v.wind_east_mps, 0.0),
        turbulence: TurbulenceParams {
            wind_at_20ft_mps: v.turbulence_w20_mps,
        },
    };
    let mut plant = Plant::from_trim(model, &tr, atmosphere, v.seed);
    let mut state = *plant.state();
    state.position_ned_m.x = v.start_north_m;
    state.position_ned_m.y = v.start_east_m;
    plant.set_state(state);
    let mut cmd = PlantInputs {
        elevator_rad: tr.elevator_rad,
        aileron_rad: 0.0,
        rudder_rad: 0.0,
        throttle: tr.throttle,
    };
    let tick_ns = sc.tick_ns();
    let dt_tick = tick_ns as f64 * 1e-9;
    let steps = (sc.aircraft.simulation.rate_hz * dt_tick).round().max(1.0) as usize;
    let dt = dt_tick / steps as f64;
    let duration_s = sc.file.run.duration_s;

    let mut sensors = ctx.bus.publisher(&SENSORS)?;
    let mut actuators = ctx.bus.subscriber(&ACTUATORS)?;
    let mut gcs = ctx.bus.subscriber(&GCS_COMMANDS)?;
    let realtime = ctx.args.realtime;
    let mut master = if realtime {
        None
    } else {
        let mut m = Master::new(&ctx.bus, ctx.args.participants, tick_ns, ctx.args.wait)?;
        m.wait_join(Duration::from_secs(60), &ctx.shutdown)
            .context("waiting for the other processes to join the lockstep")?;
        Some(m)
    };
    // Start-up (process start to every participant joined) apart from the ticking, so a
    // run's wall time can be split into the two.
    let joined_s = ctx.wall.elapsed().as_secs_f64();
    let mut pacer = Pacer::new(ctx.wall, Duration::from_nanos(tick_ns));
    let (mut acts, mut cmds) = (Vec::new(), Vec::new());
    let mut k: u64 = 0;
    let mut reason = "duration";
    loop {
        let tick = match master.as_mut() {
            Some(m) => {
                let t = m.begin()?;
                rop_bus::runtime::Tick {
                    k: t.tick,
                    time_ns: t.time_ns,
                    dt_ns: t.dt_ns,
                    live_mask: t.live_mask,
                }
            }
            None => {
                pacer.wait();
                rop_bus::runtime::Tick {
                    k,
                    time_ns: k * tick_ns,
                    dt_ns: tick_ns,
                    live_mask: u64::MAX,
                }
            }
        };
        inputs(&mut actuators, &tick, realtime, &mut acts)?;
        if let Some((_, a)) = acts.last() {
            cmd = PlantInputs {
                elevator_rad: a.elevator_rad,
                aileron_rad: a.aileron_rad,
                rudder_rad: a.rudder_rad,
                throttle: a.throttle,
            };
        }
        inputs(&mut gcs, &tick, realtime, &mut cmds)?;
        let stop = cmds
            .iter()
            .find_map(|(_, c)| match GcsCommandKind::from_u32(c.kind) {
                Some(GcsCommandKind::Shutdown) => Some("shutdown"),
                Some(GcsCommandKind::MissionComplete) => Some("mission complete"),
                _ => None,
            });
        let x = plant.state();
        let ad = plant.air_data();
        let vel = x.velocity_ned_mps();
        let s = SensorState {
            time_s: tick.time_s(),
            pos_ned_m: x.position_ned_m.into(),
            vel_ned_mps: vel.into(),
            euler_rad: quat_to_euler(&x.attitude),
            rates_radps: x.rates_body_rps.into(),
            airspeed_mps: ad.airspeed_mps,
            alpha_rad: ad.alpha_rad,
            beta_rad: ad.beta_rad,
            alt_m: -x.position_ned_m.z,
            true_pos_ned_m: x.position_ned_m.into(),
            ..Default::default()
        };
        sensors.send(tick.stamp(), &s)?;
        if !x.is_finite() {
            anyhow::bail!(
                "the plant state became non-finite at t = {:.3} s",
                tick.time_s()
            );
        }
        for _ in 0..steps {
            plant.step(dt, &cmd);
        }
        ctx.jitter.delay();
        ctx.beat.tick(&tick, pacer.misses())?;
        if let Some(m) = master.as_mut() {
            m.end(&ctx.shutdown)?;
        }
        k = tick.k + 1;
        if let Some(r) = stop {
            reason = r;
            break;
        }
        if ctx.shutdown.requested() {
            reason = "signal";
            break;
        }
        if tick.time_s() + dt_tick >= duration_s {
            break;
        }
    }
    let departures: Vec<_> = match master.as_mut() {
        Some(m) => {
            // On a signal everybody is leaving anyway: do not hold the launcher up.
            let wait = if ctx.shutdown.requested() { 1 } else { 10 };
            m.finish(Duration::from_secs(wait))?;
            m.departures()
                .iter()
                .filter(|d| d.died)
                .map(|d| json!({"slot": d.slot, "tick": d.tick}))
                .collect()
        }
        None => Vec::new(),
    };
    ctx.report(
        &json!({
            "ticks": k,
            "sim_s": k as f64 * dt_tick,
            "wall_s": ctx.wall.elapsed().as_secs_f64(),
            "joined_s": joined_s,
            "end": reason,
            "plant_rate_hz": 1.0 / dt,
            "tick_hz": 1.0 / dt_tick,
            "deadline_misses": pacer.misses(),

            "died": departures,
        }),
        &[&actuators, &gcs],
    )
}
