//! Solving a planning problem: choose the unknowns, search them, refine, and return the
//! cheapest extremal that meets the target together with the others found.

use std::collections::BTreeMap;

use crate::arrival;
use crate::corridor::{self, CorridorShooting};
use crate::eikonal::{self, Corridor, GridParams};
pub use crate::polyline::polyline_cost;
use crate::search::{self, Candidate, GaParams, ShootingProblem, Shot};
use crate::shoot::{EndReason, IntegrationParams, Problem, Run};
use crate::trajectory::{Sample, Trajectory, unwrap_near};

/// Settings of the search over initial conditions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchParams {
    /// Smallest initial heading searched, rad, relative to the bearing from the start to
    /// the target's initial position.
    pub heading_offset_min_rad: f64,
    /// Largest initial heading searched, rad, relative to that bearing.
    pub heading_offset_max_rad: f64,
    /// Headings of the coarse sweep (one unknown).
    pub sweep_points: usize,
    /// Bounds of H0 when it is unknown; `None`: ±h_scale·(1 + 2 V_Tg/(V − V_Tg)) with
    /// h_scale = A4 at the start plus K times the threats' peak penalty.
    pub h0_bounds: Option<(f64, f64)>,
    /// Distance from the target that counts as meeting it, m.
    pub miss_tolerance_m: f64,
    /// |H(t_f) − H_f| that counts as meeting the Hamiltonian's terminal condition,
    /// relative to h_scale.
    pub h_tolerance: f64,
    /// The genetic algorithm (two or more unknowns).
    pub ga: GaParams,
    /// GA members (distinct ones, best first) handed to the refinement.
    pub refine_candidates: usize,
    /// Iterations of Brent's method or of Levenberg-Marquardt per candidate.
    pub refine_iterations: usize,
    /// The global stage ([`crate::eikonal`]): a coarse fast-marching grid over the region
    /// whose corridor the sweep's best extremal must follow (or cost no more than), else
    /// a fine grid's corridor seeds multiple shooting and narrow sweeps, and the
    /// cheapest extremal wins. `None`: no global stage (the sweep alone).
    pub global: Option<GridParams>,
    /// Relative excess over the fine grid's value under which a seeded search stops
    /// trying further windows (the grid's error: its value is within a few tenths of a
    /// percent of the optimum at the default cell).
    pub global_tolerance: f64,
}

impl Default for SearchParams {
    fn default() -> Self {
        SearchParams {
            heading_offset_min_rad: -85f64.to_radians(),
            heading_offset_max_rad: 85f64.to_radians(),
            sweep_points: 35,
            h0_bounds: None,
            miss_tolerance_m: 1e-3,
            h_tolerance: 1e-6,
            ga: GaParams::default(),
            refine_candidates: 6,
            refine_iterations: 40,
            global: Some(GridParams::default()),
            global_tolerance: 2e-3,
        }
    }
}

/// The fastest airspeed a problem may have, m/s: beyond any aircraft, and far below where
/// the equations' squares and products of speeds overflow (an airspeed of 1e300 m/s made
/// NaN of every shot).
pub const MAX_AIRSPEED_MPS: f64 = 10_000.0;

/// A problem that cannot be solved as posed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ProblemError {
    /// Airspeed must be positive and at most [`MAX_AIRSPEED_MPS`].
    #[error(
        "airspeed must be positive and at most {max} m/s, got {} m/s",
        crate::Num(*.0),
        max = MAX_AIRSPEED_MPS
    )]
    Airspeed(f64),
    /// The clearance over the terrain must not be negative (a path below the ground).
    #[error("clearance must be at least 0 m, got {} m", crate::Num(*.0))]
    Clearance(f64),
    /// K must lie in [0, 1].
    #[error("weight K must lie in [0, 1], got {0}")]
    Weight(f64),
    /// A number of the problem is not finite.
    #[error("{0} is not finite")]
    NotFinite(&'static str),
    /// The start is already at the target.
    #[error("the start is at the target")]
    StartAtTarget,
    /// The target is at least as fast as the vehicle.
    #[error("the target ({target_mps} m/s) is not slower than the vehicle ({vehicle_mps} m/s)")]
    TargetTooFast {
        /// Target speed, m/s.
        target_mps: f64,
        /// Airspeed, m/s.
        vehicle_mps: f64,
    },
    /// The search settings are inconsistent.
    #[error("search settings: {0}")]
    Search(&'static str),
    /// A threat cannot be evaluated.
    #[error("threat {index}: {problem}")]
    Threat {
        /// Its index in the problem's threats.
        index: usize,
        /// What is wrong.
        problem: &'static str,
    },
    /// The wind field cannot be evaluated.
    #[error("wind: {0}")]
    Wind(&'static str),
}

/// Why a solve found no extremal meeting the target.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveFailure {
    /// No shot reached a closest approach at all (every run ended early).
    NoRunReachedTarget,
    /// Shots reached closest approaches, but none converged onto the target.
    NotConverged {
        /// The smallest miss among the shots, m.
        closest_miss_m: f64,
    },
}

/// How the unknowns were searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Sweep and Brent's method over ψ0.
    Sweep,
    /// Genetic algorithm then Levenberg-Marquardt over (ψ0, H0).
    GeneticThenLm,
}

