//! Lockstep clock messages: the master's ticks and the participants' acknowledgements.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Flag in [`ClockTick::flags`]: the run ends after this tick; participants leave.
pub const TICK_FLAG_STOP: u64 = 1;

/// One lockstep tick: simulated time advances to `time_ns` for everybody.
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
#[type_name("rop.ClockTick.v1")]
pub struct ClockTick {
    /// Tick number, from 0.
    pub tick: u64,
    /// Simulated time at the start of the tick, ns.
    pub time_ns: u64,
    /// Tick length, ns.
    pub dt_ns: u64,
    /// Bit set of participant slots still alive (bit i = slot i).
    pub live_mask: u64,
    /// `TICK_FLAG_*` bits.
    pub flags: u64,
}

wire_enum! {
    /// What a [`ClockAck`] says.
    pub enum AckKind {
        /// The participant is ready for tick 0.
        Join = 1,
        /// The participant finished `tick`.
        Done = 2,
        /// The participant leaves the run.
        Leave = 3,
        /// Like `Join`, for a participant that may lag: `tick` carries its lag bound L, the
        /// master runs at most L ticks ahead of its last `Done` and wakes it on the
        /// `rop/clock/wake` event every L/2 ticks instead of waiting for it every tick.
        JoinLagged = 4,
    }
}

/// A participant's answer to a tick.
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
#[type_name("rop.ClockAck.v1")]
pub struct ClockAck {
    /// Tick acknowledged (for `Join`, the first tick expected; for `JoinLagged`, the lag
    /// bound in ticks).
    pub tick: u64,
    /// Participant slot, 0..64.
    pub slot: u32,
    /// [`AckKind`] as `u32`.
    pub kind: u32,
}

impl ClockTick {
    /// Integers only: every value is a tick (the lockstep checks the protocol itself).
    pub(crate) fn check_fields(&self) -> Result<(), super::Defect> {
        Ok(())
    }
}

impl ClockAck {
    /// `kind` is an [`AckKind`].
    pub(crate) fn check_fields(&self) -> Result<(), super::Defect> {
        super::check::known("kind", self.kind, AckKind::from_u32(self.kind))
    }
}
