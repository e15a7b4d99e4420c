//! `rop planner`: the on-line planner (the report's `ropTask` thread).
//!
//! It keeps the mission's segments and replans one when the operator asks (`replan N`) or
//! when a world change (pop-up, move) makes the segment's current path cross an obstacle's
//! core. A replan asks the world database for an altitude map of the segment's region,
//! solves the reduced-order problem on it in a worker thread, and publishes the
//! `PlannedSegment` with `valid` set or cleared. The process loop never waits for a solve:
//! in lockstep the answer is published exactly `planner.latency_s` after the request (the
//! loop waits for the worker only if it is still busy then); in real time it is published
//! when it is ready.

use std::collections::{BTreeMap, VecDeque};
use std::thread::JoinHandle;

use rop_planner::formulation::CostParams;
use rop_planner::grid::{AsciiGrid, GeoReference, GridOptions, GridTerrain};
use rop_planner::shoot::{IntegrationParams, Problem};
use rop_planner::solve::{SearchParams, solve};
use rop_planner::world::{Target, Wind};
use serde_json::json;

use super::{Ctx, ProcArgs, inputs};
use rop_bus::clock::Monotonic;
use rop_contracts::msg::plan::MAX_TRAJ_POINTS;
use rop_contracts::msg::world::MAX_MAP_NODES;
use rop_contracts::msg::{
    AltitudeMap, AltitudeMapRequest, GcsCommandKind, Obstacle, PlannedSegment, TrajPoint,
    WorldEventKind,
};
use rop_contracts::names::{
    EXTMAN0, GCS_COMMANDS, MAP, MAP_REQUESTS, PLANNED_SEGMENT, WORLD_EVENTS,
};
use rop_mission::{Scenario, core_radius_m};

/// What one solve produced.
pub struct Solved {
    /// Whether the solution meets the target and the necessary conditions.
    pub valid: bool,
    /// Cost, tf, miss.
    pub cost: f64,
    /// Final time, s.
    pub tf_s: f64,
    /// Miss distance, m.
    pub miss_m: f64,
    /// Points (≤ MAX_TRAJ_POINTS).
    pub points: Vec<TrajPoint>,
    /// Wall time of the solve, ms.
    pub wall_ms: f64,
    /// Why it failed, if it did.
    pub failure: Option<String>,
}

/// The inputs of one solve, owned (sent to the worker thread).
pub struct Job {
    /// Segment.
    pub segment: u32,
    /// Start (n, e), m.
    pub start: (f64, f64),
    /// Target (n, e), m.
    pub target: (f64, f64),
    /// Clearance, m.
    pub agl_m: f64,
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
    /// K.
    pub k: f64,
    /// Formulation.
    pub formulation: rop_planner::formulation::Formulation,
    /// The altitude map (heights only are used; the planner differentiates them itself).
    pub heights: Vec<f64>,
    /// Map geometry: north0, east0, spacing, rows, cols.
    pub geometry: (f64, f64, f64, usize, usize),
}

