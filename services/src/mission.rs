//! Closed-loop scenarios (`rop run`): vehicle, terrain, world database, mission, planner
//! settings and the ground station's timed script, in metres and SI.
//!
//! A scenario is checked whole before any process starts: unknown keys, values out of
//! range, waypoints outside the terrain, malformed obstacles, a DEM or an aircraft file that
//! does not load: each is refused with the file, the line where toml places it, and the
//! problem. The format is documented in `config/README.md` ("Closed-loop scenarios").

use std::path::{Path, PathBuf};

use rop_planner::Num;
use rop_planner::grid::{AsciiGrid, GeoReference, GridOptions, GridTerrain};
use rop_planner::terrain::{Extent, Hill, Hills, Terrain, TerrainSample};
use serde::Deserialize;

use crate::msg::Obstacle;

/// The built-in default scenario: the report's flight demonstration.
pub const FLIGHT_DEMO: &str = include_str!("../../config/scenarios/flight_demo.toml");
/// The airframe the built-in scenario flies.
pub const PIONEER_GT: &str = include_str!("../../config/aircraft/pioneer_gt.toml");
/// Name by which the built-in scenario's aircraft file is resolved.
const BUILTIN_AIRCRAFT: &str = "../aircraft/pioneer_gt.toml";

/// Errors of loading a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// A file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed or a key is unknown or mistyped (the message has the line).
    #[error("scenario {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// toml's message, with line and column.
        message: String,
    },
    /// A value is refused.
    #[error("scenario {path}, line {line}: {what}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Line of the item (best effort: the line where its key first appears).
        line: usize,
        /// Which item.
        what: String,
        /// Why.
        problem: String,
    },
    /// The aircraft file is refused.
    #[error("aircraft file {path} (from scenario {scenario}): {message}")]
    Aircraft {
        /// The aircraft file.
        path: PathBuf,
        /// The scenario naming it.
        scenario: PathBuf,
        /// Why.
        message: String,
    },
    /// The DEM is refused.
    #[error("DEM {path} (from scenario {scenario}): {message}")]
    Dem {
        /// The DEM file.
        path: PathBuf,
        /// The scenario naming it.
        scenario: PathBuf,
        /// Why.
        message: String,
    },
}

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

/// A parsed ground-station command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// Plan segment N.
    Replan(u32),
    /// Hand the latest plans to the interpolator.
    TrajUpload,
    /// Fly the uploaded plans.
    TrajGo,
    /// Pop up an obstacle.
    Popup(Obstacle),
    /// Remove an obstacle.
    Remove(u32),
    /// Move an obstacle.
    Move(u32, f64, f64),
    /// End the run.
    Shutdown,
}

/// Parses one console command (the same words interactively and in a script).
pub fn parse_command(line: &str) -> Result<Command, String> {
    let w: Vec<&str> = line.split_whitespace().collect();
    let num = |i: usize, what: &str| -> Result<f64, String> {
        let s = w
            .get(i)
            .ok_or_else(|| format!("{}: missing {what}", w[0]))?;
        let v: f64 = s
            .parse()
            .map_err(|_| format!("{}: {what} {s:?} is not a number", w[0]))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!("{}: {what} must be finite", w[0]))
        }
    };
    let id = |i: usize| -> Result<u32, String> {
        let s = w.get(i).ok_or_else(|| format!("{}: missing id", w[0]))?;
        s.parse()
            .map_err(|_| format!("{}: id {s:?} is not a whole number", w[0]))
    };
    let arity = |n: usize| -> Result<(), String> {
        if w.len() == n {
            Ok(())
        } else {
            Err(format!(
                "{} takes {} argument(s), got {}",
                w[0],
                n - 1,
                w.len() - 1
            ))
        }
    };
    match w.first().copied() {
        None => Err("empty command".into()),
        Some("replan") => {
            arity(2)?;
            let n = id(1)?;
            if n == 0 {
                return Err("replan: segments are numbered from 1".into());
            }
            Ok(Command::Replan(n))
        }
        Some("trajUpload") => arity(1).map(|_| Command::TrajUpload),
        Some("trajGo") => arity(1).map(|_| Command::TrajGo),
        Some("shutdown") => arity(1).map(|_| Command::Shutdown),
        Some("popup") => {
            arity(6)?;
            let o = Obstacle {
                id: id(1)?,
                north_m: num(2, "north_m")?,
                east_m: num(3, "east_m")?,
                height_m: num(4, "height_m")?,
                b_m2: num(5, "b_m2")?,
                ..Default::default()
            };
            check_obstacle(&o)?;
            Ok(Command::Popup(o))
        }
        Some("remove") => {
            arity(2)?;
            Ok(Command::Remove(id(1)?))
        }
        Some("move") => {
            arity(4)?;
            Ok(Command::Move(id(1)?, num(2, "north_m")?, num(3, "east_m")?))
        }
        Some(other) => Err(format!(
            "unknown command {other:?} (replan N, trajUpload, trajGo, popup ID N E HEIGHT B, remove ID, move ID N E, shutdown)"
        )),
    }
}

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

