//! The extended planner: waypoints with a smooth heading (section 2.3), 3-D flight at
//! constant and varying speed (section 2.4, eq. 4.1–4.6, 4.27) and cooperative planning
//! for several vehicles, all solved as one joint extremal by the core's search
//! (genetic algorithm, then Levenberg-Marquardt).
//!
//! **Joint problem.** Vehicles i = 1..n, each with its own model ([`Model`]), start,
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

// Index loops over vehicles mirror the equations (pairs i < j, components k); the
// negated comparisons are written so that a NaN fails them.
#![allow(clippy::needless_range_loop, clippy::nonminimal_bool)]

use std::collections::BTreeMap;

use crate::formulation::{Fields, Formulation};
use crate::search::{self, Candidate, GaParams, ShootingProblem, Shot};
use crate::shoot::{IntegrationParams, hermite};
use crate::solve::SolveFailure;
use crate::terrain::Terrain;
use crate::trajectory::{Sample, Trajectory, unwrap_near};
use crate::vehicle::{self, Coupling, Env, Eval, IJ, Initial, Model, NV};
use crate::world::{Threat, Wind, threats_sample};

/// Most vehicles of one problem.
pub const MAX_VEHICLES: usize = 8;

/// One vehicle of an extended problem. Positions in the local north-east frame, m.
#[derive(Clone, Debug, PartialEq)]
pub struct Vehicle {
    /// Its equations.
    pub model: Model,
    /// Airspeed V, m/s (the initial airspeed for [`Model::ThreeDVarying`]).
    pub airspeed_mps: f64,
    /// Start, m north.
    pub start_north_m: f64,
    /// Start, m east.
    pub start_east_m: f64,
    /// Start altitude for 3-D models, m; `None`: terrain + clearance at the start.
    pub start_altitude_m: Option<f64>,
    /// Initial heading for [`Model::SmoothTurn`], rad north toward east; `None`: free
    /// (then λψ(0) = 0). Ignored by the other models, whose heading is a control.
    pub initial_heading_rad: Option<f64>,
    /// Waypoints (north, east), m, met in order at free times.
    pub waypoints: Vec<(f64, f64)>,
    /// Fixed target, m north.
    pub target_north_m: f64,
    /// Fixed target, m east.
    pub target_east_m: f64,
}

impl Vehicle {
    /// The two-waypoint smooth-heading case of the benches, the profile example and the
    /// tests: 30 m/s from (0, 0) heading atan 0.4, through (100, 40) and (220, −30) m to
    /// (320, 0) m, turn weight W = 8.
    pub fn two_waypoint_example() -> Self {
        Self {
            model: Model::SmoothTurn { turn_weight_w: 8.0 },
            airspeed_mps: 30.0,
            start_north_m: 0.0,
            start_east_m: 0.0,
            start_altitude_m: None,
            initial_heading_rad: Some(0.4f64.atan()),
            waypoints: vec![(100.0, 40.0), (220.0, -30.0)],
            target_north_m: 320.0,
            target_east_m: 0.0,
        }
    }

    /// The goals in order: waypoints then the target.
    fn goal(&self, k: usize) -> (f64, f64) {
        self.waypoints
            .get(k)
            .copied()
            .unwrap_or((self.target_north_m, self.target_east_m))
    }

    /// Length of the polyline start → waypoints → target, m.
    #[must_use]
    pub fn route_length_m(&self) -> f64 {
        let mut p = (self.start_north_m, self.start_east_m);
        let mut l = 0.0;
        for k in 0..=self.waypoints.len() {
            let q = self.goal(k);
            l += (q.0 - p.0).hypot(q.1 - p.1);
            p = q;
        }
        l
    }
}

/// Separation between vehicles: a hard minimum and a soft repulsion in the cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Separation {
    /// Minimum distance while both fly, m (3-D distance between two 3-D vehicles,
    /// horizontal otherwise). Runs that come closer are rejected.
    pub min_distance_m: f64,
    /// K_s of the pair penalty K_s exp(−d²/b_s), penalty units (0: none).
    pub weight: f64,
    /// b_s, m².
    pub width_b_m2: f64,
}

impl Default for Separation {
    fn default() -> Self {
        Separation {
            min_distance_m: 0.0,
            weight: 0.0,
            width_b_m2: 1.0,
        }
    }
}

/// An extended planning problem, SI.
#[derive(Clone, Copy)]
pub struct ExtendedProblem<'a> {
    /// Pseudo 3-D equations for [`Model::Pseudo`] and [`Model::SmoothTurn`] vehicles.
    pub formulation: Formulation,
    /// Terrain.
    pub terrain: &'a dyn Terrain,
    /// Static threats added to the penalty (moving threats are refused: H would vary).
    pub threats: &'a [Threat],
    /// Wind.
    pub wind: &'a Wind,
    /// K in [0, 1].
    pub k: f64,
    /// Penalty units per metre.
    pub penalty_per_m: f64,
    /// Ground clearance h_c (eq. 4.6) and the pseudo 3-D output altitude offset, m.
    pub clearance_m: f64,
    /// W of eq. 4.6, penalty units per (penalty length unit)².
    pub altitude_weight_w: f64,
    /// The vehicles (1 to [`MAX_VEHICLES`]).
    pub vehicles: &'a [Vehicle],
    /// Separation between vehicles.
    pub separation: Separation,
    /// Integration settings (the core's).
    pub integration: IntegrationParams,
}

/// Settings of the extended search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExtendedSearch {
    /// Initial heading bounds relative to the bearing to the first goal, rad.
    pub heading_offset_min_rad: f64,
    /// Upper heading bound, rad.
    pub heading_offset_max_rad: f64,
    /// Bound of the direction of −λ(0) relative to that bearing, rad (smooth heading).
    pub costate_direction_offset_max_rad: f64,
    /// |γ0| bound, rad (3-D).
    pub gamma_max_rad: f64,
    /// |u0| bound, rad/s (smooth heading).
    pub turn_rate_max_rps: f64,
    /// |η| bound of the waypoint jumps ν = η ρ₀.
    pub jump_max: f64,
    /// Bounds of λV(0) in units of C₀·T/V₀ (T = route length / V₀).
    pub lambda_v_bounds: (f64, f64),
    /// |h| bound of the H(0) shares, relative to each vehicle's initial running cost.
    pub h_share_max: f64,
    /// Distance that counts as meeting a waypoint or target, m.
    pub miss_tolerance_m: f64,
    /// Tolerance of the other (dimensionless) terminal residuals.
    pub residual_tolerance: f64,
    /// The genetic algorithm.
    pub ga: GaParams,
    /// GA members handed to Levenberg-Marquardt.
    pub refine_candidates: usize,
    /// Levenberg-Marquardt iterations per candidate.
    pub refine_iterations: usize,
    /// One vehicle: first try Levenberg-Marquardt (with Broyden updates) from a guess
    /// (for the smooth-heading model the cubic spline through the waypoints, then the
    /// straight-leg guess), and run the GA only when that does not converge.
    pub lm_from_guess: bool,
}

impl Default for ExtendedSearch {
    fn default() -> Self {
        ExtendedSearch {
            heading_offset_min_rad: -85f64.to_radians(),
            heading_offset_max_rad: 85f64.to_radians(),
            costate_direction_offset_max_rad: 85f64.to_radians(),
            gamma_max_rad: 30f64.to_radians(),
            turn_rate_max_rps: 0.5,
            jump_max: 4.0,
            lambda_v_bounds: (-2.0, 1.0),
            h_share_max: 0.5,
            miss_tolerance_m: 1e-3,
            residual_tolerance: 1e-6,
            ga: GaParams::default(),
            refine_candidates: 6,
            refine_iterations: 40,
            lm_from_guess: true,
        }
    }
}

