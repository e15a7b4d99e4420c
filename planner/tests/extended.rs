//! The extended planner: closed forms of every model against finite differences of its
//! Hamiltonian, waypoints, 3-D at constant and varying speed (Table 5.1), a direct
//! transcription of the 3-D problem, and cooperative planning with separation.

use rop_planner::extended::ExtendedMethod;
use rop_planner::formulation::Fields;
use rop_planner::vehicle::{self, Controls, Coupling, Env, Initial, NV};
use rop_planner::*;

use rop_planner::cases::{FT, crossing_pairs, report_hill};

fn hill(a_ft: f64) -> Hills {
    report_hill(a_ft, 0.0)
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
    // Levenberg-Marquardt from the straight-leg guess (the default), and the GA path
    let mut costs = Vec::new();
    for lm_from_guess in [true, false] {
        let search = ExtendedSearch {
            lm_from_guess,
            ..ExtendedSearch::default()
        };
        let s = solve_extended(&p, &search).unwrap_or_else(|e| panic!("{e}"));
        let expect = if lm_from_guess {
            ExtendedMethod::LmFromGuess
        } else {
            ExtendedMethod::GeneticThenLm
        };
        assert_eq!(s.diagnostics.method, expect);
        check_waypoint_solution(&s, &wps);
        costs.push(s.cost);
    }
    // the same extremal, to the search's tolerances
    assert!((costs[0] - costs[1]).abs() < 1e-4 * costs[1], "{costs:?}");
}

