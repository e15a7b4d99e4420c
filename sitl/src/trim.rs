//! Trim (steady wings-level flight, level or climbing) and numerical linearisation with the
//! classical modes.

use nalgebra::{Matrix3, Matrix4, SMatrix, Vector3, linalg::Schur};

use crate::dynamics::{AirMotion, Effectors, Model, State};
use crate::math::{quat_from_euler, quat_to_euler};

/// What to trim for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrimRequest {
    /// True airspeed, m/s (calm air).
    pub airspeed_mps: f64,
    /// Altitude, m.
    pub altitude_m: f64,
    /// Rate of climb, m/s (0 = level).
    pub climb_rate_mps: f64,
    /// Heading of the trimmed state, rad.
    pub heading_rad: f64,
}

impl TrimRequest {
    /// Level flight at a speed and altitude, heading north.
    pub fn level(airspeed_mps: f64, altitude_m: f64) -> Self {
        Self {
            airspeed_mps,
            altitude_m,
            climb_rate_mps: 0.0,
            heading_rad: 0.0,
        }
    }
}

/// A trimmed flight condition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trim {
    /// Angle of attack, rad.
    pub alpha_rad: f64,
    /// Elevator, rad (+ trailing edge down).
    pub elevator_rad: f64,
    /// Thrust, N.
    pub thrust_n: f64,
    /// Throttle fraction of the available thrust, [0, 1].
    pub throttle: f64,
    /// Pitch attitude, rad.
    pub theta_rad: f64,
    /// Flight path angle, rad.
    pub gamma_rad: f64,
    /// Full plant state at trim (position `(0, 0, -altitude)`).
    pub state: State,
    /// Effectors at trim.
    pub effectors: Effectors,
    /// Largest remaining acceleration residual, m/s² or rad/s².
    pub residual: f64,
}

/// Why a trim could not be found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrimError {
    /// The request itself is unusable.
    #[error("trim request: {0}")]
    BadRequest(&'static str),
    /// Newton's method did not converge.
    #[error("trim did not converge (residual {residual:.3e})")]
    NoConvergence {
        /// Largest residual reached.
        residual: f64,
    },
    /// A trim exists only outside the airframe's limits.
    #[error("trim needs {what} = {value:.4} beyond its limit {limit:.4}")]
    OutOfLimits {
        /// Which quantity (`alpha_deg`, `elevator_deg`, `thrust_n`).
        what: &'static str,
        /// The value the solution needs.
        value: f64,
        /// The limit.
        limit: f64,
    },
}

fn trim_state(v: f64, alpha: f64, gamma: f64, thrust: f64, req: &TrimRequest) -> State {
    State {
        position_ned_m: Vector3::new(0.0, 0.0, -req.altitude_m),
        velocity_body_mps: Vector3::new(v * alpha.cos(), 0.0, v * alpha.sin()),
        rates_body_rps: Vector3::zeros(),
        attitude: quat_from_euler(0.0, alpha + gamma, req.heading_rad),
        thrust_n: thrust,
    }
}

fn residual(model: &Model, req: &TrimRequest, gamma: f64, x: &Vector3<f64>) -> Vector3<f64> {
    let s = trim_state(req.airspeed_mps, x[0], gamma, x[2], req);
    let e = Effectors {
        elevator_rad: x[1],
        aileron_rad: 0.0,
        rudder_rad: 0.0,
        thrust_command_n: x[2],
    };
    let (d, _) = model.derivatives(&s, &e, &AirMotion::default());
    Vector3::new(
        d.velocity_body_mps.x,
        d.velocity_body_mps.z,
        d.rates_body_rps.y,
    )
}

