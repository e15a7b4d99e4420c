//! Guidance (pure geometry, no adaptation): a trajectory command becomes course, altitude
//! and airspeed commands for the outer loop.
//!
//! With a path position and velocity: the path course corrected by a vector field on the
//! cross-track error, the path altitude, and the commanded airspeed corrected for the
//! along-track error and slowed while the course error is large. Without: the commanded
//! heading (flown as course), altitude and airspeed.

use super::params::AutopilotParams;
use super::signals::{TrajectoryCommand, VehicleEstimate};
use crate::math::wrap_pi;

/// What guidance asks of the outer loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct OuterCommand {
    /// Course, rad.
    pub chi_c: f64,
    /// Course rate feed-forward, rad/s.
    pub chi_dot_c: f64,
    /// Altitude, m.
    pub h_c: f64,
    /// Climb rate feed-forward, m/s.
    pub hdot_c: f64,
    /// Vertical acceleration feed-forward (up), m/s².
    pub hddot_c: f64,
    /// Airspeed, m/s.
    pub v_c: f64,
    /// Signed cross-track error to the path (right positive; 0 without a path), m.
    pub cross: f64,
}

/// The outer loop's commands for `cmd` from the estimate `est` flying course `chi`.
pub(super) fn outer_command(
    p: &AutopilotParams,
    cmd: &TrajectoryCommand,
    est: &VehicleEstimate,
    chi: f64,
) -> OuterCommand {
    let (chi_c, chi_dot_c, h_c, hdot_c, v_c, cross) =
        match (cmd.position_ned_m, cmd.velocity_ned_mps) {
            (Some(pc), Some(vc)) if vc.x.hypot(vc.y) > 0.5 => {
                let chi_p = vc.y.atan2(vc.x);
                let (sp, cp) = chi_p.sin_cos();
                let d = est.position_ned_m - pc;
                let cross = -sp * d.x + cp * d.y;
                let along = cp * d.x + sp * d.y; // + ahead of the command point
                let corr = p.intercept_angle_deg.to_radians()
                    * (2.0 / std::f64::consts::PI)
                    * (cross / p.cross_track_scale_m).atan();
                // Keep pace with the command point, but only when on the path and
                // heading along it: far off the path a speed-up only widens the turns.
                let on_path = 1.0 / (1.0 + (cross / p.cross_track_scale_m).powi(2));
                let aligned = wrap_pi(chi - chi_p).cos().max(0.0);
                let v_corr = (-p.along_track_gain_rps * along).clamp(
                    -p.along_track_speed_limit_mps,
                    p.along_track_speed_limit_mps,
                ) * on_path
                    * aligned;
                (
                    wrap_pi(chi_p - corr),
                    cmd.heading_rate_rps,
                    -pc.z,
                    -vc.z,
                    cmd.airspeed_mps + v_corr
                        - p.turn_slowdown_mps * (1.0 - wrap_pi(chi_p - corr - chi).cos()).min(1.0),
                    cross,
                )
            }
            _ => (
                wrap_pi(cmd.heading_rad),
                cmd.heading_rate_rps,
                cmd.altitude_m,
                cmd.altitude_rate_mps,
                cmd.airspeed_mps,
                0.0,
            ),
        };
    OuterCommand {
        chi_c,
        chi_dot_c,
        h_c,
        hdot_c,
        hddot_c: -cmd.acceleration_ned_mps2.z,
        v_c,
        cross,
    }
}
