//! The global stage's time-dependent forward march, for moving threats and moving
//! targets: the cost to come U from the start, marched with the penalty taken where the
//! threats are when the front gets there, the time τ at which it gets there, and the
//! corridors back-traced from the target (or from where the front meets a moving one).
//!
//! With a moving threat the running cost C(x, t) depends on time and there is no eikonal
//! over the plane alone; a space–time grid would multiply the work by its time levels.
//! At constant airspeed, though, the time a path reaches a point is its length over V, so
//! a march from the start can carry a time with its front: each node gets the penalty of
//! the threats where they are at the front's time there (the time of the neighbour that
//! first reaches it plus one cell's flight), its U by the upwind scheme of
//! [`crate::eikonal`], and its τ by carrying the time along U's characteristic,
//! ∇τ·∇U/|∇U| = 1/V (first order). This is the front of the cheapest path to each
//! point, not the exact space–time optimum (a later, costlier arrival may leave a cheaper
//! way on, behind a threat that has moved on), so its corridors are seeds, tried beside
//! others, and the extremals they lead to are compared by their own cost.
//!
//! A moving target is met where the front's time equals the target's: along its track
//! p(t), the roots of τ(p(t)) = t; each root is a meeting point whose corridor is traced
//! back down U.

use std::collections::BinaryHeap;

use crate::eikonal::{
    self, EikonalError, FAR, GridParams, KNOWN, MAX_MARGIN, TRIAL, Trial, ValueField,
};
use crate::formulation::Formulation;
use crate::shoot::Problem;
use crate::world::Target;

/// The forward march's two fields on one grid.
#[derive(Clone, Debug, PartialEq)]
pub struct ArrivalField {
    /// U, the cost to come from the start, penalty units · s.
    pub cost: ValueField,
    /// τ, the time the front reaches each node, s.
    pub time: ValueField,
}

/// One corridor of the forward march: the start first, its end (the target, or a
/// meeting point on a moving target's track) last.
#[derive(Clone, Debug, PartialEq)]
pub struct ArrivalCorridor {
    /// The corridor, (north, east) m.
    pub points: Vec<(f64, f64)>,
    /// U at its end: the march's estimate of the cost.
    pub value: f64,
    /// τ at its end, s.
    pub time_s: f64,
    /// Cell of the grid, m.
    pub cell_m: f64,
}

/// The slowness C/V at a point and time.
fn slowness_at(problem: &Problem, north_m: f64, east_m: f64, t_s: f64) -> f64 {
    let fl = problem.fields(north_m, east_m, t_s);
    let c = problem.cost.a4(fl.g);
    let slope = match problem.formulation {
        Formulation::Simplified => 1.0,
        Formulation::LocalTangentPlane => {
            (1.0 + fl.terrain.fx * fl.terrain.fx + fl.terrain.fy * fl.terrain.fy).sqrt()
        }
    };
    c * slope / problem.cost.airspeed_mps
}

fn checked(problem: &Problem, n: f64, e: f64, t: f64) -> Result<f64, EikonalError> {
    let v = slowness_at(problem, n, e, t);
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(EikonalError::Cost {
            north_m: n,
            east_m: e,
            cost: v * problem.cost.airspeed_mps,
        })
    }
}

