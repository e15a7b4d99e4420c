//! The two pseudo 3-D formulations of the report: simplified (eq. 2.61–2.82) and local
//! tangent plane (eq. 2.1–2.60), with costates, heading rate, Hamiltonian and the
//! Legendre-Clebsch / Weierstrass conditions.
//!
//! Both write the horizontal velocity as ẋ = F(ψ; x, y) + w(x, y), with F linear in
//! (cos ψ, sin ψ), and the Hamiltonian as H = A4 + λ·(F + w), A4 = 1 − K + K g (eq. 2.8).
//! From H_ψ = 0 and the value of H the costates are algebraic, λ = −(A4 − H)/Den · N(ψ)
//! (eq. 2.18–2.20, 2.65–2.66). The heading rate follows from differentiating H_ψ = 0
//! along the extremal with λ̇ = −H_x (eq. 2.22–2.35, 2.68–2.69):
//!
//! ψ̇ = −[λ·(F_ψ,x ẋ + F_ψ,y ẏ) + F_ψ·λ̇] / H_ψψ,   H_ψψ = −λ·F.
//!
//! For the simplified equations this is exactly the report's R-form (2.70–2.77), which
//! [`rates`] uses. For the local tangent plane the report's T/S-form (2.36–2.54) is kept
//! as [`ltp_psi_dot_report`] and tested against finite differences of H; see the crate
//! docs for what the tests found.
//!
//! Angles: the simplified heading ψ is measured from north toward east. The report's
//! local-tangent-plane heading is measured with the second tangent axis
//! e₂ = e₁ × n pointing west (its eq. 2.2 has ẏ = −V A1 sin ψ / A2), so on flat ground it
//! is the mirror of the usual heading. This module works in each formulation's own
//! angle ("internal"); [`Formulation::internal_from_heading`] converts.

use crate::terrain::TerrainSample;
use crate::world::WindSample;

/// Which equations of motion to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Formulation {
    /// Eq. 2.61–2.62: flight in the local level plane, terrain slope ignored.
    Simplified,
    /// Eq. 2.1–2.2: flight in the plane tangent to the terrain at constant airspeed.
    LocalTangentPlane,
}

impl Formulation {
    /// The formulation's own heading angle for a heading measured from north toward east.
    #[must_use]
    pub fn internal_from_heading(self, heading_rad: f64) -> f64 {
        match self {
            Formulation::Simplified => heading_rad,
            Formulation::LocalTangentPlane => -heading_rad,
        }
    }

    /// Inverse of [`Formulation::internal_from_heading`].
    #[must_use]
    pub fn heading_from_internal(self, psi: f64) -> f64 {
        self.internal_from_heading(psi)
    }
}

/// Constants of the cost and the vehicle used by the formulation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostParams {
    /// Weight K in [0, 1] between time (K = 0) and exposure (K = 1), eq. 2.5.
    pub k: f64,
    /// Airspeed V, m/s.
    pub airspeed_mps: f64,
    /// Penalty units per metre of g: g enters A4 as `penalty_per_m · g_m`, so a scenario
    /// written in feet uses 1/0.3048 and its cost is in feet·s (plus seconds for 1 − K).
    pub penalty_per_m: f64,
}

impl CostParams {
    /// A4 = 1 − K + K g, with g converted to penalty units.
    #[must_use]
    pub fn a4(&self, g_m: f64) -> f64 {
        1.0 - self.k + self.k * self.penalty_per_m * g_m
    }

    /// K times the penalty scale: the factor of g_x, g_y, g_t in the costate equations.
    #[must_use]
    pub fn kg(&self) -> f64 {
        self.k * self.penalty_per_m
    }
}

/// The fields the equations need at one point and time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Fields {
    /// Terrain f and derivatives (the kinematics of the tangent plane use its slopes).
    pub terrain: TerrainSample,
    /// Penalty g = f + f_T, m.
    pub g: f64,
    /// ∂g/∂north.
    pub gx: f64,
    /// ∂g/∂east.
    pub gy: f64,
    /// ∂g/∂t, m/s.
    pub gt: f64,
    /// Wind and gradient.
    pub wind: WindSample,
}

