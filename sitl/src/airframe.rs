//! The vehicle sections of an aircraft file (mass, geometry, aero, environment, propulsion,
//! actuators, simulation, sensors) and the error an aircraft file is refused with.
//!
//! The plant's models and the autopilot's nominal model both read these; the whole file,
//! these sections plus the autopilot's, is [`crate::params::AircraftParams`].

use serde::Deserialize;

/// Why an aircraft file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// The text is not valid TOML, or a field is missing, unknown or of the wrong type.
    /// The message carries the line and column.
    #[error("aircraft parameters: not valid TOML, or a field is missing, unknown or mistyped")]
    Toml(#[from] toml::de::Error),
    /// A field parsed but its value is out of its physical range.
    #[error("aircraft parameter `{field}` = {value}: {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `mass.mass_kg`.
        field: &'static str,
        /// The value found.
        value: f64,
        /// What the value must satisfy.
        reason: &'static str,
    },
}

/// Mass properties. Body axes: x forward, y right, z down.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassParams {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Roll moment of inertia, kg·m².
    pub ixx_kgm2: f64,
    /// Pitch moment of inertia, kg·m².
    pub iyy_kgm2: f64,
    /// Yaw moment of inertia, kg·m².
    pub izz_kgm2: f64,
    /// Product of inertia in the Stevens–Lewis sign: `Jxz = ∫ x z dm`, entering the inertia
    /// tensor as `-Jxz` off the diagonal. Default 0.
    #[serde(default)]
    pub ixz_kgm2: f64,
}

/// Reference geometry for the aerodynamic coefficients.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryParams {
    /// Wing reference area S, m².
    pub wing_area_m2: f64,
    /// Wing span b, m (roll and yaw moments, lateral rate non-dimensionalisation).
    pub span_m: f64,
    /// Mean aerodynamic chord c, m (pitch moment, pitch rate non-dimensionalisation).
    pub chord_m: f64,
}

/// Sea-level atmosphere and gravity.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentParams {
    /// Air density at altitude 0, kg/m³ (the standard atmosphere scales it with altitude).
    /// Default 1.225.
    #[serde(default = "d_rho0")]
    pub sea_level_density_kgpm3: f64,
    /// Gravitational acceleration, m/s². Default 9.80665.
    #[serde(default = "d_g")]
    pub gravity_mps2: f64,
}

impl Default for EnvironmentParams {
    fn default() -> Self {
        Self {
            sea_level_density_kgpm3: d_rho0(),
            gravity_mps2: d_g(),
        }
    }
}

