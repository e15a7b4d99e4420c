//! Heartbeats: every process says it is alive and how its loop keeps its deadlines.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::Name32;

/// A process's heartbeat.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(C)]
#[type_name("rop.Heartbeat.v1")]
pub struct Heartbeat {
    /// Process role name (`planner`, `sitl`, ...), zero padded.
    pub name: Name32,
    /// Heartbeat counter.
    pub counter: u64,
    /// Loop iterations (ticks) done.
    pub ticks: u64,
    /// Deadline misses counted so far (real-time mode).
    pub deadline_misses: u64,
    /// Operating system process id.
    pub pid: u32,
    /// 0 starting, 1 running, 2 stopping.
    pub state: u32,
}

impl Heartbeat {
    /// Integers and a name only: every value is meaningful.
    pub(crate) fn check_fields(&self) -> Result<(), super::Defect> {
        Ok(())
    }
}
