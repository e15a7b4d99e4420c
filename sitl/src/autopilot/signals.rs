//! What goes into and out of the autopilot: the trajectory command, the vehicle estimate
//! it flies on, the surface and throttle commands it gives, and its diagnostics.

use nalgebra::Vector3;

/// A trajectory command in the style of the seed's ExtMan1 (the bus message maps onto it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryCommand {
    /// Point on the path to be at now, NED, m (None: fly heading/altitude/airspeed only).
    pub position_ned_m: Option<Vector3<f64>>,
    /// Path velocity at that point, NED, m/s (gives the path direction; needed with
    /// a position).
    pub velocity_ned_mps: Option<Vector3<f64>>,
    /// Path acceleration, NED, m/s² (its vertical part feeds the altitude channel
    /// forward; zero when not given).
    pub acceleration_ned_mps2: Vector3<f64>,
    /// Heading (flown as course), rad; used when there is no path position.
    pub heading_rad: f64,
    /// Heading rate feed-forward, rad/s.
    pub heading_rate_rps: f64,
    /// Altitude, m (ignored when a path position gives it).
    pub altitude_m: f64,
    /// Altitude rate feed-forward, m/s.
    pub altitude_rate_mps: f64,
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
}

impl TrajectoryCommand {
    /// Hold a heading, altitude and airspeed.
    pub fn hold(heading_rad: f64, altitude_m: f64, airspeed_mps: f64) -> Self {
        Self {
            position_ned_m: None,
            velocity_ned_mps: None,
            acceleration_ned_mps2: Vector3::zeros(),
            heading_rad,
            heading_rate_rps: 0.0,
            altitude_m,
            altitude_rate_mps: 0.0,
            airspeed_mps,
        }
    }
}

/// The measured vehicle state the autopilot flies on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleEstimate {
    /// Position NED, m.
    pub position_ned_m: Vector3<f64>,
    /// Inertial velocity NED, m/s.
    pub velocity_ned_mps: Vector3<f64>,
    /// Roll, pitch, yaw, rad.
    pub euler_rad: [f64; 3],
    /// Body rates, rad/s.
    pub rates_body_rps: Vector3<f64>,
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
    /// Angle of attack, rad.
    pub alpha_rad: f64,
    /// Sideslip, rad.
    pub beta_rad: f64,
}

impl VehicleEstimate {
    /// Every field is finite.
    pub(super) fn is_finite(&self) -> bool {
        self.position_ned_m.iter().all(|v| v.is_finite())
            && self.velocity_ned_mps.iter().all(|v| v.is_finite())
            && self.euler_rad.iter().all(|v| v.is_finite())
            && self.rates_body_rps.iter().all(|v| v.is_finite())
            && self.airspeed_mps.is_finite()
            && self.alpha_rad.is_finite()
            && self.beta_rad.is_finite()
    }
}

/// What the autopilot did in its last update (for logs and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AutopilotStatus {
    /// Commanded course (after guidance), rad.
    pub course_cmd_rad: f64,
    /// Commanded altitude, m.
    pub altitude_cmd_m: f64,
    /// Commanded airspeed, m/s.
    pub airspeed_cmd_mps: f64,
    /// Signed cross-track error to the commanded path (right of path positive), m.
    pub cross_track_m: f64,
    /// Outer reference model (course rad, altitude m, airspeed m/s).
    pub outer_ref: [f64; 3],
    /// Outer hedge signals (course, altitude, airspeed channels).
    pub outer_hedge: [f64; 3],
    /// Outer network outputs.
    pub outer_nu_ad: [f64; 3],
    /// Attitude commanded by the outer loop (bank, pitch), rad.
    pub attitude_cmd_rad: [f64; 2],
    /// Thrust commanded, N.
    pub thrust_cmd_n: f64,
    /// Inner reference model (roll rad, pitch rad, yaw rate rad/s).
    pub inner_ref: [f64; 3],
    /// Inner tracking error reference − measured (roll rad, pitch rad, yaw rate rad/s).
    pub inner_error: [f64; 3],
    /// Inner hedge signals (body angular acceleration), rad/s².
    pub inner_hedge: [f64; 3],
    /// Inner network outputs, rad/s².
    pub inner_nu_ad: [f64; 3],
    /// Surface commands from the inversion before clamping (aileron, elevator, rudder), rad.
    pub surface_raw_rad: [f64; 3],
    /// Weight norms: inner W, inner V, outer W, outer V.
    pub weight_norms: [f64; 4],
}

/// The autopilot's outputs: surface and throttle commands, the crate's sign convention
/// (the closed-loop glue hands them to the plant).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActuatorCommands {
    /// Elevator command, rad (+ trailing edge down).
    pub elevator_rad: f64,
    /// Aileron command, rad (+ gives a left-wing-down rolling moment).
    pub aileron_rad: f64,
    /// Rudder command, rad (+ gives nose-left yaw).
    pub rudder_rad: f64,
    /// Throttle, fraction of the available thrust, in [0, 1].
    pub throttle: f64,
}

/// Course over ground from the velocity, or the heading when nearly hovering.
pub(super) fn course_of(est: &VehicleEstimate) -> f64 {
    let v = est.velocity_ned_mps;
    if v.x.hypot(v.y) > 1.0 {
        v.y.atan2(v.x)
    } else {
        est.euler_rad[2]
    }
}

/// Every field of the command is finite (an absent position or velocity counts as finite).
pub(super) fn command_is_finite(c: &TrajectoryCommand) -> bool {
    c.position_ned_m
        .is_none_or(|p| p.iter().all(|x| x.is_finite()))
        && c.velocity_ned_mps
            .is_none_or(|p| p.iter().all(|x| x.is_finite()))
        && c.acceleration_ned_mps2.iter().all(|x| x.is_finite())
        && c.heading_rad.is_finite()
        && c.heading_rate_rps.is_finite()
        && c.altitude_m.is_finite()
        && c.altitude_rate_mps.is_finite()
        && c.airspeed_mps.is_finite()
}
