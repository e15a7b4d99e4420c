//! The global stage: on fields of obstacles the solve returns the globally best
//! extremal, checked against a path found by a different method (Dijkstra on a
//! 16-neighbour graph, then the path's vertices relaxed on the exact running cost: a
//! direct method whose cost is a real upper bound of the optimum); on the report's single
//! hill it changes nothing.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

use rop_planner::cases::FT;
use rop_planner::{
    CostParams, EndReason, Formulation, Hill, Hills, IntegrationParams, Problem, SearchParams,
    Solution, Target, Terrain, Threat, Wind, solve,
};

fn problem<'a>(
    terrain: &'a dyn Terrain,
    wind: &'a Wind,
    k: f64,
    target_ft: (f64, f64),
) -> Problem<'a> {
    Problem {
        formulation: Formulation::Simplified,
        terrain,
        threats: &[],
        wind,
        cost: CostParams {
            k,
            airspeed_mps: 100.0 * FT,
            penalty_per_m: 1.0 / FT,
        },
        start_north_m: 0.0,
        start_east_m: 0.0,
        target: Target::fixed(target_ft.0 * FT, target_ft.1 * FT),
        clearance_m: 0.0,
        integration: IntegrationParams::default(),
    }
}

fn hill(n_ft: f64, e_ft: f64, a_ft: f64, b_ft2: f64) -> Hill {
    Hill {
        north_m: n_ft * FT,
        east_m: e_ft * FT,
        height_m: a_ft * FT,
        width_b_m2: b_ft2 * FT * FT,
    }
}

/// Running cost rate over airspeed (cost per metre) at a point.
fn slowness(p: &Problem, n: f64, e: f64) -> f64 {
    p.cost.a4(p.terrain.sample(n, e).f) / p.cost.airspeed_mps
}

/// Cost of a straight leg by Simpson's rule on `m` (even) pieces.
fn leg(p: &Problem, a: (f64, f64), b: (f64, f64), m: usize) -> f64 {
    let l = (b.0 - a.0).hypot(b.1 - a.1);
    let mut acc = 0.0;
    for k in 0..=m {
        let f = k as f64 / m as f64;
        let w = if k == 0 || k == m {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        };
        acc += w * slowness(p, a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
    }
    acc * l / (3.0 * m as f64)
}

fn path_cost(p: &Problem, pts: &[(f64, f64)]) -> f64 {
    pts.windows(2).map(|w| leg(p, w[0], w[1], 8)).sum()
}

/// The independent upper bound: Dijkstra from the start on a 16-neighbour grid of cell
/// `h` over the start, target and a margin, the path then relaxed vertex by vertex
/// (coordinate moves, shrinking) on the running cost. Returns its cost.
fn direct_upper_bound(p: &Problem, h: f64) -> f64 {
    let (sn, se) = (p.start_north_m, p.start_east_m);
    let (tn, te) = (p.target.north_m, p.target.east_m);
    let len = (tn - sn).hypot(te - se);
    let pad = 0.6 * len;
    let (n0, e0) = (sn.min(tn) - pad, se.min(te) - pad);
    let nn = ((sn.max(tn) + pad - n0) / h) as usize + 1;
    let ne = ((se.max(te) + pad - e0) / h) as usize + 1;
    let node = |i: usize, j: usize| (n0 + i as f64 * h, e0 + j as f64 * h);
    let idx_of = |n: f64, e: f64| {
        let i = ((n - n0) / h).round() as usize;
        let j = ((e - e0) / h).round() as usize;
        (i, j)
    };
    let (si, sj) = idx_of(sn, se);
    let (ti, tj) = idx_of(tn, te);
    let mut dist = vec![f64::INFINITY; nn * ne];
    let mut prev = vec![usize::MAX; nn * ne];
    let mut heap = BinaryHeap::new();
    dist[si * ne + sj] = 0.0;
    heap.push((Reverse(0u64), si * ne + sj));
    let moves: Vec<(i64, i64)> = [
        (1, 0),
        (0, 1),
        (1, 1),
        (1, -1),
        (1, 2),
        (2, 1),
        (1, -2),
        (2, -1),
    ]
    .iter()
    .flat_map(|&(a, b)| [(a, b), (-a, -b)])
    .collect();
    while let Some((Reverse(dk), u)) = heap.pop() {
        let d = f64::from_bits(dk);
        if d > dist[u] {
            continue;
        }
        if u == ti * ne + tj {
            break;
        }
        let (ui, uj) = (u / ne, u % ne);
        for &(di, dj) in &moves {
            let (vi, vj) = (ui as i64 + di, uj as i64 + dj);
            if vi < 0 || vj < 0 || vi >= nn as i64 || vj >= ne as i64 {
                continue;
            }
            let v = vi as usize * ne + vj as usize;
            let nd = d + leg(p, node(ui, uj), node(vi as usize, vj as usize), 4);
            if nd < dist[v] {
                dist[v] = nd;
                prev[v] = u;
                heap.push((Reverse(nd.to_bits()), v));
            }
        }
    }
    let mut pts = vec![(tn, te)];
    let mut u = prev[ti * ne + tj];
    while u != usize::MAX && u != si * ne + sj {
        pts.push(node(u / ne, u % ne));
        u = prev[u];
    }
    pts.push((sn, se));
    pts.reverse();
    // relax: each interior vertex moves to lower the cost of its two legs
    let mut step = 0.5 * h;
    for _ in 0..12 {
        for k in 1..pts.len() - 1 {
            let (a, b) = (pts[k - 1], pts[k + 1]);
            let local = |q: (f64, f64)| leg(p, a, q, 4) + leg(p, q, b, 4);
            let mut at = pts[k];
            let mut best = local(at);
            for (dn, de) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
                let q = (at.0 + dn, at.1 + de);
                let c = local(q);
                if c < best {
                    best = c;
                    at = q;
                }
            }
            pts[k] = at;
        }
        step *= 0.6;
    }
    path_cost(p, &pts)
}

