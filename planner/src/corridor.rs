//! Multiple shooting of the pseudo-3-D extremal along the global stage's corridor, where
//! single shooting is too sensitive to converge: the static problem (H ≡ 0) and the
//! moving one (a moving threat or target: H carried and free).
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
//!
//! With a moving threat or target H is not constant (Ḣ = K g_t) and H0 is unknown:
//! every node then carries (x, y, ψ, H), the unknowns at the start are (ψ0, H0), and the
//! last segment must end at the target's position at T with H(T) = H_f, its terminal
//! value (0 for a fixed target): 4M − 1 unknowns and residuals.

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
            steps_per_s: 25.0,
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

/// A converged multiple-shooting solution of a moving problem: its initial heading,
/// initial Hamiltonian and final time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MovingCorridorExtremal {
    /// Initial heading, rad from north toward east.
    pub heading0_rad: f64,
    /// Initial Hamiltonian H0.
    pub h0: f64,
    /// Final time, s.
    pub tf_s: f64,
    /// The largest scaled residual at the end (jumps, terminal miss and H(t_f) − H_f).
    pub residual: f64,
}

/// (x, y, ψ internal, H) integrated over `tau` seconds from t0, RK4 in `n` steps; with
/// `carry_h` false H stays 0 (the static problem).
fn segment(
    problem: &Problem,
    t0: f64,
    y0: [f64; 4],
    tau: f64,
    n: usize,
    carry_h: bool,
) -> [f64; 4] {
    let rate = |t: f64, y: &[f64; 4]| -> [f64; 4] {
        let fl = problem.fields(y[0], y[1], t);
        let h = if carry_h { y[3] } else { 0.0 };
        let r = formulation::rates(problem.formulation, &problem.cost, &fl, y[2], h, [0.0; 2]);
        let hd = if carry_h { r.h_dot } else { 0.0 };
        [r.north_dot, r.east_dot, r.psi_dot, hd]
    };
    let h = tau / n as f64;
    let mut y = y0;
    let mut t = t0;
    let add = |y: &[f64; 4], a: f64, k: &[f64; 4]| {
        [
            y[0] + a * k[0],
            y[1] + a * k[1],
            y[2] + a * k[2],
            y[3] + a * k[3],
        ]
    };
    for _ in 0..n {
        let k1 = rate(t, &y);
        let k2 = rate(t + 0.5 * h, &add(&y, 0.5 * h, &k1));
        let k3 = rate(t + 0.5 * h, &add(&y, 0.5 * h, &k2));
        let k4 = rate(t + h, &add(&y, h, &k3));
        for i in 0..4 {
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
    let (psi0, _, tf_s, residual) = multiple_shooting(problem, corridor, cs, None)?;
    Some(CorridorExtremal {
        heading0_rad: problem.formulation.heading_from_internal(psi0),
        tf_s,
        residual,
    })
}

/// Multiple shooting along `corridor` (start first, its end last) for a moving problem
/// (a moving threat or target): every node also carries H, whose rate is K g_t; the
/// end is the target's position at the final time, where H must equal its terminal
/// value H_f (0 for a fixed target). The nodes' H is seeded by integrating K g_t back
/// from H_f along the corridor flown at V. `None` if it does not converge.
#[must_use]
pub fn shoot_along_moving(
    problem: &Problem,
    corridor: &[(f64, f64)],
    cs: &CorridorShooting,
) -> Option<MovingCorridorExtremal> {
    // H seeded along the corridor first; where that fails (a fast threat makes the
    // corridor's K g_t far from the extremal's), H constant at H_f
    let (psi0, h0, tf_s, residual) = multiple_shooting(problem, corridor, cs, Some(HSeed::Carried))
        .or_else(|| multiple_shooting(problem, corridor, cs, Some(HSeed::Constant)))?;
    Some(MovingCorridorExtremal {
        heading0_rad: problem.formulation.heading_from_internal(psi0),
        h0,
        tf_s,
        residual,
    })
}

/// The static problem's Jacobian segments are integrated on this many times fewer steps
/// than the residual's (it only steers the steps; the residual decides convergence).
/// The moving problem keeps full steps and a fresh Jacobian per step: its detours
/// around a threat converged less often with either.
const JACOBIAN_STEP_RATIO: usize = 2;
/// A step of the static problem that leaves at most this fraction of the squared
/// residual norm keeps the Jacobian for the next one.
const CHORD_RATIO: f64 = 0.1;

/// How the nodes' H is seeded in [`shoot_along_moving`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum HSeed {
    /// H_f at the end, K g_t integrated back along the corridor, kept where
    /// A4 − H ≥ A4 / 4 (Legendre-Clebsch with a margin).
    Carried,
    /// H_f everywhere.
    Constant,
}

/// Iterations without the residual norm halving after which a moving problem's
/// multiple shooting gives up (it has settled on a minimum of the norm that is not a root).
const MOVING_STALL_ITERATIONS: usize = 6;

/// The multiple shooting of [`shoot_along`] (`h_seed` `None`: nodes (x, y, ψ), H ≡ 0)
/// and [`shoot_along_moving`] (nodes (x, y, ψ, H), H seeded as `h_seed` says). Returns
/// (ψ0 internal, H0, T, largest residual).
#[allow(clippy::too_many_lines)]
fn multiple_shooting(
    problem: &Problem,
    corridor: &[(f64, f64)],
    cs: &CorridorShooting,
    h_seed: Option<HSeed>,
) -> Option<(f64, f64, f64, f64)> {
    let carry_h = h_seed.is_some();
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
    // states per node, unknowns at the start (ψ0, and H0 when carried)
    let ns = if carry_h { 4 } else { 3 };
    let n0 = ns - 2;
    // unknowns: [ψ0, (H0), (x, y, ψ, (H))_1 .. _{m−1}, T]
    let nu = n0 + ns * (m - 1) + 1;
    let off = |k: usize| n0 + ns * (k - 1);
    let h_scale = problem
        .cost
        .a4(problem
            .fields(problem.start_north_m, problem.start_east_m, 0.0)
            .g)
        .abs()
        .max(1e-6);
    let final_h = |y: &[f64; 4], t: f64| -> f64 {
        let fl = problem.fields(y[0], y[1], t);
        formulation::final_hamiltonian(
            form,
            &problem.cost,
            &fl,
            y[2],
            problem.target.speed_mps,
            problem.target.heading_rad,
        )
    };
    let mut p = vec![0.0; nu];
    p[0] = form.internal_from_heading(nodes[0].2);
    for k in 1..m {
        let (x, y, h) = nodes[k];
        p[off(k)] = x;
        p[off(k) + 1] = y;
        p[off(k) + 2] = form.internal_from_heading(h);
    }
    p[nu - 1] = t_guess;
    if carry_h {
        // H back from H_f: H_k = H_{k+1} − ∫ K g_t dt over the corridor flown at V
        let dt = t_guess / m as f64;
        let hdot = |k: usize| {
            let (x, y, _) = nodes[k];
            problem.cost.kg() * problem.fields(x, y, k as f64 * dt).gt
        };
        let (xe, ye, he) = nodes[m];
        let hf = final_h(&[xe, ye, form.internal_from_heading(he), 0.0], t_guess);
        let mut hk = hf;
        let mut hs = vec![hf; m + 1];
        if h_seed == Some(HSeed::Carried) {
            for k in (0..m).rev() {
                hk -= 0.5 * (hdot(k) + hdot(k + 1)) * dt;
                let (x, y, _) = nodes[k];
                let a4 = problem.cost.a4(problem.fields(x, y, k as f64 * dt).g);
                hs[k] = hk.min(0.75 * a4);
            }
        }
        p[1] = hs[0];
        for k in 1..m {
            p[off(k) + 3] = hs[k];
        }
    }
    let len_scale = length.max(1e-9);
    let steps = |tau: f64| ((tau * cs.steps_per_s).ceil() as usize).max(2);
    let start = [problem.start_north_m, problem.start_east_m];
    let node_state = |p: &[f64], k: usize| -> [f64; 4] {
        if k == 0 {
            [start[0], start[1], p[0], if carry_h { p[1] } else { 0.0 }]
        } else {
            let o = off(k);
            [
                p[o],
                p[o + 1],
                p[o + 2],
                if carry_h { p[o + 3] } else { 0.0 },
            ]
        }
    };
    // rows of segment k's residual: the jumps, or at the last the miss (and H's)
    let nrow = |k: usize| if k + 1 < m { ns } else { ns - 1 };
    // residual of segment k, scaled, on full steps or (the Jacobian's) half as many
    let seg_res_with = |p: &[f64], k: usize, coarse: bool| -> [f64; 4] {
        let tf = p[nu - 1];
        let tau = tf / m as f64;
        let n = if coarse && !carry_h {
            steps(tau).div_ceil(JACOBIAN_STEP_RATIO).max(2)
        } else {
            steps(tau)
        };
        let y1 = segment(problem, k as f64 * tau, node_state(p, k), tau, n, carry_h);
        if k + 1 < m {
            let nx = node_state(p, k + 1);
            let dpsi = y1[2] - nx[2];
            // the heading jump modulo 2π
            let dpsi = dpsi - std::f64::consts::TAU * (dpsi / std::f64::consts::TAU).round();
            [
                (y1[0] - nx[0]) / len_scale,
                (y1[1] - nx[1]) / len_scale,
                dpsi,
                if carry_h {
                    (y1[3] - nx[3]) / h_scale
                } else {
                    0.0
                },
            ]
        } else if carry_h {
            let (tn, te) = problem.target.position(tf);
            [
                (y1[0] - tn) / len_scale,
                (y1[1] - te) / len_scale,
                (y1[3] - final_h(&y1, tf)) / h_scale,
                0.0,
            ]
        } else {
            [
                (y1[0] - problem.target.north_m) / len_scale,
                (y1[1] - problem.target.east_m) / len_scale,
                0.0,
                0.0,
            ]
        }
    };
    let seg_res = |p: &[f64], k: usize| seg_res_with(p, k, false);
    let seg_coarse = |p: &[f64], k: usize| seg_res_with(p, k, true);
    let rows = ns * m - 1;
    let residual = |p: &[f64]| -> Option<Vec<f64>> {
        let mut r = Vec::with_capacity(rows);
        for k in 0..m {
            let s = seg_res(p, k);
            r.extend_from_slice(&s[..nrow(k)]);
        }
        r.iter().all(|v| v.is_finite()).then_some(r)
    };
    // forward-difference step of each state of a node: x, y by the length, ψ, H by H's scale
    let step_of = |i: usize| match i {
        0 | 1 => 1e-7 * len_scale,
        2 => 1e-7,
        _ => 1e-7 * h_scale,
    };
    let norm2 = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let mut r = residual(&p)?;
    let mut f = norm2(&r);
    let mut mu = 1e-3;
    let tol = 1e-8;
    let mut history: Vec<f64> = Vec::new();
    let row0 = |k: usize| ns * k;
    // the Jacobian and JᵀJ, kept across steps that reduce the norm well (chord steps)
    let mut cached: Option<(Vec<f64>, Vec<f64>)> = None;
    for it in 0..cs.iterations {
        if f.sqrt() < tol {
            break;
        }
        history.push(f);
        if carry_h
            && it >= MOVING_STALL_ITERATIONS
            && f > 0.25 * history[it - MOVING_STALL_ITERATIONS]
        {
            break;
        }
        let fresh = cached.is_none();
        if fresh {
            // Jacobian, rows × nu, segment by segment, on the coarser steps
            let mut jac = vec![0.0; rows * nu];
            for k in 0..m {
                let base = seg_coarse(&p, k);
                let nr = nrow(k);
                // (column, step) of the unknowns of node k
                let cols: Vec<(usize, f64)> = if k == 0 {
                    (0..n0).map(|i| (i, step_of(i + 2))).collect()
                } else {
                    (0..ns).map(|i| (off(k) + i, step_of(i))).collect()
                };
                for &(c, hstep) in &cols {
                    let mut q = p.clone();
                    q[c] += hstep;
                    let s = seg_coarse(&q, k);
                    for i in 0..nr {
                        jac[(row0(k) + i) * nu + c] = (s[i] - base[i]) / hstep;
                    }
                }
                // the next node enters segment k's residual with −1 (x, y, H scaled, ψ)
                if k + 1 < m {
                    let o = off(k + 1);
                    jac[row0(k) * nu + o] = -1.0 / len_scale;
                    jac[(row0(k) + 1) * nu + o + 1] = -1.0 / len_scale;
                    jac[(row0(k) + 2) * nu + o + 2] = -1.0;
                    if carry_h {
                        jac[(row0(k) + 3) * nu + o + 3] = -1.0 / h_scale;
                    }
                }
                // T
                let ht = 1e-7 * p[nu - 1].max(1e-3);
                let mut q = p.clone();
                q[nu - 1] += ht;
                let s = seg_coarse(&q, k);
                for i in 0..nr {
                    jac[(row0(k) + i) * nu + nu - 1] = (s[i] - base[i]) / ht;
                }
            }
            let mut a = vec![0.0; nu * nu];
            for i in 0..rows {
                let row = &jac[i * nu..(i + 1) * nu];
                for (c1, &j1) in row.iter().enumerate() {
                    if j1 == 0.0 {
                        continue;
                    }
                    for (c2, &j2) in row.iter().enumerate() {
                        a[c1 * nu + c2] += j1 * j2;
                    }
                }
            }
            cached = Some((jac, a));
        }
        let Some((jac, a)) = cached.as_ref() else {
            break;
        };
        // (JᵀJ + μ diag) Δ = −Jᵀ r, retried with more damping until the norm drops
        let mut g = vec![0.0; nu];
        for i in 0..rows {
            for (c1, &j1) in jac[i * nu..(i + 1) * nu].iter().enumerate() {
                if j1 != 0.0 {
                    g[c1] -= j1 * r[i];
                }
            }
        }
        let mu_before = mu;
        let mut accepted = None;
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
                    accepted = Some(fq / f);
                    p = q;
                    r = rq;
                    f = fq;
                    mu = (mu * 0.3).max(1e-12);
                    break;
                }
            }
            mu *= 10.0;
        }
        match accepted {
            // a good reduction keeps the Jacobian for the next step
            Some(ratio) if ratio <= CHORD_RATIO && !carry_h => {}
            Some(_) => cached = None,
            None if fresh => break,
            // a kept Jacobian that gives no step: a fresh one, from the same damping
            None => {
                cached = None;
                mu = mu_before;
            }
        }
    }
    let worst = r.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let h0 = if carry_h { p[1] } else { 0.0 };
    (f.sqrt() < 1e-6).then_some((p[0], h0, p[nu - 1], worst))
}
