//! Planned trajectories: samples in time, evaluation at any time (the report's `getTraj`),
//! resampling and smoothing.

/// One trajectory sample. Positions in the local north-east frame, metres; altitude is
/// the terrain height plus the clearance.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Sample {
    /// Time since the segment's start, s.
    pub t_s: f64,
    /// North, m.
    pub north_m: f64,
    /// East, m.
    pub east_m: f64,
    /// Altitude = terrain + clearance, m.
    pub altitude_m: f64,
    /// Horizontal heading of the air-relative velocity, rad from north toward east
    /// (unwrapped: continuous along the trajectory).
    pub heading_rad: f64,
    /// Ground speed including the climb rate, m/s.
    pub speed_mps: f64,
    /// dnorth/dt, m/s.
    pub north_rate_mps: f64,
    /// deast/dt, m/s.
    pub east_rate_mps: f64,
    /// daltitude/dt, m/s.
    pub altitude_rate_mps: f64,
}

/// A time-ordered list of samples.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Trajectory {
    /// Samples, strictly increasing in time.
    pub samples: Vec<Sample>,
}

impl Trajectory {
    /// Duration from the first to the last sample, s.
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        }
    }

    /// Horizontal path length, m.
    #[must_use]
    pub fn length_m(&self) -> f64 {
        self.samples
            .windows(2)
            .map(|w| (w[1].north_m - w[0].north_m).hypot(w[1].east_m - w[0].east_m))
            .sum()
    }

    /// The state at time t: cubic Hermite in position and altitude (with the sampled
    /// rates), linear in heading and speed. Before the first sample or after the last
    /// it holds the end sample. `None` for an empty trajectory.
    #[must_use]
    pub fn eval(&self, t_s: f64) -> Option<Sample> {
        let first = self.samples.first()?;
        let last = self.samples.last()?;
        if t_s <= first.t_s {
            return Some(*first);
        }
        if t_s >= last.t_s {
            return Some(*last);
        }
        let i = self.samples.partition_point(|s| s.t_s <= t_s);
        let (a, b) = (self.samples[i - 1], self.samples[i]);
        let h = b.t_s - a.t_s;
        if h <= 0.0 {
            return Some(a);
        }
        let s = (t_s - a.t_s) / h;
        let y0 = [a.north_m, a.east_m, a.altitude_m];
        let d0 = [a.north_rate_mps, a.east_rate_mps, a.altitude_rate_mps];
        let y1 = [b.north_m, b.east_m, b.altitude_m];
        let d1 = [b.north_rate_mps, b.east_rate_mps, b.altitude_rate_mps];
        let (p, v) = crate::shoot::hermite(&y0, &d0, &y1, &d1, h, s);
        Some(Sample {
            t_s,
            north_m: p[0],
            east_m: p[1],
            altitude_m: p[2],
            heading_rad: a.heading_rad + s * (b.heading_rad - a.heading_rad),
            speed_mps: a.speed_mps + s * (b.speed_mps - a.speed_mps),
            north_rate_mps: v[0],
            east_rate_mps: v[1],
            altitude_rate_mps: v[2],
        })
    }

    /// Samples every `dt_s` from the start, plus the final point. A non-positive or
    /// non-finite step gives a copy.
    #[must_use]
    pub fn resample(&self, dt_s: f64) -> Trajectory {
        let (Some(first), Some(last)) = (self.samples.first(), self.samples.last()) else {
            return Trajectory::default();
        };
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return self.clone();
        }
        let n = ((last.t_s - first.t_s) / dt_s).floor() as usize;
        let mut out: Vec<Sample> = (0..=n)
            .filter_map(|i| self.eval(first.t_s + i as f64 * dt_s))
            .collect();
        if let Some(l) = out.last()
            && last.t_s - l.t_s > 1e-9
        {
            out.push(*last);
        }
        Trajectory { samples: out }
    }

    /// Centred moving average of position and altitude over `half_window` samples each
    /// side (the ends keep their points); rates by central differences and heading from
    /// the rates. Useful on a resampled trajectory before it is flown.
    #[must_use]
    pub fn smoothed(&self, half_window: usize) -> Trajectory {
        let n = self.samples.len();
        if n < 3 || half_window == 0 {
            return self.clone();
        }
        let mut out = self.samples.clone();
        for (i, o) in out.iter_mut().enumerate().take(n - 1).skip(1) {
            let w = half_window.min(i).min(n - 1 - i);
            let sl = &self.samples[i - w..=i + w];
            let k = sl.len() as f64;
            o.north_m = sl.iter().map(|s| s.north_m).sum::<f64>() / k;
            o.east_m = sl.iter().map(|s| s.east_m).sum::<f64>() / k;
            o.altitude_m = sl.iter().map(|s| s.altitude_m).sum::<f64>() / k;
        }
        let pos: Vec<(f64, f64, f64, f64)> = out
            .iter()
            .map(|s| (s.t_s, s.north_m, s.east_m, s.altitude_m))
            .collect();
        for i in 1..n - 1 {
            let (t0, n0, e0, a0) = pos[i - 1];
            let (t1, n1, e1, a1) = pos[i + 1];
            let dt = t1 - t0;
            if dt > 0.0 {
                let o = &mut out[i];
                o.north_rate_mps = (n1 - n0) / dt;
                o.east_rate_mps = (e1 - e0) / dt;
                o.altitude_rate_mps = (a1 - a0) / dt;
                o.speed_mps = (o.north_rate_mps.powi(2)
                    + o.east_rate_mps.powi(2)
                    + o.altitude_rate_mps.powi(2))
                .sqrt();
            }
        }
        let mut prev = out[0].heading_rad;
        for o in out.iter_mut().take(n - 1).skip(1) {
            let h = o.east_rate_mps.atan2(o.north_rate_mps);
            o.heading_rad = unwrap_near(h, prev);
            prev = o.heading_rad;
        }
        Trajectory { samples: out }
    }
}

/// The angle equal to `a` modulo 2π that is closest to `reference`.
#[must_use]
pub fn unwrap_near(a: f64, reference: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    a + tau * ((reference - a) / tau).round()
}
