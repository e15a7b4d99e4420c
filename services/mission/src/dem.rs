//! The one DEM loader of both scenario kinds: an ESRI ASCII grid read from a file, parsed,
//! georeferenced, cropped and smoothed into the planner's gridded terrain.

use std::path::{Path, PathBuf};

use rop_planner::grid::{AsciiGrid, GeoReference, GridOptions, GridTerrain};

/// Why a DEM was refused.
#[derive(Debug, thiserror::Error)]
pub enum DemError {
    /// The file cannot be read.
    #[error("reading DEM {}: {source}", path.display())]
    Read {
        /// The DEM file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The grid is malformed, or cannot be made into terrain (the message names where).
    #[error("DEM {}: {message}", path.display())]
    Grid {
        /// The DEM file.
        path: PathBuf,
        /// The parser's or the terrain's message.
        message: String,
    },
}

impl DemError {
    /// What is wrong, without the path (for errors that name the file themselves).
    pub fn detail(&self) -> String {
        match self {
            Self::Read { source, .. } => source.to_string(),
            Self::Grid { message, .. } => message.clone(),
        }
    }
}

/// Reads a DEM file's text.
///
/// # Errors
/// [`DemError::Read`].
pub fn read(path: &Path) -> Result<String, DemError> {
    std::fs::read_to_string(path).map_err(|source| DemError::Read {
        path: path.to_owned(),
        source,
    })
}

/// Parses a DEM's text (read from `path`) into terrain with its origin at the given
/// latitude and longitude (geographic grids, first data row northernmost).
///
/// # Errors
/// [`DemError::Grid`]: the grid is malformed, or the crop, smoothing or units leave no
/// usable terrain.
pub fn terrain(
    path: &Path,
    text: &str,
    origin_lat_deg: f64,
    origin_lon_deg: f64,
    options: &GridOptions,
) -> Result<GridTerrain, DemError> {
    let err = |message: String| DemError::Grid {
        path: path.to_owned(),
        message,
    };
    let grid = AsciiGrid::parse(text).map_err(|e| err(e.to_string()))?;
    let geo = GeoReference::Geographic {
        origin_lat_deg,
        origin_lon_deg,
    };
    GridTerrain::new(&grid, geo, options).map_err(|e| err(e.to_string()))
}

/// [`read`] then [`terrain`].
///
/// # Errors
/// Either's.
pub fn load(
    path: &Path,
    origin_lat_deg: f64,
    origin_lon_deg: f64,
    options: &GridOptions,
) -> Result<GridTerrain, DemError> {
    terrain(path, &read(path)?, origin_lat_deg, origin_lon_deg, options)
}
