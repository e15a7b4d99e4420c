//! Hedged reference models: first order (rate channels) and second order (attitude and
//! altitude channels), with rate and acceleration limits and command feed-forward.

/// Second-order hedged reference model: `ÿ_rm = ν_rm − ν_h`,
/// `ẏ_des = clamp((ωn/2ζ)(y_c − y_rm) + ẏ_c, ±rate)`, `ν_rm = clamp(2ζωn(ẏ_des − ẏ_rm), ±acc) + ÿ_c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondOrder {
    /// Natural frequency, rad/s.
    pub wn: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Limit on ẏ_rm (units of y per s).
    pub rate_limit: f64,
    /// Limit on ν_rm before feed-forward (units of y per s²).
    pub accel_limit: f64,
    /// Wrap the command error to (−π, π] (angle channels).
    pub wrap: bool,
    /// Reference position.
    pub y: f64,
    /// Reference rate.
    pub y_dot: f64,
}

impl SecondOrder {
    /// Pseudo-control of the reference model at its current state.
    pub fn nu(&self, y_cmd: f64, y_dot_cmd: f64, y_ddot_cmd: f64) -> f64 {
        let mut err = y_cmd - self.y;
        if self.wrap {
            err = crate::math::wrap_pi(err);
        }
        let kd = 2.0 * self.zeta * self.wn;
        let ratio = self.wn / (2.0 * self.zeta);
        let ydes = (ratio * err + y_dot_cmd).clamp(-self.rate_limit, self.rate_limit);
        (kd * (ydes - self.y_dot)).clamp(-self.accel_limit, self.accel_limit) + y_ddot_cmd
    }

    /// Integrates one step with the hedged acceleration `nu_rm − nu_h`.
    pub fn advance(&mut self, dt: f64, nu_rm: f64, nu_h: f64) {
        let acc = nu_rm - nu_h;
        if !acc.is_finite() {
            return;
        }
        let new_rate = (self.y_dot + acc * dt).clamp(-self.rate_limit * 1.5, self.rate_limit * 1.5);
        self.y += 0.5 * (self.y_dot + new_rate) * dt;
        self.y_dot = new_rate;
        if self.wrap {
            self.y = crate::math::wrap_pi(self.y);
        }
    }
}

/// First-order hedged reference model: `ẏ_rm = ν_rm − ν_h`,
/// `ν_rm = clamp(k(y_c − y_rm) + ẏ_c, ±rate)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrder {
    /// Bandwidth, 1/s.
    pub k: f64,
    /// Limit on ν_rm (units of y per s).
    pub rate_limit: f64,
    /// Wrap the command error to (−π, π].
    pub wrap: bool,
    /// Reference value.
    pub y: f64,
}

impl FirstOrder {
    /// Pseudo-control of the reference model.
    pub fn nu(&self, y_cmd: f64, y_dot_cmd: f64) -> f64 {
        let mut err = y_cmd - self.y;
        if self.wrap {
            err = crate::math::wrap_pi(err);
        }
        (self.k * err + y_dot_cmd).clamp(-self.rate_limit, self.rate_limit)
    }

    /// Integrates one step with `nu_rm − nu_h`.
    pub fn advance(&mut self, dt: f64, nu_rm: f64, nu_h: f64) {
        let d = nu_rm - nu_h;
        if !d.is_finite() {
            return;
        }
        self.y += d * dt;
        if self.wrap {
            self.y = crate::math::wrap_pi(self.y);
        }
    }
}