/// A loaded, checked scenario.
pub struct Scenario {
    /// As written.
    pub file: ScenarioFile,
    /// Where it was read from.
    pub path: PathBuf,
    /// The aircraft file's text.
    pub aircraft_text: String,
    /// The aircraft, parsed.
    pub aircraft: rop_sitl::params::AircraftParams,
    /// The terrain.
    pub terrain: BaseTerrain,
    /// The timed commands, parsed, in time order.
    pub script: Vec<(f64, Command)>,
    /// The aircraft trimmed in level flight at the start (airspeed, heading, terrain height
    /// under the start plus `start_agl_m`): the plant starts there and the autopilot from
    /// its surfaces. A start the aircraft cannot trim at is refused at load.
    pub start_trim: rop_sitl::trim::Trim,
}

/// Where something sits in the text, for messages: the line of the `n`-th occurrence of
/// `[[table]]`, or of `key`.
fn line_of_nth(text: &str, needle: &str, n: usize) -> usize {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with(needle))
        .nth(n)
        .map(|(i, _)| i + 1)
        .unwrap_or(0)
}

/// A float of a TOML text that is not finite: `nan`, `inf` (TOML has both) or a literal
/// too large for f64.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NonFinite {
    /// 1-based line of the value.
    pub line: usize,
    /// Dotted path of its key (`[[array]]` entries and array items by index).
    pub key: String,
    /// The value as written.
    pub text: String,
}

/// Finds the first float of a TOML text that is not finite. Scenario and planning files
/// are refused on one: no quantity of theirs is meaningful as NaN or infinity, and a NaN
/// would pass every range check written as `!(x > a)`. A text that does not parse yields
/// `None` (the typed parse reports it with its line).
#[must_use]
pub fn first_non_finite(text: &str) -> Option<NonFinite> {
    use toml::de::{DeTable, DeValue};
    fn walk(v: &toml::Spanned<DeValue<'_>>, key: &str, text: &str) -> Option<NonFinite> {
        match v.get_ref() {
            DeValue::Float(f) => {
                let raw = f.as_str();
                let finite = raw
                    .replace('_', "")
                    .parse::<f64>()
                    .is_ok_and(f64::is_finite);
                (!finite).then(|| NonFinite {
                    line: text.as_bytes()[..v.span().start.min(text.len())]
                        .iter()
                        .filter(|&&b| b == b'\n')
                        .count()
                        + 1,
                    key: key.to_owned(),
                    text: raw.to_owned(),
                })
            }
            DeValue::Array(a) => a
                .iter()
                .enumerate()
                .find_map(|(i, x)| walk(x, &format!("{key}[{i}]"), text)),
            DeValue::Table(t) => table(t, key, text),
            _ => None,
        }
    }
    fn table(t: &DeTable<'_>, key: &str, text: &str) -> Option<NonFinite> {
        t.iter().find_map(|(k, v)| {
            let k = if key.is_empty() {
                k.get_ref().to_string()
            } else {
                format!("{key}.{}", k.get_ref())
            };
            walk(v, &k, text)
        })
    }
    let doc = DeTable::parse(text).ok()?;
    table(doc.get_ref(), "", text)
}

