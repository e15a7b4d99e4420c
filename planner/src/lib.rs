//! rop-planner: the reduced-order ("pseudo 3-D") trajectory optimizer of the report, as a pure library.
//!
//! The planner finds, for a vehicle flying at constant airspeed over terrain, the path
//! that minimises J = ∫ (1 − K) + K g dt, where g = f + f_T is the terrain height plus
//! moving threats. It is an indirect method: the necessary conditions of optimality
//! reduce the problem to a few unknown initial conditions (the initial heading ψ0, and
//! the initial Hamiltonian H0 when a target or threat moves), which the search finds by
//! shooting extremals to the target.
//!
//! - [`terrain`]: the height field trait, analytic hills; [`grid`]: gridded terrain
//!   from an ESRI ASCII grid, smoothed, differentiated and interpolated.
//! - [`world`]: moving threats and targets, wind fields.
//! - [`formulation`]: the simplified and local-tangent-plane equations, costates,
//!   heading rate, Legendre-Clebsch and Weierstrass conditions.
//! - [`shoot`]: one extremal integrated to the closest approach.
//! - [`search`]: sweep, genetic algorithm and Levenberg-Marquardt over the unknowns,
//!   independent of the equations.
//! - [`solve`]: the whole solve, its result and diagnostics.
//! - [`trajectory`]: samples, evaluation at any time, resampling, smoothing.
//!
//! What it is not: no I/O (a DEM is parsed from a `&str` the caller read), no IPC, no
//! threads, no clock. Everything is `f64` and SI inside; the only unit choice is the
//! penalty scale ([`formulation::CostParams::penalty_per_m`]) so that a scenario written
//! in feet gets its cost in feet.

// Checks are written `!(x > 0.0)` on purpose: a NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod formulation;
pub mod grid;
pub mod search;
pub mod shoot;
pub mod solve;
pub mod terrain;
pub mod trajectory;
pub mod world;

pub use formulation::{CostParams, Formulation};
pub use shoot::{EndReason, IntegrationParams, Problem, Run};
pub use solve::{Diagnostics, Extremal, ProblemError, SearchParams, Solution, solve};
pub use terrain::{Flat, Hill, Hills, Terrain, TerrainSample};
pub use trajectory::{Sample, Trajectory};
pub use world::{Target, Threat, Vortex, Wind};