/// What the solve did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Diagnostics {
    /// Search method.
    pub method: Method,
    /// Unknowns searched.
    pub unknowns: usize,
    /// Shots integrated.
    pub shots: usize,
    /// Shots that ended before a closest approach, by reason (Legendre-Clebsch,
    /// Weierstrass, time limit, …).
    pub rejected_runs: BTreeMap<EndReason, usize>,
    /// GA generations run (0 for a sweep).
    pub generations: usize,
    /// Extremals found that meet the target.
    pub extremals: usize,
    /// Why no extremal met the target, if none did.
    pub failure: Option<SolveFailure>,
    /// The global stage, when it ran.
    pub global: Option<GlobalStage>,
}

/// What the global stage found and did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct GlobalStage {
    /// The grid's value at the start: its estimate of the global optimum.
    pub grid_value: f64,
    /// Cost of flying the grid's corridor (a real path: an upper bound).
    pub corridor_cost: f64,
    /// Cell of the grid, m.
    pub cell_m: f64,
    /// The grid's initial heading (−∇W at the start), rad from north toward east.
    pub heading0_rad: f64,
    /// The grid's initial costates λ = ∇W.
    pub costates0: [f64; 2],
    /// Whether the sweep's best was worse than the grid value by more than the
    /// tolerance, so that the grid's seed was searched.
    pub seeded: bool,
    /// Extremals the seeded search found.
    pub seeded_extremals: usize,
    /// Whether the problem moves (a moving threat or target): the value is then the
    /// time-dependent forward march's (or a frozen field's), a seed, not a bound of the
    /// optimum.
    pub moving: bool,
    /// Why the grid could not run, if so.
    pub error: Option<String>,
}

/// One extremal: a run from initial conditions that satisfies the necessary conditions.
#[derive(Clone, Debug, PartialEq)]
pub struct Extremal {
    /// Initial heading, rad from north toward east.
    pub heading0_rad: f64,
    /// Initial Hamiltonian.
    pub h0: f64,
    /// Cost J, in the problem's penalty units × s.
    pub cost: f64,
    /// Final time, s.
    pub tf_s: f64,
    /// Distance to the target at t_f, m.
    pub miss_m: f64,
    /// H(t_f) − H_f.
    pub h_residual: f64,
    /// The run with its nodes (state, costates, rates).
    pub run: Run,
    /// Trajectory samples at the integration nodes.
    pub trajectory: Trajectory,
}

/// The result of a solve. `best` is the cheapest extremal meeting the target; when none
/// does, `fallback` is the shot that came closest, for display, and `valid` is false.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    /// Whether `best` is an extremal that meets the target.
    pub valid: bool,
    /// The cheapest extremal meeting the target.
    pub best: Option<Extremal>,
    /// The other extremals meeting the target, cheapest first.
    pub others: Vec<Extremal>,
    /// The closest shot when nothing converged.
    pub fallback: Option<Extremal>,
    /// What the solve did.
    pub diagnostics: Diagnostics,
}

struct Adapter<'p, 'a> {
    problem: &'p Problem<'a>,
    /// The problem with the sweep's coarse integration (see [`coarse_integration`]).
    coarse: Problem<'a>,
    /// Whether the sweep may locate brackets with coarse shots (not where the residual
    /// is so steep that the coarse integration's root falls outside the window).
    use_coarse: bool,
    /// Whether full shots record their nodes (the refinement: a converged shot is then
    /// returned as it is, not integrated again).
    record: bool,
    /// Converged recorded runs, by unknowns.
    converged_runs: Vec<(Vec<f64>, Run)>,
    /// Closest approaches before this time are flown past, s (0: none; see
    /// [`Problem::shoot_beyond`]).
    min_approach_s: f64,
    bounds: Vec<(f64, f64)>,
    bearing: f64,
    unknown_h: bool,
    len_scale: f64,
    h_scale: f64,
    miss_tol: f64,
    h_tol: f64,
    shots: usize,
    rejected: BTreeMap<EndReason, usize>,
    closest: Option<(f64, Vec<f64>)>,
}

impl Adapter<'_, '_> {
    fn unpack(&self, p: &[f64]) -> (f64, f64) {
        let h0 = if self.unknown_h {
            p.get(1).copied().unwrap_or(0.0)
        } else {
            0.0
        };
        (self.bearing + p.first().copied().unwrap_or(0.0), h0)
    }

