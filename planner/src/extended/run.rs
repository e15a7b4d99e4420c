//! One joint extremal of the extended problem integrated from its unknowns: every
//! vehicle's state and costates, the pair terms, waypoint jumps, arrivals, and the
//! checks that reject a run (Legendre-Clebsch, Weierstrass, terrain, separation).

// Index loops over vehicles mirror the equations (pairs i < j, components k); the
// negated comparisons are written so that a NaN fails them.
#![allow(clippy::needless_range_loop, clippy::nonminimal_bool)]

use crate::extended::problem::{ExtendedProblem, MAX_VEHICLES, Vehicle};
use crate::shoot::hermite;
use crate::trajectory::{Sample, Trajectory, unwrap_near};
use crate::vehicle::{self, Coupling, Eval, IJ, Initial, Model, NV};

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

impl ExtendedProblem<'_> {
    /// Separation penalty terms for every flying vehicle.
    pub(crate) fn couplings(&self, ys: &States, flying: &[bool]) -> [Coupling; MAX_VEHICLES] {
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
    pub(crate) fn pair_delta(&self, i: usize, j: usize, ys: &States) -> [f64; 3] {
        let (mi, mj) = (&self.vehicles[i].model, &self.vehicles[j].model);
        let dz = match (vehicle::altitude(mi, &ys[i]), vehicle::altitude(mj, &ys[j])) {
            (Some(a), Some(b)) => a - b,
            _ => 0.0,
        };
        [ys[i][0] - ys[j][0], ys[i][1] - ys[j][1], dz]
    }

    pub(crate) fn eval_all(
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

    pub(crate) fn near_distance(&self, v: &Vehicle) -> f64 {
        self.integration
            .near_distance_m
            .unwrap_or(1.5 * v.airspeed_mps * self.integration.dt_far_s)
    }

    /// Integrates one joint extremal from the decoded unknowns.
    pub(crate) fn shoot_decoded(
        &self,
        inis: &[Initial],
        jumps: &[Vec<f64>],
        record: bool,
    ) -> JointRun {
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
    pub(crate) fn track_separation(
        &self,
        a: &States,
        b: &States,
        flying: &[bool],
        jr: &mut JointRun,
    ) {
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

    pub(crate) fn check(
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

    pub(crate) fn finish(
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
