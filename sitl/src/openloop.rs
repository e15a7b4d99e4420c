//! Open-loop flight from trim with a schedule of surface and throttle increments: the
//! library side of `rop sim` (the command reads and writes the files).
//!
//! Schedule text: CSV with the header `t_s,elevator_deg,aileron_deg,rudder_deg,throttle`,
//! then one row per change; increments over the trim values, held from a row's time to the
//! next row's (zero before the first row). Times must be finite, ≥ 0 and strictly increasing.
//! Blank lines and lines starting with `#` are skipped.

use std::fmt::Write as _;

use crate::dynamics::Model;
use crate::math::quat_to_euler;
use crate::plant::{Atmosphere, Plant, PlantInputs};
use crate::trim::Trim;

/// The header an input schedule must have.
pub const SCHEDULE_HEADER: &str = "t_s,elevator_deg,aileron_deg,rudder_deg,throttle";

/// Why a schedule was refused; `line` is 1-based.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    /// No header line.
    #[error("line 1: empty input, expected the header `{SCHEDULE_HEADER}`")]
    Empty,
    /// The header names other columns.
    #[error("line {line}: header must be `{SCHEDULE_HEADER}`, found `{found}`")]
    BadHeader {
        /// Line number.
        line: usize,
        /// The header found.
        found: String,
    },
    /// A row has the wrong number of fields.
    #[error("line {line}: expected 5 fields, found {found}")]
    FieldCount {
        /// Line number.
        line: usize,
        /// Fields found.
        found: usize,
    },
    /// A field is not a finite number.
    #[error("line {line}: column `{column}`: `{text}` is not a finite number")]
    NotANumber {
        /// Line number.
        line: usize,
        /// Column name.
        column: &'static str,
        /// The text found.
        text: String,
    },
    /// Time does not increase.
    #[error("line {line}: t_s = {t_s} is not after the previous row's {previous_s}")]
    NonMonotonicTime {
        /// Line number.
        line: usize,
        /// This row's time.
        t_s: f64,
        /// Previous row's time.
        previous_s: f64,
    },
    /// Negative first time.
    #[error("line {line}: t_s = {t_s} is negative")]
    NegativeTime {
        /// Line number.
        line: usize,
        /// The time.
        t_s: f64,
    },
}

/// One row of a schedule (increments over trim).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduleRow {
    /// Time the row takes effect, s.
    pub t_s: f64,
    /// Elevator increment, deg (+ trailing edge down).
    pub elevator_deg: f64,
    /// Aileron increment, deg (+ left-wing-down rolling moment).
    pub aileron_deg: f64,
    /// Rudder increment, deg (+ nose-left yaw).
    pub rudder_deg: f64,
    /// Throttle increment, fraction of the available thrust.
    pub throttle: f64,
}

/// A validated schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct InputSchedule {
    /// Rows in increasing time.
    pub rows: Vec<ScheduleRow>,
}

const COLUMNS: [&str; 5] = [
    "t_s",
    "elevator_deg",
    "aileron_deg",
    "rudder_deg",
    "throttle",
];

impl InputSchedule {
    /// Parses the CSV text of a schedule.
    pub fn from_csv_str(text: &str) -> Result<Self, ScheduleError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let (hline, header) = lines.next().ok_or(ScheduleError::Empty)?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        if names != COLUMNS {
            return Err(ScheduleError::BadHeader {
                line: hline,
                found: header.to_string(),
            });
        }
        let mut rows = Vec::new();
        let mut previous: Option<f64> = None;
        for (line, l) in lines {
            let fields: Vec<&str> = l.split(',').map(str::trim).collect();
            if fields.len() != 5 {
                return Err(ScheduleError::FieldCount {
                    line,
                    found: fields.len(),
                });
            }
            let mut v = [0.0; 5];
            for (i, f) in fields.iter().enumerate() {
                v[i] = match f.parse::<f64>() {
                    Ok(x) if x.is_finite() => x,
                    _ => {
                        return Err(ScheduleError::NotANumber {
                            line,
                            column: COLUMNS[i],
                            text: (*f).to_string(),
                        });
                    }
                };
            }
            match previous {
                Some(p) if v[0] <= p => {
                    return Err(ScheduleError::NonMonotonicTime {
                        line,
                        t_s: v[0],
                        previous_s: p,
                    });
                }
                None if v[0] < 0.0 => return Err(ScheduleError::NegativeTime { line, t_s: v[0] }),
                _ => {}
            }
            previous = Some(v[0]);
            rows.push(ScheduleRow {
                t_s: v[0],
                elevator_deg: v[1],
                aileron_deg: v[2],
                rudder_deg: v[3],
                throttle: v[4],
            });
        }
        Ok(Self { rows })
    }

    /// Time of the last row, s (0 when empty).
    pub fn end_s(&self) -> f64 {
        self.rows.last().map_or(0.0, |r| r.t_s)
    }

    /// The row in force at a time (zero increments before the first row).
    pub fn at(&self, t_s: f64) -> ScheduleRow {
        let idx = self.rows.partition_point(|r| r.t_s <= t_s + 1e-12);
        if idx == 0 {
            ScheduleRow {
                t_s: 0.0,
                elevator_deg: 0.0,
                aileron_deg: 0.0,
                rudder_deg: 0.0,
                throttle: 0.0,
            }
        } else {
            self.rows[idx - 1]
        }
    }
}

