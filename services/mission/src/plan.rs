//! Planning scenario files (TOML): the format documented in `config/README.md`, parsed
//! with `deny_unknown_fields`, in the scenario's own length unit, converted to SI here.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use rop_planner::grid::GridOptions;
use rop_planner::search::GaParams;
use rop_planner::terrain::Extent;
use rop_planner::{
    Airframe, CostParams, ExtendedSearch, Formulation, Hill, Hills, IntegrationParams, Model,
    SearchParams, Separation, Target, Terrain, Threat, Vehicle, Vortex, Wind,
};
use serde::Deserialize;

/// The length unit of a scenario: every `*_lu` field is in it, and so is the penalty g
/// in the cost.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum LengthUnit {
    /// Metres.
    M,
    /// International feet (0.3048 m).
    Ft,
}

impl LengthUnit {
    /// Metres per unit.
    #[must_use]
    pub fn metres(self) -> f64 {
        match self {
            LengthUnit::M => 1.0,
            LengthUnit::Ft => 0.3048,
        }
    }

    /// The unit's symbol.
    #[must_use]
    pub fn symbol(self) -> &'static str {
        match self {
            LengthUnit::M => "m",
            LengthUnit::Ft => "ft",
        }
    }
}

/// The equations of a scenario: the core's pseudo 3-D formulations or the 3-D ones.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanFormulation {
    /// Eq. 2.61–2.77.
    Simplified,
    /// Eq. 2.1–2.54.
    LocalTangentPlane,
    /// 3-D at constant speed (eq. 4.1–4.6).
    ThreeD,
    /// 3-D with the speed a state, thrust at its maximum (eq. 4.27).
    ThreeDVaryingSpeed,
}

impl PlanFormulation {
    /// The pseudo 3-D equations (the 3-D formulations use the LTP for their seed).
    #[must_use]
    pub fn pseudo(self) -> Formulation {
        match self {
            PlanFormulation::Simplified => Formulation::Simplified,
            _ => Formulation::LocalTangentPlane,
        }
    }
}

/// The 3-D formulations' settings.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ThreeDSpec {
    /// W of eq. 4.6, per lu² (C2 = W·(z − f − h_c)² in the scenario's unit; default 1e-3).
    pub altitude_weight_w_per_lu2: Option<f64>,
    /// Start altitude, lu (default: terrain + clearance).
    pub start_altitude_lu: Option<f64>,
}

/// The airframe of the varying-speed formulation (SI; defaults: the Pioneer of
/// `config/aircraft/pioneer_gt.toml`).
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AirframeSpec {
    /// Mass, kg.
    pub mass_kg: Option<f64>,
    /// Wing area, m².
    pub wing_area_m2: Option<f64>,
    /// C_D0.
    pub drag_0: Option<f64>,
    /// Induced drag factor k.
    pub drag_induced_k: Option<f64>,
    /// Thrust held constant, N (default the airframe's 250 N limit).
    pub max_thrust_n: Option<f64>,
    /// Use the level-flight trim thrust at the scenario's airspeed instead (the
    /// report's Table 5.1 behaviour: the aircraft slows down climbing).
    #[serde(default)]
    pub thrust_at_level_trim: bool,
    /// Air density, kg/m³.
    pub density_kgpm3: Option<f64>,
    /// Gravity, m/s².
    pub gravity_mps2: Option<f64>,
}

/// Another vehicle of a cooperative scenario.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VehicleSpec {
    /// Start.
    pub start: Point,
    /// Fixed target.
    pub target: Point,
    /// Airspeed, lu/s (default the scenario's).
    pub airspeed_lu_per_s: Option<Positive>,
    /// Waypoints in order.
    #[serde(default)]
    pub waypoints: Vec<Point>,
    /// Initial heading, deg (smooth-heading model; default free).
    pub initial_heading_deg: Option<f64>,
}

/// Separation between the vehicles.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SeparationSpec {
    /// Minimum distance, lu.
    pub min_distance_lu: f64,
    /// Weight K_s of the repulsion K_s·exp(−d²/b_s), penalty units (default 1).
    #[serde(default = "one")]
    pub weight: f64,
    /// b_s, lu² (default (2·min distance)²).
    pub width_b_lu2: Option<Positive>,
}

fn one() -> f64 {
    1.0
}

