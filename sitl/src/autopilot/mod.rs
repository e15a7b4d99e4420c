//! Neural-network adaptive autopilot with pseudo-control hedging (Johnson, Calise, Kannan).
//!
//! Two cascaded loops, each: hedged reference model → PD on the reference-model error →
//! single-hidden-layer network (e-modification) → approximate dynamic inversion → the
//! controller's own model of what the "actuator" achieves → hedge signal back into the
//! reference model.
//!
//! * Guidance (pure geometry, no adaptation): a [`TrajectoryCommand`] with a path position
//!   and velocity becomes a course command by a vector field on the cross-track error, an
//!   airspeed command corrected for along-track error, and an altitude command; a command
//!   without position is flown as course (= commanded heading), altitude and airspeed.
//! * Outer loop, channels course χ (first order, ν = χ̇), altitude h (second order, ν = ḧ)
//!   and airspeed V (first order, ν = V̇). Inversion: bank `φ_c = atan(V·ν_χ/g)`, lift for
//!   `ν_h` → α → pitch `θ_c = γ + α·cosφ`, thrust `T_c = m(ν_V + g·sinγ) + D̂`. Hedge: the
//!   same model evaluated at the bank, pitch and (modelled) thrust actually achieved, so
//!   the outer reference model only moves as fast as the inner loop and the engine let it.
//! * Inner loop, channels roll φ and pitch θ (second order) and yaw rate r (first order,
//!   command `g·sinφ·cosθ/V + k_β·β` for coordination). Inversion `δ = B̂⁻¹(ν − Â)` with
//!   the nominal derivatives; hedge `ν_h = B̂(δ_cmd − δ̂)`, `δ̂` from the controller's own
//!   servo model (position and rate limits, lag).
//!
//! Angles in rad, SI units, the crate's surface sign convention on the outputs.

mod nn;
mod reference;

use nalgebra::{Matrix3, SVector, Vector3};
use serde::Deserialize;

pub use nn::{Network, NetworkGains};
pub use reference::{FirstOrder, SecondOrder};

use crate::actuator::Actuator;
use crate::math::{quat_to_euler, wrap_pi};
use crate::params::{AircraftParams, ParamsError};
use crate::plant::{Plant, PlantInputs};
use crate::sensors::Measurements;

/// Autopilot gains and limits (the `[autopilot]` section of an aircraft file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutopilotParams {
    /// Controller rate, Hz. Default 100.
    pub rate_hz: f64,
    /// Adaptive networks on (false: dynamic inversion + PD + hedging only). Default true.
    pub network_enabled: bool,
    /// Bank limit, deg. Default 30.
    pub bank_limit_deg: f64,
    /// Bank rate limit of the roll reference model, deg/s. Default 45.
    pub bank_rate_limit_dps: f64,
    /// Pitch attitude limit, deg. Default 20.
    pub pitch_limit_deg: f64,
    /// Angle-of-attack command range, deg. Default [-4, 12].
    pub alpha_range_deg: [f64; 2],
    /// Climb/descent rate limit of the altitude reference model, m/s. Default 3.
    pub climb_rate_limit_mps: f64,
    /// Vertical acceleration limit of the altitude reference model, m/s². Default 2.
    pub vertical_accel_limit_mps2: f64,
    /// Airspeed rate limit of the speed reference model, m/s². Default 1.5.
    pub speed_rate_limit_mps2: f64,
    /// Roll and pitch reference-model natural frequency, rad/s. Default 3.5.
    pub attitude_ref_wn_rps: f64,
    /// Roll and pitch reference-model damping. Default 0.9.
    pub attitude_ref_zeta: f64,
    /// Roll and pitch PD natural frequency, rad/s. Default 4.
    pub attitude_pd_wn_rps: f64,
    /// Roll and pitch PD damping. Default 0.8.
    pub attitude_pd_zeta: f64,
    /// Yaw-rate reference bandwidth, 1/s. Default 4.
    pub yaw_ref_k_rps: f64,
    /// Yaw-rate proportional gain, 1/s. Default 5.
    pub yaw_pd_k_rps: f64,
    /// Sideslip to yaw-rate command gain, 1/s. Default 1.5.
    pub sideslip_gain_rps: f64,
    /// Course reference bandwidth, 1/s. Default 0.8.
    pub course_ref_k_rps: f64,
    /// Course proportional gain, 1/s. Default 1.0.
    pub course_pd_k_rps: f64,
    /// Altitude reference natural frequency, rad/s. Default 0.5.
    pub altitude_ref_wn_rps: f64,
    /// Altitude reference damping. Default 0.9.
    pub altitude_ref_zeta: f64,
    /// Altitude PD natural frequency, rad/s. Default 0.7.
    pub altitude_pd_wn_rps: f64,
    /// Altitude PD damping. Default 0.9.
    pub altitude_pd_zeta: f64,
    /// Airspeed reference bandwidth, 1/s. Default 0.5.
    pub speed_ref_k_rps: f64,
    /// Airspeed proportional gain, 1/s. Default 0.8.
    pub speed_pd_k_rps: f64,
    /// Cross-track distance at which the course correction reaches half its maximum, m.
    /// Default 40.
    pub cross_track_scale_m: f64,
    /// Largest course correction toward the path, deg. Default 60.
    pub intercept_angle_deg: f64,
    /// Along-track error to airspeed correction, 1/s. Default 0.05.
    pub along_track_gain_rps: f64,
    /// Largest airspeed correction for along-track error, m/s. Default 3.
    pub along_track_speed_limit_mps: f64,
    /// Airspeed reduction while the course error is large (full at 90° and beyond), m/s:
    /// tightens the turns that recover from a sharp command. Default 3.
    pub turn_slowdown_mps: f64,
    /// Outer hedge from the measured attitude (true) or from the inner loop's hedged
    /// reference model (false). Default true.
    pub outer_hedge_measured_attitude: bool,
    /// Inner network output-layer rate Γ_W. Default 10.
    pub inner_gamma_w: f64,
    /// Inner network hidden-layer rate Γ_V. Default 2.
    pub inner_gamma_v: f64,
    /// Inner network e-modification κ. Default 0.1.
    pub inner_kappa: f64,
    /// Outer network output-layer rate Γ_W. Default 2.
    pub outer_gamma_w: f64,
    /// Outer network hidden-layer rate Γ_V. Default 0.5.
    pub outer_gamma_v: f64,
    /// Outer network e-modification κ. Default 0.1.
    pub outer_kappa: f64,
    /// Dynamic pressure floor of the inversion, Pa (guards B̂ at low speed). Default 50.
    pub min_qbar_pa: f64,
}