/// Why an extended problem cannot be solved as posed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ExtendedError {
    /// No vehicles, or more than [`MAX_VEHICLES`].
    #[error("between 1 and {MAX_VEHICLES} vehicles, got {0}")]
    VehicleCount(usize),
    /// An airspeed is not positive or above [`crate::solve::MAX_AIRSPEED_MPS`].
    #[error(
        "vehicle {vehicle}: airspeed must be positive and at most {max} m/s, got {} m/s",
        crate::Num(*value),
        max = crate::solve::MAX_AIRSPEED_MPS
    )]
    Airspeed {
        /// Vehicle index.
        vehicle: usize,
        /// The value.
        value: f64,
    },
    /// K outside [0, 1].
    #[error("weight K must lie in [0, 1], got {0}")]
    Weight(f64),
    /// A number is not finite or out of its range.
    #[error("{0}")]
    Invalid(&'static str),
    /// A vehicle starts at its first goal.
    #[error("vehicle {0} starts at its first waypoint or target")]
    StartAtGoal(usize),
    /// A threat moves: the joint Hamiltonian would not be constant.
    #[error("moving threats are not supported by the extended planner")]
    MovingThreat,
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunEnd {
    /// Every vehicle reached its target.
    Arrived,
    /// No costate satisfies the optimality conditions at t = 0 for these unknowns.
    NoInitialCostate,
    /// H_uu not positive definite.
    LegendreClebsch,
    /// The Weierstrass excess went negative.
    Weierstrass,
    /// A 3-D path went below the terrain.
    BelowTerrain,
    /// The varying-speed airspeed fell under half its initial value.
    TooSlow,
    /// Two vehicles came closer than the minimum separation.
    Separation,
    /// A path left the terrain's extent.
    LeftTerrain,
    /// The run reached the time limit.
    TimeLimit,
    /// A non-finite number appeared.
    NonFinite,
    /// A multiple-shooting segment reached its end time.
    SegmentEnd,
}

/// One recorded node of a vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    /// Time, s.
    pub t_s: f64,
    /// State.
    pub state: [f64; NV],
    /// Its rate.
    pub rate: [f64; NV],
    /// The evaluation (controls, H, Legendre-Clebsch margin).
    pub eval: Eval,
}

/// One vehicle's part of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleRun {
    /// Whether it reached its target (its closest approach after every waypoint).
    pub arrived: bool,
    /// Arrival time (or the end of the run), s.
    pub tf_s: f64,
    /// Its cost (running cost plus half the pair penalties), penalty units · s.
    pub cost: f64,
    /// Distance to the target at arrival (or at the end), m.
    pub miss_m: f64,
    /// Miss signed by the side passed, m.
    pub signed_miss_m: f64,
    /// Signed miss at each waypoint passed, m.
    pub waypoint_signed_miss_m: Vec<f64>,
    /// The arrival condition's residual (zero at a free arrival time).
    pub arrival_h: f64,
    /// Free-final-state costate residuals (dimensionless; see [`vehicle::terminal_residuals`]).
    pub terminal: [f64; 2],
    /// Largest |ψ̇| met, rad/s.
    pub max_turn_rate_rps: f64,
    /// Smallest height above the terrain met (3-D), m.
    pub min_clearance_m: f64,
    /// Smallest Legendre-Clebsch margin met.
    pub min_legendre: f64,
    /// Nodes (when recorded).
    pub nodes: Vec<Node>,
}

/// The outcome of one joint shot.
#[derive(Clone, Debug, PartialEq)]
pub struct JointRun {
    /// Why it ended.
    pub end: RunEnd,
    /// The vehicles.
    pub vehicles: Vec<VehicleRun>,
    /// Smallest distance between two flying vehicles, m (∞ for one vehicle).
    pub min_separation_m: f64,
    /// RK4 steps.
    pub steps: usize,
    /// Every vehicle's state at the end.
    pub final_states: Vec<[f64; NV]>,
    /// Which vehicles were still flying at the end.
    pub final_flying: Vec<bool>,
    /// Time at the end, s.
    pub t_end_s: f64,
}

/// Where a run (or one segment of a multiple-shooting run) starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Segment {
    pub(crate) t0: f64,
    pub(crate) ys: States,
    pub(crate) flying: [bool; MAX_VEHICLES],
    pub(crate) goal: [usize; MAX_VEHICLES],
    pub(crate) rho0: [f64; MAX_VEHICLES],
}

pub(crate) type States = [[f64; NV]; MAX_VEHICLES];

pub(crate) struct Layout {
    pub(crate) bounds: Vec<(f64, f64)>,
    /// first unknown of each vehicle
    pub(crate) offset: Vec<usize>,
    /// first H share
    pub(crate) h_offset: usize,
    pub(crate) bearing: Vec<f64>,
    pub(crate) h_scale: Vec<f64>,
    pub(crate) len: Vec<f64>,
    pub(crate) time_scale: Vec<f64>,
    pub(crate) residuals: usize,
}

impl<'a> ExtendedProblem<'a> {
    pub(crate) fn env(&self) -> Env {
        Env {
            formulation: self.formulation,
            k: self.k,
            penalty_per_m: self.penalty_per_m,
            clearance_m: self.clearance_m,
            altitude_weight_w: self.altitude_weight_w,
        }
    }

    /// Fields at a point (static world).
    #[must_use]
    pub fn fields(&self, north_m: f64, east_m: f64) -> Fields {
        let terrain = self.terrain.sample(north_m, east_m);
        let th = threats_sample(self.threats, north_m, east_m, 0.0);
        Fields {
            terrain,
            g: terrain.f + th.f,
            gx: terrain.fx + th.fx,
            gy: terrain.fy + th.fy,
            gt: 0.0,
            wind: self.wind.sample(north_m, east_m),
        }
    }

    fn validate(&self) -> Result<(), ExtendedError> {
        let n = self.vehicles.len();
        if n == 0 || n > MAX_VEHICLES {
            return Err(ExtendedError::VehicleCount(n));
        }
        if !(0.0..=1.0).contains(&self.k) {
            return Err(ExtendedError::Weight(self.k));
        }
        if !self.penalty_per_m.is_finite() || !self.clearance_m.is_finite() {
            return Err(ExtendedError::Invalid(
                "penalty scale and clearance must be finite",
            ));
        }
        if self.clearance_m < 0.0 {
            return Err(ExtendedError::Invalid(
                "clearance must be at least 0 m (a negative one is a path below the ground)",
            ));
        }
        if !(self.altitude_weight_w >= 0.0 && self.altitude_weight_w.is_finite()) {
            return Err(ExtendedError::Invalid(
                "altitude weight W must be ≥ 0 and finite",
            ));
        }
        let s = &self.separation;
        if !(s.min_distance_m >= 0.0 && s.weight >= 0.0 && s.width_b_m2 > 0.0)
            || !(s.min_distance_m.is_finite() && s.weight.is_finite() && s.width_b_m2.is_finite())
        {
            return Err(ExtendedError::Invalid(
                "separation: distance and weight ≥ 0, width > 0, all finite",
            ));
        }
        if let Some(problem) = self.threats.iter().find_map(|t| t.check().err()) {
            return Err(ExtendedError::Invalid(problem));
        }
        self.wind.check().map_err(ExtendedError::Invalid)?;
        if self.threats.iter().any(|t| t.speed_mps != 0.0) {
            return Err(ExtendedError::MovingThreat);
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            if !(v.airspeed_mps > 0.0 && v.airspeed_mps <= crate::solve::MAX_AIRSPEED_MPS) {
                return Err(ExtendedError::Airspeed {
                    vehicle: i,
                    value: v.airspeed_mps,
                });
            }
            let finite = [
                v.start_north_m,
                v.start_east_m,
                v.target_north_m,
                v.target_east_m,
            ]
            .iter()
            .chain(v.waypoints.iter().flat_map(|w| [&w.0, &w.1]))
            .chain(v.start_altitude_m.iter())
            .chain(v.initial_heading_rad.iter())
            .all(|x| x.is_finite());
            if !finite {
                return Err(ExtendedError::Invalid("a vehicle position is not finite"));
            }
            let g = v.goal(0);
            if (g.0 - v.start_north_m).hypot(g.1 - v.start_east_m) <= 1e-6 {
                return Err(ExtendedError::StartAtGoal(i));
            }
            match v.model {
                Model::SmoothTurn { turn_weight_w } => {
                    if !(turn_weight_w > 0.0 && turn_weight_w.is_finite()) {
                        return Err(ExtendedError::Invalid("turn weight W must be > 0"));
                    }
                }
                Model::ThreeDVarying(af) => {
                    let ok = [
                        af.mass_kg,
                        af.wing_area_m2,
                        af.density_kgpm3,
                        af.gravity_mps2,
                    ]
                    .iter()
                    .all(|x| *x > 0.0 && x.is_finite())
                        && [af.drag_0, af.drag_induced_k, af.max_thrust_n]
                            .iter()
                            .all(|x| *x >= 0.0 && x.is_finite());
                    if !ok {
                        return Err(ExtendedError::Invalid(
                            "airframe: mass, area, density, gravity > 0; drag and thrust ≥ 0",
                        ));
                    }
                }
                Model::Pseudo | Model::ThreeD => {}
            }
            if !v.waypoints.is_empty() && !matches!(v.model, Model::SmoothTurn { .. }) {
                return Err(ExtendedError::Invalid(
                    "waypoints need the smooth-heading model (a turn weight W)",
                ));
            }
        }
        Ok(())
    }

