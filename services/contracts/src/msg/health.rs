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

/// What a bridge knows of its datalink to the peer bridge (`rop bridge`): published on
/// [`crate::names::LINK_STATUS`] at the keepalive period and at every change, and sent to
/// the peer as the keepalive itself, so each side also learns whether the other hears it.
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
#[type_name("rop.LinkStatus.v1")]
pub struct LinkStatus {
    /// Time since the last valid datagram from the peer, ns (`u64::MAX`: never heard).
    pub silent_ns: u64,
    /// Outages so far: times the peer went unheard for longer than the timeout.
    pub outages: u64,
    /// Longest outage so far (the current one included), ns.
    pub longest_outage_ns: u64,
    /// Valid datagrams received from the peer.
    pub datagrams_received: u64,
    /// Datagrams the peer sent that did not arrive (gaps in its datagram counter).
    pub datagrams_lost: u64,
    /// Datagrams sent to the peer.
    pub datagrams_sent: u64,
    /// The peer's `datagrams_received`, as its last keepalive said.
    pub peer_datagrams_received: u64,
    /// The peer's `datagrams_lost` (of this side's datagrams), as its last keepalive said.
    pub peer_datagrams_lost: u64,
    /// In a keepalive: the send time of the peer's last keepalive, on the peer's clock,
    /// advanced by how long this side held it, so the peer gets the round trip by
    /// subtracting it from its arrival time (`u64::MAX`: none heard yet).
    pub echo_ns: u64,
    /// Last round-trip time of a keepalive, ns (`u64::MAX`: not measured yet).
    pub rtt_ns: u64,
    /// The peer's IP address: IPv6, or IPv4 mapped (`::ffff:a.b.c.d`).
    pub peer_ip: [u8; 16],
    /// The link timeout, ms.
    pub timeout_ms: u32,
    /// The peer's UDP port.
    pub peer_port: u16,
    /// 1 while the peer is heard within the timeout, else 0.
    pub up: u8,
    /// 1 if the peer's last keepalive, heard while the link is up, says it hears this side.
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
