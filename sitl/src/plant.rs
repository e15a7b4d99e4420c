//! The simulated aircraft: 14-state rigid body plus actuators, engine, wind, turbulence and
//! failure injection, advanced by an explicit fixed-step [`Plant::step`].

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::actuator::Actuator;
use crate::dynamics::{AirData, AirMotion, Effectors, Model, State};
use crate::trim::Trim;
use crate::turbulence::{Dryden, TurbulenceParams};

/// Commands to the plant (before the actuators), crate sign convention.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantInputs {
    /// Elevator command, rad (+ trailing edge down).
    pub elevator_rad: f64,
    /// Aileron command, rad (+ gives a left-wing-down rolling moment).
    pub aileron_rad: f64,
    /// Rudder command, rad (+ gives nose-left yaw).
    pub rudder_rad: f64,
    /// Throttle, fraction of the available thrust, clamped to [0, 1].
    pub throttle: f64,
}

/// What a failed surface does.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum SurfaceFailure {
    /// Follows its command.
    #[default]
    Healthy,
    /// Frozen at a position, rad.
    StuckAt(f64),
    /// Travel reduced to ± this many rad (a clamp in the plant only).
    Clamped(f64),
}

/// Injected plant failures (sensor dropout lives in [`crate::sensors::SensorDropouts`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Failures {
    /// Engine loss: the thrust decays to zero with the engine time constant.
    pub engine_out: bool,
    /// Elevator failure.
    pub elevator: SurfaceFailure,
    /// Aileron failure.
    pub aileron: SurfaceFailure,
    /// Rudder failure.
    pub rudder: SurfaceFailure,
}

/// The air the aircraft flies in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Atmosphere {
    /// Mean wind (velocity of the air) in NED, m/s.
    pub mean_wind_ned_mps: Vector3<f64>,
    /// Dryden turbulence.
    pub turbulence: TurbulenceParams,
}

impl Default for Atmosphere {
    fn default() -> Self {
        Self {
            mean_wind_ned_mps: Vector3::zeros(),
            turbulence: TurbulenceParams {
                wind_at_20ft_mps: 0.0,
            },
        }
    }
}

/// A simulated aircraft.
#[derive(Debug, Clone)]
pub struct Plant {
    model: Model,
    state: State,
    time_s: f64,
    elevator: Actuator,
    aileron: Actuator,
    rudder: Actuator,
    effectors: Effectors,
    dryden: Dryden,
    atmosphere: Atmosphere,
    gust_body_mps: Vector3<f64>,
    /// (altitude m, density kg/m³, gradient kg/m⁴) at the density reference altitude.
    density_ref: (f64, f64, f64),
    /// Surface commands in flight through the transport delay: (time issued, command).
    delayed: VecDeque<(f64, PlantInputs)>,
    /// The delayed surface command now reaching the servos.
    surface_command: PlantInputs,
    /// Injected failures; change at any time.
    pub failures: Failures,
}

impl Plant {
    /// A plant at a state with the surfaces at `effectors` and the given air; `seed` drives
    /// the turbulence (same seed, same inputs: bit-identical history).
    pub fn new(
        model: Model,
        state: State,
        effectors: Effectors,
        atmosphere: Atmosphere,
        seed: u64,
    ) -> Self {
        let a = &model.params.actuators;
        let elevator = Actuator::new(&a.elevator, effectors.elevator_rad);
        let aileron = Actuator::new(&a.aileron, effectors.aileron_rad);
        let rudder = Actuator::new(&a.rudder, effectors.rudder_rad);
        let delay_capacity =
            (model.params.actuators.delay_s * model.params.simulation.rate_hz) as usize + 4;
        Self {
            dryden: Dryden::new(atmosphere.turbulence, seed),
            model,
            state,
            time_s: 0.0,
            elevator,
            aileron,
            rudder,
            effectors,
            atmosphere,
            gust_body_mps: Vector3::zeros(),
            density_ref: (f64::NAN, 0.0, 0.0),
            delayed: VecDeque::with_capacity(delay_capacity),
            surface_command: PlantInputs {
                elevator_rad: effectors.elevator_rad,
                aileron_rad: effectors.aileron_rad,
                rudder_rad: effectors.rudder_rad,
                throttle: 0.0,
            },
            failures: Failures::default(),
        }
    }

    /// A plant at a trim in the given air. With a mean wind the trim's airspeed is kept:
    /// the inertial velocity is the trim's air-relative velocity plus the wind.
    pub fn from_trim(model: Model, trim: &Trim, atmosphere: Atmosphere, seed: u64) -> Self {
        let mut state = trim.state;
        let r = crate::math::quat_to_dcm(&state.attitude);
        state.velocity_body_mps += r.transpose() * atmosphere.mean_wind_ned_mps;
        Self::new(model, state, trim.effectors, atmosphere, seed)
    }