    pub(crate) fn layout(&self, sp: &ExtendedSearch) -> Layout {
        let env = self.env();
        let mut bounds = Vec::new();
        let mut offset = Vec::new();
        let mut bearing = Vec::new();
        let mut h_scale = Vec::new();
        let mut len = Vec::new();
        let mut time_scale = Vec::new();
        let mut residuals = 0;
        let hb = (sp.heading_offset_min_rad, sp.heading_offset_max_rad);
        let cd = sp.costate_direction_offset_max_rad;
        for v in self.vehicles {
            offset.push(bounds.len());
            let g = v.goal(0);
            bearing.push((g.1 - v.start_east_m).atan2(g.0 - v.start_north_m));
            match v.model {
                Model::Pseudo => bounds.push(hb),
                Model::SmoothTurn { .. } => {
                    if v.initial_heading_rad.is_some() {
                        bounds.push((-cd, cd));
                        bounds.push((-sp.turn_rate_max_rps, sp.turn_rate_max_rps));
                    } else {
                        bounds.push(hb);
                        bounds.push((-cd, cd));
                    }
                    for _ in &v.waypoints {
                        bounds.push((-sp.jump_max, sp.jump_max));
                    }
                }
                Model::ThreeD => {
                    bounds.push(hb);
                    bounds.push((-sp.gamma_max_rad, sp.gamma_max_rad));
                }
                Model::ThreeDVarying(_) => {
                    bounds.push(hb);
                    bounds.push((-sp.gamma_max_rad, sp.gamma_max_rad));
                    bounds.push(sp.lambda_v_bounds);
                }
            }
            let fl = self.fields(v.start_north_m, v.start_east_m);
            let c0 = 1.0 - env.k + env.k * env.penalty_per_m * fl.g;
            h_scale.push(c0.abs().max(1e-6));
            let l = v.route_length_m();
            len.push(l);
            time_scale.push(l / v.airspeed_mps);
            residuals += 2 + vehicle::terminal_residual_count(&v.model) + v.waypoints.len();
        }
        let h_offset = bounds.len();
        for i in 0..self.vehicles.len().saturating_sub(1) {
            let b = sp.h_share_max * h_scale[i];
            bounds.push((-b, b));
        }
        Layout {
            bounds,
            offset,
            h_offset,
            bearing,
            h_scale,
            len,
            time_scale,
            residuals,
        }
    }

    /// The unknowns of the W → 0, straight-leg path: heading and −λ along the bearing to
    /// the first goal, no turn, level flight, and at each waypoint the jump that turns −λ
    /// onto the next leg (η = −tan θ for a turn θ); H shares 0.
    pub(crate) fn straight_guess(&self, lay: &Layout) -> Vec<f64> {
        let mut p = vec![0.0; lay.bounds.len()];
        for (i, v) in self.vehicles.iter().enumerate() {
            let o = lay.offset[i];
            match v.model {
                Model::SmoothTurn { .. } => {
                    let mut prev = (v.start_north_m, v.start_east_m);
                    for k in 0..v.waypoints.len() {
                        let a = v.goal(k);
                        let b = v.goal(k + 1);
                        let din = (a.1 - prev.1).atan2(a.0 - prev.0);
                        let dout = (b.1 - a.1).atan2(b.0 - a.0);
                        let th = unwrap_near(dout, din) - din;
                        p[o + 2 + k] =
                            (-th.tan()).clamp(lay.bounds[o + 2 + k].0, lay.bounds[o + 2 + k].1);
                        prev = a;
                    }
                    if let Some(h) = v.initial_heading_rad {
                        // −λ toward the first goal; the turn rate that starts the turn
                        p[o] = 0.0;
                        p[o + 1] = 0.0;
                        let _ = h;
                    }
                }
                Model::ThreeDVarying(_) => p[o + 2] = -1.0,
                Model::Pseudo | Model::ThreeD => {}
            }
        }
        p
    }

    /// One smooth-heading vehicle: the unknowns of the cubic spline through the start,
    /// the waypoints and the target (the elastica's small-deflection limit: the turn
    /// rate u = Vκ continuous, its rate u̇ = V²κ' jumping at the waypoints, κ = 0 at the
    /// free final heading, and at the start the given heading or, when it is free,
    /// κ = 0 as λψ(0) = 0). In the frame of the start → target line the path is y(x),
    /// so it needs the waypoints in order along that line and a given heading within
    /// 80° of it; `None` otherwise (and for every other model or several vehicles).
    ///
    /// The costates follow from the spline at the start and its jumps: with H = 0,
    /// ρ0 V cos δ = C − W u0² and ρ0 V sin δ = −2W u̇0 (δ the angle from the heading to
    /// −λ), and at waypoint k the costate jump ν_k = 2W Δu̇_k / V, η_k = ν_k / ρ0.
    pub(crate) fn spline_guess(&self, lay: &Layout) -> Option<Vec<f64>> {
        let [v] = self.vehicles else { return None };
        let Model::SmoothTurn { turn_weight_w: w } = v.model else {
            return None;
        };
        let (sn, se) = (v.start_north_m, v.start_east_m);
        let (dn, de) = (v.target_north_m - sn, v.target_east_m - se);
        let len = dn.hypot(de);
        if !(len > 0.0) {
            return None;
        }
        let beta = de.atan2(dn);
        let (sb, cb) = beta.sin_cos();
        // knots: start, waypoints, target in the line's frame
        let mut xs = vec![0.0];
        let mut ys = vec![0.0];
        for k in 0..=v.waypoints.len() {
            let g = v.goal(k);
            let (pn, pe) = (g.0 - sn, g.1 - se);
            xs.push(pn * cb + pe * sb);
            ys.push(-pn * sb + pe * cb);
        }
        let n = xs.len() - 1;
        let h: Vec<f64> = xs.windows(2).map(|q| q[1] - q[0]).collect();
        if h.iter().any(|d| !(*d > 1e-6 * len)) {
            return None;
        }
        let slope0 = match v.initial_heading_rad {
            Some(psi) => {
                let t = unwrap_near(psi, beta) - beta;
                if t.abs() > 80f64.to_radians() {
                    return None;
                }
                Some(t.tan())
            }
            None => None,
        };
        // second derivatives M_i: clamped (given heading) or natural start, natural end
        let m1 = n + 1;
        let mut a = vec![0.0; m1 * m1];
        let mut b = vec![0.0; m1];
        match slope0 {
            Some(s0) => {
                a[0] = 2.0 * h[0];
                a[1] = h[0];
                b[0] = 6.0 * ((ys[1] - ys[0]) / h[0] - s0);
            }
            None => a[0] = 1.0,
        }
        for i in 1..n {
            a[i * m1 + i - 1] = h[i - 1];
            a[i * m1 + i] = 2.0 * (h[i - 1] + h[i]);
            a[i * m1 + i + 1] = h[i];
            b[i] = 6.0 * ((ys[i + 1] - ys[i]) / h[i] - (ys[i] - ys[i - 1]) / h[i - 1]);
        }
        a[n * m1 + n] = 1.0;
        let mm = search::solve_dense(a, b, m1)?;
        // (θ, κ, dκ/ds) at x = x_i + t on interval i
        let at = |i: usize, t: f64| {
            let y1 = (ys[i + 1] - ys[i]) / h[i] - h[i] * (2.0 * mm[i] + mm[i + 1]) / 6.0
                + mm[i] * t
                + (mm[i + 1] - mm[i]) * t * t / (2.0 * h[i]);
            let y2 = mm[i] + (mm[i + 1] - mm[i]) * t / h[i];
            let y3 = (mm[i + 1] - mm[i]) / h[i];
            let g = 1.0 + y1 * y1;
            let k = y2 / g.powf(1.5);
            let dk = (y3 / g.powf(1.5) - 3.0 * y1 * y2 * y2 / g.powf(2.5)) / g.sqrt();
            (y1.atan(), k, dk)
        };
        let vv = v.airspeed_mps;
        let c = lay.h_scale[0];
        let (th0, k0, dk0) = at(0, 0.0);
        let u0 = vv * k0;
        let ud0 = vv * vv * dk0;
        let along = c - w * u0 * u0;
        if !(along > 0.0) {
            return None;
        }
        let delta = (-2.0 * w * ud0).atan2(along);
        let rho0 = along / (vv * delta.cos());
        let o = lay.offset[0];
        let bear = lay.bearing[0];
        let heading = beta + th0;
        let mut p = vec![0.0; lay.bounds.len()];
        if v.initial_heading_rad.is_some() {
            p[o] = unwrap_near(heading + delta, bear) - bear;
            p[o + 1] = u0;
        } else {
            p[o] = unwrap_near(heading, bear) - bear;
            p[o + 1] = unwrap_near(heading + delta, bear) - bear;
        }
        for k in 0..v.waypoints.len() {
            let (_, _, dkl) = at(k, h[k]);
            let (_, _, dkr) = at(k + 1, 0.0);
            p[o + 2 + k] = 2.0 * w * vv * (dkr - dkl) / rho0;
        }
        let ok = p.iter().all(|x| x.is_finite());
        for (x, (lo, hi)) in p.iter_mut().zip(&lay.bounds) {
            *x = x.clamp(*lo, *hi);
        }
        ok.then_some(p)
    }

