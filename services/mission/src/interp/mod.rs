//! The trajectory interpolator's algorithm (the report's `updateOnboard2` / `ropTraj`), as a
//! pure state machine with its own types: fed vehicle states, plans and the ground's
//! `trajUpload` / `trajGo`, it returns a setpoint for each state. The `rop interp` process
//! is the adapter from the bus to it.
//!
//! Each state gets a setpoint for the same time: along the uploaded, valid planned segment
//! at the segment's own elapsed time, or else by waypoint guidance. Waypoint guidance flies
//! a path that is itself flyable: from where and how the previous segment ended, a turn of
//! radius [`Guidance::turn_radius_m`] toward the waypoint, then the straight line to it
//! (waypoints are flown over). The maneuver index advances at a segment's end; a new plan
//! for the segment being flown takes over at its point closest to the vehicle, so the
//! setpoint does not jump.

mod leg;
mod plan;

use std::collections::BTreeMap;

pub use leg::{Guidance, Leg, LegCommand};
pub use plan::{Plan, PlanPoint};

use crate::{Scenario, World};

/// Where a setpoint comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// Interpolated along a planned segment.
    Planner,
    /// Waypoint guidance (no plan for the segment).
    Waypoint,
    /// Hold: the mission is complete.
    Hold,
}

/// What the interpolator needs of the vehicle's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleState {
    /// Time of the state, s.
    pub time_s: f64,
    /// North, m.
    pub north_m: f64,
    /// East, m.
    pub east_m: f64,
}

/// A trajectory setpoint (the content of an `extman1`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// Time it is for, s (the state's).
    pub time_s: f64,
    /// Position north, east, down, m.
    pub pos_ned_m: [f64; 3],
    /// Velocity north, east, down, m/s.
    pub vel_ned_mps: [f64; 3],
    /// Acceleration north, east, down, m/s².
    pub acc_ned_mps2: [f64; 3],
    /// Heading (course over ground), rad.
    pub heading_rad: f64,
    /// Heading rate, rad/s.
    pub heading_rate_radps: f64,
    /// Altitude above mean sea level, m.
    pub alt_m: f64,
    /// Height above terrain of the segment's waypoint, m.
    pub agl_m: f64,
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
    /// Time along the planned segment, s (0 when not following one).
    pub segment_time_s: f64,
    /// Mission segment index.
    pub maneuver: u32,
    /// Where it comes from.
    pub source: Source,
    /// Request id of the plan followed (0 if none).
    pub plan_id: u64,
}

/// Setpoints given, by source.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Along a plan.
    pub planner: u64,
    /// By waypoint guidance.
    pub waypoint: u64,
    /// Holding.
    pub hold: u64,
}

/// The mission the interpolator flies.
#[derive(Clone, Debug, PartialEq)]
pub struct Mission {
    /// Waypoints: north, east, height above terrain, m. At least one.
    pub waypoints: Vec<(f64, f64, f64)>,
    /// Commanded airspeed, m/s.
    pub airspeed_mps: f64,
    /// Start position (north, east), m.
    pub start_m: (f64, f64),
    /// Start heading, rad.
    pub start_heading_rad: f64,
}

impl Mission {
    /// A scenario's mission.
    pub fn of(sc: &Scenario) -> Self {
        let v = &sc.file.vehicle;
        Self {
            waypoints: sc
                .file
                .waypoints
                .iter()
                .map(|w| (w.north_m, w.east_m, w.agl_m))
                .collect(),
            airspeed_mps: v.airspeed_mps,
            start_m: (v.start_north_m, v.start_east_m),
            start_heading_rad: v.start_heading_deg.to_radians(),
        }
    }
}

enum Active {
    Plan { plan: Plan, t0: f64 },
    Leg(Leg),
    Done { heading: f64 },
}

/// The interpolator's state machine.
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
    counts: Counts,
}

/// Why a mission cannot be flown.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MissionError {
    /// No waypoint.
    #[error("the mission has no waypoint")]
    NoWaypoint,
    /// A value that is not finite or out of range.
    #[error("mission value {0} is {1}: it must be finite (and the airspeed positive)")]
    BadValue(&'static str, f64),
}

impl Interp {
    /// Starts on segment 0 (the approach to waypoint 0) from the mission's start.
    pub fn new(m: Mission) -> Result<Self, MissionError> {
        if m.waypoints.is_empty() {
            return Err(MissionError::NoWaypoint);
        }
        if !(m.airspeed_mps.is_finite() && m.airspeed_mps > 0.0) {
            return Err(MissionError::BadValue("airspeed_mps", m.airspeed_mps));
        }
        for (name, x) in [
            ("start north", m.start_m.0),
            ("start east", m.start_m.1),
            ("start heading", m.start_heading_rad),
        ] {
            if !x.is_finite() {
                return Err(MissionError::BadValue(name, x));
            }
        }
        for w in &m.waypoints {
            for x in [w.0, w.1, w.2] {
                if !x.is_finite() {
                    return Err(MissionError::BadValue("waypoint", x));
                }
            }
        }
        let mut me = Self {
            scenario_waypoints: m.waypoints,
            airspeed: m.airspeed_mps,
            guidance: Guidance::for_speed(m.airspeed_mps),
            received: BTreeMap::new(),
            uploaded: BTreeMap::new(),
            go: false,
            segment: 0,
            active: Active::Done { heading: 0.0 },
            counts: Counts::default(),
        };
        me.active = Active::Leg(me.leg(0, m.start_m, m.start_heading_rad));
        Ok(me)
    }

    /// Setpoints given so far, by source.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// The segment being flown.
    pub fn segment(&self) -> u32 {
        self.segment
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

    /// A plan arrived from the planner (`now`, `pos`, `heading`: the vehicle's last state).
    pub fn on_plan(&mut self, plan: Plan, now: f64, pos: (f64, f64), heading: f64) {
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

    /// The setpoint for a vehicle state.
    pub fn command(&mut self, s: &VehicleState, world: &World) -> Setpoint {
        let now = s.time_s;
        let (n, e) = (s.north_m, s.east_m);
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
                Active::Leg(leg) if leg.done() => Some((leg.waypoint(), leg.final_heading())),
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
        let mut m = Setpoint {
            time_s: now,
            pos_ned_m: [0.0; 3],
            vel_ned_mps: [0.0; 3],
            acc_ned_mps2: [0.0; 3],
            heading_rad: 0.0,
            heading_rate_radps: 0.0,
            alt_m: 0.0,
            agl_m: wp_agl,
            airspeed_mps: v,
            segment_time_s: 0.0,
            maneuver,
            source: Source::Hold,
            plan_id: 0,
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
                m.source = Source::Planner;
                m.plan_id = plan.id;
                self.counts.planner += 1;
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
                m.source = Source::Waypoint;
                self.counts.waypoint += 1;
            }
            Active::Done { heading, .. } => {
                let ts = world.sample(n, e);
                m.heading_rad = *heading;
                m.alt_m = ts.f + wp_agl;
                m.pos_ned_m = [n, e, -m.alt_m];
                m.source = Source::Hold;
                self.counts.hold += 1;
            }
        }
        m
    }
}

#[cfg(test)]
mod tests;
