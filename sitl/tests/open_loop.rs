//! Open-loop plant acceptance: trim table, English-unit oracle, modes, free fall, roll sign,
//! quaternion norm, determinism, Dryden intensities, refusal of bad aircraft files.

use nalgebra::Vector3;
use rop_sitl::dynamics::{Effectors, Model, State};
use rop_sitl::math::{quat_norm, quat_to_euler};
use rop_sitl::params::{AircraftParams, ParamsError};
use rop_sitl::plant::{Atmosphere, Plant, PlantInputs};
use rop_sitl::trim::{TrimError, TrimRequest, linearise, modes, trim};
use rop_sitl::turbulence::{Dryden, TurbulenceParams, dryden_scales};

const PIONEER: &str = include_str!("../../config/aircraft/pioneer_gt.toml");

fn params() -> AircraftParams {
    AircraftParams::from_toml_str(PIONEER).expect("pioneer file parses")
}

fn model() -> Model {
    Model::new(params())
}

/// One row of the spec's table: V, α°, δe°, T N, sp (ωn, ζ), phugoid, Dutch roll, roll τ,
/// spiral λ.
struct Row {
    v: f64,
    alpha_deg: f64,
    de_deg: f64,
    thrust_n: f64,
    sp: (f64, f64),
    ph: (f64, f64),
    dr: (f64, f64),
    roll_tau: f64,
    spiral: f64,
}

const TABLE: [Row; 3] = [
    Row {
        v: 25.0,
        alpha_deg: 5.951,
        de_deg: -0.852,
        thrust_n: 73.35,
        sp: (7.96, 0.739),
        ph: (0.484, 0.077),
        dr: (4.97, 0.514),
        roll_tau: 0.061,
        spiral: 0.206,
    },
    Row {
        v: 30.48,
        alpha_deg: 2.185,
        de_deg: 3.683,
        thrust_n: 83.35,
        sp: (9.70, 0.739),
        ph: (0.399, 0.094),
        dr: (6.06, 0.495),
        roll_tau: 0.050,
        spiral: 0.149,
    },
    Row {
        v: 33.3,
        alpha_deg: 0.920,
        de_deg: 5.207,
        thrust_n: 91.94,
        sp: (10.59, 0.738),
        ph: (0.366, 0.107),
        dr: (6.62, 0.489),
        roll_tau: 0.046,
        spiral: 0.130,
    },
];

/// The error and its whole source chain, as a user would read it.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

fn check_row(row: &Row, trim_tol: bool) {
    let m = model();
    let t = trim(&m, &TrimRequest::level(row.v, 0.0)).expect("trim");
    if trim_tol {
        assert!(
            (t.alpha_rad.to_degrees() - row.alpha_deg).abs() < 0.05,
            "alpha {}",
            t.alpha_rad.to_degrees()
        );
        assert!(
            (t.elevator_rad.to_degrees() - row.de_deg).abs() < 0.05,
            "de {}",
            t.elevator_rad.to_degrees()
        );
        assert!(
            (t.thrust_n - row.thrust_n).abs() < 0.5,
            "thrust {}",
            t.thrust_n
        );
        assert!((t.theta_rad - t.alpha_rad).abs() < 1e-12);
    }
    let md = modes(&linearise(&m, &t.state, &t.effectors)).expect("modes");
    let checks = [
        ("short period wn", md.short_period.wn, row.sp.0),
        ("short period zeta", md.short_period.zeta, row.sp.1),
        ("phugoid wn", md.phugoid.wn, row.ph.0),
        ("phugoid zeta", md.phugoid.zeta, row.ph.1),
        ("dutch roll wn", md.dutch_roll.wn, row.dr.0),
        ("dutch roll zeta", md.dutch_roll.zeta, row.dr.1),
        ("roll tau", md.roll_tau_s, row.roll_tau),
        ("spiral lambda", md.spiral_lambda, row.spiral),
    ];
    for (name, got, want) in checks {
        assert!(rel(got, want) < 0.02, "V {}: {name} {got} vs {want}", row.v);
    }
    assert!(md.spiral_lambda > 0.0, "spiral must be unstable");
}

#[test]
fn trim_and_modes_at_30_48_match_the_table() {
    check_row(&TABLE[1], true);
}

