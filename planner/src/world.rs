//! Moving threats (eq. 2.9, 2.14), moving targets (eq. 2.10) and wind fields u, v with gradients.
//!
//! All positions are metres in the local north-east frame, velocities m/s, headings
//! radians from north toward east.

use crate::terrain::gaussian;

/// A moving threat: a Gaussian exposure bump f_T = A·exp(−r²/b) carried at constant
/// velocity (eq. 2.9), constant in the frame attached to it (eq. 2.14).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Threat {
    /// Centre at t = 0, m north.
    pub north_m: f64,
    /// Centre at t = 0, m east.
    pub east_m: f64,
    /// Peak penalty A, m (added to the terrain height in g = f + f_T).
    pub height_m: f64,
    /// Width parameter b, m².
    pub width_b_m2: f64,
    /// Speed V_T, m/s.
    pub speed_mps: f64,
    /// Heading ψ_T, rad from north toward east.
    pub heading_rad: f64,
}

/// The threat part of the penalty at a point and time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ThreatSample {
    /// f_T, m.
    pub f: f64,
    /// ∂f_T/∂north.
    pub fx: f64,
    /// ∂f_T/∂east.
    pub fy: f64,
    /// ∂f_T/∂t, m/s.
    pub ft: f64,
}

impl Threat {
    /// Refuses a threat that cannot be evaluated: a number that is not finite, or a width
    /// b that is not positive.
    ///
    /// # Errors
    /// What is wrong, for [`crate::ProblemError::Threat`].
    pub fn check(&self) -> Result<(), &'static str> {
        let values = [
            self.north_m,
            self.east_m,
            self.height_m,
            self.width_b_m2,
            self.speed_mps,
            self.heading_rad,
        ];
        if !values.iter().all(|x| x.is_finite()) {
            return Err("position, height, width, speed and heading must be finite");
        }
        if self.width_b_m2 <= 0.0 {
            return Err("width b must be positive");
        }
        Ok(())
    }

    /// Centre at time t, m (north, east).
    #[must_use]
    pub fn centre(&self, t_s: f64) -> (f64, f64) {
        (
            self.north_m + self.speed_mps * self.heading_rad.cos() * t_s,
            self.east_m + self.speed_mps * self.heading_rad.sin() * t_s,
        )
    }

    /// Penalty and its derivatives at a point and time. Since f_T depends on
    /// (x − x_T(t), y − y_T(t)), ∂f_T/∂t = −V_T (f_T,x cos ψ_T + f_T,y sin ψ_T) (eq. 2.15).
    #[must_use]
    pub fn sample(&self, north_m: f64, east_m: f64, t_s: f64) -> ThreatSample {
        let (cn, ce) = self.centre(t_s);
        let g = gaussian(north_m - cn, east_m - ce, self.height_m, self.width_b_m2);
        let ft = -self.speed_mps * (g.fx * self.heading_rad.cos() + g.fy * self.heading_rad.sin());
        ThreatSample {
            f: g.f,
            fx: g.fx,
            fy: g.fy,
            ft,
        }
    }
}

/// Sum of all threats at a point and time.
#[must_use]
pub fn threats_sample(threats: &[Threat], north_m: f64, east_m: f64, t_s: f64) -> ThreatSample {
    threats.iter().fold(ThreatSample::default(), |a, th| {
        let s = th.sample(north_m, east_m, t_s);
        ThreatSample {
            f: a.f + s.f,
            fx: a.fx + s.fx,
            fy: a.fy + s.fy,
            ft: a.ft + s.ft,
        }
    })
}

/// The target: a point moving at constant velocity (eq. 2.10); speed 0 is a fixed point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// Position at t = 0, m north.
    pub north_m: f64,
    /// Position at t = 0, m east.
    pub east_m: f64,
    /// Speed V_Tg, m/s.
    pub speed_mps: f64,
    /// Heading ψ_Tg, rad from north toward east.
    pub heading_rad: f64,
}

