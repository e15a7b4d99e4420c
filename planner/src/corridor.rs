//! Multiple shooting of the pseudo-3-D extremal along the global stage's corridor, for
//! the static problem (H ≡ 0) where single shooting is too sensitive to converge.
//!
//! A detour around a field of hills can start more than 90° away from the target and
//! turn through 180°: the miss then changes by millions of feet per radian of initial
//! heading, and a sweep or a Newton step from the grid's heading lands on runs that
//! never come back. Cutting [0, t_f] into M segments of equal duration τ = T/M bounds
//! that growth per segment. The unknowns are ψ0, the state (x, y, ψ) at the start of
//! every other segment, and T; the residuals are the jumps between segments and the
//! position at T minus the target (3M − 1 of each). The seed puts the nodes on the
//! corridor at equal arc lengths with its tangent as the heading, and T its length over
//! V; Levenberg-Marquardt solves them with a forward-difference Jacobian built segment
//! by segment. The ψ0 found is then polished by the caller's single shooting, which
//! checks every necessary condition along the whole run.

use crate::formulation;
use crate::linalg::solve_dense;
use crate::shoot::Problem;

/// Settings of the corridor's multiple shooting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorridorShooting {
    /// Longest segment, s.
    pub max_segment_s: f64,
    /// Fewest and most segments.
    pub segments: (usize, usize),
    /// RK4 steps per second of flight.
    pub steps_per_s: f64,
    /// Levenberg-Marquardt iterations.
    pub iterations: usize,
}

impl Default for CorridorShooting {
    fn default() -> Self {
        CorridorShooting {
            max_segment_s: 0.5,
            segments: (4, 40),
            steps_per_s: 40.0,
            iterations: 30,
        }
    }
}

/// A converged multiple-shooting solution: its initial heading and final time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorridorExtremal {
    /// Initial heading, rad from north toward east.
    pub heading0_rad: f64,
    /// Final time, s.
    pub tf_s: f64,
    /// The largest residual at the end (jumps and terminal miss), m or rad.
    pub residual: f64,
}