/// One logged sample of an open-loop run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub t_s: f64,
    /// Position NED, m.
    pub position_ned_m: [f64; 3],
    /// Inertial velocity NED, m/s.
    pub velocity_ned_mps: [f64; 3],
    /// Body velocity (u, v, w), m/s.
    pub velocity_body_mps: [f64; 3],
    /// Angle of attack, deg.
    pub alpha_deg: f64,
    /// Sideslip, deg.
    pub beta_deg: f64,
    /// Roll, pitch, yaw, deg.
    pub euler_deg: [f64; 3],
    /// Body rates p, q, r, deg/s.
    pub rates_dps: [f64; 3],
    /// True airspeed, m/s.
    pub airspeed_mps: f64,
    /// Thrust, N.
    pub thrust_n: f64,
    /// Surface positions (elevator, aileron, rudder), deg.
    pub surfaces_deg: [f64; 3],
}

/// CSV header of [`Sample::csv_row`].
pub const SAMPLE_HEADER: &str = "t_s,north_m,east_m,down_m,vn_mps,ve_mps,vd_mps,u_mps,v_mps,w_mps,alpha_deg,beta_deg,roll_deg,pitch_deg,yaw_deg,p_dps,q_dps,r_dps,airspeed_mps,thrust_n,elevator_deg,aileron_deg,rudder_deg";

impl Sample {
    /// Samples a plant.
    pub fn of(plant: &Plant) -> Self {
        let x = plant.state();
        let ad = plant.air_data();
        let vn = x.velocity_ned_mps();
        let e = quat_to_euler(&x.attitude);
        let eff = plant.effectors();
        Self {
            t_s: plant.time_s(),
            position_ned_m: x.position_ned_m.into(),
            velocity_ned_mps: vn.into(),
            velocity_body_mps: x.velocity_body_mps.into(),
            alpha_deg: ad.alpha_rad.to_degrees(),
            beta_deg: ad.beta_rad.to_degrees(),
            euler_deg: [e[0].to_degrees(), e[1].to_degrees(), e[2].to_degrees()],
            rates_dps: [
                x.rates_body_rps.x.to_degrees(),
                x.rates_body_rps.y.to_degrees(),
                x.rates_body_rps.z.to_degrees(),
            ],
            airspeed_mps: ad.airspeed_mps,
            thrust_n: x.thrust_n,
            surfaces_deg: [
                eff.elevator_rad.to_degrees(),
                eff.aileron_rad.to_degrees(),
                eff.rudder_rad.to_degrees(),
            ],
        }
    }

    /// Appends this sample as one CSV line (with newline) in [`SAMPLE_HEADER`] order.
    pub fn csv_row(&self, out: &mut String) {
        let vals = [
            self.t_s,
            self.position_ned_m[0],
            self.position_ned_m[1],
            self.position_ned_m[2],
            self.velocity_ned_mps[0],
            self.velocity_ned_mps[1],
            self.velocity_ned_mps[2],
            self.velocity_body_mps[0],
            self.velocity_body_mps[1],
            self.velocity_body_mps[2],
            self.alpha_deg,
            self.beta_deg,
            self.euler_deg[0],
            self.euler_deg[1],
            self.euler_deg[2],
            self.rates_dps[0],
            self.rates_dps[1],
            self.rates_dps[2],
            self.airspeed_mps,
            self.thrust_n,
            self.surfaces_deg[0],
            self.surfaces_deg[1],
            self.surfaces_deg[2],
        ];
        for (i, v) in vals.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            let _ = write!(out, "{v:.6}");
        }
        out.push('\n');
    }
}

