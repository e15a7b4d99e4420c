//! One vehicle's equations in the extended formulations (report sections 2.3 and 2.4,
//! eq. 4.1–4.6 and 4.27), written with the costates integrated as states and the
//! controls found from the optimality conditions at every evaluation.
//!
//! Four models share one state layout of [`NV`] numbers (unused slots stay zero; the
//! cost J is always the last):
//!
//! | model | state | controls |
//! |---|---|---|
//! | [`Model::Pseudo`] | x, y, λx, λy | ψ from H_ψ = 0 (the core's equations, costates integrated) |
//! | [`Model::SmoothTurn`] | x, y, ψ, λx, λy, λψ | u = ψ̇ = −λψ/2W (eq. 2.84–2.96) |
//! | [`Model::ThreeD`] | x, y, z, λx, λy, λz | ψ, γ: velocity along −λ (eq. 4.1–4.6) |
//! | [`Model::ThreeDVarying`] | x, y, z, V, λx, λy, λz, λV | ψ, γ with T = T_max (eq. 4.27) |
//!
//! The derivations (costate equations, optimality, Legendre-Clebsch and Weierstrass)
//! are in `planner/docs/3d.md`; `tests/extended.rs` checks every closed form against
//! finite differences of [`hamiltonian`].

use crate::airframe::Airframe;
use crate::formulation::{self, CostParams, Fields, Formulation};

/// Length of a vehicle's state vector.
pub const NV: usize = 9;
/// Index of the running cost J in every layout.
pub const IJ: usize = 8;

/// The equations a vehicle flies.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Model {
    /// Pseudo 3-D (simplified or local tangent plane, per the problem's formulation),
    /// heading a control.
    Pseudo,
    /// Pseudo 3-D with the heading a state and its rate u the control, cost
    /// ∫ A4 + W u² dt (eq. 2.84–2.86): the heading is continuous, also at waypoints.
    SmoothTurn {
        /// W of eq. 2.86, penalty units · s² / rad².
        turn_weight_w: f64,
    },
    /// 3-D at constant airspeed, flight-path angle a second control (eq. 4.1–4.6).
    ThreeD,
    /// 3-D with the airspeed a state, thrust at its maximum (eq. 4.27).
    ThreeDVarying(Airframe),
}

impl Model {
    /// Whether the model has an altitude state.
    #[must_use]
    pub fn is_3d(&self) -> bool {
        matches!(self, Model::ThreeD | Model::ThreeDVarying(_))
    }
}

/// Constants shared by every vehicle of a problem.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Env {
    /// Pseudo 3-D equations (simplified or local tangent plane).
    pub formulation: Formulation,
    /// K in [0, 1].
    pub k: f64,
    /// Penalty units per metre (1/0.3048 for a scenario in feet).
    pub penalty_per_m: f64,
    /// Ground clearance h_c of eq. 4.6, m.
    pub clearance_m: f64,
    /// W of eq. 4.6: C2 = W·(penalty_per_m·(z − f − h_c))², penalty units per
    /// (penalty length unit)².
    pub altitude_weight_w: f64,
}

impl Env {
    fn cost(&self, v: f64) -> CostParams {
        CostParams {
            k: self.k,
            airspeed_mps: v,
            penalty_per_m: self.penalty_per_m,
        }
    }
}

/// What the other vehicles add at this vehicle's position: the separation penalty
/// P = Σ_j K_s exp(−d²/b_s) and its gradient with respect to this vehicle's position.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Coupling {
    /// Σ_j K_s φ_ij, penalty units.
    pub penalty: f64,
    /// ∂/∂(x, y, z) of that sum, penalty units per m.
    pub gradient: [f64; 3],
}

/// Controls (for evaluating H at any control in tests and the Weierstrass test).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Controls {
    /// Heading ψ, rad (north toward east; the LTP's own angle for `Pseudo` with LTP).
    pub psi: f64,
    /// Flight-path angle γ, rad.
    pub gamma: f64,
    /// Turn rate u, rad/s (`SmoothTurn`).
    pub u: f64,
}