/// The air-relative horizontal velocity F(ψ) = (P, Q), m/s, in the internal angle.
#[must_use]
pub fn air_velocity(form: Formulation, ts: &TerrainSample, v: f64, psi: f64) -> [f64; 2] {
    let (s, c) = psi.sin_cos();
    air_velocity_sc(form, ts, v, s, c)
}

/// [`air_velocity`] from (sin ψ, cos ψ).
pub(crate) fn air_velocity_sc(
    form: Formulation,
    ts: &TerrainSample,
    v: f64,
    s: f64,
    c: f64,
) -> [f64; 2] {
    match form {
        Formulation::Simplified => [v * c, v * s],
        Formulation::LocalTangentPlane => {
            let (a1, a2) = a12(ts);
            let fxy = ts.fx * ts.fy;
            [v * c / a1 + v * fxy * s / (a1 * a2), -v * a1 * s / a2]
        }
    }
}

/// A1 = √(1 + f_x²), A2 = √(1 + f_x² + f_y²) (eq. 2.3–2.4).
fn a12(ts: &TerrainSample) -> (f64, f64) {
    let a1s = 1.0 + ts.fx * ts.fx;
    ((a1s).sqrt(), (a1s + ts.fy * ts.fy).sqrt())
}

/// D1..D7 of eq. 2.25–2.31 (with B1..B4 of 2.32–2.35).
fn d_terms(ts: &TerrainSample, v: f64) -> [f64; 7] {
    let (a1, a2) = a12(ts);
    let (fx, fy, fxx, fxy, fyy) = (ts.fx, ts.fy, ts.fxx, ts.fxy, ts.fyy);
    let b1 = fx * fxx + fy * fxy;
    let b2 = fx * fxy + fy * fxx;
    let b3 = fx * fyy + fy * fxy;
    let b4 = fx * fxy + fy * fyy;
    let (a1s, a2s) = (a1 * a1, a2 * a2);
    let a23 = a2s * a2;
    let d1 = a1s * a1 * a23;
    let d2 = -v * fx * fxx * a23;
    let d3 = v * a1s * a2s * b2 - v * a2s * fx * fx * fy * fxx - v * a1s * b1 * fx * fy;
    let d4 = v * a1s * a1s * b1 - v * a1s * a2s * fx * fxx;
    let d5 = -v * fx * fxy * a23;
    let d6 = v * a1s * a2s * b3 - v * a2s * fx * fx * fy * fxy - v * a1s * b4 * fx * fy;
    let d7 = v * a1s * a1s * b4 - v * a1s * a2s * fx * fxy;
    [d1, d2, d3, d4, d5, d6, d7]
}

/// Spatial derivatives of F at angle ψ: ([∂P/∂x, ∂Q/∂x], [∂P/∂y, ∂Q/∂y]).
#[must_use]
pub fn air_velocity_gradient(
    form: Formulation,
    ts: &TerrainSample,
    v: f64,
    psi: f64,
) -> ([f64; 2], [f64; 2]) {
    let (s, c) = psi.sin_cos();
    air_velocity_gradient_sc(form, ts, v, s, c)
}

/// [`air_velocity_gradient`] from (sin ψ, cos ψ).
pub(crate) fn air_velocity_gradient_sc(
    form: Formulation,
    ts: &TerrainSample,
    v: f64,
    s: f64,
    c: f64,
) -> ([f64; 2], [f64; 2]) {
    match form {
        Formulation::Simplified => ([0.0; 2], [0.0; 2]),
        Formulation::LocalTangentPlane => gradient_from_d(&d_terms(ts, v), s, c),
    }
}

/// The local-tangent-plane gradient of F from its D terms (which depend on the point
/// only, so one evaluation serves every heading).
fn gradient_from_d(d: &[f64; 7], s: f64, c: f64) -> ([f64; 2], [f64; 2]) {
    let [d1, d2, d3, d4, d5, d6, d7] = *d;
    (
        [(d2 * c + d3 * s) / d1, d4 * s / d1],
        [(d5 * c + d6 * s) / d1, d7 * s / d1],
    )
}

