//! The extended planner: waypoints with a smooth heading (section 2.3), 3-D flight at
//! constant and varying speed (section 2.4, eq. 4.1–4.6, 4.27) and cooperative planning
//! for several vehicles, all solved as one joint extremal by the core's search
//! (genetic algorithm, then Levenberg-Marquardt).
//!
//! **Joint problem.** Vehicles i = 1..n, each with its own model ([`crate::vehicle::Model`]), start,
//! waypoints and fixed target, share the terrain, static threats and wind. The joint
//! cost is J = Σ_i ∫₀^{t_i} C_i dt + Σ_{i<j} ∫ K_s exp(−d_ij²/b_s) dt (the pair term
//! while both fly), with d_ij ≥ d_min enforced at every step as a hard constraint (a run
//! that violates it is rejected, like one that violates Legendre-Clebsch). A vehicle
//! that reaches its target leaves the problem.
//!
//! **Necessary conditions.** Each vehicle's costates follow λ̇ = −∂H/∂x of the joint
//! Hamiltonian H = Σ_i H_i + Σ_{i<j} K_s φ_ij, so the pair term pushes the vehicles
//! apart. The joint system is autonomous, so H is constant between arrivals; each
//! arrival time is free, so H is continuous across it and zero after the last: H ≡ 0,
//! and at vehicle a's arrival its part C_a + λ_a·ẋ_a + Σ_j K_s φ_aj vanishes. At a
//! waypoint the horizontal costates jump by ν with H continuous (eq. 2.90), so
//! ν·ẋ = 0: one unknown per waypoint, ν = η ρ₀ (ẋ⊥/|ẋ|).
//!
//! **Unknowns** (the report's Table 4.1 counts): per vehicle the initial heading
//! (pseudo 3-D), heading and flight-path angle (3-D), plus λV(0) (varying speed); for
//! the smooth-heading model the direction of −λ and the initial turn rate (the heading
//! is given) or the heading and that direction (heading free, λψ(0) = 0), plus one ν
//! per waypoint; and for n vehicles n − 1 shares of H(0) (their sum is 0). So 2 vehicles
//! in pseudo 3-D have 3 unknowns, 4 vehicles 7, and 2 vehicles in 3-D 5, as in the
//! report. **Terminal conditions**: every waypoint and target met (signed miss at the
//! closest approach), the arrival condition above, and the free final state's costates
//! zero (λψ for the smooth heading, λz for 3-D, λz and λV for varying speed).
//!
//! The files: [`problem`] (vehicles, separation, search settings, the unknowns'
//! layout and guesses), [`run`] (one joint extremal integrated), [`multishoot`] (one
//! 3-D vehicle by multiple shooting) and [`solver`] (the search and the solution).
//! This file only declares them and re-exports their items at `crate::extended::*`.

pub mod multishoot;
pub mod problem;
pub mod run;
pub mod solver;

pub use problem::{
    ExtendedError, ExtendedProblem, ExtendedSearch, MAX_VEHICLES, Separation, Vehicle,
};
pub use run::{JointRun, Node, RunEnd, VehicleRun};
pub use solver::{
    ExtendedDiagnostics, ExtendedMethod, ExtendedSolution, VehiclePlan, shoot_unknowns,
    solve_extended,
};