    fn start_altitude(&self, v: &Vehicle) -> f64 {
        v.start_altitude_m.unwrap_or_else(|| {
            self.terrain.sample(v.start_north_m, v.start_east_m).f + self.clearance_m
        })
    }

    /// Decodes the unknowns into each vehicle's initial parameters and waypoint jumps.
    pub(crate) fn decode(&self, lay: &Layout, p: &[f64]) -> (Vec<Initial>, Vec<Vec<f64>>) {
        let n = self.vehicles.len();
        let mut shares = vec![0.0; n];
        if n > 1 {
            let mut sum = 0.0;
            for (i, s) in shares.iter_mut().enumerate().take(n - 1) {
                *s = p[lay.h_offset + i];
                sum += *s;
            }
            shares[n - 1] = -sum;
        }
        let mut inis = Vec::with_capacity(n);
        let mut jumps = Vec::with_capacity(n);
        for (i, v) in self.vehicles.iter().enumerate() {
            let o = lay.offset[i];
            let b = lay.bearing[i];
            let mut ini = Initial {
                h_share: shares[i],
                altitude_m: self.start_altitude(v),
                ..Initial::default()
            };
            let mut jw = Vec::new();
            match v.model {
                Model::Pseudo => ini.heading_rad = b + p[o],
                Model::SmoothTurn { .. } => {
                    if let Some(h) = v.initial_heading_rad {
                        ini.heading_rad = h;
                        ini.costate_direction_rad = b + p[o];
                        ini.turn_rate_rps = p[o + 1];
                    } else {
                        ini.heading_rad = b + p[o];
                        ini.costate_direction_rad = b + p[o + 1];
                    }
                    jw = p[o + 2..o + 2 + v.waypoints.len()].to_vec();
                }
                Model::ThreeD => {
                    ini.heading_rad = b + p[o];
                    ini.gamma_rad = p[o + 1];
                }
                Model::ThreeDVarying(_) => {
                    ini.heading_rad = b + p[o];
                    ini.gamma_rad = p[o + 1];
                    let c0 = lay.h_scale[i];
                    ini.lambda_v = p[o + 2] * c0 * lay.time_scale[i] / v.airspeed_mps;
                }
            }
            inis.push(ini);
            jumps.push(jw);
        }
        (inis, jumps)
    }

    /// Separation penalty terms for every flying vehicle.
    fn couplings(&self, ys: &States, flying: &[bool]) -> [Coupling; MAX_VEHICLES] {
        let mut out = [Coupling::default(); MAX_VEHICLES];
        let s = &self.separation;
        if s.weight == 0.0 {
            return out;
        }
        let n = self.vehicles.len();
        for i in 0..n {
            if !flying[i] {
                continue;
            }
            for j in i + 1..n {
                if !flying[j] {
                    continue;
                }
                let d = self.pair_delta(i, j, ys);
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let phi = s.weight * (-d2 / s.width_b_m2).exp();
                let a = -2.0 * phi / s.width_b_m2;
                out[i].penalty += phi;
                out[j].penalty += phi;
                for k in 0..3 {
                    out[i].gradient[k] += a * d[k];
                    out[j].gradient[k] -= a * d[k];
                }
            }
        }
        out
    }

    /// r_i − r_j, with the altitude only when both vehicles are 3-D.
    fn pair_delta(&self, i: usize, j: usize, ys: &States) -> [f64; 3] {
        let (mi, mj) = (&self.vehicles[i].model, &self.vehicles[j].model);
        let dz = match (vehicle::altitude(mi, &ys[i]), vehicle::altitude(mj, &ys[j])) {
            (Some(a), Some(b)) => a - b,
            _ => 0.0,
        };
        [ys[i][0] - ys[j][0], ys[i][1] - ys[j][1], dz]
    }

    fn eval_all(
        &self,
        ys: &States,
        flying: &[bool],
        rates: &mut States,
        evals: &mut [Eval; MAX_VEHICLES],
        controls: bool,
    ) {
        let env = self.env();
        let cps = self.couplings(ys, flying);
        for (i, v) in self.vehicles.iter().enumerate() {
            if !flying[i] {
                rates[i] = [0.0; NV];
                continue;
            }
            let fl = self.fields(ys[i][0], ys[i][1]);
            let ev = vehicle::eval_with(
                &v.model,
                &env,
                &fl,
                v.airspeed_mps,
                &ys[i],
                &cps[i],
                controls,
            );
            rates[i] = ev.rate;
            evals[i] = ev;
        }
    }

    fn near_distance(&self, v: &Vehicle) -> f64 {
        self.integration
            .near_distance_m
            .unwrap_or(1.5 * v.airspeed_mps * self.integration.dt_far_s)
    }

    /// Integrates one joint extremal from the decoded unknowns.
    fn shoot_decoded(&self, inis: &[Initial], jumps: &[Vec<f64>], record: bool) -> JointRun {
        let env = self.env();
        let mut flying = [false; MAX_VEHICLES];
        let mut ys: States = [[0.0; NV]; MAX_VEHICLES];
        let mut rho0 = [0.0; MAX_VEHICLES];
        let runs = self.empty_runs();
        let mut jr = JointRun {
            end: RunEnd::Arrived,
            vehicles: Vec::new(),
            min_separation_m: f64::INFINITY,
            steps: 0,
            final_states: Vec::new(),
            final_flying: Vec::new(),
            t_end_s: 0.0,
        };
        // initial costates need the coupling at the start positions
        for (i, v) in self.vehicles.iter().enumerate() {
            ys[i][0] = v.start_north_m;
            ys[i][1] = v.start_east_m;
            if v.model.is_3d() {
                ys[i][2] = inis[i].altitude_m;
            }
            flying[i] = true;
        }
        let cps = self.couplings(&ys, &flying);
        for (i, v) in self.vehicles.iter().enumerate() {
            let fl = self.fields(v.start_north_m, v.start_east_m);
            match vehicle::initial_state(
                &v.model,
                &env,
                &fl,
                v.airspeed_mps,
                (v.start_north_m, v.start_east_m),
                &inis[i],
                &cps[i],
            ) {
                Some(y) => {
                    let l = vehicle::horizontal_costates(&v.model, &y);
                    rho0[i] = l[0].hypot(l[1]);
                    ys[i] = y;
                }
                None => {
                    jr.end = RunEnd::NoInitialCostate;
                    return self.finish(jr, runs, &ys, &flying, 0.0);
                }
            }
        }
        let seg = Segment {
            t0: 0.0,
            ys,
            flying,
            goal: [0; MAX_VEHICLES],
            rho0,
        };
        self.run_from(&seg, jumps, None, record, runs, jr)
    }

