//! One shot: integrate an extremal from its initial conditions to the closest approach to
//! the target, checking the necessary conditions at every step (report section 4.1).
//!
//! The state is (x, y, ψ, H, λx, λy, J). λ is also integrated from λ̇ = −H_x as a
//! check on the algebraic costates; J is the running cost. RK4 with the report's
//! variable step (coarse far from the target, fine near it). The terminal point is the
//! closest approach to the (possibly moving) target, located between steps by a root
//! of the range rate on the cubic Hermite interpolant of the step, not at a step boundary.

use crate::formulation::{self, CostParams, Fields, Formulation, Rates};
use crate::terrain::Terrain;
use crate::world::{Target, Threat, Wind, WindSample, threats_sample};

/// Integration settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntegrationParams {
    /// RK4 step far from the target, s (report: 0.1 s).
    pub dt_far_s: f64,
    /// RK4 step near the target, s (report: 0.01 s).
    pub dt_near_s: f64,
    /// Distance to the target under which the fine step is used, m. `None`: one and
    /// a half coarse steps of flight, 1.5·V·dt_far (the terminal point is located on
    /// the Hermite interpolant, so the fine step only needs to cover the last step).
    pub near_distance_m: Option<f64>,
    /// Longest run, s; a run that reaches it ends without meeting the target.
    pub tf_max_s: f64,
    /// Largest heading change per step, rad: in tight turns the step shrinks to
    /// `max_heading_step_rad / |ψ̇|` (an improvement on the report's two fixed steps,
    /// which under-resolve turns of several rad/s).
    pub max_heading_step_rad: f64,
    /// Smallest step the turn limit may choose, s.
    pub dt_min_s: f64,
}

impl Default for IntegrationParams {
    fn default() -> Self {
        IntegrationParams {
            dt_far_s: 0.1,
            dt_near_s: 0.01,
            near_distance_m: None,
            tf_max_s: 600.0,
            max_heading_step_rad: 0.05,
            dt_min_s: 0.001,
        }
    }
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// It reached its closest approach to the target (the only successful end).
    ClosestApproach,
    /// H_ψψ ≤ 0: the Legendre-Clebsch condition failed (eq. 2.58, 2.80).
    LegendreClebsch,
    /// The Weierstrass excess went negative (eq. 2.60, 2.82).
    Weierstrass,
    /// The costate denominator reached zero: wind as fast as the airspeed.
    WindTooStrong,
    /// The path left the terrain's extent.
    LeftTerrain,
    /// The run reached `tf_max_s`.
    TimeLimit,
    /// A non-finite number appeared (a singular heading equation).
    NonFinite,
}

/// The planning problem: everything a shot needs, in SI units.
#[derive(Clone, Copy)]
pub struct Problem<'a> {
    /// Equations of motion.
    pub formulation: Formulation,
    /// Terrain height field.
    pub terrain: &'a dyn Terrain,
    /// Moving threats added to the penalty g = f + f_T.
    pub threats: &'a [Threat],
    /// Wind field.
    pub wind: &'a Wind,
    /// K, airspeed and the penalty unit.
    pub cost: CostParams,
    /// Start, m north.
    pub start_north_m: f64,
    /// Start, m east.
    pub start_east_m: f64,
    /// Target (fixed or moving).
    pub target: Target,
    /// Height above the terrain to fly at, m (only added to the output altitude).
    pub clearance_m: f64,
    /// Integration settings.
    pub integration: IntegrationParams,
}

/// Number of integrated state components.
pub(crate) const NS: usize = 7;
/// Indices into the state.
const IX: usize = 0;
const IY: usize = 1;
const IPSI: usize = 2;
const IH: usize = 3;
const ILX: usize = 4;
const ILY: usize = 5;
const IJ: usize = 6;

/// One recorded node of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    /// Time, s.
    pub t_s: f64,
    /// (x, y, ψ internal, H, λx, λy, J).
    pub state: [f64; NS],
    /// Time derivative of the state.
    pub rate: [f64; NS],
    /// H_ψψ at the node.
    pub h_psi_psi: f64,
    /// Algebraic costates at the node.
    pub costates: [f64; 2],
}

/// The outcome of one shot.
#[derive(Clone, Debug, PartialEq)]
pub struct Run {
    /// Why it ended.
    pub end: EndReason,
    /// Initial heading (north toward east), rad.
    pub heading0_rad: f64,
    /// Initial Hamiltonian.
    pub h0: f64,
    /// Final time, s.
    pub tf_s: f64,
    /// Cost J(t_f), penalty units·s.
    pub cost: f64,
    /// Distance to the target at the end, m.
    pub miss_m: f64,
    /// Miss signed by the side of the target the path passes (relative velocity × offset), m.
    pub signed_miss_m: f64,
    /// H(t_f) − H_f, the Hamiltonian's terminal condition residual (eq. 2.21/2.67; 0 for a fixed target).
    pub h_residual: f64,
    /// Smallest H_ψψ met along the run.
    pub min_h_psi_psi: f64,
    /// Largest |λ_integrated − λ_algebraic| relative to |λ|.
    pub max_costate_drift: f64,
    /// Number of RK4 steps.
    pub steps: usize,
    /// Recorded nodes, the last one the terminal point (empty unless asked for).
    pub nodes: Vec<Node>,
}