/// `hamiltonian_gradient_sc` given F's gradient.
fn hamiltonian_gradient_from(
    cp: &CostParams,
    fl: &Fields,
    grad: ([f64; 2], [f64; 2]),
    lam: [f64; 2],
) -> [f64; 2] {
    let (fx, fy) = grad;
    let w = &fl.wind;
    let kg = cp.kg();
    [
        kg * fl.gx + lam[0] * (fx[0] + w.ux) + lam[1] * (fx[1] + w.vx),
        kg * fl.gy + lam[0] * (fy[0] + w.uy) + lam[1] * (fy[1] + w.vy),
    ]
}

/// The costate direction N(ψ) and denominator Den with λ = −(A4 − H)/Den · N
/// (eq. 2.18–2.20 and 2.65–2.66).
#[must_use]
pub fn costate_direction(
    form: Formulation,
    ts: &TerrainSample,
    w: &WindSample,
    v: f64,
    psi: f64,
) -> ([f64; 2], f64) {
    let (s, c) = psi.sin_cos();
    costate_direction_sc(form, ts, w, v, s, c)
}

/// [`costate_direction`] from (sin ψ, cos ψ).
fn costate_direction_sc(
    form: Formulation,
    ts: &TerrainSample,
    w: &WindSample,
    v: f64,
    s: f64,
    c: f64,
) -> ([f64; 2], f64) {
    match form {
        Formulation::Simplified => ([c, s], v + w.u * c + w.v * s),
        Formulation::LocalTangentPlane => {
            let (a1, a2) = a12(ts);
            let fxy = ts.fx * ts.fy;
            let n = [a1 * a1 * c, fxy * c - a2 * s];
            let den = v * a1 + a1 * a1 * w.u * c + fxy * w.v * c - a2 * w.v * s;
            (n, den)
        }
    }
}

/// The algebraic costates for a heading ψ and a Hamiltonian value H.
#[must_use]
pub fn costates(
    form: Formulation,
    cp: &CostParams,
    fl: &Fields,
    psi: f64,
    h: f64,
) -> ([f64; 2], f64) {
    let (n, den) = costate_direction(form, &fl.terrain, &fl.wind, cp.airspeed_mps, psi);
    let a = -(cp.a4(fl.g) - h) / den;
    ([a * n[0], a * n[1]], den)
}

/// The Hamiltonian H = A4 + λ·(F(ψ) + w) (eq. 2.7, 2.63) for any ψ and λ.
#[must_use]
pub fn hamiltonian(
    form: Formulation,
    cp: &CostParams,
    fl: &Fields,
    psi: f64,
    lam: [f64; 2],
) -> f64 {
    let f = air_velocity(form, &fl.terrain, cp.airspeed_mps, psi);
    cp.a4(fl.g) + lam[0] * (f[0] + fl.wind.u) + lam[1] * (f[1] + fl.wind.v)
}

/// H_x and H_y in closed form (eq. 2.23–2.24, 2.68–2.69 with the sign of λ̇ = −H_x).
#[must_use]
pub fn hamiltonian_gradient(
    form: Formulation,
    cp: &CostParams,
    fl: &Fields,
    psi: f64,
    lam: [f64; 2],
) -> [f64; 2] {
    let (s, c) = psi.sin_cos();
    hamiltonian_gradient_sc(form, cp, fl, s, c, lam)
}

pub(crate) fn hamiltonian_gradient_sc(
    form: Formulation,
    cp: &CostParams,
    fl: &Fields,
    s: f64,
    c: f64,
    lam: [f64; 2],
) -> [f64; 2] {
    let grad = air_velocity_gradient_sc(form, &fl.terrain, cp.airspeed_mps, s, c);
    hamiltonian_gradient_from(cp, fl, grad, lam)
}

