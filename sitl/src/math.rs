//! Small fixed-size geometry helpers: scalar-first quaternions, Euler angles, rotations.
//!
//! Quaternion `q = [q0, q1, q2, q3]` (scalar first) rotates body vectors into NED:
//! `v_ned = R(q)·v_body`. Euler angles are the 3-2-1 (yaw ψ, pitch θ, roll φ) sequence.
//!
//! Also the few elementary functions of the plant's hot path, inlined (fdlibm arctangent,
//! sine and cosine kernels, error below one ulp): a libm call per RK4 stage costs more than
//! the function itself, in the call and in the registers it spills.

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
        let k = 1.0 / n;
        [q[0] * k, q[1] * k, q[2] * k, q[3] * k]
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

/// `atan2(y, x)`, fast for `x > 0` (the angle of attack and sideslip of forward flight):
/// the fdlibm arctangent (error below one ulp) inlined, instead of a libm call about three
/// times as long; any other quadrant or a non-finite ratio goes to [`f64::atan2`].
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    if x > 0.0 {
        let t = y / x;
        if t.is_finite() {
            return atan(t);
        }
    }
    y.atan2(x)
}

/// fdlibm `atan` for finite `x`: reduction to |t| < 7/16 around atan(0.5), atan(1),
/// atan(1.5) or π/2, then an odd polynomial of degree 23.
// The published coefficients, digit for digit.
#[allow(clippy::excessive_precision)]
#[inline]
fn atan(x: f64) -> f64 {
    const ATAN_HI: [f64; 4] = [
        4.636_476_090_008_060_935_15e-1,
        std::f64::consts::FRAC_PI_4,
        9.827_937_232_473_290_540_82e-1,
        std::f64::consts::FRAC_PI_2,
    ];
    const ATAN_LO: [f64; 4] = [
        2.269_877_745_296_168_709_24e-17,
        3.061_616_997_868_383_017_93e-17,
        1.390_331_103_123_099_845_16e-17,
        6.123_233_995_736_766_035_87e-17,
    ];
    const AT: [f64; 11] = [
        3.333_333_333_333_293_180_27e-1,
        -1.999_999_999_987_648_324_76e-1,
        1.428_571_427_250_346_637_11e-1,
        -1.111_111_040_546_235_578_80e-1,
        9.090_887_133_436_506_561_96e-2,
        -7.691_876_205_044_829_994_95e-2,
        6.661_073_137_387_531_206_69e-2,
        -5.833_570_133_790_573_486_45e-2,
        4.976_877_994_615_932_360_17e-2,
        -3.653_157_274_421_691_552_70e-2,
        1.628_582_011_536_578_236_23e-2,
    ];
    let ax = x.abs();
    let (id, t) = if ax < 0.4375 {
        if ax < 7.450_580_596_923_828e-9 {
            return x; // |x| < 2^-27
        }
        (usize::MAX, x)
    } else if ax < 0.6875 {
        (0, (2.0 * ax - 1.0) / (2.0 + ax))
    } else if ax < 1.1875 {
        (1, (ax - 1.0) / (ax + 1.0))
    } else if ax < 2.4375 {
        (2, (ax - 1.5) / (1.0 + 1.5 * ax))
    } else {
        (3, -1.0 / ax)
    };
    let z = t * t;
    let w = z * z;
    // fdlibm's two Horner chains in w = t⁴, regrouped (Estrin) in powers w² and w⁴: the
    // same polynomial with a dependency chain half as long, since each RK4 stage waits on α.
    let w2 = w * w;
    let w4 = w2 * w2;
    let s1 = z * ((AT[0] + w * AT[2]) + w2 * (AT[4] + w * AT[6]) + w4 * (AT[8] + w * AT[10]));
    let s2 = w * ((AT[1] + w * AT[3]) + w2 * (AT[5] + w * AT[7]) + w4 * AT[9]);
    if id == usize::MAX {
        return t - t * (s1 + s2);
    }
    let r = ATAN_HI[id] - ((t * (s1 + s2) - ATAN_LO[id]) - t);
    if x < 0.0 { -r } else { r }
}