/// Solves a job (pure apart from timing the solve).
pub fn solve_job(job: &Job) -> Solved {
    let clock = Monotonic::start();
    let fail = |why: String| Solved {
        valid: false,
        cost: f64::NAN,
        tf_s: f64::NAN,
        miss_m: f64::NAN,
        points: Vec::new(),
        wall_ms: clock.elapsed().as_secs_f64() * 1e3,
        failure: Some(why),
    };
    let (n0, e0, sp, rows, cols) = job.geometry;
    // The map's rows run northward; an ESRI grid's first row is the northernmost.
    let mut values = Vec::with_capacity(rows * cols);
    for r in (0..rows).rev() {
        values.extend_from_slice(&job.heights[r * cols..(r + 1) * cols]);
    }
    let grid = AsciiGrid {
        ncols: cols,
        nrows: rows,
        xll_corner: e0 - 0.5 * sp,
        yll_corner: n0 - 0.5 * sp,
        cellsize: sp,
        values,
    };
    let terrain = match GridTerrain::new(
        &grid,
        GeoReference::Projected {
            origin_north_m: 0.0,
            origin_east_m: 0.0,
        },
        &GridOptions::default(),
    ) {
        Ok(t) => t,
        Err(e) => return fail(format!("altitude map: {e}")),
    };
    let wind = Wind::calm();
    let problem = Problem {
        formulation: job.formulation,
        terrain: &terrain,
        threats: &[],
        wind: &wind,
        cost: CostParams {
            k: job.k,
            airspeed_mps: job.airspeed_mps,
            penalty_per_m: 1.0,
        },
        start_north_m: job.start.0,
        start_east_m: job.start.1,
        target: Target::fixed(job.target.0, job.target.1),
        clearance_m: job.agl_m,
        integration: IntegrationParams::default(),
    };
    let sol = match solve(&problem, &SearchParams::default()) {
        Ok(s) => s,
        Err(e) => return fail(format!("{e}")),
    };
    let Some(best) = sol.best.as_ref().filter(|_| sol.valid) else {
        return fail(format!(
            "no extremal met the target: {:?}",
            sol.diagnostics.failure
        ));
    };
    let dt = (best.trajectory.duration_s() / (MAX_TRAJ_POINTS - 1) as f64).max(0.05);
    let traj = best.trajectory.resample(dt);
    let mut points: Vec<TrajPoint> = traj
        .samples
        .iter()
        .take(MAX_TRAJ_POINTS)
        .map(|s| TrajPoint {
            t_s: s.t_s,
            north_m: s.north_m,
            east_m: s.east_m,
            alt_m: s.altitude_m,
            heading_rad: s.east_rate_mps.atan2(s.north_rate_mps),
            heading_rate_radps: 0.0,
            speed_mps: s.north_rate_mps.hypot(s.east_rate_mps),
            climb_mps: s.altitude_rate_mps,
        })
        .collect();
    // Heading unwrapped along the path, and its rate by central differences.
    for i in 1..points.len() {
        points[i].heading_rad =
            rop_planner::trajectory::unwrap_near(points[i].heading_rad, points[i - 1].heading_rad);
    }
    let n = points.len();
    for i in 0..n {
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
        let dt = points[b].t_s - points[a].t_s;
        points[i].heading_rate_radps = if dt > 0.0 {
            (points[b].heading_rad - points[a].heading_rad) / dt
        } else {
            0.0
        };
    }
    Solved {
        valid: true,
        cost: best.cost,
        tf_s: best.tf_s,
        miss_m: best.miss_m,
        points,
        wall_ms: clock.elapsed().as_secs_f64() * 1e3,
        failure: None,
    }
}