impl<'a> Problem<'a> {
    /// Fields at a point and time.
    #[must_use]
    pub fn fields(&self, north_m: f64, east_m: f64, t_s: f64) -> Fields {
        let terrain = self.terrain.sample(north_m, east_m);
        let th = threats_sample(self.threats, north_m, east_m, t_s);
        Fields {
            terrain,
            g: terrain.f + th.f,
            gx: terrain.fx + th.fx,
            gy: terrain.fy + th.fy,
            gt: th.ft,
            wind: self.wind.sample(north_m, east_m),
        }
    }

    /// Whether H must be searched for (a moving target or a moving threat): then the
    /// unknowns are (ψ0, H0); otherwise H ≡ 0 and only ψ0 is unknown.
    #[must_use]
    pub fn hamiltonian_unknown(&self) -> bool {
        self.target.is_moving() || self.threats.iter().any(|t| t.speed_mps != 0.0)
    }

    fn near_distance(&self) -> f64 {
        self.integration
            .near_distance_m
            .unwrap_or(1.5 * self.cost.airspeed_mps * self.integration.dt_far_s)
    }

    /// [`Problem::fields`] with the wind sampled only when the field is not calm
    /// (a calm field samples to zeros).
    #[inline]
    fn fields_in(&self, calm: bool, north_m: f64, east_m: f64, t_s: f64) -> Fields {
        let terrain = self.terrain.sample(north_m, east_m);
        let th = threats_sample(self.threats, north_m, east_m, t_s);
        Fields {
            terrain,
            g: terrain.f + th.f,
            gx: terrain.fx + th.fx,
            gy: terrain.fy + th.fy,
            gt: th.ft,
            wind: if calm {
                WindSample::default()
            } else {
                self.wind.sample(north_m, east_m)
            },
        }
    }

    #[inline]
    fn eval(&self, calm: bool, t: f64, y: &[f64; NS]) -> (Rates, [f64; NS], [f64; 2]) {
        let fl = self.fields_in(calm, y[IX], y[IY], t);
        let r = formulation::rates(
            self.formulation,
            &self.cost,
            &fl,
            y[IPSI],
            y[IH],
            [y[ILX], y[ILY]],
        );
        let lam = r.costates;
        let d = [
            r.north_dot,
            r.east_dot,
            r.psi_dot,
            r.h_dot,
            r.lam_dot[0],
            r.lam_dot[1],
            r.cost_rate,
        ];
        (r, d, lam)
    }

    /// Range rate to the target: (r − r_T)·(ṙ − ṙ_T), with the target's velocity
    /// `tv` (its position at t is r_T(0) + tv·t, as [`Target::position`]).
    #[inline]
    fn range_rate(&self, tv: (f64, f64), t: f64, pos: [f64; 2], vel: [f64; 2]) -> f64 {
        let (vn, ve) = tv;
        let (tn, te) = (self.target.north_m + vn * t, self.target.east_m + ve * t);
        (pos[0] - tn) * (vel[0] - vn) + (pos[1] - te) * (vel[1] - ve)
    }

    /// Integrates one extremal from heading ψ0 (rad, north toward east) and H0.
    #[must_use]
    pub fn shoot(&self, heading0_rad: f64, h0: f64, record: bool) -> Run {
        self.shoot_beyond(heading0_rad, h0, record, 0.0)
    }

