//! The autopilot's gains and limits: the `[autopilot]` section of an aircraft file.

use serde::Deserialize;

use crate::airframe::ParamsError;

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
