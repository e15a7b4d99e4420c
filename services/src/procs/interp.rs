//! `rop interp`: the trajectory interpolator (the report's `updateOnboard2` / `ropTraj`).
//!
//! It answers every `ExtMan0` with an `ExtMan1` for the same time: along the uploaded,
//! valid planned segment at the segment's own elapsed time, or else by waypoint guidance.
//! Waypoint guidance flies a path that is itself flyable: from where and how the previous
//! segment ended, a turn of radius [`Guidance::turn_radius_m`] toward the waypoint, then the
//! straight line to it (waypoints are flown over). The maneuver index advances at a
//! segment's end; a new plan for the segment being flown takes over at its point closest to
//! the vehicle, so the command does not jump.

use std::collections::BTreeMap;

use rop_planner::trajectory::{Sample, Trajectory};
use serde_json::json;

use super::{Ctx, ProcArgs, inputs};
use crate::mission::{Scenario, World};
use crate::msg::{CommandSource, ExtMan0, ExtMan1, GcsCommandKind, PlannedSegment};
use crate::names::{EXTMAN0, EXTMAN1, GCS_COMMANDS, PLANNED_SEGMENT, WORLD_EVENTS};

/// A planned segment ready to fly.
#[derive(Clone)]
pub struct Plan {
    /// Request id.
    pub id: u64,
    /// Segment index.
    pub segment: u32,
    /// Samples.
    pub traj: Trajectory,
    /// Heading rate per sample, rad/s.
    pub heading_rate: Vec<f64>,
}

impl Plan {
    /// From the bus form.
    pub fn from_msg(p: &PlannedSegment) -> Option<Self> {
        let pts = p.points();
        if p.valid != 1 || pts.len() < 2 {
            return None;
        }
        let samples = pts
            .iter()
            .map(|q| {
                let (s, c) = q.heading_rad.sin_cos();
                Sample {
                    t_s: q.t_s,
                    north_m: q.north_m,
                    east_m: q.east_m,
                    altitude_m: q.alt_m,
                    heading_rad: q.heading_rad,
                    speed_mps: q.speed_mps.hypot(q.climb_mps),
                    north_rate_mps: q.speed_mps * c,
                    east_rate_mps: q.speed_mps * s,
                    altitude_rate_mps: q.climb_mps,
                }
            })
            .collect();
        Some(Self {
            id: p.request_id,
            segment: p.segment,
            traj: Trajectory { samples },
            heading_rate: pts.iter().map(|q| q.heading_rate_radps).collect(),
        })
    }

    fn duration(&self) -> f64 {
        self.traj.samples.last().map(|s| s.t_s).unwrap_or(0.0)
    }

    /// Time along the plan of its point closest to (n, e).
    pub fn closest_time(&self, n: f64, e: f64) -> f64 {
        let d2 = |s: &Sample| (s.north_m - n).powi(2) + (s.east_m - e).powi(2);
        let (i, _) = self
            .traj
            .samples
            .iter()
            .enumerate()
            .fold((0, f64::INFINITY), |(bi, bd), (i, s)| {
                if d2(s) < bd { (i, d2(s)) } else { (bi, bd) }
            });
        let lo = self.traj.samples[i.saturating_sub(1)].t_s;
        let hi = self.traj.samples[(i + 1).min(self.traj.samples.len() - 1)].t_s;
        let mut best = (self.traj.samples[i].t_s, f64::INFINITY);
        for j in 0..=100 {
            let t = lo + (hi - lo) * j as f64 / 100.0;
            if let Some(s) = self.traj.eval(t) {
                let d = d2(&s);
                if d < best.1 {
                    best = (t, d);
                }
            }
        }
        best.0
    }

    fn heading_rate_at(&self, t: f64) -> f64 {
        let s = &self.traj.samples;
        let i = s.partition_point(|x| x.t_s <= t).clamp(1, s.len() - 1);
        let (a, b) = (&s[i - 1], &s[i]);
        let w = ((t - a.t_s) / (b.t_s - a.t_s).max(1e-9)).clamp(0.0, 1.0);
        self.heading_rate[i - 1] * (1.0 - w) + self.heading_rate[i] * w
    }
}

/// A waypoint-guidance leg: turn from the entry state toward the waypoint, then straight.
#[derive(Clone, Copy, Debug)]
pub struct Leg {
    /// Turn centre (n, e), or `None` when no turn is needed.
    centre: Option<(f64, f64)>,
    /// +1 right turn, −1 left.
    dir: f64,
    /// Radius, m.
    radius: f64,
    /// Angle from the centre to the entry point, rad (atan2(e, n)).
    a0: f64,
    /// Turn angle, rad (≥ 0).
    sweep: f64,
    /// Start of the straight part.
    p: (f64, f64),
    /// The waypoint.
    b: (f64, f64),
}