/// Solves for α, δe and thrust in steady wings-level flight at zero sideslip.
pub fn trim(model: &Model, req: &TrimRequest) -> Result<Trim, TrimError> {
    let v = req.airspeed_mps;
    if !(v.is_finite() && v > 1.0) {
        return Err(TrimError::BadRequest("airspeed must be finite and > 1 m/s"));
    }
    if !req.altitude_m.is_finite() || !req.heading_rad.is_finite() {
        return Err(TrimError::BadRequest("altitude and heading must be finite"));
    }
    if !(req.climb_rate_mps.is_finite() && req.climb_rate_mps.abs() < v) {
        return Err(TrimError::BadRequest(
            "climb rate must be finite and below the airspeed",
        ));
    }
    let gamma = (req.climb_rate_mps / v).asin();
    let p = &model.params;
    let a = &p.aero;
    let qs = 0.5 * model.density(req.altitude_m) * v * v * p.geometry.wing_area_m2;
    let weight = p.mass.mass_kg * p.environment.gravity_mps2;
    // Initial guess from the linear lift and moment balance.
    let cl = weight * gamma.cos() / qs;
    let det = a.lift_alpha_per_rad * a.pitch_de_per_rad - a.lift_de_per_rad * a.pitch_alpha_per_rad;
    let (alpha0, de0) = if det.abs() > 1e-9 {
        (
            ((cl - a.lift_0) * a.pitch_de_per_rad + a.lift_de_per_rad * a.pitch_0) / det,
            (-a.pitch_0 * a.lift_alpha_per_rad - (cl - a.lift_0) * a.pitch_alpha_per_rad) / det,
        )
    } else {
        (0.05, 0.0)
    };
    let t0 = qs * (a.drag_0 + a.drag_induced_k * cl * cl) + weight * gamma.sin();
    let mut x = Vector3::new(alpha0.clamp(-0.3, 0.3), de0.clamp(-0.5, 0.5), t0);
    let mut r = residual(model, req, gamma, &x);
    let steps = Vector3::new(1e-7, 1e-7, 1e-5 * weight.max(1.0));
    let mut best = f64::INFINITY;
    for _ in 0..60 {
        let norm = r.amax();
        best = best.min(norm);
        if norm < 1e-11 {
            break;
        }
        let mut jac = Matrix3::zeros();
        for j in 0..3 {
            let mut xp = x;
            let mut xm = x;
            xp[j] += steps[j];
            xm[j] -= steps[j];
            let col = (residual(model, req, gamma, &xp) - residual(model, req, gamma, &xm))
                / (2.0 * steps[j]);
            jac.set_column(j, &col);
        }
        let Some(dx) = jac.lu().solve(&(-r)) else {
            return Err(TrimError::NoConvergence { residual: norm });
        };
        // Damped step: never move α or δe more than 0.1 rad at once.
        let scale = (0.1 / dx[0].abs().max(dx[1].abs()).max(1e-12)).min(1.0);
        x += dx * scale;
        if !x.iter().all(|z| z.is_finite()) {
            return Err(TrimError::NoConvergence { residual: best });
        }
        r = residual(model, req, gamma, &x);
    }
    let res = r.amax();
    if !res.is_finite() || res > 1e-8 {
        return Err(TrimError::NoConvergence { residual: res });
    }
    let alpha = x[0];
    let de = x[1];
    let thrust = x[2];
    let lim_e = p.actuators.elevator.limit_deg.to_radians();
    if de.abs() > lim_e {
        return Err(TrimError::OutOfLimits {
            what: "elevator_deg",
            value: de.to_degrees(),
            limit: p.actuators.elevator.limit_deg,
        });
    }
    if alpha.abs() > model.params.aero.stall_alpha_deg.to_radians() {
        return Err(TrimError::OutOfLimits {
            what: "alpha_deg",
            value: alpha.to_degrees(),
            limit: p.aero.stall_alpha_deg,
        });
    }
    let tmax = model.max_thrust(req.altitude_m);
    if !(0.0..=tmax).contains(&thrust) {
        return Err(TrimError::OutOfLimits {
            what: "thrust_n",
            value: thrust,
            limit: tmax,
        });
    }
    Ok(Trim {
        alpha_rad: alpha,
        elevator_rad: de,
        thrust_n: thrust,
        throttle: thrust / tmax,
        theta_rad: alpha + gamma,
        gamma_rad: gamma,
        state: trim_state(v, alpha, gamma, thrust, req),
        effectors: Effectors {
            elevator_rad: de,
            aileron_rad: 0.0,
            rudder_rad: 0.0,
            thrust_command_n: thrust,
        },
        residual: res,
    })
}