impl Default for AutopilotParams {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            network_enabled: true,
            bank_limit_deg: 30.0,
            bank_rate_limit_dps: 45.0,
            pitch_limit_deg: 20.0,
            alpha_range_deg: [-4.0, 12.0],
            climb_rate_limit_mps: 3.0,
            vertical_accel_limit_mps2: 2.0,
            speed_rate_limit_mps2: 1.5,
            attitude_ref_wn_rps: 3.5,
            attitude_ref_zeta: 0.9,
            attitude_pd_wn_rps: 4.0,
            attitude_pd_zeta: 0.8,
            yaw_ref_k_rps: 4.0,
            yaw_pd_k_rps: 5.0,
            sideslip_gain_rps: 1.5,
            course_ref_k_rps: 0.8,
            course_pd_k_rps: 1.0,
            altitude_ref_wn_rps: 0.5,
            altitude_ref_zeta: 0.9,
            altitude_pd_wn_rps: 0.7,
            altitude_pd_zeta: 0.9,
            speed_ref_k_rps: 0.5,
            speed_pd_k_rps: 0.8,
            cross_track_scale_m: 40.0,
            intercept_angle_deg: 60.0,
            along_track_gain_rps: 0.05,
            along_track_speed_limit_mps: 3.0,
            turn_slowdown_mps: 3.0,
            outer_hedge_measured_attitude: true,
            inner_gamma_w: 10.0,
            inner_gamma_v: 2.0,
            inner_kappa: 0.1,
            outer_gamma_w: 2.0,
            outer_gamma_v: 0.5,
            outer_kappa: 0.1,
            min_qbar_pa: 50.0,
        }
    }
}