    pub(crate) fn empty_runs(&self) -> Vec<VehicleRun> {
        self.vehicles
            .iter()
            .map(|_| VehicleRun {
                arrived: false,
                tf_s: 0.0,
                cost: 0.0,
                miss_m: f64::INFINITY,
                signed_miss_m: f64::INFINITY,
                waypoint_signed_miss_m: Vec::new(),
                arrival_h: 0.0,
                terminal: [0.0; 2],
                max_turn_rate_rps: 0.0,
                min_clearance_m: f64::INFINITY,
                min_legendre: f64::INFINITY,
                nodes: Vec::new(),
            })
            .collect()
    }

    /// Integrates from a segment's start until every vehicle has arrived, a run ends,
    /// or `t_stop` (then the end is [`RunEnd::SegmentEnd`]).
    #[allow(clippy::too_many_lines)]
    pub(crate) fn run_from(
        &self,
        seg: &Segment,
        jumps: &[Vec<f64>],
        t_stop: Option<f64>,
        record: bool,
        mut runs: Vec<VehicleRun>,
        mut jr: JointRun,
    ) -> JointRun {
        let n = self.vehicles.len();
        let ip = &self.integration;
        let mut ys = seg.ys;
        let mut flying = seg.flying;
        let mut goal = seg.goal;
        let rho0 = seg.rho0;
        let mut rates: States = [[0.0; NV]; MAX_VEHICLES];
        let mut evals = [Eval::default(); MAX_VEHICLES];
        self.eval_all(&ys, &flying, &mut rates, &mut evals, true);
        let mut t = seg.t0;
        if let Some(e) = self.check(&ys, &rates, &evals, &flying, &mut runs) {
            jr.end = e;
            return self.finish(jr, runs, &ys, &flying, t);
        }
        let near: Vec<f64> = self
            .vehicles
            .iter()
            .map(|v| self.near_distance(v))
            .collect();
        let extent = self.terrain.extent();
        let range_rate = |i: usize, k: usize, y: &[f64; NV], d: &[f64; NV]| {
            let g = self.vehicles[i].goal(k);
            (y[0] - g.0) * d[0] + (y[1] - g.1) * d[1]
        };
        let mut rr = [0.0; MAX_VEHICLES];
        for i in 0..n {
            rr[i] = range_rate(i, goal[i], &ys[i], &rates[i]);
        }
        let mut k2: States = [[0.0; NV]; MAX_VEHICLES];
        let mut k3: States = [[0.0; NV]; MAX_VEHICLES];
        let mut k4: States = [[0.0; NV]; MAX_VEHICLES];
        let mut tmp: States = [[0.0; NV]; MAX_VEHICLES];
        let mut ys1: States = [[0.0; NV]; MAX_VEHICLES];
        let mut rates1: States = [[0.0; NV]; MAX_VEHICLES];
        let mut evals1 = [Eval::default(); MAX_VEHICLES];
        let mut scratch = [Eval::default(); MAX_VEHICLES];
        let mut prev: States = [[0.0; NV]; MAX_VEHICLES];
        loop {
            if record {
                for i in 0..n {
                    if flying[i] {
                        runs[i].nodes.push(Node {
                            t_s: t,
                            state: ys[i],
                            rate: rates[i],
                            eval: evals[i],
                        });
                    }
                }
            }
            // step: the smallest any flying vehicle asks for
            let mut h = ip.dt_far_s;
            for i in 0..n {
                if !flying[i] {
                    continue;
                }
                let g = self.vehicles[i].goal(goal[i]);
                let dist = (ys[i][0] - g.0).hypot(ys[i][1] - g.1);
                let mut hi = if dist < near[i] {
                    ip.dt_near_s
                } else {
                    ip.dt_far_s
                };
                let turn = evals[i].turn_rate;
                if turn * hi > ip.max_heading_step_rad {
                    hi = (ip.max_heading_step_rad / turn).max(ip.dt_min_s);
                }
                h = h.min(hi);
            }
            let mut stop_now = false;
            if let Some(ts) = t_stop
                && t + h >= ts - 1e-12
            {
                h = ts - t;
                stop_now = true;
            }
            // RK4 over the flying vehicles (the others have zero rates); the inner stages'
            // evaluations are only rates, so their controls' angles are not computed
            for i in 0..n {
                tmp[i] = axpy(&ys[i], 0.5 * h, &rates[i]);
            }
            self.eval_all(&tmp, &flying, &mut k2, &mut scratch, false);
            for i in 0..n {
                tmp[i] = axpy(&ys[i], 0.5 * h, &k2[i]);
            }
            self.eval_all(&tmp, &flying, &mut k3, &mut scratch, false);
            for i in 0..n {
                tmp[i] = axpy(&ys[i], h, &k3[i]);
            }
            self.eval_all(&tmp, &flying, &mut k4, &mut scratch, false);
            for i in 0..n {
                let mut y1 = ys[i];
                for c in 0..NV {
                    y1[c] += h / 6.0 * (rates[i][c] + 2.0 * k2[i][c] + 2.0 * k3[i][c] + k4[i][c]);
                }
                ys1[i] = y1;
            }
            self.eval_all(&ys1, &flying, &mut rates1, &mut evals1, true);
            jr.steps += 1;
            // events: closest approach to each vehicle's current goal inside the step
            let mut first = f64::INFINITY;
            let mut at = [f64::INFINITY; MAX_VEHICLES];
            for i in 0..n {
                if !flying[i] {
                    continue;
                }
                let rr1 = range_rate(i, goal[i], &ys1[i], &rates1[i]);
                if rr[i] < 0.0 && rr1 >= 0.0 {
                    let s = locate(&ys[i], &rates[i], &ys1[i], &rates1[i], h, |y, d| {
                        range_rate(i, goal[i], y, d)
                    });
                    at[i] = s;
                    first = first.min(s);
                }
            }
            // only the first n entries are live: copying them alone keeps the step cheap
            prev[..n].copy_from_slice(&ys[..n]);
            if first.is_finite() {
                // restart every vehicle at the first event, on each step's Hermite cubic
                let tc = t + first * h;
                for i in 0..n {
                    if flying[i] {
                        ys[i] = hermite(&ys[i], &rates[i], &ys1[i], &rates1[i], h, first).0;
                    }
                }
                self.eval_all(&ys, &flying, &mut rates, &mut evals, true);
                self.track_separation(&prev, &ys, &flying, &mut jr);
                t = tc;
                for i in 0..n {
                    if !(flying[i] && at[i] - first <= 1e-9) {
                        continue;
                    }
                    let v = &self.vehicles[i];
                    let gl = v.goal(goal[i]);
                    let d = [ys[i][0] - gl.0, ys[i][1] - gl.1];
                    let w = [rates[i][0], rates[i][1]];
                    let wn = w[0].hypot(w[1]);
                    let miss = d[0].hypot(d[1]);
                    let signed = if wn > 0.0 {
                        (w[0] * d[1] - w[1] * d[0]) / wn
                    } else {
                        miss
                    };
                    if record {
                        runs[i].nodes.push(Node {
                            t_s: t,
                            state: ys[i],
                            rate: rates[i],
                            eval: evals[i],
                        });
                    }
                    if goal[i] < v.waypoints.len() {
                        runs[i].waypoint_signed_miss_m.push(signed);
                        // ν ⟂ ẋ keeps H continuous (eq. 2.90)
                        let eta = jumps[i].get(goal[i]).copied().unwrap_or(0.0);
                        if wn > 0.0 {
                            let nu = [-w[1] / wn * eta * rho0[i], w[0] / wn * eta * rho0[i]];
                            vehicle::jump_costates(&v.model, &mut ys[i], nu);
                        }
                        goal[i] += 1;
                    } else {
                        let r = &mut runs[i];
                        r.arrived = true;
                        r.tf_s = t;
                        r.cost = ys[i][IJ];
                        r.miss_m = miss;
                        r.signed_miss_m = signed;
                        r.arrival_h = evals[i].arrival_h;
                        r.terminal = vehicle::terminal_residuals(
                            &v.model,
                            &ys[i],
                            v.route_length_m() / v.airspeed_mps,
                        )
                        .0;
                        flying[i] = false;
                    }
                }
                self.eval_all(&ys, &flying, &mut rates, &mut evals, true);
                for i in 0..n {
                    if flying[i] {
                        rr[i] = range_rate(i, goal[i], &ys[i], &rates[i]);
                    }
                }
            } else {
                ys[..n].copy_from_slice(&ys1[..n]);
                rates[..n].copy_from_slice(&rates1[..n]);
                evals[..n].copy_from_slice(&evals1[..n]);
                self.track_separation(&prev, &ys, &flying, &mut jr);
                t = if stop_now {
                    t_stop.unwrap_or(t + h)
                } else {
                    t + h
                };
                for i in 0..n {
                    if flying[i] {
                        rr[i] = range_rate(i, goal[i], &ys[i], &rates[i]);
                    }
                }
            }
            if !flying[..n].iter().any(|&f| f) {
                jr.end = RunEnd::Arrived;
                return self.finish(jr, runs, &ys, &flying, t);
            }
            let mut end = self.check(&ys, &rates, &evals, &flying, &mut runs);
            if end.is_none() && jr.min_separation_m < self.separation.min_distance_m {
                end = Some(RunEnd::Separation);
            }
            if end.is_none()
                && let Some(ex) = extent
                && (0..n).any(|i| flying[i] && !ex.contains(ys[i][0], ys[i][1]))
            {
                end = Some(RunEnd::LeftTerrain);
            }
            if end.is_none() && t >= ip.tf_max_s {
                end = Some(RunEnd::TimeLimit);
            }
            if end.is_none() && stop_now && !first.is_finite() {
                end = Some(RunEnd::SegmentEnd);
            }
            if let Some(e) = end {
                jr.end = e;
                if record {
                    for i in 0..n {
                        if flying[i] {
                            runs[i].nodes.push(Node {
                                t_s: t,
                                state: ys[i],
                                rate: rates[i],
                                eval: evals[i],
                            });
                        }
                    }
                }
                return self.finish(jr, runs, &ys, &flying, t);
            }
        }
    }

