//! Operator commands from the ground station.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// What a [`GcsCommand`] asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum GcsCommandKind {
    /// `replan N`: plan segment `arg`.
    Replan = 1,
    /// `trajUpload`: hand the latest planned segment to the interpolator.
    TrajUpload = 2,
    /// `trajGo`: start flying the uploaded segment.
    TrajGo = 3,
    /// Stop the run.
    Shutdown = 4,
    /// The mission is complete (sent by the ground station when the last segment ends).
    MissionComplete = 5,
}

impl GcsCommandKind {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Replan),
            2 => Some(Self::TrajUpload),
            3 => Some(Self::TrajGo),
            4 => Some(Self::Shutdown),
            5 => Some(Self::MissionComplete),
            _ => None,
        }
    }
}

/// One operator command.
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
#[type_name("rop.GcsCommand.v1")]
pub struct GcsCommand {
    /// Command id, unique per run.
    pub id: u64,
    /// [`GcsCommandKind`] as `u32`.
    pub kind: u32,
    /// Argument (segment index for `Replan`).
    pub arg: u32,
}
