//! Passive subscribers: a typed subscriber without an event listener.
//!
//! Every listener of a service's companion event service costs each publisher one
//! `sendto` per sample (iceoryx2 notifies every listener), and a process sleeping on it
//! one wake-up per sample. A reader that never sleeps on a service's events (the recorder,
//! which wakes on the clock; the launcher's progress line) subscribes passively instead:
//! publishers pay nothing for it. The service is opened with the settings of
//! [`rop_contracts::names`], exactly as [`crate::bus::Bus::subscriber`] opens it.

use std::marker::PhantomData;

use crate::bus::{Bus, BusError, Received};
use crate::raw::{PayloadType, RawSubscriber};
use rop_contracts::msg::Message;
use rop_contracts::names::Topic;

/// A typed subscriber with no event listener; see the module docs.
pub struct Passive<T: Message> {
    raw: RawSubscriber,
    _t: PhantomData<fn() -> T>,
}

impl<T: Message> std::fmt::Debug for Passive<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Passive")
            .field("topic", &self.raw.topic())
            .finish()
    }
}

/// Subscribes to `topic` without a listener (the service is opened or created with the
/// topic's QoS, like every other port on it).
pub fn subscribe<T: Message>(bus: &Bus, topic: &Topic<T>) -> Result<Passive<T>, BusError> {
    Ok(Passive {
        raw: bus.raw_subscriber(topic.name, &PayloadType::of::<T>(), topic.qos, false)?,
        _t: PhantomData,
    })
}

impl<T: Message> Passive<T> {
    /// Service name.
    pub fn topic(&self) -> &'static str {
        self.raw.topic()
    }

    /// Current (publishers, subscribers) of the service, as iceoryx2 counts them (this
    /// subscriber included).
    pub fn ports(&self) -> (usize, usize) {
        self.raw.ports()
    }

    /// Takes the next sample, if any, zero-copy.
    pub fn receive(&mut self) -> Result<Option<Received<T>>, BusError> {
        Ok(self.raw.receive()?.map(Received::new))
    }
}