    /// The search's view of a run from unknowns `p`.
    fn shot_of(&mut self, run: &Run, p: &[f64]) -> Shot {
        self.shots += 1;
        let reached = run.end == EndReason::ClosestApproach;
        if !reached {
            *self.rejected.entry(run.end).or_insert(0) += 1;
        } else if self.closest.as_ref().is_none_or(|(m, _)| run.miss_m < *m) {
            self.closest = Some((run.miss_m, p.to_vec()));
        }
        let mut residual = vec![run.signed_miss_m / self.len_scale];
        if self.unknown_h {
            residual.push(run.h_residual / self.h_scale);
        }
        let miss_units = run.miss_m * self.problem.cost.penalty_per_m;
        let mut fitness = run.cost + miss_units;
        if self.unknown_h {
            fitness += run.h_residual.abs() / self.h_scale
                * self.len_scale
                * self.problem.cost.penalty_per_m;
        }
        if !reached {
            fitness += 10.0 * self.len_scale * self.problem.cost.penalty_per_m;
        }
        Shot {
            reached,
            residual,
            cost: run.cost,
            fitness,
        }
    }
}

/// The sweep's coarse integration: three times the far step and the heading change per
/// step, no fine step near the target (the closest approach is still located on the
/// step's Hermite interpolant). Over the report's single hill the residual it gives
/// differs from the full one by under 2 % of the grid spacing's change and never in
/// sign at the 35 grid points; it only brackets roots, which full shots then polish.
#[must_use]
pub fn coarse_integration(ip: &IntegrationParams) -> IntegrationParams {
    IntegrationParams {
        dt_far_s: 3.0 * ip.dt_far_s,
        near_distance_m: Some(0.0),
        max_heading_step_rad: 3.0 * ip.max_heading_step_rad,
        ..*ip
    }
}

impl ShootingProblem for Adapter<'_, '_> {
    fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }

    fn shoot(&mut self, p: &[f64]) -> Shot {
        let (heading, h0) = self.unpack(p);
        let run = self
            .problem
            .shoot_beyond(heading, h0, self.record, self.min_approach_s);
        let shot = self.shot_of(&run, p);
        if self.record && self.converged(&shot) {
            self.converged_runs.push((p.to_vec(), run));
        }
        shot
    }

    fn shoot_coarse(&mut self, p: &[f64]) -> Option<Shot> {
        if !self.use_coarse {
            return None;
        }
        let (heading, h0) = self.unpack(p);
        let run = self
            .coarse
            .shoot_beyond(heading, h0, false, self.min_approach_s);
        Some(self.shot_of(&run, p))
    }

    fn converged(&self, s: &Shot) -> bool {
        s.reached
            && (s.residual[0] * self.len_scale).abs() <= self.miss_tol
            && s.residual.get(1).is_none_or(|r| r.abs() <= self.h_tol)
    }
}

fn check_finite(v: f64, name: &'static str) -> Result<(), ProblemError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ProblemError::NotFinite(name))
    }
}