impl Scenario {
    /// Reads and checks a scenario file (and its aircraft and DEM).
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_text(path, &text, None)
    }

    /// The built-in default scenario (the flight demonstration), independent of the
    /// working directory.
    pub fn builtin() -> Result<Self, ScenarioError> {
        Self::from_text(
            Path::new("builtin:flight_demo.toml"),
            FLIGHT_DEMO,
            Some(PIONEER_GT),
        )
    }

    /// Checks scenario text read from `path`; `aircraft` overrides reading the aircraft file.
    pub fn from_text(
        path: &Path,
        text: &str,
        aircraft: Option<&str>,
    ) -> Result<Self, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        if let Some(n) = first_non_finite(text) {
            return Err(ScenarioError::Invalid {
                path: path.to_owned(),
                line: n.line,
                what: n.key,
                problem: format!("{} is not a finite number", n.text),
            });
        }
        let base = path.parent().unwrap_or_else(|| Path::new("."));
        let invalid = |line: usize, what: &str, problem: String| ScenarioError::Invalid {
            path: path.to_owned(),
            line,
            what: what.to_owned(),
            problem,
        };
        // Aircraft.
        let aircraft_path = base.join(&file.vehicle.aircraft);
        let aircraft_text = match aircraft {
            Some(t) if file.vehicle.aircraft == Path::new(BUILTIN_AIRCRAFT) => t.to_owned(),
            _ => std::fs::read_to_string(&aircraft_path).map_err(|e| ScenarioError::Aircraft {
                path: aircraft_path.clone(),
                scenario: path.to_owned(),
                message: e.to_string(),
            })?,
        };
        let aircraft_params = rop_sitl::params::AircraftParams::from_toml_str(&aircraft_text)
            .map_err(|e| ScenarioError::Aircraft {
                path: aircraft_path.clone(),
                scenario: path.to_owned(),
                message: e.to_string(),
            })?;
        // Vehicle.
        let v = &file.vehicle;
        let vline = line_of_nth(text, "[vehicle]", 0);
        if !(v.airspeed_mps > 5.0 && v.airspeed_mps < 200.0) {
            return Err(invalid(
                vline,
                "vehicle.airspeed_mps",
                format!("{} is outside 5..200 m/s", Num(v.airspeed_mps)),
            ));
        }
        // Every float of the text is finite here: `first_non_finite` refused it otherwise,
        // so the checks below are of ranges only.
        if v.start_agl_m <= 0.0 {
            return Err(invalid(
                vline,
                "vehicle.start_agl_m",
                "must be positive".into(),
            ));
        }
        if v.turbulence_w20_mps < 0.0 {
            return Err(invalid(
                vline,
                "vehicle.turbulence_w20_mps",
                "must be >= 0".into(),
            ));
        }
        // Terrain.
        let t = &file.terrain;
        let tline = line_of_nth(text, "[terrain", 0);
        let terrain = match &t.dem {
            Some(d) => {
                if !t.hills.is_empty() {
                    return Err(invalid(
                        tline,
                        "terrain",
                        "give either hills or a dem, not both".into(),
                    ));
                }
                let dem_path = base.join(&d.file);
                let dem_err = |message: String| ScenarioError::Dem {
                    path: dem_path.clone(),
                    scenario: path.to_owned(),
                    message,
                };
                let dem_text =
                    std::fs::read_to_string(&dem_path).map_err(|e| dem_err(e.to_string()))?;
                let grid = AsciiGrid::parse(&dem_text).map_err(|e| dem_err(e.to_string()))?;
                let opt = GridOptions {
                    smoothing_sigma_m: d.smoothing_sigma_m,
                    ..GridOptions::default()
                };
                let geo = GeoReference::Geographic {
                    origin_lat_deg: d.origin_lat_deg,
                    origin_lon_deg: d.origin_lon_deg,
                };
                BaseTerrain::Grid(
                    GridTerrain::new(&grid, geo, &opt).map_err(|e| dem_err(e.to_string()))?,
                )
            }
            None => {
                for (i, h) in t.hills.iter().enumerate() {
                    if h.b_m2 <= 0.0 {
                        return Err(invalid(
                            tline,
                            &format!("terrain.hills[{i}]"),
                            "b_m2 must be > 0".into(),
                        ));
                    }
                }
                if !(t.north_m[0] < t.north_m[1] && t.east_m[0] < t.east_m[1]) {
                    return Err(invalid(
                        tline,
                        "terrain bounds",
                        "north_m and east_m must be [min, max] with min < max".into(),
                    ));
                }
                BaseTerrain::Hills(
                    Hills {
                        base_height_m: t.base_height_m,
                        hills: t
                            .hills
                            .iter()
                            .map(|h| Hill {
                                north_m: h.north_m,
                                east_m: h.east_m,
                                height_m: h.height_m,
                                width_b_m2: h.b_m2,
                            })
                            .collect(),
                    },
                    Extent {
                        north_min_m: t.north_m[0],
                        north_max_m: t.north_m[1],
                        east_min_m: t.east_m[0],
                        east_max_m: t.east_m[1],
                    },
                )
            }
        };
        let ext = terrain.extent();
        if !ext.contains(v.start_north_m, v.start_east_m) {
            return Err(invalid(
                vline,
                "vehicle start",
                format!(
                    "({}, {}) m is outside the terrain",
                    Num(v.start_north_m),
                    Num(v.start_east_m)
                ),
            ));
        }
        // The start must be a state the aircraft can fly: trim it here, so that a start too
        // high (or an airframe too weak) is refused now, not by the plant after every
        // process has started.
        let ground = terrain.sample(v.start_north_m, v.start_east_m).f;
        let start_req = rop_sitl::trim::TrimRequest {
            airspeed_mps: v.airspeed_mps,
            altitude_m: ground + v.start_agl_m,
            climb_rate_mps: 0.0,
            heading_rad: v.start_heading_deg.to_radians(),
        };
        let start_trim = rop_sitl::trim::trim(
            &rop_sitl::dynamics::Model::new(aircraft_params.clone()),
            &start_req,
        )
        .map_err(|e| {
            invalid(
                vline,
                "vehicle start",
                format!(
                    "the aircraft cannot fly level at {} m/s at {} m above sea level \
                     ({} m over the terrain's {} m): {e}",
                    Num(v.airspeed_mps),
                    Num(start_req.altitude_m),
                    Num(v.start_agl_m),
                    Num(ground)
                ),
            )
        })?;
        // Planner.
        let p = &file.planner;
        let pline = line_of_nth(text, "[planner]", 0);
        if !(0.0..=1.0).contains(&p.k) {
            return Err(invalid(
                pline,
                "planner.k",
                format!("{} is outside [0, 1]", Num(p.k)),
            ));
        }
        if !(p.latency_s > 0.0 && p.latency_s < 60.0) {
            return Err(invalid(
                pline,
                "planner.latency_s",
                "must be in (0, 60) s".into(),
            ));
        }
        if !(p.map_spacing_m > 0.0 && p.map_margin_m >= 0.0 && p.core_clearance_m >= 0.0) {
            return Err(invalid(
                pline,
                "planner map settings",
                "spacing must be > 0, margin and clearance >= 0".into(),
            ));
        }
        // Waypoints.
        if file.waypoints.is_empty() {
            return Err(invalid(
                0,
                "waypoints",
                "a mission needs at least one waypoint".into(),
            ));
        }
        if file.waypoints.len() > crate::msg::plan::MAX_WAYPOINTS {
            return Err(invalid(
                0,
                "waypoints",
                format!("at most {} waypoints", crate::msg::plan::MAX_WAYPOINTS),
            ));
        }
        for (i, w) in file.waypoints.iter().enumerate() {
            let line = line_of_nth(text, "[[waypoints]]", i);
            if !ext.contains(w.north_m, w.east_m) {
                return Err(invalid(
                    line,
                    &format!("waypoint {i}"),
                    format!(
                        "({}, {}) m is outside the terrain",
                        Num(w.north_m),
                        Num(w.east_m)
                    ),
                ));
            }
            if w.agl_m <= 0.0 {
                return Err(invalid(
                    line,
                    &format!("waypoint {i}"),
                    "agl_m must be positive".into(),
                ));
            }
        }
        // Obstacles.
        let mut ids = std::collections::BTreeSet::new();
        for (i, o) in file.obstacles.iter().enumerate() {
            let line = line_of_nth(text, "[[obstacles]]", i);
            check_obstacle(&o.to_msg()).map_err(|e| invalid(line, &format!("obstacle {i}"), e))?;
            if !ids.insert(o.id) {
                return Err(invalid(
                    line,
                    &format!("obstacle {i}"),
                    format!("id {} is used twice", o.id),
                ));
            }
        }
        // Script.
        let mut script = Vec::new();
        for (i, e) in file.events.iter().enumerate() {
            let line = line_of_nth(text, "[[events]]", i);
            if e.t_s < 0.0 {
                return Err(invalid(
                    line,
                    &format!("event {i}"),
                    "t_s must be >= 0".into(),
                ));
            }
            let c =
                parse_command(&e.command).map_err(|m| invalid(line, &format!("event {i}"), m))?;
            match c {
                Command::Replan(n) if n as usize >= file.waypoints.len() => {
                    return Err(invalid(
                        line,
                        &format!("event {i}"),
                        format!(
                            "replan {n}: the mission has segments 0 to {}",
                            file.waypoints.len() - 1
                        ),
                    ));
                }
                Command::Popup(o) => {
                    if ids.contains(&o.id) {
                        return Err(invalid(
                            line,
                            &format!("event {i}"),
                            format!("popup: id {} already exists", o.id),
                        ));
                    }
                    ids.insert(o.id);
                }
                _ => {}
            }
            script.push((e.t_s, c));
        }
        script.sort_by(|a, b| a.0.total_cmp(&b.0));
        if file.run.duration_s <= 0.0 {
            return Err(invalid(
                line_of_nth(text, "[run]", 0),
                "run.duration_s",
                "must be positive".into(),
            ));
        }
        Ok(Self {
            file,
            path: path.to_owned(),
            aircraft_text,
            aircraft: aircraft_params,
            terrain,
            script,
            start_trim,
        })
    }

    /// Number of mission segments (segment n goes from waypoint n−1 to waypoint n; segment 0
    /// is the approach from the start to waypoint 0).
    pub fn segments(&self) -> usize {
        self.file.waypoints.len()
    }

    /// Start of segment `n` (the start position for segment 0), m.
    pub fn segment_start(&self, n: usize) -> (f64, f64) {
        if n == 0 {
            (
                self.file.vehicle.start_north_m,
                self.file.vehicle.start_east_m,
            )
        } else {
            let w = &self.file.waypoints[(n - 1).min(self.file.waypoints.len() - 1)];
            (w.north_m, w.east_m)
        }
    }

    /// End of segment `n`, m.
    pub fn segment_end(&self, n: usize) -> (f64, f64) {
        let w = &self.file.waypoints[n.min(self.file.waypoints.len() - 1)];
        (w.north_m, w.east_m)
    }

    /// Height above the terrain of segment `n`'s end waypoint, m.
    pub fn segment_agl(&self, n: usize) -> f64 {
        self.file.waypoints[n.min(self.file.waypoints.len() - 1)].agl_m
    }

    /// Lockstep tick length: the autopilot's period, ns.
    pub fn tick_ns(&self) -> u64 {
        (1e9 / self.aircraft.autopilot.rate_hz).round() as u64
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
    pub fn apply(&mut self, ev: &crate::msg::WorldEvent) {
        use crate::msg::WorldEventKind as K;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The flight demo with line `i` (1-based index `i + 1`) replaced by `line`.
    fn demo_with(i: usize, line: &str) -> String {
        let mut lines: Vec<&str> = FLIGHT_DEMO.lines().collect();
        lines[i] = line;
        lines.join("\n")
    }

    #[test]
    fn the_first_non_finite_float_is_found_with_its_line_and_key() {
        let found = |t: &str| first_non_finite(t).map(|n| (n.line, n.key, n.text));
        let text = "name = \"nan inf\"  # strings and comments: inf\n\
                    a = 1.5\n\
                    big = 1_000.25\n\
                    [t]\n\
                    x = [1.0, 2.0]\n\
                    [[w]]\n\
                    y = 3.0\n\
                    [[w]]\n\
                    y = -inf\n";
        assert_eq!(found(text), Some((9, "w[1].y".into(), "-inf".into())));
        assert_eq!(found(&text.replace("-inf", "-4.0")), None);
        assert_eq!(
            found("[t]\nx = [1.0, nan]\n"),
            Some((2, "t.x[1]".into(), "nan".into()))
        );
        assert_eq!(
            found("v = { p = +inf }\n"),
            Some((1, "v.p".into(), "+inf".into()))
        );
        assert_eq!(found("o = 1e999\n"), Some((1, "o".into(), "1e999".into())));
        assert_eq!(found("broken = [\n"), None, "the typed parse reports that");
    }

    /// `items` with item `j` replaced by `bad`, for each `j` from `from` on.
    fn each_replaced<'a>(
        items: &'a [&'a str],
        from: usize,
        bad: &'a str,
    ) -> impl Iterator<Item = Vec<&'a str>> + 'a {
        (from..items.len()).map(move |j| {
            let mut v = items.to_vec();
            v[j] = bad;
            v
        })
    }

    #[test]
    fn every_number_of_the_demo_made_non_finite_is_refused() {
        let check = |text: &str, what: &str| match Scenario::from_text(
            Path::new("demo.toml"),
            text,
            Some(PIONEER_GT),
        ) {
            Ok(_) => panic!("accepted: {what}"),
            Err(e) => assert!(e.to_string().contains("demo.toml"), "{what}: {e}"),
        };
        let mut tried = 0;
        for (i, l) in FLIGHT_DEMO.lines().enumerate() {
            let Some((key, value)) = l.split_once('=') else {
                continue;
            };
            let value = value.split('#').next().unwrap_or("").trim();
            for bad in ["nan", "inf", "-inf"] {
                if value.parse::<f64>().is_ok() && value.contains('.') {
                    // A float field (integers such as the seed or ids are typed).
                    check(
                        &demo_with(i, &format!("{key}= {bad}")),
                        &format!("{key}= {bad}"),
                    );
                    tried += 1;
                } else if let Some(items) =
                    value.strip_prefix('[').and_then(|v| v.strip_suffix(']'))
                {
                    let items: Vec<&str> = items.split(',').map(str::trim).collect();
                    for v in each_replaced(&items, 0, bad) {
                        let line = format!("{key}= [{}]", v.join(", "));
                        check(&demo_with(i, &line), &line);
                        tried += 1;
                    }
                } else if let Some(cmd) = value.strip_prefix("\"popup ") {
                    // The numbers of a scripted pop-up obstacle (after its id).
                    let words: Vec<&str> = cmd.trim_end_matches('"').split(' ').collect();
                    for w in each_replaced(&words, 1, bad) {
                        let line = format!("{key}= \"popup {}\"", w.join(" "));
                        check(&demo_with(i, &line), &line);
                        tried += 1;
                    }
                }
            }
        }
        // Every float of the demo: vehicle, terrain, planner, waypoints, obstacle, events.
        assert!(
            tried >= 3 * 25,
            "only {tried} cases: the demo's format changed"
        );
    }
}
