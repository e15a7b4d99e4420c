//! `rop interp`: the trajectory interpolator process, the adapter from the bus to
//! [`rop_mission::interp`] (the algorithm): `ExtMan0` in, one `ExtMan1` out for each, plans
//! from the planner, `trajUpload` / `trajGo` from the ground, obstacles from the world
//! database (waypoint guidance follows the terrain and obstacles).

use serde_json::json;

use super::{Ctx, ProcArgs, inputs};
use rop_contracts::msg::{CommandSource, ExtMan0, ExtMan1, GcsCommandKind, PlannedSegment};
use rop_contracts::names::{EXTMAN0, EXTMAN1, GCS_COMMANDS, PLANNED_SEGMENT, WORLD_EVENTS};
use rop_mission::World;
use rop_mission::interp::{Interp, Mission, Plan, PlanPoint, Setpoint, Source, VehicleState};

/// A valid planned segment from the bus, as the algorithm's plan.
pub fn plan_of(p: &PlannedSegment) -> Option<Plan> {
    if p.valid != 1 {
        return None;
    }
    let pts: Vec<PlanPoint> = p
        .points()
        .iter()
        .map(|q| PlanPoint {
            t_s: q.t_s,
            north_m: q.north_m,
            east_m: q.east_m,
            alt_m: q.alt_m,
            heading_rad: q.heading_rad,
            speed_mps: q.speed_mps,
            climb_mps: q.climb_mps,
            heading_rate_radps: q.heading_rate_radps,
        })
        .collect();
    Plan::new(p.request_id, p.segment, &pts)
}

/// The algorithm's view of an `ExtMan0`.
pub fn state_of(s: &ExtMan0) -> VehicleState {
    VehicleState {
        time_s: s.time_s,
        north_m: s.pos_ned_m[0],
        east_m: s.pos_ned_m[1],
    }
}

/// A setpoint as the `ExtMan1` sent on the bus.
pub fn extman1_of(m: &Setpoint) -> ExtMan1 {
    ExtMan1 {
        time_s: m.time_s,
        pos_ned_m: m.pos_ned_m,
        vel_ned_mps: m.vel_ned_mps,
        acc_ned_mps2: m.acc_ned_mps2,
        heading_rad: m.heading_rad,
        heading_rate_radps: m.heading_rate_radps,
        alt_m: m.alt_m,
        agl_m: m.agl_m,
        airspeed_mps: m.airspeed_mps,
        segment_time_s: m.segment_time_s,
        maneuver: m.maneuver,
        source: match m.source {
            Source::Planner => CommandSource::Planner,
            Source::Waypoint => CommandSource::Waypoint,
            Source::Hold => CommandSource::Hold,
        } as u32,
        valid: 1,
        plan_id: m.plan_id,
        ..Default::default()
    }
}

/// Runs `rop interp`.
pub fn run(args: ProcArgs) -> anyhow::Result<()> {
    let mut ctx = Ctx::new("interp", args)?;
    let terrain = std::mem::replace(&mut ctx.scenario.terrain, rop_mission::BaseTerrain::none());
    let mut world = World::new(terrain);
    let mut interp =
        Interp::new(Mission::of(&ctx.scenario)).map_err(|e| anyhow::anyhow!("interp: {e}"))?;
    let mut states = ctx.bus.subscriber(&EXTMAN0)?;
    let mut plans = ctx.bus.subscriber(&PLANNED_SEGMENT)?;
    let mut cmds = ctx.bus.subscriber(&GCS_COMMANDS)?;
    let mut events = ctx.bus.subscriber(&WORLD_EVENTS)?;
    let mut out = ctx.bus.publisher(&EXTMAN1)?;
    let realtime = ctx.args.realtime;
    let mut ticker = ctx.ticker()?;
    let (mut ss, mut ps, mut cs, mut es) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut last_pos = (
        ctx.scenario.file.vehicle.start_north_m,
        ctx.scenario.file.vehicle.start_east_m,
    );
    let mut last_time = 0.0;
    let mut last_heading = ctx.scenario.file.vehicle.start_heading_deg.to_radians();
    while let Some(tick) = ticker.next(&ctx.shutdown)? {
        inputs(&mut events, &tick, realtime, &mut es)?;
        for (_, ev) in &es {
            world.apply(ev);
        }
        inputs(&mut cmds, &tick, realtime, &mut cs)?;
        for (_, c) in &cs {
            match GcsCommandKind::from_u32(c.kind) {
                Some(GcsCommandKind::TrajUpload) => interp.upload(),
                Some(GcsCommandKind::TrajGo) => interp.go(last_time, last_pos, last_heading),
                _ => {}
            }
        }
        inputs(&mut plans, &tick, realtime, &mut ps)?;
        for (_, p) in &ps {
            if let Some(plan) = plan_of(p) {
                interp.on_plan(plan, last_time, last_pos, last_heading);
            }
        }
        inputs(&mut states, &tick, realtime, &mut ss)?;
        for (_, s) in &ss {
            let m = extman1_of(&interp.command(&state_of(s), &world));
            out.send(tick.stamp(), &m)?;
            last_pos = (s.pos_ned_m[0], s.pos_ned_m[1]);
            last_time = s.time_s;
            last_heading = s.vel_ned_mps[1].atan2(s.vel_ned_mps[0]);
        }
        ctx.jitter.delay();
        ctx.beat.tick(&tick, ticker.deadline_misses())?;
        ticker.done()?;
    }
    ctx.report(
        &json!({
            "commands_planner": interp.counts().planner,
            "commands_waypoint": interp.counts().waypoint,
            "commands_hold": interp.counts().hold,
            "final_segment": interp.segment(),
            "complete": interp.complete(),
            "deadline_misses": ticker.deadline_misses(),
        }),
        &[&states, &plans, &cmds, &events],
    )
}