/// Solves the problem: sweep (one unknown) or GA + Levenberg-Marquardt (two), then
/// returns the cheapest extremal that meets the target and the others found.
///
/// # Errors
/// [`ProblemError`] when the problem is ill-posed (bad airspeed or K, start at the
/// target, a target not slower than the vehicle, inconsistent search bounds). A
/// well-posed problem that finds no solution is not an error: see [`Solution::valid`]
/// and [`Diagnostics::failure`].
pub fn solve(problem: &Problem, search: &SearchParams) -> Result<Solution, ProblemError> {
    let cp = &problem.cost;
    if !(cp.airspeed_mps > 0.0 && cp.airspeed_mps <= MAX_AIRSPEED_MPS) {
        return Err(ProblemError::Airspeed(cp.airspeed_mps));
    }
    if !(0.0..=1.0).contains(&cp.k) {
        return Err(ProblemError::Weight(cp.k));
    }
    check_finite(cp.penalty_per_m, "penalty_per_m")?;
    check_finite(problem.start_north_m, "start north")?;
    check_finite(problem.start_east_m, "start east")?;
    check_finite(problem.target.north_m, "target north")?;
    check_finite(problem.target.east_m, "target east")?;
    check_finite(problem.target.speed_mps, "target speed")?;
    check_finite(problem.target.heading_rad, "target heading")?;
    check_finite(problem.clearance_m, "clearance")?;
    if problem.clearance_m < 0.0 {
        return Err(ProblemError::Clearance(problem.clearance_m));
    }
    for (index, t) in problem.threats.iter().enumerate() {
        t.check()
            .map_err(|problem| ProblemError::Threat { index, problem })?;
    }
    problem.wind.check().map_err(ProblemError::Wind)?;
    if problem.target.speed_mps.abs() >= cp.airspeed_mps {
        return Err(ProblemError::TargetTooFast {
            target_mps: problem.target.speed_mps,
            vehicle_mps: cp.airspeed_mps,
        });
    }
    let dn = problem.target.north_m - problem.start_north_m;
    let de = problem.target.east_m - problem.start_east_m;
    let len = dn.hypot(de);
    if len <= search.miss_tolerance_m {
        return Err(ProblemError::StartAtTarget);
    }
    if !(search.heading_offset_min_rad < search.heading_offset_max_rad) {
        return Err(ProblemError::Search("heading offset min must be below max"));
    }
    if !(search.miss_tolerance_m > 0.0) {
        return Err(ProblemError::Search("miss tolerance must be positive"));
    }
    let unknown_h = problem.hamiltonian_unknown();
    let fl0 = problem.fields(problem.start_north_m, problem.start_east_m, 0.0);
    let peak_threat: f64 = problem.threats.iter().map(|t| t.height_m.abs()).sum();
    let h_scale = (cp.a4(fl0.g) + cp.kg() * peak_threat).abs().max(1e-6);
    let vt = problem.target.speed_mps.abs();
    let h_max = h_scale * (1.0 + 2.0 * vt / (cp.airspeed_mps - vt));
    let mut bounds = vec![(search.heading_offset_min_rad, search.heading_offset_max_rad)];
    if unknown_h {
        let hb = search.h0_bounds.unwrap_or((-h_max, h_max));
        if !(hb.0 < hb.1) {
            return Err(ProblemError::Search("h0 bounds min must be below max"));
        }
        bounds.push(hb);
    }
    let mut ad = Adapter {
        problem,
        coarse: Problem {
            integration: coarse_integration(&problem.integration),
            ..*problem
        },
        use_coarse: true,
        record: false,
        converged_runs: Vec::new(),
        min_approach_s: 0.0,
        bounds,
        bearing: de.atan2(dn),
        unknown_h,
        len_scale: len,
        h_scale,
        miss_tol: search.miss_tolerance_m,
        h_tol: search.h_tolerance,
        shots: 0,
        rejected: BTreeMap::new(),
        closest: None,
    };
    let (found, method, generations) = if unknown_h {
        let (pop, gens) = search::genetic(&mut ad, &search.ga);
        let mut picked: Vec<Vec<f64>> = Vec::new();
        let spans: Vec<f64> = ad.bounds.iter().map(|(lo, hi)| hi - lo).collect();
        for c in &pop {
            if picked.len() >= search.refine_candidates {
                break;
            }
            let distinct = picked.iter().all(|q| {
                q.iter()
                    .zip(&c.p)
                    .zip(&spans)
                    .any(|((a, b), s)| (a - b).abs() > 0.02 * s)
            });
            if distinct {
                picked.push(c.p.clone());
            }
        }
        let mut found = Vec::new();
        ad.record = true;
        for p in picked {
            if let Some(c) = search::refine_lm(&mut ad, &p, search.refine_iterations) {
                found.push(c);
            }
        }
        (found, Method::GeneticThenLm, gens)
    } else {
        ad.record = true;
        let found = search::sweep_1d(&mut ad, search.sweep_points, search.refine_iterations);
        (found, Method::Sweep, 0)
    };
    let mut found: Vec<Candidate> = found;
    let mut global = None;
    // K = 1 makes the eikonal degenerate (no cost away from the terrain: every detour
    // far enough is free), and the report's K = 1 extremals are the H = 0 ones only
    if let Some(gp) = &search.global
        && cp.k < 1.0
    {
        let (stage, seeded) = if unknown_h {
            moving_stage(&mut ad, problem, gp, search, &found)
        } else {
            global_stage(&mut ad, problem, gp, search, &found)
        };
        found.extend(seeded);
        global = Some(stage);
    }
    found.sort_by(|a, b| a.shot.cost.total_cmp(&b.shot.cost));
    let mut distinct: Vec<Candidate> = Vec::new();
    for c in found {
        let dup = distinct.iter().any(|d| {
            let same_p = (d.p[0] - c.p[0]).abs() < 1e-6
                && d.p
                    .get(1)
                    .zip(c.p.get(1))
                    .is_none_or(|(a, b)| (a - b).abs() < 1e-6 * h_scale);
            // the same extremal reached from two starts, to the refinement's tolerance
            let same_cost = (d.shot.cost - c.shot.cost).abs() <= 1e-7 * d.shot.cost.abs().max(1e-9)
                && (d.p[0] - c.p[0]).abs() < 1e-3;
            same_p || same_cost
        });
        if !dup {
            distinct.push(c);
        }
    }
    let extremal = |ad: &mut Adapter, p: &[f64]| {
        let run = match ad.converged_runs.iter().position(|(q, _)| q == p) {
            Some(i) => ad.converged_runs.swap_remove(i).1,
            None => {
                let (heading, h0) = ad.unpack(p);
                problem.shoot(heading, h0, true)
            }
        };
        to_extremal(problem, run)
    };
    let mut exts: Vec<Extremal> = distinct.iter().map(|c| extremal(&mut ad, &c.p)).collect();
    let best = if exts.is_empty() {
        None
    } else {
        Some(exts.remove(0))
    };
    let failure = if best.is_some() {
        None
    } else if let Some((m, _)) = &ad.closest {
        Some(SolveFailure::NotConverged { closest_miss_m: *m })
    } else {
        Some(SolveFailure::NoRunReachedTarget)
    };
    let fallback = match (&best, ad.closest.clone()) {
        (None, Some((_, p))) => Some(extremal(&mut ad, &p)),
        _ => None,
    };
    let diagnostics = Diagnostics {
        method,
        unknowns: ad.bounds.len(),
        shots: ad.shots,
        rejected_runs: ad.rejected.clone(),
        generations,
        extremals: usize::from(best.is_some()) + exts.len(),
        failure,
        global,
    };
    Ok(Solution {
        valid: best.is_some(),
        best,
        others: exts,
        fallback,
        diagnostics,
    })
}

