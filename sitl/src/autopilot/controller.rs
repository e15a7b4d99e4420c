//! The autopilot: guidance, outer loop and inner loop run in that order once per update,
//! the diagnostics gathered from the three.

use super::guidance::outer_command;
use super::inner::InnerLoop;
use super::model::{FlightCondition, NominalModel};
use super::outer::OuterLoop;
use super::params::AutopilotParams;
use super::signals::{
    ActuatorCommands, AutopilotStatus, TrajectoryCommand, VehicleEstimate, command_is_finite,
};
use crate::airframe::ActuatorSetParams;

/// The autopilot.
#[derive(Debug, Clone)]
pub struct Autopilot {
    p: AutopilotParams,
    m: NominalModel,
    outer: OuterLoop,
    inner: InnerLoop,
    initialised: bool,
    last: ActuatorCommands,
    status: AutopilotStatus,
}

impl Autopilot {
    /// An autopilot with its nominal model of the aircraft, its model of the servos
    /// (the aircraft file's `[actuators]`) and its gains (`[autopilot]`).
    pub fn new(model: NominalModel, servos: &ActuatorSetParams, params: AutopilotParams) -> Self {
        Self {
            outer: OuterLoop::new(&params, model.g),
            inner: InnerLoop::new(&params, servos),
            initialised: false,
            last: ActuatorCommands::default(),
            status: AutopilotStatus::default(),
            p: params,
            m: model,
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
    pub fn initialise(&mut self, est: &VehicleEstimate, surfaces: &ActuatorCommands) {
        let rho = self.m.rho0 * crate::atmosphere::density_ratio(-est.position_ned_m.z);
        let tmax = self.m.max_thrust_at(rho);
        self.outer
            .initialise(est, surfaces.throttle.clamp(0.0, 1.0) * tmax);
        self.inner.initialise(est, surfaces);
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
        let fc = FlightCondition::new(&self.m, self.p.min_qbar_pa, est);
        let oc = outer_command(&self.p, cmd, est, fc.chi);
        // The inner reference attitude before this update's inner step (the outer hedge's
        // achieved attitude when it does not use the measured one).
        let inner_ref = [self.inner.roll.y, self.inner.pitch.y];
        let outer = self.outer.update(dt, &self.p, &self.m, &fc, &oc, inner_ref);
        let inner = self
            .inner
            .update(dt, &self.p, &self.m, est, &fc, [outer.phi_c, outer.theta_c]);
        let [cmd_a, cmd_e, cmd_r] = inner.surfaces;
        let (iw, iv) = self.inner.nn.weight_norms();
        let (ow, ov) = self.outer.nn.weight_norms();
        self.status = AutopilotStatus {
            course_cmd_rad: oc.chi_c,
            altitude_cmd_m: oc.h_c,
            airspeed_cmd_mps: oc.v_c,
            cross_track_m: oc.cross,
            outer_ref: [
                self.outer.course.y,
                self.outer.altitude.y,
                self.outer.speed.y,
            ],
            outer_hedge: outer.hedge,
            outer_nu_ad: outer.nu_ad,
            attitude_cmd_rad: [outer.phi_c, outer.theta_c],
            thrust_cmd_n: outer.thrust_c,
            inner_ref: [self.inner.roll.y, self.inner.pitch.y, self.inner.yaw.y],
            inner_error: inner.error,
            inner_hedge: inner.hedge,
            inner_nu_ad: inner.nu_ad,
            surface_raw_rad: inner.raw,
            weight_norms: [iw, iv, ow, ov],
        };
        self.last = ActuatorCommands {
            elevator_rad: cmd_e,
            aileron_rad: cmd_a,
            rudder_rad: cmd_r,
            throttle: outer.throttle,
        };
        self.last
    }
}
