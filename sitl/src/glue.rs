//! The closed-loop glue between the autopilot and the simulated aircraft: the one place
//! that knows both. The autopilot's estimate from the plant's truth or from its sensor
//! models, its commands as the plant's inputs, the commands at a trim, and an autopilot
//! for an aircraft file.

use crate::autopilot::{ActuatorCommands, Autopilot, NominalModel, VehicleEstimate};
use crate::math::quat_to_euler;
use crate::params::AircraftParams;
use crate::plant::{Plant, PlantInputs};
use crate::sensors::Measurements;
use crate::trim::Trim;

/// An autopilot for an aircraft: its nominal model from the vehicle sections, its servo
/// model from `[actuators]`, its gains from `[autopilot]`.
pub fn new_autopilot(aircraft: &AircraftParams) -> Autopilot {
    let model = NominalModel::new(
        &aircraft.mass,
        &aircraft.geometry,
        &aircraft.aero,
        &aircraft.environment,
        &aircraft.propulsion,
    );
    Autopilot::new(model, &aircraft.actuators, aircraft.autopilot.clone())
}

/// The plant's true state as the autopilot's estimate (perfect sensors).
pub fn estimate_from_truth(plant: &Plant) -> VehicleEstimate {
    let x = plant.state();
    let ad = plant.air_data();
    VehicleEstimate {
        position_ned_m: x.position_ned_m,
        velocity_ned_mps: x.velocity_ned_mps(),
        euler_rad: quat_to_euler(&x.attitude),
        rates_body_rps: x.rates_body_rps,
        airspeed_mps: ad.airspeed_mps,
        alpha_rad: ad.alpha_rad,
        beta_rad: ad.beta_rad,
    }
}

/// Updates an estimate `est` from one sensor sampling: attitude and rates from the IMU, air
/// data from the air-data sensors, position and velocity from a new GPS fix
/// (propagated over its latency with the fix velocity). A missing reading keeps the
/// previous value (dead reckoning of the position on the last velocity).
pub fn update_estimate(est: &mut VehicleEstimate, m: &Measurements, dt: f64) {
    if let Some(imu) = m.imu {
        est.euler_rad = imu.euler_rad;
        est.rates_body_rps = imu.gyro_rps;
    }
    if let Some(ad) = m.air_data {
        est.airspeed_mps = ad.airspeed_mps;
        est.alpha_rad = ad.alpha_rad;
        est.beta_rad = ad.beta_rad;
    }
    match m.gps {
        Some(fix) => {
            let latency = (m.time_s - fix.valid_at_s).max(0.0);
            est.velocity_ned_mps = fix.velocity_ned_mps;
            est.position_ned_m = fix.position_ned_m + fix.velocity_ned_mps * latency;
        }
        None => {
            if dt.is_finite() && dt > 0.0 {
                est.position_ned_m += est.velocity_ned_mps * dt;
            }
        }
    }
    if let Some(ad) = m.air_data {
        // Barometric altitude for the vertical channel: smoother than GPS.
        est.position_ned_m.z = -ad.altitude_m;
    }
}

/// The autopilot's commands as the plant's inputs.
pub fn plant_inputs(c: &ActuatorCommands) -> PlantInputs {
    PlantInputs {
        elevator_rad: c.elevator_rad,
        aileron_rad: c.aileron_rad,
        rudder_rad: c.rudder_rad,
        throttle: c.throttle,
    }
}

/// The commands that hold a trim: its elevator and throttle, aileron and rudder centred.
pub fn trim_commands(trim: &Trim) -> ActuatorCommands {
    ActuatorCommands {
        elevator_rad: trim.elevator_rad,
        aileron_rad: 0.0,
        rudder_rad: 0.0,
        throttle: trim.throttle,
    }
}
