//! Operator commands from the ground station.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

wire_enum! {
    /// What a [`GcsCommand`] asks for.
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

impl GcsCommand {
    /// `kind` is a [`GcsCommandKind`] (`arg` depends on the scenario: its users check it).
    pub(crate) fn check_fields(&self) -> Result<(), super::Defect> {
        super::check::known("kind", self.kind, GcsCommandKind::from_u32(self.kind))
    }
}