    /// The model in use.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Mutable model (for model-error and failure studies).
    pub fn model_mut(&mut self) -> &mut Model {
        &mut self.model
    }

    /// Current state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Replaces the state.
    pub fn set_state(&mut self, state: State) {
        self.state = state;
    }

    /// Simulated time since construction, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Fixed step of the configured rate, s.
    pub fn default_dt(&self) -> f64 {
        1.0 / self.model.params.simulation.rate_hz
    }

    /// Surface positions and thrust command applied in the last step.
    pub fn effectors(&self) -> &Effectors {
        &self.effectors
    }

    /// Air in use.
    pub fn atmosphere(&self) -> &Atmosphere {
        &self.atmosphere
    }

    /// Turbulence gust of the last step, body axes, m/s.
    pub fn gust_body_mps(&self) -> Vector3<f64> {
        self.gust_body_mps
    }

    /// Air data and loads at the current state (one model evaluation).
    pub fn air_data(&self) -> AirData {
        let air = AirMotion {
            wind_ned_mps: self.atmosphere.mean_wind_ned_mps,
            gust_body_mps: self.gust_body_mps,
        };
        self.model.derivatives(&self.state, &self.effectors, &air).1
    }

    /// Advances the plant by `dt`, s: surface command delay, servos, engine command,
    /// turbulence, one RK4 step (throttle is not delayed).
    /// Non-finite commands hold the previous surface position; a non-positive or non-finite
    /// `dt` does nothing.
    pub fn step(&mut self, dt: f64, inputs: &PlantInputs) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        // Transport delay: the servos act on the newest command issued at least `delay_s` ago.
        let delay = self.model.params.actuators.delay_s;
        let cmd = if delay > 0.0 {
            self.delayed.push_back((self.time_s, *inputs));
            while let Some(&(t, c)) = self.delayed.front() {
                if t <= self.time_s - delay + 1e-9 {
                    self.surface_command = c;
                    self.delayed.pop_front();
                } else {
                    break;
                }
            }
            self.surface_command
        } else {
            *inputs
        };
        let e = surface(
            &mut self.elevator,
            self.failures.elevator,
            dt,
            cmd.elevator_rad,
        );
        let a = surface(
            &mut self.aileron,
            self.failures.aileron,
            dt,
            cmd.aileron_rad,
        );
        let r = surface(&mut self.rudder, self.failures.rudder, dt, cmd.rudder_rad);
        let h = self.state.altitude_m();
        let throttle = if inputs.throttle.is_finite() {
            inputs.throttle.clamp(0.0, 1.0)
        } else {
            0.0
        };
        // Density: exact at a reference altitude, linear within 1 m of it (relative error
        // below 1e-8); the reference moves when the aircraft leaves that band.
        let near = (h - self.density_ref.0).abs() <= 1.0; // false for the NaN start
        if !near {
            let (r, dr) = self.model.density_and_gradient(h);
            self.density_ref = (h, r, dr);
        }
        let (h_ref, r_ref, drho) = self.density_ref;
        let rho0 = r_ref + drho * (h - h_ref);
        let sea_level = self.model.params.environment.sea_level_density_kgpm3;
        let thrust_command_n = if self.failures.engine_out {
            0.0
        } else {
            throttle * self.model.params.propulsion.max_thrust_n * rho0 / sea_level
        };
        self.effectors = Effectors {
            elevator_rad: e,
            aileron_rad: a,
            rudder_rad: r,
            thrust_command_n,
        };
        // The rotation at the step's start serves the turbulence airspeed and the first RK4
        // stage.
        let r_bn = crate::math::quat_to_dcm(&self.state.attitude);
        let speed = (self.state.velocity_body_mps
            - r_bn.transpose() * self.atmosphere.mean_wind_ned_mps)
            .norm();
        self.gust_body_mps = self.dryden.step(dt, speed, h);
        let air = AirMotion {
            wind_ned_mps: self.atmosphere.mean_wind_ned_mps,
            gust_body_mps: self.gust_body_mps,
        };
        self.state = self.model.rk4_step_at_density(
            &self.state,
            &r_bn,
            &self.effectors,
            &air,
            dt,
            rho0,
            drho,
        );
        self.time_s += dt;
    }
}

#[inline(always)]
fn surface(act: &mut Actuator, failure: SurfaceFailure, dt: f64, cmd: f64) -> f64 {
    match failure {
        SurfaceFailure::Healthy => act.step(dt, cmd),
        SurfaceFailure::StuckAt(p) => {
            act.position_rad = p.clamp(-act.limit_rad, act.limit_rad);
            act.position_rad
        }
        SurfaceFailure::Clamped(c) => {
            let c = c.abs().min(act.limit_rad);
            act.step(dt, cmd.clamp(-c, c)).clamp(-c, c)
        }
    }
}
