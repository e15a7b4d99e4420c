//! Rigid-body equations of motion, the aerodynamic model and the fixed-step RK4 integrator.
//!
//! Axes: position in local NED (north, east, down), m; velocity and rates in body axes
//! (x forward, y right, z down); attitude a scalar-first quaternion body→NED. The 14th state
//! is the delivered thrust, N (first-order engine/propeller lag).
//!
//! Aerodynamics: the linear stability-derivative model of the spec, with a parabolic polar
//! for drag. Beyond stall the static lift blends, through a sigmoid centred on
//! ±`stall_alpha_deg`, toward flat-plate lift `2·sign(α)·sin²α·cosα`, and drag toward
//! `CD0 + 2·sin²α`; pitching moment keeps its linear α term (strongly restoring) and the
//! dynamic (α̇, q) lift terms fade with the same blend. So every coefficient stays bounded
//! for any α in (−π, π]. The α̇ terms are implicit in the accelerations; they are solved
//! exactly per evaluation (drag, along the air velocity, does not enter α̇; the gust is held
//! over a step, so its own rate does not enter either).

use nalgebra::{Matrix3, Vector3};

use crate::atmosphere::density_ratio;
use crate::math::{Quat, atan2, quat_derivative, quat_normalize, quat_to_dcm};
use crate::params::AircraftParams;

/// Airspeed below which rate non-dimensionalisation uses this floor, m/s.
const MIN_AIRSPEED_MPS: f64 = 1.0;

/// `A·v` for a matrix with the xz-plane symmetry of an aircraft inertia tensor
/// (only the diagonal and the (0, 2)/(2, 0) entries non-zero).
#[inline]
fn sparse_mul(a: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        a[(0, 0)] * v.x + a[(0, 2)] * v.z,
        a[(1, 1)] * v.y,
        a[(2, 0)] * v.x + a[(2, 2)] * v.z,
    )
}

/// The 14 plant states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Position in local NED, m (altitude is `-position_ned_m.z`).
    pub position_ned_m: Vector3<f64>,
    /// Inertial velocity in body axes (u, v, w), m/s.
    pub velocity_body_mps: Vector3<f64>,
    /// Body rates (p, q, r), rad/s.
    pub rates_body_rps: Vector3<f64>,
    /// Attitude, scalar-first unit quaternion body→NED.
    pub attitude: Quat,
    /// Thrust delivered by the engine and propeller, N.
    pub thrust_n: f64,
}

impl Default for State {
    fn default() -> Self {
        Self {
            position_ned_m: Vector3::zeros(),
            velocity_body_mps: Vector3::zeros(),
            rates_body_rps: Vector3::zeros(),
            attitude: [1.0, 0.0, 0.0, 0.0],
            thrust_n: 0.0,
        }
    }
}

impl State {
    /// `self + k·d`, component-wise (d is a derivative).
    #[inline]
    fn add_scaled(&self, d: &State, k: f64) -> State {
        State {
            position_ned_m: self.position_ned_m + d.position_ned_m * k,
            velocity_body_mps: self.velocity_body_mps + d.velocity_body_mps * k,
            rates_body_rps: self.rates_body_rps + d.rates_body_rps * k,
            attitude: [
                self.attitude[0] + d.attitude[0] * k,
                self.attitude[1] + d.attitude[1] * k,
                self.attitude[2] + d.attitude[2] * k,
                self.attitude[3] + d.attitude[3] * k,
            ],
            thrust_n: self.thrust_n + d.thrust_n * k,
        }
    }

    /// Altitude above the NED origin, m.
    pub fn altitude_m(&self) -> f64 {
        -self.position_ned_m.z
    }

    /// Inertial velocity in NED, m/s.
    pub fn velocity_ned_mps(&self) -> Vector3<f64> {
        quat_to_dcm(&self.attitude) * self.velocity_body_mps
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.position_ned_m.iter().all(|x| x.is_finite())
            && self.velocity_body_mps.iter().all(|x| x.is_finite())
            && self.rates_body_rps.iter().all(|x| x.is_finite())
            && self.attitude.iter().all(|x| x.is_finite())
            && self.thrust_n.is_finite()
    }
}

/// Control effector positions applied to the airframe (after the actuators), sign
/// convention of [`crate::params::AeroParams`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Effectors {
    /// Elevator, rad, + trailing edge down.
    pub elevator_rad: f64,
    /// Aileron, rad, + gives a left-wing-down rolling moment.
    pub aileron_rad: f64,
    /// Rudder, rad, + gives nose-left yaw.
    pub rudder_rad: f64,
    /// Thrust the engine is commanded to deliver, N (the state lags toward it).
    pub thrust_command_n: f64,
}

