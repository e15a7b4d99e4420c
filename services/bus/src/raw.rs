//! Type-erased ports: iceoryx2's publish-subscribe ports compiled once for every rop type.
//!
//! iceoryx2's ports are generic over the payload type, and Rust compiles a generic again in
//! every crate that uses it with a new type: typed ports for each message type in each of
//! rop's crates were a large share of the workspace's build. Here the payload is described
//! at run time by a [`PayloadType`] (type name, size, alignment: exactly the details
//! iceoryx2 derives from the type itself, so a typed iceoryx2 port and an erased one open
//! each other's services, and a mismatch is refused by iceoryx2 as for any two ports), and
//! the port is iceoryx2's `[CustomPayloadMarker]` port, the one its own language bindings
//! are built on. The typed [`crate::bus::Publisher`], [`crate::bus::Subscriber`] and
//! [`crate::passive::Passive`] are thin shells over these; recording, replay and the
//! datalinks use them directly with the type chosen by name.
//!
//! The erased builder is iceoryx2's `#[doc(hidden)]` API (`__internal_set_payload_type_details`,
//! `loan_custom_payload`): no public API builds a port for a type named at run time. It is
//! used in this file only.

use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::marker::{CustomHeaderMarker, CustomPayloadMarker};
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};

use crate::bus::{Bus, BusError, Cause, Stamp};
use rop_contracts::msg::{Header, Message, TypeVisitor, visit_type};
use rop_contracts::names::{Qos, Topic};

/// The payload of a service, described at run time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PayloadType {
    /// The registered type name (`rop.ExtMan0.v1`).
    pub name: &'static str,
    /// Its size in bytes.
    pub size: usize,
    /// Its alignment in bytes.
    pub align: usize,
}

impl PayloadType {
    /// The description of `T`.
    pub fn of<T: Message>() -> Self {
        Self {
            name: T::TYPE_NAME,
            size: std::mem::size_of::<T>(),
            align: std::mem::align_of::<T>(),
        }
    }

    /// The rop message type named `name` (full or short form), if there is one.
    pub fn by_name(name: &str) -> Option<Self> {
        struct Of;
        impl TypeVisitor for Of {
            type Out = PayloadType;
            fn visit<T: Message>(self) -> PayloadType {
                PayloadType::of::<T>()
            }
        }
        visit_type(name, Of)
    }

    fn detail(&self, service: &str) -> Result<TypeDetail, BusError> {
        TypeDetail::__internal_new_from_parts(
            TypeVariant::FixedSize,
            self.name,
            self.size,
            self.align,
        )
        .map_err(|e| BusError::Service {
            service: service.to_owned(),
            pattern: "type name",
            source: format!("{e:?}").into(),
        })
    }
}

/// A publish-subscribe service opened with a run-time payload type.
pub(crate) type Factory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [CustomPayloadMarker],
    CustomHeaderMarker,
>;

type Port = IoxPublisher<ipc::Service, [CustomPayloadMarker], CustomHeaderMarker>;
type SubPort = IoxSubscriber<ipc::Service, [CustomPayloadMarker], CustomHeaderMarker>;
type RawSampleOf = Sample<ipc::Service, [CustomPayloadMarker], CustomHeaderMarker>;

fn port_error(service: &str, port: &'static str, source: Cause) -> BusError {
    BusError::Port {
        service: service.to_owned(),
        port,
        source,
    }
}