fn check_waypoint_solution(s: &ExtendedSolution, wps: &[(f64, f64)]) {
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

fn report_3d(model: Model, a_ft: f64, terrain: &Hills) -> ExtendedSolution {
    let wind = Wind::calm();
    let veh = [Vehicle {
        model,
        airspeed_mps: 100.0 * FT,
        start_north_m: 0.0,
        start_east_m: 0.0,
        start_altitude_m: None,
        initial_heading_rad: None,
        waypoints: vec![],
        target_north_m: 700.0 * FT,
        target_east_m: 0.0,
    }];
    let p = ExtendedProblem {
        formulation: Formulation::LocalTangentPlane,
        terrain,
        threats: &[],
        wind: &wind,
        k: 0.0,
        penalty_per_m: 1.0 / FT,
        clearance_m: 30.0 * FT,
        altitude_weight_w: 1e-3,
        vehicles: &veh,
        separation: Separation::default(),
        integration: IntegrationParams::default(),
    };
    let s = solve_extended(&p, &ExtendedSearch::default()).unwrap_or_else(|e| panic!("{e}"));
    assert!(s.valid, "A = {a_ft} {model:?}: {:?}", s.diagnostics);
    let v = &s.vehicles[0];
    assert!(v.miss_m < 1e-3 && v.min_clearance_m > 0.0);
    for nd in &v.run.nodes {
        assert!(nd.eval.legendre > 0.0, "Legendre-Clebsch at t = {}", nd.t_s);
        assert!(
            nd.eval.hamiltonian.abs() < 1e-5,
            "H = {} at t = {}",
            nd.eval.hamiltonian,
            nd.t_s
        );
    }
    s
}

/// Table 5.1 (K = 0, 100 ft/s, 700 ft, b = 10,000 ft², W = 10⁻³/ft², h_c = 30 ft): the
/// 3-D path may leave the clearance, so its J cannot exceed the LTP's (which flies the
/// clearance exactly): tf_3D < tf_LTP; the varying-speed aircraft (Pioneer, thrust at
/// the level trim value of 100 ft/s) loses speed over the hill: tf_3DV > tf_LTP.
#[test]
fn single_hill_3d_and_varying_speed_bracket_the_ltp_as_in_table_5_1() {
    let report = [(30.0, 7.06, 7.27), (40.0, 7.11, 7.37), (50.0, 7.16, 7.45)];
    let mut prev = (0.0, 0.0);
    for (a, r3d, r3dv) in report {
        let ter = hill(a);
        let wind = Wind::calm();
        let core = Problem {
            formulation: Formulation::LocalTangentPlane,
            terrain: &ter,
            threats: &[],
            wind: &wind,
            cost: CostParams {
                k: 0.0,
                airspeed_mps: 100.0 * FT,
                penalty_per_m: 1.0 / FT,
            },
            start_north_m: 0.0,
            start_east_m: 0.0,
            target: Target::fixed(700.0 * FT, 0.0),
            clearance_m: 0.0,
            integration: IntegrationParams::default(),
        };
        let ltp = solve(&core, &SearchParams::default()).unwrap_or_else(|e| panic!("{e}"));
        let ltp_tf = ltp.best.as_ref().map_or(f64::NAN, |b| b.tf_s);
        let s3 = report_3d(Model::ThreeD, a, &ter);
        let s3v = report_3d(Model::ThreeDVarying(trim_airframe()), a, &ter);
        let (t3, c3) = (s3.vehicles[0].tf_s, s3.vehicles[0].cost);
        let (t3v, c3v) = (s3v.vehicles[0].tf_s, s3v.vehicles[0].cost);
        eprintln!(
            "A = {a}: LTP tf {ltp_tf:.4}; 3-D tf {t3:.4} cost {c3:.4} (report {r3d}); varying tf {t3v:.4} cost {c3v:.4} (report {r3dv})"
        );
        assert!(t3 < ltp_tf && c3 < ltp_tf + 1e-9, "3-D above the LTP bound");
        assert!(t3v > ltp_tf, "varying speed not slower than the LTP");
        assert!((t3 - r3d).abs() < 0.05, "3-D tf {t3} vs report {r3d}");
        assert!(
            (t3v - r3dv).abs() < 0.12,
            "varying tf {t3v} vs report {r3dv}"
        );
        // a higher hill takes longer in both
        assert!(t3 > prev.0 && t3v > prev.1);
        prev = (t3, t3v);
        // the varying-speed run ends with free speed and altitude: λV(tf) = λz(tf) = 0
        assert!(s3v.vehicles[0].run.terminal.iter().all(|r| r.abs() < 1e-6));
    }
}

/// A direct solution of the same 3-D problem: the path in the vertical plane through the
/// hill (the extremal has ψ ≡ 0 by symmetry) as altitudes z_k over a uniform grid in x,
/// J = Σ C(midpoint)·|ΔP|/V minimised by Newton's method on its tridiagonal Hessian. Its
/// cost and path converge to the indirect extremal's.
#[test]
fn three_d_extremal_matches_a_direct_transcription() {
    let a = 40.0;
    let ter = hill(a);
    let s = report_3d(Model::ThreeD, a, &ter);
    let v = &s.vehicles[0];
    assert!(
        v.trajectory.samples.iter().all(|p| p.east_m.abs() < 1e-6),
        "not in the vertical plane"
    );
    // direct transcription in feet
    let (l, vft, w, hc) = (700.0, 100.0, 1e-3, 30.0);
    let f = |x: f64| a * (-(x - 350.0) * (x - 350.0) / 10_000.0).exp();
    let n = 280;
    let dx = l / n as f64;
    let seg = |k: usize, z0: f64, z1: f64| {
        let xm = (k as f64 + 0.5) * dx;
        let zm = 0.5 * (z0 + z1);
        let d = zm - f(xm) - hc;
        (1.0 + w * d * d) * (dx * dx + (z1 - z0) * (z1 - z0)).sqrt() / vft
    };
    let total = |z: &[f64]| (0..n).map(|k| seg(k, z[k], z[k + 1])).sum::<f64>();
    let mut z: Vec<f64> = (0..=n).map(|k| f(k as f64 * dx) + hc).collect();
    let h = 1e-4;
    for _ in 0..40 {
        // gradient and tridiagonal Hessian of the free altitudes z_1..z_n by differences
        let m = n; // unknowns z[1..=n]
        let mut g = vec![0.0; m];
        let mut dia = vec![0.0; m];
        let mut off = vec![0.0; m];
        for j in 0..m {
            let k = j + 1;
            let local = |zk: f64, z: &[f64]| {
                let mut c = seg(k - 1, z[k - 1], zk);
                if k < n {
                    c += seg(k, zk, z[k + 1]);
                }
                c
            };
            let (cp, c0, cm) = (local(z[k] + h, &z), local(z[k], &z), local(z[k] - h, &z));
            g[j] = (cp - cm) / (2.0 * h);
            dia[j] = (cp - 2.0 * c0 + cm) / (h * h);
            if k < n {
                let s2 = |a: f64, b: f64| seg(k, a, b);
                off[j] = (s2(z[k] + h, z[k + 1] + h)
                    - s2(z[k] + h, z[k + 1] - h)
                    - s2(z[k] - h, z[k + 1] + h)
                    + s2(z[k] - h, z[k + 1] - h))
                    / (4.0 * h * h);
            }
        }
        // Thomas algorithm for H δ = −g
        let mut c = vec![0.0; m];
        let mut d = vec![0.0; m];
        for j in 0..m {
            let lower = if j > 0 { off[j - 1] } else { 0.0 };
            let denom = dia[j] - if j > 0 { lower * c[j - 1] } else { 0.0 };
            c[j] = off[j] / denom;
            d[j] = (-g[j] - if j > 0 { lower * d[j - 1] } else { 0.0 }) / denom;
        }
        for j in (0..m - 1).rev() {
            d[j] -= c[j] * d[j + 1];
        }
        let before = total(&z);
        let mut step = 1.0;
        loop {
            let trial: Vec<f64> = (0..=n)
                .map(|k| if k == 0 { z[0] } else { z[k] + step * d[k - 1] })
                .collect();
            if total(&trial) <= before || step < 1e-6 {
                z = trial;
                break;
            }
            step *= 0.5;
        }
        if g.iter().map(|x| x.abs()).fold(0.0, f64::max) < 1e-12 {
            break;
        }
    }
    let j_direct = total(&z);
    let tf_direct: f64 = (0..n)
        .map(|k| (dx * dx + (z[k + 1] - z[k]).powi(2)).sqrt())
        .sum::<f64>()
        / vft;
    eprintln!(
        "direct: J = {j_direct:.6}, tf = {tf_direct:.6}; indirect: J = {:.6}, tf = {:.6}",
        v.cost, v.tf_s
    );
    assert!(
        (j_direct - v.cost).abs() < 2e-4 * v.cost,
        "J direct {j_direct} vs indirect {}",
        v.cost
    );
    assert!((tf_direct - v.tf_s).abs() < 2e-4 * v.tf_s);
    // the altitude profiles agree
    let tr = &v.trajectory;
    let mut worst: f64 = 0.0;
    for k in (0..=n).step_by(10) {
        let x = k as f64 * dx * FT;
        // the indirect sample nearest in x
        let p = tr
            .samples
            .iter()
            .min_by(|a, b| (a.north_m - x).abs().total_cmp(&(b.north_m - x).abs()));
        if let Some(p) = p
            && (p.north_m - x).abs() < 0.5
        {
            // interpolate with the local climb slope
            let zi =
                p.altitude_m / FT + (x - p.north_m) / FT * p.altitude_rate_mps / p.north_rate_mps;
            worst = worst.max((zi - z[k]).abs());
        }
    }
    assert!(worst < 0.2, "altitude profiles differ by {worst} ft");
}

fn cooperative(model: Model, n: usize) -> (ExtendedSolution, Vec<Vehicle>, f64) {
    // a hill for the pseudo-3-D vehicles; flat ground in 3-D (single shooting of the
    // altitude saddle over 20 s of flight is only well conditioned there)
    let hills = if model.is_3d() {
        vec![]
    } else {
        vec![Hill {
            north_m: 80.0,
            east_m: 60.0,
            height_m: 20.0,
            width_b_m2: 8000.0,
        }]
    };
    let ter = Hills {
        base_height_m: 0.0,
        hills,
    };
    let wind = Wind::calm();
    let veh = crossing_pairs(model, n);
    let sep = Separation {
        min_distance_m: 50.0,
        weight: 1.0,
        width_b_m2: 80.0 * 80.0,
    };
    let p = ExtendedProblem {
        formulation: Formulation::Simplified,
        terrain: &ter,
        threats: &[],
        wind: &wind,
        k: 0.0,
        penalty_per_m: 1.0,
        clearance_m: 30.0,
        altitude_weight_w: 1e-4,
        vehicles: &veh,
        separation: sep,
        integration: IntegrationParams::default(),
    };
    let s = solve_extended(&p, &ExtendedSearch::default()).unwrap_or_else(|e| panic!("{e}"));
    (s, veh.clone(), sep.min_distance_m)
}

/// Never closer than the separation: checked on the returned trajectories, resampled
/// at 10 ms, while both fly.
fn assert_separated(s: &ExtendedSolution, d_min: f64, use_altitude: bool) {
    let n = s.vehicles.len();
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (&s.vehicles[i], &s.vehicles[j]);
            let t_end = a.tf_s.min(b.tf_s);
            let mut t = 0.0;
            while t <= t_end {
                if let (Some(p), Some(q)) = (a.trajectory.eval(t), b.trajectory.eval(t)) {
                    let dz = if use_altitude {
                        p.altitude_m - q.altitude_m
                    } else {
                        0.0
                    };
                    let d =
                        ((p.north_m - q.north_m).powi(2) + (p.east_m - q.east_m).powi(2) + dz * dz)
                            .sqrt();
                    assert!(
                        d >= d_min - 1e-6,
                        "vehicles {i} and {j} {d} m apart at t = {t}"
                    );
                }
                t += 0.01;
            }
        }
    }
    assert!(s.min_separation_m >= d_min);
}

