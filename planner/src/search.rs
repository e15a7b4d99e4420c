//! The search over initial conditions (report section 4.1), independent of the equations:
//! a sweep with bracketing for one unknown, the report's genetic algorithm for several,
//! and a Levenberg-Marquardt refinement of the terminal residual.
//!
//! Anything that maps a vector of unknowns to a [`Shot`] can be searched, so waypoint
//! multipliers, 3-D flight-path angles or several vehicles add unknowns, not machinery.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The outcome of one shot, as the search sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct Shot {
    /// Whether the run ended at its terminal condition (closest approach), so that its
    /// residual means something.
    pub reached: bool,
    /// Terminal residuals, one per unknown, scaled to be comparable to one another.
    pub residual: Vec<f64>,
    /// Cost J of the run.
    pub cost: f64,
    /// The GA's figure of merit (the report's J + miss, plus penalties).
    pub fitness: f64,
}

/// A problem the search can solve.
pub trait ShootingProblem {
    /// Lower and upper bound of each unknown.
    fn bounds(&self) -> &[(f64, f64)];
    /// Runs one shot.
    fn shoot(&mut self, p: &[f64]) -> Shot;
    /// Whether a shot meets the terminal conditions to tolerance.
    fn converged(&self, s: &Shot) -> bool;
    /// Whether the GA may stop once its best member is this close: the refinement
    /// takes over from there. Default: never (run to the stall or generation limit).
    fn good_enough(&self, _s: &Shot) -> bool {
        false
    }
    /// A cheaper, less accurate shot for locating brackets (the sweep's grid and its
    /// first refinement); its results are never returned as candidates. Default: none.
    fn shoot_coarse(&mut self, _p: &[f64]) -> Option<Shot> {
        None
    }
}

/// A point of the search with its shot.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Unknowns.
    pub p: Vec<f64>,
    /// Its shot.
    pub shot: Shot,
}

