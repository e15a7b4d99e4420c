//! The closed-loop scenario file as written: its TOML schema, with defaults and units.

use std::path::PathBuf;

use rop_contracts::msg::Obstacle;
use serde::Deserialize;

/// The scenario file as written.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Name (used in reports).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// The vehicle.
    pub vehicle: VehicleSpec,
    /// The terrain under the obstacles.
    #[serde(default)]
    pub terrain: TerrainSpec,
    /// Planner settings.
    pub planner: PlannerSpec,
    /// Mission waypoints, in order (at least one).
    pub waypoints: Vec<WaypointSpec>,
    /// Obstacles in the world database at start (the report's `ropdb.inp`).
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// The ground station's script.
    #[serde(default)]
    pub events: Vec<EventSpec>,
    /// Run limits.
    #[serde(default)]
    pub run: RunSpec,
    /// What the autopilot flies when its inputs stop (every setting has a default).
    #[serde(default)]
    pub failsafe: rop_sitl::failsafe::FailsafeConfig,
}

/// The vehicle.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSpec {
    /// Aircraft TOML, relative to the scenario file.
    pub aircraft: PathBuf,
    /// Airspeed flown, m/s.
    pub airspeed_mps: f64,
    /// Start north, m.
    pub start_north_m: f64,
    /// Start east, m.
    pub start_east_m: f64,
    /// Start heading, deg from north toward east.
    pub start_heading_deg: f64,
    /// Start height above the terrain, m.
    pub start_agl_m: f64,
    /// Seed of the plant's turbulence and sensor noise.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Mean wind toward north, m/s.
    #[serde(default)]
    pub wind_north_mps: f64,
    /// Mean wind toward east, m/s.
    #[serde(default)]
    pub wind_east_mps: f64,
    /// Dryden turbulence wind speed at 20 ft, m/s (0: calm).
    #[serde(default)]
    pub turbulence_w20_mps: f64,
}

fn default_seed() -> u64 {
    1
}

/// One Gaussian hill of the terrain.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HillSpec {
    /// Centre north, m.
    pub north_m: f64,
    /// Centre east, m.
    pub east_m: f64,
    /// Height, m.
    pub height_m: f64,
    /// Width b of exp(−r²/b), m².
    pub b_m2: f64,
}

/// A DEM (ESRI ASCII grid, geographic).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemSpec {
    /// The grid file, relative to the scenario.
    pub file: PathBuf,
    /// Origin of the local frame, deg latitude.
    pub origin_lat_deg: f64,
    /// Origin, deg longitude.
    pub origin_lon_deg: f64,
    /// Gaussian smoothing sigma, m.
    #[serde(default)]
    pub smoothing_sigma_m: f64,
}

/// The terrain: a plane with hills in a rectangle, or a DEM.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainSpec {
    /// Height of the plane, m.
    #[serde(default)]
    pub base_height_m: f64,
    /// Hills on the plane.
    #[serde(default)]
    pub hills: Vec<HillSpec>,
    /// A DEM instead of the plane.
    #[serde(default)]
    pub dem: Option<DemSpec>,
    /// North bounds of the area (plane terrain), m.
    #[serde(default = "default_bounds")]
    pub north_m: [f64; 2],
    /// East bounds of the area (plane terrain), m.
    #[serde(default = "default_bounds")]
    pub east_m: [f64; 2],
}

fn default_bounds() -> [f64; 2] {
    [-5000.0, 5000.0]
}

impl Default for TerrainSpec {
    fn default() -> Self {
        Self {
            base_height_m: 0.0,
            hills: Vec::new(),
            dem: None,
            north_m: default_bounds(),
            east_m: default_bounds(),
        }
    }
}

/// Planner settings.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerSpec {
    /// Weight K between time (0) and exposure (1).
    pub k: f64,
    /// `simplified` or `local_tangent_plane`.
    #[serde(default = "default_formulation")]
    pub formulation: rop_planner::formulation::Formulation,
    /// Simulated latency of an answer, s: in lockstep a plan is published exactly this long
    /// after its request, however long the solve really took.
    #[serde(default = "default_latency")]
    pub latency_s: f64,
    /// Spacing of the altitude map the planner asks the world database for, m.
    #[serde(default = "default_spacing")]
    pub map_spacing_m: f64,
    /// Extra distance around a segment the map covers, m.
    #[serde(default = "default_margin")]
    pub map_margin_m: f64,
    /// Horizontal clearance from an obstacle's core below which a plan counts as crossing
    /// it (and is replanned when the obstacle appears), m.
    #[serde(default = "default_clearance")]
    pub core_clearance_m: f64,
}

fn default_formulation() -> rop_planner::formulation::Formulation {
    rop_planner::formulation::Formulation::Simplified
}
fn default_latency() -> f64 {
    1.0
}
fn default_spacing() -> f64 {
    20.0
}
fn default_margin() -> f64 {
    600.0
}
fn default_clearance() -> f64 {
    10.0
}

/// One waypoint.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointSpec {
    /// North, m.
    pub north_m: f64,
    /// East, m.
    pub east_m: f64,
    /// Height above the terrain, m.
    pub agl_m: f64,
}

/// One obstacle of the world database: a Gaussian hill `height·exp(−r²/b)`.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// Unique id (> 0).
    pub id: u32,
    /// Centre north, m.
    pub north_m: f64,
    /// Centre east, m.
    pub east_m: f64,
    /// Height, m (> 0).
    pub height_m: f64,
    /// Width b, m² (> 0).
    pub b_m2: f64,
}

impl ObstacleSpec {
    /// The bus form.
    pub fn to_msg(&self) -> Obstacle {
        Obstacle {
            north_m: self.north_m,
            east_m: self.east_m,
            height_m: self.height_m,
            b_m2: self.b_m2,
            id: self.id,
            ..Default::default()
        }
    }
}

/// One timed ground-station command.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventSpec {
    /// Simulated time, s.
    pub t_s: f64,
    /// A console command: `replan N`, `trajUpload`, `trajGo`, `popup ID N E HEIGHT B`,
    /// `remove ID`, `move ID N E`, `shutdown`.
    pub command: String,
}

/// Run limits.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// Longest simulated time, s (the run ends earlier when the mission completes).
    #[serde(default = "default_duration")]
    pub duration_s: f64,
}

fn default_duration() -> f64 {
    600.0
}

impl Default for RunSpec {
    fn default() -> Self {
        Self {
            duration_s: default_duration(),
        }
    }
}