    /// [`Problem::shoot`] that flies on past every closest approach before `t_min_s`
    /// (0: none is passed). A detour that first flies past the target at a distance (to
    /// let a threat go by) has its first closest approach far from the target; refining
    /// such an extremal from a seed that already meets the target at a known time needs
    /// the approach at its end.
    #[must_use]
    pub fn shoot_beyond(&self, heading0_rad: f64, h0: f64, record: bool, t_min_s: f64) -> Run {
        let ip = &self.integration;
        let psi0 = self.formulation.internal_from_heading(heading0_rad);
        let fl0 = self.fields(self.start_north_m, self.start_east_m, 0.0);
        let (lam0, _) = formulation::costates(self.formulation, &self.cost, &fl0, psi0, h0);
        let mut y = [
            self.start_north_m,
            self.start_east_m,
            psi0,
            h0,
            lam0[0],
            lam0[1],
            0.0,
        ];
        let mut t = 0.0;
        let calm = self.wind.is_calm();
        let tv = self.target.velocity();
        let (mut r, mut dy, mut lam) = self.eval(calm, t, &y);
        let mut run = Run {
            end: EndReason::TimeLimit,
            heading0_rad,
            h0,
            tf_s: 0.0,
            cost: 0.0,
            miss_m: f64::INFINITY,
            signed_miss_m: f64::INFINITY,
            h_residual: 0.0,
            min_h_psi_psi: r.h_psi_psi,
            max_costate_drift: 0.0,
            steps: 0,
            nodes: Vec::new(),
        };
        if let Some(e) = check(&r, &y, &dy) {
            run.end = e;
            return self.finish(run, t, &y, &dy);
        }
        let near = self.near_distance();
        let near2 = near * near;
        let mut rr = self.range_rate(tv, t, [y[IX], y[IY]], [dy[IX], dy[IY]]);
        let extent = self.terrain.extent();
        // the largest squared costate drift, its root taken at the end
        let mut drift2: f64 = 0.0;
        loop {
            if record {
                run.nodes.push(node(t, &y, &dy, r.h_psi_psi, lam));
            }
            let (dn, de) = (
                y[IX] - (self.target.north_m + tv.0 * t),
                y[IY] - (self.target.east_m + tv.1 * t),
            );
            let mut h = if dn * dn + de * de < near2 {
                ip.dt_near_s
            } else {
                ip.dt_far_s
            };
            let turn = dy[IPSI].abs();
            if turn * h > ip.max_heading_step_rad {
                h = (ip.max_heading_step_rad / turn).max(ip.dt_min_s);
            }
            // RK4 with k1 = dy
            let k1 = dy;
            let y2 = axpy(&y, 0.5 * h, &k1);
            let (_, k2, _) = self.eval(calm, t + 0.5 * h, &y2);
            let y3 = axpy(&y, 0.5 * h, &k2);
            let (_, k3, _) = self.eval(calm, t + 0.5 * h, &y3);
            let y4 = axpy(&y, h, &k3);
            let (_, k4, _) = self.eval(calm, t + h, &y4);
            let mut y1 = y;
            for i in 0..NS {
                y1[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            let t1 = t + h;
            let (r1, dy1, lam1) = self.eval(calm, t1, &y1);
            run.steps += 1;
            let rr1 = self.range_rate(tv, t1, [y1[IX], y1[IY]], [dy1[IX], dy1[IY]]);
            if rr < 0.0 && rr1 >= 0.0 && t1 >= t_min_s {
                // closest approach inside [t, t1]
                let (tc, yc, dyc) = self.locate(tv, t, &y, &dy, h, &y1, &dy1);
                let (rc, dyc2, lamc) = self.eval(calm, tc, &yc);
                let _ = dyc;
                run.min_h_psi_psi = run.min_h_psi_psi.min(rc.h_psi_psi);
                drift2 = drift2.max(drift_squared(&yc, lamc));
                run.max_costate_drift = drift2.sqrt();
                run.end = EndReason::ClosestApproach;
                if record {
                    run.nodes.push(node(tc, &yc, &dyc2, rc.h_psi_psi, lamc));
                }
                return self.finish(run, tc, &yc, &dyc2);
            }
            t = t1;
            y = y1;
            dy = dy1;
            r = r1;
            lam = lam1;
            rr = rr1;
            run.min_h_psi_psi = run.min_h_psi_psi.min(r.h_psi_psi);
            drift2 = drift2.max(drift_squared(&y, lam));
            let mut end = check(&r, &y, &dy);
            if end.is_none()
                && let Some(ex) = extent
                && !ex.contains(y[IX], y[IY])
            {
                end = Some(EndReason::LeftTerrain);
            }
            if end.is_none() && t >= ip.tf_max_s {
                end = Some(EndReason::TimeLimit);
            }
            if let Some(e) = end {
                run.end = e;
                run.max_costate_drift = drift2.sqrt();
                if record {
                    run.nodes.push(node(t, &y, &dy, r.h_psi_psi, lam));
                }
                return self.finish(run, t, &y, &dy);
            }
        }
    }

    /// Finds the time of zero range rate on the Hermite interpolant of one step.
    #[allow(clippy::too_many_arguments)]
    fn locate(
        &self,
        tv: (f64, f64),
        t0: f64,
        y0: &[f64; NS],
        d0: &[f64; NS],
        h: f64,
        y1: &[f64; NS],
        d1: &[f64; NS],
    ) -> (f64, [f64; NS], [f64; NS]) {
        let f = |s: f64| {
            let (p, v) = hermite(y0, d0, y1, d1, h, s);
            self.range_rate(tv, t0 + s * h, [p[IX], p[IY]], [v[IX], v[IY]])
        };
        let (mut a, mut b) = (0.0f64, 1.0f64);
        let (mut fa, mut fb) = (f(a), f(b));
        // Illinois regula falsi
        let mut side = 0i8;
        for _ in 0..60 {
            let s = if fb != fa {
                (a * fb - b * fa) / (fb - fa)
            } else {
                0.5 * (a + b)
            };
            // A NaN range rate (the state overflowed in the step) falls back to bisection:
            // `a` and `b` stay finite, so the root stays in [0, 1] and `clamp` never sees a
            // NaN bound (the state's own NaN ends the run as `NonFinite` afterwards).
            let s = if s.is_finite() {
                s.clamp(a, b)
            } else {
                0.5 * (a + b)
            };
            let fs = f(s);
            if fs == 0.0 || (b - a) < 1e-13 {
                a = s;
                b = s;
                break;
            }
            if fs < 0.0 {
                a = s;
                fa = fs;
                if side == -1 {
                    fb *= 0.5;
                }
                side = -1;
            } else {
                b = s;
                fb = fs;
                if side == 1 {
                    fa *= 0.5;
                }
                side = 1;
            }
        }
        let s = 0.5 * (a + b);
        let (p, v) = hermite(y0, d0, y1, d1, h, s);
        (t0 + s * h, p, v)
    }

    fn finish(&self, mut run: Run, t: f64, y: &[f64; NS], dy: &[f64; NS]) -> Run {
        let (tn, te) = self.target.position(t);
        let (vn, ve) = self.target.velocity();
        let d = [y[IX] - tn, y[IY] - te];
        let w = [dy[IX] - vn, dy[IY] - ve];
        run.tf_s = t;
        run.cost = y[IJ];
        run.miss_m = d[0].hypot(d[1]);
        let wn = w[0].hypot(w[1]);
        run.signed_miss_m = if wn > 0.0 {
            (w[0] * d[1] - w[1] * d[0]) / wn
        } else {
            run.miss_m
        };
        let fl = self.fields(y[IX], y[IY], t);
        let hf = formulation::final_hamiltonian(
            self.formulation,
            &self.cost,
            &fl,
            y[IPSI],
            self.target.speed_mps,
            self.target.heading_rad,
        );
        run.h_residual = y[IH] - hf;
        run
    }
}

fn node(t: f64, y: &[f64; NS], dy: &[f64; NS], hpp: f64, lam: [f64; 2]) -> Node {
    Node {
        t_s: t,
        state: *y,
        rate: *dy,
        h_psi_psi: hpp,
        costates: lam,
    }
}

/// (|λ_integrated − λ_algebraic| / |λ|)², or the squared difference when λ = 0.
fn drift_squared(y: &[f64; NS], lam: [f64; 2]) -> f64 {
    let (a, b) = (y[ILX] - lam[0], y[ILY] - lam[1]);
    let dl2 = a * a + b * b;
    let n2 = lam[0] * lam[0] + lam[1] * lam[1];
    if n2 > 0.0 { dl2 / n2 } else { dl2 }
}

fn check(r: &Rates, y: &[f64; NS], dy: &[f64; NS]) -> Option<EndReason> {
    if r.den <= 0.0 {
        return Some(EndReason::WindTooStrong);
    }
    if !(r.h_psi_psi > 0.0) {
        return Some(EndReason::LegendreClebsch);
    }
    if r.weierstrass < 0.0 {
        return Some(EndReason::Weierstrass);
    }
    if !(y.iter().all(|v| v.is_finite()) && dy.iter().all(|v| v.is_finite())) {
        return Some(EndReason::NonFinite);
    }
    None
}

fn axpy(y: &[f64; NS], a: f64, k: &[f64; NS]) -> [f64; NS] {
    let mut o = *y;
    for i in 0..NS {
        o[i] += a * k[i];
    }
    o
}

/// Cubic Hermite interpolation on [0, h] at fraction s: value and time derivative.
pub(crate) fn hermite<const N: usize>(
    y0: &[f64; N],
    d0: &[f64; N],
    y1: &[f64; N],
    d1: &[f64; N],
    h: f64,
    s: f64,
) -> ([f64; N], [f64; N]) {
    let s2 = s * s;
    let s3 = s2 * s;
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = s3 - 2.0 * s2 + s;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = s3 - s2;
    let g00 = (6.0 * s2 - 6.0 * s) / h;
    let g10 = 3.0 * s2 - 4.0 * s + 1.0;
    let g01 = (-6.0 * s2 + 6.0 * s) / h;
    let g11 = 3.0 * s2 - 2.0 * s;
    let mut p = [0.0; N];
    let mut v = [0.0; N];
    for i in 0..N {
        p[i] = h00 * y0[i] + h10 * h * d0[i] + h01 * y1[i] + h11 * h * d1[i];
        v[i] = g00 * y0[i] + g10 * d0[i] + g01 * y1[i] + g11 * d1[i];
    }
    (p, v)
}