fn io(
    service: &str,
    op: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> BusError {
    BusError::Io {
        service: service.to_owned(),
        op,
        source: Box::new(e),
    }
}

impl Bus {
    /// The publish-subscribe service `name` carrying `ty`, opened or created with `q`: every
    /// port of rop (typed, passive, replayed, bridged) is made from this one builder, so
    /// creators and openers always agree.
    pub(crate) fn raw_pubsub(
        &self,
        name: &str,
        ty: &PayloadType,
        q: Qos,
    ) -> Result<Factory, BusError> {
        let payload = ty.detail(name)?;
        let header = PayloadType::of::<Header>().detail(name)?;
        let builder = self
            .node()
            .service_builder(&Self::service_name(name)?)
            .publish_subscribe::<[CustomPayloadMarker]>()
            .user_header::<CustomHeaderMarker>();
        // SAFETY: the details are those of a rop message type and of rop's `Header`, exactly
        // as iceoryx2 derives them from the types (name, size, alignment, fixed size); every
        // access to a sample's memory below goes through them.
        let builder = unsafe {
            builder
                .__internal_set_payload_type_details(&payload)
                .__internal_set_user_header_type_details(&header)
        };
        builder
            .history_size(q.history)
            .subscriber_max_buffer_size(q.buffer.max(q.history))
            .max_publishers(q.publishers)
            .max_subscribers(q.subscribers)
            .max_nodes(q.nodes)
            .open_or_create()
            .map_err(|e| match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes,
                ) => BusError::IncompatibleType {
                    service: name.to_owned(),
                    expected: ty.name,
                    expected_size: ty.size,
                    found: self.describe_existing(name),
                },
                e => BusError::Service {
                    service: name.to_owned(),
                    pattern: "publish-subscribe",
                    source: Box::new(e),
                },
            })
    }

    /// The publish-subscribe service of `topic` (opened or created with its QoS), for its
    /// port counts.
    pub fn service<T: Message>(&self, topic: &Topic<T>) -> Result<Service, BusError> {
        Ok(Service {
            factory: self.raw_pubsub(topic.name, &PayloadType::of::<T>(), topic.qos)?,
        })
    }

    /// A publisher of `ty` on service `name`, with its notifier.
    pub fn raw_publisher(
        &self,
        name: &'static str,
        ty: &PayloadType,
        q: Qos,
    ) -> Result<RawPublisher, BusError> {
        let port = self
            .raw_pubsub(name, ty, q)?
            .publisher_builder()
            .create()
            .map_err(|e| port_error(name, "publisher", Box::new(e)))?;
        let notifier = self
            .event(name, q)?
            .notifier_builder()
            .create()
            .map_err(|e| port_error(name, "notifier", Box::new(e)))?;
        Ok(RawPublisher {
            port,
            notifier,
            topic: name,
            ty: *ty,
            seq: 0,
            source: self.source(),
            notify: true,
        })
    }

    /// A subscriber of `ty` on service `name`; with an event listener to sleep on if
    /// `listen`, passive otherwise (publishers make no system call for it).
    pub fn raw_subscriber(
        &self,
        name: &'static str,
        ty: &PayloadType,
        q: Qos,
        listen: bool,
    ) -> Result<RawSubscriber, BusError> {
        let service = self.raw_pubsub(name, ty, q)?;
        let port = service
            .subscriber_builder()
            .create()
            .map_err(|e| port_error(name, "subscriber", Box::new(e)))?;
        let listener = if listen {
            Some(
                self.event(name, q)?
                    .listener_builder()
                    .create()
                    .map_err(|e| port_error(name, "listener", Box::new(e)))?,
            )
        } else {
            None
        };
        Ok(RawSubscriber {
            port,
            service,
            listener,
            topic: name,
            ty: *ty,
            last_seq: Vec::new(),
            lost: 0,
            received: 0,
            refused: 0,
            first_refusal: None,
        })
    }
}

/// An open publish-subscribe service.
pub struct Service {
    factory: Factory,
}

impl Service {
    /// Current (publishers, subscribers) of the service, as iceoryx2 counts them.
    pub fn ports(&self) -> (usize, usize) {
        let d = self.factory.dynamic_config();
        (d.number_of_publishers(), d.number_of_subscribers())
    }
}

/// A publisher of one service's payload bytes: stamps, sends, notifies.
pub struct RawPublisher {
    port: Port,
    notifier: Notifier<ipc::Service>,
    topic: &'static str,
    ty: PayloadType,
    seq: u64,
    source: u64,
    notify: bool,
}

impl std::fmt::Debug for RawPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawPublisher")
            .field("topic", &self.topic)
            .field("type", &self.ty.name)
            .finish()
    }
}

