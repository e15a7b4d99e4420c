//! The live side of recording: discovering a run's services and opening them by type name.
//!
//! [`discover`] lists every publish-subscribe service of a run from iceoryx2's static
//! configs (name, payload type name, QoS). A [`LiveChannel`] is a type-erased subscriber that
//! copies each sample's header and exact payload bytes out of shared memory; a
//! [`RawPublisher`] publishes recorded bytes back with the header as recorded (sequence and
//! source included) and notifies the companion event service, as [`rop_bus::bus::Publisher`]
//! does. Both are rop-bus's type-erased ports ([`rop_bus::raw`]) with the payload type the
//! service's type name names, so the type is checked by iceoryx2 exactly as for any other
//! process.

use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;

use rop_bus::bus::{Bus, BusError};
use rop_bus::raw::{PayloadType, RawSubscriber};
use rop_contracts::msg::Header;
use rop_contracts::names::Qos;

/// Errors of discovery and of the type-erased ports.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Bus failure on a port.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The service's type is not a rop message type.
    #[error("service {service:?} carries {type_name:?}, which is not a rop message type")]
    UnknownType {
        /// Service name.
        service: String,
        /// Its payload type name.
        type_name: String,
    },
    /// A recorded payload has the wrong size for its type.
    #[error("payload for {service:?} has {found} bytes, its type has {expected}")]
    Size {
        /// Service name.
        service: String,
        /// Type size.
        expected: usize,
        /// Bytes given.
        found: usize,
    },
}

pub use rop_bus::discover::ServiceInfo;

/// Every publish-subscribe service of the run, sorted by name ([`rop_bus::discover`]).
pub fn discover(config: &Config) -> Result<Vec<ServiceInfo>, LiveError> {
    Ok(rop_bus::discover::discover(config)?)
}

/// One sample copied out of shared memory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawSample {
    /// Index of its channel in the caller's table.
    pub channel: usize,
    /// Its rop header.
    pub header: Header,
    /// Its exact payload bytes.
    pub payload: Vec<u8>,
}

/// A type-erased subscriber on a discovered service.
pub trait LiveChannel {
    /// Service name.
    fn name(&self) -> &'static str;
    /// Moves every waiting sample into `out`, tagged with `channel`; returns how many.
    fn drain(&mut self, channel: usize, out: &mut Vec<RawSample>) -> Result<usize, LiveError>;
    /// Sleeps until a publisher notifies or `timeout` passes; true if notified or if
    /// samples are waiting.
    fn wait(&self, timeout: Duration) -> Result<bool, LiveError>;
    /// Drops pending notifications.
    fn clear_notifications(&self) -> Result<(), LiveError>;
}

/// Samples copied out of shared memory into one byte arena: no allocation per sample (the
/// arena and the index keep their capacity from one drain to the next).
#[derive(Debug, Default)]
pub struct Pending {
    entries: Vec<PendingEntry>,
    bytes: Vec<u8>,
}

/// One sample of a [`Pending`] arena.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PendingEntry {
    /// Index of its channel in the caller's table.
    pub channel: u32,
    /// Its rop header.
    pub header: Header,
    start: u32,
    len: u32,
}

impl Pending {
    /// Appends one sample (payload bytes copied).
    pub fn push(&mut self, channel: usize, header: Header, payload: &[u8]) {
        let start = self.bytes.len();
        self.bytes.extend_from_slice(payload);
        self.entries.push(PendingEntry {
            channel: channel as u32,
            header,
            start: start as u32,
            len: payload.len() as u32,
        });
    }

    /// The samples, in the order they were pushed.
    pub fn entries(&self) -> &[PendingEntry] {
        &self.entries
    }

    /// The payload bytes of `e` (an entry of this arena).
    pub fn payload(&self, e: &PendingEntry) -> &[u8] {
        &self.bytes[e.start as usize..(e.start + e.len) as usize]
    }

    /// How many samples it holds.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Drops every sample (capacity kept).
    pub fn clear(&mut self) {
        self.entries.clear();
        self.bytes.clear();
    }

    /// Keeps only the samples `keep` accepts, in their order (their bytes moved to the
    /// front of the arena).
    pub fn retain(&mut self, mut keep: impl FnMut(&PendingEntry) -> bool) {
        let mut at = 0usize;
        let mut n = 0usize;
        for i in 0..self.entries.len() {
            let e = self.entries[i];
            if !keep(&e) {
                continue;
            }
            let (s, l) = (e.start as usize, e.len as usize);
            self.bytes.copy_within(s..s + l, at);
            self.entries[n] = PendingEntry {
                start: at as u32,
                ..e
            };
            at += l;
            n += 1;
        }
        self.entries.truncate(n);
        self.bytes.truncate(at);
    }
}

/// A type-erased passive subscriber (no event listener: publishers make no system call for
/// it); what the recorder reads with. See [`rop_bus::passive`].
pub trait Drain {
    /// Service name.
    fn name(&self) -> &'static str;
    /// Copies up to `max` waiting samples into `out`, tagged with `channel`, and releases
    /// them; returns how many (fewer than `max`: none is left waiting).
    fn drain(&mut self, channel: usize, out: &mut Pending, max: usize) -> Result<usize, LiveError>;
    /// Current (publishers, subscribers) of the service, as iceoryx2 counts them (this
    /// subscriber included).
    fn ports(&self) -> (usize, usize);
}

/// A publisher of recorded bytes with the recorded header.
pub trait RawPublisher {
    /// Service name.
    fn name(&self) -> &'static str;
    /// Publishes one sample (payload bytes of exactly the type's size) and notifies.
    fn send(&mut self, header: &Header, payload: &[u8]) -> Result<(), LiveError>;
}