fn solved(p: &Problem, search: &SearchParams) -> Solution {
    let s = solve(p, search).unwrap_or_else(|e| panic!("{e}"));
    if let Some(b) = &s.best {
        assert_eq!(b.run.end, EndReason::ClosestApproach);
        assert!(b.miss_m <= search.miss_tolerance_m);
        assert!(b.run.nodes.iter().all(|n| n.h_psi_psi > 0.0));
    }
    s
}

/// Hills on alternating sides of the line: the extremal the sweep alone returns flies
/// over them at several times the optimum; with the global stage the cost is within
/// 0.1 % of the independent direct path's (and not above it by more).
#[test]
fn alternating_hills_go_around_at_the_global_optimum() {
    let terrain = Hills {
        base_height_m: 0.0,
        hills: vec![
            hill(200.0, 60.0, 50.0, 12_000.0),
            hill(350.0, -60.0, 50.0, 12_000.0),
            hill(500.0, 60.0, 50.0, 12_000.0),
        ],
    };
    let wind = Wind::calm();
    let p = problem(&terrain, &wind, 0.8, (700.0, 0.0));
    let off = solved(
        &p,
        &SearchParams {
            global: None,
            ..SearchParams::default()
        },
    );
    let on = solved(&p, &SearchParams::default());
    let ub = direct_upper_bound(&p, 6.0 * FT);
    let cost = on.best.as_ref().map(|b| b.cost).expect("a valid path");
    let g = on
        .diagnostics
        .global
        .as_ref()
        .expect("the global stage ran");
    assert!(g.seeded, "the sweep's best should have been beaten");
    assert!(cost <= ub * (1.0 + 1e-3), "rop {cost} vs direct {ub}");
    assert!(
        cost >= ub * (1.0 - 1e-2),
        "rop {cost} far below direct {ub}"
    );
    let old = off.best.as_ref().map_or(f64::INFINITY, |b| b.cost);
    assert!(old > 5.0 * cost, "sweep alone {old}, global {cost}");
}

/// A threat crossing the course (case 45 of the reference family, seed 1): without the
/// global stage the search keeps an extremal through it; with the moving stage's
/// corridors the cost is within 0.1 % of the independent direct transcription's
/// 5.282545 ft·s (planner/reference, CasADi/IPOPT on 200 intervals).
#[test]
fn a_crossing_threat_is_passed_at_the_direct_optimum() {
    let terrain = Hills {
        base_height_m: 0.0,
        hills: vec![hill(-167.225, -113.917, 40.926, 11_189.237)],
    };
    let threats = [Threat {
        north_m: 124.743 * FT,
        east_m: -606.584 * FT,
        height_m: 47.103 * FT,
        width_b_m2: 5_670.487 * FT * FT,
        speed_mps: 52.708 * FT,
        heading_rad: (-200.329f64).to_radians(),
    }];
    let wind = Wind::calm();
    let p = Problem {
        threats: &threats,
        ..problem(&terrain, &wind, 0.476, (-270.186, -729.286))
    };
    let direct = 5.282_545;
    let on = solved(&p, &SearchParams::default());
    let cost = on.best.as_ref().map(|b| b.cost).expect("a valid path");
    assert!(
        cost <= direct * (1.0 + 1e-3),
        "rop {cost} vs direct {direct}"
    );
    assert!(
        cost >= direct * (1.0 - 1e-3),
        "rop {cost} below direct {direct}"
    );
    let g = on
        .diagnostics
        .global
        .as_ref()
        .expect("the moving stage ran");
    assert!(g.moving && g.seeded_extremals > 0, "{g:?}");
    let off = solved(
        &p,
        &SearchParams {
            global: None,
            ..SearchParams::default()
        },
    );
    let old = off.best.as_ref().map_or(f64::INFINITY, |b| b.cost);
    assert!(old > 5.0 * cost, "without the stage {old}, with it {cost}");
}

