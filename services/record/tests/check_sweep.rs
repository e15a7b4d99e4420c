//! Every float of every message type set to NaN and ±inf in turn is refused by name (the
//! types' shapes come from the recording's ROS 2 schemas), and counts, codes and order too.

use rop_contracts::msg::check::*;
use rop_contracts::msg::plan::{MAX_TRAJ_POINTS, MAX_WAYPOINTS};
use rop_contracts::msg::*;
use rop_record::ros2::{Shape, shape_of};

/// Every float64 of a shape: its path as the checks name it, and its byte offset
/// (a `Pod` message has no padding, so the packed offsets are the memory ones).
fn floats(shape: &Shape, path: &str, offset: &mut usize, out: &mut Vec<(String, usize)>) {
    match shape {
        Shape::Prim("float64", 8) => {
            out.push((path.to_owned(), *offset));
            *offset += 8;
        }
        Shape::Prim(_, size) => *offset += size,
        Shape::Array(e, n) => {
            for i in 0..*n {
                floats(e, &format!("{path}[{i}]"), offset, out);
            }
        }
        Shape::Struct(_, fields) => {
            for (f, s) in fields {
                let p = if path.is_empty() {
                    (*f).to_owned()
                } else {
                    format!("{path}.{f}")
                };
                floats(s, &p, offset, out);
            }
        }
    }
}

/// Sets every float of `example` (a sample that passes) to NaN, +inf and -inf in turn:
/// a float the type uses must be refused by its own path, except NaN where `nan_ok`
/// lists it; one `used` says is not looked at (an array element beyond the count, a
/// field of an invalid command) must not matter. Returns how many were refused.
fn sweep<T: Message>(example: T, used: impl Fn(&str) -> bool, nan_ok: &[&str]) -> usize {
    assert_eq!(
        example.check(),
        Ok(()),
        "{}: the example passes",
        T::TYPE_NAME
    );
    let mut leaves = Vec::new();
    let mut end = 0;
    floats(
        &shape_of(&example).expect("a shape"),
        "",
        &mut end,
        &mut leaves,
    );
    assert_eq!(end, std::mem::size_of::<T>(), "{}: offsets", T::TYPE_NAME);
    let mut v = example;
    let mut refused = 0;
    for (path, at) in &leaves {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let keep: [u8; 8] = bytemuck::bytes_of(&v)[*at..at + 8].try_into().expect("8");
            bytemuck::bytes_of_mut(&mut v)[*at..at + 8].copy_from_slice(&bad.to_ne_bytes());
            let got = v.check();
            bytemuck::bytes_of_mut(&mut v)[*at..at + 8].copy_from_slice(&keep);
            let what = format!("{} {path} = {bad}", T::TYPE_NAME);
            if !used(path) || (bad.is_nan() && nan_ok.contains(&path.as_str())) {
                assert_eq!(got, Ok(()), "{what}: accepted");
            } else {
                let d = got.expect_err(&what);
                assert_eq!(d.field, *path, "{what}: named");
                refused += 1;
            }
        }
    }
    assert_eq!(
        bytemuck::bytes_of(&v),
        bytemuck::bytes_of(&example),
        "restored"
    );
    refused
}

fn all(_: &str) -> bool {
    true
}

/// `points[i]...` with i < n (or a path that is not in `array` at all).
fn below(array: &'static str, n: usize) -> impl Fn(&str) -> bool {
    move |p: &str| match p.strip_prefix(array).and_then(|r| r.strip_prefix('[')) {
        Some(r) => r.split(']').next().and_then(|i| i.parse::<usize>().ok()) < Some(n),
        None => true,
    }
}

fn segment(valid: u32, t: &[f64]) -> PlannedSegment {
    let mut s = PlannedSegment {
        valid,
        n_points: t.len() as u32,
        ..Default::default()
    };
    for (p, t) in s.points.iter_mut().zip(t) {
        p.t_s = *t;
        p.speed_mps = 25.0;
    }
    s
}

