//! Multiple shooting for one 3-D vehicle (constant or varying speed), seeded by the
//! pseudo-3-D local-tangent-plane extremal.
//!
//! The 3-D altitude subsystem is a saddle of the Hamiltonian flow: a deviation from the
//! clearance grows like exp(r t), r = V·√(2W/C) (W in penalty units, `planner/docs/3d.md`),
//! so for terrain-following weights a single shot from t = 0 amplifies an error in γ0 by
//! e^{rt_f} ≈ 10⁹ and no search over (ψ0, γ0) finds the valley. Cutting [0, t_f] into
//! segments no longer than 2/r bounds the growth per segment to e²: the unknowns are the
//! initial conditions of the first segment (the same ψ0, γ0, λV0 as single shooting) and
//! the state and costates at the start of every other segment; the residuals are the
//! jumps between segments and the terminal conditions; Levenberg-Marquardt solves them
//! with a Jacobian built segment by segment (each column integrates one segment only).
//! The seed puts every segment on the LTP path at the clearance, with the costates
//! λ = −(C/V)·(unit 3-D velocity), which H = 0 and the optimality conditions give.

use crate::extended::problem::{ExtendedProblem, ExtendedSearch, Layout, MAX_VEHICLES};
use crate::extended::run::{JointRun, RunEnd, Segment};
use crate::formulation::{CostParams, Formulation};
use crate::linalg::solve_spd_band;
use crate::shoot::Problem;
use crate::solve::{SearchParams, solve};
use crate::trajectory::Trajectory;
use crate::vehicle::{self, Coupling, IJ, Model, NV};
use crate::world::Target;

/// The state indices a segment start carries for a model.
fn carried(model: &Model) -> &'static [usize] {
    match model {
        Model::ThreeDVarying(_) => &[0, 1, 2, 3, 4, 5, 6, 7],
        _ => &[0, 1, 2, 3, 4, 5],
    }
}

/// Step factor of the Jacobian's runs (see `solve_3d_single`).
const COARSE_JACOBIAN: f64 = 2.5;

/// A converged (or last) multiple-shooting solution.
pub(crate) struct MsResult {
    /// Unknowns of the first segment, in the single-shooting layout.
    pub(crate) first: Vec<f64>,
    /// The whole run, segments joined (nodes recorded).
    pub(crate) run: JointRun,
    /// Whether every residual met its tolerance.
    pub(crate) converged: bool,
    /// Segment integrations done (in units of whole shots, rounded up).
    pub(crate) shots: usize,
    /// The pseudo-3-D seed's final time, s.
    pub(crate) seed_tf_s: f64,
}

struct Ms<'p, 'a> {
    p: &'p ExtendedProblem<'a>,
    /// The problem the Jacobian's columns are integrated on (coarser steps).
    pj: ExtendedProblem<'a>,
    lay: Layout,
    times: Vec<f64>,
    k0: usize,
    idx: &'static [usize],
    scale: [f64; NV],
    len: f64,
    h_scale: f64,
    segment_runs: usize,
    coarse_jac: bool,
}

impl Ms<'_, '_> {
    fn segments(&self) -> usize {
        self.times.len()
    }

    fn n_unknowns(&self) -> usize {
        self.k0 + self.idx.len() * (self.segments() - 1)
    }

    /// Start of segment m from the unknowns.
    fn start(&self, u: &[f64], m: usize) -> Option<Segment> {
        let v = &self.p.vehicles[0];
        let mut ys = [[0.0; NV]; MAX_VEHICLES];
        if m == 0 {
            let (inis, _) = self.p.decode(&self.lay, &u[..self.k0]);
            let fl = self.p.fields(v.start_north_m, v.start_east_m);
            ys[0] = vehicle::initial_state(
                &v.model,
                &self.p.env(),
                &fl,
                v.airspeed_mps,
                (v.start_north_m, v.start_east_m),
                &inis[0],
                &Coupling::default(),
            )?;
        } else {
            let o = self.k0 + (m - 1) * self.idx.len();
            for (k, &i) in self.idx.iter().enumerate() {
                ys[0][i] = u[o + k];
            }
        }
        let mut flying = [false; MAX_VEHICLES];
        flying[0] = true;
        Some(Segment {
            t0: self.times[m],
            ys,
            flying,
            goal: [0; MAX_VEHICLES],
            rho0: [0.0; MAX_VEHICLES],
        })
    }

