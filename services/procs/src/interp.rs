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
use rop_contracts::msg::{CommandSource, ExtMan0, ExtMan1, GcsCommandKind, PlannedSegment};
use rop_contracts::names::{EXTMAN0, EXTMAN1, GCS_COMMANDS, PLANNED_SEGMENT, WORLD_EVENTS};
use rop_mission::{Scenario, World};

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
        let (i, _) =
            self.traj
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

/// A waypoint-guidance leg: the shortest turn–straight–turn (Dubins CSC) path of radius `r`
/// from an entry state to the waypoint, arriving with the heading the next segment starts
/// with, so that every hand-over is flyable.
#[derive(Clone, Copy, Debug)]
pub struct Leg {
    /// Parts: arc, straight, arc.
    arcs: [Arc; 2],
    /// Straight part from `s0` to `s1`.
    s0: (f64, f64),
    s1: (f64, f64),
    /// Part being flown: 0 first arc, 1 straight, 2 last arc, 3 done.
    phase: usize,
    /// The waypoint.
    b: (f64, f64),
    /// Heading at the waypoint, rad.
    final_heading: f64,
    /// Turn radius, m.
    radius: f64,
}

/// One turn of a leg.
#[derive(Clone, Copy, Debug)]
struct Arc {
    c: (f64, f64),
    /// +1 right (heading increasing), −1 left.
    dir: f64,
    /// Angle from the centre to the arc's start, rad (atan2(e, n)).
    a0: f64,
    /// Turn angle, rad (≥ 0).
    sweep: f64,
}

/// What a leg commands at a point.
#[derive(Clone, Copy, Debug)]
pub struct LegCommand {
    /// Point on the leg, (n, e).
    pub pos: (f64, f64),
    /// Unit direction of flight.
    pub dir: (f64, f64),
    /// Heading rate, rad/s (at the speed given).
    pub heading_rate: f64,
}

fn rn(psi: f64) -> (f64, f64) {
    (-psi.sin(), psi.cos())
}

