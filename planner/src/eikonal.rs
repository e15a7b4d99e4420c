//! The global stage: the eikonal of the static problem solved by fast marching on a grid,
//! its value at the start, the corridor back-traced from it, and the initial heading and
//! costates that seed the shooting.
//!
//! At constant airspeed V, in calm air and with the penalty frozen in time, the running
//! cost of the simplified formulation is C(x) = (1 − K) + K g(x): the cost to go W to the
//! target solves |∇W| = C / V with W = 0 at the target (an isotropic travel-cost
//! problem). Its minimum over every path, not just the extremals a sweep brackets, is
//! W(start); the optimal path descends −∇W, so the initial heading is the direction of
//! −∇W at the start and, the problem being autonomous with H = 0, the costates there are
//! λ = ∇W (H = C + λ·ẋ = C − |∇W| V = 0).
//!
//! [`value_field`] marches the second-order upwind scheme (Sethian's, the one
//! scikit-fmm's `order = 2` uses) from a disc around the target whose values are the
//! straight-line integrals of C/V (the point source would otherwise cost the scheme its
//! order); [`ValueField::corridor`] back-traces −∇W from the start. The grid value is an
//! estimate of the optimum, its error O(h²) where the field is smooth; the corridor is a
//! real path, its cost along the polyline an upper bound.
//!
//! For the local-tangent-plane formulation the slowness is taken as C·√(1 + |∇f|²)/V
//! (the steepest slope: isotropic, so a bound on the true anisotropic one), and wind is
//! ignored: the field then only seeds the shooting, the extremal's own cost decides.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::formulation::Formulation;
use crate::shoot::Problem;

/// Settings of the grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridParams {
    /// Nodes per start–target distance (the cell is that distance over this) of the
    /// grid that seeds the search.
    pub nodes_per_length: usize,
    /// Nodes per start–target distance of the coarse grid that decides whether the
    /// sweep's best extremal is the global one.
    pub decision_nodes_per_length: usize,
    /// Margin of the region beyond the start and the target, as a fraction of their
    /// distance, on every side.
    pub margin: f64,
    /// Largest number of grid nodes (the cell grows to stay under it).
    pub max_nodes: usize,
}

impl Default for GridParams {
    fn default() -> Self {
        GridParams {
            nodes_per_length: 80,
            decision_nodes_per_length: 25,
            margin: 0.5,
            max_nodes: 120_000,
        }
    }
}

/// A grid of the value function W (cost to go to the target).
#[derive(Clone, Debug, PartialEq)]
pub struct ValueField {
    /// North of node (0, 0), m.
    pub north0_m: f64,
    /// East of node (0, 0), m.
    pub east0_m: f64,
    /// Cell size, m.
    pub cell_m: f64,
    /// Nodes along north.
    pub n_north: usize,
    /// Nodes along east.
    pub n_east: usize,
    /// W at node (i, j) at `values[i * n_east + j]`, penalty units · s.
    pub values: Vec<f64>,
}

/// What the global stage hands to the shooting.
#[derive(Clone, Debug, PartialEq)]
pub struct Corridor {
    /// W at the start: the grid's estimate of the global optimum.
    pub value: f64,
    /// Cost of flying the corridor's polyline (an upper bound of the optimum).
    pub path_cost: f64,
    /// Initial heading of the corridor (its first step; −∇W at the start when there is
    /// none), rad from north toward east.
    pub heading0_rad: f64,
    /// ∇W at the start (the costates λx, λy of the simplified formulation).
    pub costates0: [f64; 2],
    /// The corridor from the start to the target, (north, east) m.
    pub points: Vec<(f64, f64)>,
    /// Cell size of the grid, m.
    pub cell_m: f64,
}

/// Why the global stage could not run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EikonalError {
    /// The grid settings cannot make a grid.
    #[error("grid settings: {0}")]
    Settings(&'static str),
    /// The running cost is not positive and finite somewhere on the grid.
    #[error("running cost {cost} at ({north_m} m, {east_m} m) is not positive and finite")]
    Cost {
        /// Where, m north.
        north_m: f64,
        /// Where, m east.
        east_m: f64,
        /// The cost rate found.
        cost: f64,
    },
    /// The start is outside the region marched (it reached no value).
    #[error("the start has no value on the grid")]
    StartOutside,
}

