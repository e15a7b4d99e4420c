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
//! - [`eikonal`]: the global stage, fast marching on the static problem's eikonal: the
//!   grid's value (the global optimum's estimate), the corridor, the seed heading and
//!   costates; [`arrival`]: its time-dependent forward march for moving threats and
//!   targets; [`corridor`]: multiple shooting along a corridor where single shooting is
//!   too sensitive.
//! - [`mod@solve`]: the whole solve, its result and diagnostics; [`summary`]: what a
//!   command line reports of it (every extremal, the chosen one, the gap to the grid).
//! - [`trajectory`]: samples, evaluation at any time, resampling, smoothing.
//!
//! What it is not: no I/O (a DEM is parsed from a `&str` the caller read), no IPC, no
//! threads, no clock. Everything is `f64` and SI inside; the only unit choice is the
//! penalty scale ([`formulation::CostParams::penalty_per_m`]) so that a scenario written
//! in feet gets its cost in feet.
//!
//! # The global stage
//!
//! A sweep over ψ0 brackets only the extremals whose miss changes sign between its
//! points; on fields of hills the optimum may start more than 90° off the target and
//! its miss change by 10⁸ ft per radian, so the sweep returns the extremal over the
//! hills. For a static problem (fixed target, no moving threat, K < 1) the solve
//! therefore also marches the eikonal |∇W| = C/V of the running cost on a grid
//! ([`eikonal`], second-order fast marching): a coarse grid's corridor decides whether
//! the sweep's best is the global extremal (it follows that corridor, or costs no more
//! than flying it); if not, a finer grid's corridor seeds multiple shooting along it
//! ([`corridor`]), whose ψ0 single shooting polishes in windows of 10⁻⁵ to 10⁻³ rad
//! with full shots, with sweeps of wider windows around the grid's heading as the
//! fallback. The cheapest extremal wins, so a case the sweep already solved keeps its
//! result to the bit. A fast-marching grid, not a graph search: its second-order value
//! is within a few tenths of a percent at 80 nodes per start–target distance, where an
//! 8- or 16-neighbour graph's path is metrically biased by 1–8 %.
//!
//! With a moving threat or target the field is not static and there is no eikonal over
//! the plane alone. A space–time grid would multiply the work by its number of time
//! levels and, at constant airspeed, still needs a time per node only: the time a path
//! reaches a point is its length over V. So the solve marches *forward* from the start
//! with the time carried by the front ([`arrival`]): every node sees the threats where
//! they are when the front gets there, and a moving target is met where the front's time
//! equals the target's (the roots of τ(p(t)) = t along its track). The front is the
//! cheapest path to each point, not the exact space–time optimum, so its corridors (to
//! the target, or to each meeting point) are tried beside those of static fields with
//! the threats frozen at 0, ½ and 1 of the straight flight. Each corridor seeds multiple
//! shooting that carries H (Ḣ = K g_t) and the free final time
//! ([`corridor::shoot_along_moving`]): single shooting over (ψ0, H0) is as sensitive here
//! as in the static case, and the GA over (ψ0, H0) settles on the straight extremal
//! through the threat. Levenberg-Marquardt on single shots then turns each
//! multiple-shooting solution into an extremal that meets every condition; these join
//! the GA's candidates and the cheapest wins. The corridors tried are the march's, the
//! frozen fields' and detours (the straight line bulged to either side), because the
//! march's front takes one way around a threat and the optimum may take the other.
//!
//! What this does not reach: a moving target whose optimum waits for it by circling over
//! open ground. There g is flat, the costates vanish and H = A4, a singular arc on which
//! the heading is free; the regular extremals shot here (H_ψψ = A4 − H > 0, and with a
//! moving target H(t_f) ≤ A4·V_Tg/(V + V_Tg)) fly straight over open ground, so they
//! cannot wait. The independent referee reports such cases apart.
//!
//! # What the tests found in the report's algebra
//!
//! Every closed form is checked against finite differences of the Hamiltonian alone
//! (`tests/formulation.rs`): costates (2.18–2.20, 2.65–2.66), H_x and H_y with the D
//! and B terms (2.23–2.35), the heading rates (R form 2.70–2.77, T/S form 2.36–2.54),
//! H_ψψ and the final Hamiltonian (2.21, 2.67). They hold as printed, with these
//! readings:
//!
//! - The local-tangent-plane heading of eq. 2.1–2.2 is measured toward the *west*
//!   (ẏ = −V A1 sin ψ / A2: the second tangent axis is e₁ × n), the mirror of the
//!   simplified heading. The code keeps the report's angle inside and converts at the
//!   edges ([`formulation::Formulation::internal_from_heading`]).
//! - Eq. 2.15 writes g_x, g_y; only the threat's part of g moves, so it is
//!   Ḣ = −K V_T (f_T,x cos ψ_T + f_T,y sin ψ_T) (the terrain does not depend on t).
//! - Eq. 2.58/2.80 give H_ψψ = A4 − H for the windless Hamiltonian; with wind it is
//!   (A4 − H)·V·A1/Den (A1 = 1 simplified), same sign while Den > 0, which the
//!   integrator also checks.
//! - "K g" in every formula is K times g in the scenario's length unit
//!   ([`formulation::CostParams::penalty_per_m`]): the trade between seconds and
//!   exposure depends on that unit.
//!
//! # Table 5.2 (K = 1)
//!
//! With K = 1, H = 0 (the free-final-time condition for a fixed target) and one
//! Gaussian hill, the simplified heading equation makes the path's moment arm about
//! the hill's top, p = d × t̂, grow as p·exp(−r²/b) = const (tested in
//! `k1_extremals_conserve_moment_arm_invariant`). From a start 3.5 √b from the top that
//! constant is at most 350 ft · e^−12.25 ≈ 0.002 ft, so every H = 0 extremal aims at
//! the top: within ±85° of the bearing the only one that meets the target is the
//! straight line over the hill (tf = 7.00 s, cost/A = √(πb)/V = 1.7725). The report's
//! tf = 8.42 s, cost/A = 0.878 is not an H = 0 extremal of these equations; the
//! fixed-final-time extremals (H = const < 0) that meet the target reach tf = 8.42 s
//! near H/A ≈ −0.099 with cost/A ≈ 0.036, so no member of either family reproduces
//! both numbers. What Table 5.2 does confirm holds: tf and path independent of A,
//! cost proportional to A.

