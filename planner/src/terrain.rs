//! Terrain models: the height field f(north, east) with its first and second derivatives.
//!
//! Coordinates are a local north-east frame in metres (x = north, y = east, as in the
//! report); heights are metres. [`Hills`] is the report's analytic terrain (eq. 5.1) with
//! exact derivatives; [`crate::grid::GridTerrain`] is gridded (real) terrain.

/// Height and derivatives of a terrain (or penalty) field at one point.
///
/// `f` is in metres; `fx = ∂f/∂north`, `fy = ∂f/∂east` are slopes (m/m); the second
/// derivatives are in 1/m.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TerrainSample {
    /// Height, m.
    pub f: f64,
    /// ∂f/∂north.
    pub fx: f64,
    /// ∂f/∂east.
    pub fy: f64,
    /// ∂²f/∂north², 1/m.
    pub fxx: f64,
    /// ∂²f/∂north∂east, 1/m.
    pub fxy: f64,
    /// ∂²f/∂east², 1/m.
    pub fyy: f64,
}

impl TerrainSample {
    /// Sum of two samples (superposition of fields).
    #[must_use]
    pub fn plus(self, o: TerrainSample) -> TerrainSample {
        TerrainSample {
            f: self.f + o.f,
            fx: self.fx + o.fx,
            fy: self.fy + o.fy,
            fxx: self.fxx + o.fxx,
            fxy: self.fxy + o.fxy,
            fyy: self.fyy + o.fyy,
        }
    }
}

/// A rectangle of the local north-east frame, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extent {
    /// Southern edge, m north of the origin.
    pub north_min_m: f64,
    /// Northern edge, m.
    pub north_max_m: f64,
    /// Western edge, m east of the origin.
    pub east_min_m: f64,
    /// Eastern edge, m.
    pub east_max_m: f64,
}

impl Extent {
    /// Whether the point lies inside (edges included).
    #[must_use]
    pub fn contains(&self, north_m: f64, east_m: f64) -> bool {
        north_m >= self.north_min_m
            && north_m <= self.north_max_m
            && east_m >= self.east_min_m
            && east_m <= self.east_max_m
    }
}

/// A terrain height field with derivatives up to second order.
pub trait Terrain {
    /// Height and derivatives at a point of the local frame (metres).
    fn sample(&self, north_m: f64, east_m: f64) -> TerrainSample;

    /// The height alone, m: `sample(..).f`, which a field may compute more cheaply
    /// (the global stage's grid needs no derivatives in the simplified formulation).
    fn height(&self, north_m: f64, east_m: f64) -> f64 {
        self.sample(north_m, east_m).f
    }

    /// Where the field is defined; `None` means everywhere. Runs that leave it are ended.
    fn extent(&self) -> Option<Extent> {
        None
    }
}

/// A flat plane of constant height.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Flat {
    /// Height of the plane, m.
    pub height_m: f64,
}

impl Terrain for Flat {
    fn sample(&self, _north_m: f64, _east_m: f64) -> TerrainSample {
        TerrainSample {
            f: self.height_m,
            ..TerrainSample::default()
        }
    }
}

/// One Gaussian hill f = A·exp(−r²/b) (report eq. 5.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hill {
    /// Centre, m north.
    pub north_m: f64,
    /// Centre, m east.
    pub east_m: f64,
    /// Amplitude A, m (may be negative for a valley).
    pub height_m: f64,
    /// Width parameter b, m² (the hill's 1/e radius is √b).
    pub width_b_m2: f64,
}

impl Hill {
    /// Exact height and derivatives at a point.
    #[must_use]
    #[inline]
    pub fn sample(&self, north_m: f64, east_m: f64) -> TerrainSample {
        gaussian(
            north_m - self.north_m,
            east_m - self.east_m,
            self.height_m,
            self.width_b_m2,
        )
    }
}

/// A·exp(−(dx²+dy²)/b) and its exact derivatives with respect to dx, dy.
#[must_use]
#[inline]
pub fn gaussian(dx: f64, dy: f64, a: f64, b: f64) -> TerrainSample {
    let f = a * (-(dx * dx + dy * dy) / b).exp();
    let inv_b = 1.0 / b;
    let gx = -2.0 * dx * inv_b;
    let gy = -2.0 * dy * inv_b;
    TerrainSample {
        f,
        fx: gx * f,
        fy: gy * f,
        fxx: (gx * gx - 2.0 * inv_b) * f,
        fxy: gx * gy * f,
        fyy: (gy * gy - 2.0 * inv_b) * f,
    }
}

