//! World database messages: change events, edit requests and altitude maps (`gengrid`).

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// Most nodes of one [`AltitudeMap`] (128 × 128).
pub const MAX_MAP_NODES: usize = 128 * 128;

/// An obstacle or threat: a Gaussian hill `height · exp(−r²/b)` that may move.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.Obstacle.v1")]
pub struct Obstacle {
    /// Centre north, m.
    pub north_m: f64,
    /// Centre east, m.
    pub east_m: f64,
    /// Peak height, m.
    pub height_m: f64,
    /// Shape parameter b of exp(−r²/b), m².
    pub b_m2: f64,
    /// Velocity north, m/s.
    pub vn_mps: f64,
    /// Velocity east, m/s.
    pub ve_mps: f64,
    /// Obstacle id (unique in a world).
    pub id: u32,
    /// 1 if it is a threat (exposure cost) rather than terrain.
    pub threat: u32,
}

wire_enum! {
    /// What a [`WorldEvent`] does.
    pub enum WorldEventKind {
        /// Obstacle added (at load time).
        Add = 1,
        /// Obstacle removed.
        Remove = 2,
        /// Obstacle popped up during the mission.
        Popup = 3,
        /// Obstacle moved.
        Move = 4,
    }
}

/// One change of the world database.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.WorldEvent.v1")]
pub struct WorldEvent {
    /// World revision after this change.
    pub revision: u64,
    /// [`WorldEventKind`] as `u32`.
    pub kind: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The obstacle as it is after the change.
    pub obstacle: Obstacle,
}

/// A request for an altitude map of a region (the report's `gengrid`).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.AltitudeMapRequest.v1")]
pub struct AltitudeMapRequest {
    /// Request id, echoed by the answer.
    pub request_id: u64,
    /// North of node row 0 (the southern edge), m.
    pub north0_m: f64,
    /// East of node column 0 (the western edge), m.
    pub east0_m: f64,
    /// Node spacing (north and east), m.
    pub spacing_m: f64,
    /// Rows (north), at most 128.
    pub rows: u32,
    /// Columns (east), at most 128.
    pub cols: u32,
}

/// Heights of the world (terrain and obstacles) on a regular grid, with central-difference
/// derivatives; row-major from the south-west node, rows northward.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.AltitudeMap.v1")]
pub struct AltitudeMap {
    /// Request this answers.
    pub request_id: u64,
    /// World revision the map was made from.
    pub revision: u64,
    /// North of node row 0, m.
    pub north0_m: f64,
    /// East of node column 0, m.
    pub east0_m: f64,
    /// Node spacing, m.
    pub spacing_m: f64,
    /// Rows used.
    pub rows: u32,
    /// Columns used.
    pub cols: u32,
    /// Height above mean sea level, m.
    #[serde(with = "BigArray")]
    pub height_m: [f64; MAX_MAP_NODES],
    /// ∂height/∂north (central differences; one-sided at the edges).
    #[serde(with = "BigArray")]
    pub d_north: [f64; MAX_MAP_NODES],
    /// ∂height/∂east.
    #[serde(with = "BigArray")]
    pub d_east: [f64; MAX_MAP_NODES],
}

impl Default for AltitudeMap {
    fn default() -> Self {
        bytemuck::Zeroable::zeroed()
    }
}

use super::Defect;
use super::check::{all_finite, finite_fields, known};

impl Obstacle {
    fn check_fields(&self) -> Result<(), Defect> {
        finite_fields!(self; north_m, east_m, height_m, b_m2, vn_mps, ve_mps);
        Ok(())
    }
}

impl WorldEvent {
    /// `kind` a [`WorldEventKind`], every float of the obstacle finite (its ranges are the
    /// world database's to judge).
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        known("kind", self.kind, WorldEventKind::from_u32(self.kind))?;
        self.obstacle
            .check_fields()
            .map_err(|d| d.inside("obstacle"))
    }
}

impl AltitudeMapRequest {
    /// Origin and spacing finite (the sizes a map may have are the world database's).
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        finite_fields!(self; north0_m, east0_m, spacing_m);
        Ok(())
    }
}

impl AltitudeMap {
    /// `rows × cols` at most [`MAX_MAP_NODES`]; origin, spacing and the used nodes'
    /// heights and derivatives finite.
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        let n = u64::from(self.rows) * u64::from(self.cols);
        if n > MAX_MAP_NODES as u64 {
            return Err(Defect::new(
                "rows × cols",
                format_args!("{} × {} = {n}", self.rows, self.cols),
                format_args!("more than the {MAX_MAP_NODES} nodes the message holds"),
            ));
        }
        finite_fields!(self; north0_m, east0_m, spacing_m);
        let n = n as usize;
        all_finite("height_m", &self.height_m[..n])?;
        all_finite("d_north", &self.d_north[..n])?;
        all_finite("d_east", &self.d_east[..n])
    }
}