/// Sweeps the single unknown over its bounds at `points` values, then brackets every sign
/// change of the residual between two reached shots and refines it (Brent's method).
/// Returns the converged candidates.
///
/// When the problem offers a coarse shot ([`ShootingProblem::shoot_coarse`]), the sweep
/// and the first refinement of every bracket use it (the report's variable-step sweep:
/// the search sees every grid point, at a fraction of the cost), and each root found is
/// then polished with full shots: secant steps from the coarse root with the coarse
/// slope until the residual changes sign, Brent's method on that narrow bracket. A
/// bracket whose polish fails is refined with full shots from its grid points, as
/// without coarse shots; every returned candidate is a converged full shot.
pub fn sweep_1d(
    prob: &mut dyn ShootingProblem,
    points: usize,
    max_refine: usize,
) -> Vec<Candidate> {
    let Some(&(lo, hi)) = prob.bounds().first() else {
        return Vec::new();
    };
    let n = points.max(2);
    let grid: Vec<f64> = (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect();
    let Some(first) = prob.shoot_coarse(&[grid[0]]) else {
        let shots: Vec<Shot> = grid.iter().map(|&p| prob.shoot(&[p])).collect();
        return refine_full(prob, &grid, &shots, max_refine);
    };
    let mut shots = vec![first];
    for &p in &grid[1..] {
        let s = prob.shoot_coarse(&[p]).unwrap_or_else(|| prob.shoot(&[p]));
        shots.push(s);
    }
    let mut out = Vec::new();
    for i in 0..n {
        if shots[i].reached && prob.converged(&shots[i]) {
            let a = grid[i.saturating_sub(1)];
            let b = grid[(i + 1).min(n - 1)];
            if let Some(c) = polish(prob, grid[i], None, (a, b), max_refine) {
                out.push(c);
            }
        }
    }
    for i in 0..n - 1 {
        let (a, b) = (&shots[i], &shots[i + 1]);
        if !(a.reached && b.reached) {
            continue;
        }
        let (fa, fb) = (a.residual[0], b.residual[0]);
        if fa == 0.0 || fb == 0.0 || fa.signum() == fb.signum() {
            continue;
        }
        let (ga, gb) = (grid[i], grid[i + 1]);
        let located = match brent(prob, ga, fa, gb, fb, max_refine, true) {
            BrentEnd::Converged(c, slope) => Some((c.p[0], slope)),
            BrentEnd::Stopped(x, slope) => Some((x, slope)),
            BrentEnd::Failed => None,
        };
        let polished =
            located.and_then(|(x, slope)| polish(prob, x, Some(slope), (ga, gb), max_refine));
        if let Some(c) = polished {
            out.push(c);
            continue;
        }
        // fall back on full shots over the grid bracket
        let (sa, sb) = (prob.shoot(&[ga]), prob.shoot(&[gb]));
        if let Some(c) = full_bracket(prob, (ga, &sa), (gb, &sb), max_refine) {
            out.push(c);
        }
    }
    out
}

/// The sweep's refinement when every grid shot is a full one.
fn refine_full(
    prob: &mut dyn ShootingProblem,
    grid: &[f64],
    shots: &[Shot],
    max_refine: usize,
) -> Vec<Candidate> {
    let mut out = Vec::new();
    for (p, s) in grid.iter().zip(shots) {
        if s.reached && prob.converged(s) {
            out.push(Candidate {
                p: vec![*p],
                shot: s.clone(),
            });
        }
    }
    for i in 0..grid.len() - 1 {
        if let Some(c) = full_bracket(
            prob,
            (grid[i], &shots[i]),
            (grid[i + 1], &shots[i + 1]),
            max_refine,
        ) {
            out.push(c);
        }
    }
    out
}

/// Brent's method with full shots on a bracket of two full shots, if they bracket a
/// sign change (and neither is an exact zero, which the grid reports itself).
fn full_bracket(
    prob: &mut dyn ShootingProblem,
    (ga, a): (f64, &Shot),
    (gb, b): (f64, &Shot),
    max_refine: usize,
) -> Option<Candidate> {
    if !(a.reached && b.reached) {
        return None;
    }
    let (fa, fb) = (a.residual[0], b.residual[0]);
    if fa == 0.0 || fb == 0.0 || fa.signum() == fb.signum() {
        return None;
    }
    brent_full(prob, ga, fa, gb, fb, max_refine)
}

/// Full shots from a coarse root `x0`: secant steps inside `[lo, hi]` (the first with
/// the coarse `slope`, or a forward difference without one); once the residual has
/// changed sign the steps stay inside the bracket (false position, Illinois, when a
/// secant step leaves it). `None` when a shot fails, the residual stops shrinking
/// before a bracket is found, or the iterations run out.
fn polish(
    prob: &mut dyn ShootingProblem,
    x0: f64,
    slope: Option<f64>,
    (lo, hi): (f64, f64),
    max_refine: usize,
) -> Option<Candidate> {
    let (lo, hi) = (lo.min(hi), lo.max(hi));
    let s0 = prob.shoot(&[x0]);
    if !s0.reached {
        return None;
    }
    if prob.converged(&s0) {
        return Some(Candidate {
            p: vec![x0],
            shot: s0,
        });
    }
    let (mut x0, mut f0) = (x0, s0.residual[0]);
    let slope = match slope {
        Some(k) if k.is_finite() && k != 0.0 => k,
        _ => {
            let h = 1e-7 * (hi - lo).max(1e-9);
            let xh = if x0 + h <= hi { x0 + h } else { x0 - h };
            let sh = prob.shoot(&[xh]);
            if !sh.reached {
                return None;
            }
            if prob.converged(&sh) {
                return Some(Candidate {
                    p: vec![xh],
                    shot: sh,
                });
            }
            (sh.residual[0] - f0) / (xh - x0)
        }
    };
    let mut x1 = (x0 - f0 / slope).clamp(lo, hi);
    // (x, f) of the bracket's ends once the sign has changed, and the Illinois side
    let mut bracket: Option<[(f64, f64); 2]> = None;
    let mut side = 0i8;
    for _ in 0..max_refine {
        if !x1.is_finite() || x1 == x0 {
            return None;
        }
        let s1 = prob.shoot(&[x1]);
        if !s1.reached {
            return None;
        }
        if prob.converged(&s1) {
            return Some(Candidate {
                p: vec![x1],
                shot: s1,
            });
        }
        let f1 = s1.residual[0];
        match &mut bracket {
            None if f1.signum() != f0.signum() => {
                bracket = Some([(x0, f0), (x1, f1)]);
            }
            None if !(f1.abs() < f0.abs()) => return None,
            None => {}
            Some(br) => {
                // replace the end of the same sign; halve the other's residual when the
                // same end moves twice (Illinois)
                let k = usize::from(br[1].1.signum() == f1.signum());
                br[k] = (x1, f1);
                let s = if k == 1 { 1 } else { -1 };
                if side == s {
                    br[1 - k].1 *= 0.5;
                }
                side = s;
            }
        }
        let mut x2 = x1 - f1 * (x1 - x0) / (f1 - f0);
        if let Some([(xa, fa), (xb, fb)]) = bracket {
            let inside = x2 > xa.min(xb) && x2 < xa.max(xb);
            if !inside {
                x2 = (xa * fb - xb * fa) / (fb - fa);
            }
            if !(x2 > xa.min(xb) && x2 < xa.max(xb)) {
                x2 = 0.5 * (xa + xb);
            }
        }
        (x0, f0) = (x1, f1);
        x1 = x2.clamp(lo, hi);
    }
    None
}

/// How Brent's method ended.
enum BrentEnd {
    /// A shot met the problem's tolerance; with the residual's slope against the
    /// previous best estimate.
    Converged(Candidate, f64),
    /// The iterations ran out or the bracket shrank to nothing: the best estimate and the
    /// slope across the last bracket (a coarse residual may jump where its step pattern
    /// changes, so it need not converge).
    Stopped(f64, f64),
    /// A shot did not reach its terminal condition.
    Failed,
}

/// Brent's root finder on the residual of a one-unknown problem, from a bracket, with
/// full shots or (`coarse`) the problem's coarse ones; a coarse search also stops once
/// the bracket is 10⁻⁴ of its initial width (the coarse root is only a start).
fn brent(
    prob: &mut dyn ShootingProblem,
    mut a: f64,
    mut fa: f64,
    mut b: f64,
    mut fb: f64,
    max_iter: usize,
    coarse: bool,
) -> BrentEnd {
    let width = if coarse { 1e-5 * (b - a).abs() } else { 0.0 };
    if fa.abs() < fb.abs() {
        std::mem::swap(&mut a, &mut b);
        std::mem::swap(&mut fa, &mut fb);
    }
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut mflag = true;
    for _ in 0..max_iter {
        let mut s = if fa != fc && fb != fc {
            a * fb * fc / ((fa - fb) * (fa - fc))
                + b * fa * fc / ((fb - fa) * (fb - fc))
                + c * fa * fb / ((fc - fa) * (fc - fb))
        } else {
            b - fb * (b - a) / (fb - fa)
        };
        let q = (3.0 * a + b) / 4.0;
        let cond1 = !((s > q.min(b)) && (s < q.max(b)));
        let cond2 = mflag && (s - b).abs() >= (b - c).abs() / 2.0;
        let cond3 = !mflag && (s - b).abs() >= (c - d).abs() / 2.0;
        if cond1 || cond2 || cond3 {
            s = 0.5 * (a + b);
            mflag = true;
        } else {
            mflag = false;
        }
        let shot = if coarse {
            prob.shoot_coarse(&[s]).unwrap_or_else(|| prob.shoot(&[s]))
        } else {
            prob.shoot(&[s])
        };
        if !shot.reached {
            return BrentEnd::Failed;
        }
        let fs = shot.residual[0];
        if prob.converged(&shot) {
            let slope = (fs - fb) / (s - b);
            return BrentEnd::Converged(Candidate { p: vec![s], shot }, slope);
        }
        d = c;
        c = b;
        fc = fb;
        if fa.signum() == fs.signum() {
            a = s;
            fa = fs;
        } else {
            b = s;
            fb = fs;
        }
        if fa.abs() < fb.abs() {
            std::mem::swap(&mut a, &mut b);
            std::mem::swap(&mut fa, &mut fb);
        }
        if (b - a).abs() < (1e-15 * (1.0 + b.abs())).max(width) {
            break;
        }
    }
    BrentEnd::Stopped(b, (fb - fa) / (b - a))
}

/// [`brent`] with full shots: the converged candidate, if any.
fn brent_full(
    prob: &mut dyn ShootingProblem,
    a: f64,
    fa: f64,
    b: f64,
    fb: f64,
    max_iter: usize,
) -> Option<Candidate> {
    match brent(prob, a, fa, b, fb, max_iter, false) {
        BrentEnd::Converged(c, _) => Some(c),
        _ => None,
    }
}

/// Settings of the genetic algorithm (report section 4.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaParams {
    /// Chromosomes per generation (report: 48).
    pub population: usize,
    /// Chromosomes kept after the tournament (report: 24).
    pub keep: usize,
    /// Decimal digits of each gene's magnitude (report: five decimal places); each
    /// gene also has one sign digit.
    pub digits: usize,
    /// Largest number of generations.
    pub generations: usize,
    /// Stop after this many generations without a better best fitness.
    pub stall_generations: usize,
    /// Seed of the random generator (ChaCha8), for reproducible searches.
    pub seed: u64,
}