/// Everything the integrator needs at one state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Rates {
    /// ẋ (north), m/s.
    pub north_dot: f64,
    /// ẏ (east), m/s.
    pub east_dot: f64,
    /// ψ̇ of the internal angle, rad/s.
    pub psi_dot: f64,
    /// Ḣ = K g_t (eq. 2.13, 2.15), 1/s in penalty units.
    pub h_dot: f64,
    /// λ̇ = −H_x evaluated with the *integrated* costates (a consistency check).
    pub lam_dot: [f64; 2],
    /// Running cost A4, penalty units.
    pub cost_rate: f64,
    /// H_ψψ = −λ·F (eq. 2.57–2.58, 2.80): must be ≥ 0 (Legendre-Clebsch).
    pub h_psi_psi: f64,
    /// H(ψ° + π) − H(ψ°) with the optimal costates: the Weierstrass excess at the
    /// opposite heading (eq. 2.60, 2.82 give (A4 − H)(1 − cos Δψ) ≥ 0, largest at π).
    pub weierstrass: f64,
    /// Den of the costates (airspeed along the heading plus wind): must stay > 0.
    pub den: f64,
    /// The algebraic costates λ = −(A4 − H)/Den · N.
    pub costates: [f64; 2],
}

/// Rates of the state (x, y, ψ, H, λ_int, J) at time t.
#[must_use]
pub fn rates(
    form: Formulation,
    cp: &CostParams,
    fl: &Fields,
    psi: f64,
    h: f64,
    lam_int: [f64; 2],
) -> Rates {
    let v = cp.airspeed_mps;
    let a4 = cp.a4(fl.g);
    let w = a4 - h;
    let kg = cp.kg();
    let wind = &fl.wind;
    let (s, c) = psi.sin_cos();
    let (n, den) = costate_direction_sc(form, &fl.terrain, wind, v, s, c);
    let la = -w / den;
    let lam = [la * n[0], la * n[1]];
    let f = air_velocity_sc(form, &fl.terrain, v, s, c);
    let north_dot = f[0] + wind.u;
    let east_dot = f[1] + wind.v;
    let h_psi_psi = -(lam[0] * f[0] + lam[1] * f[1]);
    // F(ψ° + π) = −F(ψ°) since F is linear in (cos ψ, sin ψ)
    let weierstrass = lam[0] * (-f[0] - f[0]) + lam[1] * (-f[1] - f[1]);
    // the D terms of the LTP gradient depend on the point only: computed once here
    let d = match form {
        Formulation::Simplified => None,
        Formulation::LocalTangentPlane => Some(d_terms(&fl.terrain, v)),
    };
    let grad_at = |s: f64, c: f64| match &d {
        Some(d) => gradient_from_d(d, s, c),
        None => ([0.0; 2], [0.0; 2]),
    };
    let psi_dot = match form {
        Formulation::Simplified => {
            // eq. 2.70–2.77, with K g_x read as K·penalty_per_m·g_x
            let r1 = kg * v * (fl.gy * c - fl.gx * s);
            let r2 = kg * (fl.gy * c - fl.gx * s) * c;
            let r3 = kg * (fl.gy * c - fl.gx * s) * s;
            let r4 = w * s * c;
            let r5 = -w * c * c;
            let r6 = w * s * s;
            let r7 = w;
            (r1 + r2 * wind.u
                + r3 * wind.v
                + r4 * (wind.ux - wind.vy)
                + r5 * wind.uy
                + r6 * wind.vx)
                / r7
        }
        Formulation::LocalTangentPlane => {
            let grad = grad_at(s, c);
            let hx = hamiltonian_gradient_from(cp, fl, grad, lam);
            let lam_dot = [-hx[0], -hx[1]];
            // F_ψ(ψ) = F(ψ + π/2) and its gradient likewise, since F is linear in (cos, sin):
            // (sin, cos)(ψ + π/2) = (cos ψ, −sin ψ)
            let fp = air_velocity_sc(form, &fl.terrain, v, c, -s);
            let (fpx, fpy) = grad_at(c, -s);
            let num = lam[0] * (fpx[0] * north_dot + fpy[0] * east_dot)
                + lam[1] * (fpx[1] * north_dot + fpy[1] * east_dot)
                + fp[0] * lam_dot[0]
                + fp[1] * lam_dot[1];
            -num / h_psi_psi
        }
    };
    let hx_int = hamiltonian_gradient_from(cp, fl, grad_at(s, c), lam_int);
    Rates {
        north_dot,
        east_dot,
        psi_dot,
        h_dot: kg * fl.gt,
        lam_dot: [-hx_int[0], -hx_int[1]],
        cost_rate: a4,
        h_psi_psi,
        weierstrass,
        den,
        costates: lam,
    }
}
/// The Hamiltonian's final value for a moving target (eq. 2.21, 2.67), from
/// H(t_f) = V_Tg (λ_x cos ψ_Tg + λ_y sin ψ_Tg) (eq. 2.12) with the algebraic costates:
/// H_f = V_Tg A4 (N·e) / (V_Tg N·e − Den), e = (cos ψ_Tg, sin ψ_Tg).
#[must_use]
pub fn final_hamiltonian(
    form: Formulation,
    cp: &CostParams,
    fl: &Fields,
    psi: f64,
    target_speed_mps: f64,
    target_heading_rad: f64,
) -> f64 {
    if target_speed_mps == 0.0 {
        return 0.0;
    }
    let (n, den) = costate_direction(form, &fl.terrain, &fl.wind, cp.airspeed_mps, psi);
    let (se, ce) = target_heading_rad.sin_cos();
    let ne = n[0] * ce + n[1] * se;
    target_speed_mps * cp.a4(fl.g) * ne / (target_speed_mps * ne - den)
}

