//! Whole solves: the report's single-hill cases, flat terrain, symmetry, intermediate K,
//! moving targets and threats, wind, a DEM, and determinism.

use rop_planner::grid::{AsciiGrid, GridTerrain};
use rop_planner::solve::polyline_cost;
use rop_planner::{
    CostParams, EndReason, Flat, Formulation, Hills, IntegrationParams, Problem, ProblemError,
    SearchParams, Solution, Target, Terrain, Threat, Wind, formulation, solve,
};

use rop_planner::cases::{FT, jacksboro_placement};

fn report_hill(a_ft: f64, east_ft: f64) -> Hills {
    rop_planner::cases::report_hill(a_ft, east_ft)
}

fn problem<'a>(
    form: Formulation,
    terrain: &'a dyn Terrain,
    threats: &'a [Threat],
    wind: &'a Wind,
    k: f64,
) -> Problem<'a> {
    Problem {
        formulation: form,
        terrain,
        threats,
        wind,
        cost: CostParams {
            k,
            airspeed_mps: 100.0 * FT,
            penalty_per_m: 1.0 / FT,
        },
        start_north_m: 0.0,
        start_east_m: 0.0,
        target: Target::fixed(700.0 * FT, 0.0),
        clearance_m: 0.0,
        integration: IntegrationParams::default(),
    }
}