#[derive(Clone, Copy, PartialEq)]
pub(crate) struct Trial(pub(crate) f64, pub(crate) usize);

impl Eq for Trial {}

impl PartialOrd for Trial {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Trial {
    // a min-heap on the value; values are ≥ 0 (or +∞), whose bits order as the numbers
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .0
            .to_bits()
            .cmp(&self.0.to_bits())
            .then(other.1.cmp(&self.1))
    }
}

pub(crate) const FAR: u8 = 0;
pub(crate) const TRIAL: u8 = 1;
pub(crate) const KNOWN: u8 = 2;

/// The slowness C/V at a point, with the penalty at t = 0.
fn slowness(problem: &Problem, north_m: f64, east_m: f64) -> f64 {
    if problem.formulation == Formulation::Simplified {
        // the height alone (no derivatives, no wind): the same g as `fields`
        let th = crate::world::threats_sample(problem.threats, north_m, east_m, 0.0);
        let g = problem.terrain.height(north_m, east_m) + th.f;
        return problem.cost.a4(g) / problem.cost.airspeed_mps;
    }
    // the terrain and threats of `fields`, without the wind the slowness ignores
    let terrain = problem.terrain.sample(north_m, east_m);
    let th = crate::world::threats_sample(problem.threats, north_m, east_m, 0.0);
    let c = problem.cost.a4(terrain.f + th.f);
    let slope = (1.0 + terrain.fx * terrain.fx + terrain.fy * terrain.fy).sqrt();
    c * slope / problem.cost.airspeed_mps
}

/// Solves the eikonal |∇W| = C/V, W(target) = 0, on a grid over the start, the target
/// and a margin around them, with the target at a node (a fixed target, or a moving
/// one's initial position).
///
/// # Errors
/// [`EikonalError`] for unusable settings or a running cost that is not positive.
pub fn value_field(problem: &Problem, gp: &GridParams) -> Result<ValueField, EikonalError> {
    if gp.nodes_per_length < 4 || !(gp.margin >= 0.0 && gp.margin.is_finite()) {
        return Err(EikonalError::Settings(
            "at least 4 nodes per length and a margin ≥ 0",
        ));
    }
    let (sn, se) = (problem.start_north_m, problem.start_east_m);
    let (tn, te) = (problem.target.north_m, problem.target.east_m);
    let len = (tn - sn).hypot(te - se);
    if !(len > 0.0 && len.is_finite()) {
        return Err(EikonalError::Settings("start and target must differ"));
    }
    let pad = gp.margin * len;
    let (mut lo_n, mut hi_n) = (sn.min(tn) - pad, sn.max(tn) + pad);
    let (mut lo_e, mut hi_e) = (se.min(te) - pad, se.max(te) + pad);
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
    // the target on node (it, jt)
    let it = ((tn - lo_n) / h).floor().max(0.0) as usize;
    let jt = ((te - lo_e) / h).floor().max(0.0) as usize;
    let north0 = tn - it as f64 * h;
    let east0 = te - jt as f64 * h;
    let nn = (((hi_n - north0) / h).floor() as usize + 1).max(it + 1);
    let ne = (((hi_e - east0) / h).floor() as usize + 1).max(jt + 1);
    let n = nn * ne;
    let mut s = vec![0.0; n];
    for i in 0..nn {
        for j in 0..ne {
            let (pn, pe) = (north0 + i as f64 * h, east0 + j as f64 * h);
            let v = slowness(problem, pn, pe);
            if !(v > 0.0 && v.is_finite()) {
                return Err(EikonalError::Cost {
                    north_m: pn,
                    east_m: pe,
                    cost: v * problem.cost.airspeed_mps,
                });
            }
            s[i * ne + j] = v;
        }
    }
    let mut w = vec![f64::INFINITY; n];
    let mut state = vec![FAR; n];
    let mut heap = BinaryHeap::new();
    // the disc around the target: straight-line integrals of the slowness (Simpson)
    let r0 = 4i64;
    for di in -r0..=r0 {
        for dj in -r0..=r0 {
            let (i, j) = (it as i64 + di, jt as i64 + dj);
            if i < 0 || j < 0 || i >= nn as i64 || j >= ne as i64 {
                continue;
            }
            if di * di + dj * dj > r0 * r0 {
                continue;
            }
            let (pn, pe) = (north0 + i as f64 * h, east0 + j as f64 * h);
            let d = (pn - tn).hypot(pe - te);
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
                acc += wk * slowness(problem, tn + f * (pn - tn), te + f * (pe - te));
            }
            let idx = i as usize * ne + j as usize;
            w[idx] = acc * d / (3.0 * m as f64);
            state[idx] = KNOWN;
        }
    }
    // the disc's rim as the first trial front
    for idx in 0..n {
        if state[idx] == KNOWN {
            for nb in neighbours(idx, nn, ne).into_iter().flatten() {
                if state[nb] == FAR {
                    state[nb] = TRIAL;
                    let v = update(nb, &w, &state, &s, nn, ne, h);
                    w[nb] = v;
                    heap.push(Trial(v, nb));
                }
            }
        }
    }
    while let Some(Trial(v, idx)) = heap.pop() {
        if state[idx] == KNOWN || v > w[idx] {
            continue;
        }
        state[idx] = KNOWN;
        for nb in neighbours(idx, nn, ne).into_iter().flatten() {
            if state[nb] == KNOWN {
                continue;
            }
            let u = update(nb, &w, &state, &s, nn, ne, h);
            if u < w[nb] {
                w[nb] = u;
                state[nb] = TRIAL;
                heap.push(Trial(u, nb));
            }
        }
    }
    Ok(ValueField {
        north0_m: north0,
        east0_m: east0,
        cell_m: h,
        n_north: nn,
        n_east: ne,
        values: w,
    })
}

