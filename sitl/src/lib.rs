//! rop-sitl: the software-in-the-loop fixed-wing plant and the neural-network adaptive autopilot.
//!
//! Two pure, deterministic libraries in one crate:
//!
//! * the **plant** — a 14-state 6-DOF fixed-wing model ([`dynamics`]: position, body velocity,
//!   body rates, scalar-first quaternion, engine thrust) integrated by fixed-step RK4 with
//!   quaternion renormalisation, with servos ([`actuator`]), the standard atmosphere
//!   ([`atmosphere`]), mean wind and seeded Dryden turbulence ([`turbulence`]), sensor models
//!   ([`sensors`]) and failure injection, all advanced by an explicit
//!   [`plant::Plant::step`]; a trim solver and numerical linearisation with the classical
//!   modes ([`trim`]); and the open-loop runner behind `rop sim` ([`openloop`]);
//! * the **autopilot** — the Johnson/Calise/Kannan neural-network adaptive controller with
//!   pseudo-control hedging ([`autopilot`]), flying a [`autopilot::TrajectoryCommand`]
//!   (the ExtMan1 command) on a [`autopilot::VehicleEstimate`], knowing nothing of the plant;
//!   [`glue`] maps the plant's truth or sensors onto the estimate and the autopilot's
//!   commands onto the plant's inputs, and [`closed_loop`] wires the two at their own rates.
//!
//! All parameters come in one documented struct, [`params::AircraftParams`], parsed from a
//! TOML string with units in the field names: the vehicle sections ([`airframe`]) and the
//! autopilot's ([`autopilot::AutopilotParams`]).
//!
//! Layering (no module imports a module that imports it): `math`, `atmosphere`, `airframe`
//! at the bottom; `actuator`, `turbulence`, the `autopilot` on them; `params` (the whole
//! aircraft file) above the autopilot's section; `dynamics`, `trim`, `plant`, `sensors`,
//! `openloop` on `params`; `glue` and `closed_loop` at the top.
//!
//! What this crate is **not**: it does no I/O (the commands read and write files), no IPC
//! (the bus processes wrap it), spawns no threads and never reads a clock — simulated time
//! is whatever the caller steps, so the same inputs and seeds give bit-identical histories.
//!
//! Conventions: SI units and radians inside (degrees only at the edges: config fields named
//! `_deg`, CSV columns); NED position, body axes x forward, y right, z down; quaternion
//! body→NED, scalar first; 3-2-1 Euler angles; control signs of the Pioneer derivative set:
//! `+δe` trailing edge down (nose down), `+δa` left-wing-down rolling moment, `+δr` positive
//! side force and nose-left yaw.

#![forbid(unsafe_code)]

pub mod actuator;
pub mod airframe;
pub mod atmosphere;
pub mod autopilot;
pub mod closed_loop;
pub mod dynamics;
pub mod failsafe;
pub mod glue;
pub mod math;
pub mod openloop;
pub mod params;
pub mod plant;
pub mod sensors;
pub mod trim;
pub mod turbulence;