#[test]
fn trim_and_modes_at_25_and_33_3_match_the_table() {
    check_row(&TABLE[0], true);
    check_row(&TABLE[2], true);
}

#[test]
fn english_unit_oracle_to_four_digits() {
    let mut p = params();
    p.mass.mass_kg = 13.0556;
    p.environment.gravity_mps2 = 32.17;
    p.environment.sea_level_density_kgpm3 = 0.0023769;
    p.geometry.wing_area_m2 = 30.42;
    p.geometry.span_m = 16.90;
    p.geometry.chord_m = 1.80;
    p.mass.ixx_kgm2 = 34.832;
    p.mass.iyy_kgm2 = 67.08;
    p.mass.izz_kgm2 = 82.22;
    p.mass.ixz_kgm2 = -4.902;
    p.validate().expect("valid");
    let m = Model::new(p);
    let t = trim(
        &m,
        &TrimRequest {
            airspeed_mps: 120.0,
            altitude_m: 0.0,
            climb_rate_mps: 10.0,
            heading_rad: 0.0,
        },
    )
    .expect("trim");
    // Four significant digits: relative agreement within 1e-4 (δe: to its printed 4 decimals).
    let got = [
        t.alpha_rad.to_degrees(),
        t.elevator_rad.to_degrees(),
        t.thrust_n,
        t.theta_rad.to_degrees(),
    ];
    println!(
        "oracle: alpha {:.5} de {:.5} thrust {:.4} theta {:.5}",
        got[0], got[1], got[2], got[3]
    );
    assert!(rel(got[0], 4.8172) < 1e-4, "alpha {}", got[0]);
    assert!((got[1] - 0.5130).abs() < 1e-4, "de {}", got[1]);
    assert!(rel(got[2], 83.608) < 1e-4, "thrust {}", got[2]);
    assert!(rel(got[3], 9.5974) < 1e-4, "theta {}", got[3]);
}

#[test]
fn trim_refuses_impossible_requests() {
    let m = model();
    assert!(matches!(
        trim(&m, &TrimRequest::level(f64::NAN, 0.0)),
        Err(TrimError::BadRequest(_))
    ));
    assert!(matches!(
        trim(&m, &TrimRequest::level(-3.0, 0.0)),
        Err(TrimError::BadRequest(_))
    ));
    // Far too slow: needs α beyond stall or δe beyond its travel.
    assert!(trim(&m, &TrimRequest::level(8.0, 0.0)).is_err());
    // Climb beyond the thrust limit.
    let steep = TrimRequest {
        airspeed_mps: 30.0,
        altitude_m: 0.0,
        climb_rate_mps: 25.0,
        heading_rad: 0.0,
    };
    assert!(trim(&m, &steep).is_err());
}

#[test]
fn free_fall_without_aero_or_thrust() {
    let mut m = model();
    m.switches.aerodynamics = false;
    let g = m.params.environment.gravity_mps2;
    let mut plant = Plant::new(
        m,
        State::default(),
        Effectors::default(),
        Atmosphere::default(),
        1,
    );
    let dt = 0.001;
    for k in 1..=3000 {
        plant.step(dt, &PlantInputs::default());
        let t = k as f64 * dt;
        let hdot = -plant.state().velocity_ned_mps().z;
        assert!(
            (hdot + g * t).abs() < 1e-9 * (1.0 + g * t),
            "hdot {hdot} at {t}"
        );
    }
    let t = 3.0;
    assert!((plant.state().altitude_m() + 0.5 * g * t * t).abs() < 1e-6);
}

#[test]
fn positive_roll_rate_rolls_right() {
    let m = model();
    let t = trim(&m, &TrimRequest::level(30.48, 100.0)).expect("trim");
    let mut s = t.state;
    s.rates_body_rps = Vector3::new(1.0, 0.0, 0.0);
    let mut plant = Plant::new(m, s, t.effectors, Atmosphere::default(), 1);
    for _ in 0..20 {
        plant.step(
            0.001,
            &PlantInputs {
                elevator_rad: t.elevator_rad,
                throttle: t.throttle,
                ..Default::default()
            },
        );
    }
    let phi = quat_to_euler(&plant.state().attitude)[0];
    assert!(phi > 0.01, "roll {phi}");
    // And positive aileron (crate convention) rolls left.
    let mut plant = Plant::new(model(), t.state, t.effectors, Atmosphere::default(), 1);
    for _ in 0..500 {
        plant.step(
            0.001,
            &PlantInputs {
                elevator_rad: t.elevator_rad,
                aileron_rad: 0.05,
                throttle: t.throttle,
                ..Default::default()
            },
        );
    }
    assert!(quat_to_euler(&plant.state().attitude)[0] < -0.05);
}

