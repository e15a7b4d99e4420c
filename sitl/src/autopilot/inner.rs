//! Inner loop: roll φ and pitch θ (second order) and yaw rate r (first order, command
//! `g·sinφ·cosθ/V + k_β·β` for coordination), each a hedged reference model, PD on its error
//! and the inner network's output.
//!
//! Inversion `δ = B̂⁻¹(ν − Â)` with the nominal derivatives; hedge `ν_h = B̂(δ_cmd − δ̂)`,
//! `δ̂` from the controller's own servo model (position and rate limits, lag).

use nalgebra::{Matrix3, SVector, Vector3};

use super::model::{FlightCondition, NominalModel};
use super::nn::{NS, Network, NetworkGains};
use super::params::AutopilotParams;
use super::reference::{FirstOrder, SecondOrder};
use super::signals::{ActuatorCommands, VehicleEstimate};
use crate::actuator::Actuator;
use crate::airframe::ActuatorSetParams;
use crate::math::wrap_pi;

/// Inner network inputs (with the bias).
const INNER_NX: usize = 15;

/// The inner loop's state: reference models, network, servo model, last pseudo-control.
#[derive(Debug, Clone)]
pub(super) struct InnerLoop {
    pub roll: SecondOrder,
    pub pitch: SecondOrder,
    pub yaw: FirstOrder,
    pub nn: Network<INNER_NX, NS, 3>,
    aileron: Actuator,
    elevator: Actuator,
    rudder: Actuator,
    prev_nu: [f64; 3],
}

/// The pseudo-control of one update: reference-model terms, errors, network output, and
/// the body angular acceleration wanted.
#[derive(Debug, Clone, Copy)]
struct PseudoControl {
    nu_rm_phi: f64,
    nu_rm_theta: f64,
    nu_rm_r: f64,
    e_phi: f64,
    e_phid: f64,
    e_th: f64,
    e_thd: f64,
    e_r: f64,
    kd_a: f64,
    nu_ad: SVector<f64, 3>,
    nu_body: Vector3<f64>,
}

/// The inner loop's surface commands and diagnostics.
#[derive(Debug, Clone, Copy)]
pub(super) struct InnerOutput {
    /// Clamped surface commands: aileron, elevator, rudder, rad.
    pub surfaces: [f64; 3],
    /// Tracking error reference − measured (roll rad, pitch rad, yaw rate rad/s).
    pub error: [f64; 3],
    /// Hedge (body angular acceleration), rad/s².
    pub hedge: [f64; 3],
    /// Network outputs, rad/s².
    pub nu_ad: [f64; 3],
    /// Surface commands from the inversion before clamping, rad.
    pub raw: [f64; 3],
}

impl InnerLoop {
    /// Reference models, network and servo model from the gains and the servos.
    pub(super) fn new(p: &AutopilotParams, servos: &ActuatorSetParams) -> Self {
        let gains = NetworkGains {
            gamma_w: p.inner_gamma_w,
            gamma_v: p.inner_gamma_v,
            kappa: p.inner_kappa,
            activation: 1.0,
            max_weight_norm: 100.0,
        };
        let bank_rate = p.bank_rate_limit_dps.to_radians();
        Self {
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
            nn: Network::new(gains),
            aileron: Actuator::new(&servos.aileron, 0.0),
            elevator: Actuator::new(&servos.elevator, 0.0),
            rudder: Actuator::new(&servos.rudder, 0.0),
            prev_nu: [0.0; 3],
        }
    }

    /// Seeds the reference models from the estimate and the servo model at `surfaces`.
    pub(super) fn initialise(&mut self, est: &VehicleEstimate, surfaces: &ActuatorCommands) {
        let [phi, theta, _] = est.euler_rad;
        self.roll.y = phi;
        self.roll.y_dot = 0.0;
        self.pitch.y = theta;
        self.pitch.y_dot = 0.0;
        self.yaw.y = est.rates_body_rps.z;
        self.aileron.position_rad = surfaces.aileron_rad;
        self.elevator.position_rad = surfaces.elevator_rad;
        self.rudder.position_rad = surfaces.rudder_rad;
    }