fn solved(p: &Problem) -> Solution {
    let s = solve(p, &SearchParams::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_necessary_conditions(p, &s);
    s
}

/// Every returned extremal satisfies Legendre-Clebsch at every node, ended at its
/// closest approach, and meets the target to tolerance.
fn assert_necessary_conditions(p: &Problem, s: &Solution) {
    let tol = SearchParams::default().miss_tolerance_m;
    for e in s.best.iter().chain(&s.others) {
        assert_eq!(e.run.end, EndReason::ClosestApproach);
        assert!(e.miss_m <= tol, "miss {}", e.miss_m);
        assert!(e.run.nodes.len() > 10);
        for nd in &e.run.nodes {
            assert!(
                nd.h_psi_psi > 0.0,
                "Legendre-Clebsch violated at t = {}",
                nd.t_s
            );
        }
        let last = e.trajectory.samples.last().map(|x| (x.north_m, x.east_m));
        let tg = p.target.position(e.tf_s);
        assert!(last.is_some_and(|(n, ee)| (n - tg.0).hypot(ee - tg.1) <= tol));
    }
}

/// Length of the straight profile over the hill, by quadrature: the LTP's K = 0 path.
fn profile_length(h: &Hills, n0: f64, n1: f64) -> f64 {
    let k = 20_000;
    let d = (n1 - n0) / k as f64;
    (0..k)
        .map(|i| {
            let s = h.sample(n0 + (i as f64 + 0.5) * d, 0.0);
            d * (1.0 + s.fx * s.fx).sqrt()
        })
        .sum()
}

#[test]
fn k0_single_hill_reproduces_table_5_1() {
    let wind = Wind::calm();
    let table_ltp = [(30.0, 7.06), (40.0, 7.10), (50.0, 7.15)];
    for (a, ltp_tf) in table_ltp {
        let hill = report_hill(a, 0.0);
        let s = solved(&problem(Formulation::Simplified, &hill, &[], &wind, 0.0));
        let b = s.best.as_ref().unwrap_or_else(|| panic!("no solution"));
        assert!(
            (b.tf_s - 7.0).abs() < 1e-9 && (b.cost - b.tf_s).abs() < 1e-9,
            "simplified A={a}: {}",
            b.tf_s
        );
        let s = solved(&problem(
            Formulation::LocalTangentPlane,
            &hill,
            &[],
            &wind,
            0.0,
        ));
        let b = s.best.as_ref().unwrap_or_else(|| panic!("no solution"));
        // straight over the top: the profile's arc length at 100 ft/s
        let expect = profile_length(&hill, 0.0, 700.0 * FT) / (100.0 * FT);
        assert!(
            (b.tf_s - expect).abs() < 1e-6,
            "LTP A={a}: tf {} vs arc length {expect}",
            b.tf_s
        );
        assert!(
            (b.tf_s - ltp_tf).abs() < 0.005,
            "LTP A={a}: tf {} vs table {ltp_tf}",
            b.tf_s
        );
        assert!((b.cost - b.tf_s).abs() < 1e-9);
        assert!(b.heading0_rad.abs() < 1e-9);
    }
}

#[test]
fn k1_single_hill_path_independent_of_height_cost_proportional() {
    let wind = Wind::calm();
    let runs: Vec<(f64, f64, f64, f64)> = [30.0, 40.0, 50.0]
        .iter()
        .map(|&a| {
            let hill = report_hill(a, 0.0);
            let s = solved(&problem(Formulation::Simplified, &hill, &[], &wind, 1.0));
            let b = s.best.unwrap_or_else(|| panic!("no solution"));
            for o in &s.others {
                assert!(o.cost >= b.cost);
            }
            (a, b.tf_s, b.cost / a, b.heading0_rad)
        })
        .collect();
    for w in runs.windows(2) {
        assert!((w[0].1 - w[1].1).abs() < 1e-9, "tf depends on A: {runs:?}");
        assert!(
            (w[0].2 - w[1].2).abs() < 1e-9 * w[0].2,
            "cost/A depends on A: {runs:?}"
        );
        assert!(
            (w[0].3 - w[1].3).abs() < 1e-9,
            "heading depends on A: {runs:?}"
        );
    }
}

/// With K = 1 and H = 0 the simplified heading equation is ψ̇ = V (f_y cos ψ − f_x sin ψ)/f;
/// over one Gaussian hill the moment arm p = d × t̂ of the path about the hill's centre
/// then grows as p·exp(−r²/b) = const. This is why every H = 0 extremal from a start
/// 3.5 √b from the hill aims at its top (see the crate docs on Table 5.2).
#[test]
fn k1_extremals_conserve_moment_arm_invariant() {
    let wind = Wind::calm();
    let hill = report_hill(40.0, 0.0);
    let mut p = problem(Formulation::Simplified, &hill, &[], &wind, 1.0);
    p.integration.max_heading_step_rad = 0.01;
    p.integration.dt_far_s = 0.02;
    let b = 10_000.0 * FT * FT;
    let (hn, he) = (350.0 * FT, 0.0);
    for psi0 in [0.2f64, 0.6, 1.2] {
        let run = p.shoot(psi0, 0.0, true);
        let inv = |nd: &rop_planner::shoot::Node| {
            let (dx, dy) = (nd.state[0] - hn, nd.state[1] - he);
            let (s, c) = nd.state[2].sin_cos();
            (dx * s - dy * c) * (-(dx * dx + dy * dy) / b).exp()
        };
        let i0 = inv(&run.nodes[0]);
        // on the approach, until 2 √b from the top (where p itself is ~C and round-off dominates)
        let approach = run
            .nodes
            .iter()
            .take_while(|nd| (nd.state[0] - hn).hypot(nd.state[1] - he) > 2.0 * b.sqrt());
        for nd in approach {
            assert!(
                (inv(nd) - i0).abs() < 5e-4 * i0.abs(),
                "invariant drifts: {} vs {i0}",
                inv(nd)
            );
        }
    }
}

#[test]
fn flat_terrain_gives_the_straight_line_for_any_k_below_one() {
    let wind = Wind::calm();
    for height in [0.0, 40.0] {
        let flat = Flat { height_m: height };
        for k in [0.0, 0.3, 0.7, 0.95] {
            for form in [Formulation::Simplified, Formulation::LocalTangentPlane] {
                let mut p = problem(form, &flat, &[], &wind, k);
                p.target = Target::fixed(300.0, -120.0);
                let s = solved(&p);
                let b = s.best.as_ref().unwrap_or_else(|| panic!("no solution"));
                let dist = 300f64.hypot(120.0);
                assert!(
                    (b.tf_s - dist / p.cost.airspeed_mps).abs() < 1e-9,
                    "tf {}",
                    b.tf_s
                );
                let bearing = (-120f64).atan2(300.0);
                assert!((b.heading0_rad - bearing).abs() < 1e-9);
                for smp in &b.trajectory.samples {
                    let cross = smp.north_m * (-120.0) - smp.east_m * 300.0;
                    assert!(
                        cross.abs() / dist < 1e-9,
                        "off the line by {}",
                        cross / dist
                    );
                    assert!((smp.heading_rad - bearing).abs() < 1e-9);
                }
                let a4 = p.cost.a4(height);
                assert!((b.cost - a4 * b.tf_s).abs() < 1e-9);
            }
        }
    }
}

/// With a static threat over flat ground the two formulations share their kinematics,
/// so they give the same path, time and cost.
#[test]
fn ltp_equals_simplified_on_flat_terrain() {
    let wind = Wind::calm();
    let flat = Flat { height_m: 0.0 };
    let threats = [Threat {
        north_m: 350.0 * FT,
        east_m: 20.0 * FT,
        height_m: 40.0 * FT,
        width_b_m2: 10_000.0 * FT * FT,
        speed_mps: 0.0,
        heading_rad: 0.0,
    }];
    let a = solved(&problem(
        Formulation::Simplified,
        &flat,
        &threats,
        &wind,
        0.5,
    ));
    let b = solved(&problem(
        Formulation::LocalTangentPlane,
        &flat,
        &threats,
        &wind,
        0.5,
    ));
    let (a, b) = (
        a.best.unwrap_or_else(|| panic!("none")),
        b.best.unwrap_or_else(|| panic!("none")),
    );
    assert!(
        a.heading0_rad.abs() > 0.1,
        "the threat should bend the path"
    );
    assert!((a.tf_s - b.tf_s).abs() < 1e-6 && (a.cost - b.cost).abs() < 1e-6);
    assert!((a.heading0_rad - b.heading0_rad).abs() < 1e-6);
    for i in 0..=20 {
        let t = a.tf_s * f64::from(i) / 20.0;
        let (pa, pb) = (a.trajectory.eval(t), b.trajectory.eval(t));
        let (pa, pb) = (pa.unwrap_or_default(), pb.unwrap_or_default());
        assert!((pa.north_m - pb.north_m).hypot(pa.east_m - pb.east_m) < 1e-4);
    }
}

#[test]
fn mirror_symmetry_for_a_hill_offset_to_either_side() {
    let wind = Wind::calm();
    for form in [Formulation::Simplified, Formulation::LocalTangentPlane] {
        let left = report_hill(40.0, -25.0);
        let right = report_hill(40.0, 25.0);
        let l = solved(&problem(form, &left, &[], &wind, 0.5))
            .best
            .unwrap_or_else(|| panic!("none"));
        let r = solved(&problem(form, &right, &[], &wind, 0.5))
            .best
            .unwrap_or_else(|| panic!("none"));
        assert!(l.heading0_rad.abs() > 0.1);
        assert!(
            (l.heading0_rad + r.heading0_rad).abs() < 1e-6,
            "{} vs {}",
            l.heading0_rad,
            r.heading0_rad
        );
        assert!((l.tf_s - r.tf_s).abs() < 1e-6 && (l.cost - r.cost).abs() < 1e-6);
        for i in 0..=10 {
            let t = l.tf_s * f64::from(i) / 10.0;
            let (a, b) = (
                l.trajectory.eval(t).unwrap_or_default(),
                r.trajectory.eval(t).unwrap_or_default(),
            );
            assert!((a.north_m - b.north_m).abs() < 1e-4 && (a.east_m + b.east_m).abs() < 1e-4);
        }
        // the cheaper path passes on the side away from the hill
        assert!(l.trajectory.samples.iter().all(|s| s.east_m >= -1e-3));
    }
}

/// 0 < K < 1: paths bent between the straight line and the optimum cost less the more
/// they bend, up to the optimum; bending further costs more again. The optimum meets
/// H = 0 and H_ψ = 0 along the path with the independently integrated costates.
#[test]
fn intermediate_k_cost_falls_up_to_an_optimum_satisfying_h_zero() {
    let wind = Wind::calm();
    for form in [Formulation::Simplified, Formulation::LocalTangentPlane] {
        let hill = report_hill(50.0, 0.0);
        let p = problem(form, &hill, &[], &wind, 0.2);
        let s = solved(&p);
        let b = s.best.unwrap_or_else(|| panic!("none"));
        assert!(
            b.heading0_rad.abs() > 0.05,
            "K = 0.2 should leave the straight line"
        );
        let pts: Vec<(f64, f64)> = b
            .trajectory
            .samples
            .iter()
            .map(|x| (x.north_m, x.east_m))
            .collect();
        let bent = |alpha: f64| {
            let q: Vec<(f64, f64)> = pts.iter().map(|&(n, e)| (n, alpha * e)).collect();
            polyline_cost(&p, &q, 0.05).0
        };
        let (c1, _, _) = polyline_cost(&p, &pts, 0.05);
        assert!(
            (c1 - b.cost).abs() < 2e-3 * b.cost,
            "polyline cost {c1} vs extremal {}",
            b.cost
        );
        let alphas = [0.0, 0.25, 0.5, 0.75, 0.9, 1.0];
        let costs: Vec<f64> = alphas.iter().map(|&a| bent(a)).collect();
        for w in costs.windows(2) {
            assert!(
                w[1] < w[0],
                "cost does not fall toward the optimum: {costs:?}"
            );
        }
        assert!(
            bent(1.15) > costs[5] && bent(1.4) > bent(1.15),
            "optimum is not a minimum"
        );
        for o in &s.others {
            assert!(o.cost >= b.cost - 1e-9);
        }
        // H = 0 along the path with the integrated costates
        for nd in &b.run.nodes {
            let fl = p.fields(nd.state[0], nd.state[1], nd.t_s);
            let lam = [nd.state[4], nd.state[5]];
            let h = formulation::hamiltonian(form, &p.cost, &fl, nd.state[2], lam);
            let d = 1e-6;
            let hp = (formulation::hamiltonian(form, &p.cost, &fl, nd.state[2] + d, lam)
                - formulation::hamiltonian(form, &p.cost, &fl, nd.state[2] - d, lam))
                / (2.0 * d);
            assert!(
                h.abs() < 1e-6 * p.cost.a4(fl.g),
                "H = {h} at t = {}",
                nd.t_s
            );
            assert!(hp.abs() < 1e-5, "H_psi = {hp} at t = {}", nd.t_s);
        }
        assert!(b.run.max_costate_drift < 1e-6);
    }
}

fn si_problem<'a>(
    terrain: &'a dyn Terrain,
    threats: &'a [Threat],
    wind: &'a Wind,
    target: Target,
    k: f64,
) -> Problem<'a> {
    Problem {
        formulation: Formulation::Simplified,
        terrain,
        threats,
        wind,
        cost: CostParams {
            k,
            airspeed_mps: 30.0,
            penalty_per_m: 1.0,
        },
        start_north_m: 0.0,
        start_east_m: 0.0,
        target,
        clearance_m: 50.0,
        integration: IntegrationParams::default(),
    }
}