/// Air mass motion held over one integration step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AirMotion {
    /// Mean wind in NED (velocity of the air), m/s.
    pub wind_ned_mps: Vector3<f64>,
    /// Turbulence (gust velocity of the air) in body axes, m/s.
    pub gust_body_mps: Vector3<f64>,
}

/// Switches for tests and diagnostics (everything on by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelSwitches {
    /// Aerodynamic forces and moments.
    pub aerodynamics: bool,
    /// Gravity.
    pub gravity: bool,
}

impl Default for ModelSwitches {
    fn default() -> Self {
        Self {
            aerodynamics: true,
            gravity: true,
        }
    }
}

/// Air data and loads at one state (outputs of a derivative evaluation).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AirData {
    /// True airspeed, m/s.
    pub airspeed_mps: f64,
    /// Angle of attack, rad.
    pub alpha_rad: f64,
    /// Sideslip, rad.
    pub beta_rad: f64,
    /// Rate of change of α, rad/s.
    pub alpha_dot_rps: f64,
    /// Dynamic pressure, Pa.
    pub qbar_pa: f64,
    /// Air density, kg/m³.
    pub density_kgpm3: f64,
    /// Total lift coefficient.
    pub lift_coefficient: f64,
    /// Specific force (what an accelerometer reads), body axes, m/s².
    pub specific_force_body_mps2: Vector3<f64>,
}

/// Reciprocals taken once per step rather than in every derivative evaluation (the
/// parameters stay public and mutable, so nothing derived from them is cached across steps).
#[derive(Debug, Clone, Copy)]
struct StepConstants {
    inv_mass: f64,
    lagged_thrust: bool,
    inv_tau: f64,
}

impl StepConstants {
    #[inline(always)]
    fn of(m: &Model) -> Self {
        let tau = m.params.propulsion.thrust_time_constant_s;
        Self {
            inv_mass: 1.0 / m.params.mass.mass_kg,
            lagged_thrust: tau > 1e-9,
            inv_tau: 1.0 / tau,
        }
    }
}

/// Precomputed model of one airframe: parameters plus the inertia inverse and constants.
#[derive(Debug, Clone)]
pub struct Model {
    /// The parameters the model was built from.
    pub params: AircraftParams,
    /// Switches.
    pub switches: ModelSwitches,
    inertia: Matrix3<f64>,
    inertia_inv: Matrix3<f64>,
    stall_alpha_rad: f64,
    stall_exp_product: f64,
}

/// Aerodynamic coefficients at one condition (α̇ contribution separate).
#[derive(Debug, Clone, Copy)]
struct Coefficients {
    /// Lift without the α̇ term.
    lift: f64,
    /// d(lift)/d(α̇) in 1/(rad/s) (includes c/2V and the stall fade).
    lift_per_alpha_dot: f64,
    side: f64,
    roll: f64,
    pitch: f64,
    pitch_per_alpha_dot: f64,
    yaw: f64,
    /// Stall blend factor σ in [0, 1].
    blend: f64,
    sin_alpha: f64,
}

impl Model {
    /// Builds the model; the parameters should have passed [`AircraftParams::validate`].
    pub fn new(params: AircraftParams) -> Self {
        let m = &params.mass;
        let inertia = Matrix3::new(
            m.ixx_kgm2,
            0.0,
            -m.ixz_kgm2,
            0.0,
            m.iyy_kgm2,
            0.0,
            -m.ixz_kgm2,
            0.0,
            m.izz_kgm2,
        );
        let inertia_inv = inertia.try_inverse().unwrap_or_else(Matrix3::identity);
        let stall_alpha_rad = params.aero.stall_alpha_deg.to_radians();
        let stall_exp_product = (2.0 * params.aero.stall_blend_per_rad * stall_alpha_rad).exp();
        Self {
            stall_exp_product,
            params,
            switches: ModelSwitches::default(),
            inertia,
            inertia_inv,
            stall_alpha_rad,
        }
    }

    /// Inertia tensor, kg·m².
    pub fn inertia(&self) -> &Matrix3<f64> {
        &self.inertia
    }

    /// Inverse of the inertia tensor.
    pub fn inertia_inv(&self) -> &Matrix3<f64> {
        &self.inertia_inv
    }

    /// Air density at an altitude, kg/m³.
    #[inline]
    pub fn density(&self, altitude_m: f64) -> f64 {
        self.params.environment.sea_level_density_kgpm3 * density_ratio(altitude_m)
    }

