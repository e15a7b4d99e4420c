//! The extended planner: closed forms of every model against finite differences of its
//! Hamiltonian, waypoints, 3-D at constant and varying speed (Table 5.1), a direct
//! transcription of the 3-D problem, and cooperative planning with separation.

use rop_planner::formulation::Fields;
use rop_planner::vehicle::{self, Controls, Coupling, Env, Initial, NV};
use rop_planner::*;

const FT: f64 = 0.3048;

fn hill(a_ft: f64) -> Hills {
    Hills {
        base_height_m: 0.0,
        hills: vec![Hill {
            north_m: 350.0 * FT,
            east_m: 0.0,
            height_m: a_ft * FT,
            width_b_m2: 10_000.0 * FT * FT,
        }],
    }
}

fn fields_at(t: &dyn Terrain, w: &Wind, n: f64, e: f64) -> Fields {
    let ts = t.sample(n, e);
    Fields {
        terrain: ts,
        g: ts.f,
        gx: ts.fx,
        gy: ts.fy,
        gt: 0.0,
        wind: w.sample(n, e),
    }
}

fn trim_airframe() -> Airframe {
    let mut af = Airframe::PIONEER_GT;
    af.max_thrust_n = af.level_trim_thrust_n(100.0 * FT);
    af
}

/// Indices of the state (positions) and costates of each model, and its controls.
fn layout(m: &Model) -> (Vec<usize>, Vec<usize>) {
    match m {
        Model::Pseudo => (vec![0, 1], vec![2, 3]),
        Model::SmoothTurn { .. } => (vec![0, 1, 2], vec![3, 4, 5]),
        Model::ThreeD => (vec![0, 1, 2], vec![3, 4, 5]),
        Model::ThreeDVarying(_) => (vec![0, 1, 2, 3], vec![4, 5, 6, 7]),
    }
}