/// The constant-heading course that meets a constant-velocity target.
fn intercept(p: &Problem) -> Vec<(f64, f64)> {
    let v = p.cost.airspeed_mps;
    let (vn, ve) = p.target.velocity();
    let (n0, e0) = (p.target.north_m, p.target.east_m);
    // |r0 + vT t| = v t
    let a = vn * vn + ve * ve - v * v;
    let bq = 2.0 * (n0 * vn + e0 * ve);
    let c = n0 * n0 + e0 * e0;
    let t = if a.abs() < 1e-12 {
        -c / bq
    } else {
        (-bq - (bq * bq - 4.0 * a * c).sqrt()) / (2.0 * a)
    };
    vec![(0.0, 0.0), p.target.position(t)]
}

fn exposure_of(p: &Problem, s: &rop_planner::Extremal) -> f64 {
    // integrate f_T along the time-parametrised trajectory
    let n = 2000;
    let dt = s.tf_s / f64::from(n);
    (0..n)
        .map(|i| {
            let t = (f64::from(i) + 0.5) * dt;
            let x = s.trajectory.eval(t).unwrap_or_default();
            let fl = p.fields(x.north_m, x.east_m, t);
            (fl.g - fl.terrain.f) * dt
        })
        .sum()
}

#[test]
fn moving_target_meets_its_terminal_conditions_and_avoids_the_threat() {
    let wind = Wind::calm();
    let flat = Flat { height_m: 0.0 };
    let threats = [Threat {
        north_m: 450.0,
        east_m: 120.0,
        height_m: 60.0,
        width_b_m2: 100.0 * 100.0,
        speed_mps: 0.0,
        heading_rad: 0.0,
    }];
    let target = Target {
        north_m: 800.0,
        east_m: 300.0,
        speed_mps: 8.0,
        heading_rad: 150f64.to_radians(),
    };
    let p = si_problem(&flat, &threats, &wind, target, 0.3);
    let s = solved(&p);
    let b = s
        .best
        .as_ref()
        .unwrap_or_else(|| panic!("no solution: {:?}", s.diagnostics));
    assert_eq!(s.diagnostics.unknowns, 2);
    // terminal conditions: at the target's position at t_f, and H(t_f) = H_f (eq. 2.67)
    let last = b.run.nodes.last().unwrap_or_else(|| panic!("no nodes"));
    let (tn, te) = p.target.position(b.tf_s);
    assert!((last.state[0] - tn).hypot(last.state[1] - te) < 1e-3);
    let fl = p.fields(last.state[0], last.state[1], b.tf_s);
    let hf = formulation::final_hamiltonian(
        p.formulation,
        &p.cost,
        &fl,
        last.state[2],
        target.speed_mps,
        target.heading_rad,
    );
    assert!(
        (last.state[3] - hf).abs() < 1e-5 * p.cost.a4(0.0),
        "H(tf) {} vs H_f {hf}",
        last.state[3]
    );
    assert!(hf.abs() > 1e-3, "a moving target gives H_f != 0");
    let straight = polyline_cost(&p, &intercept(&p), 0.5);
    let ours = exposure_of(&p, b);
    assert!(
        ours < straight.2,
        "exposure {ours} vs straight {}",
        straight.2
    );
    assert!(
        b.cost < straight.0,
        "cost {} vs straight {}",
        b.cost,
        straight.0
    );
}

