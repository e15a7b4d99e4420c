//! A closed-loop scenario loaded and checked whole: aircraft, terrain, mission, script.

use std::path::{Path, PathBuf};

use rop_planner::Num;
use rop_planner::grid::GridOptions;
use rop_planner::terrain::{Extent, Hill, Hills};

use crate::command::{Command, parse_command};
use crate::schema::*;
use crate::toml_values::{first_non_finite, line_of_nth};
use crate::world::{BaseTerrain, check_obstacle};

/// The built-in default scenario: the report's flight demonstration.
pub const FLIGHT_DEMO: &str = include_str!("../../../config/scenarios/missions/flight_demo.toml");
/// The airframe the built-in scenario flies.
pub const PIONEER_GT: &str = include_str!("../../../config/aircraft/pioneer_gt.toml");
/// Name by which the built-in scenario's aircraft file is resolved.
const BUILTIN_AIRCRAFT: &str = "../../aircraft/pioneer_gt.toml";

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
        // Failsafes.
        if let Err(e) = file.failsafe.check() {
            return Err(invalid(
                line_of_nth(text, "[failsafe]", 0),
                &format!("failsafe.{}", e.field),
                e.why.to_owned(),
            ));
        }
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
                let opt = GridOptions {
                    smoothing_sigma_m: d.smoothing_sigma_m,
                    ..GridOptions::default()
                };
                BaseTerrain::Grid(
                    crate::dem::load(&dem_path, d.origin_lat_deg, d.origin_lon_deg, &opt)
                        .map_err(|e| dem_err(e.detail()))?,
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
        if file.waypoints.len() > rop_contracts::msg::plan::MAX_WAYPOINTS {
            return Err(invalid(
                0,
                "waypoints",
                format!(
                    "at most {} waypoints",
                    rop_contracts::msg::plan::MAX_WAYPOINTS
                ),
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

    /// Every file in config/scenarios/missions is a closed-loop mission that loads.
    #[test]
    fn every_shipped_mission_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/missions");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{e}")) {
            let path = entry.unwrap_or_else(|e| panic!("{e}")).path();
            if path.extension().is_some_and(|x| x == "toml") {
                Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 1, "no mission in {}", dir.display());
    }
}