/// `(sin 2πb, cos 2πb)` for `b` in [0, 1): an exact reduction by quarter turns
/// (`b − k/4` is exact for the multiples of 2⁻⁵³ a uniform sample is), then the fdlibm
/// sine and cosine kernels on |2πf| ≤ π/4 (errors below one ulp). About a fifth of a libm
/// `sin_cos`, whose argument reduction dominates over a full turn.
// The published coefficients, digit for digit.
#[allow(clippy::excessive_precision)]
#[inline]
pub fn sin_cos_turns(b: f64) -> (f64, f64) {
    const S: [f64; 6] = [
        -1.666_666_666_666_663_243_48e-1,
        8.333_333_333_322_489_461_24e-3,
        -1.984_126_982_985_794_931_34e-4,
        2.755_731_370_707_006_767_89e-6,
        -2.505_076_025_340_686_341_95e-8,
        1.589_690_995_211_550_102_21e-10,
    ];
    const C: [f64; 6] = [
        4.166_666_666_666_660_190_37e-2,
        -1.388_888_888_887_410_957_49e-3,
        2.480_158_728_947_672_941_78e-5,
        -2.755_731_435_139_066_330_35e-7,
        2.087_572_321_298_174_827_90e-9,
        -1.135_964_755_778_819_482_65e-11,
    ];
    if !(0.0..1.0).contains(&b) {
        return (std::f64::consts::TAU * b).sin_cos();
    }
    // Nearest quarter turn (4b + 0.5 ≥ 0, so truncation is the floor; no libm `round`).
    let k = (4.0 * b + 0.5) as u8;
    let x = std::f64::consts::TAU * (b - 0.25 * f64::from(k));
    let z = x * x;
    let v = z * x;
    let sr = S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])));
    let s = x + v * (S[0] + z * sr);
    let cr = z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5])))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c = w + (((1.0 - w) - hz) + z * cr);
    match k {
        1 => (c, -s),
        2 => (-s, -c),
        3 => (-c, s),
        _ => (s, c),
    }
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
    fn fast_atan2_within_an_ulp_of_libm() {
        // A fixed LCG sweep over ratios from 1e-10 to 1e6 and both signs.
        let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut worst: f64 = 0.0;
        for _ in 0..200_000 {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let m = (s >> 11) as f64 / (1u64 << 53) as f64;
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let e = ((s >> 40) % 17) as i32 - 10;
            let y = (m - 0.5) * 10f64.powi(e);
            let x = 0.5 + m;
            let (a, b) = (atan2(y, x), y.atan2(x));
            let ulp = f64::EPSILON * b.abs().max(f64::MIN_POSITIVE);
            worst = worst.max((a - b).abs() / ulp);
        }
        assert!(worst <= 1.0, "worst {worst} ulp");
        for (y, x) in [
            (1.0, -1.0),
            (-1.0, -1.0),
            (0.0, 0.0),
            (1.0, 0.0),
            (f64::NAN, 1.0),
        ] {
            let (a, b) = (atan2(y, x), f64::atan2(y, x));
            assert!(a == b || (a.is_nan() && b.is_nan()));
        }
    }

    #[test]
    fn sin_cos_of_turns_within_rounding_of_libm() {
        let mut s: u64 = 12345;
        for i in 0..100_000u64 {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            // Quarter-turn boundaries and their neighbours, then random samples.
            let b = match i {
                0..=4 => i as f64 / 4.0,
                5..=8 => (i - 4) as f64 / 4.0 - f64::EPSILON / 4.0,
                _ => (s >> 11) as f64 / (1u64 << 53) as f64,
            };
            let b = b.min(1.0 - f64::EPSILON / 2.0);
            let (a, c) = sin_cos_turns(b);
            let (ea, ec) = (std::f64::consts::TAU * b).sin_cos();
            // The reference rounds 2πb (up to 4.4e-16 in the angle); this does not.
            assert!((a - ea).abs() < 7e-16 && (c - ec).abs() < 7e-16, "{b}");
        }
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
    }
}
