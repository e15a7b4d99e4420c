//! `rop wdb`: the world database (the report's `wdb.cpp` with `ropdb.inp`).
//!
//! It holds the terrain and the obstacles, loads the scenario's obstacles at start, takes
//! edit requests (add, remove, pop up, move) and publishes every change as a `WorldEvent`
//! with a new revision. It answers altitude queries for a region and spacing with a map of
//! the heights (terrain plus obstacles) and their central-difference derivatives (`gengrid`).

use serde_json::json;

use super::{Ctx, ProcArgs, inputs};
use rop_contracts::msg::world::MAX_MAP_NODES;
use rop_contracts::msg::{AltitudeMap, AltitudeMapRequest, WorldEvent, WorldEventKind};
use rop_contracts::names::{MAP, MAP_REQUESTS, WORLD_EDITS, WORLD_EVENTS};
use rop_mission::{World, check_obstacle};

/// Why an edit or a map request was refused.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum WdbError {
    /// Unknown edit kind.
    #[error("unknown edit kind {0}")]
    Kind(u32),
    /// Bad obstacle values.
    #[error("obstacle {id}: {why}")]
    Obstacle {
        /// Obstacle id.
        id: u32,
        /// Why.
        why: String,
    },
    /// Pop-up or add of an id that exists.
    #[error("obstacle {0} already exists")]
    Exists(u32),
    /// Remove or move of an id that does not exist.
    #[error("obstacle {0} does not exist")]
    Missing(u32),
    /// A map request that does not fit a map.
    #[error("map request {id}: {why}")]
    Map {
        /// Request id.
        id: u64,
        /// Why.
        why: String,
    },
}

/// Applies an edit to the world; returns the event to publish.
pub fn apply_edit(world: &mut World, edit: &WorldEvent) -> Result<WorldEvent, WdbError> {
    let kind = WorldEventKind::from_u32(edit.kind).ok_or(WdbError::Kind(edit.kind))?;
    let id = edit.obstacle.id;
    let exists = world.obstacles.contains_key(&id);
    let obstacle = match kind {
        WorldEventKind::Add | WorldEventKind::Popup => {
            check_obstacle(&edit.obstacle).map_err(|why| WdbError::Obstacle { id, why })?;
            if exists {
                return Err(WdbError::Exists(id));
            }
            edit.obstacle
        }
        WorldEventKind::Remove => *world.obstacles.get(&id).ok_or(WdbError::Missing(id))?,
        WorldEventKind::Move => {
            let mut o = *world.obstacles.get(&id).ok_or(WdbError::Missing(id))?;
            if !(edit.obstacle.north_m.is_finite() && edit.obstacle.east_m.is_finite()) {
                return Err(WdbError::Obstacle {
                    id,
                    why: "position must be finite".into(),
                });
            }
            o.north_m = edit.obstacle.north_m;
            o.east_m = edit.obstacle.east_m;
            o
        }
    };
    let ev = WorldEvent {
        revision: world.revision + 1,
        kind: kind as u32,
        reserved: 0,
        obstacle,
    };
    world.apply(&ev);
    Ok(ev)
}