/// Marches U and τ from the start over a region holding the start, every point of
/// `reach` and a margin (a fraction of the largest distance from the start to them).
///
/// # Errors
/// [`EikonalError`] for unusable settings or a running cost that is not positive.
pub fn arrival_field(
    problem: &Problem,
    gp: &GridParams,
    reach: &[(f64, f64)],
) -> Result<ArrivalField, EikonalError> {
    if gp.nodes_per_length < 4 || !(gp.margin >= 0.0 && gp.margin.is_finite()) {
        return Err(EikonalError::Settings(
            "at least 4 nodes per length and a margin ≥ 0",
        ));
    }
    let (sn, se) = (problem.start_north_m, problem.start_east_m);
    let v = problem.cost.airspeed_mps;
    let len = reach
        .iter()
        .map(|&(n, e)| (n - sn).hypot(e - se))
        .fold(0.0f64, f64::max);
    if !(len > 0.0 && len.is_finite()) {
        return Err(EikonalError::Settings("start and target must differ"));
    }
    let pad = gp.margin * len;
    let (mut lo_n, mut hi_n, mut lo_e, mut hi_e) = (sn, sn, se, se);
    for &(n, e) in reach {
        lo_n = lo_n.min(n);
        hi_n = hi_n.max(n);
        lo_e = lo_e.min(e);
        hi_e = hi_e.max(e);
    }
    let (mut lo_n, mut hi_n) = (lo_n - pad, hi_n + pad);
    let (mut lo_e, mut hi_e) = (lo_e - pad, hi_e + pad);
    if let Some(ex) = problem.terrain.extent() {
        lo_n = lo_n.max(ex.north_min_m);
        hi_n = hi_n.min(ex.north_max_m);
        lo_e = lo_e.max(ex.east_min_m);
        hi_e = hi_e.min(ex.east_max_m);
    }
    let mut h = len / gp.nodes_per_length as f64;
    let area = (hi_n - lo_n).max(h) * (hi_e - lo_e).max(h);
    let max_nodes = gp.max_nodes.max(64) as f64;
    if area / (h * h) > max_nodes {
        h = (area / max_nodes).sqrt();
    }
    // the start on node (is, js)
    let is = ((sn - lo_n) / h).floor().max(0.0) as usize;
    let js = ((se - lo_e) / h).floor().max(0.0) as usize;
    let north0 = sn - is as f64 * h;
    let east0 = se - js as f64 * h;
    let nn = (((hi_n - north0) / h).floor() as usize + 1).max(is + 1);
    let ne = (((hi_e - east0) / h).floor() as usize + 1).max(js + 1);
    let n = nn * ne;
    let node = |idx: usize| {
        (
            north0 + (idx / ne) as f64 * h,
            east0 + (idx % ne) as f64 * h,
        )
    };
    let mut s = vec![f64::NAN; n];
    let mut w = vec![f64::INFINITY; n];
    let mut tau = vec![f64::INFINITY; n];
    let mut state = vec![FAR; n];
    let mut heap = BinaryHeap::new();
    // the disc around the start: straight-line integrals (Simpson), time = distance / V
    let r0 = 4i64;
    for di in -r0..=r0 {
        for dj in -r0..=r0 {
            let (i, j) = (is as i64 + di, js as i64 + dj);
            if i < 0 || j < 0 || i >= nn as i64 || j >= ne as i64 || di * di + dj * dj > r0 * r0 {
                continue;
            }
            let idx = i as usize * ne + j as usize;
            let (pn, pe) = node(idx);
            let d = (pn - sn).hypot(pe - se);
            let m = 8;
            let mut acc = 0.0;
            for k in 0..=m {
                let f = k as f64 / m as f64;
                let wk = if k == 0 || k == m {
                    1.0
                } else if k % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                acc += wk * checked(problem, sn + f * (pn - sn), se + f * (pe - se), f * d / v)?;
            }
            w[idx] = acc * d / (3.0 * m as f64);
            tau[idx] = d / v;
            s[idx] = checked(problem, pn, pe, d / v)?;
            state[idx] = KNOWN;
        }
    }
    for idx in 0..n {
        if state[idx] != KNOWN {
            continue;
        }
        for nb in eikonal::neighbours(idx, nn, ne).into_iter().flatten() {
            if state[nb] == FAR {
                let (pn, pe) = node(nb);
                s[nb] = checked(problem, pn, pe, tau[idx] + h / v)?;
                state[nb] = TRIAL;
                let u = eikonal::update(nb, &w, &state, &s, nn, ne, h);
                w[nb] = u;
                heap.push(Trial(u, nb));
            }
        }
    }
    while let Some(Trial(val, idx)) = heap.pop() {
        if state[idx] == KNOWN || val > w[idx] {
            continue;
        }
        state[idx] = KNOWN;
        tau[idx] = carried_time(idx, &w, &tau, &state, nn, ne, h, v);
        for nb in eikonal::neighbours(idx, nn, ne).into_iter().flatten() {
            if state[nb] == KNOWN {
                continue;
            }
            if state[nb] == FAR {
                let (pn, pe) = node(nb);
                s[nb] = checked(problem, pn, pe, tau[idx] + h / v)?;
            }
            let u = eikonal::update(nb, &w, &state, &s, nn, ne, h);
            if u < w[nb] {
                w[nb] = u;
                state[nb] = TRIAL;
                heap.push(Trial(u, nb));
            }
        }
    }
    let field = |values: Vec<f64>| ValueField {
        north0_m: north0,
        east0_m: east0,
        cell_m: h,
        n_north: nn,
        n_east: ne,
        values,
    };
    Ok(ArrivalField {
        cost: field(w),
        time: field(tau),
    })
}

