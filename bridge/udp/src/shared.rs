//! What the two sides of one bridge share, and when to stop.

use std::collections::BTreeMap;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use rop_bridge::{
    Assembled, Assembler, Encoder, Limits, LinkEvent, LinkMonitor, Sample, SampleHeader, WireQos,
};
use serde::Serialize;

use rop_bus::bus::{Bus, Publisher, RunId, Stamp};
use rop_bus::clock::Monotonic;
use rop_bus::runtime::Shutdown;
use rop_contracts::msg::{Header, LinkStatus, Message, source_id};
use rop_contracts::names::{self, LINK_STATUS, Qos};
use rop_record::Codec;
use rop_record::live::{self, Drain, Pending, RawPublisher, ServiceInfo};
use rop_record::recorder::{attach, matches, waitset};
use rop_record::watch::ServiceWatch;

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