/// Fills an altitude map for a request (the report's `gengrid`).
pub fn gengrid(
    world: &World,
    req: &AltitudeMapRequest,
    out: &mut AltitudeMap,
) -> Result<(), WdbError> {
    let (rows, cols) = (req.rows as usize, req.cols as usize);
    let bad = |why: &str| WdbError::Map {
        id: req.request_id,
        why: why.to_owned(),
    };
    if rows < 4 || cols < 4 || rows * cols > MAX_MAP_NODES || rows > 128 || cols > 128 {
        return Err(bad("rows and cols must be 4..128"));
    }
    if !(req.spacing_m > 0.0
        && req.spacing_m.is_finite()
        && req.north0_m.is_finite()
        && req.east0_m.is_finite())
    {
        return Err(bad("spacing must be positive and the origin finite"));
    }
    out.request_id = req.request_id;
    out.revision = world.revision;
    out.north0_m = req.north0_m;
    out.east0_m = req.east0_m;
    out.spacing_m = req.spacing_m;
    out.rows = req.rows;
    out.cols = req.cols;
    let h = req.spacing_m;
    for i in 0..rows {
        for j in 0..cols {
            let n = req.north0_m + i as f64 * h;
            let e = req.east0_m + j as f64 * h;
            out.height_m[i * cols + j] = world.sample(n, e).f;
        }
    }
    let f = |i: usize, j: usize| out.height_m[i * cols + j];
    let mut dn = vec![0.0; rows * cols];
    let mut de = vec![0.0; rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            let (i0, i1) = (i.saturating_sub(1), (i + 1).min(rows - 1));
            let (j0, j1) = (j.saturating_sub(1), (j + 1).min(cols - 1));
            dn[i * cols + j] = (f(i1, j) - f(i0, j)) / ((i1 - i0) as f64 * h);
            de[i * cols + j] = (f(i, j1) - f(i, j0)) / ((j1 - j0) as f64 * h);
        }
    }
    out.d_north[..rows * cols].copy_from_slice(&dn);
    out.d_east[..rows * cols].copy_from_slice(&de);
    Ok(())
}

/// Runs `rop wdb`.
pub fn run(args: ProcArgs) -> anyhow::Result<()> {
    let mut ctx = Ctx::new("wdb", args)?;
    let initial: Vec<_> = ctx
        .scenario
        .file
        .obstacles
        .iter()
        .map(|o| o.to_msg())
        .collect();
    let terrain = std::mem::replace(&mut ctx.scenario.terrain, rop_mission::BaseTerrain::none());
    let mut world = World::new(terrain);
    let mut edits = ctx.bus.subscriber(&WORLD_EDITS)?;
    let mut requests = ctx.bus.subscriber(&MAP_REQUESTS)?;
    let mut events = ctx.bus.publisher(&WORLD_EVENTS)?;
    let mut maps = ctx.bus.publisher(&MAP)?;
    let realtime = ctx.args.realtime;
    let mut ticker = ctx.ticker()?;
    let (mut es, mut rs) = (Vec::new(), Vec::new());
    let mut first = true;
    let (mut rejected, mut served) = (Vec::new(), 0u64);
    while let Some(tick) = ticker.next(&ctx.shutdown)? {
        if first {
            first = false;
            for o in &initial {
                let edit = WorldEvent {
                    kind: WorldEventKind::Add as u32,
                    obstacle: *o,
                    ..Default::default()
                };
                let ev = apply_edit(&mut world, &edit)?;
                events.send(tick.stamp(), &ev)?;
            }
        }
        inputs(&mut edits, &tick, realtime, &mut es)?;
        for (_, edit) in &es {
            match apply_edit(&mut world, edit) {
                Ok(ev) => events.send(tick.stamp(), &ev)?,
                Err(e) => {
                    tracing::warn!("world edit refused: {e}");
                    rejected.push(e.to_string());
                }
            }
        }
        inputs(&mut requests, &tick, realtime, &mut rs)?;
        for (_, req) in &rs {
            let mut result = Ok(());
            maps.send_with(tick.stamp(), |m| result = gengrid(&world, req, m))?;
            match result {
                Ok(()) => served += 1,
                Err(e) => {
                    tracing::warn!("{e}");
                    rejected.push(e.to_string());
                }
            }
        }
        ctx.jitter.delay();
        ctx.beat.tick(&tick, ticker.deadline_misses())?;
        ticker.done()?;
    }
    ctx.report(
        &json!({
            "revision": world.revision,
            "obstacles": world.obstacles.values().collect::<Vec<_>>(),
            "maps_served": served,
            "rejected": rejected,
            "deadline_misses": ticker.deadline_misses(),
        }),
        &[&edits, &requests],
    )
}