/// Interns a service name (names live as long as the process; there are few of them).
pub fn intern(name: &str) -> &'static str {
    use std::collections::BTreeSet;
    use std::sync::Mutex;
    static NAMES: Mutex<BTreeSet<&'static str>> = Mutex::new(BTreeSet::new());
    let mut set = NAMES.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(n) = set.get(name) {
        return n;
    }
    let n: &'static str = Box::leak(name.to_owned().into_boxed_str());
    set.insert(n);
    n
}

/// Subscribes to a discovered service with the type its static config names.
pub fn subscribe(bus: &Bus, info: &ServiceInfo) -> Result<Box<dyn LiveChannel>, LiveError> {
    let ty = payload_of(&info.name, &info.type_name)?;
    Ok(Box::new(Live {
        sub: bus.raw_subscriber(intern(&info.name), &ty, info.qos, true)?,
    }))
}

/// Subscribes passively (no event listener) to a discovered service with the type its
/// static config names.
pub fn subscribe_passive(bus: &Bus, info: &ServiceInfo) -> Result<Box<dyn Drain>, LiveError> {
    let ty = payload_of(&info.name, &info.type_name)?;
    Ok(Box::new(bus.raw_subscriber(
        intern(&info.name),
        &ty,
        info.qos,
        false,
    )?))
}

/// Opens (or creates, with `qos`) a service of type `type_name` for publishing recorded samples.
pub fn publisher(
    bus: &Bus,
    name: &str,
    type_name: &str,
    qos: Qos,
) -> Result<Box<dyn RawPublisher>, LiveError> {
    let ty = payload_of(name, type_name)?;
    // The same builder as every rop port, so live processes open what replay created.
    Ok(Box::new(bus.raw_publisher(intern(name), &ty, qos)?))
}

/// The payload type of rop message type `type_name`, or the error naming `service` and the type.
fn payload_of(service: &str, type_name: &str) -> Result<PayloadType, LiveError> {
    PayloadType::by_name(type_name).ok_or_else(|| LiveError::UnknownType {
        service: service.to_owned(),
        type_name: type_name.to_owned(),
    })
}

/// A separate event listener on a service's companion event service, for a `WaitSet` that
/// must stay attached while the subscribers are drained.
pub fn listener(bus: &Bus, name: &str, q: Qos) -> Result<Listener<ipc::Service>, LiveError> {
    Ok(bus.listener(name, q)?)
}

struct Live {
    sub: RawSubscriber,
}

impl LiveChannel for Live {
    fn name(&self) -> &'static str {
        self.sub.topic()
    }

    fn drain(&mut self, channel: usize, out: &mut Vec<RawSample>) -> Result<usize, LiveError> {
        let mut n = 0;
        while let Some(s) = self.sub.receive()? {
            out.push(RawSample {
                channel,
                header: *s.header(),
                payload: s.bytes().to_vec(),
            });
            n += 1;
        }
        Ok(n)
    }

    fn wait(&self, timeout: Duration) -> Result<bool, LiveError> {
        Ok(self.sub.wait(timeout)?)
    }

    fn clear_notifications(&self) -> Result<(), LiveError> {
        Ok(self.sub.clear_notifications()?)
    }
}

impl Drain for RawSubscriber {
    fn name(&self) -> &'static str {
        self.topic()
    }

    fn drain(&mut self, channel: usize, out: &mut Pending, max: usize) -> Result<usize, LiveError> {
        let mut n = 0;
        while n < max {
            let Some(s) = self.receive()? else { break };
            out.push(channel, *s.header(), s.bytes());
            n += 1;
        }
        Ok(n)
    }

    fn ports(&self) -> (usize, usize) {
        RawSubscriber::ports(self)
    }
}

impl RawPublisher for rop_bus::raw::RawPublisher {
    fn name(&self) -> &'static str {
        self.topic()
    }

    fn send(&mut self, header: &Header, payload: &[u8]) -> Result<(), LiveError> {
        let expected = self.payload_type().size;
        if payload.len() != expected {
            return Err(LiveError::Size {
                service: self.topic().to_owned(),
                expected,
                found: payload.len(),
            });
        }
        Ok(self.send_recorded(header, payload)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(seq: u64, tick: u64) -> Header {
        Header {
            seq,
            tick,
            time_ns: tick * 10_000_000,
            source: 7,
        }
    }

    #[test]
    fn pending_keeps_bytes_with_their_entries_through_retain() {
        let mut p = Pending::default();
        p.push(0, header(1, 0), b"aaaa");
        p.push(1, header(1, 1), b"bb");
        p.push(0, header(2, 1), b"cccccc");
        p.push(2, header(1, 2), b"");
        assert_eq!(p.len(), 4);
        let e = p.entries()[2];
        assert_eq!((e.channel, p.payload(&e)), (0, &b"cccccc"[..]));
        p.retain(|e| e.header.tick >= 1);
        let got: Vec<(u32, u64, Vec<u8>)> = p
            .entries()
            .iter()
            .map(|e| (e.channel, e.header.seq, p.payload(e).to_vec()))
            .collect();
        assert_eq!(
            got,
            vec![
                (1, 1, b"bb".to_vec()),
                (0, 2, b"cccccc".to_vec()),
                (2, 1, Vec::new())
            ]
        );
        p.retain(|_| false);
        assert!(p.is_empty());
        p.push(3, header(9, 3), b"zz");
        assert_eq!(p.payload(&p.entries()[0]), b"zz");
        p.clear();
        assert!(p.is_empty());
    }
}