/// Half-widths of the windows around the grid's heading that the seeded search sweeps,
/// rad, tried in turn until one gives an extremal as good as the grid value.
const SEED_WINDOWS_RAD: [f64; 3] = [0.03, 0.1, 0.3];
/// Half-widths of the windows around the corridor's multiple-shooting heading that
/// single shooting polishes, rad.
const POLISH_WINDOWS_RAD: [f64; 3] = [1e-5, 1e-4, 1e-3];
/// Headings per polishing window.
const POLISH_POINTS: usize = 7;
/// Headings per seeded window.
const SEED_POINTS: usize = 25;
/// A seeded shot ends after this many times the corridor's flight time.
const SEED_TIME_FACTOR: f64 = 3.0;

/// The global stage: the grid, its corridor, and (when the sweep's best is worse than
/// the grid value by more than the tolerance, or there is none) sweeps of narrow windows
/// around the grid's initial heading. Returns the stage's diagnostics and the converged
/// candidates of the seeded sweeps.
fn global_stage(
    ad: &mut Adapter,
    problem: &Problem,
    gp: &GridParams,
    search: &SearchParams,
    found: &[Candidate],
) -> (GlobalStage, Vec<Candidate>) {
    // a coarse grid decides; a seeded search gets the fine one
    let coarse = GridParams {
        nodes_per_length: gp.decision_nodes_per_length,
        ..*gp
    };
    let corridor: Result<Corridor, eikonal::EikonalError> =
        eikonal::global_corridor(problem, &coarse);
    let c = match corridor {
        Ok(c) => c,
        Err(e) => {
            let stage = GlobalStage {
                grid_value: f64::NAN,
                corridor_cost: f64::NAN,
                cell_m: f64::NAN,
                heading0_rad: f64::NAN,
                costates0: [f64::NAN; 2],
                seeded: false,
                seeded_extremals: 0,
                moving: false,
                error: Some(e.to_string()),
            };
            return (stage, Vec::new());
        }
    };
    let best_c = found
        .iter()
        .min_by(|a, b| a.shot.cost.total_cmp(&b.shot.cost));
    let best = best_c.map_or(f64::INFINITY, |c| c.shot.cost);
    // the sweep's best flies the grid's corridor (it is the extremal the corridor leads
    // to, whatever the grid's error in value), or costs no more than flying the
    // corridor (a real path: two sides of a symmetric hill tie)
    let along = best_c.is_some_and(|b| {
        ad.converged_runs
            .iter()
            .find(|(q, _)| *q == b.p)
            .is_some_and(|(_, run)| follows(&c.points, run, SAME_CORRIDOR_CELLS * c.cell_m))
    });
    let seeded = !(along || best <= c.path_cost);
    let mut out: Vec<Candidate> = Vec::new();
    let c = if seeded {
        eikonal::global_corridor(problem, gp).unwrap_or(c)
    } else {
        c
    };
    let target = c.value.min(c.path_cost);
    if seeded {
        // the seeded shots stop at a few times the corridor's flight time
        let len: f64 = c
            .points
            .windows(2)
            .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
            .sum();
        let integration = IntegrationParams {
            tf_max_s: problem
                .integration
                .tf_max_s
                .min(SEED_TIME_FACTOR * len / problem.cost.airspeed_mps),
            ..problem.integration
        };
        let sp = Problem {
            integration,
            ..*problem
        };
        let mut sa = Adapter {
            problem: &sp,
            coarse: Problem {
                integration: coarse_integration(&integration),
                ..sp
            },
            use_coarse: true,
            record: true,
            converged_runs: Vec::new(),
            min_approach_s: 0.0,
            bounds: Vec::new(),
            bearing: ad.bearing,
            unknown_h: false,
            len_scale: ad.len_scale,
            h_scale: ad.h_scale,
            miss_tol: ad.miss_tol,
            h_tol: ad.h_tol,
            shots: 0,
            rejected: BTreeMap::new(),
            closest: None,
        };
        let good = |got: &[Candidate]| {
            got.iter()
                .any(|g| g.shot.cost <= target * (1.0 + search.global_tolerance))
        };
        // multiple shooting along the corridor, its heading polished by single shooting
        if let Some(ce) = corridor::shoot_along(problem, &c.points, &CorridorShooting::default()) {
            let offset = wrap_pi(ce.heading0_rad - ad.bearing);
            sa.use_coarse = false;
            for half in POLISH_WINDOWS_RAD {
                sa.bounds = vec![(offset - half, offset + half)];
                let got = search::sweep_1d(&mut sa, POLISH_POINTS, search.refine_iterations);
                let ok = good(&got);
                out.extend(got);
                if ok {
                    break;
                }
            }
        }
        // else sweeps of windows around the grid's heading
        sa.use_coarse = true;
        if !good(&out) {
            let offset = wrap_pi(c.heading0_rad - ad.bearing);
            for half in SEED_WINDOWS_RAD {
                sa.bounds = vec![(offset - half, offset + half)];
                let got = search::sweep_1d(&mut sa, SEED_POINTS, search.refine_iterations);
                let ok = good(&got);
                out.extend(got);
                if ok {
                    break;
                }
            }
        }
        ad.shots += sa.shots;
        for (k, v) in sa.rejected {
            *ad.rejected.entry(k).or_insert(0) += v;
        }
        if ad.closest.is_none() {
            ad.closest = sa.closest;
        }
        ad.converged_runs.extend(sa.converged_runs);
    }
    let stage = GlobalStage {
        grid_value: c.value,
        corridor_cost: c.path_cost,
        cell_m: c.cell_m,
        heading0_rad: c.heading0_rad,
        costates0: c.costates0,
        seeded,
        seeded_extremals: out.len(),
        moving: false,
        error: None,
    };
    (stage, out)
}

