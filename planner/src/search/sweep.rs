//! The sweep over one unknown: a grid of shots, Brent's method on every sign change of
//! the residual, and the polish of coarse roots with full shots.

use crate::search::shot::{Candidate, ShootingProblem, Shot};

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
}