pub(crate) fn neighbours(idx: usize, nn: usize, ne: usize) -> [Option<usize>; 4] {
    let (i, j) = (idx / ne, idx % ne);
    [
        (i > 0).then(|| idx - ne),
        (i + 1 < nn).then(|| idx + ne),
        (j > 0).then(|| idx - 1),
        (j + 1 < ne).then(|| idx + 1),
    ]
}

/// The upwind value at node `idx` from its known neighbours: second order along an
/// axis where the next node out is known and not larger, first order otherwise.
pub(crate) fn update(
    idx: usize,
    w: &[f64],
    state: &[u8],
    s: &[f64],
    nn: usize,
    ne: usize,
    h: f64,
) -> f64 {
    let (i, j) = (idx / ne, idx % ne);
    // per axis: (coefficient, value) of the better side
    let mut terms: [(f64, f64); 2] = [(0.0, f64::INFINITY); 2];
    let mut first: [f64; 2] = [f64::INFINITY; 2];
    for (axis, term) in terms.iter_mut().enumerate() {
        // (stride, position along the axis, nodes along it)
        let (stride, pos, len) = if axis == 0 { (ne, i, nn) } else { (1, j, ne) };
        // the known neighbour with the smaller value along this axis (the lower side
        // first, the upper only if strictly smaller)
        let mut side: Option<(usize, bool, f64)> = None;
        if pos > 0 {
            let c = idx - stride;
            if state[c] == KNOWN {
                side = Some((c, true, w[c]));
            }
        }
        if pos + 1 < len {
            let c = idx + stride;
            if state[c] == KNOWN && side.is_none_or(|(_, _, t)| w[c] < t) {
                side = Some((c, false, w[c]));
            }
        }
        let Some((_, lower, t1)) = side else {
            continue;
        };
        first[axis] = t1;
        *term = (1.0, t1);
        // the next node out on the same side
        let c2 = if lower {
            (pos >= 2).then(|| idx - 2 * stride)
        } else {
            (pos + 2 < len).then(|| idx + 2 * stride)
        };
        if let Some(c2) = c2
            && state[c2] == KNOWN
            && w[c2] <= t1
        {
            *term = (2.25, (4.0 * t1 - w[c2]) / 3.0);
        }
    }
    let rhs = s[idx] * s[idx] * h * h;
    if let Some(v) = solve_quadratic(&terms, rhs) {
        return v;
    }
    let terms1 = [(1.0, first[0]), (1.0, first[1])];
    if let Some(v) = solve_quadratic(&terms1, rhs) {
        return v;
    }
    first[0].min(first[1]) + s[idx] * h
}