#[test]
fn cooperative_pseudo_3d_vehicles_keep_their_separation() {
    for n in [2, 3, 4] {
        let (s, veh, d) = cooperative(Model::Pseudo, n);
        assert!(s.valid, "{n} vehicles: {:?}", s.diagnostics);
        assert_eq!(
            s.diagnostics.unknowns,
            2 * n - 1,
            "the report's Table 4.1 count"
        );
        for (i, (v, plan)) in veh.iter().zip(&s.vehicles).enumerate() {
            assert!(plan.miss_m < 1e-3);
            let straight =
                (v.target_north_m - v.start_north_m).hypot(v.target_east_m - v.start_east_m);
            let len = plan.trajectory.length_m();
            // a vehicle in a crossing pair leaves its straight line; a lone one keeps it
            if i < 2 * (n / 2) {
                assert!(len > straight + 1.0, "vehicle {i}: {len} vs {straight}");
            } else {
                assert!(
                    (len - straight).abs() < 1e-3 * straight,
                    "vehicle {i}: {len} vs {straight}"
                );
            }
        }
        assert_separated(&s, d, false);
        eprintln!(
            "{n} pseudo-3-D vehicles: cost {:.4}, min separation {:.2} m, {} shots",
            s.cost, s.min_separation_m, s.diagnostics.shots
        );
    }
}

#[test]
fn cooperative_3d_vehicles_keep_their_separation() {
    let (s, _, d) = cooperative(Model::ThreeD, 2);
    assert!(s.valid, "{:?}", s.diagnostics);
    assert_eq!(
        s.diagnostics.unknowns, 5,
        "2 vehicles in 3-D: the report's 5 unknowns"
    );
    assert_separated(&s, d, true);
    eprintln!(
        "2 3-D vehicles: cost {:.4}, min separation {:.2} m",
        s.cost, s.min_separation_m
    );
}
