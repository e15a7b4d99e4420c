//! rop-mission: the two kinds of scenario and the world they describe.
//!
//! - **Closed-loop missions** (`rop run`, `config/scenarios/missions/`): vehicle, terrain,
//!   world database, mission, planner settings and the ground station's timed script, in
//!   metres and SI. [`schema`] is the file as written, [`scenario`] loads and checks it
//!   whole before any process starts: unknown keys, values out of range, waypoints outside
//!   the terrain, malformed obstacles, a DEM or an aircraft file that does not load: each is
//!   refused with the file, the line where toml places it, and the problem.
//! - **Planning problems** (`rop plan`, `config/scenarios/plans/`): [`plan`] parses one into
//!   the planner's SI inputs.
//! - [`interp`]: the trajectory interpolator's algorithm, a pure state machine with its
//!   own types (the `rop interp` process adapts the bus to it).
//! - [`dem`]: the one DEM loader both use; [`world`]: terrain plus the world database's
//!   obstacles; [`command`]: the ground station's console commands; [`toml_values`]:
//!   lines and non-finite floats of a TOML text, for messages.
//!
//! Both formats are documented in `config/README.md`. What it is not: no bus, no process;
//! it reads the files a scenario names, and nothing else.

#![forbid(unsafe_code)]

pub mod command;
pub mod dem;
pub mod interp;
pub mod plan;
pub mod scenario;
pub mod schema;
pub mod toml_values;
pub mod world;

#[cfg(test)]
mod fuzz;

pub use command::{Command, parse_command};
pub use scenario::{FLIGHT_DEMO, PIONEER_GT, Scenario, ScenarioError};
pub use schema::*;
pub use toml_values::{NonFinite, first_non_finite};
pub use world::{BaseTerrain, World, check_obstacle, core_radius_m};
