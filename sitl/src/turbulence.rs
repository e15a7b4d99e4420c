//! Dryden turbulence (MIL-F-8785C low-altitude forming filters) from a seeded generator.
//!
//! Filters (V airspeed, L scale lengths, σ intensities):
//! `H_u = σ_u·√(2L_u/(πV))/(1 + (L_u/V)s)`,
//! `H_v = σ_v·√(L_v/(πV))·(1 + √3(L_v/V)s)/(1 + (L_v/V)s)²`, `H_w` likewise.
//! The first-order channel is discretised exactly (stationary variance σ² whatever the
//! step); the second-order channels as a cascade of two exact first-order lags with a
//! zero-order-hold coupling (error of order dt·V/L). Gusts are in body axes, m/s.
//! Low altitude (below 1000 ft): `L_w = h`, `L_u = L_v = h/(0.177 + 0.000823h)^1.2`,
//! `σ_w = 0.1·W20`, `σ_u = σ_v = σ_w/(0.177 + 0.000823h)^0.4`, h in ft (floored at 10 ft and
//! capped at 1000 ft).

use nalgebra::Vector3;
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

const FT: f64 = 0.3048;

/// Turbulence settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurbulenceParams {
    /// Wind speed at 20 ft, m/s: 15 kt (7.7 m/s) light, 30 kt (15.4 m/s) moderate,
    /// 45 kt (23.2 m/s) severe. 0 turns turbulence off.
    pub wind_at_20ft_mps: f64,
}

impl TurbulenceParams {
    /// Light turbulence (W20 = 15 kt).
    pub const LIGHT: Self = Self {
        wind_at_20ft_mps: 15.0 * 0.514_444,
    };
    /// Moderate turbulence (W20 = 30 kt).
    pub const MODERATE: Self = Self {
        wind_at_20ft_mps: 30.0 * 0.514_444,
    };
    /// Severe turbulence (W20 = 45 kt).
    pub const SEVERE: Self = Self {
        wind_at_20ft_mps: 45.0 * 0.514_444,
    };
}

/// Intensities and scale lengths at an altitude (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrydenScales {
    /// σ_u, σ_v, σ_w, m/s.
    pub sigma_mps: [f64; 3],
    /// L_u, L_v, L_w, m.
    pub length_m: [f64; 3],
}

/// MIL-F-8785C low-altitude intensities and scale lengths.
pub fn dryden_scales(p: &TurbulenceParams, altitude_m: f64) -> DrydenScales {
    let h = (altitude_m / FT).clamp(10.0, 1000.0);
    let base = 0.177 + 0.000823 * h;
    let lw = h * FT;
    let luv = h / base.powf(1.2) * FT;
    let sw = 0.1 * p.wind_at_20ft_mps.max(0.0);
    let suv = sw / base.powf(0.4);
    DrydenScales {
        sigma_mps: [suv, suv, sw],
        length_m: [luv, luv, lw],
    }
}

/// `exp(−x)`; for the tiny arguments of a plant step (x < 1e-3) a 4-term series, exact
/// to double precision.
#[inline]
fn exp_neg(x: f64) -> f64 {
    if (0.0..1e-3).contains(&x) {
        1.0 - x * (1.0 - x * (0.5 - x / 6.0))
    } else {
        (-x).exp()
    }
}

/// Dryden gust generator state.
#[derive(Debug, Clone)]
pub struct Dryden {
    params: TurbulenceParams,
    rng: ChaCha8Rng,
    spare: Option<f64>,
    scales: DrydenScales,
    /// 1/L_u and 1/L_w of `scales` (the plant steps faster than they change).
    inv_length_u_w: (f64, f64),
    scales_altitude_m: f64,
    u: f64,
    v1: f64,
    v2: f64,
    w1: f64,
    w2: f64,
}

