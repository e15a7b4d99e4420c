//! Messages between the plant, the autopilot and the trajectory interpolator.
//!
//! Frames: positions are local north-east-down metres from the scenario origin; `alt_m` is
//! height above mean sea level (positive up); angles in radians; body rates in rad/s.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// `extman0`: the vehicle state as flown, reported by the autopilot on every control tick.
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
#[type_name("rop.ExtMan0.v1")]
pub struct ExtMan0 {
    /// Simulated time of the state, s.
    pub time_s: f64,
    /// Position north, east, down from the origin, m.
    pub pos_ned_m: [f64; 3],
    /// Inertial velocity north, east, down, m/s.
    pub vel_ned_mps: [f64; 3],
    /// Roll, pitch, yaw (Euler 3-2-1), rad.
    pub euler_rad: [f64; 3],
    /// Body rates p, q, r, rad/s.
    pub rates_radps: [f64; 3],
    /// Calibrated airspeed, m/s.
    pub airspeed_mps: f64,
    /// Altitude above mean sea level, m.
    pub alt_m: f64,
    /// Height above the terrain under the vehicle, m (NaN when unknown).
    pub agl_m: f64,
    /// Index of the mission segment (maneuver) being flown.
    pub maneuver: u32,
    /// Waypoint type of that segment (mission-defined code).
    pub maneuver_type: u32,
}

wire_enum! {
    /// Where an [`ExtMan1`] command came from.
    pub enum CommandSource {
        /// No command (hold).
        None = 0,
        /// Interpolated along a valid planned segment.
        Planner = 1,
        /// Plain waypoint guidance (no valid plan).
        Waypoint = 2,
        /// Safe hold after stale input.
        Hold = 3,
    }
}

/// `extman1`: the trajectory command, sent by the interpolator in answer to every `ExtMan0`.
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
#[type_name("rop.ExtMan1.v1")]
pub struct ExtMan1 {
    /// Simulated time the command is for, s.
    pub time_s: f64,
    /// Commanded position north, east, down, m.
    pub pos_ned_m: [f64; 3],
    /// Commanded velocity north, east, down, m/s.
    pub vel_ned_mps: [f64; 3],
    /// Commanded acceleration north, east, down, m/s².
    pub acc_ned_mps2: [f64; 3],
    /// Commanded heading (course over ground), rad.
    pub heading_rad: f64,
    /// Commanded heading rate, rad/s.
    pub heading_rate_radps: f64,
    /// Commanded altitude above mean sea level, m.
    pub alt_m: f64,
    /// Commanded height above terrain, m.
    pub agl_m: f64,
    /// Commanded airspeed, m/s.
    pub airspeed_mps: f64,
    /// Time along the planned segment, s (0 for waypoint guidance).
    pub segment_time_s: f64,
    /// Mission segment index.
    pub maneuver: u32,
    /// Waypoint type of that segment.
    pub maneuver_type: u32,
    /// [`CommandSource`] as `u32`.
    pub source: u32,
    /// 1 when the command is valid.
    pub valid: u32,
    /// Request id of the planned segment this command follows (0 if none).
    pub plan_id: u64,
}

/// Sensor outputs of the plant (what the autopilot measures), plus the true state for logs.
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
#[type_name("rop.SensorState.v1")]
pub struct SensorState {
    /// Simulated time, s.
    pub time_s: f64,
    /// Measured position NED, m (GPS, with its delay).
    pub pos_ned_m: [f64; 3],
    /// Measured velocity NED, m/s (GPS).
    pub vel_ned_mps: [f64; 3],
    /// Measured attitude (roll, pitch, yaw), rad.
    pub euler_rad: [f64; 3],
    /// Measured body rates, rad/s (IMU).
    pub rates_radps: [f64; 3],
    /// Measured specific force in body axes, m/s² (IMU).
    pub accel_body_mps2: [f64; 3],
    /// Measured airspeed, m/s.
    pub airspeed_mps: f64,
    /// Measured angle of attack, rad.
    pub alpha_rad: f64,
    /// Measured sideslip, rad.
    pub beta_rad: f64,
    /// Measured altitude above mean sea level, m.
    pub alt_m: f64,
    /// True position NED, m (for logs and metrics only).
    pub true_pos_ned_m: [f64; 3],
    /// Bit set of sensors that are out (1 IMU, 2 air data, 4 GPS).
    pub dropout_mask: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// Surface and throttle commands from the autopilot to the plant.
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
#[type_name("rop.ActuatorCmd.v1")]
pub struct ActuatorCmd {
    /// Simulated time of the command, s.
    pub time_s: f64,
    /// Elevator, rad (+ trailing edge down).
    pub elevator_rad: f64,
    /// Aileron, rad.
    pub aileron_rad: f64,
    /// Rudder, rad.
    pub rudder_rad: f64,
    /// Throttle, 0..1.
    pub throttle: f64,
}

use super::Defect;
use super::check::{finite, finite_fields, finite_or_unknown, flag, known};

impl ExtMan0 {
    /// Every float finite, `agl_m` finite or NaN (not known).
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        finite_fields!(self; time_s, pos_ned_m, vel_ned_mps, euler_rad, rates_radps, airspeed_mps, alt_m);
        finite_or_unknown("agl_m", self.agl_m)
    }
}

impl ExtMan1 {
    /// `valid` 0 or 1, `source` a [`CommandSource`], `time_s` finite; a valid command has
    /// every float finite (an invalid one is not flown, so its other fields do not matter).
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        flag("valid", self.valid)?;
        known("source", self.source, CommandSource::from_u32(self.source))?;
        finite("time_s", self.time_s)?;
        if self.valid == 1 {
            finite_fields!(self; pos_ned_m, vel_ned_mps, acc_ned_mps2, heading_rad,
                heading_rate_radps, alt_m, agl_m, airspeed_mps, segment_time_s);
        }
        Ok(())
    }
}

impl SensorState {
    /// Every float finite (a sensor that is out keeps a finite value; `dropout_mask` says
    /// which).
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        finite_fields!(self; time_s, pos_ned_m, vel_ned_mps, euler_rad, rates_radps,
            accel_body_mps2, airspeed_mps, alpha_rad, beta_rad, alt_m, true_pos_ned_m);
        Ok(())
    }
}

impl ActuatorCmd {
    /// Every float finite (travel and throttle beyond their limits saturate in the plant,
    /// as real actuators do).
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        finite_fields!(self; time_s, elevator_rad, aileron_rad, rudder_rad, throttle);
        Ok(())
    }
}
