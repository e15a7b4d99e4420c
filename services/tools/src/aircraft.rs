//! Loading an aircraft file for the offline tools.

use std::path::Path;

use anyhow::Context;
use rop_sitl::params::AircraftParams;

/// Reads and validates an aircraft file; errors name the file and (from TOML) the line.
pub fn load_aircraft(path: &Path) -> anyhow::Result<AircraftParams> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read aircraft file {}", path.display()))?;
    AircraftParams::from_toml_str(&text)
        .with_context(|| format!("aircraft file {} refused", path.display()))
}
