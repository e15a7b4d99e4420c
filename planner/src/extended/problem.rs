//! The extended problem: vehicles with their waypoints and models, the separation
//! rule, the search settings, validation, and the layout of the unknowns with its
//! first guesses and decoding.

// Index loops over vehicles mirror the equations (pairs i < j, components k); the
// negated comparisons are written so that a NaN fails them.
#![allow(clippy::needless_range_loop, clippy::nonminimal_bool)]

use crate::formulation::{Fields, Formulation};
use crate::search::GaParams;
use crate::shoot::IntegrationParams;
use crate::terrain::Terrain;
use crate::trajectory::unwrap_near;
use crate::vehicle::{self, Env, Initial, Model};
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
    pub(crate) fn goal(&self, k: usize) -> (f64, f64) {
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

    pub(crate) fn validate(&self) -> Result<(), ExtendedError> {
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
        let mm = crate::linalg::solve_dense(a, b, m1)?;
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

    pub(crate) fn start_altitude(&self, v: &Vehicle) -> f64 {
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
}