/// Largest number of samples one run may log.
const MAX_SAMPLES: u64 = 10_000_000;

/// Why an open-loop run stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OpenLoopError {
    /// The run settings are unusable.
    #[error("open loop: {0}")]
    BadSettings(&'static str),
    /// The state became non-finite.
    #[error("plant state became non-finite at t = {t_s:.3} s")]
    Diverged {
        /// Time of divergence, s.
        t_s: f64,
    },
}

/// Flies the plant from a trim for `duration_s`, applying the schedule's increments, and
/// logs a sample every `log_interval_s` (and at t = 0).
pub fn fly_open_loop(
    model: Model,
    trim: &Trim,
    schedule: &InputSchedule,
    duration_s: f64,
    log_interval_s: f64,
) -> Result<Vec<Sample>, OpenLoopError> {
    if !(duration_s.is_finite() && (0.0..=1e6).contains(&duration_s)) {
        return Err(OpenLoopError::BadSettings("duration must be in [0, 1e6] s"));
    }
    if !(log_interval_s.is_finite() && log_interval_s > 0.0) {
        return Err(OpenLoopError::BadSettings("log interval must be > 0 s"));
    }
    let mut plant = Plant::from_trim(model, trim, Atmosphere::default(), 0);
    let dt = plant.default_dt();
    let steps = (duration_s / dt).round() as u64;
    let log_every = ((log_interval_s / dt).round() as u64).max(1);
    let samples = steps / log_every + 2;
    if samples > MAX_SAMPLES {
        return Err(OpenLoopError::BadSettings(
            "more than 10 million logged samples: lengthen the log interval",
        ));
    }
    let mut out = Vec::with_capacity(samples as usize);
    out.push(Sample::of(&plant));
    for k in 0..steps {
        let row = schedule.at(k as f64 * dt);
        let inputs = PlantInputs {
            elevator_rad: trim.elevator_rad + row.elevator_deg.to_radians(),
            aileron_rad: trim.effectors.aileron_rad + row.aileron_deg.to_radians(),
            rudder_rad: trim.effectors.rudder_rad + row.rudder_deg.to_radians(),
            throttle: trim.throttle + row.throttle,
        };
        plant.step(dt, &inputs);
        if !plant.state().is_finite() {
            return Err(OpenLoopError::Diverged {
                t_s: plant.time_s(),
            });
        }
        if (k + 1) % log_every == 0 || k + 1 == steps {
            out.push(Sample::of(&plant));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_refuses() {
        let ok = InputSchedule::from_csv_str(
            "t_s,elevator_deg,aileron_deg,rudder_deg,throttle\n0,0,0,0,0\n# doublet\n1.0, -2,0,0,0.1\n",
        )
        .expect("valid");
        assert_eq!(ok.rows.len(), 2);
        assert_eq!(ok.at(0.5).elevator_deg, 0.0);
        assert_eq!(ok.at(1.5).elevator_deg, -2.0);
        let bad_header = InputSchedule::from_csv_str("t,de,da,dr,thr\n0,0,0,0,0\n");
        assert!(matches!(
            bad_header,
            Err(ScheduleError::BadHeader { line: 1, .. })
        ));
        let back = InputSchedule::from_csv_str(
            "t_s,elevator_deg,aileron_deg,rudder_deg,throttle\n0,0,0,0,0\n2,0,0,0,0\n1,0,0,0,0\n",
        );
        assert!(matches!(
            back,
            Err(ScheduleError::NonMonotonicTime { line: 4, .. })
        ));
        let nan = InputSchedule::from_csv_str(
            "t_s,elevator_deg,aileron_deg,rudder_deg,throttle\n0,x,0,0,0\n",
        );
        assert!(matches!(
            nan,
            Err(ScheduleError::NotANumber {
                line: 2,
                column: "elevator_deg",
                ..
            })
        ));
        let short = InputSchedule::from_csv_str(
            "t_s,elevator_deg,aileron_deg,rudder_deg,throttle\n0,0,0\n",
        );
        assert!(matches!(
            short,
            Err(ScheduleError::FieldCount { line: 2, found: 3 })
        ));
        assert!(matches!(
            InputSchedule::from_csv_str(""),
            Err(ScheduleError::Empty)
        ));
    }
}