impl RawPublisher {
    /// Service name.
    pub fn topic(&self) -> &'static str {
        self.topic
    }

    /// The payload type.
    pub fn payload_type(&self) -> &PayloadType {
        &self.ty
    }

    /// Samples sent so far with [`send`](Self::send) or [`send_with`](Self::send_with).
    pub fn sent(&self) -> u64 {
        self.seq
    }

    /// Whether sends notify listeners (on by default).
    pub fn set_notify(&mut self, on: bool) {
        self.notify = on;
    }

    fn header(&mut self, stamp: Stamp) -> Header {
        self.seq += 1;
        Header {
            seq: self.seq,
            tick: stamp.tick,
            time_ns: stamp.time_ns,
            source: self.source,
        }
    }

    /// Sends `payload` (exactly the type's size) with a fresh header for `stamp`.
    pub fn send(&mut self, stamp: Stamp, payload: &[u8]) -> Result<(), BusError> {
        self.check_len(payload.len())?;
        let header = self.header(stamp);
        self.put(&header, &mut |slot| slot.copy_from_slice(payload))
    }

    /// Builds the sample in place in shared memory: `fill` gets the type's size of zeroed
    /// bytes, aligned for the type.
    pub fn send_with(
        &mut self,
        stamp: Stamp,
        fill: &mut dyn FnMut(&mut [u8]),
    ) -> Result<(), BusError> {
        let header = self.header(stamp);
        self.put(&header, &mut |slot| {
            slot.fill(0);
            fill(slot)
        })
    }

    /// Sends `payload` with `header` as given (sequence and source included): replay
    /// republishes samples as they were recorded, and a datalink as they were sent.
    pub fn send_recorded(&mut self, header: &Header, payload: &[u8]) -> Result<(), BusError> {
        self.check_len(payload.len())?;
        self.put(header, &mut |slot| slot.copy_from_slice(payload))
    }

    fn check_len(&self, len: usize) -> Result<(), BusError> {
        if len == self.ty.size {
            return Ok(());
        }
        Err(BusError::Io {
            service: self.topic.to_owned(),
            op: "send",
            source: format!(
                "a payload of {len} bytes for {}, which has {}",
                self.ty.name, self.ty.size
            )
            .into(),
        })
    }

    fn put(&mut self, header: &Header, fill: &mut dyn FnMut(&mut [u8])) -> Result<(), BusError> {
        // SAFETY: one element of a fixed-size type (the service's payload detail is not a
        // slice), so the sample holds the type's size in bytes.
        let mut sample =
            unsafe { self.port.loan_custom_payload(1) }.map_err(|e| io(self.topic, "loan", e))?;
        // SAFETY: the user header's detail is `Header`'s (raw_pubsub), so this is the
        // memory of a `Header`, aligned for it and exclusively ours until sent.
        unsafe {
            let h = (sample.user_header_mut() as *mut CustomHeaderMarker).cast::<Header>();
            h.write(*header);
        }
        let slot = sample.payload_mut();
        if slot.len() != self.ty.size || !(slot.as_ptr() as usize).is_multiple_of(self.ty.align) {
            return Err(BusError::Io {
                service: self.topic.to_owned(),
                op: "loan",
                source: format!(
                    "iceoryx2 lent {} bytes at an address not aligned for {} ({} bytes, alignment {})",
                    slot.len(),
                    self.ty.name,
                    self.ty.size,
                    self.ty.align
                )
                .into(),
            });
        }
        // SAFETY: `CustomPayloadMarker` is a one-byte `repr(C)` wrapper of `u8`: the slice is
        // `slot.len()` bytes of shared memory, exclusively ours. Zeroing it first makes every
        // byte initialised before `fill` sees it as `u8`.
        let bytes: &mut [u8] = unsafe {
            let p = slot.as_mut_ptr().cast::<u8>();
            std::ptr::write_bytes(p, 0, slot.len());
            std::slice::from_raw_parts_mut(p, slot.len())
        };
        fill(bytes);
        // SAFETY: every byte was initialised above.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|e| io(self.topic, "send", e))?;
        if self.notify {
            self.notifier
                .notify()
                .map_err(|e| io(self.topic, "notify", e))?;
        }
        Ok(())
    }

    /// Connects to subscribers that appeared since the last send.
    pub fn update_connections(&self) -> Result<(), BusError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.port
            .update_connections()
            .map_err(|e| io(self.topic, "update connections", e))
    }
}

/// A received sample, read in place from shared memory.
pub struct RawReceived {
    /// Holds the sample (and so its shared memory) while it is read.
    _sample: RawSampleOf,
    header: *const Header,
    bytes: *const u8,
    len: usize,
}