#[test]
fn moving_threat_meets_terminal_conditions_with_lower_exposure() {
    let wind = Wind::calm();
    let flat = Flat { height_m: 0.0 };
    // a threat crossing the straight course from the east
    let threats = [Threat {
        north_m: 450.0,
        east_m: 250.0,
        height_m: 60.0,
        width_b_m2: 90.0 * 90.0,
        speed_mps: 15.0,
        heading_rad: -90f64.to_radians(),
    }];
    let p = si_problem(&flat, &threats, &wind, Target::fixed(900.0, 0.0), 0.3);
    let s = solved(&p);
    let b = s
        .best
        .as_ref()
        .unwrap_or_else(|| panic!("no solution: {:?}", s.diagnostics));
    assert_eq!(s.diagnostics.unknowns, 2);
    let last = b.run.nodes.last().unwrap_or_else(|| panic!("no nodes"));
    assert!((last.state[0] - 900.0).hypot(last.state[1]) < 1e-3);
    assert!(
        last.state[3].abs() < 1e-5 * p.cost.a4(0.0),
        "H(tf) = {}",
        last.state[3]
    );
    // H varies along the path (eq. 2.15) since the threat moves
    let hs: Vec<f64> = b.run.nodes.iter().map(|n| n.state[3]).collect();
    let spread = hs.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - hs.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(spread > 1e-4, "H should vary with a moving threat");
    let straight = polyline_cost(&p, &[(0.0, 0.0), (900.0, 0.0)], 0.5);
    let ours = exposure_of(&p, b);
    assert!(
        ours < straight.2,
        "exposure {ours} vs straight {}",
        straight.2
    );
    assert!(b.cost < straight.0);
    // the GA is seeded: the same problem gives the same answer
    let again = solved(&p);
    assert_eq!(
        again.best.map(|e| (e.heading0_rad, e.h0, e.cost)),
        s.best.map(|e| (e.heading0_rad, e.h0, e.cost))
    );
}

