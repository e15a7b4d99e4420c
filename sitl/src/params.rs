//! Aircraft parameters: one documented struct tree loaded from TOML, with units in field names.
//!
//! The library parses a `&str` (the commands read the file). The airframe sections
//! (`mass`, `geometry`, `aero`) are required; every other section has documented defaults.
//! [`AircraftParams::from_toml_str`] refuses unknown fields, missing fields and values that
//! make no physical sense, naming the offending field.
//!
//! The vehicle sections are defined in [`crate::airframe`] and the `[autopilot]` section in
//! [`crate::autopilot`] (each next to what it configures); they are re-exported here.

use serde::Deserialize;

pub use crate::airframe::{
    ActuatorParams, ActuatorSetParams, AeroParams, EnvironmentParams, GeometryParams, MassParams,
    ParamsError, PropulsionParams, SensorParams, SimulationParams,
};
pub use crate::autopilot::AutopilotParams;

/// Everything that defines a simulated aircraft: airframe, aerodynamics, engine, actuators,
/// sensors, integration rate and the autopilot gains.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AircraftParams {
    /// Free-form name of the airframe.
    #[serde(default)]
    pub name: String,
    /// Mass and inertia (required).
    pub mass: MassParams,
    /// Reference geometry (required).
    pub geometry: GeometryParams,
    /// Stability and control derivatives (required).
    pub aero: AeroParams,
    /// Sea-level atmosphere and gravity.
    #[serde(default)]
    pub environment: EnvironmentParams,
    /// Engine and propeller.
    #[serde(default)]
    pub propulsion: PropulsionParams,
    /// Control surface servos.
    #[serde(default)]
    pub actuators: ActuatorSetParams,
    /// Integration settings.
    #[serde(default)]
    pub simulation: SimulationParams,
    /// Sensor noise, bias, rates and delays.
    #[serde(default)]
    pub sensors: SensorParams,
    /// Adaptive autopilot gains.
    #[serde(default)]
    pub autopilot: AutopilotParams,
}

fn positive(field: &'static str, value: f64) -> Result<(), ParamsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamsError::Invalid {
            field,
            value,
            reason: "must be finite and > 0",
        })
    }
}

fn non_negative(field: &'static str, value: f64) -> Result<(), ParamsError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ParamsError::Invalid {
            field,
            value,
            reason: "must be finite and >= 0",
        })
    }
}

fn finite(field: &'static str, value: f64) -> Result<(), ParamsError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ParamsError::Invalid {
            field,
            value,
            reason: "must be finite",
        })
    }
}

impl AircraftParams {
    /// Parses and validates an aircraft file's text.
    pub fn from_toml_str(text: &str) -> Result<Self, ParamsError> {
        let p: AircraftParams = toml::from_str(text)?;
        p.validate()?;
        Ok(p)
    }