/// (x, y, ψ internal) integrated over `tau` seconds with H = 0, RK4 in `n` steps.
fn segment(problem: &Problem, t0: f64, y0: [f64; 3], tau: f64, n: usize) -> [f64; 3] {
    let rate = |t: f64, y: &[f64; 3]| -> [f64; 3] {
        let fl = problem.fields(y[0], y[1], t);
        let r = formulation::rates(problem.formulation, &problem.cost, &fl, y[2], 0.0, [0.0; 2]);
        [r.north_dot, r.east_dot, r.psi_dot]
    };
    let h = tau / n as f64;
    let mut y = y0;
    let mut t = t0;
    let add =
        |y: &[f64; 3], a: f64, k: &[f64; 3]| [y[0] + a * k[0], y[1] + a * k[1], y[2] + a * k[2]];
    for _ in 0..n {
        let k1 = rate(t, &y);
        let k2 = rate(t + 0.5 * h, &add(&y, 0.5 * h, &k1));
        let k3 = rate(t + 0.5 * h, &add(&y, 0.5 * h, &k2));
        let k4 = rate(t + h, &add(&y, h, &k3));
        for i in 0..3 {
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        t += h;
    }
    y
}

/// Points at equal arc lengths along a polyline, with the tangent heading (rad from
/// north toward east) at each; `m + 1` of them, the first the polyline's start.
fn resample(points: &[(f64, f64)], m: usize) -> (Vec<(f64, f64, f64)>, f64) {
    let mut cum = vec![0.0];
    for w in points.windows(2) {
        let d = (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
        cum.push(cum.last().copied().unwrap_or(0.0) + d);
    }
    let total = cum.last().copied().unwrap_or(0.0);
    let mut out = Vec::with_capacity(m + 1);
    let mut seg = 0;
    for k in 0..=m {
        let s = total * k as f64 / m as f64;
        while seg + 2 < cum.len() && cum[seg + 1] < s {
            seg += 1;
        }
        let (a, b) = (points[seg], points[(seg + 1).min(points.len() - 1)]);
        let l = (cum[seg + 1] - cum[seg]).max(1e-12);
        let f = ((s - cum[seg]) / l).clamp(0.0, 1.0);
        // the tangent over a short stretch around s (the corridor is a polyline)
        let (lo, hi) = ((s - 0.02 * total).max(0.0), (s + 0.02 * total).min(total));
        let at = |s: f64| {
            let i = cum.partition_point(|c| *c < s).clamp(1, cum.len() - 1);
            let (p, q) = (points[i - 1], points[i]);
            let l = (cum[i] - cum[i - 1]).max(1e-12);
            let f = ((s - cum[i - 1]) / l).clamp(0.0, 1.0);
            (p.0 + f * (q.0 - p.0), p.1 + f * (q.1 - p.1))
        };
        let (p, q) = (at(lo), at(hi));
        out.push((
            a.0 + f * (b.0 - a.0),
            a.1 + f * (b.1 - a.1),
            (q.1 - p.1).atan2(q.0 - p.0),
        ));
    }
    (out, total)
}

/// Multiple shooting along `corridor` (start first, target last) for a static problem
/// (no moving threat, fixed target). `None` if it does not converge.
#[must_use]
pub fn shoot_along(
    problem: &Problem,
    corridor: &[(f64, f64)],
    cs: &CorridorShooting,
) -> Option<CorridorExtremal> {
    if corridor.len() < 2 {
        return None;
    }
    let v = problem.cost.airspeed_mps;
    let length: f64 = corridor
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .sum();
    let t_guess = length / v;
    let m = ((t_guess / cs.max_segment_s).ceil() as usize).clamp(cs.segments.0, cs.segments.1);
    let (nodes, _) = resample(corridor, m);
    let form = problem.formulation;
    // unknowns: [ψ0, (x, y, ψ)_1 .. (x, y, ψ)_{m−1}, T]
    let nu = 3 * m - 1;
    let mut p = vec![0.0; nu];
    p[0] = form.internal_from_heading(nodes[0].2);
    for k in 1..m {
        let (x, y, h) = nodes[k];
        p[3 * k - 2] = x;
        p[3 * k - 1] = y;
        p[3 * k] = form.internal_from_heading(h);
    }
    p[nu - 1] = t_guess;
    let len_scale = length.max(1e-9);
    let steps = |tau: f64| ((tau * cs.steps_per_s).ceil() as usize).max(2);
    let start = [problem.start_north_m, problem.start_east_m];
    let target = [problem.target.north_m, problem.target.east_m];
    let node_state = |p: &[f64], k: usize| -> [f64; 3] {
        if k == 0 {
            [start[0], start[1], p[0]]
        } else {
            [p[3 * k - 2], p[3 * k - 1], p[3 * k]]
        }
    };
    // residual of segment k (3 rows, the last segment 2), scaled
    let seg_res = |p: &[f64], k: usize| -> [f64; 3] {
        let tau = p[nu - 1] / m as f64;
        let y1 = segment(problem, k as f64 * tau, node_state(p, k), tau, steps(tau));
        if k + 1 < m {
            let nx = node_state(p, k + 1);
            let dpsi = y1[2] - nx[2];
            // the heading jump modulo 2π
            let dpsi = dpsi - std::f64::consts::TAU * (dpsi / std::f64::consts::TAU).round();
            [
                (y1[0] - nx[0]) / len_scale,
                (y1[1] - nx[1]) / len_scale,
                dpsi,
            ]
        } else {
            [
                (y1[0] - target[0]) / len_scale,
                (y1[1] - target[1]) / len_scale,
                0.0,
            ]
        }
    };
    let rows = 3 * m - 1;
    let residual = |p: &[f64]| -> Option<Vec<f64>> {
        let mut r = Vec::with_capacity(rows);
        for k in 0..m {
            let s = seg_res(p, k);
            let n = if k + 1 < m { 3 } else { 2 };
            r.extend_from_slice(&s[..n]);
        }
        r.iter().all(|v| v.is_finite()).then_some(r)
    };
    let norm2 = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let mut r = residual(&p)?;
    let mut f = norm2(&r);
    let mut mu = 1e-3;
    let tol = 1e-9;
    for _ in 0..cs.iterations {
        if f.sqrt() < tol {
            break;
        }
        // Jacobian, rows × nu, segment by segment
        let mut jac = vec![0.0; rows * nu];
        let row0 = |k: usize| 3 * k;
        for k in 0..m {
            let base = seg_res(&p, k);
            let nrow = if k + 1 < m { 3 } else { 2 };
            let cols: Vec<usize> = if k == 0 {
                vec![0]
            } else {
                vec![3 * k - 2, 3 * k - 1, 3 * k]
            };
            for &c in &cols {
                let hstep = if c == 0 || (c % 3 == 0) {
                    1e-7
                } else {
                    1e-7 * len_scale
                };
                let mut q = p.clone();
                q[c] += hstep;
                let s = seg_res(&q, k);
                for i in 0..nrow {
                    jac[(row0(k) + i) * nu + c] = (s[i] - base[i]) / hstep;
                }
            }
            // the next node enters segment k's residual with −1 (x, y scaled, ψ)
            if k + 1 < m {
                jac[row0(k) * nu + 3 * (k + 1) - 2] = -1.0 / len_scale;
                jac[(row0(k) + 1) * nu + 3 * (k + 1) - 1] = -1.0 / len_scale;
                jac[(row0(k) + 2) * nu + 3 * (k + 1)] = -1.0;
            }
            // T
            let ht = 1e-7 * p[nu - 1].max(1e-3);
            let mut q = p.clone();
            q[nu - 1] += ht;
            let s = seg_res(&q, k);
            for i in 0..nrow {
                jac[(row0(k) + i) * nu + nu - 1] = (s[i] - base[i]) / ht;
            }
        }
        // (JᵀJ + μ diag) Δ = −Jᵀ r, retried with more damping until the norm drops
        let mut a = vec![0.0; nu * nu];
        let mut g = vec![0.0; nu];
        for i in 0..rows {
            let row = &jac[i * nu..(i + 1) * nu];
            for (c1, &j1) in row.iter().enumerate() {
                if j1 == 0.0 {
                    continue;
                }
                g[c1] -= j1 * r[i];
                for (c2, &j2) in row.iter().enumerate() {
                    a[c1 * nu + c2] += j1 * j2;
                }
            }
        }
        let mut accepted = false;
        for _ in 0..8 {
            let mut am = a.clone();
            for c in 0..nu {
                am[c * nu + c] *= 1.0 + mu;
                am[c * nu + c] += 1e-300;
            }
            let Some(d) = solve_dense(am, g.clone(), nu) else {
                mu *= 10.0;
                continue;
            };
            let q: Vec<f64> = p.iter().zip(&d).map(|(a, b)| a + b).collect();
            if !(q[nu - 1] > 0.0) {
                mu *= 10.0;
                continue;
            }
            if let Some(rq) = residual(&q) {
                let fq = norm2(&rq);
                if fq < f {
                    p = q;
                    r = rq;
                    f = fq;
                    mu = (mu * 0.3).max(1e-12);
                    accepted = true;
                    break;
                }
            }
            mu *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    let worst = r.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    (f.sqrt() < 1e-6).then(|| CorridorExtremal {
        heading0_rad: form.heading_from_internal(p[0]),
        tf_s: p[nu - 1],
        residual: worst,
    })
}