/// Everything the integrator needs from one evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Eval {
    /// Time derivative of the state.
    pub rate: [f64; NV],
    /// The vehicle's part of the Hamiltonian with half the separation penalty
    /// (the parts sum to the joint H).
    pub hamiltonian: f64,
    /// A4 + C2 + λ·ẋ + … with the full separation penalty: the amount the joint H drops
    /// when the vehicle arrives, zero at a free arrival time.
    pub arrival_h: f64,
    /// Smallest eigenvalue of H_uu (Legendre-Clebsch: must be > 0).
    pub legendre: f64,
    /// Optimal controls.
    pub controls: Controls,
    /// |ψ̇|, rad/s, for the step control.
    pub turn_rate: f64,
    /// Airspeed, m/s.
    pub speed_mps: f64,
}

/// Layout indices.
mod ix {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    // Pseudo
    pub const P_LX: usize = 2;
    pub const P_LY: usize = 3;
    // SmoothTurn
    pub const S_PSI: usize = 2;
    pub const S_LX: usize = 3;
    pub const S_LY: usize = 4;
    pub const S_LPSI: usize = 5;
    // ThreeD and ThreeDVarying
    pub const Z: usize = 2;
    pub const D_LX: usize = 3;
    pub const D_LY: usize = 4;
    pub const D_LZ: usize = 5;
    pub const V_V: usize = 3;
    pub const V_LX: usize = 4;
    pub const V_LY: usize = 5;
    pub const V_LZ: usize = 6;
    pub const V_LV: usize = 7;
}

/// The horizontal costates of a state.
#[must_use]
pub fn horizontal_costates(model: &Model, y: &[f64; NV]) -> [f64; 2] {
    match model {
        Model::Pseudo => [y[ix::P_LX], y[ix::P_LY]],
        Model::SmoothTurn { .. } => [y[ix::S_LX], y[ix::S_LY]],
        Model::ThreeD => [y[ix::D_LX], y[ix::D_LY]],
        Model::ThreeDVarying(_) => [y[ix::V_LX], y[ix::V_LY]],
    }
}

/// Adds a jump ν to the horizontal costates (eq. 2.90).
pub fn jump_costates(model: &Model, y: &mut [f64; NV], nu: [f64; 2]) {
    let (a, b) = match model {
        Model::Pseudo => (ix::P_LX, ix::P_LY),
        Model::SmoothTurn { .. } => (ix::S_LX, ix::S_LY),
        Model::ThreeD => (ix::D_LX, ix::D_LY),
        Model::ThreeDVarying(_) => (ix::V_LX, ix::V_LY),
    };
    y[a] += nu[0];
    y[b] += nu[1];
}

/// Altitude of a 3-D state, m (`None` for the pseudo 3-D models).
#[must_use]
pub fn altitude(model: &Model, y: &[f64; NV]) -> Option<f64> {
    model.is_3d().then_some(y[ix::Z])
}

/// The terminal costate residuals of a free final state, made dimensionless: λψ(t_f)
/// as a turn rate times `time_scale_s` (SmoothTurn), λz/|λ| (3-D: a free final
/// altitude), λV/(|λ|·`time_scale_s`) (varying speed: a free final speed).
#[must_use]
pub fn terminal_residuals(model: &Model, y: &[f64; NV], time_scale_s: f64) -> ([f64; 2], usize) {
    match model {
        Model::Pseudo => ([0.0; 2], 0),
        Model::SmoothTurn { turn_weight_w } => (
            [-y[ix::S_LPSI] / (2.0 * turn_weight_w) * time_scale_s, 0.0],
            1,
        ),
        Model::ThreeD => {
            let n = norm3(y[ix::D_LX], y[ix::D_LY], y[ix::D_LZ]);
            ([y[ix::D_LZ] / n, 0.0], 1)
        }
        Model::ThreeDVarying(_) => {
            let n = norm3(y[ix::V_LX], y[ix::V_LY], y[ix::V_LZ]);
            ([y[ix::V_LZ] / n, y[ix::V_LV] / (n * time_scale_s)], 2)
        }
    }
}