impl Default for GaParams {
    fn default() -> Self {
        GaParams {
            population: 48,
            keep: 24,
            digits: 5,
            generations: 40,
            stall_generations: 10,
            seed: 1,
        }
    }
}

/// One chromosome: per gene a sign digit then `digits` magnitude digits.
#[derive(Clone, Debug, PartialEq)]
struct Chromosome {
    digits: Vec<u8>,
    fitness: f64,
    shot: Option<Shot>,
}

fn decode(ch: &[u8], bounds: &[(f64, f64)], digits: usize) -> Vec<f64> {
    bounds
        .iter()
        .enumerate()
        .map(|(g, &(lo, hi))| {
            let seg = &ch[g * (digits + 1)..(g + 1) * (digits + 1)];
            let sign = if seg[0] < 5 { 1.0 } else { -1.0 };
            // magnitude 0.d1d2…dD scaled so that all nines reach the bound
            let mut frac = 0.0;
            let mut scale = 0.1;
            for &d in &seg[1..] {
                frac += f64::from(d) * scale;
                scale *= 0.1;
            }
            let frac = frac / (1.0 - scale * 10.0);
            let mid = 0.5 * (lo + hi);
            let half = 0.5 * (hi - lo);
            (mid + sign * frac.min(1.0) * half).clamp(lo, hi)
        })
        .collect()
}

