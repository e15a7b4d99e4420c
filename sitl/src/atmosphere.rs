//! International Standard Atmosphere (troposphere and lower stratosphere), scaled to the
//! aircraft's sea-level density.

/// Sea-level standard temperature, K.
const T0_K: f64 = 288.15;
/// Tropospheric lapse rate, K/m.
const LAPSE_KPM: f64 = 0.0065;
/// Tropopause altitude, m.
const TROPOPAUSE_M: f64 = 11_000.0;
/// Exponent g/(R·L) − 1 of the density law, with g0 = 9.80665 and R = 287.053.
const DENSITY_EXPONENT: f64 = 4.255_876;
/// Speed of sound at sea level, m/s.
pub const SEA_LEVEL_SOUND_MPS: f64 = 340.294;

/// Density ratio ρ/ρ0 at a geopotential altitude above mean sea level, m. Clamped to the
/// range −1 km … 20 km so any input gives a finite, positive value.
pub fn density_ratio(altitude_m: f64) -> f64 {
    let h = if altitude_m.is_finite() {
        altitude_m.clamp(-1000.0, 20_000.0)
    } else {
        0.0
    };
    if h <= TROPOPAUSE_M {
        (1.0 - LAPSE_KPM * h / T0_K).powf(DENSITY_EXPONENT)
    } else {
        let at_tp = (1.0 - LAPSE_KPM * TROPOPAUSE_M / T0_K).powf(DENSITY_EXPONENT);
        // Isothermal layer: scale height R·T/g with T = 216.65 K.
        at_tp * (-(h - TROPOPAUSE_M) / 6341.6).exp()
    }
}

/// Density ratio and its altitude derivative (1/m), one power evaluation.
pub fn density_ratio_and_gradient(altitude_m: f64) -> (f64, f64) {
    let h = if altitude_m.is_finite() {
        altitude_m.clamp(-1000.0, 20_000.0)
    } else {
        0.0
    };
    if h <= TROPOPAUSE_M {
        let base = 1.0 - LAPSE_KPM * h / T0_K;
        let s = base.powf(DENSITY_EXPONENT);
        (s, -s * DENSITY_EXPONENT * LAPSE_KPM / (T0_K * base))
    } else {
        let s = density_ratio(h);
        (s, -s / 6341.6)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_values() {
        assert!((density_ratio(0.0) - 1.0).abs() < 1e-12);
        // ISA: 1000 m → 1.1117 kg/m³, 5000 m → 0.7364 kg/m³.
        assert!((density_ratio(1000.0) * 1.225 - 1.1117).abs() < 2e-3);
        assert!((density_ratio(5000.0) * 1.225 - 0.7364).abs() < 2e-3);
        assert!(density_ratio(f64::NAN) > 0.0);
        assert!(density_ratio(1e9) > 0.0);
        let (s, ds) = density_ratio_and_gradient(1500.0);
        assert!((s - density_ratio(1500.0)).abs() < 1e-15);
        assert!((ds - (density_ratio(1500.5) - density_ratio(1499.5))).abs() < 1e-9);
    }
}