/// Number of terminal costate residuals of a model.
#[must_use]
pub fn terminal_residual_count(model: &Model) -> usize {
    match model {
        Model::Pseudo => 0,
        Model::SmoothTurn { .. } | Model::ThreeD => 1,
        Model::ThreeDVarying(_) => 2,
    }
}

fn norm3(a: f64, b: f64, c: f64) -> f64 {
    (a * a + b * b + c * c).sqrt()
}

/// C = C1 + C2 + P (eq. 4.4–4.6 with the separation penalty) and its gradient in
/// (x, y, z); C2 only for 3-D models.
fn running_cost(env: &Env, fl: &Fields, z: Option<f64>, cp: &Coupling) -> (f64, [f64; 3]) {
    let kg = env.k * env.penalty_per_m;
    let a4 = 1.0 - env.k + kg * fl.g;
    let mut c = a4 + cp.penalty;
    let mut grad = [
        kg * fl.gx + cp.gradient[0],
        kg * fl.gy + cp.gradient[1],
        cp.gradient[2],
    ];
    if let Some(z) = z {
        let pm = env.penalty_per_m;
        let d = z - fl.terrain.f - env.clearance_m;
        let w = env.altitude_weight_w * pm * pm;
        c += w * d * d;
        grad[0] -= 2.0 * w * d * fl.terrain.fx;
        grad[1] -= 2.0 * w * d * fl.terrain.fy;
        grad[2] += 2.0 * w * d;
    }
    (c, grad)
}

/// The Hamiltonian of the model at any state, costates and controls (the definition the
/// closed forms are tested against). `half` is the share of the separation penalty
/// booked to this vehicle (½ for the joint H, 1 for the arrival condition).
#[must_use]
#[allow(clippy::too_many_arguments)]
pub fn hamiltonian(
    model: &Model,
    env: &Env,
    fl: &Fields,
    airspeed_mps: f64,
    y: &[f64; NV],
    u: &Controls,
    cp: &Coupling,
    half: f64,
) -> f64 {
    let cpl = Coupling {
        penalty: half * cp.penalty,
        gradient: cp.gradient,
    };
    let w = &fl.wind;
    match model {
        Model::Pseudo => {
            let (c, _) = running_cost(env, fl, None, &cpl);
            let f = formulation::air_velocity(env.formulation, &fl.terrain, airspeed_mps, u.psi);
            c + y[ix::P_LX] * (f[0] + w.u) + y[ix::P_LY] * (f[1] + w.v)
        }
        Model::SmoothTurn { turn_weight_w } => {
            let (c, _) = running_cost(env, fl, None, &cpl);
            let f =
                formulation::air_velocity(env.formulation, &fl.terrain, airspeed_mps, y[ix::S_PSI]);
            c + turn_weight_w * u.u * u.u
                + y[ix::S_LX] * (f[0] + w.u)
                + y[ix::S_LY] * (f[1] + w.v)
                + y[ix::S_LPSI] * u.u
        }
        Model::ThreeD => {
            let (c, _) = running_cost(env, fl, Some(y[ix::Z]), &cpl);
            let (sp, cps) = u.psi.sin_cos();
            let (sg, cg) = u.gamma.sin_cos();
            let v = airspeed_mps;
            c + y[ix::D_LX] * (v * cg * cps + w.u)
                + y[ix::D_LY] * (v * cg * sp + w.v)
                + y[ix::D_LZ] * v * sg
        }
        Model::ThreeDVarying(af) => {
            let (c, _) = running_cost(env, fl, Some(y[ix::Z]), &cpl);
            let (sp, cps) = u.psi.sin_cos();
            let (sg, cg) = u.gamma.sin_cos();
            let v = y[ix::V_V];
            let vdot =
                (af.max_thrust_n - af.drag_n(v, u.gamma)) / af.mass_kg - af.gravity_mps2 * sg;
            c + y[ix::V_LX] * (v * cg * cps + w.u)
                + y[ix::V_LY] * (v * cg * sp + w.v)
                + y[ix::V_LZ] * v * sg
                + y[ix::V_LV] * vdot
        }
    }
}