    /// The smallest pair distance over a step, on the straight segments between the
    /// nodes (relative motion linear over the step).
    fn track_separation(&self, a: &States, b: &States, flying: &[bool], jr: &mut JointRun) {
        let n = self.vehicles.len();
        for i in 0..n {
            if !flying[i] {
                continue;
            }
            for j in i + 1..n {
                if !flying[j] {
                    continue;
                }
                let d0 = self.pair_delta(i, j, a);
                let d1 = self.pair_delta(i, j, b);
                let dd = [d1[0] - d0[0], d1[1] - d0[1], d1[2] - d0[2]];
                let q = dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2];
                let s = if q > 0.0 {
                    (-(d0[0] * dd[0] + d0[1] * dd[1] + d0[2] * dd[2]) / q).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let m = [d0[0] + s * dd[0], d0[1] + s * dd[1], d0[2] + s * dd[2]];
                let dist = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
                jr.min_separation_m = jr.min_separation_m.min(dist);
            }
        }
    }

    fn check(
        &self,
        ys: &States,
        rates: &States,
        evals: &[Eval; MAX_VEHICLES],
        flying: &[bool],
        runs: &mut [VehicleRun],
    ) -> Option<RunEnd> {
        for (i, v) in self.vehicles.iter().enumerate() {
            if !flying[i] {
                continue;
            }
            let ev = &evals[i];
            let r = &mut runs[i];
            r.max_turn_rate_rps = r.max_turn_rate_rps.max(ev.turn_rate);
            r.min_legendre = r.min_legendre.min(ev.legendre);
            if !(ys[i].iter().all(|x| x.is_finite()) && rates[i].iter().all(|x| x.is_finite())) {
                return Some(RunEnd::NonFinite);
            }
            if !(ev.legendre > 0.0) {
                return Some(RunEnd::LegendreClebsch);
            }
            if vehicle::weierstrass_excess(&v.model, &ys[i], ev) < 0.0 {
                return Some(RunEnd::Weierstrass);
            }
            if let Some(z) = vehicle::altitude(&v.model, &ys[i]) {
                let c = z - self.terrain.sample(ys[i][0], ys[i][1]).f;
                r.min_clearance_m = r.min_clearance_m.min(c);
                if c < 0.0 {
                    return Some(RunEnd::BelowTerrain);
                }
            }
            if let Model::ThreeDVarying(_) = v.model
                && !(ev.speed_mps > 0.5 * v.airspeed_mps)
            {
                return Some(RunEnd::TooSlow);
            }
        }
        None
    }

    fn finish(
        &self,
        mut jr: JointRun,
        mut runs: Vec<VehicleRun>,
        ys: &States,
        flying: &[bool],
        t: f64,
    ) -> JointRun {
        jr.final_states = ys[..self.vehicles.len()].to_vec();
        jr.final_flying = flying[..self.vehicles.len()].to_vec();
        jr.t_end_s = t;
        for (i, v) in self.vehicles.iter().enumerate() {
            if flying[i] || !runs[i].arrived {
                let r = &mut runs[i];
                r.tf_s = t;
                r.cost = ys[i][IJ];
                r.miss_m = (ys[i][0] - v.target_north_m).hypot(ys[i][1] - v.target_east_m);
                r.signed_miss_m = r.miss_m;
            }
        }
        jr.vehicles = runs;
        jr
    }

    /// Trajectory samples of one vehicle's recorded nodes.
    #[must_use]
    pub fn trajectory(&self, i: usize, run: &VehicleRun) -> Trajectory {
        let v = &self.vehicles[i];
        let mut samples: Vec<Sample> = Vec::with_capacity(run.nodes.len());
        let mut prev = f64::NAN;
        for nd in &run.nodes {
            let (n, e) = (nd.state[0], nd.state[1]);
            let ts = self.terrain.sample(n, e);
            let w = self.wind.sample(n, e);
            let (vn, ve) = (nd.rate[0], nd.rate[1]);
            let (alt, va) = match vehicle::altitude(&v.model, &nd.state) {
                Some(z) => (z, nd.rate[2]),
                None => (ts.f + self.clearance_m, vn * ts.fx + ve * ts.fy),
            };
            let hd = (ve - w.v).atan2(vn - w.u);
            let heading = if prev.is_nan() {
                hd
            } else {
                unwrap_near(hd, prev)
            };
            prev = heading;
            if samples.last().is_some_and(|s: &Sample| nd.t_s <= s.t_s) {
                continue;
            }
            samples.push(Sample {
                t_s: nd.t_s,
                north_m: n,
                east_m: e,
                altitude_m: alt,
                heading_rad: heading,
                speed_mps: (vn * vn + ve * ve + va * va).sqrt(),
                north_rate_mps: vn,
                east_rate_mps: ve,
                altitude_rate_mps: va,
            });
        }
        Trajectory { samples }
    }
}

fn axpy(y: &[f64; NV], a: f64, k: &[f64; NV]) -> [f64; NV] {
    let mut o = *y;
    for i in 0..NV {
        o[i] += a * k[i];
    }
    o
}

