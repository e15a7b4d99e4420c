//! Outer loop: course χ (first order, ν = χ̇), altitude h (second order, ν = ḧ) and airspeed
//! V (first order, ν = V̇), each a hedged reference model, PD on its error and the outer
//! network's output.
//!
//! Inversion: bank `φ_c = atan(V·ν_χ/g)`, lift for `ν_h` → α → pitch `θ_c = θ + (α_c − α)·cosφ`,
//! thrust `T_c = m(ν_V + g·sinγ) + D̂`. Hedge: the same model evaluated at the bank, pitch
//! and (modelled) thrust actually achieved, so the outer reference model only moves as fast
//! as the inner loop and the engine let it.

use nalgebra::SVector;

use super::guidance::OuterCommand;
use super::model::{FlightCondition, NominalModel};
use super::nn::{NS, Network, NetworkGains};
use super::params::AutopilotParams;
use super::reference::{FirstOrder, SecondOrder};
use super::signals::{VehicleEstimate, course_of};
use crate::math::wrap_pi;

/// Outer network inputs (with the bias).
const OUTER_NX: usize = 12;

/// The outer loop's state: reference models, network, engine estimate, last pseudo-control.
#[derive(Debug, Clone)]
pub(super) struct OuterLoop {
    pub course: FirstOrder,
    pub altitude: SecondOrder,
    pub speed: FirstOrder,
    pub nn: Network<OUTER_NX, NS, 3>,
    /// The controller's model of the engine thrust, N.
    pub thrust_est_n: f64,
    prev_nu: [f64; 3],
}

/// The pseudo-control of one update: reference-model terms, errors, network output.
#[derive(Debug, Clone, Copy)]
struct PseudoControl {
    nu_rm_chi: f64,
    nu_rm_h: f64,
    nu_rm_v: f64,
    e_chi: f64,
    e_h: f64,
    e_hd: f64,
    e_v: f64,
    kd_h: f64,
    nu_ad: SVector<f64, 3>,
    nu_chi: f64,
    nu_h: f64,
    nu_v: f64,
}

/// What the outer loop gives the inner loop and the engine, and its diagnostics.
#[derive(Debug, Clone, Copy)]
pub(super) struct OuterOutput {
    /// Commanded bank, rad.
    pub phi_c: f64,
    /// Commanded pitch, rad.
    pub theta_c: f64,
    /// Commanded thrust, N.
    pub thrust_c: f64,
    /// Throttle, [0, 1].
    pub throttle: f64,
    /// Hedge signals (course, altitude, airspeed channels).
    pub hedge: [f64; 3],
    /// Network outputs.
    pub nu_ad: [f64; 3],
}