impl Target {
    /// A fixed target.
    #[must_use]
    pub fn fixed(north_m: f64, east_m: f64) -> Target {
        Target {
            north_m,
            east_m,
            speed_mps: 0.0,
            heading_rad: 0.0,
        }
    }

    /// Whether the target moves.
    #[must_use]
    pub fn is_moving(&self) -> bool {
        self.speed_mps != 0.0
    }

    /// Velocity, m/s (north, east).
    #[must_use]
    pub fn velocity(&self) -> (f64, f64) {
        (
            self.speed_mps * self.heading_rad.cos(),
            self.speed_mps * self.heading_rad.sin(),
        )
    }

    /// Position at time t, m (north, east).
    #[must_use]
    pub fn position(&self, t_s: f64) -> (f64, f64) {
        let (vn, ve) = self.velocity();
        (self.north_m + vn * t_s, self.east_m + ve * t_s)
    }
}

/// Wind and its gradient at a point: u north, v east (m/s), and ∂/∂north, ∂/∂east (1/s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WindSample {
    /// North component u, m/s.
    pub u: f64,
    /// East component v, m/s.
    pub v: f64,
    /// ∂u/∂north, 1/s.
    pub ux: f64,
    /// ∂u/∂east, 1/s.
    pub uy: f64,
    /// ∂v/∂north, 1/s.
    pub vx: f64,
    /// ∂v/∂east, 1/s.
    pub vy: f64,
}

/// A Gaussian vortex: stream function Ψ = S·exp(−r²/r_c²), u = ∂Ψ/∂east, v = −∂Ψ/∂north,
/// so the flow is divergence-free and turns clockwise seen from above for positive
/// `peak_speed_mps`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vortex {
    /// Centre, m north.
    pub north_m: f64,
    /// Centre, m east.
    pub east_m: f64,
    /// Core radius r_c, m.
    pub core_radius_m: f64,
    /// Largest wind speed (reached at r = r_c/√2), m/s; the sign sets the sense.
    pub peak_speed_mps: f64,
}

impl Vortex {
    fn sample(&self, north_m: f64, east_m: f64) -> WindSample {
        let rc2 = self.core_radius_m * self.core_radius_m;
        // peak |∇Ψ| = 2 S r / rc² · e^{-r²/rc²} at r = rc/√2 → S = peak · rc · √e / √2
        let s =
            self.peak_speed_mps * self.core_radius_m * (0.5f64).exp() / std::f64::consts::SQRT_2;
        let dx = north_m - self.north_m;
        let dy = east_m - self.east_m;
        let e = s * (-(dx * dx + dy * dy) / rc2).exp();
        let a = 2.0 / rc2;
        // Ψ_x = -a dx e, Ψ_y = -a dy e
        let u = -a * dy * e;
        let v = a * dx * e;
        WindSample {
            u,
            v,
            ux: a * a * dx * dy * e,
            uy: (-a + a * a * dy * dy) * e,
            vx: (a - a * a * dx * dx) * e,
            vy: -a * a * dx * dy * e,
        }
    }
}

/// A wind field: uniform part, a constant gradient (linear shear), and vortices.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Wind {
    /// Uniform north component at the origin, m/s.
    pub north_mps: f64,
    /// Uniform east component at the origin, m/s.
    pub east_mps: f64,
    /// Constant gradient [[∂u/∂north, ∂u/∂east], [∂v/∂north, ∂v/∂east]], 1/s.
    pub gradient_per_s: [[f64; 2]; 2],
    /// Vortices superposed on the linear field.
    pub vortices: Vec<Vortex>,
}

impl Wind {
    /// No wind.
    #[must_use]
    pub fn calm() -> Wind {
        Wind::default()
    }