/// Times, as fractions of the straight flight's, at which the moving threats are frozen
/// for the moving stage's static fields.
const FROZEN_AT: [f64; 3] = [0.0, 0.5, 1.0];
/// Half-width of the heading bounds of a moving stage's refinement around its seed, rad.
const MOVING_SEED_SPAN_RAD: f64 = 0.6;
/// Closest approaches before this fraction of a multiple-shooting seed's final time are
/// flown past by the shots refining it.
const MIN_APPROACH_FRACTION: f64 = 0.5;

/// The global stage for a moving threat or target, where no static eikonal holds.
/// Corridors come from the time-dependent forward march ([`arrival`]: to the target, or
/// to each point where its front meets a moving target) and from static fields with the
/// threats frozen where they are at a few times of the straight flight and the target at
/// its straight-line intercept. Multiple shooting carrying H ([`corridor::shoot_along_moving`])
/// along each corridor gives (ψ0, H0), which Levenberg-Marquardt on single shots refines
/// into an extremal; the frozen fields' corridor headings (H0 = 0 with a fixed target,
/// the corridor's arrival value −C (V_Tg / V) cos(ψ_f − ψ_Tg) with a moving one) are
/// refined too. The extremals join the GA's; the cheapest wins. The value reported is
/// the forward march's: an estimate, not a bound.
#[allow(clippy::too_many_lines)]
fn moving_stage(
    ad: &mut Adapter,
    problem: &Problem,
    gp: &GridParams,
    search: &SearchParams,
    found: &[Candidate],
) -> (GlobalStage, Vec<Candidate>) {
    let _ = found;
    let v = problem.cost.airspeed_mps;
    let t_int = arrival::straight_intercept_s(problem);
    let (tn, te) = problem.target.position(t_int);
    let mut corridors: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut error = None;
    let mut stage = GlobalStage {
        grid_value: f64::NAN,
        corridor_cost: f64::NAN,
        cell_m: f64::NAN,
        heading0_rad: f64::NAN,
        costates0: [f64::NAN; 2],
        seeded: true,
        seeded_extremals: 0,
        moving: true,
        error: None,
    };
    match arrival::arrival_corridors(problem, gp) {
        Ok(cs) => {
            if let Some(c) = cs.first() {
                let (cost, _, _) = polyline_cost(problem, &c.points, c.cell_m);
                let (a, b) = (c.points[0], c.points[1.min(c.points.len() - 1)]);
                let heading = (b.1 - a.1).atan2(b.0 - a.0);
                let fl = problem.fields(problem.start_north_m, problem.start_east_m, 0.0);
                let l = problem.cost.a4(fl.g) / v;
                stage.grid_value = c.value;
                stage.corridor_cost = cost;
                stage.cell_m = c.cell_m;
                stage.heading0_rad = heading;
                stage.costates0 = [-l * heading.cos(), -l * heading.sin()];
            }
            corridors.extend(cs.into_iter().map(|c| c.points));
        }
        Err(e) => error = Some(e.to_string()),
    }
    let mut seeds: Vec<Vec<f64>> = Vec::new();
    for frac in FROZEN_AT {
        let frozen: Vec<crate::world::Threat> = problem
            .threats
            .iter()
            .map(|t| {
                let (n, e) = t.centre(frac * t_int);
                crate::world::Threat {
                    north_m: n,
                    east_m: e,
                    speed_mps: 0.0,
                    ..*t
                }
            })
            .collect();
        let fp = Problem {
            threats: &frozen,
            target: crate::world::Target::fixed(tn, te),
            ..*problem
        };
        match eikonal::global_corridor(&fp, gp) {
            Ok(c) => {
                let offset = wrap_pi(c.heading0_rad - ad.bearing);
                let h0 = if problem.target.is_moving() {
                    let n = c.points.len();
                    let (a, b) = (c.points[n.saturating_sub(3)], c.points[n - 1]);
                    let psi_f = (b.1 - a.1).atan2(b.0 - a.0);
                    let fl = problem.fields(tn, te, t_int);
                    -problem.cost.a4(fl.g) * problem.target.speed_mps / v
                        * (psi_f - problem.target.heading_rad).cos()
                } else {
                    0.0
                };
                if seeds.iter().all(|q| (q[0] - offset).abs() > 1e-2) {
                    seeds.push(vec![offset, h0]);
                }
                if stage.grid_value.is_nan() {
                    stage.grid_value = c.value;
                    stage.corridor_cost = c.path_cost;
                    stage.cell_m = c.cell_m;
                    stage.heading0_rad = c.heading0_rad;
                    stage.costates0 = c.costates0;
                }
                if corridors
                    .iter()
                    .all(|q| !same_corridor(q, &c.points, 2.0 * c.cell_m))
                {
                    corridors.push(c.points);
                }
            }
            Err(e) => {
                error.get_or_insert(e.to_string());
            }
        }
    }
    // the straight line to the target (or its straight-line intercept) and detours to
    // either side: the other ways around a threat than the march's front took
    let end = (tn, te);
    let dist = (tn - problem.start_north_m).hypot(te - problem.start_east_m);
    for frac in DETOUR_FRACTIONS {
        let pts = detour(problem, end, frac * dist);
        if corridors
            .iter()
            .all(|q| !same_corridor(q, &pts, 0.02 * dist))
        {
            corridors.push(pts);
        }
    }
    // multiple shooting along each corridor: its (ψ0, H0) seeds the refinement first
    let cs = CorridorShooting::default();
    let mut shot_seeds: Vec<(Vec<f64>, f64)> = Vec::new();
    for pts in &corridors {
        if let Some(me) = corridor::shoot_along_moving(problem, pts, &cs) {
            let offset = wrap_pi(me.heading0_rad - ad.bearing);
            if shot_seeds.iter().all(|(q, _)| {
                (q[0] - offset).abs() > 1e-6 || (q[1] - me.h0).abs() > 1e-6 * ad.h_scale
            }) {
                shot_seeds.push((vec![offset, me.h0], me.tf_s));
            }
        }
    }
    let saved = ad.bounds.clone();
    let mut out = Vec::new();
    // the multiple-shooting seeds already meet the target: their shots fly past the
    // closest approaches far from it and end at a few times the longest seed's time
    let tf_seed = shot_seeds.iter().map(|s| s.1).fold(t_int, f64::max);
    let integration = IntegrationParams {
        tf_max_s: problem.integration.tf_max_s.min(SEED_TIME_FACTOR * tf_seed),
        ..problem.integration
    };
    let sp = Problem {
        integration,
        ..*problem
    };
    let mut sa = Adapter {
        problem: &sp,
        coarse: Problem {
            integration: coarse_integration(&integration),
            ..sp
        },
        use_coarse: false,
        record: true,
        converged_runs: Vec::new(),
        min_approach_s: 0.0,
        bounds: saved.clone(),
        bearing: ad.bearing,
        unknown_h: true,
        len_scale: ad.len_scale,
        h_scale: ad.h_scale,
        miss_tol: ad.miss_tol,
        h_tol: ad.h_tol,
        shots: 0,
        rejected: BTreeMap::new(),
        closest: None,
    };
    for (seed, tf) in &shot_seeds {
        sa.min_approach_s = MIN_APPROACH_FRACTION * tf;
        sa.bounds = vec![
            (
                seed[0] - MOVING_SEED_SPAN_RAD,
                seed[0] + MOVING_SEED_SPAN_RAD,
            ),
            saved[1],
        ];
        let p = vec![seed[0], seed[1].clamp(saved[1].0, saved[1].1)];
        if let Some(c) = search::refine_lm(&mut sa, &p, search.refine_iterations) {
            out.push(c);
        }
    }
    ad.shots += sa.shots;
    for (k, v) in sa.rejected {
        *ad.rejected.entry(k).or_insert(0) += v;
    }
    if ad.closest.is_none() {
        ad.closest = sa.closest;
    }
    ad.converged_runs.extend(sa.converged_runs);
    // the frozen fields' headings, refined as they are
    for seed in &seeds {
        ad.bounds = vec![
            (
                seed[0] - MOVING_SEED_SPAN_RAD,
                seed[0] + MOVING_SEED_SPAN_RAD,
            ),
            saved[1],
        ];
        let p = vec![seed[0], seed[1].clamp(saved[1].0, saved[1].1)];
        if let Some(c) = search::refine_lm(ad, &p, search.refine_iterations) {
            out.push(c);
        }
    }
    ad.bounds = saved;
    stage.error = error;
    stage.seeded = !corridors.is_empty();
    stage.seeded_extremals = out.len();
    (stage, out)
}

