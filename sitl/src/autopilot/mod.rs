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
//!   `ν_h` → α → pitch `θ_c = θ + (α_c − α)·cosφ`, thrust `T_c = m(ν_V + g·sinγ) + D̂`. Hedge: the
//!   same model evaluated at the bank, pitch and (modelled) thrust actually achieved, so
//!   the outer reference model only moves as fast as the inner loop and the engine let it.
//! * Inner loop, channels roll φ and pitch θ (second order) and yaw rate r (first order,
//!   command `g·sinφ·cosθ/V + k_β·β` for coordination). Inversion `δ = B̂⁻¹(ν − Â)` with
//!   the nominal derivatives; hedge `ν_h = B̂(δ_cmd − δ̂)`, `δ̂` from the controller's own
//!   servo model (position and rate limits, lag).
//!
//! Angles in rad, SI units, the crate's surface sign convention on the outputs.
//!
//! The autopilot knows nothing of the plant: it flies a [`VehicleEstimate`] and gives
//! [`ActuatorCommands`]; the closed-loop glue ([`crate::glue`]) maps the plant's truth or
//! its sensors onto the one and the other onto the plant's inputs.
//!
//! Files: `params` (the `[autopilot]` section), `signals` (command, estimate, outputs,
//! diagnostics), `model` (the nominal model and flight condition), `guidance`, `outer`,
//! `inner` (the two loops), `nn` (the networks), `reference` (the hedged reference models),
//! `controller` (the [`Autopilot`] running them in order).

mod controller;
mod guidance;
mod inner;
mod model;
mod nn;
mod outer;
mod params;
mod reference;
mod signals;

pub use controller::Autopilot;
pub use model::NominalModel;
pub use nn::{Network, NetworkGains};
pub use params::AutopilotParams;
pub use reference::{FirstOrder, SecondOrder};
pub use signals::{ActuatorCommands, AutopilotStatus, TrajectoryCommand, VehicleEstimate};
