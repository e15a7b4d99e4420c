//! Criterion benchmarks of the extended planner, next to the report's Table 4.1
//! (1.8 GHz Pentium IV): pseudo 3-D 25 s, 3-D 40 s, varying velocity 65 s, 2 vehicles
//! 6 min, 3 vehicles 15 min, 4 vehicles 60 min, 2 vehicles 3-D 10 min.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rop_planner::{
    Airframe, ExtendedProblem, ExtendedSearch, Flat, Formulation, Hill, Hills, IntegrationParams,
    Model, Separation, Terrain, Vehicle, Wind, solve_extended,
};

use rop_planner::cases::{FT, crossing_pairs, report_hill};

fn one(model: Model) -> Vec<Vehicle> {
    vec![Vehicle {
        model,
        airspeed_mps: 100.0 * FT,
        start_north_m: 0.0,
        start_east_m: 0.0,
        start_altitude_m: None,
        initial_heading_rad: None,
        waypoints: vec![],
        target_north_m: 700.0 * FT,
        target_east_m: 0.0,
    }]
}

#[allow(clippy::too_many_arguments)]
fn problem<'a>(
    terrain: &'a dyn Terrain,
    wind: &'a Wind,
    vehicles: &'a [Vehicle],
    per_m: f64,
    hc: f64,
    w: f64,
    sep: Separation,
) -> ExtendedProblem<'a> {
    ExtendedProblem {
        formulation: Formulation::Simplified,
        terrain,
        threats: &[],
        wind,
        k: 0.0,
        penalty_per_m: per_m,
        clearance_m: hc,
        altitude_weight_w: w,
        vehicles,
        separation: sep,
        integration: IntegrationParams::default(),
    }
}

fn single(c: &mut Criterion) {
    let hill = report_hill(40.0, 0.0);
    let wind = Wind::calm();
    let search = ExtendedSearch::default();
    let mut af = Airframe::PIONEER_GT;
    af.max_thrust_n = af.level_trim_thrust_n(100.0 * FT);
    for (name, model) in [
        ("hill_a40_3d", Model::ThreeD),
        ("hill_a40_3d_varying_speed", Model::ThreeDVarying(af)),
    ] {
        let v = one(model);
        let p = problem(
            &hill,
            &wind,
            &v,
            1.0 / FT,
            30.0 * FT,
            1e-3,
            Separation::default(),
        );
        c.bench_function(name, |b| b.iter(|| solve_extended(black_box(&p), &search)));
    }
    let flat = Flat { height_m: 0.0 };
    let v = vec![Vehicle::two_waypoint_example()];
    let p = problem(&flat, &wind, &v, 1.0, 30.0, 1e-3, Separation::default());
    c.bench_function("waypoints_2", |b| {
        b.iter(|| solve_extended(black_box(&p), &search))
    });
}

fn cooperative(c: &mut Criterion) {
    let hill = Hills {
        base_height_m: 0.0,
        hills: vec![Hill {
            north_m: 80.0,
            east_m: 60.0,
            height_m: 20.0,
            width_b_m2: 8000.0,
        }],
    };
    let flat = Hills::default();
    let wind = Wind::calm();
    let search = ExtendedSearch::default();
    let sep = Separation {
        min_distance_m: 50.0,
        weight: 1.0,
        width_b_m2: 6400.0,
    };
    for (name, model, n) in [
        ("coop_2_pseudo", Model::Pseudo, 2),
        ("coop_3_pseudo", Model::Pseudo, 3),
        ("coop_4_pseudo", Model::Pseudo, 4),
        ("coop_2_3d", Model::ThreeD, 2),
    ] {
        let v = crossing_pairs(model, n);
        let ter: &dyn Terrain = if model.is_3d() { &flat } else { &hill };
        let p = problem(ter, &wind, &v, 1.0, 30.0, 1e-4, sep);
        c.bench_function(name, |b| b.iter(|| solve_extended(black_box(&p), &search)));
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = single, cooperative
}
criterion_main!(benches);
