//! Neural-network adaptive autopilot with pseudo-control hedging (Johnson, Calise, Kannan).

use serde::Deserialize;

use crate::params::ParamsError;

/// Autopilot gains and limits.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct AutopilotParams {}

impl AutopilotParams {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), ParamsError> {
        Ok(())
    }
}
