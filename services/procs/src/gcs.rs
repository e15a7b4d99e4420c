//! `rop gcs`: the ground station. It issues the scenario's timed commands and, with
//! `--interactive`, the operator's typed on stdin, watches every service, writes the flight history
//! (`history.csv`), computes the mission metrics and a hash of everything it saw, and says
//! when the mission is complete. In real time it also watches the datalink
//! (`rop/health/link`, from `rop bridge`, one per peer): a link lost, back, or whose bridge
//! fell silent is logged, `status` shows each, and the report keeps their last states
//! ([`rop_bus::link::LinkBoard`]).

use std::io::{BufRead, Write};

use anyhow::Context as _;

use serde_json::json;
use sha2::{Digest, Sha256};

use super::{Ctx, ProcArgs, inputs};
use rop_bus::bus::Subscriber;
use rop_contracts::msg::{
    CommandSource, ExtMan0, ExtMan1, GcsCommand, GcsCommandKind, Header, Message, Obstacle,
    PlannedSegment, WorldEvent, WorldEventKind,
};
use rop_contracts::names::{
    ACTUATORS, EXTMAN0, EXTMAN1, GCS_COMMANDS, LINK_STATUS, PLANNED_SEGMENT, SENSORS, WORLD_EDITS,
    WORLD_EVENTS,
};
use rop_mission::{Command, core_radius_m, parse_command};

/// Arguments of `rop gcs`.
#[derive(Clone, Debug, clap::Args)]
pub struct GcsArgs {
    /// Common process arguments.
    #[command(flatten)]
    pub proc: ProcArgs,
    /// Also read commands typed on stdin (`help` lists them).
    #[arg(long)]
    pub interactive: bool,
}

/// Plans kept for the report (the last ones; every plan counts for validity).
const MAX_PLANS: usize = 256;
/// States kept waiting for their command (100 s at the plant's 10 ms).
const MAX_FLOWN: usize = 10_000;

const HELP: &str = "commands: replan N | trajUpload | trajGo | popup ID NORTH_M EAST_M HEIGHT_M B_M2 | remove ID | move ID NORTH_M EAST_M | status | shutdown | help";

/// Cross-track distance of a flown point from the commanded path (the line through the
/// commanded point along the commanded horizontal velocity), m.
pub fn cross_track(flown: &ExtMan0, cmd: &ExtMan1) -> Option<f64> {
    let (vn, ve) = (cmd.vel_ned_mps[0], cmd.vel_ned_mps[1]);
    let v = vn.hypot(ve);
    if v < 1.0 || cmd.source == CommandSource::Hold as u32 {
        return None;
    }
    let (dn, de) = (
        flown.pos_ned_m[0] - cmd.pos_ned_m[0],
        flown.pos_ned_m[1] - cmd.pos_ned_m[1],
    );
    Some((dn * ve - de * vn).abs() / v)
}

struct Hash(Sha256, u64);
impl Hash {
    fn add<T: Message>(&mut self, topic: &str, items: &[(Header, T)]) {
        for (h, v) in items {
            self.0.update(topic.as_bytes());
            self.0.update(bytemuck::bytes_of(h));
            self.0.update(bytemuck::bytes_of(v));
            self.1 += 1;
        }
    }
}

fn take<T: Message>(
    sub: &mut Subscriber<T>,
    tick: &rop_bus::runtime::Tick,
    realtime: bool,
    out: &mut Vec<(Header, T)>,
    hash: &mut Hash,
) -> anyhow::Result<()> {
    inputs(sub, tick, realtime, out)?;
    hash.add(sub.topic(), out);
    Ok(())
}