impl RawReceived {
    /// The rop header.
    pub fn header(&self) -> &Header {
        // SAFETY: checked aligned at receive; the sample (and its memory) lives as long as self.
        unsafe { &*self.header }
    }

    /// The payload's bytes, aligned for its type.
    pub fn bytes(&self) -> &[u8] {
        // SAFETY: `len` bytes of the sample's payload, alive as long as the sample in self.
        unsafe { std::slice::from_raw_parts(self.bytes, self.len) }
    }
}

impl std::fmt::Debug for RawReceived {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawReceived")
            .field("header", self.header())
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

/// Sources whose sequence a subscriber follows at once (a service has a few publishers).
pub const MAX_SOURCES: usize = 64;

/// 1, 10, 100, ...: the refusals that are logged.
pub(crate) fn is_power_of_ten(mut n: u64) -> bool {
    while n >= 10 && n.is_multiple_of(10) {
        n /= 10;
    }
    n == 1
}

/// A subscriber of one service's payload bytes, counting sequence gaps as lost samples.
pub struct RawSubscriber {
    port: SubPort,
    service: Factory,
    listener: Option<Listener<ipc::Service>>,
    topic: &'static str,
    ty: PayloadType,
    /// Last sequence number per source (few sources per service: a linear scan beats hashing).
    last_seq: Vec<(u64, u64)>,
    lost: u64,
    received: u64,
    refused: u64,
    first_refusal: Option<String>,
}

impl std::fmt::Debug for RawSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawSubscriber")
            .field("topic", &self.topic)
            .field("type", &self.ty.name)
            .finish()
    }
}

