//! Levenberg-Marquardt refinement of the terminal residual: with forward-difference
//! Jacobians, and with Broyden's update between them.

use crate::linalg::solve_dense;
use crate::search::shot::{Candidate, ShootingProblem, Shot};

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
