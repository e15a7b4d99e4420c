//! A run's services as iceoryx2's static configs describe them (name, payload type, QoS).
//!
//! What the recorder, `rop top`, `rop echo`, replay and the datalinks open by type name
//! ([`crate::raw`]) they first find here.

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;

use crate::bus::BusError;
use crate::raw::PayloadType;
use rop_contracts::msg::{Header, Message};
use rop_contracts::names::Qos;

/// One publish-subscribe service of a run, from its static config.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceInfo {
    /// Service name.
    pub name: String,
    /// Payload type name as registered with iceoryx2.
    pub type_name: String,
    /// Payload size in bytes.
    pub size: usize,
    /// User header type name (`rop.Header.v1` for rop services).
    pub header_type: String,
    /// QoS the service was created with.
    pub qos: Qos,
    /// Nodes attached to the service when it was listed.
    pub nodes: usize,
}

impl ServiceInfo {
    /// Whether this is a rop service (rop header, rop payload type).
    pub fn is_rop(&self) -> bool {
        self.header_type == Header::TYPE_NAME && PayloadType::by_name(&self.type_name).is_some()
    }
}

/// Every publish-subscribe service of the run, sorted by name.
pub fn discover(config: &Config) -> Result<Vec<ServiceInfo>, BusError> {
    let mut out = Vec::new();
    ipc::Service::list(config, |d| {
        if let StaticPattern::PublishSubscribe(ps) = d.static_details.messaging_pattern() {
            let t = ps.message_type_details();
            out.push(ServiceInfo {
                name: d.static_details.name().as_str().to_owned(),
                type_name: t.payload.type_name().to_string(),
                size: t.payload.size(),
                header_type: t.user_header.type_name().to_string(),
                qos: Qos {
                    history: ps.history_size(),
                    buffer: ps.subscriber_max_buffer_size(),
                    publishers: ps.max_publishers(),
                    subscribers: ps.max_subscribers(),
                    nodes: ps.max_nodes(),
                },
                nodes: d.dynamic_details.as_ref().map_or(0, |x| x.nodes.len()),
            });
        }
        CallbackProgression::Continue
    })
    .map_err(|e| BusError::List(Box::new(e)))?;
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out.dedup_by(|a, b| a.name == b.name);
    Ok(out)
}
