//! World database events: every change of the obstacle set is published as one of these.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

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

/// What a [`WorldEvent`] does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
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

impl WorldEventKind {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Add),
            2 => Some(Self::Remove),
            3 => Some(Self::Popup),
            4 => Some(Self::Move),
            _ => None,
        }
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