/// Runs `rop gcs`.
pub fn run(args: GcsArgs) -> anyhow::Result<()> {
    let mut ctx = Ctx::new("gcs", args.proc)?;
    let mut cmd_pub = ctx.bus.publisher(&GCS_COMMANDS)?;
    let mut edit_pub = ctx.bus.publisher(&WORLD_EDITS)?;
    let mut s_e0 = ctx.bus.subscriber(&EXTMAN0)?;
    let mut s_e1 = ctx.bus.subscriber(&EXTMAN1)?;
    let mut s_seg = ctx.bus.subscriber(&PLANNED_SEGMENT)?;
    let mut s_ev = ctx.bus.subscriber(&WORLD_EVENTS)?;
    let mut s_cmd = ctx.bus.subscriber(&GCS_COMMANDS)?;
    let mut s_edit = ctx.bus.subscriber(&WORLD_EDITS)?;
    let mut s_sens = ctx.bus.subscriber(&SENSORS)?;
    let mut s_act = ctx.bus.subscriber(&ACTUATORS)?;
    let realtime = ctx.args.realtime;
    // The datalink's state exists in real time only (a bridge publishes none in lockstep).
    let mut s_link = if realtime {
        Some(ctx.bus.subscriber(&LINK_STATUS)?)
    } else {
        None
    };
    let mut links = rop_bus::link::LinkBoard::default();
    let sc = &ctx.scenario;
    let n_segments = sc.segments() as u32;
    let last_wp = sc.segment_end(sc.segments() - 1);
    let mut script = sc.script.clone().into_iter().peekable();
    let typed = if args.interactive {
        let (tx, rx) = std::sync::mpsc::channel::<String>();
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        eprintln!("{HELP}");
        Some(rx)
    } else {
        None
    };
    let mut ticker = ctx.ticker()?;
    let mut hash = Hash(Sha256::new(), 0);
    let mut obstacles: std::collections::BTreeMap<u32, Obstacle> = Default::default();
    let mut seen_obstacles: std::collections::BTreeMap<u32, Obstacle> = Default::default();
    // The last MAX_PLANS plans for the report; every plan's validity, by request id.
    let mut plans: std::collections::VecDeque<PlannedSegment> = Default::default();
    let mut plan_valid: std::collections::BTreeMap<u64, bool> = Default::default();
    let mut plans_dropped = 0u64;
    // States waiting for the command of the same time (bounded: a state whose command
    // never comes is dropped, and counted, once MAX_FLOWN wait).
    let mut flown: std::collections::VecDeque<ExtMan0> = Default::default();
    let mut unmatched_states = 0u64;
    // history.csv is written as the flight goes (nothing of it is kept in memory).
    let mut history = match &ctx.args.out {
        Some(dir) => {
            std::fs::create_dir_all(dir)?;
            let path = dir.join("history.csv");
            let f = std::fs::File::create(&path)
                .with_context(|| format!("creating {}", path.display()))?;
            let mut w = std::io::BufWriter::new(f);
            w.write_all(
                b"t_s,maneuver,source,cmd_north_m,cmd_east_m,cmd_alt_m,cmd_heading_deg,north_m,east_m,alt_m,heading_deg,airspeed_mps,cross_track_m\n",
            )?;
            Some((w, path))
        }
        None => None,
    };
    let (mut xt_sum2, mut xt_n, mut xt_max) = (0.0f64, 0u64, 0.0f64);
    let mut min_margin = f64::INFINITY;
    let mut final_miss = f64::INFINITY;
    let mut followed: std::collections::BTreeSet<u64> = Default::default();
    let mut completed = false;
    let mut next_id = 1u64;
    let (mut e0, mut e1, mut segs, mut evs, mut cs, mut eds, mut sens, mut acts) = (
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
    );
    let mut issued = Vec::new();
    let mut last_state: Option<ExtMan0> = None;
    while let Some(tick) = ticker.next(&ctx.shutdown)? {
        take(&mut s_sens, &tick, realtime, &mut sens, &mut hash)?;
        take(&mut s_act, &tick, realtime, &mut acts, &mut hash)?;
        take(&mut s_cmd, &tick, realtime, &mut cs, &mut hash)?;
        take(&mut s_edit, &tick, realtime, &mut eds, &mut hash)?;
        take(&mut s_ev, &tick, realtime, &mut evs, &mut hash)?;
        for (_, ev) in &evs {
            match WorldEventKind::from_u32(ev.kind) {
                Some(WorldEventKind::Remove) => {
                    obstacles.remove(&ev.obstacle.id);
                }
                Some(_) => {
                    obstacles.insert(ev.obstacle.id, ev.obstacle);
                    seen_obstacles.insert(ev.obstacle.id, ev.obstacle);
                }
                None => {}
            }
        }
        take(&mut s_seg, &tick, realtime, &mut segs, &mut hash)?;
        for (_, p) in &segs {
            plan_valid.insert(p.request_id, p.valid == 1);
            if plans.len() == MAX_PLANS {
                plans.pop_front();
                plans_dropped += 1;
            }
            plans.push_back(*p);
        }
        take(&mut s_e0, &tick, realtime, &mut e0, &mut hash)?;
        for (_, s) in &e0 {
            if flown.len() == MAX_FLOWN {
                flown.pop_front();
                unmatched_states += 1;
            }
            flown.push_back(*s);
            last_state = Some(*s);
            let (n, e) = (s.pos_ned_m[0], s.pos_ned_m[1]);
            for o in obstacles.values() {
                min_margin = min_margin.min((n - o.north_m).hypot(e - o.east_m) - core_radius_m(o));
            }
            final_miss = final_miss.min((n - last_wp.0).hypot(e - last_wp.1));
        }
        take(&mut s_e1, &tick, realtime, &mut e1, &mut hash)?;
        for (_, c) in &e1 {
            while flown.front().is_some_and(|f| f.time_s < c.time_s) {
                flown.pop_front();
            }
            let Some(f) = flown.front().filter(|f| f.time_s == c.time_s) else {
                continue;
            };
            let xt = cross_track(f, c);
            if let Some(x) = xt {
                xt_sum2 += x * x;
                xt_n += 1;
                xt_max = xt_max.max(x);
            }
            if c.source == CommandSource::Planner as u32 {
                followed.insert(c.plan_id);
            }
            if let Some((w, path)) = &mut history {
                writeln!(
                    w,
                    "{:.3},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{}",
                    c.time_s,
                    c.maneuver,
                    c.source,
                    c.pos_ned_m[0],
                    c.pos_ned_m[1],
                    c.alt_m,
                    c.heading_rad.to_degrees(),
                    f.pos_ned_m[0],
                    f.pos_ned_m[1],
                    f.alt_m,
                    f.euler_rad[2].to_degrees(),
                    f.airspeed_mps,
                    xt.map(|x| format!("{x:.3}")).unwrap_or_default()
                )
                .with_context(|| format!("writing {}", path.display()))?;
            }
            if !completed && c.maneuver >= n_segments {
                completed = true;
                let m = GcsCommand {
                    id: next_id,
                    kind: GcsCommandKind::MissionComplete as u32,
                    arg: 0,
                };
                next_id += 1;
                cmd_pub.send(tick.stamp(), &m)?;
                issued.push(json!({"t_s": tick.time_s(), "command": "mission complete"}));
            }
        }
        if let Some(sub) = &mut s_link {
            let mut news = Vec::new();
            while let Some(r) = sub.receive()? {
                news.extend(links.update(*r.payload(), tick.time_ns));
            }
            news.extend(links.expire(tick.time_ns));
            for n in news {
                if n.is_bad() {
                    tracing::warn!("{n}");
                } else {
                    tracing::info!("{n}");
                }
            }
        }
        // Commands due now: the script's, then the operator's.
        let mut due: Vec<(String, Command)> = Vec::new();
        while let Some((t, _)) = script.peek() {
            if *t > tick.time_s() + 1e-9 {
                break;
            }
            if let Some((t, c)) = script.next() {
                due.push((format!("script t={t}"), c));
            }
        }
        if let Some(rx) = &typed {
            while let Ok(line) = rx.try_recv() {
                match line.trim() {
                    "" => {}
                    "help" => eprintln!("{HELP}"),
                    "status" => eprintln!(
                        "t={:.1}s segment={} plans={} obstacles={:?} pos={:?} datalink={}",
                        tick.time_s(),
                        last_state.map(|s| s.maneuver).unwrap_or(0),
                        plans.len(),
                        obstacles.keys().collect::<Vec<_>>(),
                        last_state.map(|s| s.pos_ned_m),
                        if realtime {
                            links.summary()
                        } else {
                            "none (lockstep)".into()
                        }
                    ),
                    l => match parse_command(l) {
                        Ok(c) => due.push(("operator".into(), c)),
                        Err(e) => eprintln!("error: {e}"),
                    },
                }
            }
        }
        for (who, c) in due {
            issued.push(json!({"t_s": tick.time_s(), "by": who, "command": format!("{c:?}")}));
            let gcs = |kind: GcsCommandKind, arg: u32| GcsCommand {
                id: 0,
                kind: kind as u32,
                arg,
            };
            let edit = |kind: WorldEventKind, o: Obstacle| WorldEvent {
                kind: kind as u32,
                obstacle: o,
                ..Default::default()
            };
            let (command, world_edit) = match c {
                Command::Replan(n) => (Some(gcs(GcsCommandKind::Replan, n)), None),
                Command::TrajUpload => (Some(gcs(GcsCommandKind::TrajUpload, 0)), None),
                Command::TrajGo => (Some(gcs(GcsCommandKind::TrajGo, 0)), None),
                Command::Shutdown => (Some(gcs(GcsCommandKind::Shutdown, 0)), None),
                Command::Popup(o) => (None, Some(edit(WorldEventKind::Popup, o))),
                Command::Remove(id) => (
                    None,
                    Some(edit(
                        WorldEventKind::Remove,
                        Obstacle {
                            id,
                            ..Default::default()
                        },
                    )),
                ),
                Command::Move(id, n, e) => (
                    None,
                    Some(edit(
                        WorldEventKind::Move,
                        Obstacle {
                            id,
                            north_m: n,
                            east_m: e,
                            ..Default::default()
                        },
                    )),
                ),
            };
            if let Some(mut m) = command {
                m.id = next_id;
                next_id += 1;
                cmd_pub.send(tick.stamp(), &m)?;
            }
            if let Some(ev) = world_edit {
                edit_pub.send(tick.stamp(), &ev)?;
            }
        }
        ctx.jitter.delay();
        ctx.beat.tick(&tick, ticker.deadline_misses())?;
        ticker.done()?;
    }
    let valid = plan_valid
        .iter()
        .filter(|(id, _)| followed.contains(id))
        .all(|(_, v)| *v);
    let digest: String = hash
        .0
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    if let Some((mut w, path)) = history {
        w.flush()
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let plans_json: Vec<_> = plans
        .iter()
        .map(|p| {
            json!({
                "request_id": p.request_id, "segment": p.segment, "valid": p.valid == 1, "cost": p.cost, "tf_s": p.tf_s,
                "miss_m": p.miss_m, "solve_wall_ms": p.solve_wall_ms, "followed": followed.contains(&p.request_id),
                "path": p.points().iter().map(|q| [q.north_m, q.east_m]).collect::<Vec<_>>(),
            })
        })
        .collect();
    ctx.report(
        &json!({
            "complete": completed,
            "valid": valid,
            "rms_cross_track_m": if xt_n > 0 { (xt_sum2 / xt_n as f64).sqrt() } else { f64::NAN },
            "max_cross_track_m": xt_max,
            "min_obstacle_margin_m": min_margin,
            "final_miss_m": final_miss,
            "messages_seen": hash.1,
            "history_sha256": digest,
            "deadline_misses": ticker.deadline_misses(),
            "commands": issued,
            "plans": plans_json,
            "plans_received": plans_dropped + plans.len() as u64,
            "plans_not_in_report": plans_dropped,
            "states_without_command": unmatched_states,
            "obstacles": seen_obstacles.values().collect::<Vec<_>>(),
            "links": links.to_json(),
        }),
        &[
            &s_e0, &s_e1, &s_seg, &s_ev, &s_cmd, &s_edit, &s_sens, &s_act,
        ],
    )
}