/// τ at a node just made known: Σ g_a (τ − τ_a) = h |g| / V over the axes' upwind
/// neighbours a, g_a = (U − U_a)/h the components of ∇U (the time carried along U's
/// characteristic); one cell's flight after the earliest neighbour where ∇U vanishes.
#[allow(clippy::too_many_arguments)]
fn carried_time(
    idx: usize,
    w: &[f64],
    tau: &[f64],
    state: &[u8],
    nn: usize,
    ne: usize,
    h: f64,
    v: f64,
) -> f64 {
    let (i, j) = (idx / ne, idx % ne);
    let mut num = 0.0;
    let mut sum_g = 0.0;
    let mut sum_g2 = 0.0;
    let mut earliest = f64::INFINITY;
    for axis in 0..2 {
        let mut best: Option<usize> = None;
        for dir in [-1i64, 1] {
            let (ci, cj) = if axis == 0 {
                (i as i64 + dir, j as i64)
            } else {
                (i as i64, j as i64 + dir)
            };
            if ci < 0 || cj < 0 || ci >= nn as i64 || cj >= ne as i64 {
                continue;
            }
            let c = ci as usize * ne + cj as usize;
            if state[c] == KNOWN && best.is_none_or(|b| w[c] < w[b]) {
                best = Some(c);
            }
        }
        if let Some(c) = best {
            earliest = earliest.min(tau[c]);
            let g = ((w[idx] - w[c]) / h).max(0.0);
            num += g * tau[c];
            sum_g += g;
            sum_g2 += g * g;
        }
    }
    if sum_g > 0.0 {
        (num + h * sum_g2.sqrt() / v) / sum_g
    } else {
        earliest + h / v
    }
}

impl ArrivalField {
    /// The corridor from the start to `end` (down U from `end`, then reversed), if `end`
    /// was reached.
    ///
    /// # Errors
    /// [`EikonalError::StartOutside`] when `end` has no value on the grid.
    pub fn corridor_to(
        &self,
        problem: &Problem,
        end: (f64, f64),
    ) -> Result<ArrivalCorridor, EikonalError> {
        // the back-trace of eikonal runs from a "start" down to a "target": here from
        // the end down to the march's source
        let reversed = Problem {
            start_north_m: end.0,
            start_east_m: end.1,
            target: Target::fixed(problem.start_north_m, problem.start_east_m),
            threats: &[],
            ..*problem
        };
        let c = self.cost.corridor(&reversed)?;
        let mut points = c.points;
        points.reverse();
        let time_s = self
            .time
            .value(end.0, end.1)
            .ok_or(EikonalError::StartOutside)?;
        Ok(ArrivalCorridor {
            points,
            value: c.value,
            time_s,
            cell_m: self.cost.cell_m,
        })
    }
}

/// Samples of a moving target's track searched for meeting points.
const TRACK_SAMPLES: usize = 200;
/// The track is searched up to this many times the straight-line intercept time.
const TRACK_SPAN: f64 = 2.5;
/// Most meeting points (cheapest first) returned for a moving target.
const MAX_MEETINGS: usize = 3;

