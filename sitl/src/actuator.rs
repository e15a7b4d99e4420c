//! Servo model: position limit, rate limit and first-order lag. The plant uses it for the
//! real surfaces; the autopilot runs its own copy as the hedge's actuator estimate.

use crate::airframe::ActuatorParams;

/// `x` limited to [lo, hi] with the semantics of [`f64::clamp`] (NaN passes through) but
/// without its `lo ≤ hi` assertion: a hot-path helper that cannot panic.
#[inline(always)]
fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if x < lo { lo } else { x };
    if x > hi { hi } else { x }
}

/// One servo's state and limits (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// Position limit, ± rad.
    pub limit_rad: f64,
    /// Rate limit, rad/s.
    pub rate_limit_rps: f64,
    /// Lag time constant, s.
    pub time_constant_s: f64,
    /// Current position, rad.
    pub position_rad: f64,
    /// Lag factor `1 − exp(−dt/τ)` cached for the last (dt, τ).
    lag_cache: (f64, f64, f64),
}

impl Actuator {
    /// A servo at a position (clamped to its limit).
    pub fn new(p: &ActuatorParams, position_rad: f64) -> Self {
        let limit_rad = p.limit_deg.to_radians();
        Self {
            limit_rad,
            rate_limit_rps: p.rate_limit_dps.to_radians(),
            time_constant_s: p.time_constant_s,
            position_rad: position_rad.clamp(-limit_rad, limit_rad),
            lag_cache: (f64::NAN, f64::NAN, 1.0),
        }
    }

    /// Advances the servo by `dt` toward a command; returns the new position. A non-finite
    /// command holds the position.
    #[inline(always)]
    pub fn step(&mut self, dt: f64, command_rad: f64) -> f64 {
        if !(command_rad.is_finite() && dt.is_finite() && dt > 0.0) {
            return self.position_rad;
        }
        let target = clamp(command_rad, -self.limit_rad, self.limit_rad);
        let err = target - self.position_rad;
        let lag_step = if self.time_constant_s > 1e-9 {
            let tau = self.time_constant_s;
            if self.lag_cache.0 != dt || self.lag_cache.1 != tau {
                self.lag_cache = (dt, tau, 1.0 - (-dt / tau).exp());
            }
            err * self.lag_cache.2
        } else {
            err
        };
        let max_step = self.rate_limit_rps * dt;
        self.position_rad = clamp(
            self.position_rad + clamp(lag_step, -max_step, max_step),
            -self.limit_rad,
            self.limit_rad,
        );
        self.position_rad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_and_rate() {
        let p = ActuatorParams {
            limit_deg: 20.0,
            rate_limit_dps: 100.0,
            time_constant_s: 0.0,
        };
        let mut a = Actuator::new(&p, 0.0);
        a.step(0.01, 1.0);
        assert!((a.position_rad - 1.0_f64.to_radians()).abs() < 1e-12);
        for _ in 0..100 {
            a.step(0.01, 1.0);
        }
        assert!((a.position_rad - 20f64.to_radians()).abs() < 1e-12);
        a.step(0.01, f64::NAN);
        assert!((a.position_rad - 20f64.to_radians()).abs() < 1e-12);
    }
}