    /// Maximum thrust at an altitude, N.
    #[inline]
    pub fn max_thrust(&self, altitude_m: f64) -> f64 {
        self.params.propulsion.max_thrust_n * density_ratio(altitude_m)
    }

    /// Sigmoid stall blend σ(α): ≈0 in the linear range, →1 beyond ±stall.
    #[inline(always)]
    fn stall_blend(&self, alpha: f64) -> f64 {
        let m = self.params.aero.stall_blend_per_rad;
        let a0 = self.stall_alpha_rad;
        let x1 = -m * (alpha - a0);
        let x2 = m * (alpha + a0);
        // libm's table-driven exp: an inlined fdlibm exp saves instructions but its division
        // lengthens the dependency chain through α, and each stage waits on that chain.
        let e1 = x1.clamp(-50.0, 50.0).exp();
        if x1.abs() < 50.0 && x2.abs() < 50.0 {
            // e1·e2 = P = exp(2·M·α0) while neither exponent is clamped: one exp, and with
            // numerator and denominator scaled by e1 one division instead of two.
            let p = self.stall_exp_product;
            let one_e1 = 1.0 + e1;
            (e1 * one_e1 + p) / (one_e1 * (e1 + p))
        } else {
            let e2 = x2.clamp(-50.0, 50.0).exp();
            (1.0 + e1 + e2) / ((1.0 + e1) * (1.0 + e2))
        }
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn coefficients(
        &self,
        alpha: f64,
        sa: f64,
        ca: f64,
        beta: f64,
        v: f64,
        w: &Vector3<f64>,
        e: &Effectors,
    ) -> Coefficients {
        let a = &self.params.aero;
        let g = &self.params.geometry;
        let half_inv_v = 0.5 / v.max(MIN_AIRSPEED_MPS);
        let kc = g.chord_m * half_inv_v;
        let kb = g.span_m * half_inv_v;
        let (p, q, r) = (w.x, w.y, w.z);
        let blend = self.stall_blend(alpha);
        let attached = a.lift_0 + a.lift_alpha_per_rad * alpha + a.lift_de_per_rad * e.elevator_rad;
        let flat = 2.0 * sa.signum() * sa * sa * ca;
        let lift = (1.0 - blend) * (attached + a.lift_q_per_rad * q * kc) + blend * flat;
        Coefficients {
            lift,
            lift_per_alpha_dot: (1.0 - blend) * (a.lift_alpha_dot_per_rad * kc),
            side: a.side_beta_per_rad * beta
                + a.side_p_per_rad * p * kb
                + a.side_r_per_rad * r * kb
                + a.side_da_per_rad * e.aileron_rad
                + a.side_dr_per_rad * e.rudder_rad,
            roll: a.roll_beta_per_rad * beta
                + a.roll_p_per_rad * p * kb
                + a.roll_r_per_rad * r * kb
                + a.roll_da_per_rad * e.aileron_rad
                + a.roll_dr_per_rad * e.rudder_rad,
            pitch: a.pitch_0
                + a.pitch_alpha_per_rad * alpha
                + a.pitch_q_per_rad * q * kc
                + a.pitch_de_per_rad * e.elevator_rad,
            pitch_per_alpha_dot: a.pitch_alpha_dot_per_rad * kc,
            yaw: a.yaw_beta_per_rad * beta
                + a.yaw_p_per_rad * p * kb
                + a.yaw_r_per_rad * r * kb
                + a.yaw_da_per_rad * e.aileron_rad
                + a.yaw_dr_per_rad * e.rudder_rad,
            blend,
            sin_alpha: sa,
        }
    }

    /// Drag coefficient for a total lift coefficient.
    #[inline(always)]
    fn drag(&self, c: &Coefficients, lift: f64) -> f64 {
        let a = &self.params.aero;
        let sa = c.sin_alpha;
        (1.0 - c.blend) * (a.drag_0 + a.drag_induced_k * lift * lift)
            + c.blend * (a.drag_0 + 2.0 * sa * sa)
    }

    /// State derivative and air data at a state, with effectors and air motion held.
    pub fn derivatives(&self, x: &State, e: &Effectors, air: &AirMotion) -> (State, AirData) {
        let rho = self.density(x.altitude_m());
        self.derivatives_at_density(x, e, air, rho)
    }

    /// Density and its altitude gradient at an altitude (for one integration step).
    #[inline]
    pub(crate) fn density_and_gradient(&self, altitude_m: f64) -> (f64, f64) {
        let (s, ds) = crate::atmosphere::density_ratio_and_gradient(altitude_m);
        let r = self.params.environment.sea_level_density_kgpm3;
        (r * s, r * ds)
    }

    fn derivatives_at_density(
        &self,
        x: &State,
        e: &Effectors,
        air: &AirMotion,
        rho: f64,
    ) -> (State, AirData) {
        let k = StepConstants::of(self);
        self.evaluate(x, &quat_to_dcm(&x.attitude), e, air, rho, &k)
    }

    /// The derivative evaluation with the state's body→NED rotation already known; inlined
    /// into the RK4 stage loop, where the unused air data then costs nothing.
    #[inline(always)]
    fn evaluate(
        &self,
        x: &State,
        r_bn: &Matrix3<f64>,
        e: &Effectors,
        air: &AirMotion,
        rho: f64,
        k: &StepConstants,
    ) -> (State, AirData) {
        let inv_mass = k.inv_mass;
        let w = x.rates_body_rps;
        let vb = x.velocity_body_mps;
        let wind_body = r_bn.transpose() * air.wind_ned_mps;
        // Velocity relative to the mean wind (its rotation rate enters α̇ below), then to the
        // air including the gust.
        let v_rel = vb - wind_body;
        let v_air = v_rel - air.gust_body_mps;
        let speed = v_air.norm();
        let alpha = atan2(v_air.z, v_air.x);
        let uw2 = v_air.x * v_air.x + v_air.z * v_air.z;
        let uw = uw2.sqrt();
        // β = asin(v/V) = atan2(v, √(u² + w²)): the inlined arctangent, no libm call.
        let beta = if speed > 1e-9 {
            atan2(v_air.y, uw)
        } else {
            0.0
        };
        let qbar = 0.5 * rho * speed * speed;
        let g = &self.params.geometry;
        let qs = qbar * g.wing_area_m2;
        let gravity_body = if self.switches.gravity {
            // Rᵀ·[0, 0, g]: the third row of R, scaled.
            let g = self.params.environment.gravity_mps2;
            Vector3::new(g * r_bn[(2, 0)], g * r_bn[(2, 1)], g * r_bn[(2, 2)])
        } else {
            Vector3::zeros()
        };
        let coriolis = w.cross(&vb);
        let inv_uw = if uw > 1e-12 { 1.0 / uw } else { 0.0 };
        let (sa, ca) = if uw > 1e-12 {
            (v_air.z * inv_uw, v_air.x * inv_uw)
        } else {
            (0.0, 1.0)
        };

        let (force, moment, alpha_dot, cl) = if self.switches.aerodynamics && qbar > 0.0 {
            let c = self.coefficients(alpha, sa, ca, beta, speed, &w, e);
            // α̇ = (u_a·ẇ_a − w_a·u̇_a)/(u_a² + w_a²) on the air-relative velocity. Drag acts
            // along that velocity and does not turn it, so only lift (linear in α̇) and the
            // non-aerodynamic accelerations enter: the implicit α̇ is solved exactly.
            // With a constant NED wind, d/dt(Rᵀ·w) = −ω×(Rᵀ·w) adds ω×(Rᵀ·w) to v̇_air.
            let alpha_dot = if uw2 > 1e-6 {
                // Thrust, gravity and −ω×(v − Rᵀ·w), x and z only (one cross product).
                let other_x =
                    x.thrust_n * inv_mass + gravity_body.x - (w.y * v_rel.z - w.z * v_rel.y);
                let other_z = gravity_body.z - (w.x * v_rel.y - w.y * v_rel.x);
                // Grouped so the terms known before the stall blend are formed while it is
                // computed: the blend-dependent lift enters last (shorter dependency chain).
                let qmu = qs * inv_mass * inv_uw;
                let ad0 = (ca * other_z - sa * other_x) * inv_uw - c.lift * qmu;
                let den = 1.0 + c.lift_per_alpha_dot * qmu;
                if den.abs() > 0.1 { ad0 / den } else { ad0 }
            } else {
                0.0
            };
            let cl = c.lift + c.lift_per_alpha_dot * alpha_dot;
            let cd = self.drag(&c, cl);
            let cm = c.pitch + c.pitch_per_alpha_dot * alpha_dot;
            let f = Vector3::new(
                qs * (-cd * ca + cl * sa),
                qs * c.side,
                qs * (-cd * sa - cl * ca),
            );
            let m = Vector3::new(
                qs * g.span_m * c.roll,
                qs * g.chord_m * cm,
                qs * g.span_m * c.yaw,
            );
            (f, m, alpha_dot, cl)
        } else {
            (Vector3::zeros(), Vector3::zeros(), 0.0, 0.0)
        };

        let specific = Vector3::new(
            (force.x + x.thrust_n) * inv_mass,
            force.y * inv_mass,
            force.z * inv_mass,
        );
        let vdot = specific + gravity_body - coriolis;
        let wdot = sparse_mul(
            &self.inertia_inv,
            &(moment - w.cross(&sparse_mul(&self.inertia, &w))),
        );
        let tdot = if k.lagged_thrust {
            (e.thrust_command_n - x.thrust_n) * k.inv_tau
        } else {
            0.0
        };
        let dx = State {
            position_ned_m: r_bn * vb,
            velocity_body_mps: vdot,
            rates_body_rps: wdot,
            attitude: quat_derivative(&x.attitude, &w),
            thrust_n: tdot,
        };
        let ad = AirData {
            airspeed_mps: speed,
            alpha_rad: alpha,
            beta_rad: beta,
            alpha_dot_rps: alpha_dot,
            qbar_pa: qbar,
            density_kgpm3: rho,
            lift_coefficient: cl,
            specific_force_body_mps2: specific,
        };
        (dx, ad)
    }

    /// One classical RK4 step of length `dt`, s, then quaternion renormalisation. With a zero
    /// thrust time constant the thrust state jumps to the command.
    pub fn rk4_step(&self, x: &State, e: &Effectors, air: &AirMotion, dt: f64) -> State {
        let (rho0, drho) = self.density_and_gradient(x.altitude_m());
        self.rk4_step_at_density(x, &quat_to_dcm(&x.attitude), e, air, dt, rho0, drho)
    }

    /// [`Model::rk4_step`] with the body→NED rotation of `x`, the density and its altitude
    /// gradient at the step's start already known.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn rk4_step_at_density(
        &self,
        x: &State,
        r_bn0: &Matrix3<f64>,
        e: &Effectors,
        air: &AirMotion,
        dt: f64,
        rho0: f64,
        drho: f64,
    ) -> State {
        let mut x0 = *x;
        if self.params.propulsion.thrust_time_constant_s <= 1e-9 {
            x0.thrust_n = e.thrust_command_n;
        }
        // Density once per step, linear in altitude within it (error ~1e-11 relative).
        let h0 = x0.altitude_m();
        let rho_at = |s: &State| rho0 + drho * (s.altitude_m() - h0);
        let k = StepConstants::of(self);
        // The four stages run as a loop over one inlined copy of the evaluation: four
        // copies overflow the decoded-instruction cache and cost more than they save.
        let mut ks = [State::default(); 4];
        let mut xs = x0;
        let mut r_bn = *r_bn0;
        let mut rho = rho0;
        for (i, h) in [0.5 * dt, 0.5 * dt, dt, 0.0].into_iter().enumerate() {
            ks[i] = self.evaluate(&xs, &r_bn, e, air, rho, &k).0;
            if i < 3 {
                xs = x0.add_scaled(&ks[i], h);
                r_bn = quat_to_dcm(&xs.attitude);
                rho = rho_at(&xs);
            }
        }
        let [k1, k2, k3, k4] = ks;
        let mut out = State {
            position_ned_m: x0.position_ned_m
                + (k1.position_ned_m
                    + 2.0 * (k2.position_ned_m + k3.position_ned_m)
                    + k4.position_ned_m)
                    * (dt / 6.0),
            velocity_body_mps: x0.velocity_body_mps
                + (k1.velocity_body_mps
                    + 2.0 * (k2.velocity_body_mps + k3.velocity_body_mps)
                    + k4.velocity_body_mps)
                    * (dt / 6.0),
            rates_body_rps: x0.rates_body_rps
                + (k1.rates_body_rps
                    + 2.0 * (k2.rates_body_rps + k3.rates_body_rps)
                    + k4.rates_body_rps)
                    * (dt / 6.0),
            attitude: [0.0; 4],
            thrust_n: x0.thrust_n
                + (k1.thrust_n + 2.0 * (k2.thrust_n + k3.thrust_n) + k4.thrust_n) * (dt / 6.0),
        };
        for i in 0..4 {
            out.attitude[i] = x0.attitude[i]
                + (k1.attitude[i] + 2.0 * (k2.attitude[i] + k3.attitude[i]) + k4.attitude[i])
                    * (dt / 6.0);
        }
        out.attitude = quat_normalize(&out.attitude);
        out
    }
}
