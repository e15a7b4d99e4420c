//! The benchmark cases, one solve each (or `N` repetitions), for `valgrind --tool=callgrind`
//! and for checking that a speed-up leaves the results unchanged:
//! `cargo run --release -p rop-planner --example profile -- CASE [N]`, CASE one of
//! single_hill_simplified_k0.5, single_hill_ltp_k0, single_hill_simplified_k1, dem_ltp_k1,
//! hill_a40_3d, hill_a40_3d_varying_speed, waypoints_2, coop_2_pseudo, coop_3_pseudo,
//! coop_4_pseudo, coop_2_3d, hills6_simplified_k0.6, or `all` (prints each result); a
//! pseudo-3-D case with `_stage_off` appended runs without the global stage.

use rop_planner::grid::{AsciiGrid, GridTerrain};
use rop_planner::{
    Airframe, CostParams, ExtendedProblem, ExtendedSearch, Flat, Formulation, Hill, Hills,
    IntegrationParams, Model, Problem, SearchParams, Separation, Target, Terrain, Vehicle, Wind,
    solve, solve_extended,
};

use rop_planner::cases::{FT, crossing_pairs, jacksboro_placement, report_hill};

fn hill() -> Hills {
    report_hill(40.0, 0.0)
}

fn core(name: &str, n: usize) -> Option<String> {
    // `CASE_stage_off`: the same case without the global stage
    let (name, stage) = match name.strip_suffix("_stage_off") {
        Some(base) => (base, false),
        None => (name, true),
    };
    let wind = Wind::calm();
    let (form, k, ter, start, target, v, per_m): (_, _, Box<dyn Terrain>, _, _, _, _) = match name {
        "single_hill_simplified_k0.5" => (
            Formulation::Simplified,
            0.5,
            Box::new(hill()),
            (0.0, 0.0),
            (700.0 * FT, 0.0),
            100.0 * FT,
            1.0 / FT,
        ),
        "single_hill_ltp_k0" => (
            Formulation::LocalTangentPlane,
            0.0,
            Box::new(hill()),
            (0.0, 0.0),
            (700.0 * FT, 0.0),
            100.0 * FT,
            1.0 / FT,
        ),
        "single_hill_simplified_k1" => (
            Formulation::Simplified,
            1.0,
            Box::new(hill()),
            (0.0, 0.0),
            (700.0 * FT, 0.0),
            100.0 * FT,
            1.0 / FT,
        ),
        "dem_ltp_k1" => {
            let text = std::fs::read_to_string(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../config/terrain/jacksboro_fault_dem.asc"
            ))
            .ok()?;
            let grid = AsciiGrid::parse(&text).ok()?;
            let (geo, opt) = jacksboro_placement();
            (
                Formulation::LocalTangentPlane,
                1.0,
                Box::new(GridTerrain::new(&grid, geo, &opt).ok()?),
                (-2000.0, -1500.0),
                (2500.0, 1500.0),
                30.0,
                1.0,
            )
        }
        "hills6_simplified_k0.6" => (
            Formulation::Simplified,
            0.6,
            Box::new(Hills {
                base_height_m: 0.0,
                hills: (0..6)
                    .map(|i| Hill {
                        north_m: (120.0 + 95.0 * i as f64) * FT,
                        east_m: if i % 2 == 0 { 50.0 } else { -50.0 } * FT,
                        height_m: 45.0 * FT,
                        width_b_m2: 9000.0 * FT * FT,
                    })
                    .collect(),
            }),
            (0.0, 0.0),
            (700.0 * FT, 0.0),
            100.0 * FT,
            1.0 / FT,
        ),
        _ => return None,
    };
    let p = Problem {
        formulation: form,
        terrain: ter.as_ref(),
        threats: &[],
        wind: &wind,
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
    };
    let search = SearchParams {
        global: if stage {
            SearchParams::default().global
        } else {
            None
        },
        ..SearchParams::default()
    };
    let mut out = String::new();
    for _ in 0..n {
        let s = solve(&p, &search).ok()?;
        let b = s.best.as_ref();
        out = format!(
            "valid {} tf {:.10} cost {:.10} heading {:.10} shots {} extremals {} others {:?}",
            s.valid,
            b.map_or(f64::NAN, |e| e.tf_s),
            b.map_or(f64::NAN, |e| e.cost),
            b.map_or(f64::NAN, |e| e.heading0_rad),
            s.diagnostics.shots,
            s.diagnostics.extremals,
            s.others
                .iter()
                .map(|e| format!("{:.8}", e.cost))
                .collect::<Vec<_>>()
        );
    }
    Some(out)
}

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