// Checks are written `!(x > 0.0)` on purpose: a NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![forbid(unsafe_code)]

pub mod airframe;
pub mod arrival;
pub mod cases;
pub mod corridor;
pub mod eikonal;
pub mod extended;
pub mod formulation;
pub mod grid;
mod linalg;
pub mod polyline;
pub mod search;
pub mod shoot;
pub mod solve;
pub mod summary;
pub mod terrain;
pub mod trajectory;
pub mod vehicle;
pub mod world;

/// A number as an error message shows it: plainly in the usual magnitudes, in exponent
/// form outside them (`1e300`, not three hundred digits).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = self.0.abs();
        if a == 0.0 || !a.is_finite() || (1e-3..1e7).contains(&a) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

pub use airframe::Airframe;
pub use extended::multishoot;
pub use extended::{
    ExtendedError, ExtendedProblem, ExtendedSearch, ExtendedSolution, Separation, Vehicle,
    VehiclePlan, solve_extended,
};
pub use formulation::{CostParams, Formulation};
pub use shoot::{EndReason, IntegrationParams, Problem, Run};
pub use solve::{Diagnostics, Extremal, GlobalStage, ProblemError, SearchParams, Solution, solve};
pub use terrain::{Flat, Hill, Hills, Terrain, TerrainSample};
pub use trajectory::{Sample, Trajectory};
pub use vehicle::Model;
pub use world::{Target, Threat, Vortex, Wind};

#[cfg(test)]
mod tests {
    use super::Num;

    #[test]
    fn numbers_in_messages_are_short() {
        let shown: Vec<String> = [30.48, -1.0, 0.0, 1e300, -1e308, 1e-9, 1e6, 1e7, f64::NAN]
            .iter()
            .map(|v| Num(*v).to_string())
            .collect();
        assert_eq!(
            shown,
            [
                "30.48", "-1", "0", "1e300", "-1e308", "1e-9", "1000000", "1e7", "NaN"
            ]
        );
    }
}