/// Checks one model at one state: ẋ = H_λ, λ̇ = −H_x, H_u = 0 and H_uu > 0 at the
/// optimal controls, and the reported H equal to the definition, all by central
/// differences of `vehicle::hamiltonian` alone.
fn check_model(m: Model, form: Formulation, windy: bool, coupled: bool) {
    let ter = Hills {
        base_height_m: 2.0,
        hills: vec![
            Hill {
                north_m: 100.0,
                east_m: 20.0,
                height_m: 15.0,
                width_b_m2: 3000.0,
            },
            Hill {
                north_m: 160.0,
                east_m: -30.0,
                height_m: 9.0,
                width_b_m2: 2000.0,
            },
        ],
    };
    let wind = if windy {
        Wind {
            north_mps: 1.5,
            east_mps: -2.0,
            gradient_per_s: [[0.002, -0.001], [0.0015, -0.003]],
            vortices: vec![],
        }
    } else {
        Wind::calm()
    };
    let env = Env {
        formulation: form,
        k: 0.4,
        penalty_per_m: 1.0 / FT,
        clearance_m: 10.0,
        altitude_weight_w: 2e-4,
    };
    let cp = if coupled {
        Coupling {
            penalty: 0.3,
            gradient: [0.002, -0.001, 0.0005],
        }
    } else {
        Coupling::default()
    };
    let v = 30.0;
    let mut y = [0.0; NV];
    let (xs, ls) = layout(&m);
    let base = [95.0, 8.0, 0.4, 31.0];
    for (k, &i) in xs.iter().enumerate() {
        y[i] = base[k];
    }
    if m.is_3d() {
        y[2] = 40.0;
    }
    let lam = [-0.02, -0.011, 0.004, -0.05];
    for (k, &i) in ls.iter().enumerate() {
        y[i] = lam[k];
    }
    let fl_at = |yy: &[f64; NV]| fields_at(&ter, &wind, yy[0], yy[1]);
    let ev = vehicle::eval(&m, &env, &fl_at(&y), v, &y, &cp);
    let u0 = ev.controls;
    // the coupling's gradient is constant here, so its penalty varies linearly in x, y, z
    let h_of = |yy: &[f64; NV], u: &Controls| {
        let dp = (yy[0] - y[0]) * cp.gradient[0]
            + (yy[1] - y[1]) * cp.gradient[1]
            + if m.is_3d() {
                (yy[2] - y[2]) * cp.gradient[2]
            } else {
                0.0
            };
        let c = Coupling {
            penalty: cp.penalty + 2.0 * dp,
            gradient: cp.gradient,
        };
        vehicle::hamiltonian(&m, &env, &fl_at(yy), v, yy, u, &c, 0.5)
    };
    let h0 = h_of(&y, &u0);
    assert!(
        (h0 - ev.hamiltonian).abs() < 1e-9 * h0.abs().max(1.0),
        "{m:?}: H {h0} vs {}",
        ev.hamiltonian
    );
    let d = 1e-5;
    for (k, &i) in xs.iter().enumerate() {
        // state rate = ∂H/∂λ
        let li = ls[k];
        let (mut a, mut b) = (y, y);
        a[li] += d;
        b[li] -= d;
        let fd = (h_of(&a, &u0) - h_of(&b, &u0)) / (2.0 * d);
        assert!(
            (fd - ev.rate[i]).abs() < 1e-6 * fd.abs().max(1.0),
            "{m:?} {form:?}: ẋ[{i}] {} vs H_λ {fd}",
            ev.rate[i]
        );
        // costate rate = −∂H/∂x
        let (mut a, mut b) = (y, y);
        a[i] += d;
        b[i] -= d;
        let fd = -(h_of(&a, &u0) - h_of(&b, &u0)) / (2.0 * d);
        assert!(
            (fd - ev.rate[li]).abs() < 1e-6 * fd.abs().max(1e-3),
            "{m:?} {form:?} wind {windy}: λ̇[{li}] {} vs −H_x {fd}",
            ev.rate[li]
        );
    }
    // optimality and Legendre-Clebsch in the controls
    let du = 1e-4;
    let mut dirs: Vec<Controls> = Vec::new();
    match m {
        Model::Pseudo => dirs.push(Controls {
            psi: du,
            ..Controls::default()
        }),
        Model::SmoothTurn { .. } => dirs.push(Controls {
            u: du,
            ..Controls::default()
        }),
        _ => {
            dirs.push(Controls {
                psi: du,
                ..Controls::default()
            });
            dirs.push(Controls {
                gamma: du,
                ..Controls::default()
            });
        }
    }
    let add = |a: &Controls, b: &Controls, s: f64| Controls {
        psi: a.psi + s * b.psi,
        gamma: a.gamma + s * b.gamma,
        u: a.u + s * b.u,
    };
    let mut min_curv = f64::INFINITY;
    for dd in &dirs {
        let hp = h_of(&y, &add(&u0, dd, 1.0));
        let hm = h_of(&y, &add(&u0, dd, -1.0));
        let hu = (hp - hm) / (2.0 * du);
        let huu = (hp - 2.0 * h0 + hm) / (du * du);
        assert!(hu.abs() < 1e-7 * h0.abs().max(1.0), "{m:?}: H_u = {hu}");
        assert!(huu > 0.0, "{m:?}: H_uu = {huu}");
        min_curv = min_curv.min(huu);
    }
    // the reported Legendre-Clebsch margin is the smallest eigenvalue of H_uu (diagonal here)
    assert!(
        (min_curv - ev.legendre).abs() < 1e-3 * ev.legendre.abs(),
        "{m:?}: {min_curv} vs {}",
        ev.legendre
    );
    // Weierstrass: H at any other control is not lower
    for k in 0..24 {
        let q = f64::from(k) / 24.0 * std::f64::consts::TAU;
        let alt = match m {
            Model::SmoothTurn { .. } => Controls {
                u: u0.u + 0.3 * q.sin(),
                ..u0
            },
            _ => Controls {
                psi: u0.psi + q,
                gamma: (0.9 * q.sin()).clamp(-1.5, 1.5),
                u: 0.0,
            },
        };
        assert!(
            h_of(&y, &alt) >= h0 - 1e-12,
            "{m:?}: Weierstrass at {alt:?}"
        );
    }
    assert!(vehicle::weierstrass_excess(&m, &y, &ev) >= 0.0);
}

#[test]
fn every_model_matches_finite_differences_of_its_hamiltonian() {
    for m in [
        Model::Pseudo,
        Model::SmoothTurn { turn_weight_w: 3.0 },
        Model::ThreeD,
        Model::ThreeDVarying(trim_airframe()),
    ] {
        for form in [Formulation::Simplified, Formulation::LocalTangentPlane] {
            for (windy, coupled) in [(false, false), (true, false), (false, true), (true, true)] {
                check_model(m, form, windy, coupled);
            }
        }
    }
}

