//! Passive subscribers: a typed subscriber without an event listener.
//!
//! Every listener of a service's companion event service costs each publisher one
//! `sendto` per sample (iceoryx2 notifies every listener), and a process sleeping on it
//! one wake-up per sample. A reader that never sleeps on a service's events (the recorder,
//! which wakes on the clock; the launcher's progress line) subscribes passively instead:
//! publishers pay nothing for it. The service is opened with the settings of
//! [`rop_contracts::names`], exactly as [`crate::bus::Bus::subscriber`] opens it.

use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use crate::bus::{Bus, BusError};
use rop_contracts::msg::{Header, Message};
use rop_contracts::names::Topic;

/// A typed subscriber with no event listener; see the module docs.
pub struct Passive<T: Message> {
    port: IoxSubscriber<ipc::Service, T, Header>,
    /// The service's handle, for its port counts.
    service: PsFactory<T>,
    topic: &'static str,
}

type PsFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, Header>;

impl<T: Message> std::fmt::Debug for Passive<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Passive")
            .field("topic", &self.topic)
            .finish()
    }
}

/// Subscribes to `topic` without a listener (the service is opened or created with the
/// topic's QoS, like every other port on it).
pub fn subscribe<T: Message>(bus: &Bus, topic: &Topic<T>) -> Result<Passive<T>, BusError> {
    let ps = bus.pubsub(topic)?;
    let port = ps
        .subscriber_builder()
        .create()
        .map_err(|e| BusError::Port {
            service: topic.name.to_owned(),
            port: "subscriber",
            source: Box::new(e),
        })?;
    Ok(Passive {
        port,
        service: ps,
        topic: topic.name,
    })
}

impl<T: Message> Passive<T> {
    /// Service name.
    pub fn topic(&self) -> &'static str {
        self.topic
    }

    /// Current (publishers, subscribers) of the service, as iceoryx2 counts them (this
    /// subscriber included).
    pub fn ports(&self) -> (usize, usize) {
        let d = self.service.dynamic_config();
        (d.number_of_publishers(), d.number_of_subscribers())
    }

    /// Takes the next sample, if any, zero-copy.
    pub fn receive(&mut self) -> Result<Option<Sample<ipc::Service, T, Header>>, BusError> {
        self.port.receive().map_err(|e| BusError::Io {
            service: self.topic.to_owned(),
            op: "receive",
            source: Box::new(e),
        })
    }
}
