//! Criterion benchmarks: a single-hill pseudo-3-D solve (the report's Table 4.1 case,
//! 25 s on a 1.8 GHz Pentium IV) and a solve over the real DEM.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rop_planner::grid::{AsciiGrid, GridTerrain};
use rop_planner::{
    CostParams, Formulation, Hill, Hills, IntegrationParams, Problem, SearchParams, Target,
    Terrain, Wind, solve,
};

use rop_planner::cases::{FT, jacksboro_placement, report_hill};

#[allow(clippy::too_many_arguments)]
fn problem<'a>(
    form: Formulation,
    terrain: &'a dyn Terrain,
    wind: &'a Wind,
    k: f64,
    start: (f64, f64),
    target: (f64, f64),
    v: f64,
    per_m: f64,
) -> Problem<'a> {
    Problem {
        formulation: form,
        terrain,
        threats: &[],
        wind,
        cost: CostParams {
            k,
            airspeed_mps: v,
            penalty_per_m: per_m,
        },
        start_north_m: start.0,
        start_east_m: start.1,
        target: Target::fixed(target.0, target.1),
        clearance_m: 0.0,
        integration: IntegrationParams::default(),
    }
}

fn single_hill(c: &mut Criterion) {
    let hill = report_hill(40.0, 0.0);
    let wind = Wind::calm();
    let search = SearchParams::default();
    for (name, form, k) in [
        ("single_hill_simplified_k0.5", Formulation::Simplified, 0.5),
        ("single_hill_ltp_k0", Formulation::LocalTangentPlane, 0.0),
        ("single_hill_simplified_k1", Formulation::Simplified, 1.0),
    ] {
        let p = problem(
            form,
            &hill,
            &wind,
            k,
            (0.0, 0.0),
            (700.0 * FT, 0.0),
            100.0 * FT,
            1.0 / FT,
        );
        c.bench_function(name, |b| b.iter(|| solve(black_box(&p), &search)));
        let off = SearchParams {
            global: None,
            ..search
        };
        c.bench_function(&format!("{name}_stage_off"), |b| {
            b.iter(|| solve(black_box(&p), &off))
        });
    }
}

/// Six hills on alternating sides of the line (K = 0.6): the sweep alone returns the
/// extremal over them; the global stage finds the one around.
fn hill_field(c: &mut Criterion) {
    let hills = Hills {
        base_height_m: 0.0,
        hills: (0..6)
            .map(|i| Hill {
                north_m: (120.0 + 95.0 * i as f64) * FT,
                east_m: if i % 2 == 0 { 50.0 } else { -50.0 } * FT,
                height_m: 45.0 * FT,
                width_b_m2: 9000.0 * FT * FT,
            })
            .collect(),
    };
    let wind = Wind::calm();
    let search = SearchParams::default();
    let p = problem(
        Formulation::Simplified,
        &hills,
        &wind,
        0.6,
        (0.0, 0.0),
        (700.0 * FT, 0.0),
        100.0 * FT,
        1.0 / FT,
    );
    c.bench_function("hills6_simplified_k0.6", |b| {
        b.iter(|| solve(black_box(&p), &search))
    });
    let off = SearchParams {
        global: None,
        ..search
    };
    c.bench_function("hills6_simplified_k0.6_stage_off", |b| {
        b.iter(|| solve(black_box(&p), &off))
    });
}

fn dem(c: &mut Criterion) {
    let Ok(text) = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/terrain/jacksboro_fault_dem.asc"
    )) else {
        return;
    };
    let Ok(grid) = AsciiGrid::parse(&text) else {
        return;
    };
    let (geo, opt) = jacksboro_placement();
    let Ok(ter) = GridTerrain::new(&grid, geo, &opt) else {
        return;
    };
    let wind = Wind::calm();
    let search = SearchParams::default();
    let p = problem(
        Formulation::LocalTangentPlane,
        &ter,
        &wind,
        1.0,
        (-2000.0, -1500.0),
        (2500.0, 1500.0),
        30.0,
        1.0,
    );
    c.bench_function("dem_ltp_k1", |b| b.iter(|| solve(black_box(&p), &search)));
    let p = Problem {
        cost: CostParams { k: 0.5, ..p.cost },
        ..p
    };
    c.bench_function("dem_ltp_k0.5", |b| b.iter(|| solve(black_box(&p), &search)));
    let off = SearchParams {
        global: None,
        ..search
    };
    c.bench_function("dem_ltp_k0.5_stage_off", |b| {
        b.iter(|| solve(black_box(&p), &off))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = single_hill, hill_field, dem
}
criterion_main!(benches);
