//! A planned segment ready to fly: its samples, evaluated at any time along it.

use rop_planner::trajectory::{Sample, Trajectory};

/// One point of a planned segment, as the planner sends it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlanPoint {
    /// Time from the segment's start, s.
    pub t_s: f64,
    /// North, m.
    pub north_m: f64,
    /// East, m.
    pub east_m: f64,
    /// Altitude above mean sea level, m.
    pub alt_m: f64,
    /// Heading, rad.
    pub heading_rad: f64,
    /// Horizontal speed, m/s.
    pub speed_mps: f64,
    /// Climb rate, m/s.
    pub climb_mps: f64,
    /// Heading rate, rad/s.
    pub heading_rate_radps: f64,
}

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
    /// A plan from its points (in time order); `None` with fewer than two.
    pub fn new(id: u64, segment: u32, points: &[PlanPoint]) -> Option<Self> {
        if points.len() < 2 {
            return None;
        }
        let samples = points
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
            id,
            segment,
            traj: Trajectory { samples },
            heading_rate: points.iter().map(|q| q.heading_rate_radps).collect(),
        })
    }

    /// Duration, s.
    pub fn duration(&self) -> f64 {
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

    /// Heading rate at time `t` along the plan, rad/s.
    pub fn heading_rate_at(&self, t: f64) -> f64 {
        let s = &self.traj.samples;
        let i = s.partition_point(|x| x.t_s <= t).clamp(1, s.len() - 1);
        let (a, b) = (&s[i - 1], &s[i]);
        let w = ((t - a.t_s) / (b.t_s - a.t_s).max(1e-9)).clamp(0.0, 1.0);
        self.heading_rate[i - 1] * (1.0 - w) + self.heading_rate[i] * w
    }
}
