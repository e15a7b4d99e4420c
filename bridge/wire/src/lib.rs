//! rop-bridge: the datalink wire form of rop, i.e. how one sample of a shared-memory service
//! travels between hosts in UDP-sized datagrams.
//!
//! On one host a sample lives in shared memory as a fixed-size payload plus rop's header
//! (seq, tick, time_ns, source). To carry it to another host (ground station, second
//! companion computer, SITL on another machine) the [`Encoder`] cuts it into datagrams of at
//! most an MTU each ([`DEFAULT_MTU`] fits a 1500-byte Ethernet or radio MTU). Every datagram
//! is self-describing: it names the service and its type, carries the QoS the sending side
//! created the service with (so the receiving side can create it alike), the sample header,
//! and one fragment of the payload, all sealed by a CRC-32. [`decode`] checks one datagram
//! completely and borrows it as a [`Frame`]; the [`Assembler`] collects the frames of each
//! sample, in any order and duplicated, and hands back the sample bit for bit.
//!
//! Payloads are fixed-size structs that are often mostly unused (a 32 KiB trajectory with a
//! few points), so the payload's trailing zero bytes are not sent: the receiver zero-fills
//! up to the full length.
//!
//! [`LinkMonitor`] tells from the arrival times of the peer's datagrams (data and the
//! keepalives every bridge sends) whether the link is up, and counts its outages.
//!
//! What this crate is not: it does no I/O (no sockets, no threads, no clock: time comes in
//! as `now_ns` arguments), so the transport, pacing and the bus side belong to its users.
//! It does not retransmit, acknowledge or reorder across samples: a sample with a lost
//! fragment is dropped after a timeout and counted, and the per-datagram link sequence lets
//! a receiver count lost datagrams. The CRC detects corruption, not tampering: there is no
//! authentication or encryption. Payloads are opaque bytes: it knows no message types and
//! checks no message contents (that is the receiving bus's job).

#![forbid(unsafe_code)]

mod assemble;
mod link;
mod wire;

pub use assemble::{Assembled, Assembler, Limits};
pub use link::{LinkEvent, LinkMonitor, LinkState};
pub use wire::{
    DEFAULT_MTU, Encoder, Frame, HEADER_LEN, MAGIC, MAX_MTU, MAX_NAME, MAX_PAYLOAD, MIN_MTU,
    Sample, SampleHeader, VERSION, WireError, WireQos, decode,
};

#[cfg(test)]
mod tests;