/// What a leg commands at a point.
#[derive(Clone, Copy, Debug)]
pub struct LegCommand {
    /// Point on the leg, (n, e).
    pub pos: (f64, f64),
    /// Unit direction of flight.
    pub dir: (f64, f64),
    /// Heading rate, rad/s (at speed `v`).
    pub heading_rate: f64,
    /// Distance still to go to the waypoint along the straight part (≤ 0: reached).
    pub to_go: f64,
}

impl Leg {
    /// The leg from `entry` (position, heading) to waypoint `b` with turn radius `r`.
    pub fn new(entry: (f64, f64), heading: f64, b: (f64, f64), r: f64) -> Self {
        let (sh, ch) = heading.sin_cos();
        let (dn, de) = (b.0 - entry.0, b.1 - entry.1);
        // Cross product heading × to-waypoint: > 0 means the waypoint is to the right.
        let cross = ch * de - sh * dn;
        let along = ch * dn + sh * de;
        let dir = if cross >= 0.0 { 1.0 } else { -1.0 };
        // Right-hand normal of the heading is (−sin, cos) in (n, e).
        let c = (entry.0 - dir * sh * r, entry.1 + dir * ch * r);
        let dist_c = (b.0 - c.0).hypot(b.1 - c.1);
        let angle_off = cross.atan2(along).abs();
        if angle_off < 1e-3 || dist_c <= r * 1.0001 {
            return Self {
                centre: None,
                dir,
                radius: r,
                a0: 0.0,
                sweep: 0.0,
                p: entry,
                b,
            };
        }
        // Tangent point from the circle to b.
        let a_cb = (b.1 - c.1).atan2(b.0 - c.0);
        let beta = (r / dist_c).acos();
        let a_t = a_cb - dir * beta;
        let a0 = (entry.1 - c.1).atan2(entry.0 - c.0);
        let mut sweep = dir * (a_t - a0);
        sweep = sweep.rem_euclid(std::f64::consts::TAU);
        let p = (c.0 + r * a_t.cos(), c.1 + r * a_t.sin());
        Self {
            centre: Some(c),
            dir,
            radius: r,
            a0,
            sweep,
            p,
            b,
        }
    }

    /// The command for a vehicle at (n, e).
    pub fn command(&self, n: f64, e: f64, v: f64) -> LegCommand {
        let (ln, le) = (self.b.0 - self.p.0, self.b.1 - self.p.1);
        let len = ln.hypot(le).max(1e-9);
        let u = (ln / len, le / len);
        if let Some(c) = self.centre {
            let a = (e - c.1).atan2(n - c.0);
            let progress = (self.dir * (a - self.a0)).rem_euclid(std::f64::consts::TAU);
            // Still on the arc (allow a little wrap before the start).
            if progress < self.sweep || progress > std::f64::consts::TAU - 0.5 {
                let pos = (c.0 + self.radius * a.cos(), c.1 + self.radius * a.sin());
                // Tangent direction: rotate the radius vector by +90° (right turn) or −90°.
                let dir = (-self.dir * a.sin(), self.dir * a.cos());
                let rest = if progress > self.sweep {
                    self.sweep
                } else {
                    self.sweep - progress
                };
                return LegCommand {
                    pos,
                    dir,
                    heading_rate: self.dir * v / self.radius,
                    to_go: len + rest * self.radius,
                };
            }
        }
        let s = (n - self.p.0) * u.0 + (e - self.p.1) * u.1;
        let sc = s.clamp(0.0, len);
        LegCommand {
            pos: (self.p.0 + sc * u.0, self.p.1 + sc * u.1),
            dir: u,
            heading_rate: 0.0,
            to_go: len - s,
        }
    }

    /// Heading at the waypoint, rad.
    pub fn final_heading(&self) -> f64 {
        (self.b.1 - self.p.1).atan2(self.b.0 - self.p.0)
    }
}

/// Waypoint guidance settings.
pub struct Guidance {
    /// Turn radius of the legs, m.
    pub turn_radius_m: f64,
}

impl Guidance {
    /// The radius for an airspeed at a nominal bank of 20° (the autopilot's limit is higher).
    pub fn for_speed(v: f64) -> Self {
        Self {
            turn_radius_m: v * v / (9.80665 * 20f64.to_radians().tan()),
        }
    }
}

