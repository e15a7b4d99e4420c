//! Waiting on several services at once: listeners and iceoryx2 wait sets.
//!
//! Here, not in their users, so that iceoryx2's generic code for them is compiled once.

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetGuard;

use crate::bus::{Bus, BusError};
use rop_contracts::names::Qos;

impl Bus {
    /// A separate event listener on the companion event service of `name`, for a wait set
    /// that must stay attached while the service's subscribers are drained.
    pub fn listener(&self, name: &str, q: Qos) -> Result<Listener<ipc::Service>, BusError> {
        self.event(name, q)?
            .listener_builder()
            .create()
            .map_err(|e| BusError::Port {
                service: name.to_owned(),
                port: "listener",
                source: Box::new(e),
            })
    }
}

/// A wait set that leaves signals to rop's own handling ([`crate::shutdown`]).
pub fn waitset() -> Result<WaitSet<ipc::Service>, BusError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| BusError::Wait(format!("{e:?}")))
}

/// Attaches every listener to `ws`; the guards keep them attached.
pub fn attach<'w, 'l>(
    ws: &'w WaitSet<ipc::Service>,
    listeners: &[&'l Listener<ipc::Service>],
) -> Result<Vec<WaitSetGuard<'w, 'l, ipc::Service>>, BusError> {
    listeners
        .iter()
        .map(|l| {
            ws.attach_notification(*l)
                .map_err(|e| BusError::Wait(format!("{e:?}")))
        })
        .collect()
}