impl AutopilotParams {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let pos: [(&'static str, f64); 27] = [
            ("autopilot.rate_hz", self.rate_hz),
            ("autopilot.bank_limit_deg", self.bank_limit_deg),
            ("autopilot.bank_rate_limit_dps", self.bank_rate_limit_dps),
            ("autopilot.pitch_limit_deg", self.pitch_limit_deg),
            ("autopilot.climb_rate_limit_mps", self.climb_rate_limit_mps),
            (
                "autopilot.vertical_accel_limit_mps2",
                self.vertical_accel_limit_mps2,
            ),
            (
                "autopilot.speed_rate_limit_mps2",
                self.speed_rate_limit_mps2,
            ),
            ("autopilot.attitude_ref_wn_rps", self.attitude_ref_wn_rps),
            ("autopilot.attitude_ref_zeta", self.attitude_ref_zeta),
            ("autopilot.attitude_pd_wn_rps", self.attitude_pd_wn_rps),
            ("autopilot.attitude_pd_zeta", self.attitude_pd_zeta),
            ("autopilot.yaw_ref_k_rps", self.yaw_ref_k_rps),
            ("autopilot.yaw_pd_k_rps", self.yaw_pd_k_rps),
            ("autopilot.course_ref_k_rps", self.course_ref_k_rps),
            ("autopilot.course_pd_k_rps", self.course_pd_k_rps),
            ("autopilot.altitude_ref_wn_rps", self.altitude_ref_wn_rps),
            ("autopilot.altitude_ref_zeta", self.altitude_ref_zeta),
            ("autopilot.altitude_pd_wn_rps", self.altitude_pd_wn_rps),
            ("autopilot.altitude_pd_zeta", self.altitude_pd_zeta),
            ("autopilot.speed_ref_k_rps", self.speed_ref_k_rps),
            ("autopilot.speed_pd_k_rps", self.speed_pd_k_rps),
            ("autopilot.cross_track_scale_m", self.cross_track_scale_m),
            ("autopilot.intercept_angle_deg", self.intercept_angle_deg),
            ("autopilot.min_qbar_pa", self.min_qbar_pa),
            (
                "autopilot.along_track_speed_limit_mps",
                self.along_track_speed_limit_mps,
            ),
            ("autopilot.bank_limit_deg", 89.0 - self.bank_limit_deg),
            (
                "autopilot.intercept_angle_deg",
                90.0 - self.intercept_angle_deg,
            ),
        ];
        for (field, value) in pos {
            if !(value.is_finite() && value > 0.0) {
                return Err(ParamsError::Invalid {
                    field,
                    value,
                    reason: "must be finite and > 0 (bank < 89 deg, intercept < 90 deg)",
                });
            }
        }
        let nonneg: [(&'static str, f64); 9] = [
            ("autopilot.turn_slowdown_mps", self.turn_slowdown_mps),
            ("autopilot.sideslip_gain_rps", self.sideslip_gain_rps),
            ("autopilot.along_track_gain_rps", self.along_track_gain_rps),
            ("autopilot.inner_gamma_w", self.inner_gamma_w),
            ("autopilot.inner_gamma_v", self.inner_gamma_v),
            ("autopilot.inner_kappa", self.inner_kappa),
            ("autopilot.outer_gamma_w", self.outer_gamma_w),
            ("autopilot.outer_gamma_v", self.outer_gamma_v),
            ("autopilot.outer_kappa", self.outer_kappa),
        ];
        for (field, value) in nonneg {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ParamsError::Invalid {
                    field,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        let [lo, hi] = self.alpha_range_deg;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(ParamsError::Invalid {
                field: "autopilot.alpha_range_deg",
                value: lo,
                reason: "must be finite with min < max",
            });
        }
        Ok(())
    }
}

/// A trajectory command in the style of the seed's ExtMan1 (the bus message maps onto it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryCommand {
    /// Point on the path to be at now, NED, m (None: fly heading/altitude/airspeed only).
    pub position_ned_m: Option<Vector3<f64>>,
    /// Path velocity at that point, NED, m/s (gives the path direction; needed with
    /// a position).
    pub velocity_ned_mps: Option<Vector3<f64>>,
    /// Path acceleration, NED, m/s² (its vertical part feeds the altitude channel
    /// forward; zero when not given).
    pub acceleration_ned_mps2: Vector3<f64>,
    /// Heading (flown as course), rad; used when there is no path position.
    pub heading_rad: f64,
    /// Heading rate feed-forward, rad/s.
    pub heading_rate_rps: f64,
    /// Altitude, m (ignored when a path position gives it).
    pub altitude_m: f64,
    /// Altitude rate feed-forward, m/s.
    pub altitude_rate_mps: f64,
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
}

impl TrajectoryCommand {
    /// Hold a heading, altitude and airspeed.
    pub fn hold(heading_rad: f64, altitude_m: f64, airspeed_mps: f64) -> Self {
        Self {
            position_ned_m: None,
            velocity_ned_mps: None,
            acceleration_ned_mps2: Vector3::zeros(),
            heading_rad,
            heading_rate_rps: 0.0,
            altitude_m,
            altitude_rate_mps: 0.0,
            airspeed_mps,
        }
    }
}

/// The measured vehicle state the autopilot flies on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleEstimate {
    /// Position NED, m.
    pub position_ned_m: Vector3<f64>,
    /// Inertial velocity NED, m/s.
    pub velocity_ned_mps: Vector3<f64>,
    /// Roll, pitch, yaw, rad.
    pub euler_rad: [f64; 3],
    /// Body rates, rad/s.
    pub rates_body_rps: Vector3<f64>,
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
    /// Angle of attack, rad.
    pub alpha_rad: f64,
    /// Sideslip, rad.
    pub beta_rad: f64,
}

impl VehicleEstimate {
    /// The plant's true state (perfect sensors).
    pub fn from_truth(plant: &Plant) -> Self {
        let x = plant.state();
        let ad = plant.air_data();
        Self {
            position_ned_m: x.position_ned_m,
            velocity_ned_mps: x.velocity_ned_mps(),
            euler_rad: quat_to_euler(&x.attitude),
            rates_body_rps: x.rates_body_rps,
            airspeed_mps: ad.airspeed_mps,
            alpha_rad: ad.alpha_rad,
            beta_rad: ad.beta_rad,
        }
    }

    /// Updates an estimate from one sensor sampling: attitude and rates from the IMU, air
    /// data from the air-data sensors, position and velocity from a new GPS fix
    /// (propagated over its latency with the fix velocity). A missing reading keeps the
    /// previous value (dead reckoning of the position on the last velocity).
    pub fn update_from_measurements(&mut self, m: &Measurements, dt: f64) {
        if let Some(imu) = m.imu {
            self.euler_rad = imu.euler_rad;
            self.rates_body_rps = imu.gyro_rps;
        }
        if let Some(ad) = m.air_data {
            self.airspeed_mps = ad.airspeed_mps;
            self.alpha_rad = ad.alpha_rad;
            self.beta_rad = ad.beta_rad;
        }
        match m.gps {
            Some(fix) => {
                let latency = (m.time_s - fix.valid_at_s).max(0.0);
                self.velocity_ned_mps = fix.velocity_ned_mps;
                self.position_ned_m = fix.position_ned_m + fix.velocity_ned_mps * latency;
            }
            None => {
                if dt.is_finite() && dt > 0.0 {
                    self.position_ned_m += self.velocity_ned_mps * dt;
                }
            }
        }
        if let Some(ad) = m.air_data {
            // Barometric altitude for the vertical channel: smoother than GPS.
            self.position_ned_m.z = -ad.altitude_m;
        }
    }