/// (sin d, cos d): a Taylor polynomial for the small Newton corrections of
/// [`varying_gamma`] (|d| < 10⁻², error below 10⁻²⁰), `f64::sin_cos` otherwise.
fn sin_cos_small(d: f64) -> (f64, f64) {
    if d.abs() < 1e-2 {
        let d2 = d * d;
        (
            d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0))),
            1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0)),
        )
    } else {
        d.sin_cos()
    }
}

/// The flight-path angle minimising H of the varying-speed model for given
/// a = Vσ, b = Vλz − gλV, c = 2bλV/(mV²): the root of a sin γ + b cos γ + c sin γ cos γ
/// = 0 with H_γγ > 0, by Newton from the c = 0 solution. Returns (γ, H_γγ, sin γ, cos γ);
/// the Newton steps rotate (sin γ, cos γ) by the (small) correction, so no step
/// evaluates a full-range sine and cosine. Without `angle` γ itself is not computed
/// (returned as 0): the rates need only its sine and cosine.
fn varying_gamma(a: f64, b: f64, c: f64, angle: bool) -> (f64, f64, f64, f64) {
    let mut g = if angle { (-b).atan2(a) } else { 0.0 };
    let r = (a * a + b * b).sqrt();
    let mut hgg = r;
    let (mut s, mut co) = (-b / r, a / r);
    for _ in 0..4 {
        let hg = a * s + b * co + c * s * co;
        hgg = a * co - b * s + c * (co * co - s * s);
        if !(hgg > 0.0) {
            break;
        }
        let d = hg / hgg;
        if angle {
            g -= d;
        }
        let (sd, cd) = sin_cos_small(d);
        (s, co) = (s * cd - co * sd, co * cd + s * sd);
        if d.abs() < 1e-13 {
            break;
        }
    }
    (g, hgg, s, co)
}

/// Evaluates the model: optimal controls, state and costate rates, H and the
/// Legendre-Clebsch margin.
#[must_use]
pub fn eval(
    model: &Model,
    env: &Env,
    fl: &Fields,
    airspeed_mps: f64,
    y: &[f64; NV],
    cp: &Coupling,
) -> Eval {
    eval_with(model, env, fl, airspeed_mps, y, cp, true)
}

