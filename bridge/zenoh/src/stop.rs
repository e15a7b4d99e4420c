//! When a bridge stops: a signal, or `--duration-s` over.

use std::time::Duration;

use rop_bus::clock::Monotonic;
use rop_bus::runtime::Shutdown;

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
