//! The controller's nominal model of the aircraft (a copy of the aircraft file's values: a
//! plant with model errors keeps its own), the flight condition both loops invert at, and
//! the inner loop's angular-acceleration model `ω̇ = Â + B̂δ`.

use nalgebra::{Matrix3, Vector3};

use super::signals::{VehicleEstimate, course_of};
use crate::airframe::{
    AeroParams, EnvironmentParams, GeometryParams, MassParams, PropulsionParams,
};

/// Nominal model the controller inverts.
#[derive(Debug, Clone)]
pub struct NominalModel {
    pub(super) mass_kg: f64,
    pub(super) g: f64,
    pub(super) area: f64,
    pub(super) span: f64,
    pub(super) chord: f64,
    pub(super) inertia: Matrix3<f64>,
    pub(super) inertia_inv: Matrix3<f64>,
    pub(super) aero: AeroParams,
    pub(super) lift0_eff: f64,
    pub(super) lift_slope_eff: f64,
    pub(super) rho0: f64,
    pub(super) max_thrust_n: f64,
    pub(super) thrust_tau_s: f64,
}

impl NominalModel {
    /// The model of an aircraft from its vehicle sections. The lift curve is the trimmed
    /// one (the elevator's lift at the elevator that zeroes the pitch moment folded in).
    pub fn new(
        mass: &MassParams,
        geometry: &GeometryParams,
        aero: &AeroParams,
        environment: &EnvironmentParams,
        propulsion: &PropulsionParams,
    ) -> Self {
        let inertia = Matrix3::new(
            mass.ixx_kgm2,
            0.0,
            -mass.ixz_kgm2,
            0.0,
            mass.iyy_kgm2,
            0.0,
            -mass.ixz_kgm2,
            0.0,
            mass.izz_kgm2,
        );
        let a = aero.clone();
        let (lift0_eff, lift_slope_eff) = if a.pitch_de_per_rad.abs() > 1e-9 {
            (
                a.lift_0 - a.lift_de_per_rad * a.pitch_0 / a.pitch_de_per_rad,
                a.lift_alpha_per_rad
                    - a.lift_de_per_rad * a.pitch_alpha_per_rad / a.pitch_de_per_rad,
            )
        } else {
            (a.lift_0, a.lift_alpha_per_rad)
        };
        Self {
            mass_kg: mass.mass_kg,
            g: environment.gravity_mps2,
            area: geometry.wing_area_m2,
            span: geometry.span_m,
            chord: geometry.chord_m,
            inertia,
            inertia_inv: inertia.try_inverse().unwrap_or_else(Matrix3::identity),
            aero: a,
            lift0_eff,
            lift_slope_eff: if lift_slope_eff.abs() > 0.1 {
                lift_slope_eff
            } else {
                4.0
            },
            rho0: environment.sea_level_density_kgpm3,
            max_thrust_n: propulsion.max_thrust_n,
            thrust_tau_s: propulsion.thrust_time_constant_s,
        }
    }

    /// Thrust available at air density `rho`, N.
    pub(super) fn max_thrust_at(&self, rho: f64) -> f64 {
        self.max_thrust_n * rho / self.rho0
    }

    /// `Â` and `B̂` of `ω̇ = Â + B̂δ`, `δ = [δa, δe, δr]`, at the flight condition.
    pub(super) fn angular_accel_model(
        &self,
        fc: &FlightCondition,
        est: &VehicleEstimate,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let m = self;
        let (qs, v_air) = (fc.qs, fc.v_air);
        let w = est.rates_body_rps;
        let (pr, qr, rr) = (w.x, w.y, w.z);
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
        (a_hat, b_hat)
    }
}

/// The flight condition of one update, from the estimate: attitude, airspeed, density,
/// dynamic pressure, flight-path angle and course.
#[derive(Debug, Clone, Copy)]
pub(super) struct FlightCondition {
    /// Roll, rad.
    pub phi: f64,
    /// Pitch, rad.
    pub theta: f64,
    /// sin φ.
    pub sphi: f64,
    /// cos φ.
    pub cphi: f64,
    /// cos φ floored at 0.3 (the lift inversion's divisor).
    pub cphi_g: f64,
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
    /// Airspeed floored at 5 m/s (divisor), m/s.
    pub v_air: f64,
    /// Angle of attack, rad.
    pub alpha_rad: f64,
    /// Altitude, m.
    pub h: f64,
    /// Air density, kg/m³.
    pub rho: f64,
    /// Dynamic pressure (floored) times wing area, N.
    pub qs: f64,
    /// Flight-path angle, rad.
    pub gamma: f64,
    /// sin γ.
    pub sg: f64,
    /// cos γ.
    pub cg: f64,
    /// Course over ground, rad.
    pub chi: f64,
    /// Climb rate, m/s.
    pub hdot: f64,
}

impl FlightCondition {
    /// The condition of `est` for the model `m` (`min_qbar_pa`: dynamic pressure floor).
    pub(super) fn new(m: &NominalModel, min_qbar_pa: f64, est: &VehicleEstimate) -> Self {
        let [phi, theta, _psi] = est.euler_rad;
        let (sphi, cphi) = phi.sin_cos();
        let cphi_g = cphi.max(0.3);
        let v_air = est.airspeed_mps.max(5.0);
        let h = -est.position_ned_m.z;
        let rho = m.rho0 * crate::atmosphere::density_ratio(h);
        let qbar = 0.5 * rho * est.airspeed_mps * est.airspeed_mps;
        let qs = qbar.max(min_qbar_pa) * m.area;
        let vg = est.velocity_ned_mps;
        let ground_speed = vg.norm().max(1.0);
        let gamma = (-vg.z / ground_speed).clamp(-1.0, 1.0).asin();
        let (sg, cg) = gamma.sin_cos();
        let chi = course_of(est);
        let hdot = -vg.z;
        Self {
            phi,
            theta,
            sphi,
            cphi,
            cphi_g,
            airspeed_mps: est.airspeed_mps,
            v_air,
            alpha_rad: est.alpha_rad,
            h,
            rho,
            qs,
            gamma,
            sg,
            cg,
            chi,
            hdot,
        }
    }
}