/// A base plane plus a sum of Gaussian hills: the report's generic terrain.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Hills {
    /// Height of the plane under the hills, m.
    pub base_height_m: f64,
    /// The hills, superposed.
    pub hills: Vec<Hill>,
}

impl Terrain for Hills {
    fn sample(&self, north_m: f64, east_m: f64) -> TerrainSample {
        let base = TerrainSample {
            f: self.base_height_m,
            ..TerrainSample::default()
        };
        let mut hills = self.hills.iter();
        match hills.next() {
            // 0 + x = x: on a zero base the sum starts at the first hill (the same sum)
            Some(first) if self.base_height_m == 0.0 => hills
                .fold(first.sample(north_m, east_m), |acc, h| {
                    acc.plus(h.sample(north_m, east_m))
                }),
            _ => self
                .hills
                .iter()
                .fold(base, |acc, h| acc.plus(h.sample(north_m, east_m))),
        }
    }

    // the same sum as `sample(..).f`, term by term, without the derivatives
    fn height(&self, north_m: f64, east_m: f64) -> f64 {
        let f = |h: &Hill| {
            let (dx, dy) = (north_m - h.north_m, east_m - h.east_m);
            h.height_m * (-(dx * dx + dy * dy) / h.width_b_m2).exp()
        };
        let mut hills = self.hills.iter();
        match hills.next() {
            Some(first) if self.base_height_m == 0.0 => hills.fold(f(first), |acc, h| acc + f(h)),
            _ => self
                .hills
                .iter()
                .fold(self.base_height_m, |acc, h| acc + f(h)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of f and of its first derivatives must match the closed forms.
    fn check_derivatives(t: &dyn Terrain, n: f64, e: f64, h: f64, tol: f64) {
        let s = t.sample(n, e);
        let pn = t.sample(n + h, e);
        let mn = t.sample(n - h, e);
        let pe = t.sample(n, e + h);
        let me = t.sample(n, e - h);
        let fd = |a: f64, b: f64| (a - b) / (2.0 * h);
        let pairs = [
            (s.fx, fd(pn.f, mn.f), "fx"),
            (s.fy, fd(pe.f, me.f), "fy"),
            (s.fxx, fd(pn.fx, mn.fx), "fxx"),
            (s.fxy, fd(pe.fx, me.fx), "fxy"),
            (s.fxy, fd(pn.fy, mn.fy), "fyx"),
            (s.fyy, fd(pe.fy, me.fy), "fyy"),
        ];
        for (exact, approx, name) in pairs {
            let scale = exact.abs().max(approx.abs()).max(1e-12);
            assert!(
                (exact - approx).abs() <= tol * scale + 1e-12,
                "{name} at ({n},{e}): closed form {exact} vs FD {approx}"
            );
        }
    }

    #[test]
    fn hills_height_is_the_samples_height_to_the_bit() {
        let t = Hills {
            base_height_m: 0.0,
            hills: vec![
                Hill {
                    north_m: 10.0,
                    east_m: -5.0,
                    height_m: 12.0,
                    width_b_m2: 900.0,
                },
                Hill {
                    north_m: -30.0,
                    east_m: 25.0,
                    height_m: 7.5,
                    width_b_m2: 400.0,
                },
            ],
        };
        let raised = Hills {
            base_height_m: 3.0,
            ..t.clone()
        };
        for (n, e) in [(0.0, 0.0), (12.3, -4.4), (-31.0, 20.0), (200.0, 1.0)] {
            assert_eq!(t.height(n, e).to_bits(), t.sample(n, e).f.to_bits());
            assert_eq!(
                raised.height(n, e).to_bits(),
                raised.sample(n, e).f.to_bits()
            );
        }
    }

    #[test]
    fn hill_derivatives_match_finite_differences() {
        let t = Hills {
            base_height_m: 3.0,
            hills: vec![
                Hill {
                    north_m: 100.0,
                    east_m: 0.0,
                    height_m: 15.0,
                    width_b_m2: 900.0,
                },
                Hill {
                    north_m: 140.0,
                    east_m: 30.0,
                    height_m: -7.0,
                    width_b_m2: 400.0,
                },
            ],
        };
        for (n, e) in [(80.0, 10.0), (100.0, 0.0), (120.0, 25.0), (150.0, -20.0)] {
            check_derivatives(&t, n, e, 1e-3, 1e-5);
        }
    }
}