impl Leg {
    /// The shortest CSC path from (`entry`, `heading`) to (`b`, `final_heading`).
    pub fn new(entry: (f64, f64), heading: f64, b: (f64, f64), final_heading: f64, r: f64) -> Self {
        use std::f64::consts::TAU;
        let mut best: Option<(f64, Leg)> = None;
        for (d0, d1) in [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)] {
            let n0 = rn(heading);
            let n1 = rn(final_heading);
            let c0 = (entry.0 + d0 * r * n0.0, entry.1 + d0 * r * n0.1);
            let c1 = (b.0 + d1 * r * n1.0, b.1 + d1 * r * n1.1);
            let v = (c1.0 - c0.0, c1.1 - c0.1);
            let dist = v.0.hypot(v.1);
            let phi = v.1.atan2(v.0);
            let psi_s = if d0 == d1 {
                phi
            } else {
                if dist < 2.0 * r {
                    continue;
                }
                // Inner tangent: the perpendicular part of c1 − c0 is ∓2r.
                phi + d0 * (2.0 * r / dist).asin()
            };
            let ns = rn(psi_s);
            let s0 = (c0.0 - d0 * r * ns.0, c0.1 - d0 * r * ns.1);
            let s1 = (c1.0 - d1 * r * ns.0, c1.1 - d1 * r * ns.1);
            let sweep0 = (d0 * (psi_s - heading)).rem_euclid(TAU);
            let sweep1 = (d1 * (final_heading - psi_s)).rem_euclid(TAU);
            let straight = (s1.0 - s0.0).hypot(s1.1 - s0.1);
            let len = r * (sweep0 + sweep1) + straight;
            let leg = Leg {
                arcs: [
                    Arc {
                        c: c0,
                        dir: d0,
                        a0: (entry.1 - c0.1).atan2(entry.0 - c0.0),
                        sweep: sweep0,
                    },
                    Arc {
                        c: c1,
                        dir: d1,
                        a0: (s1.1 - c1.1).atan2(s1.0 - c1.0),
                        sweep: sweep1,
                    },
                ],
                s0,
                s1,
                phase: 0,
                b,
                final_heading,
                radius: r,
            };
            if best.as_ref().is_none_or(|(l, _)| len < *l) {
                best = Some((len, leg));
            }
        }
        // RSR always exists, so `best` is set; the fallback is a plain line.
        best.map(|(_, l)| l).unwrap_or(Leg {
            arcs: [Arc {
                c: entry,
                dir: 1.0,
                a0: 0.0,
                sweep: 0.0,
            }; 2],
            s0: entry,
            s1: b,
            phase: 1,
            b,
            final_heading,
            radius: r,
        })
    }

    fn arc_progress(a: &Arc, n: f64, e: f64) -> f64 {
        let ang = (e - a.c.1).atan2(n - a.c.0);
        let p = (a.dir * (ang - a.a0)).rem_euclid(std::f64::consts::TAU);
        // A little before the start counts as the start.
        if p > std::f64::consts::TAU - 0.3 {
            0.0
        } else {
            p
        }
    }

    /// Advances the part being flown for a vehicle at (n, e); true when the leg is done.
    pub fn update(&mut self, n: f64, e: f64) -> bool {
        loop {
            let done_part = match self.phase {
                0 | 2 => {
                    let a = &self.arcs[self.phase / 2];
                    a.sweep < 1e-3 || Self::arc_progress(a, n, e) >= a.sweep
                }
                1 => {
                    let (dn, de) = (self.s1.0 - self.s0.0, self.s1.1 - self.s0.1);
                    let l = dn.hypot(de);
                    l < 1e-6 || ((n - self.s0.0) * dn + (e - self.s0.1) * de) / l >= l
                }
                _ => return true,
            };
            if !done_part {
                return false;
            }
            self.phase += 1;
        }
    }

    /// The command for a vehicle at (n, e) flying at `v`.
    pub fn command(&self, n: f64, e: f64, v: f64) -> LegCommand {
        match self.phase {
            0 | 2 => {
                let a = &self.arcs[self.phase / 2];
                let ang = (e - a.c.1).atan2(n - a.c.0);
                let r = self.radius;
                LegCommand {
                    pos: (a.c.0 + r * ang.cos(), a.c.1 + r * ang.sin()),
                    dir: (-a.dir * ang.sin(), a.dir * ang.cos()),
                    heading_rate: a.dir * v / r,
                }
            }
            1 => {
                let (dn, de) = (self.s1.0 - self.s0.0, self.s1.1 - self.s0.1);
                let l = dn.hypot(de).max(1e-9);
                let u = (dn / l, de / l);
                let s = ((n - self.s0.0) * u.0 + (e - self.s0.1) * u.1).clamp(0.0, l);
                LegCommand {
                    pos: (self.s0.0 + s * u.0, self.s0.1 + s * u.1),
                    dir: u,
                    heading_rate: 0.0,
                }
            }
            _ => {
                let (s, c) = self.final_heading.sin_cos();
                LegCommand {
                    pos: self.b,
                    dir: (c, s),
                    heading_rate: 0.0,
                }
            }
        }
    }

    /// Heading at the waypoint, rad.
    pub fn final_heading(&self) -> f64 {
        self.final_heading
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
        let mut me = Self {
            scenario_waypoints: wps,
            airspeed: v.airspeed_mps,
            guidance,
            received: BTreeMap::new(),
            uploaded: BTreeMap::new(),
            go: false,
            segment: 0,
            active: Active::Done { heading: 0.0 },
            counts: [0; 4],
        };
        me.active = Active::Leg(me.leg(
            0,
            (v.start_north_m, v.start_east_m),
            v.start_heading_deg.to_radians(),
        ));
        me
    }

    /// Heading segment `n` starts with: its uploaded plan's, or its line's.
    fn start_heading(&self, n: u32) -> Option<f64> {
        if let Some(p) = self.uploaded.get(&n).filter(|_| self.go)
            && let Some(s) = p.traj.samples.first()
        {
            return Some(s.east_rate_mps.atan2(s.north_rate_mps));
        }
        let w = &self.scenario_waypoints;
        let (a, b) = (w.get((n as usize).wrapping_sub(1))?, w.get(n as usize)?);
        Some((b.1 - a.1).atan2(b.0 - a.0))
    }

    /// The guidance leg of segment `n` from an entry state.
    fn leg(&self, n: u32, entry: (f64, f64), heading: f64) -> Leg {
        let w = self.scenario_waypoints[(n as usize).min(self.scenario_waypoints.len() - 1)];
        let b = (w.0, w.1);
        let final_heading = self
            .start_heading(n + 1)
            .unwrap_or_else(|| (b.1 - entry.1).atan2(b.0 - entry.0));
        Leg::new(
            entry,
            heading,
            b,
            final_heading,
            self.guidance.turn_radius_m,
        )
    }

    /// Re-plans the current guidance leg from the vehicle's state (after the next segment's
    /// start heading changed, e.g. a plan for it arrived).
    fn refresh_leg(&mut self, pos: (f64, f64), heading: f64) {
        if matches!(self.active, Active::Leg(_)) {
            self.active = Active::Leg(self.leg(self.segment, pos, heading));
        }
    }

    /// A plan arrived from the planner.
    pub fn on_plan(&mut self, p: &PlannedSegment, now: f64, pos: (f64, f64), heading: f64) {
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
            } else if seg == self.segment + 1 {
                self.refresh_leg(pos, heading);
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
    pub fn go(&mut self, now: f64, pos: (f64, f64), heading: f64) {
        self.go = true;
        if self.uploaded.contains_key(&self.segment) {
            self.activate_current(now, pos);
        } else {
            self.refresh_leg(pos, heading);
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
        self.active = Active::Leg(self.leg(self.segment, end, heading));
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
            if let Active::Leg(leg) = &mut self.active {
                leg.update(n, e);
            }
            let next = match &self.active {
                Active::Plan { plan, t0 } if now - t0 >= plan.duration() => {
                    let last = plan.traj.samples[plan.traj.samples.len() - 1];
                    Some((
                        (last.north_m, last.east_m),
                        last.east_rate_mps.atan2(last.north_rate_mps),
                    ))
                }
                Active::Leg(leg) if leg.phase >= 3 => Some((leg.b, leg.final_heading())),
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
    let terrain = std::mem::replace(&mut ctx.scenario.terrain, rop_mission::BaseTerrain::none());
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
            interp.on_plan(p, last_time, last_pos, last_heading);
        }
        inputs(&mut states, &tick, realtime, &mut ss)?;
        for (_, s) in &ss {
            let m = interp.command(s, &world);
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
            "commands_planner": interp.counts[1],
            "commands_waypoint": interp.counts[2],
            "commands_hold": interp.counts[3],
            "final_segment": interp.segment,
            "complete": interp.complete(),
            "deadline_misses": ticker.deadline_misses(),
        }),
        &[&states, &plans, &cmds, &events],
    )
}