/// Zero of the range rate on the step's Hermite cubic (Illinois regula falsi), as a
/// fraction of the step.
fn locate(
    y0: &[f64; NV],
    d0: &[f64; NV],
    y1: &[f64; NV],
    d1: &[f64; NV],
    h: f64,
    rr: impl Fn(&[f64; NV], &[f64; NV]) -> f64,
) -> f64 {
    let f = |s: f64| {
        let (p, v) = hermite(y0, d0, y1, d1, h, s);
        rr(&p, &v)
    };
    let (mut a, mut b) = (0.0f64, 1.0f64);
    let (mut fa, mut fb) = (f(a), f(b));
    let mut side = 0i8;
    for _ in 0..60 {
        let s = if fb != fa {
            ((a * fb - b * fa) / (fb - fa)).clamp(a, b)
        } else {
            0.5 * (a + b)
        };
        let fs = f(s);
        if fs == 0.0 || (b - a) < 1e-13 {
            return s;
        }
        if fs < 0.0 {
            a = s;
            fa = fs;
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            b = s;
            fb = fs;
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    0.5 * (a + b)
}

/// One vehicle's planned path.
#[derive(Clone, Debug, PartialEq)]
pub struct VehiclePlan {
    /// Arrival time, s.
    pub tf_s: f64,
    /// Its cost, penalty units · s.
    pub cost: f64,
    /// Distance to the target at arrival, m.
    pub miss_m: f64,
    /// |signed miss| at each waypoint, m.
    pub waypoint_miss_m: Vec<f64>,
    /// The decoded initial conditions.
    pub initial: Initial,
    /// Largest |ψ̇| along the path, rad/s.
    pub max_turn_rate_rps: f64,
    /// Smallest height above the terrain (3-D; ∞ otherwise), m.
    pub min_clearance_m: f64,
    /// The run with its nodes.
    pub run: VehicleRun,
    /// Trajectory samples at the nodes.
    pub trajectory: Trajectory,
}

/// How an extended solve found its unknowns.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExtendedMethod {
    /// The report's GA over every unknown, then Levenberg-Marquardt (single shooting).
    GeneticThenLm,
    /// One vehicle: Levenberg-Marquardt from a guess (the spline or the straight-leg
    /// one) converged, so no GA ran (single shooting; see
    /// [`ExtendedSearch::lm_from_guess`]).
    LmFromGuess,
    /// One 3-D vehicle: multiple shooting seeded by the pseudo-3-D LTP extremal, solved
    /// by Levenberg-Marquardt (see [`crate::multishoot`]).
    MultipleShooting {
        /// Final time of the LTP seed, s.
        seed_tf_s: f64,
    },
}

/// What the extended solve did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ExtendedDiagnostics {
    /// How the unknowns were found.
    pub method: ExtendedMethod,
    /// Unknowns searched.
    pub unknowns: usize,
    /// Joint shots integrated.
    pub shots: usize,
    /// Shots ended early, by reason.
    pub rejected_runs: BTreeMap<RunEnd, usize>,
    /// GA generations run.
    pub generations: usize,
    /// Distinct joint extremals found that meet every condition.
    pub extremals: usize,
    /// Why nothing converged, if so.
    pub failure: Option<SolveFailure>,
}

/// The result of an extended solve.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtendedSolution {
    /// Whether `vehicles` is a joint extremal meeting every condition.
    pub valid: bool,
    /// Total cost of the joint extremal (or the closest shot).
    pub cost: f64,
    /// Each vehicle's plan (the closest shot when not valid, for display).
    pub vehicles: Vec<VehiclePlan>,
    /// Smallest distance between two flying vehicles, m (∞ for one vehicle).
    pub min_separation_m: f64,
    /// Total costs of the other joint extremals found, cheapest first.
    pub other_costs: Vec<f64>,
    /// The unknowns of the returned solution.
    pub unknowns: Vec<f64>,
    /// What the solve did.
    pub diagnostics: ExtendedDiagnostics,
}

struct Adapter<'p, 'a> {
    problem: &'p ExtendedProblem<'a>,
    lay: Layout,
    miss_tol: f64,
    res_tol: f64,
    shots: usize,
    rejected: BTreeMap<RunEnd, usize>,
    closest: Option<(f64, Vec<f64>)>,
}

impl ShootingProblem for Adapter<'_, '_> {
    fn bounds(&self) -> &[(f64, f64)] {
        &self.lay.bounds
    }

    fn shoot(&mut self, p: &[f64]) -> Shot {
        let (inis, jumps) = self.problem.decode(&self.lay, p);
        let run = self.problem.shoot_decoded(&inis, &jumps, false);
        self.shots += 1;
        let reached = run.end == RunEnd::Arrived;
        let pm = self.problem.penalty_per_m;
        let mut residual = Vec::with_capacity(self.lay.residuals);
        let mut fitness = 0.0;
        let mut cost = 0.0;
        let mut worst_miss: f64 = 0.0;
        for (i, (v, r)) in self.problem.vehicles.iter().zip(&run.vehicles).enumerate() {
            let len = self.lay.len[i];
            cost += r.cost;
            fitness += r.cost + pm * r.miss_m;
            residual.push(r.signed_miss_m / len);
            worst_miss = worst_miss.max(r.miss_m);
            residual.push(r.arrival_h / self.lay.h_scale[i]);
            fitness += (r.arrival_h / self.lay.h_scale[i]).abs() * len * pm;
            let m = vehicle::terminal_residual_count(&v.model);
            for k in 0..m {
                residual.push(r.terminal[k]);
                fitness += r.terminal[k].abs() * len * pm;
            }
            for k in 0..v.waypoints.len() {
                let wm = r.waypoint_signed_miss_m.get(k).copied();
                residual.push(wm.unwrap_or(len) / len);
                let g = v.goal(k);
                let miss = wm.map_or_else(
                    || {
                        let last = r
                            .nodes
                            .last()
                            .map_or((v.start_north_m, v.start_east_m), |nd| {
                                (nd.state[0], nd.state[1])
                            });
                        (last.0 - g.0).hypot(last.1 - g.1)
                    },
                    f64::abs,
                );
                worst_miss = worst_miss.max(miss);
                fitness += pm * miss;
            }
        }
        if !reached {
            *self.rejected.entry(run.end).or_insert(0) += 1;
            let l: f64 = self.lay.len.iter().sum();
            fitness += 10.0 * l * pm;
        } else if self.closest.as_ref().is_none_or(|(m, _)| worst_miss < *m) {
            self.closest = Some((worst_miss, p.to_vec()));
        }
        if !fitness.is_finite() {
            fitness = f64::MAX;
        }
        Shot {
            reached,
            residual,
            cost,
            fitness,
        }
    }

    fn converged(&self, s: &Shot) -> bool {
        if !s.reached {
            return false;
        }
        let mut k = 0;
        for (i, v) in self.problem.vehicles.iter().enumerate() {
            let len = self.lay.len[i];
            if (s.residual[k] * len).abs() > self.miss_tol {
                return false;
            }
            k += 1;
            let m = 1 + vehicle::terminal_residual_count(&v.model);
            if s.residual[k..k + m].iter().any(|r| r.abs() > self.res_tol) {
                return false;
            }
            k += m;
            for _ in 0..v.waypoints.len() {
                if (s.residual[k] * len).abs() > self.miss_tol {
                    return false;
                }
                k += 1;
            }
        }
        true
    }

    fn good_enough(&self, s: &Shot) -> bool {
        s.reached && s.residual.iter().all(|r| r.abs() < 0.005)
    }
}