/// The initial costates satisfy H = h and H_u = 0 at the chosen initial controls.
#[test]
fn initial_costates_satisfy_the_optimality_conditions() {
    let ter = hill(40.0);
    let wind = Wind {
        north_mps: 2.0,
        east_mps: 1.0,
        ..Wind::calm()
    };
    let env = Env {
        formulation: Formulation::Simplified,
        k: 0.3,
        penalty_per_m: 1.0 / FT,
        clearance_m: 9.0,
        altitude_weight_w: 1e-4,
    };
    let fl = fields_at(&ter, &wind, 60.0, 5.0);
    for m in [
        Model::Pseudo,
        Model::SmoothTurn { turn_weight_w: 2.0 },
        Model::ThreeD,
        Model::ThreeDVarying(trim_airframe()),
    ] {
        let ini = Initial {
            heading_rad: 0.3,
            gamma_rad: 0.1,
            costate_direction_rad: 0.2,
            turn_rate_rps: 0.05,
            lambda_v: -0.05,
            h_share: 0.1,
            altitude_m: 25.0,
        };
        let y =
            vehicle::initial_state(&m, &env, &fl, 30.0, (60.0, 5.0), &ini, &Coupling::default())
                .unwrap_or_else(|| panic!("{m:?}"));
        let ev = vehicle::eval(&m, &env, &fl, 30.0, &y, &Coupling::default());
        assert!(
            (ev.hamiltonian - 0.1).abs() < 1e-9,
            "{m:?}: H = {}",
            ev.hamiltonian
        );
        match m {
            Model::SmoothTurn { .. } => assert!((ev.controls.u - 0.05).abs() < 1e-12),
            Model::Pseudo => assert!((ev.controls.psi - 0.3).abs() < 1e-9),
            _ => {
                assert!(
                    (ev.controls.psi - 0.3).abs() < 1e-9,
                    "{m:?} ψ {}",
                    ev.controls.psi
                );
                assert!(
                    (ev.controls.gamma - 0.1).abs() < 1e-9,
                    "{m:?} γ {}",
                    ev.controls.gamma
                );
            }
        }
    }
}

fn flat() -> Flat {
    Flat { height_m: 0.0 }
}

fn smooth_vehicle(
    w: f64,
    waypoints: Vec<(f64, f64)>,
    target: (f64, f64),
    heading: Option<f64>,
) -> Vehicle {
    Vehicle {
        model: Model::SmoothTurn { turn_weight_w: w },
        airspeed_mps: 30.0,
        start_north_m: 0.0,
        start_east_m: 0.0,
        start_altitude_m: None,
        initial_heading_rad: heading,
        waypoints,
        target_north_m: target.0,
        target_east_m: target.1,
    }
}

fn problem<'a>(
    terrain: &'a dyn Terrain,
    wind: &'a Wind,
    vehicles: &'a [Vehicle],
    k: f64,
) -> ExtendedProblem<'a> {
    ExtendedProblem {
        formulation: Formulation::Simplified,
        terrain,
        threats: &[],
        wind,
        k,
        penalty_per_m: 1.0,
        clearance_m: 30.0,
        altitude_weight_w: 1e-3,
        vehicles,
        separation: Separation::default(),
        integration: IntegrationParams::default(),
    }
}

/// Heading continuity: no jump between consecutive nodes larger than the turn rate allows.
fn assert_smooth(tr: &Trajectory, max_rate: f64) {
    for w in tr.samples.windows(2) {
        let dt = w[1].t_s - w[0].t_s;
        let dh = (w[1].heading_rad - w[0].heading_rad).abs();
        assert!(
            dh <= max_rate * dt + 1e-9,
            "heading jumps {dh} rad in {dt} s at t = {}",
            w[0].t_s
        );
    }
}