/// K in [0, 1], refused with the file's line when out of range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weight(pub f64);

impl<'de> Deserialize<'de> for Weight {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = f64::deserialize(d)?;
        if (0.0..=1.0).contains(&v) {
            Ok(Weight(v))
        } else {
            Err(serde::de::Error::custom(format!(
                "k must lie in [0, 1], got {v}"
            )))
        }
    }
}

/// A positive finite number, refused with the file's line otherwise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Positive(pub f64);

impl<'de> Deserialize<'de> for Positive {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = f64::deserialize(d)?;
        if v > 0.0 && v.is_finite() {
            Ok(Positive(v))
        } else {
            Err(serde::de::Error::custom(format!(
                "must be a positive number, got {v}"
            )))
        }
    }
}

/// A point of the local frame.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// North of the origin, lu.
    pub north_lu: f64,
    /// East of the origin, lu.
    pub east_lu: f64,
}

/// The target; a speed makes it move (eq. 2.10).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// Position at t = 0, lu north.
    pub north_lu: f64,
    /// Position at t = 0, lu east.
    pub east_lu: f64,
    /// Speed, lu/s (default 0: fixed).
    #[serde(default)]
    pub speed_lu_per_s: f64,
    /// Heading, deg from north toward east.
    #[serde(default)]
    pub heading_deg: f64,
}

/// One Gaussian hill A·exp(−r²/b).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HillSpec {
    /// Centre, lu north.
    pub north_lu: f64,
    /// Centre, lu east.
    pub east_lu: f64,
    /// Height A, lu.
    pub height_lu: f64,
    /// Width b, lu².
    pub width_b_lu2: Positive,
}

/// A DEM in ESRI ASCII grid form.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemSpec {
    /// The grid file, relative to the scenario file.
    pub file: PathBuf,
    /// Origin of the local frame, deg latitude (geographic grids).
    pub origin_lat_deg: f64,
    /// Origin of the local frame, deg longitude.
    pub origin_lon_deg: f64,
    /// Keep the part within these north bounds of the origin, lu.
    #[serde(default)]
    pub crop_north_lu: Option<[f64; 2]>,
    /// Keep the part within these east bounds, lu.
    #[serde(default)]
    pub crop_east_lu: Option<[f64; 2]>,
    /// Gaussian smoothing sigma, lu (default 0).
    #[serde(default)]
    pub smoothing_sigma_lu: f64,
    /// Unit of the grid's values (default m).
    #[serde(default = "default_metres")]
    pub value_unit: LengthUnit,
}

fn default_metres() -> LengthUnit {
    LengthUnit::M
}

/// The terrain: hills on a plane, or a DEM.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TerrainSpec {
    /// Height of the plane under the hills, lu.
    #[serde(default)]
    pub base_height_lu: f64,
    /// Gaussian hills (eq. 5.1).
    #[serde(default)]
    pub hills: Vec<HillSpec>,
    /// A DEM instead of hills.
    #[serde(default)]
    pub dem: Option<DemSpec>,
}

/// A moving threat (eq. 2.9).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ThreatSpec {
    /// Centre at t = 0, lu north.
    pub north_lu: f64,
    /// Centre at t = 0, lu east.
    pub east_lu: f64,
    /// Peak penalty, lu.
    pub height_lu: f64,
    /// Width b, lu².
    pub width_b_lu2: Positive,
    /// Speed, lu/s.
    #[serde(default)]
    pub speed_lu_per_s: f64,
    /// Heading, deg.
    #[serde(default)]
    pub heading_deg: f64,
}

/// A Gaussian vortex in the wind.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VortexSpec {
    /// Centre, lu north.
    pub north_lu: f64,
    /// Centre, lu east.
    pub east_lu: f64,
    /// Core radius, lu.
    pub core_radius_lu: Positive,
    /// Peak wind speed, lu/s (sign: sense of rotation).
    pub peak_speed_lu_per_s: f64,
}

/// Wind: uniform + constant gradient + vortices.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WindSpec {
    /// North component, lu/s.
    #[serde(default)]
    pub north_lu_per_s: f64,
    /// East component, lu/s.
    #[serde(default)]
    pub east_lu_per_s: f64,
    /// [[∂u/∂north, ∂u/∂east], [∂v/∂north, ∂v/∂east]], 1/s.
    #[serde(default)]
    pub gradient_per_s: [[f64; 2]; 2],
    /// Vortices.
    #[serde(default)]
    pub vortices: Vec<VortexSpec>,
}

