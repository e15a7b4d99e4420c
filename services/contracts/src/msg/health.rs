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

/// What a bridge knows of its datalink to one peer bridge (`rop bridge`): published on
/// [`crate::names::LINK_STATUS`] at the status period and at every change.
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
#[type_name("rop.LinkStatus.v2")]
pub struct LinkStatus {
    /// How long the peer has been gone (its liveliness token withdrawn or expired), ns:
    /// 0 while it is up, `u64::MAX` if it was never heard.
    pub silent_ns: u64,
    /// Outages so far: times the peer was lost after it had been heard.
    pub outages: u64,
    /// Longest outage so far (the current one included), ns.
    pub longest_outage_ns: u64,
    /// Samples from the link admitted and published on this side's bus.
    pub samples_received: u64,
    /// Samples from the link that did not arrive (gaps in a source's sequence numbers).
    pub samples_lost: u64,
    /// Samples this side put on the link.
    pub samples_sent: u64,
    /// Last round trip of a query to the peer's bridge and its reply, ns (`u64::MAX`: none
    /// answered yet).
    pub rtt_ns: u64,
    /// The peer's IP address: IPv6, or IPv4 mapped (`::ffff:a.b.c.d`); unspecified when not
    /// known.
    pub peer_ip: [u8; 16],
    /// The link timeout (the Zenoh lease), ms.
    pub timeout_ms: u32,
    /// The peer's port (0 when not known).
    pub peer_port: u16,
    /// 1 while the peer is up, else 0.
    pub up: u8,
    /// 1 while the peer is up and says it hears this side (its own view of the link).
    pub peer_hears_us: u8,
}

impl LinkStatus {
    /// The two flags are 0 or 1.
    pub(crate) fn check_fields(&self) -> Result<(), super::Defect> {
        super::check::flag("up", u32::from(self.up))?;
        super::check::flag("peer_hears_us", u32::from(self.peer_hears_us))
    }

    /// The peer's address.
    pub fn peer(&self) -> std::net::SocketAddr {
        let ip = std::net::Ipv6Addr::from(self.peer_ip);
        let ip = ip
            .to_ipv4_mapped()
            .map_or(std::net::IpAddr::V6(ip), std::net::IpAddr::V4);
        std::net::SocketAddr::new(ip, self.peer_port)
    }
}