#[test]
fn waypoint_path_meets_every_waypoint_with_continuous_heading() {
    let ter = flat();
    let wind = Wind::calm();
    let wps = vec![(100.0, 40.0), (220.0, -30.0)];
    let veh = [smooth_vehicle(
        8.0,
        wps.clone(),
        (320.0, 0.0),
        Some(0.4f64.atan()),
    )];
    let p = problem(&ter, &wind, &veh, 0.0);
    let s = solve_extended(&p, &ExtendedSearch::default()).unwrap_or_else(|e| panic!("{e}"));
    assert!(s.valid, "{:?}", s.diagnostics);
    let v = &s.vehicles[0];
    assert!(v.miss_m <= 1e-3, "target miss {}", v.miss_m);
    assert_eq!(v.waypoint_miss_m.len(), 2);
    for (k, m) in v.waypoint_miss_m.iter().enumerate() {
        assert!(*m <= 1e-3, "waypoint {k} missed by {m} m");
        // the trajectory passes through it
        let (wn, we) = wps[k];
        let closest = v
            .trajectory
            .samples
            .iter()
            .map(|p| (p.north_m - wn).hypot(p.east_m - we))
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest < 1e-3,
            "trajectory passes {closest} m from waypoint {k}"
        );
    }
    // flyable: the turn rate stays within a 60° bank at 30 m/s (g tan 60° / V), and the
    // heading is continuous
    let bank60 = 9.80665 * 3f64.sqrt() / 30.0;
    assert!(
        v.max_turn_rate_rps < bank60,
        "turn rate {}",
        v.max_turn_rate_rps
    );
    assert_smooth(&v.trajectory, bank60);
    // the final heading is free: the final turn rate λψ/2W vanishes
    assert!(v.run.terminal[0].abs() < 1e-6);
    // H ≡ 0 along the path
    for nd in &v.run.nodes {
        assert!(
            nd.eval.hamiltonian.abs() < 1e-6,
            "H = {} at t = {}",
            nd.eval.hamiltonian,
            nd.t_s
        );
    }
    assert!(
        s.diagnostics.unknowns == 4,
        "ψ fixed: φ0, u0 and one ν per waypoint"
    );
}

/// Figure 2.2 without its heading jump: over flat ground the pseudo-3-D path with one
/// waypoint is two straight legs with a corner; with the heading a state it is a smooth
/// curve through the waypoint, slightly longer than the corner path, converging to it as
/// W → 0.
#[test]
fn one_waypoint_on_flat_ground_gives_the_smooth_curve() {
    let ter = flat();
    let wind = Wind::calm();
    let wp: (f64, f64) = (150.0, 60.0);
    let corner = wp.0.hypot(wp.1) + (300.0 - wp.0).hypot(wp.1);
    let mut prev_tf = f64::INFINITY;
    let mut prev_rate = 0.0;
    for w in [32.0, 16.0, 8.0] {
        let veh = [smooth_vehicle(w, vec![wp], (300.0, 0.0), None)];
        let p = problem(&ter, &wind, &veh, 0.0);
        let s = solve_extended(&p, &ExtendedSearch::default()).unwrap_or_else(|e| panic!("{e}"));
        assert!(s.valid, "W = {w}: {:?}", s.diagnostics);
        let v = &s.vehicles[0];
        assert!(v.waypoint_miss_m[0] <= 1e-3 && v.miss_m <= 1e-3);
        let len = v.trajectory.length_m();
        assert!(
            len > corner - 1e-6,
            "W = {w}: {len} shorter than the corner path {corner}"
        );
        assert!(
            v.tf_s < prev_tf,
            "W = {w}: tf {} not below {prev_tf}",
            v.tf_s
        );
        assert!(v.max_turn_rate_rps > prev_rate, "a smaller W turns harder");
        assert_smooth(&v.trajectory, v.max_turn_rate_rps * 1.01);
        // symmetric about the waypoint's line: the heading there is north
        let at = v.trajectory.samples.iter().min_by(|a, b| {
            (a.north_m - wp.0)
                .hypot(a.east_m - wp.1)
                .total_cmp(&(b.north_m - wp.0).hypot(b.east_m - wp.1))
        });
        let h = at.map_or(f64::NAN, |s| s.heading_rad);
        assert!(h.abs() < 0.02, "W = {w}: heading at the waypoint {h}");
        eprintln!(
            "W = {w}: tf = {:.4} s, length {len:.2} m (corner {corner:.2}), max turn {:.3} rad/s",
            v.tf_s, v.max_turn_rate_rps
        );
        prev_tf = v.tf_s;
        prev_rate = v.max_turn_rate_rps;
    }
    assert!(
        prev_tf < corner / 30.0 * 1.02,
        "W → 0 approaches the corner path"
    );
}