    fn is_finite(&self) -> bool {
        self.position_ned_m.iter().all(|v| v.is_finite())
            && self.velocity_ned_mps.iter().all(|v| v.is_finite())
            && self.euler_rad.iter().all(|v| v.is_finite())
            && self.rates_body_rps.iter().all(|v| v.is_finite())
            && self.airspeed_mps.is_finite()
            && self.alpha_rad.is_finite()
            && self.beta_rad.is_finite()
    }
}

/// What the autopilot did in its last update (for logs and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AutopilotStatus {
    /// Commanded course (after guidance), rad.
    pub course_cmd_rad: f64,
    /// Commanded altitude, m.
    pub altitude_cmd_m: f64,
    /// Commanded airspeed, m/s.
    pub airspeed_cmd_mps: f64,
    /// Signed cross-track error to the commanded path (right of path positive), m.
    pub cross_track_m: f64,
    /// Outer reference model (course rad, altitude m, airspeed m/s).
    pub outer_ref: [f64; 3],
    /// Outer hedge signals (course, altitude, airspeed channels).
    pub outer_hedge: [f64; 3],
    /// Outer network outputs.
    pub outer_nu_ad: [f64; 3],
    /// Attitude commanded by the outer loop (bank, pitch), rad.
    pub attitude_cmd_rad: [f64; 2],
    /// Thrust commanded, N.
    pub thrust_cmd_n: f64,
    /// Inner reference model (roll rad, pitch rad, yaw rate rad/s).
    pub inner_ref: [f64; 3],
    /// Inner tracking error reference − measured (roll rad, pitch rad, yaw rate rad/s).
    pub inner_error: [f64; 3],
    /// Inner hedge signals (body angular acceleration), rad/s².
    pub inner_hedge: [f64; 3],
    /// Inner network outputs, rad/s².
    pub inner_nu_ad: [f64; 3],
    /// Surface commands from the inversion before clamping (aileron, elevator, rudder), rad.
    pub surface_raw_rad: [f64; 3],
    /// Weight norms: inner W, inner V, outer W, outer V.
    pub weight_norms: [f64; 4],
}

/// Outputs to the plant.
pub type ActuatorCommands = PlantInputs;

const INNER_NX: usize = 15;
const OUTER_NX: usize = 12;
const NS: usize = 9;

/// Nominal model the controller inverts (a copy of the aircraft file's values: a plant
/// with model errors keeps its own).
#[derive(Debug, Clone)]
struct ControllerModel {
    mass_kg: f64,
    g: f64,
    area: f64,
    span: f64,
    chord: f64,
    inertia: Matrix3<f64>,
    inertia_inv: Matrix3<f64>,
    aero: crate::params::AeroParams,
    lift0_eff: f64,
    lift_slope_eff: f64,
    rho0: f64,
    max_thrust_n: f64,
    thrust_tau_s: f64,
}

/// The autopilot.
#[derive(Debug, Clone)]
pub struct Autopilot {
    p: AutopilotParams,
    m: ControllerModel,
    // Outer loop.
    course: FirstOrder,
    altitude: SecondOrder,
    speed: FirstOrder,
    outer_nn: Network<OUTER_NX, NS, 3>,
    thrust_est_n: f64,
    // Inner loop.
    roll: SecondOrder,
    pitch: SecondOrder,
    yaw: FirstOrder,
    inner_nn: Network<INNER_NX, NS, 3>,
    aileron: Actuator,
    elevator: Actuator,
    rudder: Actuator,
    prev_nu_outer: [f64; 3],
    prev_nu_inner: [f64; 3],
    initialised: bool,
    last: ActuatorCommands,
    status: AutopilotStatus,
}

