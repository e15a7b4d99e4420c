//! Small fixed-size geometry helpers: scalar-first quaternions, Euler angles, rotations.
//!
//! Quaternion `q = [q0, q1, q2, q3]` (scalar first) rotates body vectors into NED:
//! `v_ned = R(q)·v_body`. Euler angles are the 3-2-1 (yaw ψ, pitch θ, roll φ) sequence.

use nalgebra::{Matrix3, Vector3};

/// Scalar-first unit quaternion as a plain array.
pub type Quat = [f64; 4];

/// Body→NED rotation matrix of a unit quaternion.
#[inline]
pub fn quat_to_dcm(q: &Quat) -> Matrix3<f64> {
    let [a, b, c, d] = *q;
    Matrix3::new(
        a * a + b * b - c * c - d * d,
        2.0 * (b * c - a * d),
        2.0 * (b * d + a * c),
        2.0 * (b * c + a * d),
        a * a - b * b + c * c - d * d,
        2.0 * (c * d - a * b),
        2.0 * (b * d - a * c),
        2.0 * (c * d + a * b),
        a * a - b * b - c * c + d * d,
    )
}

/// Quaternion from 3-2-1 Euler angles (roll φ, pitch θ, yaw ψ), rad.
pub fn quat_from_euler(roll: f64, pitch: f64, yaw: f64) -> Quat {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// 3-2-1 Euler angles `[roll, pitch, yaw]`, rad, of a unit quaternion; yaw in (−π, π].
pub fn quat_to_euler(q: &Quat) -> [f64; 3] {
    let [a, b, c, d] = *q;
    let roll = (2.0 * (a * b + c * d)).atan2(1.0 - 2.0 * (b * b + c * c));
    let pitch = (2.0 * (a * c - d * b)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (a * d + b * c)).atan2(1.0 - 2.0 * (c * c + d * d));
    [roll, pitch, yaw]
}

/// Quaternion norm.
#[inline]
pub fn quat_norm(q: &Quat) -> f64 {
    (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt()
}

/// Quaternion scaled to unit norm; the identity if the input is degenerate.
#[inline]
pub fn quat_normalize(q: &Quat) -> Quat {
    let n = quat_norm(q);
    if n.is_finite() && n > 1e-12 {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

/// Quaternion kinematics `q̇ = ½·Ω(ω)·q`, Ω = [[0,−p,−q,−r],[p,0,r,−q],[q,−r,0,p],[r,q,−p,0]].
#[inline]
pub fn quat_derivative(q: &Quat, w: &Vector3<f64>) -> Quat {
    let (p, qq, r) = (w.x, w.y, w.z);
    [
        0.5 * (-p * q[1] - qq * q[2] - r * q[3]),
        0.5 * (p * q[0] + r * q[2] - qq * q[3]),
        0.5 * (qq * q[0] - r * q[1] + p * q[3]),
        0.5 * (r * q[0] + qq * q[1] - p * q[2]),
    ]
}

/// Wraps an angle to (−π, π].
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    let mut x =
        (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    if x <= -std::f64::consts::PI {
        x += 2.0 * std::f64::consts::PI;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip() {
        let q = quat_from_euler(0.3, -0.2, 2.5);
        let e = quat_to_euler(&q);
        assert!((e[0] - 0.3).abs() < 1e-12);
        assert!((e[1] + 0.2).abs() < 1e-12);
        assert!((e[2] - 2.5).abs() < 1e-12);
        // Body x axis of a 90° yaw points east.
        let r = quat_to_dcm(&quat_from_euler(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        let x = r * Vector3::x();
        assert!((x.y - 1.0).abs() < 1e-12);
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
    }
}