#[test]
fn wind_fields_bend_the_minimum_time_path() {
    let flat = Flat { height_m: 0.0 };
    // uniform crosswind: the minimum-time path stays straight over ground, heading crabs
    let cross = Wind {
        east_mps: 6.0,
        ..Wind::default()
    };
    let p = si_problem(&flat, &[], &cross, Target::fixed(900.0, 0.0), 0.0);
    let b = solved(&p).best.unwrap_or_else(|| panic!("none"));
    let ground = (30.0f64 * 30.0 - 36.0).sqrt();
    assert!((b.tf_s - 900.0 / ground).abs() < 1e-6, "tf {}", b.tf_s);
    assert!(b.trajectory.samples.iter().all(|s| s.east_m.abs() < 1e-3));
    assert!((b.heading0_rad + (6.0f64 / 30.0).asin()).abs() < 1e-6);
    // a shear (east wind growing to the east) makes it worth leaving the line
    let shear = Wind {
        gradient_per_s: [[0.0, 0.02], [0.0, 0.0]],
        ..Wind::default()
    };
    let p = si_problem(&flat, &[], &shear, Target::fixed(900.0, 0.0), 0.0);
    let b = solved(&p).best.unwrap_or_else(|| panic!("none"));
    assert!(
        b.tf_s < 900.0 / 30.0 - 0.1,
        "tail wind off the line should pay: {}",
        b.tf_s
    );
    assert!(b.trajectory.samples.iter().any(|s| s.east_m > 5.0));
}