/// Stability and control derivatives, per radian. Rates are non-dimensionalised by
/// `c/(2V)` (pitch, α̇) and `b/(2V)` (roll, yaw).
///
/// Control sign convention (the one the whole crate uses): `+δe` trailing edge down (nose
/// down with a negative `pitch_de`), `+δa` gives a negative (left wing down) rolling moment
/// with a negative `roll_da`, `+δr` gives positive side force and nose-left yaw.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AeroParams {
    /// CL0, lift coefficient at α = 0, δe = 0.
    pub lift_0: f64,
    /// CLα.
    pub lift_alpha_per_rad: f64,
    /// CLα̇ (per non-dimensional α̇·c/(2V)).
    pub lift_alpha_dot_per_rad: f64,
    /// CLq (per q·c/(2V)).
    pub lift_q_per_rad: f64,
    /// CLδe.
    pub lift_de_per_rad: f64,
    /// CD0 of the parabolic polar CD = CD0 + K·CL².
    pub drag_0: f64,
    /// K, induced drag factor of the polar.
    pub drag_induced_k: f64,
    /// Cm0.
    pub pitch_0: f64,
    /// Cmα.
    pub pitch_alpha_per_rad: f64,
    /// Cmα̇.
    pub pitch_alpha_dot_per_rad: f64,
    /// Cmq.
    pub pitch_q_per_rad: f64,
    /// Cmδe.
    pub pitch_de_per_rad: f64,
    /// CYβ.
    pub side_beta_per_rad: f64,
    /// CYp. Default 0 (no data for the Pioneer).
    #[serde(default)]
    pub side_p_per_rad: f64,
    /// CYr. Default 0.
    #[serde(default)]
    pub side_r_per_rad: f64,
    /// CYδa. Default 0.
    #[serde(default)]
    pub side_da_per_rad: f64,
    /// CYδr.
    pub side_dr_per_rad: f64,
    /// Clβ (rolling moment).
    pub roll_beta_per_rad: f64,
    /// Clp.
    pub roll_p_per_rad: f64,
    /// Clr.
    pub roll_r_per_rad: f64,
    /// Clδa.
    pub roll_da_per_rad: f64,
    /// Clδr.
    pub roll_dr_per_rad: f64,
    /// Cnβ (yawing moment).
    pub yaw_beta_per_rad: f64,
    /// Cnp.
    pub yaw_p_per_rad: f64,
    /// Cnr.
    pub yaw_r_per_rad: f64,
    /// Cnδa.
    pub yaw_da_per_rad: f64,
    /// Cnδr.
    pub yaw_dr_per_rad: f64,
    /// Angle of attack where the lift curve blends toward flat-plate lift, deg. Default 18.
    #[serde(default = "d_stall")]
    pub stall_alpha_deg: f64,
    /// Steepness of the sigmoid stall blend, 1/rad. Default 50.
    #[serde(default = "d_stall_rate")]
    pub stall_blend_per_rad: f64,
}

/// Engine and propeller: thrust along body x through the centre of gravity, first-order lag.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropulsionParams {
    /// Static thrust at full throttle and sea-level density, N (the thrust limit; scaled by
    /// the density ratio with altitude). Default 250.
    #[serde(default = "d_tmax")]
    pub max_thrust_n: f64,
    /// Time constant of the engine/propeller thrust response, s. Default 0.25.
    #[serde(default = "d_ttau")]
    pub thrust_time_constant_s: f64,
}

impl Default for PropulsionParams {
    fn default() -> Self {
        Self {
            max_thrust_n: d_tmax(),
            thrust_time_constant_s: d_ttau(),
        }
    }
}

/// One control surface servo: position limit, rate limit, first-order lag.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    /// Position limit, ± deg. Default 20.
    #[serde(default = "d_lim")]
    pub limit_deg: f64,
    /// Rate limit, deg/s. Default 200.
    #[serde(default = "d_rate")]
    pub rate_limit_dps: f64,
    /// First-order lag time constant, s (0 = no lag). Default 0.02.
    #[serde(default = "d_lag")]
    pub time_constant_s: f64,
}

impl Default for ActuatorParams {
    fn default() -> Self {
        Self {
            limit_deg: d_lim(),
            rate_limit_dps: d_rate(),
            time_constant_s: d_lag(),
        }
    }
}

/// The three control surface servos.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ActuatorSetParams {
    /// Elevator.
    #[serde(default)]
    pub elevator: ActuatorParams,
    /// Aileron.
    #[serde(default)]
    pub aileron: ActuatorParams,
    /// Rudder.
    #[serde(default)]
    pub rudder: ActuatorParams,
    /// Transport delay between a surface command and the servos acting on it, s
    /// (all three surfaces). Default 0.
    #[serde(default)]
    pub delay_s: f64,
}

/// Integration settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationParams {
    /// Fixed RK4 step rate, Hz. Default 1000.
    #[serde(default = "d_rate_hz")]
    pub rate_hz: f64,
}

impl Default for SimulationParams {
    fn default() -> Self {
        Self {
            rate_hz: d_rate_hz(),
        }
    }
}