impl OuterLoop {
    /// Reference models and network from the gains (`g`: the model's gravity).
    pub(super) fn new(p: &AutopilotParams, g: f64) -> Self {
        let gains = NetworkGains {
            gamma_w: p.outer_gamma_w,
            gamma_v: p.outer_gamma_v,
            kappa: p.outer_kappa,
            activation: 1.0,
            max_weight_norm: 100.0,
        };
        Self {
            course: FirstOrder {
                k: p.course_ref_k_rps,
                rate_limit: 0.95 * g * p.bank_limit_deg.to_radians().tan() / 30.0,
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
            nn: Network::new(gains),
            thrust_est_n: 0.0,
            prev_nu: [0.0; 3],
        }
    }

    /// Seeds the reference models from the estimate and the engine model with `thrust_n`.
    pub(super) fn initialise(&mut self, est: &VehicleEstimate, thrust_n: f64) {
        self.course.y = course_of(est);
        self.altitude.y = -est.position_ned_m.z;
        self.altitude.y_dot = -est.velocity_ned_mps.z;
        self.speed.y = est.airspeed_mps;
        self.thrust_est_n = thrust_n;
    }

    /// One update: pseudo-control, inversion to attitude and thrust, engine model, hedge,
    /// reference-model step, adaptation. `inner_ref` is the inner loop's reference bank and
    /// pitch (the hedge's achieved attitude when it does not use the measured one).
    pub(super) fn update(
        &mut self,
        dt: f64,
        p: &AutopilotParams,
        m: &NominalModel,
        fc: &FlightCondition,
        oc: &OuterCommand,
        inner_ref: [f64; 2],
    ) -> OuterOutput {
        let tmax = m.max_thrust_at(fc.rho);
        let pc = self.pseudo_control(p, m, fc, oc, tmax);
        let (phi_c, theta_c, thrust_c, throttle) = invert(p, m, fc, &pc, tmax);
        self.engine(dt, m, throttle, tmax);
        let hedge = self.hedge(p, m, fc, &pc, inner_ref);
        self.course.advance(dt, pc.nu_rm_chi, hedge[0]);
        self.altitude.advance(dt, pc.nu_rm_h, hedge[1]);
        self.speed.advance(dt, pc.nu_rm_v, hedge[2]);
        if p.network_enabled {
            self.adapt(dt, &pc);
        }
        OuterOutput {
            phi_c,
            theta_c,
            thrust_c,
            throttle,
            hedge,
            nu_ad: [pc.nu_ad[0], pc.nu_ad[1], pc.nu_ad[2]],
        }
    }

    /// Reference models, PD on their errors, network output: `ν = ν_rm + PD − ν_ad`.
    fn pseudo_control(
        &mut self,
        p: &AutopilotParams,
        m: &NominalModel,
        fc: &FlightCondition,
        oc: &OuterCommand,
        tmax: f64,
    ) -> PseudoControl {
        let g = m.g;
        let (phi, theta) = (fc.phi, fc.theta);
        let (v_air, gamma, hdot) = (fc.v_air, fc.gamma, fc.hdot);
        self.course.rate_limit = 0.95 * g * p.bank_limit_deg.to_radians().tan() / v_air;
        let nu_rm_chi = self.course.nu(oc.chi_c, oc.chi_dot_c);
        let nu_rm_h = self.altitude.nu(oc.h_c, oc.hdot_c, oc.hddot_c);
        let nu_rm_v = self.speed.nu(oc.v_c, 0.0);
        let e_chi = wrap_pi(self.course.y - fc.chi);
        let e_h = self.altitude.y - fc.h;
        let e_hd = self.altitude.y_dot - hdot;
        let e_v = self.speed.y - fc.airspeed_mps;
        let kp_h = p.altitude_pd_wn_rps * p.altitude_pd_wn_rps;
        let kd_h = 2.0 * p.altitude_pd_zeta * p.altitude_pd_wn_rps;
        let outer_in = [
            (fc.airspeed_mps - 30.0) / 10.0,
            gamma * 5.0,
            phi,
            theta * 2.0,
            hdot / 5.0,
            self.thrust_est_n / tmax.max(1.0),
            (g * phi.tan() / v_air) * 3.0,
            e_h / 10.0,
            self.prev_nu[0] * 3.0,
            self.prev_nu[1] / 2.0,
            self.prev_nu[2],
        ];
        let nu_ad = if p.network_enabled {
            self.nn.forward(&outer_in)
        } else {
            SVector::<f64, 3>::zeros()
        };
        let nu_chi = nu_rm_chi + p.course_pd_k_rps * e_chi - nu_ad[0];
        let nu_h = nu_rm_h + kp_h * e_h + kd_h * e_hd - nu_ad[1];
        let nu_v = nu_rm_v + p.speed_pd_k_rps * e_v - nu_ad[2];
        self.prev_nu = [nu_chi, nu_h, nu_v];
        PseudoControl {
            nu_rm_chi,
            nu_rm_h,
            nu_rm_v,
            e_chi,
            e_h,
            e_hd,
            e_v,
            kd_h,
            nu_ad,
            nu_chi,
            nu_h,
            nu_v,
        }
    }

    /// Engine model: first-order lag of the saturated command.
    fn engine(&mut self, dt: f64, m: &NominalModel, throttle: f64, tmax: f64) {
        let lag = if m.thrust_tau_s > 1e-9 {
            1.0 - (-dt / m.thrust_tau_s).exp()
        } else {
            1.0
        };
        self.thrust_est_n += (throttle * tmax - self.thrust_est_n) * lag;
    }

    /// Outer hedge: the outer model evaluated at the bank and pitch the inner loop achieves
    /// (measured, or its hedged reference model: what the inner loop can deliver given the
    /// servo limits, free of measurement noise) and the modelled engine thrust.
    fn hedge(
        &self,
        p: &AutopilotParams,
        m: &NominalModel,
        fc: &FlightCondition,
        pc: &PseudoControl,
        inner_ref: [f64; 2],
    ) -> [f64; 3] {
        let g = m.g;
        let (phi, theta) = (fc.phi, fc.theta);
        let (qs, sg, cg, v_air) = (fc.qs, fc.sg, fc.cg, fc.v_air);
        let (phi_a, theta_a) = if p.outer_hedge_measured_attitude {
            (phi, theta)
        } else {
            (inner_ref[0], inner_ref[1])
        };
        let cphi_a = phi_a.cos();
        let chi_dot_hat = g * phi_a.tan() / v_air;
        let alpha_hat = (fc.alpha_rad + (theta_a - theta) * cphi_a).clamp(-0.4, 0.4);
        let cl_hat = m.lift0_eff + m.lift_slope_eff * alpha_hat;
        let hddot_hat = qs * cl_hat * cphi_a * cg / m.mass_kg - g;
        let drag_hat = qs * (m.aero.drag_0 + m.aero.drag_induced_k * cl_hat * cl_hat);
        let vdot_hat = (self.thrust_est_n - drag_hat) / m.mass_kg - g * sg;
        [
            pc.nu_chi - chi_dot_hat,
            pc.nu_h - hddot_hat,
            pc.nu_v - vdot_hat,
        ]
    }

    /// Network adaptation on the scaled tracking errors.
    fn adapt(&mut self, dt: f64, pc: &PseudoControl) {
        let (e_chi, e_h, e_hd, e_v, kd_h) = (pc.e_chi, pc.e_h, pc.e_hd, pc.e_v, pc.kd_h);
        let r = SVector::<f64, 3>::new(e_chi * 3.0, (0.5 * kd_h * e_h + e_hd) / 5.0, e_v / 2.0);
        let en =
            (e_chi * e_chi + (e_h / 10.0).powi(2) + (e_hd / 5.0).powi(2) + (e_v / 2.0).powi(2))
                .sqrt();
        self.nn.adapt(dt, &r, en);
    }
}

/// Inversion of the pseudo-control to bank, pitch and thrust and the throttle for it:
/// `(φ_c, θ_c, T_c, throttle)`.
fn invert(
    p: &AutopilotParams,
    m: &NominalModel,
    fc: &FlightCondition,
    pc: &PseudoControl,
    tmax: f64,
) -> (f64, f64, f64, f64) {
    let g = m.g;
    let (theta, cphi, cphi_g) = (fc.theta, fc.cphi, fc.cphi_g);
    let (qs, sg, cg, v_air) = (fc.qs, fc.sg, fc.cg, fc.v_air);
    let bank_lim = p.bank_limit_deg.to_radians();
    let phi_c = (v_air * pc.nu_chi / g).atan().clamp(-bank_lim, bank_lim);
    let lift_req = m.mass_kg * (pc.nu_h + g * cg) / (cphi_g * cg.max(0.5));
    let cl_req = lift_req / qs;
    let [amin, amax] = p.alpha_range_deg;
    let alpha_c =
        ((cl_req - m.lift0_eff) / m.lift_slope_eff).clamp(amin.to_radians(), amax.to_radians());
    let pitch_lim = p.pitch_limit_deg.to_radians();
    // Pitch by the angle-of-attack deficit against the measured α (so a vertical gust
    // is inverted at once rather than left to the PD).
    let theta_c = (theta + (alpha_c - fc.alpha_rad) * cphi).clamp(-pitch_lim, pitch_lim);
    let cl_est = m.lift0_eff + m.lift_slope_eff * alpha_c;
    let drag_est = qs * (m.aero.drag_0 + m.aero.drag_induced_k * cl_est * cl_est);
    let thrust_c = m.mass_kg * (pc.nu_v + g * sg) + drag_est;
    let throttle = if tmax > 1e-6 {
        (thrust_c / tmax).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (phi_c, theta_c, thrust_c, throttle)
}