#[test]
fn dem_solve_is_valid_and_cheaper_than_the_straight_line() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/terrain/jacksboro_fault_dem.asc"
    ))
    .unwrap_or_else(|e| panic!("{e}"));
    let grid = AsciiGrid::parse(&text).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((grid.ncols, grid.nrows), (403, 344));
    let (geo, opt) = jacksboro_placement();
    let dem = GridTerrain::new(&grid, geo, &opt).unwrap_or_else(|e| panic!("{e}"));
    let wind = Wind::calm();
    for form in [Formulation::Simplified, Formulation::LocalTangentPlane] {
        let mut p = si_problem(&dem, &[], &wind, Target::fixed(2500.0, 1500.0), 1.0);
        p.formulation = form;
        p.start_north_m = -2000.0;
        p.start_east_m = -1500.0;
        let s = solved(&p);
        let b = s
            .best
            .as_ref()
            .unwrap_or_else(|| panic!("no solution: {:?}", s.diagnostics));
        let straight = polyline_cost(&p, &[(-2000.0, -1500.0), (2500.0, 1500.0)], 5.0);
        assert!(
            b.cost < straight.0,
            "{form:?}: cost {} vs straight {}",
            b.cost,
            straight.0
        );
        // altitude = terrain + clearance
        for smp in &b.trajectory.samples {
            assert!((smp.altitude_m - dem.sample(smp.north_m, smp.east_m).f - 50.0).abs() < 1e-9);
        }
    }
}