/// Solves an extended problem: the report's GA over every unknown of every vehicle,
/// then Levenberg-Marquardt from the best distinct members; returns the cheapest
/// joint extremal meeting every condition. One 3-D vehicle is solved by multiple
/// shooting instead; one other vehicle first by Levenberg-Marquardt (Broyden updates)
/// from the spline guess (smooth heading) and the straight-leg guess, the GA running
/// only when that does not converge ([`ExtendedSearch::lm_from_guess`]).
///
/// # Errors
/// [`ExtendedError`] when the problem is ill-posed. A well-posed problem that finds no
/// solution returns `valid = false` with the closest shot and the diagnostics.
pub fn solve_extended(
    problem: &ExtendedProblem,
    search: &ExtendedSearch,
) -> Result<ExtendedSolution, ExtendedError> {
    problem.validate()?;
    if !(search.miss_tolerance_m > 0.0 && search.residual_tolerance > 0.0) {
        return Err(ExtendedError::Invalid("search tolerances must be positive"));
    }
    if !(search.heading_offset_min_rad < search.heading_offset_max_rad) {
        return Err(ExtendedError::Invalid(
            "heading offset min must be below max",
        ));
    }
    if !(search.lambda_v_bounds.0 < search.lambda_v_bounds.1) {
        return Err(ExtendedError::Invalid("λV bounds min must be below max"));
    }
    if let Some(ms) = crate::multishoot::solve_3d_single(problem, search)
        && ms.converged
    {
        return Ok(from_multiple_shooting(problem, search, ms));
    }
    let lay = problem.layout(search);
    let mut ad = Adapter {
        problem,
        lay,
        miss_tol: search.miss_tolerance_m,
        res_tol: search.residual_tolerance,
        shots: 0,
        rejected: BTreeMap::new(),
        closest: None,
    };
    let guess = problem.straight_guess(&ad.lay);
    let spans: Vec<f64> = ad.lay.bounds.iter().map(|(lo, hi)| hi - lo).collect();
    // one vehicle: Levenberg-Marquardt from the spline guess (smooth heading) or the
    // straight-leg one, the GA only when it fails
    let first = if search.lm_from_guess && problem.vehicles.len() == 1 {
        let spline = problem.spline_guess(&ad.lay);
        let lm = |ad: &mut Adapter, p: &[f64], max_step: f64| {
            search::refine_lm_broyden(
                ad,
                p,
                search.refine_iterations,
                4 * search.refine_iterations,
                max_step,
            )
        };
        // the spline guess is close, but the heading and its costate form a saddle
        // (deviations grow like exp(t·√(ρV/2W))): its steps are kept within a tenth of
        // each unknown's range
        spline
            .as_deref()
            .and_then(|p| lm(&mut ad, p, 0.1))
            .or_else(|| lm(&mut ad, &guess, f64::INFINITY))
    } else {
        None
    };
    let (pop, generations, method) = if first.is_some() {
        (Vec::new(), 0, ExtendedMethod::LmFromGuess)
    } else {
        let (pop, gens) = search::genetic_seeded(&mut ad, &search.ga, &[guess]);
        (pop, gens, ExtendedMethod::GeneticThenLm)
    };
    let mut picked: Vec<Vec<f64>> = Vec::new();
    for c in &pop {
        if picked.len() >= 3 * search.refine_candidates {
            break;
        }
        let distinct = picked.iter().all(|q| {
            q.iter()
                .zip(&c.p)
                .zip(&spans)
                .any(|((a, b), s)| (a - b).abs() > 0.02 * s)
        });
        if distinct && c.shot.reached {
            picked.push(c.p.clone());
        }
    }
    // refine the best `refine_candidates` distinct members; while none converges, the
    // next ones (up to three batches)
    let mut found: Vec<Candidate> = first.into_iter().collect();
    for (k, p) in picked.iter().enumerate() {
        if k >= search.refine_candidates && !found.is_empty() {
            break;
        }
        // once an extremal is in hand, a later candidate that does not close in fast is
        // dropped (the failing ones otherwise take every iteration)
        let stall = (!found.is_empty()).then_some(5);
        if let Some(c) = search::refine_lm_stalling(&mut ad, p, search.refine_iterations, stall) {
            found.push(c);
        }
    }
    found.sort_by(|a, b| a.shot.cost.total_cmp(&b.shot.cost));
    let mut distinct: Vec<Candidate> = Vec::new();
    for c in found {
        let dup = distinct.iter().any(|d| {
            (d.shot.cost - c.shot.cost).abs() <= 1e-7 * d.shot.cost.abs().max(1e-9)
                || d.p
                    .iter()
                    .zip(&c.p)
                    .zip(&spans)
                    .all(|((a, b), s)| (a - b).abs() < 1e-6 * s)
        });
        if !dup {
            distinct.push(c);
        }
    }
    let chosen = distinct
        .first()
        .map(|c| c.p.clone())
        .or_else(|| ad.closest.as_ref().map(|(_, p)| p.clone()))
        .or_else(|| pop.first().map(|c| c.p.clone()));
    let valid = !distinct.is_empty();
    let failure = if valid {
        None
    } else if let Some((m, _)) = &ad.closest {
        Some(SolveFailure::NotConverged { closest_miss_m: *m })
    } else {
        Some(SolveFailure::NoRunReachedTarget)
    };
    let diagnostics = ExtendedDiagnostics {
        method,
        unknowns: ad.lay.bounds.len(),
        shots: ad.shots,
        rejected_runs: ad.rejected.clone(),
        generations,
        extremals: distinct.len(),
        failure,
    };
    let Some(p) = chosen else {
        return Ok(ExtendedSolution {
            valid: false,
            cost: f64::INFINITY,
            vehicles: Vec::new(),
            min_separation_m: f64::INFINITY,
            other_costs: Vec::new(),
            unknowns: Vec::new(),
            diagnostics,
        });
    };
    let (inis, jumps) = problem.decode(&ad.lay, &p);
    let run = problem.shoot_decoded(&inis, &jumps, true);
    let vehicles: Vec<VehiclePlan> = run
        .vehicles
        .iter()
        .enumerate()
        .map(|(i, r)| VehiclePlan {
            tf_s: r.tf_s,
            cost: r.cost,
            miss_m: r.miss_m,
            waypoint_miss_m: r.waypoint_signed_miss_m.iter().map(|m| m.abs()).collect(),
            initial: inis[i],
            max_turn_rate_rps: r.max_turn_rate_rps,
            min_clearance_m: r.min_clearance_m,
            trajectory: problem.trajectory(i, r),
            run: r.clone(),
        })
        .collect();
    Ok(ExtendedSolution {
        valid,
        cost: vehicles.iter().map(|v| v.cost).sum(),
        vehicles,
        min_separation_m: run.min_separation_m,
        other_costs: distinct.iter().skip(1).map(|c| c.shot.cost).collect(),
        unknowns: p,
        diagnostics,
    })
}

fn from_multiple_shooting(
    problem: &ExtendedProblem,
    search: &ExtendedSearch,
    ms: crate::multishoot::MsResult,
) -> ExtendedSolution {
    let lay = problem.layout(search);
    let (inis, _) = problem.decode(&lay, &ms.first);
    let r = &ms.run.vehicles[0];
    let plan = VehiclePlan {
        tf_s: r.tf_s,
        cost: r.cost,
        miss_m: r.miss_m,
        waypoint_miss_m: Vec::new(),
        initial: inis[0],
        max_turn_rate_rps: r.max_turn_rate_rps,
        min_clearance_m: r.min_clearance_m,
        trajectory: problem.trajectory(0, r),
        run: r.clone(),
    };
    ExtendedSolution {
        valid: true,
        cost: plan.cost,
        vehicles: vec![plan],
        min_separation_m: f64::INFINITY,
        other_costs: Vec::new(),
        unknowns: ms.first,
        diagnostics: ExtendedDiagnostics {
            method: ExtendedMethod::MultipleShooting {
                seed_tf_s: ms.seed_tf_s,
            },
            unknowns: lay.bounds.len(),
            shots: ms.shots,
            rejected_runs: BTreeMap::new(),
            generations: 0,
            extremals: 1,
            failure: None,
        },
    }
}

/// Integrates one joint shot from raw unknowns (in the layout [`solve_extended`]
/// searches), recording the nodes: for tests and tools.
#[must_use]
pub fn shoot_unknowns(
    problem: &ExtendedProblem,
    search: &ExtendedSearch,
    p: &[f64],
) -> Option<JointRun> {
    let lay = problem.layout(search);
    if p.len() != lay.bounds.len() {
        return None;
    }
    let (inis, jumps) = problem.decode(&lay, p);
    Some(problem.shoot_decoded(&inis, &jumps, true))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::Flat;

    /// The spline through the waypoints is close to the smooth-heading extremal of the
    /// bench case (unknowns [1.4254, 0.2512, 1.8691, −1.5469]: −λ 82° off the heading,
    /// the turn starting at 0.25 rad/s), where the straight-leg guess is all zeros in
    /// the first two.
    #[test]
    fn spline_guess_is_near_the_waypoint_extremal() {
        let ter = Flat { height_m: 0.0 };
        let wind = Wind::calm();
        let veh = [Vehicle::two_waypoint_example()];
        let p = ExtendedProblem {
            formulation: Formulation::Simplified,
            terrain: &ter,
            threats: &[],
            wind: &wind,
            k: 0.0,
            penalty_per_m: 1.0,
            clearance_m: 30.0,
            altitude_weight_w: 1e-3,
            vehicles: &veh,
            separation: Separation::default(),
            integration: IntegrationParams::default(),
        };
        let lay = p.layout(&ExtendedSearch::default());
        let g = p.spline_guess(&lay).expect("a spline guess");
        let extremal = [1.4254, 0.2512, 1.8691, -1.5469];
        let tol = [0.05, 0.01, 0.15, 0.25];
        for k in 0..4 {
            assert!(
                (g[k] - extremal[k]).abs() < tol[k],
                "unknown {k}: guess {} vs {}",
                g[k],
                extremal[k]
            );
        }
        // waypoints out of order along the start → target line: no spline
        let mut back = veh[0].clone();
        back.waypoints = vec![(220.0, -30.0), (100.0, 40.0)];
        let vb = [back];
        let pb = ExtendedProblem { vehicles: &vb, ..p };
        assert!(
            pb.spline_guess(&pb.layout(&ExtendedSearch::default()))
                .is_none()
        );
    }
}