/// [`eval`]; with `controls` false the 3-D models leave the angles of
/// [`Eval::controls`] at zero (their rates do not need them: the integrator's inner RK4
/// stages), every other field as [`eval`] gives it.
#[must_use]
pub(crate) fn eval_with(
    model: &Model,
    env: &Env,
    fl: &Fields,
    airspeed_mps: f64,
    y: &[f64; NV],
    cp: &Coupling,
    controls: bool,
) -> Eval {
    let half = Coupling {
        penalty: 0.5 * cp.penalty,
        gradient: cp.gradient,
    };
    let w = &fl.wind;
    let mut r = [0.0; NV];
    let mut out = Eval {
        speed_mps: airspeed_mps,
        ..Eval::default()
    };
    match model {
        Model::Pseudo | Model::SmoothTurn { .. } => {
            let form = env.formulation;
            let v = airspeed_mps;
            let (lx, ly, psi, u, tw) = match model {
                Model::SmoothTurn { turn_weight_w } => {
                    let u = -y[ix::S_LPSI] / (2.0 * turn_weight_w);
                    (y[ix::S_LX], y[ix::S_LY], y[ix::S_PSI], u, *turn_weight_w)
                }
                _ => {
                    let (lx, ly) = (y[ix::P_LX], y[ix::P_LY]);
                    // F(ψ) = M (cos ψ, sin ψ): H_ψ = 0 and H_ψψ > 0 give (cos, sin) ∥ −Mᵀλ
                    let m0 = formulation::air_velocity_sc(form, &fl.terrain, v, 0.0, 1.0);
                    let m1 = formulation::air_velocity_sc(form, &fl.terrain, v, 1.0, 0.0);
                    let q = [lx * m0[0] + ly * m0[1], lx * m1[0] + ly * m1[1]];
                    ((lx), (ly), (-q[1]).atan2(-q[0]), 0.0, 0.0)
                }
            };
            let (s, c) = psi.sin_cos();
            let f = formulation::air_velocity_sc(form, &fl.terrain, v, s, c);
            let (cst, _) = running_cost(env, fl, None, &half);
            let lam = [lx, ly];
            let hx = formulation::hamiltonian_gradient_sc(form, &env.cost(v), fl, s, c, lam);
            let dlx = -(hx[0] + cp.gradient[0]);
            let dly = -(hx[1] + cp.gradient[1]);
            let fp = formulation::air_velocity_sc(form, &fl.terrain, v, c, -s);
            r[ix::X] = f[0] + w.u;
            r[ix::Y] = f[1] + w.v;
            let lv = lx * r[ix::X] + ly * r[ix::Y];
            if let Model::SmoothTurn { .. } = model {
                r[ix::S_PSI] = u;
                r[ix::S_LX] = dlx;
                r[ix::S_LY] = dly;
                r[ix::S_LPSI] = -(lx * fp[0] + ly * fp[1]);
                r[IJ] = cst + tw * u * u;
                out.hamiltonian = cst - tw * u * u + lv;
                out.arrival_h = out.hamiltonian + 0.5 * cp.penalty;
                out.legendre = 2.0 * tw;
                out.turn_rate = u.abs();
            } else {
                r[ix::P_LX] = dlx;
                r[ix::P_LY] = dly;
                r[IJ] = cst;
                out.hamiltonian = cst + lv;
                out.arrival_h = out.hamiltonian + 0.5 * cp.penalty;
                // H_ψψ = −λ·F
                out.legendre = -(lx * f[0] + ly * f[1]);
                // ψ̇ of the direction of −λ (the terrain's change of M neglected: step control only)
                let n2 = lx * lx + ly * ly;
                out.turn_rate = if n2 > 0.0 {
                    ((lx * dly - ly * dlx) / n2).abs()
                } else {
                    0.0
                };
            }
            out.controls = Controls { psi, gamma: 0.0, u };
        }
        Model::ThreeD => {
            let v = airspeed_mps;
            let (lx, ly, lz) = (y[ix::D_LX], y[ix::D_LY], y[ix::D_LZ]);
            let n = norm3(lx, ly, lz);
            let e = [-lx / n, -ly / n, -lz / n];
            let (cst, g) = running_cost(env, fl, Some(y[ix::Z]), &half);
            r[ix::X] = v * e[0] + w.u;
            r[ix::Y] = v * e[1] + w.v;
            r[ix::Z] = v * e[2];
            let dl = [
                -(g[0] + lx * w.ux + ly * w.vx),
                -(g[1] + lx * w.uy + ly * w.vy),
                -g[2],
            ];
            r[ix::D_LX] = dl[0];
            r[ix::D_LY] = dl[1];
            r[ix::D_LZ] = dl[2];
            r[IJ] = cst;
            out.hamiltonian = cst - v * n + lx * w.u + ly * w.v;
            out.arrival_h = out.hamiltonian + 0.5 * cp.penalty;
            let ch2 = e[0] * e[0] + e[1] * e[1];
            out.legendre = v * n * ch2;
            if controls {
                out.controls = Controls {
                    psi: e[1].atan2(e[0]),
                    gamma: e[2].atan2(ch2.sqrt()),
                    u: 0.0,
                };
            }
            let n2 = lx * lx + ly * ly;
            out.turn_rate = if n2 > 0.0 {
                ((lx * dl[1] - ly * dl[0]) / n2).abs()
            } else {
                0.0
            };
        }
        Model::ThreeDVarying(af) => {
            let v = y[ix::V_V];
            let (lx, ly, lz, lv) = (y[ix::V_LX], y[ix::V_LY], y[ix::V_LZ], y[ix::V_LV]);
            let sig = (lx * lx + ly * ly).sqrt();
            let (cps, sps) = (-lx / sig, -ly / sig);
            let (da, db) = af.drag_coefficients();
            let (m, gr) = (af.mass_kg, af.gravity_mps2);
            let a = v * sig;
            let b = v * lz - gr * lv;
            let c = 2.0 * db * lv / (m * v * v);
            let (gam, hgg, sg, cg) = varying_gamma(a, b, c, controls);
            let drag = da * v * v + db * cg * cg / (v * v);
            let drag_v = 2.0 * da * v - 2.0 * db * cg * cg / (v * v * v);
            let vdot = (af.max_thrust_n - drag) / m - gr * sg;
            let (cst, g) = running_cost(env, fl, Some(y[ix::Z]), &half);
            r[ix::X] = v * cg * cps + w.u;
            r[ix::Y] = v * cg * sps + w.v;
            r[ix::Z] = v * sg;
            r[ix::V_V] = vdot;
            let dl = [
                -(g[0] + lx * w.ux + ly * w.vx),
                -(g[1] + lx * w.uy + ly * w.vy),
            ];
            r[ix::V_LX] = dl[0];
            r[ix::V_LY] = dl[1];
            r[ix::V_LZ] = -g[2];
            r[ix::V_LV] = -(-sig * cg + lz * sg - lv * drag_v / m);
            r[IJ] = cst;
            out.hamiltonian = cst + lx * r[ix::X] + ly * r[ix::Y] + lz * r[ix::Z] + lv * vdot;
            out.arrival_h = out.hamiltonian + 0.5 * cp.penalty;
            out.legendre = (v * sig * cg).min(hgg);
            out.controls = Controls {
                psi: if controls { sps.atan2(cps) } else { 0.0 },
                gamma: gam,
                u: 0.0,
            };
            out.speed_mps = v;
            let n2 = sig * sig;
            out.turn_rate = if n2 > 0.0 {
                ((lx * dl[1] - ly * dl[0]) / n2).abs()
            } else {
                0.0
            };
        }
    }
    out.rate = r;
    out
}