/// The time a straight flight from the start first meets the target, s (the fixed
/// point of t = |p_T(t) − start| / V, which converges for a target slower than V).
#[must_use]
pub fn straight_intercept_s(problem: &Problem) -> f64 {
    let v = problem.cost.airspeed_mps;
    let mut t = 0.0;
    for _ in 0..60 {
        let (n, e) = problem.target.position(t);
        t = (n - problem.start_north_m).hypot(e - problem.start_east_m) / v;
    }
    t
}

/// The forward march's corridors: to a fixed target, the one down U from it; to a
/// moving one, one per meeting point (a root of τ(p(t)) = t on its track), cheapest
/// first. The region widens (margin doubled up to [`MAX_MARGIN`]) while a corridor runs
/// along its edge.
///
/// # Errors
/// [`EikonalError`] as [`arrival_field`]; a moving target that the front never meets
/// gives an empty list.
pub fn arrival_corridors(
    problem: &Problem,
    gp: &GridParams,
) -> Result<Vec<ArrivalCorridor>, EikonalError> {
    let moving = problem.target.is_moving();
    let t_span = TRACK_SPAN * straight_intercept_s(problem);
    let reach = if moving {
        vec![
            problem.target.position(0.0),
            problem.target.position(t_span),
        ]
    } else {
        vec![(problem.target.north_m, problem.target.east_m)]
    };
    let mut g = *gp;
    loop {
        let f = arrival_field(problem, &g, &reach)?;
        let ends: Vec<(f64, f64)> = if moving {
            meetings(problem, &f, t_span)
        } else {
            reach.clone()
        };
        let mut out = Vec::new();
        for end in ends {
            if let Ok(c) = f.corridor_to(problem, end) {
                out.push(c);
            }
        }
        out.sort_by(|a, b| a.value.total_cmp(&b.value));
        out.truncate(MAX_MEETINGS);
        let edge = out.iter().any(|c| f.cost.near_edge(&c.points, 2.0));
        if !(edge && g.margin < MAX_MARGIN) {
            return Ok(out);
        }
        g.margin = (2.0 * g.margin.max(0.25)).min(MAX_MARGIN);
    }
}