impl Autopilot {
    /// An autopilot for an aircraft (its nominal model and its `[autopilot]` section).
    pub fn new(aircraft: &AircraftParams) -> Self {
        let p = aircraft.autopilot.clone();
        let ms = &aircraft.mass;
        let inertia = Matrix3::new(
            ms.ixx_kgm2,
            0.0,
            -ms.ixz_kgm2,
            0.0,
            ms.iyy_kgm2,
            0.0,
            -ms.ixz_kgm2,
            0.0,
            ms.izz_kgm2,
        );
        let a = aircraft.aero.clone();
        let (lift0_eff, lift_slope_eff) = if a.pitch_de_per_rad.abs() > 1e-9 {
            (
                a.lift_0 - a.lift_de_per_rad * a.pitch_0 / a.pitch_de_per_rad,
                a.lift_alpha_per_rad
                    - a.lift_de_per_rad * a.pitch_alpha_per_rad / a.pitch_de_per_rad,
            )
        } else {
            (a.lift_0, a.lift_alpha_per_rad)
        };
        let m = ControllerModel {
            mass_kg: ms.mass_kg,
            g: aircraft.environment.gravity_mps2,
            area: aircraft.geometry.wing_area_m2,
            span: aircraft.geometry.span_m,
            chord: aircraft.geometry.chord_m,
            inertia,
            inertia_inv: inertia.try_inverse().unwrap_or_else(Matrix3::identity),
            aero: a,
            lift0_eff,
            lift_slope_eff: if lift_slope_eff.abs() > 0.1 {
                lift_slope_eff
            } else {
                4.0
            },
            rho0: aircraft.environment.sea_level_density_kgpm3,
            max_thrust_n: aircraft.propulsion.max_thrust_n,
            thrust_tau_s: aircraft.propulsion.thrust_time_constant_s,
        };
        let inner_gains = NetworkGains {
            gamma_w: p.inner_gamma_w,
            gamma_v: p.inner_gamma_v,
            kappa: p.inner_kappa,
            activation: 1.0,
            max_weight_norm: 100.0,
        };
        let outer_gains = NetworkGains {
            gamma_w: p.outer_gamma_w,
            gamma_v: p.outer_gamma_v,
            kappa: p.outer_kappa,
            activation: 1.0,
            max_weight_norm: 100.0,
        };
        let bank_rate = p.bank_rate_limit_dps.to_radians();
        let act = &aircraft.actuators;
        Self {
            course: FirstOrder {
                k: p.course_ref_k_rps,
                rate_limit: 0.95 * m.g * p.bank_limit_deg.to_radians().tan() / 30.0,
                wrap: true,
                y: 0.0,
            },
            altitude: SecondOrder {
                wn: p.altitude_ref_wn_rps,
                zeta: p.altitude_ref_zeta,
                rate_limit: p.climb_rate_limit_mps,
                accel_limit: p.vertical_accel_limit_mps2,
                wrap: false,
                y: 0.0,
                y_dot: 0.0,
            },
            speed: FirstOrder {
                k: p.speed_ref_k_rps,
                rate_limit: p.speed_rate_limit_mps2,
                wrap: false,
                y: 0.0,
            },
            outer_nn: Network::new(outer_gains),
            thrust_est_n: 0.0,
            roll: SecondOrder {
                wn: p.attitude_ref_wn_rps,
                zeta: p.attitude_ref_zeta,
                rate_limit: bank_rate,
                accel_limit: 4.0 * bank_rate * p.attitude_ref_wn_rps,
                wrap: true,
                y: 0.0,
                y_dot: 0.0,
            },
            pitch: SecondOrder {
                wn: p.attitude_ref_wn_rps,
                zeta: p.attitude_ref_zeta,
                rate_limit: 30f64.to_radians(),
                accel_limit: 4.0 * 30f64.to_radians() * p.attitude_ref_wn_rps,
                wrap: false,
                y: 0.0,
                y_dot: 0.0,
            },
            yaw: FirstOrder {
                k: p.yaw_ref_k_rps,
                rate_limit: 2.0,
                wrap: false,
                y: 0.0,
            },
            inner_nn: Network::new(inner_gains),
            aileron: Actuator::new(&act.aileron, 0.0),
            elevator: Actuator::new(&act.elevator, 0.0),
            rudder: Actuator::new(&act.rudder, 0.0),
            prev_nu_outer: [0.0; 3],
            prev_nu_inner: [0.0; 3],
            initialised: false,
            last: PlantInputs::default(),
            status: AutopilotStatus::default(),
            p,
            m,
        }
    }

    /// Controller step, s.
    pub fn dt(&self) -> f64 {
        1.0 / self.p.rate_hz
    }

    /// Turns the adaptive networks on or off (for comparison runs).
    pub fn set_network_enabled(&mut self, on: bool) {
        self.p.network_enabled = on;
    }

    /// Diagnostics of the last update.
    pub fn status(&self) -> &AutopilotStatus {
        &self.status
    }

    /// Seeds the reference models, servo and engine estimates from the current state and
    /// surface/throttle positions (call once before the first update, e.g. at trim).
    pub fn initialise(&mut self, est: &VehicleEstimate, surfaces: &PlantInputs) {
        let [phi, theta, _] = est.euler_rad;
        self.course.y = course_of(est);
        self.altitude.y = -est.position_ned_m.z;
        self.altitude.y_dot = -est.velocity_ned_mps.z;
        self.speed.y = est.airspeed_mps;
        self.roll.y = phi;
        self.roll.y_dot = 0.0;
        self.pitch.y = theta;
        self.pitch.y_dot = 0.0;
        self.yaw.y = est.rates_body_rps.z;
        self.aileron.position_rad = surfaces.aileron_rad;
        self.elevator.position_rad = surfaces.elevator_rad;
        self.rudder.position_rad = surfaces.rudder_rad;
        let rho = self.m.rho0 * crate::atmosphere::density_ratio(-est.position_ned_m.z);
        let tmax = self.m.max_thrust_n * rho / self.m.rho0;
        self.thrust_est_n = surfaces.throttle.clamp(0.0, 1.0) * tmax;
        self.last = *surfaces;
        self.initialised = true;
    }