fn extended(name: &str, n: usize) -> Option<String> {
    let wind = Wind::calm();
    let mut af = Airframe::PIONEER_GT;
    af.max_thrust_n = af.level_trim_thrust_n(100.0 * FT);
    let coop_hill = Hills {
        base_height_m: 0.0,
        hills: vec![Hill {
            north_m: 80.0,
            east_m: 60.0,
            height_m: 20.0,
            width_b_m2: 8000.0,
        }],
    };
    let sep = Separation {
        min_distance_m: 50.0,
        weight: 1.0,
        width_b_m2: 6400.0,
    };
    let (ter, vehicles, per_m, hc, w, sep): (Box<dyn Terrain>, _, _, _, _, _) = match name {
        "hill_a40_3d" => (
            Box::new(hill()),
            one(Model::ThreeD),
            1.0 / FT,
            30.0 * FT,
            1e-3,
            Separation::default(),
        ),
        "hill_a40_3d_varying_speed" => (
            Box::new(hill()),
            one(Model::ThreeDVarying(af)),
            1.0 / FT,
            30.0 * FT,
            1e-3,
            Separation::default(),
        ),
        "waypoints_2" => (
            Box::new(Flat { height_m: 0.0 }),
            vec![Vehicle::two_waypoint_example()],
            1.0,
            30.0,
            1e-3,
            Separation::default(),
        ),
        "coop_2_pseudo" => (
            Box::new(coop_hill),
            crossing_pairs(Model::Pseudo, 2),
            1.0,
            30.0,
            1e-4,
            sep,
        ),
        "coop_3_pseudo" => (
            Box::new(coop_hill),
            crossing_pairs(Model::Pseudo, 3),
            1.0,
            30.0,
            1e-4,
            sep,
        ),
        "coop_4_pseudo" => (
            Box::new(coop_hill),
            crossing_pairs(Model::Pseudo, 4),
            1.0,
            30.0,
            1e-4,
            sep,
        ),
        "coop_2_3d" => (
            Box::new(Hills::default()),
            crossing_pairs(Model::ThreeD, 2),
            1.0,
            30.0,
            1e-4,
            sep,
        ),
        _ => return None,
    };
    let p = ExtendedProblem {
        formulation: Formulation::Simplified,
        terrain: ter.as_ref(),
        threats: &[],
        wind: &wind,
        k: 0.0,
        penalty_per_m: per_m,
        clearance_m: hc,
        altitude_weight_w: w,
        vehicles: &vehicles,
        separation: sep,
        integration: IntegrationParams::default(),
    };
    let search = ExtendedSearch::default();
    let mut out = String::new();
    for _ in 0..n {
        let s = solve_extended(&p, &search).ok()?;
        out = format!(
            "valid {} cost {:.10} tf {:?} shots {} gens {} extremals {} method {:?}",
            s.valid,
            s.cost,
            s.vehicles
                .iter()
                .map(|v| format!("{:.8}", v.tf_s))
                .collect::<Vec<_>>(),
            s.diagnostics.shots,
            s.diagnostics.generations,
            s.diagnostics.extremals,
            s.diagnostics.method,
        );
    }
    Some(out)
}

const CASES: [&str; 12] = [
    "single_hill_simplified_k0.5",
    "single_hill_ltp_k0",
    "single_hill_simplified_k1",
    "dem_ltp_k1",
    "hills6_simplified_k0.6",
    "hill_a40_3d",
    "hill_a40_3d_varying_speed",
    "waypoints_2",
    "coop_2_pseudo",
    "coop_3_pseudo",
    "coop_4_pseudo",
    "coop_2_3d",
];

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let case = args.get(1).map_or("all", String::as_str);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let names: Vec<&str> = if case == "all" {
        CASES.to_vec()
    } else {
        vec![case]
    };
    for name in names {
        let r = core(name, n).or_else(|| extended(name, n));
        println!("{name}: {}", r.unwrap_or_else(|| "unknown case".into()));
    }
}
