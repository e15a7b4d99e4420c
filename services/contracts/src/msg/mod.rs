//! The bus contracts: every message of rop as a plain, fixed-size, zero-copy type.
//!
//! Each message is `#[repr(C)]`, [`ZeroCopySend`] with an explicit versioned iceoryx2 type
//! name, and [`bytemuck::Pod`]: the `Pod` derive proves at compile time that a type has no
//! padding, so its bytes are fully defined. That is what makes logs byte-identical between
//! runs, lets the recorder hash samples, and lets the wire codec (`rop_bench::wire`) move them
//! without a serializer. `serde` is derived for JSON (echo, recording, summaries).
//!
//! One file per direction of flow:
//! - [`vehicle`]: plant, autopilot and interpolator (`ExtMan0`, `ExtMan1`, sensors, actuators)
//! - [`plan`]: planner and mission (`PlannedSegment`, `Mission`, `ReplanRequest`)
//! - [`world`]: world database events
//! - [`gcs`]: operator commands
//! - [`clock`]: lockstep ticks and acknowledgements
//! - [`health`](mod@health): heartbeats and the bridge's link status

/// Declares a `#[repr(u32)]` enum carried in a `u32` message field, with `from_u32`.
macro_rules! wire_enum {
    ($(#[$m:meta])* $vis:vis enum $name:ident { $($(#[$vm:meta])* $v:ident = $n:literal),* $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
        #[repr(u32)]
        $vis enum $name { $($(#[$vm])* $v = $n),* }

        impl $name {
            /// Decodes the wire value (`None` for a value no variant has).
            pub fn from_u32(v: u32) -> Option<Self> {
                match v {
                    $($n => Some(Self::$v),)*
                    _ => None,
                }
            }
        }
    };
}

pub mod check;
pub mod clock;
pub mod gcs;
pub mod health;
pub mod plan;
pub mod vehicle;
pub mod world;

pub use check::Defect;
pub use clock::{AckKind, ClockAck, ClockTick};
pub use gcs::{GcsCommand, GcsCommandKind};
pub use health::{Heartbeat, LinkStatus};
pub use plan::{Mission, PlannedSegment, ReplanRequest, TrajPoint, Waypoint};
pub use vehicle::{ActuatorCmd, CommandSource, ExtMan0, ExtMan1, SensorState};
pub use world::{AltitudeMap, AltitudeMapRequest, Obstacle, WorldEvent, WorldEventKind};

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// A message that may travel on rop's bus.
///
/// Implemented only by the types of this module. `TYPE_NAME` is the same string that the
/// iceoryx2 derive registers (`#[type_name(...)]`), so the wire codec and the shared-memory
/// services refuse a mismatched type under the same name.
pub trait Message:
    ZeroCopySend + bytemuck::Pod + Serialize + for<'de> Deserialize<'de> + std::fmt::Debug + 'static
{
    /// Versioned type name, e.g. `rop.ExtMan0.v1`.
    const TYPE_NAME: &'static str;

    /// Whether a process may act on this sample: every float finite (NaN only where the
    /// field's documentation says it means "not known"), counts within their arrays,
    /// codes known ([`check`](mod@check)). The first defect found, by field.
    fn check(&self) -> Result<(), Defect>;
}

macro_rules! impl_message {
    ($($t:ty => $name:literal),* $(,)?) => {
        $(impl Message for $t {
            const TYPE_NAME: &'static str = $name;
            fn check(&self) -> Result<(), Defect> {
                self.check_fields()
            }
        })*
        /// Every message type name with its size in bytes, for introspection and tests.
        pub const ALL_TYPES: &[(&str, usize)] = &[$(($name, std::mem::size_of::<$t>())),*];
    };
}

impl_message! {
    ExtMan0 => "rop.ExtMan0.v1",
    ExtMan1 => "rop.ExtMan1.v1",
    SensorState => "rop.SensorState.v1",
    ActuatorCmd => "rop.ActuatorCmd.v1",
    PlannedSegment => "rop.PlannedSegment.v1",
    Mission => "rop.Mission.v1",
    ReplanRequest => "rop.ReplanRequest.v1",
    WorldEvent => "rop.WorldEvent.v1",
    AltitudeMapRequest => "rop.AltitudeMapRequest.v1",
    AltitudeMap => "rop.AltitudeMap.v1",
    GcsCommand => "rop.GcsCommand.v1",
    ClockTick => "rop.ClockTick.v1",
    ClockAck => "rop.ClockAck.v1",
    Heartbeat => "rop.Heartbeat.v1",
    LinkStatus => "rop.LinkStatus.v2",
    Header => "rop.Header.v1",
}

/// Something done with a message type chosen by name at run time (echo, record, tests).
pub trait TypeVisitor {
    /// The result.
    type Out;
    /// Called with the type whose name matched.
    fn visit<T: Message>(self) -> Self::Out;
}

/// Calls `v` with the message type named `name`: a full type name (`rop.ExtMan0.v1`) or
/// its short form (`ExtMan0`). `None` if no type has that name.
pub fn visit_type<V: TypeVisitor>(name: &str, v: V) -> Option<V::Out> {
    macro_rules! arms {
        ($($t:ident),*) => {
            $(if name == <$t as Message>::TYPE_NAME || name == stringify!($t) {
                return Some(v.visit::<$t>());
            })*
        };
    }
    arms!(
        ExtMan0,
        ExtMan1,
        SensorState,
        ActuatorCmd,
        PlannedSegment,
        Mission,
        ReplanRequest,
        WorldEvent,
        AltitudeMapRequest,
        AltitudeMap,
        GcsCommand,
        ClockTick,
        ClockAck,
        Heartbeat,
        LinkStatus
    );
    None
}

/// The user header that rop puts in front of every sample.
///
/// `tick` is the lockstep tick in which the sample was published (in real-time mode, the
/// publisher's own loop count); subscribers in lockstep consume a sample only from tick
/// `tick + 1` on. `seq` counts per publisher from 1, so a gap is a lost sample.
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
#[type_name("rop.Header.v1")]
pub struct Header {
    /// Per-publisher sequence number, starting at 1.
    pub seq: u64,
    /// Tick in which the sample was published.
    pub tick: u64,
    /// Simulated (lockstep) or monotonic (real-time) time of publication, ns.
    pub time_ns: u64,
    /// Stable id of the publishing process (hash of its role name), see [`source_id`].
    pub source: u64,
}

impl Header {
    /// Integers only: the bus stamps it, its users count gaps.
    pub(crate) fn check_fields(&self) -> Result<(), Defect> {
        Ok(())
    }
}

/// Stable 64-bit id of a process name (FNV-1a), the same in every run.
pub fn source_id(name: &str) -> u64 {
    fnv1a(name.bytes())
}

/// 64-bit FNV-1a of a byte sequence: stable across runs, builds and platforms.
pub fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A fixed-capacity UTF-8 name inside a message (zero padded).
pub type Name32 = [u8; 32];

/// Writes `s` into a fixed name field, truncating at a character boundary.
pub fn name32(s: &str) -> Name32 {
    let mut out = [0u8; 32];
    let mut end = s.len().min(32);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&s.as_bytes()[..end]);
    out
}

/// Reads a fixed name field back (up to the first zero byte); invalid UTF-8 is replaced.
pub fn name32_str(n: &Name32) -> String {
    let end = n.iter().position(|&b| b == 0).unwrap_or(n.len());
    String::from_utf8_lossy(&n[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_match_iceoryx2_registration() {
        fn check<T: Message>() {
            // SAFETY: type_name is a plain accessor generated by the derive.
            let registered = unsafe { <T as ZeroCopySend>::type_name() };
            assert_eq!(registered, T::TYPE_NAME);
        }
        check::<ExtMan0>();
        check::<ExtMan1>();
        check::<SensorState>();
        check::<ActuatorCmd>();
        check::<PlannedSegment>();
        check::<Mission>();
        check::<ReplanRequest>();
        check::<WorldEvent>();
        check::<AltitudeMapRequest>();
        check::<AltitudeMap>();
        check::<GcsCommand>();
        check::<ClockTick>();
        check::<ClockAck>();
        check::<Heartbeat>();
        check::<LinkStatus>();
        check::<Header>();
    }

    #[test]
    fn type_names_are_unique_and_versioned() {
        let mut names: Vec<_> = ALL_TYPES.iter().map(|(n, _)| *n).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), ALL_TYPES.len());
        for (n, size) in ALL_TYPES {
            assert!(n.starts_with("rop.") && n.contains(".v"), "{n}");
            assert!(*size > 0);
        }
    }

    #[test]
    fn names_round_trip_and_truncate_on_char_boundary() {
        assert_eq!(name32_str(&name32("planner")), "planner");
        let long = "é".repeat(20); // 40 bytes
        let n = name32(&long);
        assert_eq!(name32_str(&n), "é".repeat(16));
        assert_ne!(source_id("sitl"), source_id("autopilot"));
    }
}