    fn run_segment(&mut self, u: &[f64], m: usize, record: bool) -> Option<JointRun> {
        self.run_segment_with(u, m, record, false)
    }

    fn run_segment_with(
        &mut self,
        u: &[f64],
        m: usize,
        record: bool,
        coarse: bool,
    ) -> Option<JointRun> {
        let seg = self.start(u, m)?;
        let stop = self.times.get(m + 1).copied();
        self.segment_runs += 1;
        let jr = JointRun {
            end: RunEnd::Arrived,
            vehicles: Vec::new(),
            min_separation_m: f64::INFINITY,
            steps: 0,
            final_states: Vec::new(),
            final_flying: Vec::new(),
            t_end_s: 0.0,
        };
        let p = if coarse { &self.pj } else { self.p };
        let r = p.run_from(&seg, &[Vec::new()], stop, record, self.p.empty_runs(), jr);
        let want = if stop.is_some() {
            RunEnd::SegmentEnd
        } else {
            RunEnd::Arrived
        };
        (r.end == want).then_some(r)
    }

    /// Continuity residuals of segment m's end against segment m+1's start (or the
    /// terminal residuals for the last segment).
    fn seg_residual(&self, u: &[f64], m: usize, r: &JointRun) -> Vec<f64> {
        let v = &self.p.vehicles[0];
        if m + 1 < self.segments() {
            let o = self.k0 + m * self.idx.len();
            let y = &r.final_states[0];
            self.idx
                .iter()
                .enumerate()
                .map(|(k, &i)| (y[i] - u[o + k]) / self.scale[i])
                .collect()
        } else {
            let vr = &r.vehicles[0];
            let mut out = vec![vr.signed_miss_m / self.len, vr.arrival_h / self.h_scale];
            let c = vehicle::terminal_residual_count(&v.model);
            out.extend_from_slice(&vr.terminal[..c]);
            out
        }
    }

    fn residual(&mut self, u: &[f64]) -> Option<(Vec<f64>, Vec<JointRun>)> {
        let mut res = Vec::new();
        let mut runs = Vec::new();
        for m in 0..self.segments() {
            let r = self.run_segment(u, m, false)?;
            res.extend(self.seg_residual(u, m, &r));
            runs.push(r);
        }
        Some((res, runs))
    }

    fn jacobian(&mut self, u: &[f64], base_full: &[f64], nres: usize) -> Option<Vec<f64>> {
        let n = self.n_unknowns();
        let coarse = self.coarse_jac;
        let base_c;
        let base = if coarse {
            let mut b = Vec::with_capacity(nres);
            for m in 0..self.segments() {
                let r = self.run_segment_with(u, m, false, true)?;
                b.extend(self.seg_residual(u, m, &r));
            }
            base_c = b;
            &base_c[..]
        } else {
            base_full
        };
        let mut jac = vec![0.0; nres * n];
        let w = self.idx.len();
        for m in 0..self.segments() {
            let (c0, c1) = if m == 0 {
                (0, self.k0)
            } else {
                (self.k0 + (m - 1) * w, self.k0 + m * w)
            };
            let row0 = m * w;
            let rows = if m + 1 < self.segments() {
                w
            } else {
                nres - row0
            };
            for j in c0..c1 {
                let step = if m == 0 {
                    1e-7
                } else {
                    1e-7 * self.scale[self.idx[j - c0]]
                };
                let mut q = u.to_vec();
                q[j] += step;
                let r = self.run_segment_with(&q, m, false, coarse)?;
                let res = self.seg_residual(&q, m, &r);
                for k in 0..rows {
                    jac[(row0 + k) * n + j] = (res[k] - base[row0 + k]) / step;
                }
                // the previous segment's continuity residual: −(start)/scale
                if m > 0 {
                    let k = j - c0;
                    let rprev = (m - 1) * w + k;
                    jac[rprev * n + j] = -1.0 / self.scale[self.idx[k]];
                }
            }
        }
        Some(jac)
    }
}