/// The largest root T of Σ a_k (T − t_k)² = rhs over the finite t_k, dropping the larger
/// t while the root does not exceed it (the upwind condition).
fn solve_quadratic(terms: &[(f64, f64); 2], rhs: f64) -> Option<f64> {
    let mut ts = [(0.0, 0.0); 2];
    let mut k = 0;
    for &(a, t) in terms {
        if a > 0.0 && t.is_finite() {
            ts[k] = (a, t);
            k += 1;
        }
    }
    if k == 2 && ts[1].1 < ts[0].1 {
        ts.swap(0, 1);
    }
    while k > 0 {
        let (mut a, mut b, mut c) = (0.0, 0.0, -rhs);
        for &(ak, tk) in &ts[..k] {
            a += ak;
            b -= 2.0 * ak * tk;
            c += ak * tk * tk;
        }
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let v = (-b + disc.sqrt()) / (2.0 * a);
            if v >= ts[k - 1].1 {
                return Some(v);
            }
        }
        k -= 1;
    }
    None
}

/// Largest margin [`global_corridor`] widens the region to, as a fraction of the
/// start–target distance.
pub const MAX_MARGIN: f64 = 2.0;

/// The value field and its corridor, the region widened (margin doubled, up to
/// [`MAX_MARGIN`]) while the corridor runs along the grid's edge: a field of hills at
/// high K sends the optimum farther from the line than the default margin.
///
/// # Errors
/// [`EikonalError`] as [`value_field`] and [`ValueField::corridor`].
pub fn global_corridor(problem: &Problem, gp: &GridParams) -> Result<Corridor, EikonalError> {
    let mut g = *gp;
    loop {
        let f = value_field(problem, &g)?;
        let c = f.corridor(problem)?;
        if !(f.near_edge(&c.points, 2.0) && g.margin < MAX_MARGIN) {
            return Ok(c);
        }
        g.margin = (2.0 * g.margin.max(0.25)).min(MAX_MARGIN);
    }
}

impl ValueField {
    /// Whether a point of `points` lies within `cells` cells of the grid's edge.
    #[must_use]
    pub fn near_edge(&self, points: &[(f64, f64)], cells: f64) -> bool {
        let d = cells * self.cell_m;
        let n1 = self.north0_m + (self.n_north - 1) as f64 * self.cell_m;
        let e1 = self.east0_m + (self.n_east - 1) as f64 * self.cell_m;
        points.iter().any(|&(n, e)| {
            n < self.north0_m + d || n > n1 - d || e < self.east0_m + d || e > e1 - d
        })
    }

    fn at(&self, i: usize, j: usize) -> f64 {
        self.values[i * self.n_east + j]
    }

    /// Cell (i, j) and fractions of a point, if inside the grid.
    fn cell(&self, north_m: f64, east_m: f64) -> Option<(usize, usize, f64, f64)> {
        let x = (north_m - self.north0_m) / self.cell_m;
        let y = (east_m - self.east0_m) / self.cell_m;
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (i, j) = (x.floor() as usize, y.floor() as usize);
        if i + 1 >= self.n_north || j + 1 >= self.n_east {
            return None;
        }
        Some((i, j, x - i as f64, y - j as f64))
    }

    /// W at a point (bilinear), if inside the grid and reached.
    #[must_use]
    pub fn value(&self, north_m: f64, east_m: f64) -> Option<f64> {
        let (i, j, fx, fy) = self.cell(north_m, east_m)?;
        let v = (1.0 - fx) * (1.0 - fy) * self.at(i, j)
            + fx * (1.0 - fy) * self.at(i + 1, j)
            + (1.0 - fx) * fy * self.at(i, j + 1)
            + fx * fy * self.at(i + 1, j + 1);
        v.is_finite().then_some(v)
    }

    /// ∇W at node (i, j): central differences inside, one-sided at the edges.
    fn node_gradient(&self, i: usize, j: usize) -> [f64; 2] {
        let h = self.cell_m;
        let d = |a: f64, b: f64, span: f64| (b - a) / span;
        let gn = if i == 0 {
            d(self.at(0, j), self.at(1, j), h)
        } else if i + 1 == self.n_north {
            d(self.at(i - 1, j), self.at(i, j), h)
        } else {
            d(self.at(i - 1, j), self.at(i + 1, j), 2.0 * h)
        };
        let ge = if j == 0 {
            d(self.at(i, 0), self.at(i, 1), h)
        } else if j + 1 == self.n_east {
            d(self.at(i, j - 1), self.at(i, j), h)
        } else {
            d(self.at(i, j - 1), self.at(i, j + 1), 2.0 * h)
        };
        [gn, ge]
    }