/// Ranks by the report's tournament: two random members of the pool meet, the costlier
/// takes the last free place of the ranking and leaves the pool, the other goes back.
fn tournament(pop: &mut Vec<Chromosome>, rng: &mut ChaCha8Rng) {
    let n = pop.len();
    let mut pool: Vec<usize> = (0..n).collect();
    let mut ranking = vec![0usize; n];
    let mut place = n;
    while pool.len() > 1 {
        let i = rng.random_range(0..pool.len());
        let mut j = rng.random_range(0..pool.len() - 1);
        if j >= i {
            j += 1;
        }
        let (a, b) = (pool[i], pool[j]);
        let loser_slot = if pop[a].fitness > pop[b].fitness {
            i
        } else {
            j
        };
        place -= 1;
        ranking[place] = pool[loser_slot];
        pool.swap_remove(loser_slot);
    }
    if let Some(&w) = pool.first() {
        ranking[0] = w;
    }
    let old = std::mem::take(pop);
    let mut slots: Vec<Option<Chromosome>> = old.into_iter().map(Some).collect();
    for r in ranking {
        if let Some(c) = slots[r].take() {
            pop.push(c);
        }
    }
}

/// The digits of a chromosome whose decoding is closest to `p` (inverse of `decode`).
fn encode(p: &[f64], bounds: &[(f64, f64)], digits: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(bounds.len() * (digits + 1));
    let full = 1.0 - 0.1f64.powi(i32::try_from(digits).unwrap_or(i32::MAX));
    for (x, &(lo, hi)) in p.iter().zip(bounds) {
        let mid = 0.5 * (lo + hi);
        let half = 0.5 * (hi - lo);
        let r = if half > 0.0 { (x - mid) / half } else { 0.0 };
        out.push(if r < 0.0 { 5 } else { 0 });
        let mut frac = (r.abs().min(1.0) * full).clamp(0.0, full);
        for _ in 0..digits {
            frac *= 10.0;
            let d = (frac.floor() as u8).min(9);
            out.push(d);
            frac -= f64::from(d);
        }
    }
    out
}

/// Runs the genetic algorithm and returns the final population, best first by the
/// tournament (each with its unknowns, fitness and shot). Also returns the generations run.
pub fn genetic(prob: &mut dyn ShootingProblem, ga: &GaParams) -> (Vec<Candidate>, usize) {
    genetic_seeded(prob, ga, &[])
}