/// Sideways offsets of the moving stage's detour corridors (half-sine bulges of the
/// straight line), as fractions of the start–end distance; positive to the left.
const DETOUR_FRACTIONS: [f64; 7] = [0.0, 0.1, -0.1, 0.25, -0.25, 0.5, -0.5];
/// Points of a detour corridor.
const DETOUR_POINTS: usize = 64;

/// The straight line from the start to `end` bulged sideways by `offset_m` (a half
/// sine, positive to the left).
fn detour(problem: &Problem, end: (f64, f64), offset_m: f64) -> Vec<(f64, f64)> {
    let (sn, se) = (problem.start_north_m, problem.start_east_m);
    let (dn, de) = (end.0 - sn, end.1 - se);
    let l = dn.hypot(de).max(1e-9);
    // left of the course: (−sin ψ, cos ψ) with heading ψ from north toward east
    let (ln, le) = (-de / l, dn / l);
    (0..=DETOUR_POINTS)
        .map(|k| {
            let f = k as f64 / DETOUR_POINTS as f64;
            let b = offset_m * (std::f64::consts::PI * f).sin();
            (sn + f * dn + b * ln, se + f * de + b * le)
        })
        .collect()
}

/// Whether two corridors lie within `tol_m` of each other, point by point at equal
/// fractions of their lengths (a coarse test for the same corridor).
fn same_corridor(a: &[(f64, f64)], b: &[(f64, f64)], tol_m: f64) -> bool {
    let at = |p: &[(f64, f64)], f: f64| {
        let i = ((p.len() - 1) as f64 * f).round() as usize;
        p[i.min(p.len() - 1)]
    };
    !a.is_empty()
        && !b.is_empty()
        && (0..=10).all(|k| {
            let f = f64::from(k) / 10.0;
            let (p, q) = (at(a, f), at(b, f));
            (p.0 - q.0).hypot(p.1 - q.1) <= tol_m
        })
}

