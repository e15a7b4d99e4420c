//! Sensor models: IMU (gyro, accelerometer, AHRS attitude), air data (airspeed, baro
//! altitude, flow angles) and GPS (position and velocity, at its own rate, delayed), each
//! with white noise and bias from a seeded generator, and dropout injection.

use std::collections::VecDeque;

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::airframe::SensorParams;
use crate::math::quat_to_euler;
use crate::plant::Plant;

/// Which sensors have dropped out (their readings come back as `None`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorDropouts {
    /// IMU and AHRS.
    pub imu: bool,
    /// Air data.
    pub air_data: bool,
    /// GPS.
    pub gps: bool,
}

/// Inertial readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    /// Body rates, rad/s.
    pub gyro_rps: Vector3<f64>,
    /// Specific force, body axes, m/s².
    pub accel_mps2: Vector3<f64>,
    /// Attitude [roll, pitch, yaw], rad.
    pub euler_rad: [f64; 3],
}

/// Air data readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirDataReading {
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
    /// Barometric altitude, m.
    pub altitude_m: f64,
    /// Angle of attack, rad.
    pub alpha_rad: f64,
    /// Sideslip, rad.
    pub beta_rad: f64,
}

/// One GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsFix {
    /// Time the fix describes (earlier than the reading by the latency), s.
    pub valid_at_s: f64,
    /// Position, NED, m.
    pub position_ned_m: Vector3<f64>,
    /// Velocity, NED, m/s.
    pub velocity_ned_mps: Vector3<f64>,
}

/// One sampling of all sensors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurements {
    /// Plant time of the sampling, s.
    pub time_s: f64,
    /// IMU, unless dropped out.
    pub imu: Option<ImuReading>,
    /// Air data, unless dropped out.
    pub air_data: Option<AirDataReading>,
    /// A new GPS fix if one is due this sampling (none while GPS has dropped out, nor
    /// before the receiver has been running for its latency).
    pub gps: Option<GpsFix>,
}

#[derive(Debug, Clone, Copy)]
struct Truth {
    t: f64,
    pos: Vector3<f64>,
    vel: Vector3<f64>,
}

/// The sensor suite.
#[derive(Debug, Clone)]
pub struct Sensors {
    params: SensorParams,
    rng: ChaCha8Rng,
    history: VecDeque<Truth>,
    next_fix_s: f64,
    /// Injected dropouts; change at any time.
    pub dropouts: SensorDropouts,
}

impl Sensors {
    /// A suite with its own seeded noise stream.
    pub fn new(params: SensorParams, seed: u64) -> Self {
        Self {
            params,
            rng: ChaCha8Rng::seed_from_u64(seed),
            history: VecDeque::with_capacity(256),
            next_fix_s: 0.0,
            dropouts: SensorDropouts::default(),
        }
    }

    fn normal(&mut self) -> f64 {
        let a: f64 = 1.0 - self.rng.random::<f64>();
        let b: f64 = self.rng.random::<f64>();
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }

    fn noise3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(
            sigma * self.normal(),
            sigma * self.normal(),
            sigma * self.normal(),
        )
    }

    /// Samples every sensor at the plant's current state.
    pub fn measure(&mut self, plant: &Plant) -> Measurements {
        let t = plant.time_s();
        let x = plant.state();
        let ad = plant.air_data();
        let p = self.params.clone();
        let vel = x.velocity_ned_mps();
        self.history.push_back(Truth {
            t,
            pos: x.position_ned_m,
            vel,
        });
        // Keep what the delay needs plus one sample before it.
        while self.history.len() > 2 && self.history[1].t <= t - p.gps_delay_s {
            self.history.pop_front();
        }
        let imu = if self.dropouts.imu {
            None
        } else {
            let e = quat_to_euler(&x.attitude);
            let na = self.noise3(p.attitude_noise_rad);
            Some(ImuReading {
                gyro_rps: x.rates_body_rps
                    + Vector3::from(p.gyro_bias_rps)
                    + self.noise3(p.gyro_noise_rps),
                accel_mps2: ad.specific_force_body_mps2
                    + Vector3::from(p.accel_bias_mps2)
                    + self.noise3(p.accel_noise_mps2),
                euler_rad: [e[0] + na.x, e[1] + na.y, crate::math::wrap_pi(e[2] + na.z)],
            })
        };
        let air_data = if self.dropouts.air_data {
            None
        } else {
            let n = [self.normal(), self.normal(), self.normal(), self.normal()];
            Some(AirDataReading {
                airspeed_mps: ad.airspeed_mps + p.airspeed_bias_mps + p.airspeed_noise_mps * n[0],
                altitude_m: x.altitude_m() + p.baro_bias_m + p.baro_noise_m * n[1],
                alpha_rad: ad.alpha_rad + p.vane_noise_rad * n[2],
                beta_rad: ad.beta_rad + p.vane_noise_rad * n[3],
            })
        };
        let gps = if t + 1e-9 >= self.next_fix_s {
            self.next_fix_s = t + 1.0 / p.gps_rate_hz;
            let target = t - p.gps_delay_s;
            let truth = self
                .history
                .iter()
                .rev()
                .find(|s| s.t <= target + 1e-9)
                .copied();
            match (self.dropouts.gps, truth) {
                (false, Some(tr)) => {
                    let np = self.noise3(p.gps_position_noise_m);
                    let nv = self.noise3(p.gps_velocity_noise_mps);
                    Some(GpsFix {
                        valid_at_s: tr.t,
                        position_ned_m: tr.pos + np,
                        velocity_ned_mps: tr.vel + nv,
                    })
                }
                _ => None,
            }
        } else {
            None
        };
        Measurements {
            time_s: t,
            imu,
            air_data,
            gps,
        }
    }
}