/// A seeded random family (50 cases) like the reference's: 1 to 6 hills of 20–60 ft, b 5,000 to
/// 20,000 ft², between start and target and up to 120 ft either side, K 0.1–0.9, target
/// 500–1000 ft away on any bearing. Every case has a valid path that costs no more than
/// the direct path + 0.1 %.
#[test]
fn random_fields_reach_the_direct_optimum() {
    let wind = Wind::calm();
    let mut failures = Vec::new();
    for i in 0..50u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + i);
        let dist: f64 = rng.random_range(500.0..1000.0);
        let bearing: f64 = rng.random_range(-180.0f64..180.0).to_radians();
        let along = (bearing.cos(), bearing.sin());
        let cross = (-along.1, along.0);
        let k: f64 = rng.random_range(0.1..0.9);
        let n: usize = rng.random_range(1..7);
        let hills: Vec<Hill> = (0..n)
            .map(|_| {
                let s = rng.random_range(0.15..0.85) * dist;
                let d = rng.random_range(-120.0..120.0);
                hill(
                    s * along.0 + d * cross.0,
                    s * along.1 + d * cross.1,
                    rng.random_range(20.0..60.0),
                    rng.random_range(5000.0..20000.0),
                )
            })
            .collect();
        let terrain = Hills {
            base_height_m: 0.0,
            hills,
        };
        let p = problem(&terrain, &wind, k, (dist * along.0, dist * along.1));
        let s = solved(&p, &SearchParams::default());
        let ub = direct_upper_bound(&p, 8.0 * FT);
        match &s.best {
            Some(b) if b.cost <= ub * (1.0 + 1e-3) => {}
            other => {
                eprintln!(
                    "case {i}: K {k} target {:?} hills {:?} global {:?}",
                    (dist * along.0, dist * along.1),
                    terrain.hills,
                    s.diagnostics.global
                );
                failures.push((i, other.as_ref().map(|b| b.cost), ub))
            }
        }
    }
    assert!(failures.is_empty(), "(case, rop, direct): {failures:?}");
}

/// The report's single hill: the sweep's extremal is as good as the grid value, so the
/// stage seeds nothing and the solution is the one without the stage, to the bit.
#[test]
fn single_hill_is_unchanged_by_the_global_stage() {
    let wind = Wind::calm();
    for (a, k, east) in [
        (30.0, 0.1, 0.0),
        (40.0, 0.5, 0.0),
        (50.0, 0.5, 0.0),
        (40.0, 0.5, 30.0),
        (40.0, 0.0, 0.0),
        (40.0, 1.0, 0.0),
    ] {
        let terrain = rop_planner::cases::report_hill(a, east);
        for form in [Formulation::Simplified, Formulation::LocalTangentPlane] {
            let mut p = problem(&terrain, &wind, k, (700.0, 0.0));
            p.formulation = form;
            let on = solved(&p, &SearchParams::default());
            let off = solved(
                &p,
                &SearchParams {
                    global: None,
                    ..SearchParams::default()
                },
            );
            let Some(g) = on.diagnostics.global.as_ref() else {
                // K = 1: no global stage (its eikonal is degenerate)
                assert_eq!(k, 1.0);
                assert_eq!(on.best, off.best);
                continue;
            };
            assert!(!g.seeded, "A {a} K {k} east {east} {form:?}: seeded");
            assert_eq!(on.best, off.best);
            assert_eq!(on.others, off.others);
            if let Some(b) = &on.best {
                assert!(b.cost <= g.corridor_cost * (1.0 + 2e-3));
            }
        }
    }
}