    /// ∇W at a point (bilinear interpolation of the nodes' central differences).
    #[must_use]
    pub fn gradient(&self, north_m: f64, east_m: f64) -> Option<[f64; 2]> {
        let (i, j, fx, fy) = self.cell(north_m, east_m)?;
        let g = [
            (self.node_gradient(i, j), (1.0 - fx) * (1.0 - fy)),
            (self.node_gradient(i + 1, j), fx * (1.0 - fy)),
            (self.node_gradient(i, j + 1), (1.0 - fx) * fy),
            (self.node_gradient(i + 1, j + 1), fx * fy),
        ];
        let mut out = [0.0; 2];
        for (v, wgt) in g {
            out[0] += wgt * v[0];
            out[1] += wgt * v[1];
        }
        (out[0].is_finite() && out[1].is_finite()).then_some(out)
    }

    /// The corridor from the start down −∇W to the target, with the start's value,
    /// heading and costates, and the cost of flying the corridor's polyline.
    ///
    /// # Errors
    /// [`EikonalError::StartOutside`] when the start has no value on the grid.
    pub fn corridor(&self, problem: &Problem) -> Result<Corridor, EikonalError> {
        let (sn, se) = (problem.start_north_m, problem.start_east_m);
        let (tn, te) = (problem.target.north_m, problem.target.east_m);
        let value = self.value(sn, se).ok_or(EikonalError::StartOutside)?;
        let g0 = self.gradient(sn, se).ok_or(EikonalError::StartOutside)?;
        let h = self.cell_m;
        let mut points = vec![(sn, se)];
        let (mut pn, mut pe) = (sn, se);
        // each step goes to the point of a circle of radius r that minimises W there
        // (a discrete descent step, robust where two corridors meet and ∇W is not
        // defined); the best of the circle's angles is refined by a parabola through it
        // and its neighbours
        let r = 1.5 * h;
        let n = CIRCLE_ANGLES;
        let da = std::f64::consts::TAU / n as f64;
        // the circle's directions, once
        let dirs: Vec<(f64, f64)> = (0..n)
            .map(|k| {
                let a = k as f64 * da;
                (a.cos(), a.sin())
            })
            .collect();
        let mut scores = vec![f64::INFINITY; n];
        let max_steps = 4 * (self.n_north + self.n_east);
        let mut first_heading = None;
        let mut last = f64::INFINITY;
        for _ in 0..max_steps {
            if (pn - tn).hypot(pe - te) <= 2.0 * r {
                break;
            }
            for (s, &(c, si)) in scores.iter_mut().zip(&dirs) {
                *s = self.value(pn + r * c, pe + r * si).unwrap_or(f64::INFINITY);
            }
            let Some(kb) = (0..n).min_by(|&a, &b| scores[a].total_cmp(&scores[b])) else {
                break;
            };
            let (fm, f0, fp) = (scores[(kb + n - 1) % n], scores[kb], scores[(kb + 1) % n]);
            let denom = fm - 2.0 * f0 + fp;
            let shift = if denom > 0.0 && denom.is_finite() {
                (0.5 * (fm - fp) / denom).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            let a = (kb as f64 + shift) * da;
            let w = self
                .value(pn + r * a.cos(), pe + r * a.sin())
                .unwrap_or(f64::INFINITY);
            if !(w < last) {
                break;
            }
            last = w;
            first_heading.get_or_insert(a);
            pn += r * a.cos();
            pe += r * a.sin();
            points.push((pn, pe));
        }
        points.push((tn, te));
        let (path_cost, _, _) = crate::polyline::polyline_cost(problem, &points, h);
        Ok(Corridor {
            value,
            path_cost,
            heading0_rad: first_heading.unwrap_or((-g0[1]).atan2(-g0[0])),
            costates0: g0,
            points,
            cell_m: h,
        })
    }
}

/// Angles of the back-trace's circle.
const CIRCLE_ANGLES: usize = 72;