/// How close (in grid cells) every point of the corridor must be to the sweep's best
/// extremal for the two to be the same corridor.
const SAME_CORRIDOR_CELLS: f64 = 3.0;

/// Whether every point of `corridor` lies within `tol_m` of the run's path.
fn follows(corridor: &[(f64, f64)], run: &Run, tol_m: f64) -> bool {
    let tol2 = tol_m * tol_m;
    !run.nodes.is_empty()
        && corridor.iter().all(|&(n, e)| {
            run.nodes.iter().any(|nd| {
                let (dn, de) = (nd.state[0] - n, nd.state[1] - e);
                dn * dn + de * de <= tol2
            })
        })
}

/// An angle in (−π, π].
fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI { r - t } else { r }
}

fn to_extremal(problem: &Problem, run: Run) -> Extremal {
    let trajectory = trajectory_of(problem, &run);
    Extremal {
        heading0_rad: run.heading0_rad,
        h0: run.h0,
        cost: run.cost,
        tf_s: run.tf_s,
        miss_m: run.miss_m,
        h_residual: run.h_residual,
        run,
        trajectory,
    }
}

/// Trajectory samples at the nodes of a recorded run.
#[must_use]
pub fn trajectory_of(problem: &Problem, run: &Run) -> Trajectory {
    let mut samples: Vec<Sample> = Vec::with_capacity(run.nodes.len());
    let mut prev_heading = problem
        .formulation
        .heading_from_internal(run.nodes.first().map_or(0.0, |n| n.state[2]));
    for nd in &run.nodes {
        let (n, e) = (nd.state[0], nd.state[1]);
        let ts = problem.terrain.sample(n, e);
        let w = problem.wind.sample(n, e);
        let (vn, ve) = (nd.rate[0], nd.rate[1]);
        let va = vn * ts.fx + ve * ts.fy;
        let heading = unwrap_near((ve - w.v).atan2(vn - w.u), prev_heading);
        prev_heading = heading;
        if samples.last().is_some_and(|s: &Sample| nd.t_s <= s.t_s) {
            continue;
        }
        samples.push(Sample {
            t_s: nd.t_s,
            north_m: n,
            east_m: e,
            altitude_m: ts.f + problem.clearance_m,
            heading_rad: heading,
            speed_mps: (vn * vn + ve * ve + va * va).sqrt(),
            north_rate_mps: vn,
            east_rate_mps: ve,
            altitude_rate_mps: va,
        });
    }
    Trajectory { samples }
}
