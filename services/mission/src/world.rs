//! The world as the processes see it: the scenario's terrain plus the world database's
//! obstacles, and the checks an obstacle must pass.

use rop_contracts::msg::Obstacle;
use rop_planner::grid::GridTerrain;
use rop_planner::terrain::{Extent, Hills, Terrain, TerrainSample};

/// Checks an obstacle's values.
pub fn check_obstacle(o: &Obstacle) -> Result<(), String> {
    if o.id == 0 {
        return Err("obstacle id must be > 0".into());
    }
    if !(o.north_m.is_finite() && o.east_m.is_finite()) {
        return Err("obstacle position must be finite".into());
    }
    if !(o.height_m > 0.0 && o.height_m.is_finite()) {
        return Err(format!(
            "obstacle height must be positive, got {}",
            o.height_m
        ));
    }
    if !(o.b_m2 > 0.0 && o.b_m2.is_finite()) {
        return Err(format!("obstacle width b must be positive, got {}", o.b_m2));
    }
    Ok(())
}

/// Radius of an obstacle's core: where it stands higher than half its height.
pub fn core_radius_m(o: &Obstacle) -> f64 {
    (o.b_m2 * std::f64::consts::LN_2).sqrt()
}

/// The terrain of a scenario (without obstacles).
pub enum BaseTerrain {
    /// A plane with hills.
    Hills(Hills, Extent),
    /// A DEM.
    Grid(GridTerrain),
}

impl BaseTerrain {
    /// A placeholder with no area (after the terrain was moved elsewhere).
    pub fn none() -> Self {
        Self::Hills(
            Hills::default(),
            Extent {
                north_min_m: 0.0,
                north_max_m: 0.0,
                east_min_m: 0.0,
                east_max_m: 0.0,
            },
        )
    }

    /// Height and derivatives.
    pub fn sample(&self, north_m: f64, east_m: f64) -> TerrainSample {
        match self {
            Self::Hills(h, _) => h.sample(north_m, east_m),
            Self::Grid(g) => g.sample(north_m, east_m),
        }
    }

    /// Where the terrain is defined.
    pub fn extent(&self) -> Extent {
        match self {
            Self::Hills(_, e) => *e,
            Self::Grid(g) => Terrain::extent(g).unwrap_or(Extent {
                north_min_m: f64::NEG_INFINITY,
                north_max_m: f64::INFINITY,
                east_min_m: f64::NEG_INFINITY,
                east_max_m: f64::INFINITY,
            }),
        }
    }
}

/// The world as the processes see it: the scenario's terrain plus the obstacles of the
/// world database, kept current from its events.
pub struct World {
    /// Terrain without obstacles.
    pub base: BaseTerrain,
    /// Obstacles by id.
    pub obstacles: std::collections::BTreeMap<u32, Obstacle>,
    /// Revision of the last event applied.
    pub revision: u64,
}

impl World {
    /// The scenario's terrain with no obstacles yet.
    pub fn new(base: BaseTerrain) -> Self {
        Self {
            base,
            obstacles: Default::default(),
            revision: 0,
        }
    }

    /// Height of terrain plus obstacles, with derivatives.
    pub fn sample(&self, north_m: f64, east_m: f64) -> TerrainSample {
        self.obstacles
            .values()
            .fold(self.base.sample(north_m, east_m), |acc, o| {
                acc.plus(rop_planner::terrain::gaussian(
                    north_m - o.north_m,
                    east_m - o.east_m,
                    o.height_m,
                    o.b_m2,
                ))
            })
    }

    /// Applies a world-database event (as published by `wdb`).
    pub fn apply(&mut self, ev: &rop_contracts::msg::WorldEvent) {
        use rop_contracts::msg::WorldEventKind as K;
        match K::from_u32(ev.kind) {
            Some(K::Add | K::Popup | K::Move) => {
                self.obstacles.insert(ev.obstacle.id, ev.obstacle);
            }
            Some(K::Remove) => {
                self.obstacles.remove(&ev.obstacle.id);
            }
            None => {}
        }
        self.revision = self.revision.max(ev.revision);
    }
}