enum Active {
    Plan { plan: Plan, t0: f64 },
    Leg(Leg),
    Done { heading: f64 },
}

/// The interpolator's state machine (pure: fed samples, returns commands).
pub struct Interp {
    scenario_waypoints: Vec<(f64, f64, f64)>,
    airspeed: f64,
    guidance: Guidance,
    /// Latest valid plan per segment received from the planner.
    received: BTreeMap<u32, Plan>,
    /// Plans handed over by `trajUpload` (or automatically after `trajGo`).
    uploaded: BTreeMap<u32, Plan>,
    go: bool,
    segment: u32,
    active: Active,
    /// Commands sent, by source.
    pub counts: [u64; 4],
}

impl Interp {
    /// Starts on segment 0 (the approach to waypoint 0) from the vehicle's start.
    pub fn new(sc: &Scenario) -> Self {
        let v = &sc.file.vehicle;
        let guidance = Guidance::for_speed(v.airspeed_mps);
        let wps: Vec<_> = sc
            .file
            .waypoints
            .iter()
            .map(|w| (w.north_m, w.east_m, w.agl_m))
            .collect();
        let leg = Leg::new(
            (v.start_north_m, v.start_east_m),
            v.start_heading_deg.to_radians(),
            (wps[0].0, wps[0].1),
            guidance.turn_radius_m,
        );
        Self {
            scenario_waypoints: wps,
            airspeed: v.airspeed_mps,
            guidance,
            received: BTreeMap::new(),
            uploaded: BTreeMap::new(),
            go: false,
            segment: 0,
            active: Active::Leg(leg),
            counts: [0; 4],
        }
    }

    /// A plan arrived from the planner.
    pub fn on_plan(&mut self, p: &PlannedSegment, now: f64, pos: (f64, f64)) {
        let Some(plan) = Plan::from_msg(p) else {
            return;
        };
        let seg = plan.segment;
        self.received.insert(seg, plan.clone());
        if self.go {
            // After trajGo, on-line replans are taken as they come.
            self.uploaded.insert(seg, plan);
            if seg == self.segment {
                self.activate_current(now, pos);
            }
        }
    }

    /// `trajUpload`.
    pub fn upload(&mut self) {
        for (k, p) in &self.received {
            self.uploaded.insert(*k, p.clone());
        }
    }

    /// `trajGo`.
    pub fn go(&mut self, now: f64, pos: (f64, f64)) {
        self.go = true;
        if self.uploaded.contains_key(&self.segment) {
            self.activate_current(now, pos);
        }
    }

    fn activate_current(&mut self, now: f64, pos: (f64, f64)) {
        if let Some(plan) = self.uploaded.get(&self.segment) {
            let tau = plan.closest_time(pos.0, pos.1);
            self.active = Active::Plan {
                plan: plan.clone(),
                t0: now - tau,
            };
        }
    }

    fn n_segments(&self) -> u32 {
        self.scenario_waypoints.len() as u32
    }

    /// Moves to the next segment from an end state (position, heading).
    fn advance(&mut self, now: f64, end: (f64, f64), heading: f64) {
        self.segment += 1;
        if self.segment >= self.n_segments() {
            self.active = Active::Done { heading };
            return;
        }
        if self.go && self.uploaded.contains_key(&self.segment) {
            self.activate_current(now, end);
            return;
        }
        let w = self.scenario_waypoints[self.segment as usize];
        self.active = Active::Leg(Leg::new(
            end,
            heading,
            (w.0, w.1),
            self.guidance.turn_radius_m,
        ));
    }

    /// Whether the mission is complete.
    pub fn complete(&self) -> bool {
        matches!(self.active, Active::Done { .. })
    }