impl RawSubscriber {
    /// Service name.
    pub fn topic(&self) -> &'static str {
        self.topic
    }

    /// The payload type.
    pub fn payload_type(&self) -> &PayloadType {
        &self.ty
    }

    /// Samples lost so far (gaps in a publisher's sequence).
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Samples received so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Samples refused so far (see [`note_refusal`](Self::note_refusal)).
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// The first refused sample and its defect.
    pub fn first_refusal(&self) -> Option<&str> {
        self.first_refusal.as_deref()
    }

    /// Current (publishers, subscribers) of the service, as iceoryx2 counts them (this
    /// subscriber included).
    pub fn ports(&self) -> (usize, usize) {
        let d = self.service.dynamic_config();
        (d.number_of_publishers(), d.number_of_subscribers())
    }

    fn account(&mut self, h: &Header) {
        self.received += 1;
        let last = match self.last_seq.iter_mut().position(|(s, _)| *s == h.source) {
            Some(i) => &mut self.last_seq[i].1,
            None => {
                // Bounded: past MAX_SOURCES, the oldest source's state is forgotten (its
                // next sample starts its gap count afresh).
                if self.last_seq.len() >= MAX_SOURCES {
                    self.last_seq.remove(0);
                }
                self.last_seq.push((h.source, 0));
                let n = self.last_seq.len() - 1;
                &mut self.last_seq[n].1
            }
        };
        if *last != 0 && h.seq > *last + 1 {
            self.lost += h.seq - *last - 1;
        }
        if h.seq > *last {
            *last = h.seq;
        }
    }

    /// Takes the next sample, if any, zero-copy.
    pub fn receive(&mut self) -> Result<Option<RawReceived>, BusError> {
        let sample = match self.port.receive() {
            Ok(Some(s)) => s,
            Ok(None) => return Ok(None),
            Err(e) => return Err(io(self.topic, "receive", e)),
        };
        let header = (sample.user_header() as *const CustomHeaderMarker).cast::<Header>();
        let payload = sample.payload();
        let (bytes, len) = (payload.as_ptr().cast::<u8>(), payload.len());
        if len != self.ty.size
            || !(bytes as usize).is_multiple_of(self.ty.align)
            || !header.is_aligned()
        {
            return Err(BusError::Io {
                service: self.topic.to_owned(),
                op: "receive",
                source: format!(
                    "a sample of {len} bytes, not aligned as {} ({} bytes, alignment {}) and its header",
                    self.ty.name, self.ty.size, self.ty.align
                )
                .into(),
            });
        }
        let received = RawReceived {
            _sample: sample,
            header,
            bytes,
            len,
        };
        self.account(received.header());
        Ok(Some(received))
    }

    /// Whether samples are waiting.
    pub fn has_samples(&self) -> Result<bool, BusError> {
        self.port
            .has_samples()
            .map_err(|e| io(self.topic, "poll", e))
    }

    /// Counts a refused sample: the first is kept as text, the 1st, 10th, 100th, ... are
    /// logged as warnings.
    pub fn note_refusal(&mut self, what: impl FnOnce() -> String) {
        self.refused += 1;
        if is_power_of_ten(self.refused) || self.first_refusal.is_none() {
            let text = what();
            if is_power_of_ten(self.refused) {
                tracing::warn!(refused = self.refused, "refused {text}");
            }
            if self.first_refusal.is_none() {
                self.first_refusal = Some(text);
            }
        }
    }

    fn listening(&self, op: &'static str) -> Result<&Listener<ipc::Service>, BusError> {
        self.listener.as_ref().ok_or_else(|| BusError::Io {
            service: self.topic.to_owned(),
            op,
            source: "a passive subscriber has no event listener".into(),
        })
    }

    /// Sleeps until a publisher notifies or `timeout` passes. True if notified or if
    /// samples are already waiting.
    ///
    /// The sleep is a `ppoll` on the listener's socket. iceoryx2's own
    /// `Listener::timed_wait` switches the socket between blocking and non-blocking mode on
    /// every call (four `fcntl` and a `setsockopt` per wake-up, and two `recvfrom` after
    /// it, measured with `strace -c`). Here the socket stays non-blocking, and the
    /// notification that woke the last call is collected (`try_wait`) at the start of the
    /// next one, after the caller has taken its samples: between the wake-up and the data
    /// there is no system call at all. Collecting first and then checking for samples
    /// closes the race with a sample whose notification was merged into the collected one.
    /// (`tests/multiprocess/bus.rs` runs event-mode ping-pong long enough to catch a lost wake-up.)
    pub fn wait(&self, timeout: Duration) -> Result<bool, BusError> {
        use rustix::event::{PollFd, PollFlags, Timespec};
        let listener = self.listening("wait")?;
        // Always collect first: iceoryx2's notifier sends a datagram only
        // when the listener's state is idle, and a collection that races with a notifier
        // can leave the state "notified" with no datagram left. Only a collection resets
        // it; sleeping without one could miss every later notification.
        match listener.try_wait(|_| {}) {
            Ok(_) => {}
            // A signal (SIGINT/SIGTERM) interrupted it: the caller's loop checks its
            // shutdown flag next, so this is an early wake-up, not a failure.
            Err(ListenerWaitError::InterruptSignal) => return Ok(false),
            Err(e) => return Err(io(self.topic, "wait", e)),
        }
        if self.has_samples()? {
            return Ok(true);
        }
        // SAFETY: the descriptor belongs to the listener, which outlives this call.
        let fd = unsafe {
            std::os::fd::BorrowedFd::borrow_raw(listener.file_descriptor().native_handle())
        };
        let mut fds = [PollFd::from_borrowed_fd(fd, PollFlags::IN)];
        let ts = Timespec {
            tv_sec: timeout.as_secs().min(i64::MAX as u64) as i64,
            tv_nsec: i64::from(timeout.subsec_nanos()),
        };
        match rustix::event::poll(&mut fds, Some(&ts)) {
            Ok(0) => Ok(false),
            Ok(_) => Ok(true),
            Err(rustix::io::Errno::INTR) => Ok(false),
            Err(e) => Err(io(self.topic, "wait", e)),
        }
    }

    /// Polls for up to `spin` (yielding the core between polls), then sleeps on the event
    /// for up to `timeout`. True if data is there or a publisher notified.
    pub fn wait_hybrid(&self, spin: Duration, timeout: Duration) -> Result<bool, BusError> {
        let clock = crate::clock::Monotonic::start();
        while clock.elapsed() < spin {
            if self.has_samples()? {
                return Ok(true);
            }
            std::thread::yield_now();
        }
        self.wait(timeout)
    }

    /// Drops pending notifications without waiting.
    pub fn clear_notifications(&self) -> Result<(), BusError> {
        self.listening("wait")?
            .try_wait(|_| {})
            .map_err(|e| io(self.topic, "wait", e))?;
        Ok(())
    }

    /// The event listener (to attach to a `WaitSet`); `None` for a passive subscriber.
    pub fn listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }
}