#[test]
fn ill_posed_problems_are_refused_and_hopeless_ones_degrade() {
    let wind = Wind::calm();
    let hill = report_hill(30.0, 0.0);
    let mut p = problem(Formulation::Simplified, &hill, &[], &wind, 1.5);
    assert!(solve(&p, &SearchParams::default()).is_err());
    p.cost.k = 0.5;
    p.cost.airspeed_mps = -1.0;
    assert!(solve(&p, &SearchParams::default()).is_err());
    // Finite but absurd: every shot's squares of speed overflowed, and the root finder
    // panicked on the NaN (`rop plan` exited 101).
    for v in [1e300, 2.0 * rop_planner::solve::MAX_AIRSPEED_MPS] {
        p.cost.airspeed_mps = v;
        assert_eq!(
            solve(&p, &SearchParams::default()).err(),
            Some(ProblemError::Airspeed(v))
        );
    }
    p.cost.airspeed_mps = 30.0;
    p.target = Target::fixed(0.0, 0.0);
    assert!(solve(&p, &SearchParams::default()).is_err());
    // a threat, the wind or the clearance that cannot be evaluated is named, not flown
    let p = problem(Formulation::Simplified, &hill, &[], &wind, 0.5);
    let mut bad = Threat {
        north_m: 450.0,
        east_m: 250.0,
        height_m: 60.0,
        width_b_m2: 8100.0,
        speed_mps: 15.0,
        heading_rad: 0.0,
    };
    for (field, value) in [(0, f64::NAN), (2, f64::INFINITY), (3, 0.0), (5, f64::NAN)] {
        let mut t = bad;
        match field {
            0 => t.north_m = value,
            2 => t.height_m = value,
            3 => t.width_b_m2 = value,
            _ => t.heading_rad = value,
        }
        let threats = [bad, t];
        let q = Problem {
            threats: &threats,
            ..p
        };
        assert!(
            matches!(
                solve(&q, &SearchParams::default()),
                Err(ProblemError::Threat { index: 1, .. })
            ),
            "threat field {field} = {value}"
        );
    }
    bad.speed_mps = f64::NAN;
    assert!(bad.check().is_err());
    let mut gusty = Wind::calm();
    gusty.gradient_per_s[1][0] = f64::NAN;
    let q = Problem { wind: &gusty, ..p };
    assert!(matches!(
        solve(&q, &SearchParams::default()),
        Err(ProblemError::Wind(_))
    ));
    let q = Problem {
        clearance_m: f64::INFINITY,
        ..p
    };
    assert_eq!(
        solve(&q, &SearchParams::default()).err(),
        Some(ProblemError::NotFinite("clearance"))
    );
    let q = Problem {
        clearance_m: -1.0,
        ..p
    };
    assert_eq!(
        solve(&q, &SearchParams::default()).err(),
        Some(ProblemError::Clearance(-1.0))
    );
    // K = 1 over a plane of height zero: A4 − H = 0, every run violates Legendre-Clebsch
    let flat = Flat { height_m: 0.0 };
    let p = problem(Formulation::Simplified, &flat, &[], &wind, 1.0);
    let s = solve(&p, &SearchParams::default()).unwrap_or_else(|e| panic!("{e}"));
    assert!(!s.valid && s.best.is_none());
    assert!(
        s.diagnostics
            .rejected_runs
            .contains_key(&EndReason::LegendreClebsch)
    );
    assert!(s.diagnostics.failure.is_some());
}

#[test]
fn trajectory_eval_resample_and_smooth() {
    let wind = Wind::calm();
    let hill = report_hill(50.0, 0.0);
    let p = problem(Formulation::Simplified, &hill, &[], &wind, 0.2);
    let b = solved(&p).best.unwrap_or_else(|| panic!("none"));
    let tr = &b.trajectory;
    // eval reproduces the nodes and interpolates smoothly between them
    for w in tr.samples.windows(2) {
        let a = tr.eval(w[0].t_s).unwrap_or_default();
        assert!((a.north_m - w[0].north_m).abs() < 1e-9 && (a.east_m - w[0].east_m).abs() < 1e-9);
        let m = tr.eval(0.5 * (w[0].t_s + w[1].t_s)).unwrap_or_default();
        let chord = (w[1].north_m - w[0].north_m).hypot(w[1].east_m - w[0].east_m);
        assert!((m.north_m - 0.5 * (w[0].north_m + w[1].north_m)).abs() <= chord);
    }
    let r = tr.resample(0.05);
    assert!((r.duration_s() - tr.duration_s()).abs() < 1e-9);
    assert!(
        r.samples
            .windows(2)
            .all(|w| w[1].t_s > w[0].t_s && w[1].t_s - w[0].t_s <= 0.05 + 1e-9)
    );
    assert!((r.length_m() - tr.length_m()).abs() < 1e-3 * tr.length_m());
    let sm = r.smoothed(3);
    assert_eq!(sm.samples.len(), r.samples.len());
    assert_eq!(sm.samples.first(), r.samples.first());
    assert_eq!(sm.samples.last(), r.samples.last());
    assert!(sm.length_m() <= r.length_m() + 1e-9);
}