    /// One update toward the bank and pitch `attitude_cmd` (rad): pseudo-control, inversion
    /// to surfaces, servo model, hedge, reference-model step, adaptation.
    pub(super) fn update(
        &mut self,
        dt: f64,
        p: &AutopilotParams,
        m: &NominalModel,
        est: &VehicleEstimate,
        fc: &FlightCondition,
        attitude_cmd: [f64; 2],
    ) -> InnerOutput {
        let pc = self.pseudo_control(p, m, est, fc, attitude_cmd);
        // Controller's model: ω̇ = Â + B̂δ, δ = [δa, δe, δr].
        let (a_hat, b_hat) = m.angular_accel_model(fc, est);
        let raw = self.invert(&pc, a_hat, b_hat);
        let cmd_a = raw.x.clamp(-self.aileron.limit_rad, self.aileron.limit_rad);
        let cmd_e = raw
            .y
            .clamp(-self.elevator.limit_rad, self.elevator.limit_rad);
        let cmd_r = raw.z.clamp(-self.rudder.limit_rad, self.rudder.limit_rad);
        // The servo model: what the surfaces achieve.
        let est_a = self.aileron.step(dt, cmd_a);
        let est_e = self.elevator.step(dt, cmd_e);
        let est_r = self.rudder.step(dt, cmd_r);
        let hedge_b = b_hat * (raw - Vector3::new(est_a, est_e, est_r));
        let (sphi, cphi) = (fc.sphi, fc.cphi);
        let hedge_phi = hedge_b.x;
        let hedge_theta = hedge_b.y * cphi - hedge_b.z * sphi;
        let hedge_r = hedge_b.z;
        self.roll.advance(dt, pc.nu_rm_phi, hedge_phi);
        self.pitch.advance(dt, pc.nu_rm_theta, hedge_theta);
        self.yaw.advance(dt, pc.nu_rm_r, hedge_r);
        if p.network_enabled {
            self.adapt(dt, &pc);
        }
        InnerOutput {
            surfaces: [cmd_a, cmd_e, cmd_r],
            error: [pc.e_phi, pc.e_th, pc.e_r],
            hedge: [hedge_b.x, hedge_b.y, hedge_b.z],
            nu_ad: [pc.nu_ad[0], pc.nu_ad[1], pc.nu_ad[2]],
            raw: [raw.x, raw.y, raw.z],
        }
    }

    /// Reference models, PD on their errors, network output, and the Euler-angle
    /// accelerations turned into body angular accelerations.
    fn pseudo_control(
        &mut self,
        p: &AutopilotParams,
        m: &NominalModel,
        est: &VehicleEstimate,
        fc: &FlightCondition,
        attitude_cmd: [f64; 2],
    ) -> PseudoControl {
        let g = m.g;
        let [phi_c, theta_c] = attitude_cmd;
        let (phi, theta, sphi, cphi) = (fc.phi, fc.theta, fc.sphi, fc.cphi);
        let (cphi_g, v_air) = (fc.cphi_g, fc.v_air);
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
            self.prev_nu[0] / 10.0,
            self.prev_nu[1] / 10.0,
            self.prev_nu[2] / 10.0,
        ];
        let nu_ad = if p.network_enabled {
            self.nn.forward(&inner_in)
        } else {
            SVector::<f64, 3>::zeros()
        };
        let nu_phi = nu_rm_phi + kp_a * e_phi + kd_a * e_phid - nu_ad[0];
        let nu_theta = nu_rm_theta + kp_a * e_th + kd_a * e_thd - nu_ad[1];
        let nu_r = nu_rm_r + p.yaw_pd_k_rps * e_r - nu_ad[2];
        // Euler-angle accelerations to body angular accelerations.
        let pdot_des = nu_phi;
        let rdot_des = nu_r;
        let qdot_des =
            (nu_theta + qr * phi_dot * sphi + rr * phi_dot * cphi + rdot_des * sphi) / cphi_g;
        let nu_body = Vector3::new(pdot_des, qdot_des, rdot_des);
        self.prev_nu = [nu_phi, nu_theta, nu_r];
        PseudoControl {
            nu_rm_phi,
            nu_rm_theta,
            nu_rm_r,
            e_phi,
            e_phid,
            e_th,
            e_thd,
            e_r,
            kd_a,
            nu_ad,
            nu_body,
        }
    }

    /// Dynamic inversion `δ = B̂⁻¹(ν − Â)`; a singular `B̂` or a non-finite result keeps the
    /// servo model's positions.
    fn invert(&self, pc: &PseudoControl, a_hat: Vector3<f64>, b_hat: Matrix3<f64>) -> Vector3<f64> {
        let raw = match b_hat.try_inverse() {
            Some(bi) => bi * (pc.nu_body - a_hat),
            None => Vector3::new(
                self.aileron.position_rad,
                self.elevator.position_rad,
                self.rudder.position_rad,
            ),
        };
        Vector3::new(
            finite_or(raw.x, self.aileron.position_rad),
            finite_or(raw.y, self.elevator.position_rad),
            finite_or(raw.z, self.rudder.position_rad),
        )
    }

    /// Network adaptation on the filtered tracking errors.
    fn adapt(&mut self, dt: f64, pc: &PseudoControl) {
        let (e_phi, e_phid, e_th, e_thd, e_r, kd_a) =
            (pc.e_phi, pc.e_phid, pc.e_th, pc.e_thd, pc.e_r, pc.kd_a);
        let r = SVector::<f64, 3>::new(0.5 * kd_a * e_phi + e_phid, 0.5 * kd_a * e_th + e_thd, e_r);
        let en = (e_phi * e_phi + e_phid * e_phid + e_th * e_th + e_thd * e_thd + e_r * e_r).sqrt();
        self.nn.adapt(dt, &r, en);
    }
}

#[inline]
fn finite_or(x: f64, fallback: f64) -> f64 {
    if x.is_finite() { x } else { fallback }
}