    /// One controller update of `dt` seconds: command and measured state in, surface and
    /// throttle commands out. A non-finite estimate or command holds the last output.
    pub fn update(
        &mut self,
        dt: f64,
        cmd: &TrajectoryCommand,
        est: &VehicleEstimate,
    ) -> ActuatorCommands {
        if !(dt.is_finite() && dt > 0.0 && est.is_finite() && command_is_finite(cmd)) {
            return self.last;
        }
        if !self.initialised {
            let last = self.last;
            self.initialise(est, &last);
        }
        let m = self.m.clone();
        let p = &self.p;
        let g = m.g;
        let [phi, theta, _psi] = est.euler_rad;
        let (sphi, cphi) = phi.sin_cos();
        let cphi_g = cphi.max(0.3);
        let v_air = est.airspeed_mps.max(5.0);
        let h = -est.position_ned_m.z;
        let rho = m.rho0 * crate::atmosphere::density_ratio(h);
        let qbar = 0.5 * rho * est.airspeed_mps * est.airspeed_mps;
        let qs = qbar.max(p.min_qbar_pa) * m.area;
        let vg = est.velocity_ned_mps;
        let ground_speed = vg.norm().max(1.0);
        let gamma = (-vg.z / ground_speed).clamp(-1.0, 1.0).asin();
        let (sg, cg) = gamma.sin_cos();
        let chi = course_of(est);
        let hdot = -vg.z;
        let nn_on = p.network_enabled;

        // ---------- Guidance ----------
        let (chi_c, chi_dot_c, h_c, hdot_c, v_c, cross) =
            match (cmd.position_ned_m, cmd.velocity_ned_mps) {
                (Some(pc), Some(vc)) if vc.x.hypot(vc.y) > 0.5 => {
                    let chi_p = vc.y.atan2(vc.x);
                    let (sp, cp) = chi_p.sin_cos();
                    let d = est.position_ned_m - pc;
                    let cross = -sp * d.x + cp * d.y;
                    let along = cp * d.x + sp * d.y; // + ahead of the command point
                    let corr = p.intercept_angle_deg.to_radians()
                        * (2.0 / std::f64::consts::PI)
                        * (cross / p.cross_track_scale_m).atan();
                    // Keep pace with the command point, but only when on the path and
                    // heading along it: far off the path a speed-up only widens the turns.
                    let on_path = 1.0 / (1.0 + (cross / p.cross_track_scale_m).powi(2));
                    let aligned = wrap_pi(chi - chi_p).cos().max(0.0);
                    let v_corr = (-p.along_track_gain_rps * along).clamp(
                        -p.along_track_speed_limit_mps,
                        p.along_track_speed_limit_mps,
                    ) * on_path
                        * aligned;
                    (
                        wrap_pi(chi_p - corr),
                        cmd.heading_rate_rps,
                        -pc.z,
                        -vc.z,
                        cmd.airspeed_mps + v_corr
                            - p.turn_slowdown_mps
                                * (1.0 - wrap_pi(chi_p - corr - chi).cos()).min(1.0),
                        cross,
                    )
                }
                _ => (
                    wrap_pi(cmd.heading_rad),
                    cmd.heading_rate_rps,
                    cmd.altitude_m,
                    cmd.altitude_rate_mps,
                    cmd.airspeed_mps,
                    0.0,
                ),
            };

        // ---------- Outer loop ----------
        self.course.rate_limit = 0.95 * g * p.bank_limit_deg.to_radians().tan() / v_air;
        let nu_rm_chi = self.course.nu(chi_c, chi_dot_c);
        let nu_rm_h = self.altitude.nu(h_c, hdot_c, -cmd.acceleration_ned_mps2.z);
        let nu_rm_v = self.speed.nu(v_c, 0.0);
        let e_chi = wrap_pi(self.course.y - chi);
        let e_h = self.altitude.y - h;
        let e_hd = self.altitude.y_dot - hdot;
        let e_v = self.speed.y - est.airspeed_mps;
        let kp_h = p.altitude_pd_wn_rps * p.altitude_pd_wn_rps;
        let kd_h = 2.0 * p.altitude_pd_zeta * p.altitude_pd_wn_rps;
        let tmax = m.max_thrust_n * rho / m.rho0;
        let outer_in = [
            (est.airspeed_mps - 30.0) / 10.0,
            gamma * 5.0,
            phi,
            theta * 2.0,
            hdot / 5.0,
            self.thrust_est_n / tmax.max(1.0),
            (g * phi.tan() / v_air) * 3.0,
            e_h / 10.0,
            self.prev_nu_outer[0] * 3.0,
            self.prev_nu_outer[1] / 2.0,
            self.prev_nu_outer[2],
        ];
        let nu_ad_o = if nn_on {
            self.outer_nn.forward(&outer_in)
        } else {
            SVector::<f64, 3>::zeros()
        };
        let nu_chi = nu_rm_chi + p.course_pd_k_rps * e_chi - nu_ad_o[0];
        let nu_h = nu_rm_h + kp_h * e_h + kd_h * e_hd - nu_ad_o[1];
        let nu_v = nu_rm_v + p.speed_pd_k_rps * e_v - nu_ad_o[2];
        self.prev_nu_outer = [nu_chi, nu_h, nu_v];
        // Inversion to bank, pitch, thrust.
        let bank_lim = p.bank_limit_deg.to_radians();
        let phi_c = (v_air * nu_chi / g).atan().clamp(-bank_lim, bank_lim);
        let lift_req = m.mass_kg * (nu_h + g * cg) / (cphi_g * cg.max(0.5));
        let cl_req = lift_req / qs;
        let [amin, amax] = p.alpha_range_deg;
        let alpha_c =
            ((cl_req - m.lift0_eff) / m.lift_slope_eff).clamp(amin.to_radians(), amax.to_radians());
        let pitch_lim = p.pitch_limit_deg.to_radians();
        // Pitch by the angle-of-attack deficit against the measured α (so a vertical gust
        // is inverted at once rather than left to the PD).
        let theta_c = (theta + (alpha_c - est.alpha_rad) * cphi).clamp(-pitch_lim, pitch_lim);
        let cl_est = m.lift0_eff + m.lift_slope_eff * alpha_c;
        let drag_est = qs * (m.aero.drag_0 + m.aero.drag_induced_k * cl_est * cl_est);
        let thrust_c = m.mass_kg * (nu_v + g * sg) + drag_est;
        let throttle = if tmax > 1e-6 {
            (thrust_c / tmax).clamp(0.0, 1.0)
        } else {
            0.0
        };
        // Engine model: first-order lag of the saturated command.
        let lag = if m.thrust_tau_s > 1e-9 {
            1.0 - (-dt / m.thrust_tau_s).exp()
        } else {
            1.0
        };
        self.thrust_est_n += (throttle * tmax - self.thrust_est_n) * lag;
        // Outer hedge: the outer model evaluated at the bank and pitch the inner loop
        // achieves (its hedged reference model: what the inner loop can deliver given the
        // servo limits, free of measurement noise) and the modelled engine thrust.
        let (phi_a, theta_a) = if p.outer_hedge_measured_attitude {
            (phi, theta)
        } else {
            (self.roll.y, self.pitch.y)
        };
        let cphi_a = phi_a.cos();
        let chi_dot_hat = g * phi_a.tan() / v_air;
        let alpha_hat = (est.alpha_rad + (theta_a - theta) * cphi_a).clamp(-0.4, 0.4);
        let cl_hat = m.lift0_eff + m.lift_slope_eff * alpha_hat;
        let hddot_hat = qs * cl_hat * cphi_a * cg / m.mass_kg - g;
        let drag_hat = qs * (m.aero.drag_0 + m.aero.drag_induced_k * cl_hat * cl_hat);
        let vdot_hat = (self.thrust_est_n - drag_hat) / m.mass_kg - g * sg;
        let hedge_o = [nu_chi - chi_dot_hat, nu_h - hddot_hat, nu_v - vdot_hat];
        self.course.advance(dt, nu_rm_chi, hedge_o[0]);
        self.altitude.advance(dt, nu_rm_h, hedge_o[1]);
        self.speed.advance(dt, nu_rm_v, hedge_o[2]);
        if nn_on {
            let r = SVector::<f64, 3>::new(e_chi * 3.0, (0.5 * kd_h * e_h + e_hd) / 5.0, e_v / 2.0);
            let en =
                (e_chi * e_chi + (e_h / 10.0).powi(2) + (e_hd / 5.0).powi(2) + (e_v / 2.0).powi(2))
                    .sqrt();
            self.outer_nn.adapt(dt, &r, en);
        }

        // ---------- Inner loop ----------
        let w = est.rates_body_rps;
        let (pr, qr, rr) = (w.x, w.y, w.z);
        let ttheta = theta.tan().clamp(-3.0, 3.0);
        let phi_dot = pr + (qr * sphi + rr * cphi) * ttheta;
        let theta_dot = qr * cphi - rr * sphi;
        let nu_rm_phi = self.roll.nu(phi_c, 0.0, 0.0);
        let nu_rm_theta = self.pitch.nu(theta_c, 0.0, 0.0);
        let r_c = g * sphi * theta.cos() / v_air + p.sideslip_gain_rps * est.beta_rad;
        let nu_rm_r = self.yaw.nu(r_c, 0.0);
        let e_phi = wrap_pi(self.roll.y - phi);
        let e_phid = self.roll.y_dot - phi_dot;
        let e_th = self.pitch.y - theta;
        let e_thd = self.pitch.y_dot - theta_dot;
        let e_r = self.yaw.y - rr;
        let kp_a = p.attitude_pd_wn_rps * p.attitude_pd_wn_rps;
        let kd_a = 2.0 * p.attitude_pd_zeta * p.attitude_pd_wn_rps;
        let inner_in = [
            phi,
            theta * 2.0,
            pr,
            qr * 2.0,
            rr * 2.0,
            est.alpha_rad * 5.0,
            est.beta_rad * 5.0,
            (est.airspeed_mps - 30.0) / 10.0,
            self.aileron.position_rad * 3.0,
            self.elevator.position_rad * 3.0,
            self.rudder.position_rad * 3.0,
            self.prev_nu_inner[0] / 10.0,
            self.prev_nu_inner[1] / 10.0,
            self.prev_nu_inner[2] / 10.0,
        ];
        let nu_ad_i = if nn_on {
            self.inner_nn.forward(&inner_in)
        } else {
            SVector::<f64, 3>::zeros()
        };
        let nu_phi = nu_rm_phi + kp_a * e_phi + kd_a * e_phid - nu_ad_i[0];
        let nu_theta = nu_rm_theta + kp_a * e_th + kd_a * e_thd - nu_ad_i[1];
        let nu_r = nu_rm_r + p.yaw_pd_k_rps * e_r - nu_ad_i[2];
        // Euler-angle accelerations to body angular accelerations.
        let pdot_des = nu_phi;
        let rdot_des = nu_r;
        let qdot_des =
            (nu_theta + qr * phi_dot * sphi + rr * phi_dot * cphi + rdot_des * sphi) / cphi_g;
        let nu_body = Vector3::new(pdot_des, qdot_des, rdot_des);
        self.prev_nu_inner = [nu_phi, nu_theta, nu_r];
        // Controller's model: ω̇ = Â + B̂δ, δ = [δa, δe, δr].
        let a = &m.aero;
        let kb = m.span / (2.0 * v_air);
        let kc = m.chord / (2.0 * v_air);
        let moments = Vector3::new(
            qs * m.span
                * (a.roll_beta_per_rad * est.beta_rad
                    + a.roll_p_per_rad * pr * kb
                    + a.roll_r_per_rad * rr * kb),
            qs * m.chord
                * (a.pitch_0 + a.pitch_alpha_per_rad * est.alpha_rad + a.pitch_q_per_rad * qr * kc),
            qs * m.span
                * (a.yaw_beta_per_rad * est.beta_rad
                    + a.yaw_p_per_rad * pr * kb
                    + a.yaw_r_per_rad * rr * kb),
        );
        let a_hat = m.inertia_inv * (moments - w.cross(&(m.inertia * w)));
        let md = Matrix3::new(
            qs * m.span * a.roll_da_per_rad,
            0.0,
            qs * m.span * a.roll_dr_per_rad,
            0.0,
            qs * m.chord * a.pitch_de_per_rad,
            0.0,
            qs * m.span * a.yaw_da_per_rad,
            0.0,
            qs * m.span * a.yaw_dr_per_rad,
        );
        let b_hat = m.inertia_inv * md;
        let raw = match b_hat.try_inverse() {
            Some(bi) => bi * (nu_body - a_hat),
            None => Vector3::new(
                self.aileron.position_rad,
                self.elevator.position_rad,
                self.rudder.position_rad,
            ),
        };
        let raw = Vector3::new(
            finite_or(raw.x, self.aileron.position_rad),
            finite_or(raw.y, self.elevator.position_rad),
            finite_or(raw.z, self.rudder.position_rad),
        );
        let cmd_a = raw.x.clamp(-self.aileron.limit_rad, self.aileron.limit_rad);
        let cmd_e = raw
            .y
            .clamp(-self.elevator.limit_rad, self.elevator.limit_rad);
        let cmd_r = raw.z.clamp(-self.rudder.limit_rad, self.rudder.limit_rad);
        let est_a = self.aileron.step(dt, cmd_a);
        let est_e = self.elevator.step(dt, cmd_e);
        let est_r = self.rudder.step(dt, cmd_r);
        let hedge_b = b_hat * (raw - Vector3::new(est_a, est_e, est_r));
        let hedge_phi = hedge_b.x;
        let hedge_theta = hedge_b.y * cphi - hedge_b.z * sphi;
        let hedge_r = hedge_b.z;
        self.roll.advance(dt, nu_rm_phi, hedge_phi);
        self.pitch.advance(dt, nu_rm_theta, hedge_theta);
        self.yaw.advance(dt, nu_rm_r, hedge_r);
        if nn_on {
            let r =
                SVector::<f64, 3>::new(0.5 * kd_a * e_phi + e_phid, 0.5 * kd_a * e_th + e_thd, e_r);
            let en =
                (e_phi * e_phi + e_phid * e_phid + e_th * e_th + e_thd * e_thd + e_r * e_r).sqrt();
            self.inner_nn.adapt(dt, &r, en);
        }

        let (iw, iv) = self.inner_nn.weight_norms();
        let (ow, ov) = self.outer_nn.weight_norms();
        self.status = AutopilotStatus {
            course_cmd_rad: chi_c,
            altitude_cmd_m: h_c,
            airspeed_cmd_mps: v_c,
            cross_track_m: cross,
            outer_ref: [self.course.y, self.altitude.y, self.speed.y],
            outer_hedge: hedge_o,
            outer_nu_ad: [nu_ad_o[0], nu_ad_o[1], nu_ad_o[2]],
            attitude_cmd_rad: [phi_c, theta_c],
            thrust_cmd_n: thrust_c,
            inner_ref: [self.roll.y, self.pitch.y, self.yaw.y],
            inner_error: [e_phi, e_th, e_r],
            inner_hedge: [hedge_b.x, hedge_b.y, hedge_b.z],
            inner_nu_ad: [nu_ad_i[0], nu_ad_i[1], nu_ad_i[2]],
            surface_raw_rad: [raw.x, raw.y, raw.z],
            weight_norms: [iw, iv, ow, ov],
        };
        self.last = PlantInputs {
            elevator_rad: cmd_e,
            aileron_rad: cmd_a,
            rudder_rad: cmd_r,
            throttle,
        };
        self.last
    }
}

#[inline]
fn finite_or(x: f64, fallback: f64) -> f64 {
    if x.is_finite() { x } else { fallback }
}

fn course_of(est: &VehicleEstimate) -> f64 {
    let v = est.velocity_ned_mps;
    if v.x.hypot(v.y) > 1.0 {
        v.y.atan2(v.x)
    } else {
        est.euler_rad[2]
    }
}

fn command_is_finite(c: &TrajectoryCommand) -> bool {
    c.position_ned_m
        .is_none_or(|p| p.iter().all(|x| x.is_finite()))
        && c.velocity_ned_mps
            .is_none_or(|p| p.iter().all(|x| x.is_finite()))
        && c.acceleration_ned_mps2.iter().all(|x| x.is_finite())
        && c.heading_rad.is_finite()
        && c.heading_rate_rps.is_finite()
        && c.altitude_m.is_finite()
        && c.altitude_rate_mps.is_finite()
        && c.airspeed_mps.is_finite()
}