/// Search settings; every field has the library's default.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SearchSpec {
    /// Lowest initial heading, deg relative to the bearing to the target.
    pub heading_offset_min_deg: Option<f64>,
    /// Highest initial heading, deg relative to the bearing.
    pub heading_offset_max_deg: Option<f64>,
    /// Coarse sweep points.
    pub sweep_points: Option<usize>,
    /// Bounds of H0 when searched.
    pub h0_bounds: Option<[f64; 2]>,
    /// Miss that counts as meeting the target, lu.
    pub miss_tolerance_lu: Option<Positive>,
    /// Tolerance on the Hamiltonian's terminal condition (relative).
    pub h_tolerance: Option<Positive>,
    /// GA seed.
    pub seed: Option<u64>,
    /// GA population.
    pub population: Option<usize>,
    /// GA members kept per generation.
    pub keep: Option<usize>,
    /// GA generations.
    pub generations: Option<usize>,
    /// GA generations without improvement before stopping.
    pub stall_generations: Option<usize>,
    /// GA members refined.
    pub refine_candidates: Option<usize>,
    /// Refinement iterations.
    pub refine_iterations: Option<usize>,
}

/// Integration settings.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IntegrationSpec {
    /// Step far from the target, s.
    pub dt_far_s: Option<Positive>,
    /// Step near the target, s.
    pub dt_near_s: Option<Positive>,
    /// Distance of the fine step, lu.
    pub near_distance_lu: Option<Positive>,
    /// Longest run, s.
    pub tf_max_s: Option<Positive>,
    /// Largest heading change per step, deg.
    pub max_heading_step_deg: Option<Positive>,
    /// Smallest step in tight turns, s.
    pub dt_min_s: Option<Positive>,
}

/// Output settings of `rop plan --out`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Resampling step of the CSV, s.
    #[serde(default = "default_dt")]
    pub resample_dt_s: Positive,
    /// Moving-average half window (samples) applied after resampling; 0 for none.
    #[serde(default)]
    pub smoothing_half_window: usize,
}

fn default_dt() -> Positive {
    Positive(0.1)
}

impl Default for OutputSpec {
    fn default() -> Self {
        OutputSpec {
            resample_dt_s: default_dt(),
            smoothing_half_window: 0,
        }
    }
}

/// A whole scenario file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// A short name.
    pub name: String,
    /// What it is for.
    #[serde(default)]
    pub description: String,
    /// Unit of every `*_lu` field and of the penalty in the cost.
    pub length_unit: LengthUnit,
    /// Equations of motion.
    pub formulation: PlanFormulation,
    /// Weight K: 0 minimum time, 1 minimum exposure.
    pub k: Weight,
    /// Airspeed, lu/s.
    pub airspeed_lu_per_s: Positive,
    /// Flight height above the terrain, lu (output altitude only).
    #[serde(default)]
    pub clearance_lu: f64,
    /// Start.
    pub start: Point,
    /// Target.
    pub target: TargetSpec,
    /// Terrain.
    #[serde(default)]
    pub terrain: TerrainSpec,
    /// Threats.
    #[serde(default)]
    pub threats: Vec<ThreatSpec>,
    /// Wind.
    #[serde(default)]
    pub wind: WindSpec,
    /// Search.
    #[serde(default)]
    pub search: SearchSpec,
    /// Integration.
    #[serde(default)]
    pub integration: IntegrationSpec,
    /// Output.
    #[serde(default)]
    pub output: OutputSpec,
    /// Waypoints of the (first) vehicle, in order (section 2.3; needs `turn_weight_w`).
    #[serde(default)]
    pub waypoints: Vec<Point>,
    /// W of eq. 2.86 (penalty units · s²/rad²): the heading becomes a state, its rate
    /// the control.
    pub turn_weight_w: Option<Positive>,
    /// Initial heading of the smooth-heading model, deg (default free).
    pub initial_heading_deg: Option<f64>,
    /// 3-D settings.
    #[serde(default)]
    pub three_d: ThreeDSpec,
    /// Airframe of the varying-speed formulation.
    #[serde(default)]
    pub airframe: AirframeSpec,
    /// More vehicles planned jointly with the first (cooperative planning).
    #[serde(default)]
    pub vehicles: Vec<VehicleSpec>,
    /// Separation between vehicles.
    pub separation: Option<SeparationSpec>,
}