/// Sensor models: white noise (1σ) and constant bias per channel, sample rates, GPS delay.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorParams {
    /// Gyro noise 1σ per sample, rad/s. Default 0.002.
    #[serde(default = "d_gyro_n")]
    pub gyro_noise_rps: f64,
    /// Gyro bias, rad/s, body x, y, z. Default 0.
    #[serde(default)]
    pub gyro_bias_rps: [f64; 3],
    /// Accelerometer noise 1σ, m/s². Default 0.05.
    #[serde(default = "d_acc_n")]
    pub accel_noise_mps2: f64,
    /// Accelerometer bias, m/s², body x, y, z. Default 0.
    #[serde(default)]
    pub accel_bias_mps2: [f64; 3],
    /// Attitude (AHRS) noise 1σ, rad. Default 0.002.
    #[serde(default = "d_att_n")]
    pub attitude_noise_rad: f64,
    /// Airspeed noise 1σ, m/s. Default 0.2.
    #[serde(default = "d_as_n")]
    pub airspeed_noise_mps: f64,
    /// Airspeed bias, m/s. Default 0.
    #[serde(default)]
    pub airspeed_bias_mps: f64,
    /// Barometric altitude noise 1σ, m. Default 0.3.
    #[serde(default = "d_baro_n")]
    pub baro_noise_m: f64,
    /// Barometric altitude bias, m. Default 0.
    #[serde(default)]
    pub baro_bias_m: f64,
    /// Flow angle (α, β vane) noise 1σ, rad. Default 0.005.
    #[serde(default = "d_vane_n")]
    pub vane_noise_rad: f64,
    /// GPS position noise 1σ per axis, m. Default 1.
    #[serde(default = "d_gps_p")]
    pub gps_position_noise_m: f64,
    /// GPS velocity noise 1σ per axis, m/s. Default 0.1.
    #[serde(default = "d_gps_v")]
    pub gps_velocity_noise_mps: f64,
    /// GPS fix rate, Hz. Default 10.
    #[serde(default = "d_gps_rate")]
    pub gps_rate_hz: f64,
    /// GPS latency: a fix reports the state this long ago, s. Default 0.1.
    #[serde(default = "d_gps_delay")]
    pub gps_delay_s: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            gyro_noise_rps: d_gyro_n(),
            gyro_bias_rps: [0.0; 3],
            accel_noise_mps2: d_acc_n(),
            accel_bias_mps2: [0.0; 3],
            attitude_noise_rad: d_att_n(),
            airspeed_noise_mps: d_as_n(),
            airspeed_bias_mps: 0.0,
            baro_noise_m: d_baro_n(),
            baro_bias_m: 0.0,
            vane_noise_rad: d_vane_n(),
            gps_position_noise_m: d_gps_p(),
            gps_velocity_noise_mps: d_gps_v(),
            gps_rate_hz: d_gps_rate(),
            gps_delay_s: d_gps_delay(),
        }
    }
}

fn d_rho0() -> f64 {
    1.225
}
fn d_g() -> f64 {
    9.80665
}
fn d_stall() -> f64 {
    18.0
}
fn d_stall_rate() -> f64 {
    50.0
}
fn d_tmax() -> f64 {
    250.0
}
fn d_ttau() -> f64 {
    0.25
}
fn d_lim() -> f64 {
    20.0
}
fn d_rate() -> f64 {
    200.0
}
fn d_lag() -> f64 {
    0.02
}
fn d_rate_hz() -> f64 {
    1000.0
}
fn d_gyro_n() -> f64 {
    0.002
}
fn d_acc_n() -> f64 {
    0.05
}
fn d_att_n() -> f64 {
    0.002
}
fn d_as_n() -> f64 {
    0.2
}
fn d_baro_n() -> f64 {
    0.3
}
fn d_vane_n() -> f64 {
    0.005
}
fn d_gps_p() -> f64 {
    1.0
}
fn d_gps_v() -> f64 {
    0.1
}
fn d_gps_rate() -> f64 {
    10.0
}
fn d_gps_delay() -> f64 {
    0.1
}
