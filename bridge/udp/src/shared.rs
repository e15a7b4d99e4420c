//! What the two sides of one bridge share, and when to stop.

use std::sync::atomic::AtomicU64;
use std::time::Duration;

use rop_bus::clock::Monotonic;
use rop_bus::runtime::Shutdown;
use rop_contracts::msg::LinkStatus;

/// What the two sides of one bridge share: the receiving side's view of the link (the
/// sending side puts it in every keepalive) and the sending side's datagram count.
#[derive(Default)]
pub(crate) struct Shared {
    pub(crate) view: parking_lot::Mutex<LinkStatus>,
    /// The peer's last keepalive: its send time (the peer's clock) and when it arrived
    /// (ours), for the echo in the next keepalive.
    pub(crate) echo: parking_lot::Mutex<Option<(u64, u64)>>,
    pub(crate) sent: AtomicU64,
}

/// When to stop.
#[derive(Clone)]
pub(crate) struct Stop {
    pub(crate) shutdown: Shutdown,
    pub(crate) clock: Monotonic,
    pub(crate) duration: Option<Duration>,
}

impl Stop {
    pub(crate) fn now(&self) -> bool {
        self.shutdown.requested() || self.duration.is_some_and(|d| self.clock.elapsed() >= d)
    }
}