    /// Refuses a field that cannot be evaluated: a number that is not finite, or a vortex
    /// whose core radius is not positive.
    ///
    /// # Errors
    /// What is wrong, for [`crate::ProblemError::Wind`].
    pub fn check(&self) -> Result<(), &'static str> {
        let uniform = [self.north_mps, self.east_mps];
        let gradient = self.gradient_per_s.iter().flatten();
        if !uniform.iter().chain(gradient).all(|x| x.is_finite()) {
            return Err("the uniform part and the gradient must be finite");
        }
        for v in &self.vortices {
            let values = [v.north_m, v.east_m, v.core_radius_m, v.peak_speed_mps];
            if !values.iter().all(|x| x.is_finite()) {
                return Err("a vortex's centre, core radius and peak speed must be finite");
            }
            if v.core_radius_m <= 0.0 {
                return Err("a vortex's core radius must be positive");
            }
        }
        Ok(())
    }

    /// Whether the field is identically zero.
    #[must_use]
    pub fn is_calm(&self) -> bool {
        self.north_mps == 0.0
            && self.east_mps == 0.0
            && self.gradient_per_s == [[0.0; 2]; 2]
            && self.vortices.is_empty()
    }

    /// Wind and gradient at a point.
    #[must_use]
    pub fn sample(&self, north_m: f64, east_m: f64) -> WindSample {
        let g = self.gradient_per_s;
        let base = WindSample {
            u: self.north_mps + g[0][0] * north_m + g[0][1] * east_m,
            v: self.east_mps + g[1][0] * north_m + g[1][1] * east_m,
            ux: g[0][0],
            uy: g[0][1],
            vx: g[1][0],
            vy: g[1][1],
        };
        self.vortices.iter().fold(base, |a, vx| {
            let s = vx.sample(north_m, east_m);
            WindSample {
                u: a.u + s.u,
                v: a.v + s.v,
                ux: a.ux + s.ux,
                uy: a.uy + s.uy,
                vx: a.vx + s.vx,
                vy: a.vy + s.vy,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wind_gradients_match_finite_differences() {
        let w = Wind {
            north_mps: 2.0,
            east_mps: -1.0,
            gradient_per_s: [[0.001, -0.002], [0.0005, 0.003]],
            vortices: vec![Vortex {
                north_m: 50.0,
                east_m: -20.0,
                core_radius_m: 80.0,
                peak_speed_mps: 6.0,
            }],
        };
        let h = 1e-3;
        for (n, e) in [(0.0, 0.0), (40.0, 10.0), (120.0, -60.0)] {
            let s = w.sample(n, e);
            let d =
                |a: WindSample, b: WindSample| ((a.u - b.u) / (2.0 * h), (a.v - b.v) / (2.0 * h));
            let (ux, vx) = d(w.sample(n + h, e), w.sample(n - h, e));
            let (uy, vy) = d(w.sample(n, e + h), w.sample(n, e - h));
            for (a, b) in [(s.ux, ux), (s.uy, uy), (s.vx, vx), (s.vy, vy)] {
                assert!((a - b).abs() < 1e-7, "{a} vs {b} at ({n},{e})");
            }
            // divergence-free vortex on top of the linear part
            assert!((s.ux + s.vy - 0.004).abs() < 1e-9);
        }
        // the vortex alone peaks at r = rc/√2 with the requested speed
        let v = w.vortices[0];
        let s = v.sample(v.north_m + v.core_radius_m / 2f64.sqrt(), v.east_m);
        assert!(((s.u * s.u + s.v * s.v).sqrt() - 6.0).abs() < 1e-9);
    }

    #[test]
    fn threat_time_derivative_matches_finite_difference() {
        let th = Threat {
            north_m: 10.0,
            east_m: 5.0,
            height_m: 20.0,
            width_b_m2: 900.0,
            speed_mps: 7.0,
            heading_rad: 0.7,
        };
        let (n, e, t, h) = (25.0, 12.0, 1.5, 1e-5);
        let s = th.sample(n, e, t);
        let fd = (th.sample(n, e, t + h).f - th.sample(n, e, t - h).f) / (2.0 * h);
        assert!(
            (s.ft - fd).abs() < 1e-6 * s.ft.abs().max(1.0),
            "{} vs {fd}",
            s.ft
        );
    }
}