impl Scenario {
    /// Whether the scenario needs the extended planner (3-D, waypoints, a smooth
    /// heading or several vehicles) rather than the core's `solve`.
    #[must_use]
    pub fn is_extended(&self) -> bool {
        matches!(
            self.formulation,
            PlanFormulation::ThreeD | PlanFormulation::ThreeDVaryingSpeed
        ) || !self.waypoints.is_empty()
            || self.turn_weight_w.is_some()
            || !self.vehicles.is_empty()
    }
}

/// The extended planner's inputs, SI.
pub struct ExtendedInputs {
    /// The vehicles, the first from the scenario's top level.
    pub vehicles: Vec<Vehicle>,
    /// Separation.
    pub separation: Separation,
    /// W of eq. 4.6 in penalty units.
    pub altitude_weight_w: f64,
    /// Search settings.
    pub search: ExtendedSearch,
}

/// A scenario with its terrain loaded and everything in SI.
pub struct Loaded {
    /// The scenario as written.
    pub scenario: Scenario,
    /// Terrain.
    pub terrain: Box<dyn Terrain>,
    /// Hills (for the plot), m.
    pub hills: Vec<Hill>,
    /// Threats, SI.
    pub threats: Vec<Threat>,
    /// Wind, SI.
    pub wind: Wind,
    /// Cost parameters.
    pub cost: CostParams,
    /// Start, m.
    pub start_m: (f64, f64),
    /// Target, SI.
    pub target: Target,
    /// Clearance, m.
    pub clearance_m: f64,
    /// Integration, SI.
    pub integration: IntegrationParams,
    /// Search, SI.
    pub search: SearchParams,
    /// The extended planner's inputs when [`Scenario::is_extended`].
    pub extended: Option<ExtendedInputs>,
}

impl Scenario {
    /// Parses scenario text; errors carry the line and column (toml's spans).
    ///
    /// # Errors
    /// The TOML or a value is invalid.
    pub fn parse(text: &str) -> Result<Scenario, toml::de::Error> {
        toml::from_str(text)
    }
}

/// Reads, parses and loads a scenario file (and its DEM).
///
/// # Errors
/// The file cannot be read, does not parse, or its DEM is refused; the message names
/// the file, the line and the problem.
pub fn load(path: &Path) -> anyhow::Result<Loaded> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading scenario {}", path.display()))?;
    load_text(path, &text)
}

/// Parses and loads the text of scenario file `path` (its DEM is read relative to it).
///
/// # Errors
/// As [`load`].
pub fn load_text(path: &Path, text: &str) -> anyhow::Result<Loaded> {
    let scenario =
        Scenario::parse(text).map_err(|e| anyhow::anyhow!("scenario {}: {e}", path.display()))?;
    if let Some(n) = crate::first_non_finite(text) {
        anyhow::bail!(
            "scenario {}, line {}: {}: {} is not a finite number",
            path.display(),
            n.line,
            n.key,
            n.text
        );
    }
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let dem = match &scenario.terrain.dem {
        Some(d) => {
            let p = base.join(&d.file);
            let t = crate::dem::read(&p)?;
            Some((p, t))
        }
        None => None,
    };
    resolve(
        scenario,
        dem.as_ref().map(|(p, t)| (p.as_path(), t.as_str())),
    )
}