    /// The command for a vehicle state.
    pub fn command(&mut self, s: &ExtMan0, world: &World) -> ExtMan1 {
        let now = s.time_s;
        let (n, e) = (s.pos_ned_m[0], s.pos_ned_m[1]);
        let v = self.airspeed;
        for _ in 0..4 {
            let next = match &self.active {
                Active::Plan { plan, t0 } if now - t0 >= plan.duration() => {
                    let last = plan.traj.samples[plan.traj.samples.len() - 1];
                    Some((
                        (last.north_m, last.east_m),
                        last.east_rate_mps.atan2(last.north_rate_mps),
                    ))
                }
                Active::Leg(leg) if leg.command(n, e, v).to_go <= 0.0 => {
                    Some((leg.b, leg.final_heading()))
                }
                _ => None,
            };
            match next {
                Some((end, heading)) => self.advance(now, end, heading),
                None => break,
            }
        }
        let maneuver = self.segment;
        let wp_agl =
            self.scenario_waypoints[(maneuver as usize).min(self.scenario_waypoints.len() - 1)].2;
        let mut m = ExtMan1 {
            time_s: now,
            airspeed_mps: v,
            maneuver,
            valid: 1,
            agl_m: wp_agl,
            ..Default::default()
        };
        match &self.active {
            Active::Plan { plan, t0 } => {
                let tau = now - t0;
                let q = plan.traj.eval(tau).unwrap_or_default();
                m.pos_ned_m = [q.north_m, q.east_m, -q.altitude_m];
                m.vel_ned_mps = [q.north_rate_mps, q.east_rate_mps, -q.altitude_rate_mps];
                m.heading_rad = q.east_rate_mps.atan2(q.north_rate_mps);
                m.heading_rate_radps = plan.heading_rate_at(tau);
                let w = m.heading_rate_radps;
                m.acc_ned_mps2 = [-w * q.east_rate_mps, w * q.north_rate_mps, 0.0];
                m.alt_m = q.altitude_m;
                m.segment_time_s = tau;
                m.source = CommandSource::Planner as u32;
                m.plan_id = plan.id;
                self.counts[1] += 1;
            }
            Active::Leg(leg) => {
                let c = leg.command(n, e, v);
                let ts = world.sample(c.pos.0, c.pos.1);
                let slope = ts.fx * c.dir.0 + ts.fy * c.dir.1;
                let alt = ts.f + wp_agl;
                m.pos_ned_m = [c.pos.0, c.pos.1, -alt];
                m.vel_ned_mps = [c.dir.0 * v, c.dir.1 * v, -slope * v];
                m.heading_rad = c.dir.1.atan2(c.dir.0);
                m.heading_rate_radps = c.heading_rate;
                m.acc_ned_mps2 = [
                    -c.heading_rate * c.dir.1 * v,
                    c.heading_rate * c.dir.0 * v,
                    0.0,
                ];
                m.alt_m = alt;
                m.source = CommandSource::Waypoint as u32;
                self.counts[2] += 1;
            }
            Active::Done { heading, .. } => {
                let ts = world.sample(n, e);
                m.heading_rad = *heading;
                m.alt_m = ts.f + wp_agl;
                m.pos_ned_m = [n, e, -m.alt_m];
                m.source = CommandSource::Hold as u32;
                self.counts[3] += 1;
            }
        }
        m
    }
}

/// Runs `rop interp`.
pub fn run(args: ProcArgs) -> anyhow::Result<()> {
    let mut ctx = Ctx::new("interp", args)?;
    let terrain = std::mem::replace(
        &mut ctx.scenario.terrain,
        crate::mission::BaseTerrain::none(),
    );
    let mut world = World::new(terrain);
    let mut interp = Interp::new(&ctx.scenario);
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
    while let Some(tick) = ticker.next(&ctx.shutdown)? {
        inputs(&mut events, &tick, realtime, &mut es)?;
        for (_, ev) in &es {
            world.apply(ev);
        }
        inputs(&mut cmds, &tick, realtime, &mut cs)?;
        for (_, c) in &cs {
            match GcsCommandKind::from_u32(c.kind) {
                Some(GcsCommandKind::TrajUpload) => interp.upload(),
                Some(GcsCommandKind::TrajGo) => interp.go(last_time, last_pos),
                _ => {}
            }
        }
        inputs(&mut plans, &tick, realtime, &mut ps)?;
        for (_, p) in &ps {
            interp.on_plan(p, last_time, last_pos);
        }
        inputs(&mut states, &tick, realtime, &mut ss)?;
        for (_, s) in &ss {
            let m = interp.command(s, &world);
            out.send(tick.stamp(), &m)?;
            last_pos = (s.pos_ned_m[0], s.pos_ned_m[1]);
            last_time = s.time_s;
        }
        ctx.jitter.delay();
        ticker.done()?;
    }
    ctx.report(&json!({
        "commands_planner": interp.counts[1],
        "commands_waypoint": interp.counts[2],
        "commands_hold": interp.counts[3],
        "final_segment": interp.segment,
        "complete": interp.complete(),
        "deadline_misses": ticker.deadline_misses(),
        "messages_lost": states.lost() + plans.lost() + cmds.lost() + events.lost(),
    }))
}