/// Number of states of the linear model: north, east, down, u, v, w, p, q, r, φ, θ, ψ, thrust.
pub const LINEAR_STATES: usize = 13;
/// Number of inputs of the linear model: δe, δa, δr, thrust command.
pub const LINEAR_INPUTS: usize = 4;

/// A linear model `ẋ = A·x + B·u` about a trim, Euler-angle attitude.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearisation {
    /// State matrix over [`LINEAR_STATES`].
    pub a: SMatrix<f64, LINEAR_STATES, LINEAR_STATES>,
    /// Input matrix over [`LINEAR_INPUTS`].
    pub b: SMatrix<f64, LINEAR_STATES, LINEAR_INPUTS>,
}

fn euler_state_derivative(
    model: &Model,
    y: &[f64; LINEAR_STATES],
    u: &[f64; LINEAR_INPUTS],
) -> [f64; LINEAR_STATES] {
    let s = State {
        position_ned_m: Vector3::new(y[0], y[1], y[2]),
        velocity_body_mps: Vector3::new(y[3], y[4], y[5]),
        rates_body_rps: Vector3::new(y[6], y[7], y[8]),
        attitude: quat_from_euler(y[9], y[10], y[11]),
        thrust_n: y[12],
    };
    let e = Effectors {
        elevator_rad: u[0],
        aileron_rad: u[1],
        rudder_rad: u[2],
        thrust_command_n: u[3],
    };
    let (d, _) = model.derivatives(&s, &e, &AirMotion::default());
    let (phi, theta) = (y[9], y[10]);
    let (p, q, r) = (y[6], y[7], y[8]);
    let (sp, cp) = phi.sin_cos();
    let ct = theta.cos();
    let tt = theta.tan();
    [
        d.position_ned_m.x,
        d.position_ned_m.y,
        d.position_ned_m.z,
        d.velocity_body_mps.x,
        d.velocity_body_mps.y,
        d.velocity_body_mps.z,
        d.rates_body_rps.x,
        d.rates_body_rps.y,
        d.rates_body_rps.z,
        p + (q * sp + r * cp) * tt,
        q * cp - r * sp,
        (q * sp + r * cp) / ct,
        d.thrust_n,
    ]
}