/// Converts a parsed scenario into SI planner inputs; `dem` is the DEM's path and text.
///
/// # Errors
/// The DEM is refused or the scenario is inconsistent.
pub fn resolve(scenario: Scenario, dem: Option<(&Path, &str)>) -> anyhow::Result<Loaded> {
    let lu = scenario.length_unit.metres();
    let hills: Vec<Hill> = scenario
        .terrain
        .hills
        .iter()
        .map(|h| Hill {
            north_m: h.north_lu * lu,
            east_m: h.east_lu * lu,
            height_m: h.height_lu * lu,
            width_b_m2: h.width_b_lu2.0 * lu * lu,
        })
        .collect();
    let terrain: Box<dyn Terrain> = match (&scenario.terrain.dem, dem) {
        (Some(d), Some((path, text))) => {
            if !scenario.terrain.hills.is_empty() {
                anyhow::bail!("terrain: give either hills or a dem, not both");
            }
            let crop = match (d.crop_north_lu, d.crop_east_lu) {
                (None, None) => None,
                (n, e) => {
                    let n = n.unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
                    let e = e.unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
                    Some(Extent {
                        north_min_m: n[0] * lu,
                        north_max_m: n[1] * lu,
                        east_min_m: e[0] * lu,
                        east_max_m: e[1] * lu,
                    })
                }
            };
            let opt = GridOptions {
                crop,
                smoothing_sigma_m: d.smoothing_sigma_lu * lu,
                value_unit_m: d.value_unit.metres(),
            };
            Box::new(crate::dem::terrain(
                path,
                text,
                d.origin_lat_deg,
                d.origin_lon_deg,
                &opt,
            )?)
        }
        (Some(_), None) => anyhow::bail!("terrain.dem given but its text was not supplied"),
        _ => Box::new(Hills {
            base_height_m: scenario.terrain.base_height_lu * lu,
            hills: hills.clone(),
        }),
    };
    let threats = scenario
        .threats
        .iter()
        .map(|t| Threat {
            north_m: t.north_lu * lu,
            east_m: t.east_lu * lu,
            height_m: t.height_lu * lu,
            width_b_m2: t.width_b_lu2.0 * lu * lu,
            speed_mps: t.speed_lu_per_s * lu,
            heading_rad: t.heading_deg.to_radians(),
        })
        .collect();
    let w = &scenario.wind;
    let wind = Wind {
        north_mps: w.north_lu_per_s * lu,
        east_mps: w.east_lu_per_s * lu,
        gradient_per_s: w.gradient_per_s,
        vortices: w
            .vortices
            .iter()
            .map(|v| Vortex {
                north_m: v.north_lu * lu,
                east_m: v.east_lu * lu,
                core_radius_m: v.core_radius_lu.0 * lu,
                peak_speed_mps: v.peak_speed_lu_per_s * lu,
            })
            .collect(),
    };
    let cost = CostParams {
        k: scenario.k.0,
        airspeed_mps: scenario.airspeed_lu_per_s.0 * lu,
        penalty_per_m: 1.0 / lu,
    };
    let t = &scenario.target;
    let target = Target {
        north_m: t.north_lu * lu,
        east_m: t.east_lu * lu,
        speed_mps: t.speed_lu_per_s * lu,
        heading_rad: t.heading_deg.to_radians(),
    };
    let i = &scenario.integration;
    let d = IntegrationParams::default();
    let integration = IntegrationParams {
        dt_far_s: i.dt_far_s.map_or(d.dt_far_s, |p| p.0),
        dt_near_s: i.dt_near_s.map_or(d.dt_near_s, |p| p.0),
        near_distance_m: i.near_distance_lu.map(|p| p.0 * lu),
        tf_max_s: i.tf_max_s.map_or(d.tf_max_s, |p| p.0),
        max_heading_step_rad: i
            .max_heading_step_deg
            .map_or(d.max_heading_step_rad, |p| p.0.to_radians()),
        dt_min_s: i.dt_min_s.map_or(d.dt_min_s, |p| p.0),
    };
    let s = &scenario.search;
    let sd = SearchParams::default();
    let gd = GaParams::default();
    let search = SearchParams {
        heading_offset_min_rad: s
            .heading_offset_min_deg
            .map_or(sd.heading_offset_min_rad, f64::to_radians),
        heading_offset_max_rad: s
            .heading_offset_max_deg
            .map_or(sd.heading_offset_max_rad, f64::to_radians),
        sweep_points: s.sweep_points.unwrap_or(sd.sweep_points),
        h0_bounds: s.h0_bounds.map(|b| (b[0], b[1])),
        miss_tolerance_m: s
            .miss_tolerance_lu
            .map_or(sd.miss_tolerance_m, |p| p.0 * lu),
        h_tolerance: s.h_tolerance.map_or(sd.h_tolerance, |p| p.0),
        ga: GaParams {
            population: s.population.unwrap_or(gd.population),
            keep: s.keep.unwrap_or(gd.keep),
            digits: gd.digits,
            generations: s.generations.unwrap_or(gd.generations),
            stall_generations: s.stall_generations.unwrap_or(gd.stall_generations),
            seed: s.seed.unwrap_or(gd.seed),
        },
        refine_candidates: s.refine_candidates.unwrap_or(sd.refine_candidates),
        refine_iterations: s.refine_iterations.unwrap_or(sd.refine_iterations),
        ..sd
    };
    let extended = scenario
        .is_extended()
        .then(|| extended_inputs(&scenario, &search, &integration))
        .transpose()?;
    Ok(Loaded {
        extended,
        start_m: (scenario.start.north_lu * lu, scenario.start.east_lu * lu),
        clearance_m: scenario.clearance_lu * lu,
        scenario,
        terrain,
        hills,
        threats,
        wind,
        cost,
        target,
        integration,
        search,
    })
}