/// (sin γ, cos γ) at the sampled flight-path angles γ = k·π/12, k = −6..=6, as `f64::sin_cos`
/// gives them (checked by `weierstrass_table_matches_sin_cos`): the check runs every step.
#[allow(clippy::approx_constant, clippy::unreadable_literal)]
const WEIERSTRASS_SIN_COS: [(f64, f64); 13] = [
    (-1.0, 6.123233995736766e-17),
    (-0.9659258262890683, 0.25881904510252074),
    (-0.8660254037844386, 0.5000000000000001),
    (-0.7071067811865475, 0.7071067811865476),
    (-0.49999999999999994, 0.8660254037844387),
    (-0.25881904510252074, 0.9659258262890683),
    (0.0, 1.0),
    (0.25881904510252074, 0.9659258262890683),
    (0.49999999999999994, 0.8660254037844387),
    (0.7071067811865475, 0.7071067811865476),
    (0.8660254037844386, 0.5000000000000001),
    (0.9659258262890683, 0.25881904510252074),
    (1.0, 6.123233995736766e-17),
];

/// The Weierstrass excess min over test controls of H(u) − H(u°) (≥ 0 required,
/// eq. 2.60 and its 3-D analogues). For the linear-in-velocity models it is exact in
/// closed form and non-negative whenever Legendre-Clebsch holds; for the varying-speed
/// model the drag makes H non-convex in γ, so γ is sampled over [−90°, 90°] (ψ is at
/// its optimum for every γ there, since the ψ-part is −Vσ cos γ cos(ψ − ψ°)).
#[must_use]
pub fn weierstrass_excess(model: &Model, y: &[f64; NV], ev: &Eval) -> f64 {
    match model {
        // H(−e°) − H(e°) = 2|Mᵀλ| = 2 H_ψψ (pseudo 3-D), 2 V |λ| (3-D): the largest
        // excess; every other control gives |q|(1 − cos Δ) ≥ 0
        Model::Pseudo => 2.0 * ev.legendre,
        Model::ThreeD => 2.0 * ev.speed_mps * norm3(y[ix::D_LX], y[ix::D_LY], y[ix::D_LZ]),
        // H(u) − H(u°) = W (u − u°)² (eq. 2.96)
        Model::SmoothTurn { .. } => 0.0,
        Model::ThreeDVarying(af) => {
            let v = y[ix::V_V];
            let (lx, ly, lz, lv) = (y[ix::V_LX], y[ix::V_LY], y[ix::V_LZ], y[ix::V_LV]);
            let sig = (lx * lx + ly * ly).sqrt();
            let (_, db) = af.drag_coefficients();
            let a = v * sig;
            let b = v * lz - af.gravity_mps2 * lv;
            let c = 2.0 * db * lv / (af.mass_kg * v * v);
            let hsc = |s: f64, co: f64| -a * co + b * s - 0.5 * c * co * co;
            // (sin γ°, cos γ°) from the climb rate V sin γ° (|γ°| < π/2 wherever
            // Legendre-Clebsch holds, which the integrator checks first)
            let s0 = (ev.rate[ix::Z] / v).clamp(-1.0, 1.0);
            let c0 = (1.0 - s0 * s0).sqrt();
            let h0 = hsc(s0, c0);
            let mut m = f64::INFINITY;
            for &(s, co) in &WEIERSTRASS_SIN_COS {
                m = m.min(hsc(s, co) - h0);
            }
            // tolerance for the sampled points that sit next to the optimum
            m + 1e-12 * (a.abs() + b.abs() + c.abs())
        }
    }
}