/// Central-difference linearisation about a state and effector setting.
pub fn linearise(model: &Model, state: &State, effectors: &Effectors) -> Linearisation {
    let e = quat_to_euler(&state.attitude);
    let y0 = [
        state.position_ned_m.x,
        state.position_ned_m.y,
        state.position_ned_m.z,
        state.velocity_body_mps.x,
        state.velocity_body_mps.y,
        state.velocity_body_mps.z,
        state.rates_body_rps.x,
        state.rates_body_rps.y,
        state.rates_body_rps.z,
        e[0],
        e[1],
        e[2],
        state.thrust_n,
    ];
    let u0 = [
        effectors.elevator_rad,
        effectors.aileron_rad,
        effectors.rudder_rad,
        effectors.thrust_command_n,
    ];
    let mut a = SMatrix::<f64, LINEAR_STATES, LINEAR_STATES>::zeros();
    let mut b = SMatrix::<f64, LINEAR_STATES, LINEAR_INPUTS>::zeros();
    for j in 0..LINEAR_STATES {
        let h = 1e-5 * y0[j].abs().max(1.0);
        let mut yp = y0;
        let mut ym = y0;
        yp[j] += h;
        ym[j] -= h;
        let fp = euler_state_derivative(model, &yp, &u0);
        let fm = euler_state_derivative(model, &ym, &u0);
        for i in 0..LINEAR_STATES {
            a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    for j in 0..LINEAR_INPUTS {
        let h = 1e-5 * u0[j].abs().max(1.0);
        let mut up = u0;
        let mut um = u0;
        up[j] += h;
        um[j] -= h;
        let fp = euler_state_derivative(model, &y0, &up);
        let fm = euler_state_derivative(model, &y0, &um);
        for i in 0..LINEAR_STATES {
            b[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    Linearisation { a, b }
}

/// Natural frequency and damping of an oscillatory (or real-pair) mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModePair {
    /// Natural frequency, rad/s.
    pub wn: f64,
    /// Damping ratio (> 1 when the pair is real).
    pub zeta: f64,
}

/// The classical modes of a linear model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Modes {
    /// Short period.
    pub short_period: ModePair,
    /// Phugoid.
    pub phugoid: ModePair,
    /// Dutch roll.
    pub dutch_roll: ModePair,
    /// Roll subsidence time constant, s.
    pub roll_tau_s: f64,
    /// Spiral mode eigenvalue, 1/s (positive: unstable).
    pub spiral_lambda: f64,
    /// Longitudinal eigenvalues (re, im) of [u, w, q, θ].
    pub longitudinal: [(f64, f64); 4],
    /// Lateral eigenvalues (re, im) of [v, p, r, φ].
    pub lateral: [(f64, f64); 4],
}

/// Why the modes could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ModesError {
    /// The linear model holds NaN or infinity.
    #[error("linear model is not finite")]
    NotFinite,
    /// The eigenvalue iteration did not converge.
    #[error("eigenvalue iteration did not converge")]
    NoConvergence,
}

fn eig4(m: &Matrix4<f64>) -> Result<[(f64, f64); 4], ModesError> {
    if !m.iter().all(|x| x.is_finite()) {
        return Err(ModesError::NotFinite);
    }
    let schur = Schur::try_new(*m, 1e-14, 10_000).ok_or(ModesError::NoConvergence)?;
    let ev = schur.complex_eigenvalues();
    Ok([
        (ev[0].re, ev[0].im),
        (ev[1].re, ev[1].im),
        (ev[2].re, ev[2].im),
        (ev[3].re, ev[3].im),
    ])
}

fn pair((a, ai): (f64, f64), (b, bi): (f64, f64)) -> ModePair {
    // Product and sum of the pair (real for a conjugate or real pair).
    let prod = a * b - ai * bi;
    let sum = a + b;
    let wn = prod.abs().sqrt();
    let zeta = if wn > 0.0 { -sum / (2.0 * wn) } else { 0.0 };
    ModePair { wn, zeta }
}

fn sub4(a: &SMatrix<f64, LINEAR_STATES, LINEAR_STATES>, idx: [usize; 4]) -> Matrix4<f64> {
    Matrix4::from_fn(|i, j| a[(idx[i], idx[j])])
}

/// Extracts the classical modes from the decoupled longitudinal [u, w, q, θ] and lateral
/// [v, p, r, φ] blocks of a wings-level linearisation.
pub fn modes(lin: &Linearisation) -> Result<Modes, ModesError> {
    let mut lon = eig4(&sub4(&lin.a, [3, 5, 7, 10]))?;
    let mut lat = eig4(&sub4(&lin.a, [4, 6, 8, 9]))?;
    let mag = |z: &(f64, f64)| z.0.hypot(z.1);
    lon.sort_by(|x, y| mag(y).total_cmp(&mag(x)));
    let short_period = pair(lon[0], lon[1]);
    let phugoid = pair(lon[2], lon[3]);
    // Dutch roll: the pair with the largest imaginary part; the real roots are roll and spiral.
    lat.sort_by(|x, y| y.1.abs().total_cmp(&x.1.abs()));
    let (dutch, mut rest) = if lat[0].1.abs() > 1e-9 {
        (pair(lat[0], lat[1]), [lat[2], lat[3]])
    } else {
        // No oscillation: roll = most negative, spiral = smallest magnitude.
        let mut l = lat;
        l.sort_by(|x, y| x.0.total_cmp(&y.0));
        (pair(l[1], l[2]), [l[0], l[3]])
    };
    rest.sort_by(|x, y| x.0.abs().total_cmp(&y.0.abs()));
    let spiral = rest[0].0;
    let roll = rest[1].0;
    Ok(Modes {
        short_period,
        phugoid,
        dutch_roll: dutch,
        roll_tau_s: if roll < 0.0 {
            -1.0 / roll
        } else {
            f64::INFINITY
        },
        spiral_lambda: spiral,
        longitudinal: lon,
        lateral: lat,
    })
}
