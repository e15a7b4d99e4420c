//! Tests of the interpolator's algorithm on a flat world, flown by a point that follows
//! each setpoint exactly.

use super::*;
use crate::world::BaseTerrain;

const V: f64 = 30.0;
const DT: f64 = 0.1;

fn flat() -> World {
    World::new(BaseTerrain::none())
}

fn mission(waypoints: Vec<(f64, f64, f64)>) -> Mission {
    Mission {
        waypoints,
        airspeed_mps: V,
        start_m: (0.0, 0.0),
        start_heading_rad: 0.0,
    }
}

/// Flies the interpolator with a point that moves along each setpoint's velocity from the
/// setpoint's position; returns the setpoints.
fn fly(it: &mut Interp, steps: usize) -> Vec<Setpoint> {
    let world = flat();
    let mut state = VehicleState {
        time_s: 0.0,
        north_m: 0.0,
        east_m: 0.0,
    };
    let mut out = Vec::new();
    for k in 0..steps {
        let sp = it.command(&state, &world);
        out.push(sp);
        state = VehicleState {
            time_s: (k + 1) as f64 * DT,
            north_m: sp.pos_ned_m[0] + sp.vel_ned_mps[0] * DT,
            east_m: sp.pos_ned_m[1] + sp.vel_ned_mps[1] * DT,
        };
    }
    out
}

#[test]
fn a_leg_ends_at_its_waypoint_with_the_heading_asked_for() {
    let r = Guidance::for_speed(V).turn_radius_m;
    for (b, fh) in [
        ((2000.0, 0.0), 0.0),
        ((0.0, 2000.0), 1.0),
        ((-1500.0, 300.0), 3.0),
        ((500.0, -800.0), -2.0),
    ] {
        let mut leg = Leg::new((0.0, 0.0), 0.0, b, fh, r);
        let mut p = (0.0, 0.0);
        let mut steps = 0;
        while !leg.update(p.0, p.1) {
            let c = leg.command(p.0, p.1, V);
            p = (c.pos.0 + c.dir.0 * V * DT, c.pos.1 + c.dir.1 * V * DT);
            steps += 1;
            assert!(steps < 20_000, "leg to {b:?} never ends");
        }
        let miss = (p.0 - b.0).hypot(p.1 - b.1);
        assert!(miss < 2.0 * V * DT, "leg to {b:?} ends {miss} m from it");
        let c = leg.command(p.0, p.1, V);
        assert_eq!(c.pos, b);
        assert!((c.dir.1.atan2(c.dir.0) - fh).abs() < 1e-9);
        assert!(leg.done());
    }
}

#[test]
fn waypoint_guidance_flies_every_segment_then_holds() {
    let mut it = Interp::new(mission(vec![(3000.0, 0.0, 50.0), (3000.0, 3000.0, 80.0)])).unwrap();
    let sps = fly(&mut it, 6000);
    assert!(it.complete());
    assert_eq!(it.segment(), 2);
    let c = it.counts();
    assert!(c.waypoint > 0 && c.hold > 0 && c.planner == 0, "{c:?}");
    assert_eq!(c.waypoint + c.hold, sps.len() as u64);
    // Segment 0 commands its waypoint's height above the (flat) terrain, segment 1 its own.
    assert!(
        sps.iter()
            .filter(|s| s.maneuver == 0)
            .all(|s| s.alt_m == 50.0)
    );
    assert!(
        sps.iter()
            .filter(|s| s.maneuver == 1)
            .all(|s| s.alt_m == 80.0)
    );
    assert!(
        sps.iter()
            .all(|s| s.source != Source::Waypoint || s.airspeed_mps == V)
    );
}

fn straight_plan(id: u64, segment: u32, len_s: f64) -> Plan {
    let pts: Vec<_> = (0..=(len_s as usize))
        .map(|k| PlanPoint {
            t_s: k as f64,
            north_m: V * k as f64,
            alt_m: 60.0,
            speed_mps: V,
            ..Default::default()
        })
        .collect();
    Plan::new(id, segment, &pts).unwrap()
}

#[test]
fn a_plan_is_flown_only_after_upload_and_go_then_the_next_segment_follows() {
    let mut it = Interp::new(mission(vec![(1500.0, 0.0, 50.0), (1500.0, 2000.0, 50.0)])).unwrap();
    it.on_plan(straight_plan(7, 0, 50.0), 0.0, (0.0, 0.0), 0.0);
    let world = flat();
    let s0 = VehicleState {
        time_s: 0.0,
        north_m: 0.0,
        east_m: 0.0,
    };
    assert_eq!(it.command(&s0, &world).source, Source::Waypoint);
    it.upload();
    assert_eq!(it.command(&s0, &world).source, Source::Waypoint);
    it.go(0.0, (0.0, 0.0), 0.0);
    let sps = fly(&mut it, 1200);
    let planned: Vec<_> = sps.iter().filter(|s| s.source == Source::Planner).collect();
    assert!(!planned.is_empty());
    assert!(planned.iter().all(|s| s.plan_id == 7 && s.maneuver == 0));
    // Along the plan at its own time: position is V·τ north at 60 m.
    for s in &planned {
        assert!(
            (s.pos_ned_m[0] - V * s.segment_time_s).abs() < 1e-6,
            "{s:?}"
        );
        assert!((s.alt_m - 60.0).abs() < 1e-9, "{s:?}");
    }
    // The plan ends at 50 s, then segment 1 is flown by guidance.
    let last = planned.last().unwrap();
    assert!((last.segment_time_s - 50.0).abs() < DT + 1e-9);
    assert!(
        sps.iter()
            .any(|s| s.maneuver == 1 && s.source == Source::Waypoint)
    );
}

#[test]
fn closest_time_finds_the_point_nearest_the_vehicle() {
    let p = straight_plan(1, 0, 10.0);
    assert!((p.closest_time(V * 3.25, 40.0) - 3.25).abs() < 0.02);
    assert_eq!(p.closest_time(-100.0, 0.0), 0.0);
    assert!((p.duration() - 10.0).abs() < 1e-12);
}

#[test]
fn a_plan_needs_two_points_and_a_mission_a_waypoint_and_a_speed() {
    assert!(Plan::new(1, 0, &[PlanPoint::default()]).is_none());
    assert_eq!(
        Interp::new(mission(vec![])).err(),
        Some(MissionError::NoWaypoint)
    );
    let mut m = mission(vec![(1.0, 2.0, 3.0)]);
    m.airspeed_mps = 0.0;
    assert!(matches!(
        Interp::new(m).err(),
        Some(MissionError::BadValue("airspeed_mps", _))
    ));
    let mut m = mission(vec![(1.0, f64::NAN, 3.0)]);
    m.start_m = (0.0, 0.0);
    assert!(matches!(
        Interp::new(m).err(),
        Some(MissionError::BadValue("waypoint", _))
    ));
}
