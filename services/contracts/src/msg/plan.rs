//! Messages of the planner and the mission: planned segments, replan requests, waypoints.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// Most trajectory points one [`PlannedSegment`] carries (0.1 s spacing covers 51 s).
pub const MAX_TRAJ_POINTS: usize = 512;
/// Most waypoints in one [`Mission`].
pub const MAX_WAYPOINTS: usize = 64;

/// One sample of a planned trajectory.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.TrajPoint.v1")]
pub struct TrajPoint {
    /// Time from the segment's start, s.
    pub t_s: f64,
    /// North, m.
    pub north_m: f64,
    /// East, m.
    pub east_m: f64,
    /// Altitude above mean sea level (terrain + clearance), m.
    pub alt_m: f64,
    /// Heading (course), rad.
    pub heading_rad: f64,
    /// Heading rate, rad/s.
    pub heading_rate_radps: f64,
    /// Ground speed, m/s.
    pub speed_mps: f64,
    /// Climb rate (positive up), m/s.
    pub climb_mps: f64,
}

/// A whole planned segment in one sample.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.PlannedSegment.v1")]
pub struct PlannedSegment {
    /// Request id this answers (see [`ReplanRequest::request_id`]).
    pub request_id: u64,
    /// Mission segment index.
    pub segment: u32,
    /// 1 if the plan is valid (solved, meets the target, necessary conditions hold).
    pub valid: u32,
    /// Number of points used in `points`.
    pub n_points: u32,
    /// Formulation code used (planner-defined).
    pub formulation: u32,
    /// Optimal cost in the scenario's unit.
    pub cost: f64,
    /// Final time of the segment, s.
    pub tf_s: f64,
    /// Miss distance at the end, m.
    pub miss_m: f64,
    /// Wall time the solve took, ms, in real-time runs (information only, never used for
    /// control); 0 in lockstep, where wall time must not enter the record.
    pub solve_wall_ms: f64,
    /// Trajectory samples; only the first `n_points` are meaningful.
    #[serde(with = "BigArray")]
    pub points: [TrajPoint; MAX_TRAJ_POINTS],
}

impl Default for PlannedSegment {
    fn default() -> Self {
        bytemuck::Zeroable::zeroed()
    }
}

impl PlannedSegment {
    /// The meaningful points. [`Message::check`](super::Message::check) refuses an
    /// `n_points` above [`MAX_TRAJ_POINTS`]; on a sample that was not checked the slice
    /// stops at the array's end rather than panicking.
    pub fn points(&self) -> &[TrajPoint] {
        let n = (self.n_points as usize).min(MAX_TRAJ_POINTS);
        &self.points[..n]
    }
}

/// A request to replan one segment.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.ReplanRequest.v1")]
pub struct ReplanRequest {
    /// Unique id, echoed by the answer.
    pub request_id: u64,
    /// Segment to replan.
    pub segment: u32,
    /// Why: 0 operator, 1 world change, 2 startup.
    pub reason: u32,
}

/// One mission waypoint.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.Waypoint.v1")]
pub struct Waypoint {
    /// North, m.
    pub north_m: f64,
    /// East, m.
    pub east_m: f64,
    /// Height above the terrain, m.
    pub agl_m: f64,
    /// Airspeed, m/s.
    pub speed_mps: f64,
    /// Waypoint type (mission-defined code).
    pub kind: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// The mission: an ordered waypoint list (segment i goes from waypoint i to i+1).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.Mission.v1")]
pub struct Mission {
    /// Revision, increases with every upload.
    pub revision: u64,
    /// Number of waypoints used.
    pub n_waypoints: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Waypoints; only the first `n_waypoints` are meaningful.
    #[serde(with = "BigArray")]
    pub waypoints: [Waypoint; MAX_WAYPOINTS],
}

impl Default for Mission {
    fn default() -> Self {
        bytemuck::Zeroable::zeroed()
    }
}

use super::Defect;
use super::check::{count, finite, finite_fields, finite_or_unknown, flag};

impl TrajPoint {
    fn check_fields(&self) -> Result<(), Defect> {
        finite_fields!(self; t_s, north_m, east_m, alt_m, heading_rad, heading_rate_radps,
            speed_mps, climb_mps);
        Ok(())
    }
}

impl PlannedSegment {
    /// `valid` 0 or 1, `n_points` at most [`MAX_TRAJ_POINTS`]. A valid segment has at
    /// least 2 points, every float of them and of its cost, time, miss and solve time
    /// finite, and strictly increasing times (the interpolator divides by their steps).
    /// An invalid one (a failed solve) may carry NaN there, "not known", never infinity.
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        flag("valid", self.valid)?;
        count("n_points", u64::from(self.n_points), MAX_TRAJ_POINTS)?;
        let scalars = [
            ("cost", self.cost),
            ("tf_s", self.tf_s),
            ("miss_m", self.miss_m),
            ("solve_wall_ms", self.solve_wall_ms),
        ];
        if self.valid == 0 {
            return scalars
                .iter()
                .try_for_each(|(f, v)| finite_or_unknown(f, *v));
        }
        scalars.iter().try_for_each(|(f, v)| finite(f, *v))?;
        let pts = self.points();
        if pts.len() < 2 {
            return Err(Defect::new(
                "n_points",
                self.n_points,
                "a valid segment needs at least 2 points",
            ));
        }
        let mut last = f64::NEG_INFINITY;
        for (i, p) in pts.iter().enumerate() {
            p.check_fields().map_err(|d| d.within("points", i))?;
            if p.t_s <= last {
                return Err(Defect::new(
                    format_args!("points[{i}].t_s"),
                    p.t_s,
                    format_args!("not after the point before ({last})"),
                ));
            }
            last = p.t_s;
        }
        Ok(())
    }
}

impl ReplanRequest {
    /// `reason` is 0, 1 or 2.
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        if self.reason <= 2 {
            Ok(())
        } else {
            Err(Defect::new(
                "reason",
                self.reason,
                "no such code (0, 1 or 2)",
            ))
        }
    }
}

impl Waypoint {
    fn check_fields(&self) -> Result<(), Defect> {
        finite_fields!(self; north_m, east_m, agl_m, speed_mps);
        Ok(())
    }
}

impl Mission {
    /// `n_waypoints` at most [`MAX_WAYPOINTS`], and every float of those finite.
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        count("n_waypoints", u64::from(self.n_waypoints), MAX_WAYPOINTS)?;
        self.waypoints[..self.n_waypoints as usize]
            .iter()
            .enumerate()
            .try_for_each(|(i, w)| w.check_fields().map_err(|d| d.within("waypoints", i)))
    }
}