/// The report's printed heading rate for the local tangent plane (eq. 2.36–2.54),
/// transcribed as printed, with `K g` read as `K·penalty_per_m·g`. Kept to test the
/// printed algebra; the integrator uses [`rates`].
#[must_use]
pub fn ltp_psi_dot_report(cp: &CostParams, fl: &Fields, psi: f64, h: f64) -> f64 {
    let ts = &fl.terrain;
    let (a1, a2) = a12(ts);
    let (fx, fy, fxx, fxy, fyy) = (ts.fx, ts.fy, ts.fxx, ts.fxy, ts.fyy);
    let (gx, gy) = (fl.gx, fl.gy);
    let (s, c) = psi.sin_cos();
    let v = cp.airspeed_mps;
    let k = cp.kg();
    let w = cp.a4(fl.g) - h;
    let wd = &fl.wind;
    let (a1s, a2s) = (a1 * a1, a2 * a2);
    let s1 = a1s * a2 * (a2 * gx * s + (gy + fx * fx * gy - gx * fx * fy) * c);
    let s2 = (fx * fy * fy * fxx - a1s * fy * fxy) * s + a2 * fy * fxx * c;
    let s3 = a1s * a1 * a2 * (a2 * gx * s + (gy + fx * fx * gy - gx * fx * fy) * c) * c;
    let s4 = a1 * a2 * (a1s * fx * fxy - fx * fx * fy * fxx + fy * fxx) * c * c
        + a1 * (a1s * fx * fxx - a1s * fy * fxy + 2.0 * fx * fy * fy * fxx) * s * c;
    let s5 = a1 * a2s * (a1s * gy - 2.0 * gx * fx * fy) * s * c
        + a1 * a2s * a2 * gx * s * s
        + a1 * a2 * (gx * fx * fx * fy * fy - a1s * fx * gy * fy) * c * c;
    let s6 = a1 * a2 * (fy * fxy - fx * fx * fy * fxy + a1s * fx * fyy) * c * c
        + a1 * (2.0 * fx * fy * fy * fxy + a1s * fx * fxy - a1s * fy * fyy) * s * c;
    let s7 = a1s * a1 * a2 * (a2 * s - fx * fy * c) * c;
    let s8 = a1s * a1s * a1 * a2 * c * c;
    let s9 = a1 * a2s * (2.0 * fx * fy * s * c - a2) + a1 * a2 * (a2s - fx * fx * fy * fy) * c * c;
    let s10 = a1s * a1 * a2 * (fx * fy * c - a2 * s) * c;
    let t1 = -k * v * s1 + v * w * s2;
    let t2 = -k * s3 + w * s4;
    let t3 = k * s5 + w * s6;
    let t4 = w * s7;
    let t5 = w * s8;
    let t6 = w * s9;
    let t7 = w * s10;
    let t8 = w * a1s * a1 * a2s;
    (t1 + t2 * wd.u + t3 * wd.v + t4 * wd.ux + t5 * wd.uy + t6 * wd.vx + t7 * wd.vy) / t8
}