impl Dryden {
    /// A generator with its own seeded stream.
    pub fn new(params: TurbulenceParams, seed: u64) -> Self {
        Self {
            params,
            rng: ChaCha8Rng::seed_from_u64(seed),
            spare: None,
            scales: dryden_scales(&params, 0.0),
            inv_length_u_w: (0.0, 0.0),
            scales_altitude_m: f64::NAN,
            u: 0.0,
            v1: 0.0,
            v2: 0.0,
            w1: 0.0,
            w2: 0.0,
        }
    }

    /// Settings in use.
    pub fn params(&self) -> &TurbulenceParams {
        &self.params
    }

    #[inline]
    fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // Box–Muller from two uniforms (first in (0, 1]); both outputs used.
        let a: f64 = 1.0 - self.rng.random::<f64>();
        let b: f64 = self.rng.random::<f64>();
        let r = (-2.0 * a.ln()).sqrt();
        let (s, c) = crate::math::sin_cos_turns(b);
        self.spare = Some(r * s);
        r * c
    }

    /// Advances by `dt` at an airspeed and altitude; returns the body-axis gust, m/s.
    pub fn step(&mut self, dt: f64, airspeed_mps: f64, altitude_m: f64) -> Vector3<f64> {
        if self.params.wind_at_20ft_mps <= 0.0 || !(dt.is_finite() && dt > 0.0) {
            return Vector3::zeros();
        }
        let v = if airspeed_mps.is_finite() {
            airspeed_mps.max(1.0)
        } else {
            1.0
        };
        // Scales change slowly with altitude: refresh when it moved by 1 m.
        let near = (altitude_m - self.scales_altitude_m).abs() < 1.0; // false for NaN
        if !near {
            self.scales = dryden_scales(&self.params, altitude_m);
            self.inv_length_u_w = (1.0 / self.scales.length_m[0], 1.0 / self.scales.length_m[2]);
            self.scales_altitude_m = altitude_m;
        }
        let s = self.scales;
        let n_u = self.normal();
        let n_v = self.normal();
        let n_w = self.normal();
        // u: exact AR(1) with stationary σ_u (L_v = L_u: the v channel shares `au`).
        // dt·V/L by a multiplication: the gust feeds the first RK4 stage, so its divisions
        // sit on the step's dependency chain.
        let (inv_lu, inv_lw) = self.inv_length_u_w;
        let au = exp_neg(dt * v * inv_lu);
        self.u = au * self.u + s.sigma_mps[0] * (1.0 - au * au).sqrt() * n_u;
        // v, w: (1 + √3τs)/(1 + τs)² = √3 + (1 − √3)/(1 + τs) applied after 1/(1 + τs):
        // x1 = lag(noise), x2 = lag(x1), gust = √3·x1 + (1 − √3)·x2. Driving noise of
        // intensity τσ² gives the output variance σ² (x1 then has variance σ²/2).
        let sqrt3 = 3f64.sqrt();
        let second = |x1: &mut f64, x2: &mut f64, sigma: f64, a: f64, n: f64| -> f64 {
            let x1_old = *x1;
            // White noise of intensity N = τσ² through 1/(1+τs): stationary variance σ²/2.
            *x1 = a * *x1 + sigma * (0.5 * (1.0 - a * a)).sqrt() * n;
            *x2 = a * *x2 + (1.0 - a) * x1_old;
            sqrt3 * *x1 + (1.0 - sqrt3) * *x2
        };
        let (mut v1, mut v2, mut w1, mut w2) = (self.v1, self.v2, self.w1, self.w2);
        let aw = exp_neg(dt * v * inv_lw);
        let gv = second(&mut v1, &mut v2, s.sigma_mps[1], au, n_v);
        let gw = second(&mut w1, &mut w2, s.sigma_mps[2], aw, n_w);
        self.v1 = v1;
        self.v2 = v2;
        self.w1 = w1;
        self.w2 = w2;
        Vector3::new(self.u, gv, gw)
    }
}