/// Least horizontal distance from a polyline to the edge of an obstacle's core, m.
pub fn margin_to_core(path: &[(f64, f64)], o: &Obstacle) -> f64 {
    let r = core_radius_m(o);
    let c = (o.north_m, o.east_m);
    let mut best = f64::INFINITY;
    for w in path.windows(2) {
        let (a, b) = (w[0], w[1]);
        let d = (b.0 - a.0, b.1 - a.1);
        let l2 = d.0 * d.0 + d.1 * d.1;
        let t = if l2 > 0.0 {
            (((c.0 - a.0) * d.0 + (c.1 - a.1) * d.1) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let p = (a.0 + t * d.0, a.1 + t * d.1);
        best = best.min((p.0 - c.0).hypot(p.1 - c.1) - r);
    }
    if path.len() == 1 {
        best = (path[0].0 - c.0).hypot(path[0].1 - c.1) - r;
    }
    best
}

enum Stage {
    AwaitMap { request_id: u64 },
    Solving(JoinHandle<Solved>),
}

struct Active {
    segment: u32,
    reason: u32,
    request_id: u64,
    request_tick: u64,
    due_tick: u64,
    stage: Stage,
}

fn map_request(sc: &Scenario, seg: u32, id: u64) -> AltitudeMapRequest {
    let (a, b) = (sc.segment_start(seg as usize), sc.segment_end(seg as usize));
    // A square around the segment's middle: paths that bend around an obstacle stray
    // sideways as far as a sizeable part of the segment's length.
    let len = (b.0 - a.0).hypot(b.1 - a.1);
    let half = 0.5 * len + sc.file.planner.map_margin_m;
    let mid = (0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1));
    let side = 128usize;
    let spacing = sc
        .file
        .planner
        .map_spacing_m
        .max(2.0 * half / (side - 1) as f64);
    let n = ((2.0 * half / spacing).ceil() as usize + 1).min(side);
    debug_assert!(n * n <= MAX_MAP_NODES);
    AltitudeMapRequest {
        request_id: id,
        north0_m: mid.0 - half,
        east0_m: mid.1 - half,
        spacing_m: spacing,
        rows: n as u32,
        cols: n as u32,
    }
}

/// Runs `rop planner`.
pub fn run(args: ProcArgs) -> anyhow::Result<()> {
    let mut ctx = Ctx::new("planner", args)?;
    let mut cmds = ctx.bus.subscriber(&GCS_COMMANDS)?;
    let mut events = ctx.bus.subscriber(&WORLD_EVENTS)?;
    let mut states = ctx.bus.subscriber(&EXTMAN0)?;
    let mut maps = ctx.bus.subscriber(&MAP)?;
    let mut map_req = ctx.bus.publisher(&MAP_REQUESTS)?;
    let mut seg_pub = ctx.bus.publisher(&PLANNED_SEGMENT)?;
    let realtime = ctx.args.realtime;
    let latency_ticks = ((ctx.scenario.file.planner.latency_s * 1e9)
        / ctx.scenario.tick_ns() as f64)
        .round()
        .max(3.0) as u64;
    let mut ticker = ctx.ticker()?;
    let sc = &ctx.scenario;
    let n_segments = sc.segments() as u32;
    // Current path of each segment (the plan if one was made, else the straight line).
    let mut paths: BTreeMap<u32, Vec<(f64, f64)>> = (0..n_segments)
        .map(|s| {
            (
                s,
                vec![sc.segment_start(s as usize), sc.segment_end(s as usize)],
            )
        })
        .collect();
    let mut obstacles: BTreeMap<u32, Obstacle> = BTreeMap::new();
    let mut queue: VecDeque<(u32, u32)> = VecDeque::new();
    let mut active: Option<Active> = None;
    let mut next_id: u64 = 1;
    let mut current_segment: u32 = 0;
    let mut log = Vec::new();
    let (mut refused_replans, mut first_refused_replan) = (0u64, None::<String>);
    let (mut cs, mut es, mut ss, mut ms) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    while let Some(tick) = ticker.next(&ctx.shutdown)? {
        inputs(&mut states, &tick, realtime, &mut ss)?;
        if let Some((_, s)) = ss.last() {
            current_segment = s.maneuver;
        }
        inputs(&mut cmds, &tick, realtime, &mut cs)?;
        for (h, c) in &cs {
            if GcsCommandKind::from_u32(c.kind) != Some(GcsCommandKind::Replan) {
                continue;
            }
            if c.arg < n_segments {
                queue.push_back((c.arg, 0));
            } else {
                // The range is the scenario's, not the message's: refused here, said.
                refused_replans += 1;
                if refused_replans == 1 {
                    let why = format!(
                        "replan {} (tick {}): the mission has segments 0..{}",
                        c.arg, h.tick, n_segments
                    );
                    tracing::warn!("planner: refused {why}");
                    first_refused_replan = Some(why);
                }
            }
        }
        inputs(&mut events, &tick, realtime, &mut es)?;
        for (_, ev) in &es {
            let kind = WorldEventKind::from_u32(ev.kind);
            match kind {
                Some(WorldEventKind::Remove) => {
                    obstacles.remove(&ev.obstacle.id);
                }
                Some(k) => {
                    obstacles.insert(ev.obstacle.id, ev.obstacle);
                    if matches!(k, WorldEventKind::Popup | WorldEventKind::Move) {
                        for seg in current_segment.max(1)..n_segments {
                            let m = margin_to_core(&paths[&seg], &ev.obstacle);
                            let busy = queue.iter().any(|q| q.0 == seg)
                                || active.as_ref().is_some_and(|a| a.segment == seg);
                            if m < sc.file.planner.core_clearance_m && !busy {
                                tracing::info!(
                                    segment = seg,
                                    margin_m = m,
                                    "world change crosses the segment: replanning"
                                );
                                queue.push_back((seg, 1));
                            }
                        }
                    }
                }
                None => {}
            }
        }
        if active.is_none()
            && let Some((seg, reason)) = queue.pop_front()
        {
            let id = next_id;
            next_id += 1;
            map_req.send(tick.stamp(), &map_request(sc, seg, id))?;
            active = Some(Active {
                segment: seg,
                reason,
                request_id: id,
                request_tick: tick.k,
                due_tick: tick.k + latency_ticks,
                stage: Stage::AwaitMap { request_id: id },
            });
        }
        inputs(&mut maps, &tick, realtime, &mut ms)?;
        if let Some(a) = active.as_mut()
            && let Stage::AwaitMap { request_id } = a.stage
            && let Some((_, m)) = ms.iter().find(|(_, m)| m.request_id == request_id)
        {
            let m: &AltitudeMap = m;
            let seg = a.segment as usize;
            let (rows, cols) = (m.rows as usize, m.cols as usize);
            let job = Job {
                segment: a.segment,
                start: sc.segment_start(seg),
                target: sc.segment_end(seg),
                agl_m: sc.segment_agl(seg),
                airspeed_mps: sc.file.vehicle.airspeed_mps,
                k: sc.file.planner.k,
                formulation: sc.file.planner.formulation,
                heights: m.height_m[..rows * cols].to_vec(),
                geometry: (m.north0_m, m.east0_m, m.spacing_m, rows, cols),
            };
            a.stage = Stage::Solving(std::thread::spawn(move || solve_job(&job)));
        }
        // Publish when due (lockstep) or when ready (real time).
        let publish = match active.as_ref() {
            Some(Active {
                stage: Stage::Solving(h),
                due_tick,
                ..
            }) => {
                if realtime {
                    h.is_finished()
                } else {
                    tick.k >= *due_tick
                }
            }
            Some(Active {
                stage: Stage::AwaitMap { .. },
                due_tick,
                ..
            }) if !realtime && tick.k >= *due_tick => {
                // The map is late: keep the answer's tick deterministic by waiting a tick.
                if let Some(a) = active.as_mut() {
                    a.due_tick = tick.k + 1;
                }
                false
            }
            _ => false,
        };
        if publish && let Some(a) = active.take() {
            let Stage::Solving(handle) = a.stage else {
                unreachable!("checked above")
            };
            let solved = handle.join().unwrap_or_else(|_| Solved {
                valid: false,
                cost: f64::NAN,
                tf_s: f64::NAN,
                miss_m: f64::NAN,
                points: Vec::new(),
                wall_ms: 0.0,
                failure: Some("the solver thread panicked".into()),
            });
            seg_pub.send_with(tick.stamp(), |p: &mut PlannedSegment| {
                p.request_id = a.request_id;
                p.segment = a.segment;
                p.valid = u32::from(solved.valid);
                p.n_points = solved.points.len() as u32;
                p.cost = solved.cost;
                p.tf_s = solved.tf_s;
                p.miss_m = solved.miss_m;
                // Wall time never enters a lockstep record (it would differ run to run).
                p.solve_wall_ms = if realtime { solved.wall_ms } else { 0.0 };
                p.points[..solved.points.len()].copy_from_slice(&solved.points);
            })?;
            if solved.valid {
                paths.insert(
                    a.segment,
                    solved
                        .points
                        .iter()
                        .map(|q| (q.north_m, q.east_m))
                        .collect(),
                );
            }
            log.push(json!({
                "segment": a.segment, "reason": if a.reason == 0 { "operator" } else { "world change" },
                "request_id": a.request_id, "request_tick": a.request_tick, "publish_tick": tick.k,
                "valid": solved.valid, "cost": solved.cost, "tf_s": solved.tf_s, "miss_m": solved.miss_m,
                "solve_wall_ms": solved.wall_ms, "points": solved.points.len(), "failure": solved.failure,
            }));
        }
        ctx.jitter.delay();
        ctx.beat.tick(&tick, ticker.deadline_misses())?;
        ticker.done()?;
    }
    ctx.report(
        &json!({
            "replans": log,
            "replans_refused": refused_replans,
            "first_refused_replan": first_refused_replan,
            "deadline_misses": ticker.deadline_misses(),
        }),
        &[&cmds, &events, &states, &maps],
    )
}
