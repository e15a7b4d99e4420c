//! The search over initial conditions (report section 4.1), independent of the equations:
//! a sweep with bracketing for one unknown, the report's genetic algorithm for several,
//! and a Levenberg-Marquardt refinement of the terminal residual.
//!
//! Anything that maps a vector of unknowns to a [`Shot`] can be searched, so waypoint
//! multipliers, 3-D flight-path angles or several vehicles add unknowns, not machinery.
//! [`shot`] holds what every search shares (the problem trait, a shot, a candidate);
//! [`sweep`], [`mod@genetic`] and [`lm`] are the three searches. This file only declares
//! them and re-exports their items at `crate::search::*`.

pub mod genetic;
pub mod lm;
pub mod shot;
pub mod sweep;

pub use genetic::{GaParams, genetic, genetic_seeded};
pub use lm::{refine_lm, refine_lm_broyden, refine_lm_stalling};
pub use shot::{Candidate, ShootingProblem, Shot};
pub use sweep::sweep_1d;