/// [`genetic`] with some members of the first population set to given unknowns (an
/// analytic guess), the rest random.
pub fn genetic_seeded(
    prob: &mut dyn ShootingProblem,
    ga: &GaParams,
    seeds: &[Vec<f64>],
) -> (Vec<Candidate>, usize) {
    let bounds = prob.bounds().to_vec();
    let genes = bounds.len();
    let len = genes * (ga.digits + 1);
    let pop_n = ga.population.max(2);
    let keep = ga.keep.clamp(1, pop_n);
    let mut rng = ChaCha8Rng::seed_from_u64(ga.seed);
    let eval = |digits: Vec<u8>, prob: &mut dyn ShootingProblem| {
        let p = decode(&digits, &bounds, ga.digits);
        let shot = prob.shoot(&p);
        Chromosome {
            digits,
            fitness: if shot.fitness.is_finite() {
                shot.fitness
            } else {
                f64::MAX
            },
            shot: Some(shot),
        }
    };
    let mut pop: Vec<Chromosome> = (0..pop_n)
        .map(|i| {
            let d: Vec<u8> = (0..len).map(|_| rng.random_range(0..10u8)).collect();
            match seeds.get(i) {
                Some(p) if p.len() == genes => eval(encode(p, &bounds, ga.digits), prob),
                _ => eval(d, prob),
            }
        })
        .collect();
    let mut best = f64::MAX;
    let mut stall = 0;
    let mut gens = 0;
    for _ in 0..ga.generations {
        gens += 1;
        tournament(&mut pop, &mut rng);
        pop.truncate(keep);
        if pop
            .first()
            .and_then(|c| c.shot.as_ref())
            .is_some_and(|s| prob.good_enough(s))
        {
            break;
        }
        let b = pop.iter().map(|c| c.fitness).fold(f64::MAX, f64::min);
        if b < best * (1.0 - 1e-9) {
            best = b;
            stall = 0;
        } else {
            stall += 1;
            if stall >= ga.stall_generations {
                break;
            }
        }
        let mut children = Vec::with_capacity(pop_n - keep);
        let mut i = 0;
        while children.len() < pop_n - keep {
            let pa = &pop[i % keep].digits;
            let pb = &pop[(i + 1) % keep].digits;
            let mut ca = pa.clone();
            let mut cb = pb.clone();
            for g in 0..genes {
                if rng.random_bool(0.5) {
                    let r = g * (ga.digits + 1)..(g + 1) * (ga.digits + 1);
                    ca[r.clone()].copy_from_slice(&pb[r.clone()]);
                    cb[r.clone()].copy_from_slice(&pa[r]);
                }
            }
            for c in [&mut ca, &mut cb] {
                let m = rng.random_range(0..=len.div_ceil(3));
                for _ in 0..m {
                    let k = rng.random_range(0..len);
                    c[k] = rng.random_range(0..10u8);
                }
            }
            children.push(ca);
            if children.len() < pop_n - keep {
                children.push(cb);
            }
            i += 2;
        }
        for c in children {
            pop.push(eval(c, prob));
        }
    }
    tournament(&mut pop, &mut rng);
    let out = pop
        .into_iter()
        .filter_map(|c| {
            let shot = c.shot?;
            Some(Candidate {
                p: decode(&c.digits, &bounds, ga.digits),
                shot,
            })
        })
        .collect();
    (out, gens)
}

/// Levenberg-Marquardt on the terminal residual from `p0`, with a forward-difference
/// Jacobian. Returns the converged candidate, if any.
pub fn refine_lm(prob: &mut dyn ShootingProblem, p0: &[f64], max_iter: usize) -> Option<Candidate> {
    refine_lm_stalling(prob, p0, max_iter, None)
}

/// [`refine_lm`] that gives up early on a slow start: with `stall = Some(k)`, once the
/// squared residual norm has not dropped to a quarter over the last `k` iterations (the
/// residual not halved), the candidate is dropped. For the later candidates of a
/// search that already has an extremal: a hopeless refinement otherwise takes every
/// iteration.
pub fn refine_lm_stalling(
    prob: &mut dyn ShootingProblem,
    p0: &[f64],
    max_iter: usize,
    stall: Option<usize>,
) -> Option<Candidate> {
    let bounds = prob.bounds().to_vec();
    let n = bounds.len();
    let mut p = p0.to_vec();
    let mut shot = prob.shoot(&p);
    if !shot.reached {
        return None;
    }
    let norm = |s: &Shot| s.residual.iter().map(|r| r * r).sum::<f64>();
    let mut mu = 1e-3;
    let mut history: Vec<f64> = Vec::new();
    for it in 0..max_iter {
        if prob.converged(&shot) {
            return Some(Candidate { p, shot });
        }
        history.push(norm(&shot));
        if let Some(k) = stall
            && it >= k
            && history[it] > 0.25 * history[it - k]
        {
            return None;
        }
        let m = shot.residual.len();
        let jac = fd_jacobian(prob, &p, &shot, &bounds)?;
        let mut improved = false;
        for _ in 0..8 {
            let Some(delta) = damped_step(&jac, &shot.residual, n, m, mu) else {
                mu *= 10.0;
                continue;
            };
            let q: Vec<f64> = p
                .iter()
                .zip(&delta)
                .zip(&bounds)
                .map(|((x, d), (lo, hi))| (x + d).clamp(*lo, *hi))
                .collect();
            let s = prob.shoot(&q);
            if s.reached && norm(&s) < norm(&shot) {
                p = q;
                shot = s;
                mu = (mu / 3.0).max(1e-12);
                improved = true;
                break;
            }
            mu *= 4.0;
        }
        if !improved {
            break;
        }
    }
    prob.converged(&shot).then_some(Candidate { p, shot })
}