#[test]
fn quaternion_stays_unit_after_1e5_steps() {
    let m = model();
    let t = trim(&m, &TrimRequest::level(30.48, 300.0)).expect("trim");
    let mut plant = Plant::new(m, t.state, t.effectors, Atmosphere::default(), 1);
    for k in 0..100_000 {
        // Sustained manoeuvring: alternating aileron and rudder doublets.
        let phase = ((k / 2000) % 4) as f64 - 1.5;
        plant.step(
            0.001,
            &PlantInputs {
                elevator_rad: t.elevator_rad,
                aileron_rad: 0.02 * phase,
                rudder_rad: -0.01 * phase,
                throttle: t.throttle,
            },
        );
    }
    let n = quat_norm(&plant.state().attitude);
    assert!((n - 1.0).abs() < 1e-9, "norm {n}");
    assert!(plant.state().rates_body_rps.norm() > 0.0);
}

fn turbulent_history(seed: u64) -> Vec<State> {
    let m = model();
    let t = trim(&m, &TrimRequest::level(30.48, 150.0)).expect("trim");
    let atm = Atmosphere {
        mean_wind_ned_mps: Vector3::new(0.0, 5.0, 0.0),
        turbulence: TurbulenceParams::MODERATE,
    };
    let mut plant = Plant::from_trim(m, &t, atm, seed);
    let inputs = PlantInputs {
        elevator_rad: t.elevator_rad,
        throttle: t.throttle,
        ..Default::default()
    };
    let mut out = Vec::with_capacity(5000);
    for _ in 0..5000 {
        plant.step(0.001, &inputs);
        out.push(*plant.state());
    }
    out
}

#[test]
fn same_seed_gives_bit_identical_histories() {
    let a = turbulent_history(42);
    let b = turbulent_history(42);
    let c = turbulent_history(43);
    assert!(a.iter().zip(&b).all(|(x, y)| x == y));
    assert!(a.iter().zip(&c).any(|(x, y)| x != y));
}

#[test]
fn dryden_intensities_match_the_specification() {
    let alt = 150.0;
    let v = 30.48;
    let want = dryden_scales(&TurbulenceParams::MODERATE, alt);
    // Spec formulas by hand at 150 m = 492.1 ft.
    let h = alt / 0.3048;
    let sw = 0.1 * 30.0 * 0.514444;
    assert!(rel(want.sigma_mps[2], sw) < 1e-6);
    assert!(rel(want.sigma_mps[0], sw / (0.177 + 0.000823 * h).powf(0.4)) < 1e-6);
    assert!(
        rel(
            want.length_m[0],
            h / (0.177 + 0.000823 * h).powf(1.2) * 0.3048
        ) < 1e-6
    );
    let mut d = Dryden::new(TurbulenceParams::MODERATE, 7);
    let dt = 0.01;
    let n = 4_000_000;
    let mut sum = [0.0; 3];
    let mut sq = [0.0; 3];
    for _ in 0..n {
        let g = d.step(dt, v, alt);
        for i in 0..3 {
            sum[i] += g[i];
            sq[i] += g[i] * g[i];
        }
    }
    for i in 0..3 {
        let mean = sum[i] / n as f64;
        let sigma = (sq[i] / n as f64 - mean * mean).sqrt();
        assert!(
            rel(sigma, want.sigma_mps[i]) < 0.10,
            "axis {i}: {sigma} vs {}",
            want.sigma_mps[i]
        );
    }
}

