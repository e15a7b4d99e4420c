//! The cases that the benchmarks, the profile example and the tests share: the report's
//! single hill (section 5.1), the placement of the shipped Jacksboro DEM, and the crossing
//! pairs of the cooperative cases (the two-waypoint case is
//! [`Vehicle::two_waypoint_example`]). Built in one place, so that a figure in the README and
//! the test of the same case cannot drift apart. Pure data: reading the DEM file is the
//! caller's.

use crate::extended::Vehicle;
use crate::grid::{GeoReference, GridOptions};
use crate::terrain::{Extent, Hill, Hills};
use crate::vehicle::Model;

/// One foot in metres (the report's unit).
pub const FT: f64 = 0.3048;

/// The report's single hill: A·exp(−r²/b) at (350 ft, `east_ft`) with b = 10,000 ft² and
/// height `a_ft` feet, on ground at height zero (metres).
pub fn report_hill(a_ft: f64, east_ft: f64) -> Hills {
    Hills {
        base_height_m: 0.0,
        hills: vec![Hill {
            north_m: 350.0 * FT,
            east_m: east_ft * FT,
            height_m: a_ft * FT,
            width_b_m2: 10_000.0 * FT * FT,
        }],
    }
}

/// How `config/terrain/jacksboro_fault_dem.asc` is placed for the DEM cases: origin
/// 36.59° N, 84.25° W, cropped to ±4 km around it, smoothed with σ = 150 m, heights in m.
pub fn jacksboro_placement() -> (GeoReference, GridOptions) {
    (
        GeoReference::Geographic {
            origin_lat_deg: 36.59,
            origin_lon_deg: -84.25,
        },
        GridOptions {
            crop: Some(Extent {
                north_min_m: -4000.0,
                north_max_m: 4000.0,
                east_min_m: -4000.0,
                east_max_m: 4000.0,
            }),
            smoothing_sigma_m: 150.0,
            value_unit_m: 1.0,
        },
    )
}

/// `n` vehicles of `model` at 30 m/s in pairs: each pair on circles of radius 300 m and
/// 325 m, 90° apart, each vehicle flying through the pair's centre to the opposite point,
/// so the straight paths of a pair cross within a second of each other (a conflict); pairs
/// sit 800 m apart.
pub fn crossing_pairs(model: Model, n: usize) -> Vec<Vehicle> {
    (0..n)
        .map(|i| {
            let (pair, q) = (i / 2, i % 2);
            let a = std::f64::consts::FRAC_PI_2 * q as f64 + 0.15;
            let r = 300.0 + 25.0 * q as f64;
            let ce = 800.0 * pair as f64;
            Vehicle {
                model,
                airspeed_mps: 30.0,
                start_north_m: r * a.cos(),
                start_east_m: ce + r * a.sin(),
                start_altitude_m: None,
                initial_heading_rad: None,
                waypoints: vec![],
                target_north_m: -r * a.cos(),
                target_east_m: ce - r * a.sin(),
            }
        })
        .collect()
}