/// Forward-difference Jacobian (m × n, row-major) of the residual at `p`, whose shot is
/// `shot`; each step is 1e-7 of the unknown's range, taken backwards at the upper bound.
/// `None` if a perturbed shot does not reach its goal.
fn fd_jacobian(
    prob: &mut dyn ShootingProblem,
    p: &[f64],
    shot: &Shot,
    bounds: &[(f64, f64)],
) -> Option<Vec<f64>> {
    let (n, m) = (p.len(), shot.residual.len());
    let mut jac = vec![0.0; m * n];
    for j in 0..n {
        let (lo, hi) = bounds[j];
        let h = 1e-7 * (hi - lo).max(1e-9);
        let mut q = p.to_vec();
        q[j] = if q[j] + h <= hi { q[j] + h } else { q[j] - h };
        let dq = q[j] - p[j];
        let s = prob.shoot(&q);
        if !s.reached {
            return None;
        }
        for i in 0..m {
            jac[i * n + j] = (s.residual[i] - shot.residual[i]) / dq;
        }
    }
    Some(jac)
}

/// The Levenberg-Marquardt step: solves (JᵀJ + μ diag(JᵀJ)) Δ = −Jᵀ r for the m × n
/// row-major Jacobian `jac` and residual `r`; `None` if the system is singular.
fn damped_step(jac: &[f64], r: &[f64], n: usize, m: usize, mu: f64) -> Option<Vec<f64>> {
    let mut a = vec![0.0; n * n];
    let mut g = vec![0.0; n];
    for row in 0..n {
        for c in 0..n {
            a[row * n + c] = (0..m).map(|i| jac[i * n + row] * jac[i * n + c]).sum();
        }
        g[row] = -(0..m).map(|i| jac[i * n + row] * r[i]).sum::<f64>();
    }
    for row in 0..n {
        a[row * n + row] *= 1.0 + mu;
        a[row * n + row] += 1e-300;
    }
    solve_dense(a, g, n)
}