    /// Checks every value for its physical range (the parser already checked presence and
    /// types). Call again after changing fields in code.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let m = &self.mass;
        positive("mass.mass_kg", m.mass_kg)?;
        positive("mass.ixx_kgm2", m.ixx_kgm2)?;
        positive("mass.iyy_kgm2", m.iyy_kgm2)?;
        positive("mass.izz_kgm2", m.izz_kgm2)?;
        finite("mass.ixz_kgm2", m.ixz_kgm2)?;
        if m.ixx_kgm2 * m.izz_kgm2 <= m.ixz_kgm2 * m.ixz_kgm2 {
            return Err(ParamsError::Invalid {
                field: "mass.ixz_kgm2",
                value: m.ixz_kgm2,
                reason: "inertia tensor must be positive definite (Ixx·Izz > Ixz²)",
            });
        }
        let g = &self.geometry;
        positive("geometry.wing_area_m2", g.wing_area_m2)?;
        positive("geometry.span_m", g.span_m)?;
        positive("geometry.chord_m", g.chord_m)?;
        positive(
            "environment.sea_level_density_kgpm3",
            self.environment.sea_level_density_kgpm3,
        )?;
        non_negative("environment.gravity_mps2", self.environment.gravity_mps2)?;
        let a = &self.aero;
        for (f, v) in [
            ("aero.lift_0", a.lift_0),
            ("aero.lift_alpha_per_rad", a.lift_alpha_per_rad),
            ("aero.lift_alpha_dot_per_rad", a.lift_alpha_dot_per_rad),
            ("aero.lift_q_per_rad", a.lift_q_per_rad),
            ("aero.lift_de_per_rad", a.lift_de_per_rad),
            ("aero.pitch_0", a.pitch_0),
            ("aero.pitch_alpha_per_rad", a.pitch_alpha_per_rad),
            ("aero.pitch_alpha_dot_per_rad", a.pitch_alpha_dot_per_rad),
            ("aero.pitch_q_per_rad", a.pitch_q_per_rad),
            ("aero.pitch_de_per_rad", a.pitch_de_per_rad),
            ("aero.side_beta_per_rad", a.side_beta_per_rad),
            ("aero.side_p_per_rad", a.side_p_per_rad),
            ("aero.side_r_per_rad", a.side_r_per_rad),
            ("aero.side_da_per_rad", a.side_da_per_rad),
            ("aero.side_dr_per_rad", a.side_dr_per_rad),
            ("aero.roll_beta_per_rad", a.roll_beta_per_rad),
            ("aero.roll_p_per_rad", a.roll_p_per_rad),
            ("aero.roll_r_per_rad", a.roll_r_per_rad),
            ("aero.roll_da_per_rad", a.roll_da_per_rad),
            ("aero.roll_dr_per_rad", a.roll_dr_per_rad),
            ("aero.yaw_beta_per_rad", a.yaw_beta_per_rad),
            ("aero.yaw_p_per_rad", a.yaw_p_per_rad),
            ("aero.yaw_r_per_rad", a.yaw_r_per_rad),
            ("aero.yaw_da_per_rad", a.yaw_da_per_rad),
            ("aero.yaw_dr_per_rad", a.yaw_dr_per_rad),
        ] {
            finite(f, v)?;
        }
        non_negative("aero.drag_0", a.drag_0)?;
        non_negative("aero.drag_induced_k", a.drag_induced_k)?;
        if !(a.stall_alpha_deg.is_finite() && a.stall_alpha_deg > 5.0 && a.stall_alpha_deg < 60.0) {
            return Err(ParamsError::Invalid {
                field: "aero.stall_alpha_deg",
                value: a.stall_alpha_deg,
                reason: "must be in (5, 60) deg",
            });
        }
        positive("aero.stall_blend_per_rad", a.stall_blend_per_rad)?;
        positive("propulsion.max_thrust_n", self.propulsion.max_thrust_n)?;
        non_negative(
            "propulsion.thrust_time_constant_s",
            self.propulsion.thrust_time_constant_s,
        )?;
        for (names, act) in [
            (
                [
                    "actuators.elevator.limit_deg",
                    "actuators.elevator.rate_limit_dps",
                    "actuators.elevator.time_constant_s",
                ],
                &self.actuators.elevator,
            ),
            (
                [
                    "actuators.aileron.limit_deg",
                    "actuators.aileron.rate_limit_dps",
                    "actuators.aileron.time_constant_s",
                ],
                &self.actuators.aileron,
            ),
            (
                [
                    "actuators.rudder.limit_deg",
                    "actuators.rudder.rate_limit_dps",
                    "actuators.rudder.time_constant_s",
                ],
                &self.actuators.rudder,
            ),
        ] {
            positive(names[0], act.limit_deg)?;
            positive(names[1], act.rate_limit_dps)?;
            non_negative(names[2], act.time_constant_s)?;
        }
        let d = self.actuators.delay_s;
        if !(d.is_finite() && (0.0..=1.0).contains(&d)) {
            return Err(ParamsError::Invalid {
                field: "actuators.delay_s",
                value: d,
                reason: "must be in [0, 1] s",
            });
        }
        let r = self.simulation.rate_hz;
        if !(r.is_finite() && (10.0..=100_000.0).contains(&r)) {
            return Err(ParamsError::Invalid {
                field: "simulation.rate_hz",
                value: r,
                reason: "must be in [10, 100000] Hz",
            });
        }
        let s = &self.sensors;
        for (f, v) in [
            ("sensors.gyro_noise_rps", s.gyro_noise_rps),
            ("sensors.accel_noise_mps2", s.accel_noise_mps2),
            ("sensors.attitude_noise_rad", s.attitude_noise_rad),
            ("sensors.airspeed_noise_mps", s.airspeed_noise_mps),
            ("sensors.baro_noise_m", s.baro_noise_m),
            ("sensors.vane_noise_rad", s.vane_noise_rad),
            ("sensors.gps_position_noise_m", s.gps_position_noise_m),
            ("sensors.gps_velocity_noise_mps", s.gps_velocity_noise_mps),
            ("sensors.gps_delay_s", s.gps_delay_s),
        ] {
            non_negative(f, v)?;
        }
        for v in s.gyro_bias_rps.iter().chain(s.accel_bias_mps2.iter()) {
            finite("sensors bias", *v)?;
        }
        finite("sensors.airspeed_bias_mps", s.airspeed_bias_mps)?;
        finite("sensors.baro_bias_m", s.baro_bias_m)?;
        positive("sensors.gps_rate_hz", s.gps_rate_hz)?;
        self.autopilot.validate()?;
        // The control tick is whole plant steps: at 1e-9 Hz one tick was 1e12 of them.
        let a = self.autopilot.rate_hz;
        if !(a >= 1.0 && a <= r) {
            return Err(ParamsError::Invalid {
                field: "autopilot.rate_hz",
                value: a,
                reason: "must be in [1 Hz, simulation.rate_hz]",
            });
        }
        Ok(())
    }
}
