//! The extended solve: the joint problem as the search sees it, the GA and
//! Levenberg-Marquardt over its unknowns (or multiple shooting for one 3-D vehicle),
//! and the solution with its diagnostics.

// Index loops over vehicles mirror the equations (pairs i < j, components k); the
// negated comparisons are written so that a NaN fails them.
#![allow(clippy::needless_range_loop, clippy::nonminimal_bool)]

use std::collections::BTreeMap;

use crate::extended::multishoot;
use crate::extended::problem::{ExtendedError, ExtendedProblem, ExtendedSearch, Layout};
use crate::extended::run::{JointRun, RunEnd, VehicleRun};
use crate::search::{self, Candidate, ShootingProblem, Shot};
use crate::solve::SolveFailure;
use crate::trajectory::Trajectory;
use crate::vehicle::{self, Initial};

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
    /// by Levenberg-Marquardt (see [`crate::extended::multishoot`]).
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
    if let Some(ms) = multishoot::solve_3d_single(problem, search)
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
    ms: multishoot::MsResult,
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
    use crate::extended::problem::{Separation, Vehicle};
    use crate::formulation::Formulation;
    use crate::shoot::IntegrationParams;
    use crate::terrain::Flat;
    use crate::world::Wind;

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