/// Meeting points on a moving target's track over [0, `t_span`]: where τ(p(t)) − t
/// changes sign, located by false position on the interpolated τ.
fn meetings(problem: &Problem, f: &ArrivalField, t_span: f64) -> Vec<(f64, f64)> {
    let gap = |t: f64| {
        let (n, e) = problem.target.position(t);
        f.time.value(n, e).map(|tau| tau - t)
    };
    let mut out = Vec::new();
    let dt = t_span / TRACK_SAMPLES as f64;
    let mut prev: Option<(f64, f64)> = None;
    for k in 0..=TRACK_SAMPLES {
        let t = k as f64 * dt;
        let Some(d) = gap(t) else {
            prev = None;
            continue;
        };
        if let Some((t0, d0)) = prev
            && (d0 > 0.0) != (d > 0.0)
        {
            let (mut a, mut fa, mut b, mut fb) = (t0, d0, t, d);
            for _ in 0..30 {
                let m = if fb != fa {
                    (a * fb - b * fa) / (fb - fa)
                } else {
                    0.5 * (a + b)
                };
                let Some(fm) = gap(m) else { break };
                if (fm > 0.0) == (fa > 0.0) {
                    a = m;
                    fa = fm;
                } else {
                    b = m;
                    fb = fm;
                }
                if (b - a).abs() < 1e-6 * t_span.max(1e-9) {
                    break;
                }
            }
            let tm = if fa.abs() < fb.abs() { a } else { b };
            out.push(problem.target.position(tm));
        }
        prev = Some((t, d));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formulation::CostParams;
    use crate::shoot::IntegrationParams;
    use crate::terrain::Flat;
    use crate::world::{Threat, Wind};

    fn flat_problem<'a>(
        terrain: &'a Flat,
        threats: &'a [Threat],
        wind: &'a Wind,
        target: Target,
    ) -> Problem<'a> {
        Problem {
            formulation: Formulation::Simplified,
            terrain,
            threats,
            wind,
            cost: CostParams {
                k: 0.5,
                airspeed_mps: 30.0,
                penalty_per_m: 1.0,
            },
            start_north_m: 0.0,
            start_east_m: 0.0,
            target,
            clearance_m: 0.0,
            integration: IntegrationParams::default(),
        }
    }

    #[test]
    fn flat_ground_times_are_distances_over_v() {
        let terrain = Flat::default();
        let wind = Wind::calm();
        let p = flat_problem(&terrain, &[], &wind, Target::fixed(300.0, 0.0));
        let f = arrival_field(&p, &GridParams::default(), &[(300.0, 0.0)]).expect("field");
        for &(n, e) in &[(300.0, 0.0), (150.0, 120.0), (-100.0, -80.0)] {
            let d = f64::hypot(n, e);
            let tau = f.time.value(n, e).expect("reached");
            assert!(
                (tau - d / 30.0).abs() < 0.02 * d / 30.0 + 0.05,
                "{n} {e}: {tau}"
            );
            // cost 1 − K + K·0 = 0.5 per second
            let u = f.cost.value(n, e).expect("reached");
            assert!((u - 0.5 * d / 30.0).abs() < 0.01 * d / 30.0 + 0.02, "{u}");
        }
    }

    #[test]
    fn a_moving_target_is_met_where_the_front_arrives_with_it() {
        let terrain = Flat::default();
        let wind = Wind::calm();
        let target = Target {
            north_m: 300.0,
            east_m: 0.0,
            speed_mps: 10.0,
            heading_rad: std::f64::consts::FRAC_PI_2,
        };
        let p = flat_problem(&terrain, &[], &wind, target);
        let cs = arrival_corridors(&p, &GridParams::default()).expect("corridors");
        let c = cs.first().expect("a meeting point");
        let end = *c.points.last().expect("points");
        // the straight intercept: |p(t)| = 30 t with p(t) = (300, 10 t)
        let t = straight_intercept_s(&p);
        let (n, e) = target.position(t);
        assert!(
            (end.0 - n).hypot(end.1 - e) < 3.0 * c.cell_m,
            "{end:?} vs {n} {e}"
        );
        assert!((c.time_s - t).abs() < 0.05 * t, "{} vs {t}", c.time_s);
    }

    #[test]
    fn the_front_meets_a_threat_where_it_is_then_not_where_it_was() {
        // a strong threat sits on the straight line at t = 0 and moves east, 200 m off the
        // line when the aircraft passes: the timed march goes straight, at the flat cost
        let terrain = Flat::default();
        let wind = Wind::calm();
        let threats = [Threat {
            north_m: 300.0,
            east_m: 0.0,
            height_m: 40.0,
            width_b_m2: 2000.0,
            speed_mps: 20.0,
            heading_rad: std::f64::consts::FRAC_PI_2,
        }];
        let p = flat_problem(&terrain, &threats, &wind, Target::fixed(600.0, 0.0));
        let cs = arrival_corridors(&p, &GridParams::default()).expect("corridors");
        let c = cs.first().expect("a corridor");
        let off = c.points.iter().map(|q| q.1.abs()).fold(0.0f64, f64::max);
        assert!(off < 3.0 * c.cell_m, "off the line by {off} m");
        assert!((c.value - 10.0).abs() < 0.2, "{}", c.value);
        // frozen at t = 0 the same threat blocks the line
        let frozen = [Threat {
            speed_mps: 0.0,
            ..threats[0]
        }];
        let q = flat_problem(&terrain, &frozen, &wind, Target::fixed(600.0, 0.0));
        let cf = arrival_corridors(&q, &GridParams::default()).expect("corridors");
        let off_f = cf[0]
            .points
            .iter()
            .map(|q| q.1.abs())
            .fold(0.0f64, f64::max);
        assert!(off_f > 10.0 * c.cell_m, "frozen: off the line by {off_f} m");
    }
}