/// Gaussian elimination with partial pivoting on a small dense system.
pub(crate) fn solve_dense(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    for col in 0..n {
        let piv =
            (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[piv * n + col].abs() < 1e-300 || !a[piv * n + col].is_finite() {
            return None;
        }
        if piv != col {
            for k in 0..n {
                a.swap(piv * n + k, col * n + k);
            }
            b.swap(piv, col);
        }
        // the pivot row's last non-zero: the systems of multiple shooting are banded, and
        // skipping exact zeros (rows with nothing to eliminate, columns past the band)
        // changes no value
        let last = (col..n)
            .rev()
            .find(|&k| a[col * n + k] != 0.0)
            .unwrap_or(col);
        for r in col + 1..n {
            let arc = a[r * n + col];
            if arc == 0.0 {
                continue;
            }
            let f = arc / a[col * n + col];
            for k in col..=last {
                a[r * n + k] -= f * a[col * n + k];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r * n + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * n + r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Cholesky factorisation and solve of a symmetric positive definite band system in
/// place: `a` holds the lower band row by row, left-aligned: entry (i, j),
/// i − bw < j ≤ i, at `a[i·bw + j + bw − 1 − i]` (the diagonal last, the slots left of
/// column 0 zero); `b` becomes the solution. O(n·bw²): the normal equations of multiple
/// shooting are banded. `false` when a pivot is not positive (the caller damps more).
pub(crate) fn solve_spd_band(a: &mut [f64], b: &mut [f64], n: usize, bw: usize) -> bool {
    let at = |i: usize, j: usize| i * bw + j + bw - 1 - i;
    // Σ x_k y_k with four partial sums (the loop is the factorisation's whole cost)
    let dot = |x: &[f64], y: &[f64]| {
        let mut acc = [0.0; 4];
        let (xc, yc) = (x.chunks_exact(4), y.chunks_exact(4));
        let tail: f64 = xc
            .remainder()
            .iter()
            .zip(yc.remainder())
            .map(|(p, q)| p * q)
            .sum();
        for (p, q) in xc.zip(yc) {
            for k in 0..4 {
                acc[k] += p[k] * q[k];
            }
        }
        (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
    };
    for i in 0..n {
        let j0 = (i + 1).saturating_sub(bw);
        for j in j0..=i {
            // columns k0..j of rows i and j (row j's band starts at or before row i's)
            let len = j - j0;
            let (ri, rj) = (at(i, j0), at(j, j0));
            let s = a[at(i, j)] - dot(&a[ri..ri + len], &a[rj..rj + len]);
            if j < i {
                a[at(i, j)] = s / a[at(j, j)];
            } else {
                if !(s > 0.0 && s.is_finite()) {
                    return false;
                }
                a[at(i, i)] = s.sqrt();
            }
        }
    }
    // L y = b, then Lᵀ x = y
    for i in 0..n {
        let j0 = (i + 1).saturating_sub(bw);
        let r = at(i, j0);
        let s = dot(&a[r..r + i - j0], &b[j0..i]);
        b[i] = (b[i] - s) / a[at(i, i)];
    }
    for i in (0..n).rev() {
        b[i] /= a[at(i, i)];
        let xi = b[i];
        let j0 = (i + 1).saturating_sub(bw);
        let r = at(i, j0);
        for (bk, l) in b[j0..i].iter_mut().zip(&a[r..r + i - j0]) {
            *bk -= l * xi;
        }
    }
    b.iter().all(|v| v.is_finite())
}

/// Levenberg-Marquardt from `p0` with Broyden's update of the Jacobian between
/// forward-difference ones: a step costs one shot instead of one per unknown plus one.
/// The damping follows the gain ratio ρ = actual / predicted reduction (Nielsen's
/// update): any reduction is accepted, μ shrinks for ρ near 1 and grows for small ρ.
/// A fresh Jacobian is taken after a rejected or a poor (ρ < ¼) step on an updated one;
/// the damping grows (μ·ν, ν doubling) only when a fresh Jacobian's step is rejected.
/// At most `max_jacobians` fresh Jacobians and `max_steps` trial steps; each step's
/// component j at most `max_step` times the span of unknown j's bounds (a box trust
/// region for a guess known to be close; `f64::INFINITY`: none). Returns the converged
/// candidate, if any.
pub fn refine_lm_broyden(
    prob: &mut dyn ShootingProblem,
    p0: &[f64],
    max_jacobians: usize,
    max_steps: usize,
    max_step: f64,
) -> Option<Candidate> {
    let bounds = prob.bounds().to_vec();
    let n = bounds.len();
    let mut p = p0.to_vec();
    let mut shot = prob.shoot(&p);
    if !shot.reached {
        return None;
    }
    let m = shot.residual.len();
    let norm = |s: &Shot| s.residual.iter().map(|r| r * r).sum::<f64>();
    let mut mu = 1e-3;
    let mut nu = 2.0;
    let mut jac: Option<Vec<f64>> = None;
    let mut fresh = false;
    let mut jacobians = 0;
    for _ in 0..max_steps {
        if prob.converged(&shot) {
            return Some(Candidate { p, shot });
        }
        let jm = match jac.as_mut() {
            Some(j) => j,
            None => {
                if jacobians >= max_jacobians {
                    break;
                }
                jacobians += 1;
                let j = fd_jacobian(prob, &p, &shot, &bounds)?;
                fresh = true;
                jac.insert(j)
            }
        };
        let Some(delta) = damped_step(jm, &shot.residual, n, m, mu) else {
            mu *= 10.0;
            continue;
        };
        let q: Vec<f64> = p
            .iter()
            .zip(&delta)
            .zip(&bounds)
            .map(|((x, d), (lo, hi))| {
                let m = max_step * (hi - lo);
                (x + d.clamp(-m, m)).clamp(*lo, *hi)
            })
            .collect();
        let dp: Vec<f64> = q.iter().zip(&p).map(|(a, b)| a - b).collect();
        let d2: f64 = dp.iter().map(|x| x * x).sum();
        // the linear model's prediction for the (bounded) step
        let n0 = norm(&shot);
        let lin: f64 = (0..m)
            .map(|i| {
                let row = &jm[i * n..(i + 1) * n];
                let jd: f64 = row.iter().zip(&dp).map(|(a, b)| a * b).sum();
                (shot.residual[i] + jd).powi(2)
            })
            .sum();
        let s = prob.shoot(&q);
        let rho = if s.reached {
            (n0 - norm(&s)) / (n0 - lin).max(1e-300)
        } else {
            -1.0
        };
        if s.reached && d2 > 0.0 {
            // Broyden: J += (Δr − J Δp) Δpᵀ / |Δp|², from accepted and rejected steps
            for i in 0..m {
                let row = &mut jm[i * n..(i + 1) * n];
                let jd: f64 = row.iter().zip(&dp).map(|(a, b)| a * b).sum();
                let c = (s.residual[i] - shot.residual[i] - jd) / d2;
                for (x, d) in row.iter_mut().zip(&dp) {
                    *x += c * d;
                }
            }
        }
        if rho > 1e-4 {
            p = q;
            shot = s;
            mu = (mu * (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0)).max(1e-12);
            nu = 2.0;
            if !fresh && rho < 0.25 {
                jac = None;
            }
            fresh = false;
        } else if fresh {
            mu *= nu;
            nu *= 2.0;
        } else {
            jac = None;
        }
    }
    prob.converged(&shot).then_some(Candidate { p, shot })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A steep residual with two roots, and (optionally) a coarse version whose roots
    /// are offset and which jumps near the first: the sweep must return the full roots.
    struct Toy {
        bounds: Vec<(f64, f64)>,
        coarse: bool,
        full_shots: usize,
    }

    fn res(x: f64) -> f64 {
        (40.0 * (x - 0.3)).tanh() * (40.0 * (x + 0.5)).tanh()
    }

    fn shot(r: f64) -> Shot {
        Shot {
            reached: true,
            residual: vec![r],
            cost: 0.0,
            fitness: 0.0,
        }
    }

    impl ShootingProblem for Toy {
        fn bounds(&self) -> &[(f64, f64)] {
            &self.bounds
        }
        fn shoot(&mut self, p: &[f64]) -> Shot {
            self.full_shots += 1;
            shot(res(p[0]))
        }
        fn converged(&self, s: &Shot) -> bool {
            s.residual[0].abs() < 1e-10
        }
        fn shoot_coarse(&mut self, p: &[f64]) -> Option<Shot> {
            let x = p[0] + 2e-3;
            let jump = if x > 0.3 { 0.01 } else { 0.0 };
            self.coarse.then(|| shot(res(x) + jump))
        }
    }

    #[test]
    fn sweep_finds_the_full_roots_with_and_without_coarse_shots() {
        for coarse in [false, true] {
            let mut t = Toy {
                bounds: vec![(-1.0, 1.0)],
                coarse,
                full_shots: 0,
            };
            let mut roots: Vec<f64> = sweep_1d(&mut t, 35, 40).iter().map(|c| c.p[0]).collect();
            roots.sort_by(f64::total_cmp);
            assert_eq!(roots.len(), 2, "coarse {coarse}: {roots:?}");
            assert!((roots[0] + 0.5).abs() < 1e-9 && (roots[1] - 0.3).abs() < 1e-9);
            if coarse {
                assert!(t.full_shots < 20, "{} full shots", t.full_shots);
            }
        }
    }

    /// The band Cholesky solves what Gaussian elimination solves, on a banded SPD
    /// system shaped like the multiple-shooting normal equations.
    #[test]
    fn band_cholesky_matches_dense_elimination() {
        let (n, bw) = (23, 5);
        let mut dense = vec![0.0; n * n];
        // A = BᵀB + I with B banded (half bandwidth bw − 1 after the product)
        let bb = |i: usize, j: usize| {
            if j <= i && i - j < 3 {
                ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0
            } else {
                0.0
            }
        };
        for i in 0..n {
            for j in 0..n {
                let mut s = if i == j { 1.0 } else { 0.0 };
                for k in 0..n {
                    s += bb(k, i) * bb(k, j);
                }
                dense[i * n + j] = s;
            }
        }
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut band = vec![0.0; n * bw];
        for i in 0..n {
            for j in (i + 1).saturating_sub(bw)..=i {
                band[i * bw + j + bw - 1 - i] = dense[i * n + j];
            }
        }
        let mut x = rhs.clone();
        assert!(solve_spd_band(&mut band, &mut x, n, bw));
        let y = solve_dense(dense, rhs, n).expect("regular");
        for (a, b) in x.iter().zip(&y) {
            assert!((a - b).abs() < 1e-12 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }
}