#[test]
fn bad_aircraft_files_are_refused_with_the_reason() {
    let missing = PIONEER.replace("mass_kg = 65.4\n", "");
    let e = AircraftParams::from_toml_str(&missing).expect_err("missing mass");
    assert!(matches!(e, ParamsError::Toml(_)));
    assert!(chain(&e).contains("mass_kg"), "{e}");
    let unknown = PIONEER.replace("mass_kg = 65.4", "mass_kg = 65.4\nmass_lb = 144.0");
    let e = AircraftParams::from_toml_str(&unknown).expect_err("unknown field");
    assert!(chain(&e).contains("mass_lb"), "{e}");
    assert!(chain(&e).contains("line"), "{e}");
    let negative = PIONEER.replace("mass_kg = 65.4", "mass_kg = -65.4");
    let e = AircraftParams::from_toml_str(&negative).expect_err("negative mass");
    assert!(
        matches!(
            e,
            ParamsError::Invalid {
                field: "mass.mass_kg",
                ..
            }
        ),
        "{e}"
    );
    let indefinite = PIONEER.replace("ixz_kgm2 = -0.9965", "ixz_kgm2 = -20.0");
    assert!(AircraftParams::from_toml_str(&indefinite).is_err());
    let wrong_type = PIONEER.replace("span_m = 4.316", "span_m = \"wide\"");
    assert!(AircraftParams::from_toml_str(&wrong_type).is_err());
    assert!(AircraftParams::from_toml_str("not toml at all [").is_err());
    // A control tick is whole plant steps: slower than 1 Hz or faster than the plant is
    // refused (at 1e-9 Hz a tick was 1e12 plant steps, and the run never ended).
    for rate in ["1e-9", "0.5", "2000.0"] {
        let slow = PIONEER.replace(
            "# Adaptive autopilot (the values are the code defaults; any field may be left out).\n[autopilot]\nrate_hz = 100.0",
            &format!("[autopilot]\nrate_hz = {rate}"),
        );
        assert_ne!(slow, PIONEER);
        let e = AircraftParams::from_toml_str(&slow).expect_err(rate);
        assert!(
            matches!(
                e,
                ParamsError::Invalid {
                    field: "autopilot.rate_hz",
                    ..
                }
            ),
            "{rate}: {e}"
        );
    }
}

#[test]
fn every_aircraft_file_in_config_parses() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/aircraft");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).expect("config/aircraft exists") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&path).expect("readable");
            AircraftParams::from_toml_str(&text)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 1);
}

#[test]
fn open_loop_from_trim_holds_and_responds_to_a_doublet() {
    use rop_sitl::openloop::{InputSchedule, SAMPLE_HEADER, fly_open_loop};
    let m = model();
    let t = trim(&m, &TrimRequest::level(30.48, 150.0)).expect("trim");
    let calm = InputSchedule::from_csv_str(
        "t_s,elevator_deg,aileron_deg,rudder_deg,throttle\n0,0,0,0,0\n",
    )
    .expect("schedule");
    let hold = fly_open_loop(model(), &t, &calm, 10.0, 0.1).expect("flies");
    let last = hold.last().expect("samples");
    assert!((last.t_s - 10.0).abs() < 1e-6);
    assert!(
        (last.position_ned_m[2] + 150.0).abs() < 0.05,
        "altitude drift {}",
        last.position_ned_m[2]
    );
    assert!((last.airspeed_mps - 30.48).abs() < 0.01);
    assert!((last.alpha_deg - t.alpha_rad.to_degrees()).abs() < 0.01);
    // Nose-down elevator doublet (+δe trailing edge down) pitches the nose down first.
    let doublet = InputSchedule::from_csv_str(
        "t_s,elevator_deg,aileron_deg,rudder_deg,throttle\n0,0,0,0,0\n1,2,0,0,0\n1.5,-2,0,0,0\n2,0,0,0,0\n",
    )
    .expect("schedule");
    let run = fly_open_loop(model(), &t, &doublet, 5.0, 0.01).expect("flies");
    let at = |ts: f64| {
        run.iter()
            .find(|s| (s.t_s - ts).abs() < 0.006)
            .expect("sample")
    };
    assert!(at(1.5).rates_dps[1] < -1.0, "q {}", at(1.5).rates_dps[1]);
    assert!(at(1.5).euler_deg[1] < t.theta_rad.to_degrees());
    let mut text = String::new();
    run[0].csv_row(&mut text);
    assert_eq!(
        text.trim_end().split(',').count(),
        SAMPLE_HEADER.split(',').count()
    );
}