#[test]
fn every_float_a_process_uses_is_refused_by_name_when_not_finite() {
    let planner = CommandSource::Planner as u32;
    let mut n = 0;
    n += sweep(ExtMan0::default(), all, &["agl_m"]);
    n += sweep(
        ExtMan1 {
            valid: 1,
            source: planner,
            ..Default::default()
        },
        all,
        &[],
    );
    // Not valid: not flown, only its time is looked at.
    n += sweep(ExtMan1::default(), |p| p == "time_s", &[]);
    n += sweep(SensorState::default(), all, &[]);
    n += sweep(ActuatorCmd::default(), all, &[]);
    n += sweep(segment(1, &[0.0, 0.1, 0.2]), below("points", 3), &[]);
    let unknown = ["cost", "tf_s", "miss_m", "solve_wall_ms"];
    n += sweep(segment(0, &[]), below("points", 0), &unknown);
    let mut mission = Mission {
        n_waypoints: 2,
        ..Default::default()
    };
    mission.waypoints[1].speed_mps = 30.0;
    n += sweep(mission, below("waypoints", 2), &[]);
    n += sweep(
        WorldEvent {
            kind: WorldEventKind::Popup as u32,
            ..Default::default()
        },
        all,
        &[],
    );
    n += sweep(AltitudeMapRequest::default(), all, &[]);
    let map = AltitudeMap {
        rows: 4,
        cols: 5,
        ..Default::default()
    };
    let used = |p: &str| {
        ["height_m", "d_north", "d_east"]
            .iter()
            .all(|a| below(a, 20)(p))
    };
    n += sweep(map, used, &[]);
    // 3 values × (ExtMan0 16 - NaN agl, ExtMan1 16, 1, SensorState 23, ActuatorCmd 5,
    // 3 points × 8 + 4, 4 scalars (inf only), 2 waypoints × 4, obstacle 6, request 3,
    // map 3 + 3 × 20).
    let expect = (3 * 16 - 1)
        + 3 * 16
        + 3
        + 3 * 23
        + 3 * 5
        + 3 * (3 * 8 + 4)
        + 2 * 4
        + 3 * 2 * 4
        + 3 * 6
        + 3 * 3
        + 3 * (3 + 3 * 20);
    assert_eq!(n, expect, "refusals in all");
}

#[test]
fn every_message_type_with_a_float_is_swept() {
    // The sweep above covers these; a new type with floats must join it.
    let swept = [
        "rop.ExtMan0.v1",
        "rop.ExtMan1.v1",
        "rop.SensorState.v1",
        "rop.ActuatorCmd.v1",
        "rop.PlannedSegment.v1",
        "rop.Mission.v1",
        "rop.WorldEvent.v1",
        "rop.AltitudeMapRequest.v1",
        "rop.AltitudeMap.v1",
    ];
    struct HasFloat;
    impl TypeVisitor for HasFloat {
        type Out = bool;
        fn visit<T: Message>(self) -> bool {
            let mut leaves = Vec::new();
            let zero: T = bytemuck::Zeroable::zeroed();
            floats(&shape_of(&zero).expect("shape"), "", &mut 0, &mut leaves);
            !leaves.is_empty()
        }
    }
    for (name, _) in ALL_TYPES {
        let floats = visit_type(name, HasFloat).unwrap_or(false);
        assert_eq!(floats, swept.contains(name), "{name}");
    }
}

#[test]
fn counts_codes_and_order_are_refused_by_name() {
    let field = |r: Result<(), Defect>| r.expect_err("refused").field;
    let big = PlannedSegment {
        n_points: MAX_TRAJ_POINTS as u32 + 1,
        ..Default::default()
    };
    assert_eq!(field(big.check()), "n_points");
    assert_eq!(field(segment(1, &[0.0]).check()), "n_points", "one point");
    assert_eq!(field(segment(2, &[0.0, 1.0]).check()), "valid");
    assert_eq!(
        field(segment(1, &[0.0, 0.1, 0.1]).check()),
        "points[2].t_s",
        "not increasing"
    );
    let e = ExtMan1 {
        source: 9,
        ..Default::default()
    };
    assert_eq!(
        e.check().unwrap_err().to_string(),
        "source = 9: no such code"
    );
    let map = AltitudeMap {
        rows: 200,
        cols: 200,
        ..Default::default()
    };
    assert_eq!(
        map.check().unwrap_err().to_string(),
        "rows × cols = 200 × 200 = 40000: more than the 16384 nodes the message holds"
    );
    // u32 × u32 does not overflow the count.
    let map = AltitudeMap {
        rows: u32::MAX,
        cols: u32::MAX,
        ..Default::default()
    };
    assert!(map.check().is_err());
    let mission = Mission {
        n_waypoints: MAX_WAYPOINTS as u32 + 1,
        ..Default::default()
    };
    assert_eq!(field(mission.check()), "n_waypoints");
    let ev = WorldEvent {
        kind: 0,
        ..Default::default()
    };
    assert_eq!(field(ev.check()), "kind");
    let cmd = GcsCommand {
        kind: 99,
        ..Default::default()
    };
    assert_eq!(field(cmd.check()), "kind");
    let ack = ClockAck {
        kind: 0,
        ..Default::default()
    };
    assert_eq!(field(ack.check()), "kind");
    let req = ReplanRequest {
        reason: 3,
        ..Default::default()
    };
    assert_eq!(field(req.check()), "reason");
}
