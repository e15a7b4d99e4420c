//! rop-tools: the offline tools, which use the pure libraries and no bus.
//!
//! - [`plan`]: `rop plan`, a planning scenario solved, printed, written and plotted.
//! - [`trim`]: `rop trim`, the plant trimmed and its linear modes.
//! - [`sim`]: `rop sim`, the plant flown open loop from trim.
//! - [`aircraft`]: loading an aircraft file for them.

#![forbid(unsafe_code)]

pub mod aircraft;
pub mod plan;
pub mod sim;
pub mod trim;