/// Solves one 3-D vehicle by multiple shooting; `None` when the problem is not a single
/// 3-D vehicle or the pseudo-3-D seed fails.
pub(crate) fn solve_3d_single(p: &ExtendedProblem, sp: &ExtendedSearch) -> Option<MsResult> {
    let [v] = p.vehicles else { return None };
    if !v.model.is_3d() {
        return None;
    }
    // seed: the core's LTP extremal at the same K over the same world
    let core = Problem {
        formulation: Formulation::LocalTangentPlane,
        terrain: p.terrain,
        threats: p.threats,
        wind: p.wind,
        cost: CostParams {
            k: p.k,
            airspeed_mps: v.airspeed_mps,
            penalty_per_m: p.penalty_per_m,
        },
        start_north_m: v.start_north_m,
        start_east_m: v.start_east_m,
        target: Target::fixed(v.target_north_m, v.target_east_m),
        clearance_m: p.clearance_m,
        integration: p.integration,
    };
    let seed = solve(&core, &SearchParams::default()).ok()?;
    let best = seed.best.as_ref()?;
    let tr: &Trajectory = &best.trajectory;
    let tf = best.tf_s;
    let env = p.env();
    let fl0 = p.fields(v.start_north_m, v.start_east_m);
    let c0 = (1.0 - env.k + env.k * env.penalty_per_m * fl0.g)
        .abs()
        .max(1e-6);
    let pm = env.penalty_per_m;
    let r = v.airspeed_mps * pm * (2.0 * env.altitude_weight_w / c0).sqrt();
    let dt_seg = if r > 0.0 { (2.0 / r).min(1.0) } else { 1.0 };
    let m = ((tf / dt_seg).ceil() as usize).clamp(2, 64);
    let times: Vec<f64> = (0..m).map(|k| tf * k as f64 / m as f64).collect();
    let lay = p.layout(sp);
    let k0 = lay.bounds.len();
    let idx = carried(&v.model);
    let len = lay.len[0];
    let lam_s = c0 / v.airspeed_mps;
    let mut scale = [len; NV];
    for &i in idx {
        scale[i] = match (v.model, i) {
            (_, 0..=2) => len,
            (Model::ThreeDVarying(_), 3) => v.airspeed_mps,
            (Model::ThreeDVarying(_), 7) => lam_s * lay.time_scale[0],
            _ => lam_s,
        };
    }
    // the Jacobian's columns on coarser steps (2.5 times the far step and the heading
    // change per step: two RK4 steps per segment here), differenced against a coarse
    // base run; the residuals and the Broyden updates stay on full steps
    let mut pj = *p;
    pj.integration.dt_far_s *= COARSE_JACOBIAN;
    pj.integration.max_heading_step_rad *= COARSE_JACOBIAN;
    let mut ms = Ms {
        p,
        pj,
        coarse_jac: true,
        h_scale: lay.h_scale[0],
        lay,
        times,
        k0,
        idx,
        scale,
        len,
        segment_runs: 0,
    };
    // the guess
    let s0 = tr.eval(0.0)?;
    let hspeed = s0.north_rate_mps.hypot(s0.east_rate_mps);
    let mut u = vec![0.0; ms.n_unknowns()];
    u[0] = best.heading0_rad - ms.lay.bearing[0];
    u[1] = s0.altitude_rate_mps.atan2(hspeed);
    // λV ≈ ∂J/∂V: a speed surplus is kept (drag time constant ≫ t_f) and saves
    // about (t_f − t)·C/V: η = −1 at the start
    let eta0 = -1.0;
    if k0 > 2 {
        u[2] = eta0;
    }
    for mm in 1..m {
        let t = ms.times[mm];
        let s = tr.eval(t)?;
        let sp3 =
            (s.north_rate_mps.powi(2) + s.east_rate_mps.powi(2) + s.altitude_rate_mps.powi(2))
                .sqrt();
        let e = [
            s.north_rate_mps / sp3,
            s.east_rate_mps / sp3,
            s.altitude_rate_mps / sp3,
        ];
        let fl = p.fields(s.north_m, s.east_m);
        let c = 1.0 - env.k + env.k * pm * fl.g;
        let lam = c / v.airspeed_mps;
        let mut y = [0.0; NV];
        y[0] = s.north_m;
        y[1] = s.east_m;
        y[2] = s.altitude_m;
        match v.model {
            Model::ThreeDVarying(af) => {
                let vv = v.airspeed_mps;
                let ch = e[0].hypot(e[1]).max(1e-9);
                let (sg, cg) = (e[2], ch);
                let lv = eta0 * c0 * ms.lay.time_scale[0] / vv * (1.0 - t / tf);
                let sig = c / (vv * cg);
                let (_, db) = af.drag_coefficients();
                let cc = 2.0 * db * lv / (af.mass_kg * vv * vv);
                // H_γ = 0 at the seed's slope: V σ sγ + (V λz − g λV) cγ + c sγ cγ = 0
                let lz = (af.gravity_mps2 * lv * cg - vv * sig * sg - cc * sg * cg) / (vv * cg);
                y[3] = vv;
                y[4] = -sig * e[0] / ch;
                y[5] = -sig * e[1] / ch;
                y[6] = lz;
                y[7] = lv;
            }
            _ => {
                y[3] = -lam * e[0];
                y[4] = -lam * e[1];
                y[5] = -lam * e[2];
            }
        }
        let o = k0 + (mm - 1) * idx.len();
        for (k, &i) in idx.iter().enumerate() {
            u[o + k] = y[i];
        }
    }
    // Levenberg-Marquardt
    let norm = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
    let (mut res, _) = ms.residual(&u)?;
    let n = u.len();
    let conv = |res: &[f64], ms: &Ms| {
        let ncont = (ms.segments() - 1) * ms.idx.len();
        let cont_ok = res[..ncont]
            .iter()
            .all(|x| x.abs() <= sp.residual_tolerance);
        let miss_ok = (res[ncont] * ms.len).abs() <= sp.miss_tolerance_m;
        let term_ok = res[ncont + 1..]
            .iter()
            .all(|x| x.abs() <= sp.residual_tolerance);
        cont_ok && miss_ok && term_ok
    };
    let mut converged = conv(&res, &ms);
    // Levenberg-Marquardt with Schubert (sparse Broyden) updates of the Jacobian between
    // finite-difference ones: a fresh Jacobian costs a run per unknown (more than a
    // hundred segment runs, on coarse steps), a residual one run per segment. The damping
    // follows the gain ratio ρ = actual / predicted reduction (Nielsen): a step is
    // accepted when it reduces the residual at all, μ shrinks when ρ is near 1 and grows
    // when it is small, so a curved valley is walked with short steps on the same
    // Jacobian instead of a fresh one per step. A fresh Jacobian is taken when an updated
    // one gives a rejected or a poor step (ρ < ¼). The normal equations are banded
    // (segments couple only their neighbours): a band Cholesky solves them.
    let full_limit = sp.refine_iterations.max(20);
    let mut fulls = 0;
    let mut jac: Option<Vec<f64>> = None;
    let mut pattern: Vec<bool> = Vec::new();
    let mut span: Vec<(usize, usize)> = Vec::new();
    let mut band: Vec<f64> = Vec::new();
    let mut bw = 1;
    let mut fresh = false;
    let mut mu = 1e-3;
    let mut nu = 2.0;
    for _ in 0..4 * full_limit {
        if converged {
            break;
        }
        let nres = res.len();
        if jac.is_none() {
            if fulls >= full_limit {
                break;
            }
            fulls += 1;
            jac = ms.jacobian(&u, &res, nres);
            if let Some(j) = &jac {
                pattern = j.iter().map(|x| *x != 0.0).collect();
                span = (0..nres)
                    .map(|i| {
                        let pat = &pattern[i * n..(i + 1) * n];
                        let lo = pat.iter().position(|&x| x).unwrap_or(0);
                        let hi = pat.iter().rposition(|&x| x).map_or(0, |k| k + 1);
                        (lo, hi)
                    })
                    .collect();
                bw = span
                    .iter()
                    .map(|(lo, hi)| hi.saturating_sub(*lo))
                    .max()
                    .unwrap_or(1)
                    .max(1);
            }
            fresh = true;
        }
        let Some(jm) = jac.as_mut() else {
            break;
        };
        // JᵀJ (its lower band) and −Jᵀr over each row's non-zero span
        band.clear();
        band.resize(n * bw, 0.0);
        let mut d = vec![0.0; n];
        for i in 0..nres {
            let (lo, hi) = span[i];
            let row = &jm[i * n..(i + 1) * n];
            for rr in lo..hi {
                let x = row[rr];
                if x == 0.0 {
                    continue;
                }
                d[rr] -= x * res[i];
                for cc in lo..=rr {
                    band[rr * bw + cc + bw - 1 - rr] += x * row[cc];
                }
            }
        }
        for rr in 0..n {
            let k = rr * bw + bw - 1;
            band[k] = band[k] * (1.0 + mu) + 1e-300;
        }
        if !solve_spd_band(&mut band, &mut d, n, bw) {
            mu *= nu;
            nu *= 2.0;
            continue;
        }
        let q: Vec<f64> = u.iter().zip(&d).map(|(x, y)| x + y).collect();
        // predicted reduction of the linear model
        let mut lin = 0.0;
        for i in 0..nres {
            let (lo, hi) = span[i];
            let row = &jm[i * n..(i + 1) * n];
            let jd: f64 = (lo..hi).map(|k| row[k] * d[k]).sum();
            lin += (res[i] + jd).powi(2);
        }
        let n0 = norm(&res);
        let pred = n0 - lin;
        let rq = ms.residual(&q).map(|(r, _)| r);
        let rho = rq
            .as_ref()
            .map_or(-1.0, |r| (n0 - norm(r)) / pred.max(1e-300));
        let Some(rq) = rq.filter(|_| rho > 1e-4) else {
            if fresh {
                mu *= nu;
                nu *= 2.0;
            } else {
                jac = None;
            }
            continue;
        };
        // Schubert's sparse Broyden update, row by row on the fresh Jacobian's pattern
        // (which keeps the system banded): J_i += (Δr_i − J_i Δu) Δu_iᵀ / |Δu_i|², Δu_i
        // the step restricted to row i's non-zeros
        for i in 0..nres {
            let (lo, hi) = span[i];
            let row = &mut jm[i * n..(i + 1) * n];
            let pat = &pattern[i * n..(i + 1) * n];
            let mut jd = 0.0;
            let mut d2 = 0.0;
            for k in lo..hi {
                if pat[k] {
                    jd += row[k] * d[k];
                    d2 += d[k] * d[k];
                }
            }
            if d2 > 0.0 {
                let c = (rq[i] - res[i] - jd) / d2;
                for k in lo..hi {
                    if pat[k] {
                        row[k] += c * d[k];
                    }
                }
            }
        }
        mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
        mu = mu.max(1e-12);
        nu = 2.0;
        if !fresh && rho < 0.25 {
            jac = None;
        }
        fresh = false;
        u = q;
        res = rq;
        converged = conv(&res, &ms);
    }
    // the whole run, segments joined
    let mut joined: Option<JointRun> = None;
    let mut cost = 0.0;
    for mm in 0..ms.segments() {
        // every segment starts with J = 0: the cost is the sum
        let r = ms.run_segment(&u, mm, true)?;
        let vr = &r.vehicles[0];
        let seg_cost = r.final_states[0][IJ];
        cost += seg_cost;
        match &mut joined {
            None => joined = Some(r),
            Some(j) => {
                let prev = &mut j.vehicles[0];
                let mut nodes = vr.nodes.clone();
                if let (Some(a), Some(b)) = (prev.nodes.last(), nodes.first())
                    && (b.t_s - a.t_s).abs() < 1e-12
                {
                    nodes.remove(0);
                }
                prev.nodes.extend(nodes);
                prev.arrived = vr.arrived;
                prev.tf_s = vr.tf_s;
                prev.miss_m = vr.miss_m;
                prev.signed_miss_m = vr.signed_miss_m;
                prev.arrival_h = vr.arrival_h;
                prev.terminal = vr.terminal;
                prev.max_turn_rate_rps = prev.max_turn_rate_rps.max(vr.max_turn_rate_rps);
                prev.min_clearance_m = prev.min_clearance_m.min(vr.min_clearance_m);
                prev.min_legendre = prev.min_legendre.min(vr.min_legendre);
                j.end = r.end;
                j.steps += r.steps;
                j.final_states = r.final_states.clone();
                j.t_end_s = r.t_end_s;
            }
        }
    }
    let mut run = joined?;
    run.vehicles[0].cost = cost;
    let shots = ms.segment_runs.div_ceil(ms.segments());
    Some(MsResult {
        first: u[..k0].to_vec(),
        run,
        converged,
        shots: shots + seed.diagnostics.shots,
        seed_tf_s: tf,
    })
}