/// Initial-condition parameters of one vehicle (the search's unknowns, decoded).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Initial {
    /// Initial heading ψ0, rad north toward east (all models; for `SmoothTurn` the state's
    /// initial value).
    pub heading_rad: f64,
    /// Initial flight-path angle γ0, rad (3-D).
    pub gamma_rad: f64,
    /// Direction of −λ at t = 0, rad (`SmoothTurn`).
    pub costate_direction_rad: f64,
    /// Initial turn rate u0, rad/s (`SmoothTurn`; λψ0 = −2W u0).
    pub turn_rate_rps: f64,
    /// λV(0), penalty units · s² / m (varying speed).
    pub lambda_v: f64,
    /// The vehicle's initial share h of the joint Hamiltonian (0 for one vehicle).
    pub h_share: f64,
    /// Initial altitude, m (3-D).
    pub altitude_m: f64,
}

/// The initial state with its costates from the optimality conditions and H = h_share.
/// `None` when no costate satisfies them (a singular or sign-violating combination).
#[must_use]
pub fn initial_state(
    model: &Model,
    env: &Env,
    fl: &Fields,
    airspeed_mps: f64,
    start: (f64, f64),
    ini: &Initial,
    cp: &Coupling,
) -> Option<[f64; NV]> {
    let mut y = [0.0; NV];
    y[ix::X] = start.0;
    y[ix::Y] = start.1;
    let half = Coupling {
        penalty: 0.5 * cp.penalty,
        gradient: cp.gradient,
    };
    let w = &fl.wind;
    let v = airspeed_mps;
    match model {
        Model::Pseudo => {
            let psi = env.formulation.internal_from_heading(ini.heading_rad);
            let (c, _) = running_cost(env, fl, None, &half);
            // λ = −(A4 − H)/Den · N with A4 → C (core eq. 2.18–2.20, 2.65–2.66)
            let (n, den) = formulation::costate_direction(env.formulation, &fl.terrain, w, v, psi);
            if !(den > 0.0) {
                return None;
            }
            let a = -(c - ini.h_share) / den;
            y[ix::P_LX] = a * n[0];
            y[ix::P_LY] = a * n[1];
        }
        Model::SmoothTurn { turn_weight_w } => {
            let psi = env.formulation.internal_from_heading(ini.heading_rad);
            let (c, _) = running_cost(env, fl, None, &half);
            let f = formulation::air_velocity(env.formulation, &fl.terrain, v, psi);
            let gv = [f[0] + w.u, f[1] + w.v];
            // −λ = ρ (cos φ, sin φ) in the north-east frame (both formulations)
            let (sd, cd) = ini.costate_direction_rad.sin_cos();
            let d = [cd, sd];
            let dv = d[0] * gv[0] + d[1] * gv[1];
            let u0 = ini.turn_rate_rps;
            // H = C + W u² + λ·v + λψ u = C − W u0² − ρ d·v = h
            let rho = (c - turn_weight_w * u0 * u0 - ini.h_share) / dv;
            if !(dv.abs() > 1e-6 * v) || !rho.is_finite() {
                return None;
            }
            y[ix::S_PSI] = psi;
            y[ix::S_LX] = -rho * d[0];
            y[ix::S_LY] = -rho * d[1];
            y[ix::S_LPSI] = -2.0 * turn_weight_w * u0;
        }
        Model::ThreeD => {
            let (sp, cps) = ini.heading_rad.sin_cos();
            let (sg, cg) = ini.gamma_rad.sin_cos();
            let e = [cg * cps, cg * sp, sg];
            y[ix::Z] = ini.altitude_m;
            let (c, _) = running_cost(env, fl, Some(ini.altitude_m), &half);
            // H = C + λ·(V e + w) = C − ρ (V + e·w) = h
            let den = v + e[0] * w.u + e[1] * w.v;
            let rho = (c - ini.h_share) / den;
            if !(den > 0.0 && rho > 0.0) {
                return None;
            }
            y[ix::D_LX] = -rho * e[0];
            y[ix::D_LY] = -rho * e[1];
            y[ix::D_LZ] = -rho * e[2];
        }
        Model::ThreeDVarying(af) => {
            let (sp, cps) = ini.heading_rad.sin_cos();
            let (sg, cg) = ini.gamma_rad.sin_cos();
            y[ix::Z] = ini.altitude_m;
            y[ix::V_V] = v;
            let (c, _) = running_cost(env, fl, Some(ini.altitude_m), &half);
            let (_, db) = af.drag_coefficients();
            let lv = ini.lambda_v;
            let e_dot =
                (af.max_thrust_n - af.drag_n(v, ini.gamma_rad)) / af.mass_kg - af.gravity_mps2 * sg;
            let wpsi = cps * w.u + sp * w.v;
            // H = C − σ (V cγ + w_ψ) + V sγ λz + λV V̇ = h
            // H_γ = V sγ σ + V cγ λz + λV (2 b cγ sγ/(m V²) − g cγ) = 0
            let r1 = ini.h_share - c - lv * e_dot;
            let r2 = -lv * (2.0 * db * cg * sg / (af.mass_kg * v * v) - af.gravity_mps2 * cg);
            let (a11, a12, a21, a22) = (-(v * cg + wpsi), v * sg, v * sg, v * cg);
            let det = a11 * a22 - a12 * a21;
            if !(det.abs() > 1e-12 * v * v) {
                return None;
            }
            let sig = (r1 * a22 - a12 * r2) / det;
            let lz = (a11 * r2 - a21 * r1) / det;
            if !(sig > 0.0) {
                return None;
            }
            y[ix::V_LX] = -sig * cps;
            y[ix::V_LY] = -sig * sp;
            y[ix::V_LZ] = lz;
            y[ix::V_LV] = lv;
        }
    }
    y.iter().all(|v| v.is_finite()).then_some(y)
}

#[cfg(test)]
mod table_tests {
    #[test]
    fn weierstrass_table_matches_sin_cos() {
        for (k, &(s, c)) in (-6..=6).zip(&super::WEIERSTRASS_SIN_COS) {
            let g = f64::from(k) * std::f64::consts::FRAC_PI_2 / 6.0;
            let (s1, c1) = g.sin_cos();
            assert_eq!(
                (s.to_bits(), c.to_bits()),
                (s1.to_bits(), c1.to_bits()),
                "k = {k}"
            );
        }
    }
}