fn extended_inputs(
    sc: &Scenario,
    search: &SearchParams,
    _integration: &IntegrationParams,
) -> anyhow::Result<ExtendedInputs> {
    let lu = sc.length_unit.metres();
    let v0 = sc.airspeed_lu_per_s.0 * lu;
    let a = &sc.airframe;
    let d = Airframe::PIONEER_GT;
    let mut af = Airframe {
        mass_kg: a.mass_kg.unwrap_or(d.mass_kg),
        wing_area_m2: a.wing_area_m2.unwrap_or(d.wing_area_m2),
        drag_0: a.drag_0.unwrap_or(d.drag_0),
        drag_induced_k: a.drag_induced_k.unwrap_or(d.drag_induced_k),
        max_thrust_n: a.max_thrust_n.unwrap_or(d.max_thrust_n),
        density_kgpm3: a.density_kgpm3.unwrap_or(d.density_kgpm3),
        gravity_mps2: a.gravity_mps2.unwrap_or(d.gravity_mps2),
    };
    if a.thrust_at_level_trim {
        af.max_thrust_n = af.level_trim_thrust_n(v0);
    }
    let model = match sc.formulation {
        PlanFormulation::ThreeD => Model::ThreeD,
        PlanFormulation::ThreeDVaryingSpeed => Model::ThreeDVarying(af),
        _ => match sc.turn_weight_w {
            Some(w) => Model::SmoothTurn { turn_weight_w: w.0 },
            None if sc.waypoints.is_empty() => Model::Pseudo,
            None => anyhow::bail!("waypoints need turn_weight_w (the smooth-heading model)"),
        },
    };
    let pt = |p: &Point| (p.north_lu * lu, p.east_lu * lu);
    let first = Vehicle {
        model,
        airspeed_mps: v0,
        start_north_m: sc.start.north_lu * lu,
        start_east_m: sc.start.east_lu * lu,
        start_altitude_m: sc.three_d.start_altitude_lu.map(|z| z * lu),
        initial_heading_rad: sc.initial_heading_deg.map(f64::to_radians),
        waypoints: sc.waypoints.iter().map(pt).collect(),
        target_north_m: sc.target.north_lu * lu,
        target_east_m: sc.target.east_lu * lu,
    };
    if sc.target.speed_lu_per_s != 0.0 {
        anyhow::bail!("the extended planner needs a fixed target");
    }
    let mut vehicles = vec![first];
    for v in &sc.vehicles {
        if !v.waypoints.is_empty() && !matches!(model, Model::SmoothTurn { .. }) {
            anyhow::bail!("vehicle waypoints need turn_weight_w (the smooth-heading model)");
        }
        vehicles.push(Vehicle {
            model,
            airspeed_mps: v.airspeed_lu_per_s.map_or(v0, |p| p.0 * lu),
            start_north_m: v.start.north_lu * lu,
            start_east_m: v.start.east_lu * lu,
            start_altitude_m: None,
            initial_heading_rad: v.initial_heading_deg.map(f64::to_radians),
            waypoints: v.waypoints.iter().map(pt).collect(),
            target_north_m: v.target.north_lu * lu,
            target_east_m: v.target.east_lu * lu,
        });
    }
    let separation = sc.separation.map_or(Separation::default(), |s| {
        let dmin = s.min_distance_lu * lu;
        Separation {
            min_distance_m: dmin,
            weight: s.weight,
            width_b_m2: s
                .width_b_lu2
                .map_or((2.0 * dmin).powi(2).max(1e-9), |b| b.0 * lu * lu),
        }
    });
    let es = ExtendedSearch {
        heading_offset_min_rad: search.heading_offset_min_rad,
        heading_offset_max_rad: search.heading_offset_max_rad,
        miss_tolerance_m: search.miss_tolerance_m,
        ga: search.ga,
        refine_candidates: search.refine_candidates,
        refine_iterations: search.refine_iterations,
        ..ExtendedSearch::default()
    };
    Ok(ExtendedInputs {
        vehicles,
        separation,
        altitude_weight_w: sc.three_d.altitude_weight_w_per_lu2.unwrap_or(1e-3),
        search: es,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenarios_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/plans")
    }

    /// Every float of a moving-threat, a wind-over-DEM, a 3-D and a cooperative scenario
    /// made nan, inf or -inf in turn is refused with its line (a sweep over seven
    /// scenarios found 83 such values accepted before the check).
    #[test]
    fn a_non_finite_float_anywhere_is_refused_with_its_line() {
        let mut tried = 0;
        for name in [
            "moving_threat.toml",
            "dem_jacksboro_k05_wind.toml",
            "hill_k1_a30_3dv.toml",
            "coop_2_vehicles.toml",
        ] {
            let path = scenarios_dir().join(name);
            let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
            let lines: Vec<&str> = text.lines().collect();
            for (i, l) in lines.iter().enumerate() {
                let Some((key, value)) = l.split_once('=') else {
                    continue;
                };
                let value = value.split('#').next().unwrap_or("").trim();
                if l.trim_start().starts_with('#') || !value.contains('.') {
                    continue;
                }
                let bad_values: Vec<String> = if value.parse::<f64>().is_ok() {
                    vec!["nan".into(), "inf".into(), "-inf".into()]
                } else if value.starts_with('[') && !value.contains('"') && !value.contains('{') {
                    // the first element of a numeric array
                    let rest = value.split_once(',').map_or("]", |(_, r)| r);
                    vec![format!("[nan,{rest}"), format!("[-inf,{rest}")]
                } else {
                    continue;
                };
                for bad in bad_values {
                    let mut m = lines.clone();
                    let line = format!("{key}= {bad}");
                    m[i] = &line;
                    let e = load_text(&path, &m.join("\n"))
                        .err()
                        .unwrap_or_else(|| panic!("{name}: accepted {line}"));
                    let msg = format!("{e:#}");
                    assert!(msg.contains(&format!("line {}", i + 1)), "{name}: {msg}");
                    tried += 1;
                }
            }
        }
        assert!(
            tried >= 100,
            "only {tried} cases: the scenarios' format changed"
        );
    }

    /// Every file in config/scenarios/plans is a planning problem that parses and loads
    /// (with its DEM).
    #[test]
    fn every_shipped_scenario_loads() {
        let mut n = 0;
        for entry in std::fs::read_dir(scenarios_dir()).unwrap_or_else(|e| panic!("{e}")) {
            let path = entry.unwrap_or_else(|e| panic!("{e}")).path();
            let is_plan = std::fs::read_to_string(&path).is_ok_and(|t| {
                t.parse::<toml::Table>()
                    .is_ok_and(|v| v.contains_key("formulation"))
            });
            if path.extension().is_some_and(|x| x == "toml") {
                assert!(is_plan, "{} is not a planning problem", path.display());
                let l = load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
                assert_eq!(
                    l.scenario.name,
                    path.file_stem().and_then(|s| s.to_str()).unwrap_or("")
                );
                // the weight is the only key named k, written `k = …`
                let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
                let k_lines = text
                    .lines()
                    .filter(|l| l.trim_start().starts_with("k ="))
                    .count();
                assert_eq!(k_lines, 1, "{}", path.display());
                n += 1;
            }
        }
        assert!(n >= 12, "only {n} scenarios");
    }

    #[test]
    fn the_twelve_hill_cases_are_the_reports() {
        for k in [0, 1] {
            for a in [30, 40, 50] {
                for f in ["simplified", "ltp"] {
                    let path = scenarios_dir().join(format!("hill_k{k}_a{a}_{f}.toml"));
                    let l = load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
                    let s = &l.scenario;
                    assert_eq!(s.length_unit, LengthUnit::Ft);
                    assert_eq!(s.k.0, f64::from(k));
                    assert_eq!(s.airspeed_lu_per_s.0, 100.0);
                    assert_eq!((s.target.north_lu, s.target.east_lu), (700.0, 0.0));
                    assert_eq!(s.terrain.hills.len(), 1);
                    let h = s.terrain.hills[0];
                    assert_eq!(
                        (h.north_lu, h.east_lu, h.height_lu, h.width_b_lu2.0),
                        (350.0, 0.0, f64::from(a), 10_000.0)
                    );
                    let want = if f == "ltp" {
                        PlanFormulation::LocalTangentPlane
                    } else {
                        PlanFormulation::Simplified
                    };
                    assert_eq!(s.formulation, want);
                }
            }
        }
    }

    /// The 3-D and varying-speed single-hill files: the report's case, and the airframe
    /// numbers are those of config/aircraft/pioneer_gt.toml.
    #[test]
    fn the_3d_hill_cases_use_the_pioneer_airframe() {
        let ac: toml::Value = toml::from_str(
            &std::fs::read_to_string(scenarios_dir().join("../../aircraft/pioneer_gt.toml"))
                .unwrap_or_else(|e| panic!("{e}")),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let num = |t: &str, k: &str| ac[t][k].as_float().unwrap_or(f64::NAN);
        for k in [0, 1] {
            for a in [30, 40, 50] {
                for f in ["3d", "3dv"] {
                    let path = scenarios_dir().join(format!("hill_k{k}_a{a}_{f}.toml"));
                    let l = load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
                    let s = &l.scenario;
                    assert!(s.is_extended());
                    assert_eq!(s.terrain.hills[0].height_lu, f64::from(a));
                    let x = l
                        .extended
                        .as_ref()
                        .unwrap_or_else(|| panic!("not extended"));
                    match x.vehicles[0].model {
                        Model::ThreeD => assert_eq!(f, "3d"),
                        Model::ThreeDVarying(af) => {
                            assert_eq!(f, "3dv");
                            assert_eq!(af.mass_kg, num("mass", "mass_kg"));
                            assert_eq!(af.wing_area_m2, num("geometry", "wing_area_m2"));
                            assert_eq!(af.drag_0, num("aero", "drag_0"));
                            assert_eq!(af.drag_induced_k, num("aero", "drag_induced_k"));
                            assert_eq!(af.gravity_mps2, num("environment", "gravity_mps2"));
                            assert!(af.max_thrust_n < num("propulsion", "max_thrust_n"));
                            let trim = af.level_trim_thrust_n(30.48);
                            assert!((af.max_thrust_n - trim).abs() < 1e-9);
                        }
                        m => panic!("{m:?}"),
                    }
                }
            }
        }
        // the cooperative files: vehicles and a separation
        let l =
            load(&scenarios_dir().join("coop_4_vehicles.toml")).unwrap_or_else(|e| panic!("{e:#}"));
        let x = l.extended.unwrap_or_else(|| panic!("not extended"));
        assert_eq!(x.vehicles.len(), 4);
        assert!((x.separation.min_distance_m - 50.0).abs() < 1e-12);
    }

    /// Bad input is refused with the line and the problem.
    #[test]
    fn bad_scenarios_name_line_and_problem() {
        let good = std::fs::read_to_string(scenarios_dir().join("hill_k1_a30_simplified.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
        let line_of = |needle: &str| {
            good.lines()
                .position(|l| l.starts_with(needle))
                .map_or(0, |i| i + 1)
        };
        let cases = [
            (
                good.replace("k = 1.0", "k = 1.5"),
                line_of("k ="),
                "k must lie in [0, 1]",
            ),
            (
                good.replace("length_unit = \"ft\"", "length_unit = \"yd\""),
                line_of("length_unit"),
                "unknown variant",
            ),
            (
                good.replace("airspeed_lu_per_s = 100.0", "airspeed_lu_per_s = -3.0"),
                line_of("airspeed"),
                "positive",
            ),
            (
                good.replace("airspeed_lu_per_s = 100.0", "airspeed = 100.0"),
                line_of("airspeed"),
                "unknown field",
            ),
        ];
        for (text, line, what) in cases {
            let e = Scenario::parse(&text)
                .err()
                .unwrap_or_else(|| panic!("accepted: {what}"));
            let msg = e.to_string();
            assert!(
                msg.contains(&format!("line {line}")),
                "{msg} (wanted line {line})"
            );
            assert!(msg.contains(what), "{msg} (wanted {what})");
        }
    }
}
