//! Plant and autopilot wired together at their own rates (plant steps per controller
//! update), the measured state taken from the plant's truth or from its sensor models.
//! The test and benchmark harness, and the core a lockstep SITL process can wrap.

use crate::autopilot::{Autopilot, TrajectoryCommand, VehicleEstimate};
use crate::dynamics::Model;
use crate::glue::{
    estimate_from_truth, new_autopilot, plant_inputs, trim_commands, update_estimate,
};
use crate::params::AircraftParams;
use crate::plant::{Atmosphere, Plant, PlantInputs};
use crate::sensors::Sensors;
use crate::trim::Trim;

/// A plant flown by an autopilot.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    /// The simulated aircraft.
    pub plant: Plant,
    /// The controller.
    pub autopilot: Autopilot,
    /// Plant steps per controller update.
    pub steps_per_update: usize,
    /// Last commands sent.
    pub commands: PlantInputs,
    /// Sensors to fly on; `None` flies on the plant's true state.
    pub sensors: Option<Sensors>,
    estimate: VehicleEstimate,
}

impl ClosedLoop {
    /// Starts at a trim. `controller` gives the autopilot its nominal model and gains;
    /// `plant_model` may differ from it (model-error studies).
    pub fn from_trim(
        controller: &AircraftParams,
        plant_model: Model,
        trim: &Trim,
        atmosphere: Atmosphere,
        seed: u64,
    ) -> Self {
        let plant = Plant::from_trim(plant_model, trim, atmosphere, seed);
        let mut autopilot = new_autopilot(controller);
        let trim_cmd = trim_commands(trim);
        let commands = plant_inputs(&trim_cmd);
        let estimate = estimate_from_truth(&plant);
        autopilot.initialise(&estimate, &trim_cmd);
        let ratio = (controller.simulation.rate_hz / controller.autopilot.rate_hz).round();
        let steps_per_update = if ratio.is_finite() && ratio >= 1.0 {
            ratio as usize
        } else {
            1
        };
        Self {
            plant,
            autopilot,
            steps_per_update,
            commands,
            sensors: None,
            estimate,
        }
    }

    /// Controller period, s.
    pub fn update_dt(&self) -> f64 {
        self.plant.default_dt() * self.steps_per_update as f64
    }

    /// One controller update on the current state, then the plant steps until the next.
    pub fn tick(&mut self, cmd: &TrajectoryCommand) {
        let dt_c = self.update_dt();
        let est = match self.sensors.as_mut() {
            Some(s) => {
                let m = s.measure(&self.plant);
                update_estimate(&mut self.estimate, &m, dt_c);
                self.estimate
            }
            None => estimate_from_truth(&self.plant),
        };
        self.commands = plant_inputs(&self.autopilot.update(dt_c, cmd, &est));
        let dt = self.plant.default_dt();
        for _ in 0..self.steps_per_update {
            self.plant.step(dt, &self.commands);
        }
    }
}
