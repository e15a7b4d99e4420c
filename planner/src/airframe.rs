//! The few airframe numbers the varying-speed 3-D formulation (eq. 4.27) needs: mass,
//! wing area, parabolic drag polar and the thrust limit, passed in by the caller (the
//! planner does not depend on the simulator crate).
//!
//! Drag is D = q S (C_D0 + k C_L²) with the lift of the reduced-order model balancing the
//! weight across the flight path, L = m g cos γ, so
//! D(V, γ) = a V² + b cos²γ / V², a = ½ ρ S C_D0, b = k (m g)² / (½ ρ S).

/// Point-mass airframe parameters, SI.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Airframe {
    /// Mass m, kg.
    pub mass_kg: f64,
    /// Wing reference area S, m².
    pub wing_area_m2: f64,
    /// Zero-lift drag coefficient C_D0.
    pub drag_0: f64,
    /// Induced drag factor k of C_D = C_D0 + k C_L².
    pub drag_induced_k: f64,
    /// Thrust T held at its maximum (eq. 4.27), N.
    pub max_thrust_n: f64,
    /// Air density ρ, kg/m³.
    pub density_kgpm3: f64,
    /// Gravity g, m/s².
    pub gravity_mps2: f64,
}

impl Airframe {
    /// The report's modified Pioneer as shipped in `config/aircraft/pioneer_gt.toml`
    /// (mass, S, C_D0, k, 250 N thrust limit, sea-level density, standard gravity).
    pub const PIONEER_GT: Airframe = Airframe {
        mass_kg: 65.4,
        wing_area_m2: 1.891,
        drag_0: 0.05758,
        drag_induced_k: 0.056371,
        max_thrust_n: 250.0,
        density_kgpm3: 1.225,
        gravity_mps2: 9.80665,
    };

    /// The coefficients (a, b) of D = a V² + b cos²γ / V².
    #[must_use]
    pub fn drag_coefficients(&self) -> (f64, f64) {
        let half_rho_s = 0.5 * self.density_kgpm3 * self.wing_area_m2;
        let w = self.mass_kg * self.gravity_mps2;
        (
            half_rho_s * self.drag_0,
            self.drag_induced_k * w * w / half_rho_s,
        )
    }

    /// Drag at airspeed V and flight-path angle γ, N.
    #[must_use]
    pub fn drag_n(&self, speed_mps: f64, gamma_rad: f64) -> f64 {
        let (a, b) = self.drag_coefficients();
        let c = gamma_rad.cos();
        a * speed_mps * speed_mps + b * c * c / (speed_mps * speed_mps)
    }

    /// The thrust that balances drag in level flight at `speed_mps`, N: with
    /// [`Airframe::max_thrust_n`] set to it the aircraft holds that speed on the level
    /// and loses speed climbing (the report's Table 5.1 behaviour).
    #[must_use]
    pub fn level_trim_thrust_n(&self, speed_mps: f64) -> f64 {
        self.drag_n(speed_mps, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pioneer_level_drag_is_plausible() {
        let a = Airframe::PIONEER_GT;
        // sitl.md: about 3.4 hp in level flight at 30 m/s
        let p_hp = a.level_trim_thrust_n(30.0) * 30.0 / 745.7;
        assert!((2.5..4.5).contains(&p_hp), "{p_hp} hp");
        assert!(a.drag_n(30.0, 0.3) < a.drag_n(30.0, 0.0));
    }
}
