//! The typed bus: an iceoryx2 node in a run's own namespace, typed publishers and subscribers.
//!
//! A [`Bus`] is one process's attachment to one run. The run id becomes the iceoryx2 file
//! prefix, so two runs (or two tests) on one machine never see each other's services.
//! [`Publisher::send`] stamps every sample with a [`Header`] (sequence, tick, time, source)
//! and notifies the companion event service; [`Subscriber`] counts sequence gaps as lost
//! samples and can sleep on the event until data arrives.

use std::time::Duration;

use std::marker::PhantomData;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::service::static_config::message_type_details::TypeVariant;

pub use crate::raw::{MAX_SOURCES, PayloadType, RawPublisher, RawReceived, RawSubscriber};

use rop_contracts::msg::{Header, Message, source_id};
use rop_contracts::names::Topic;

/// Boxed iceoryx2 error cause (its many error enums all implement `Error`).
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Errors of the bus layer. Each names the run or the service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The run id cannot be used as a file-name prefix.
    #[error("invalid run id {run:?}: {reason}")]
    InvalidRunId {
        /// The run id given.
        run: String,
        /// Why it is refused.
        reason: &'static str,
    },
    /// The directory of the user's runs cannot be made or is not private
    /// ([`crate::root`]).
    #[error("{0}")]
    Root(String),
    /// The process name is not a valid iceoryx2 node name.
    #[error("invalid process name {name:?}")]
    InvalidName {
        /// The name given.
        name: String,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create the bus node {name:?} in run {run:?}")]
    Node {
        /// Run id.
        run: String,
        /// Process name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: Cause,
    },
    /// The service exists with another message type or size: refused, never misread.
    #[error("service {service:?} carries {found}, not {expected} ({expected_size} bytes): refused")]
    IncompatibleType {
        /// Service name.
        service: String,
        /// The type this process expects.
        expected: &'static str,
        /// Its size in bytes.
        expected_size: usize,
        /// What the service really carries, as far as it can be read.
        found: String,
    },
    /// A service could not be opened or created.
    #[error("cannot open service {service:?} ({pattern})")]
    Service {
        /// Service name.
        service: String,
        /// `publish-subscribe` or `event`.
        pattern: &'static str,
        /// iceoryx2's reason.
        #[source]
        source: Cause,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create the {port} on service {service:?}")]
    Port {
        /// Service name.
        service: String,
        /// Which port.
        port: &'static str,
        /// iceoryx2's reason.
        #[source]
        source: Cause,
    },
    /// The services of the run could not be listed.
    #[error("cannot list the services of the run")]
    List(#[source] Cause),
    /// A wait set could not be made or a listener attached to it.
    #[error("wait set: {0}")]
    Wait(String),
    /// Sending, receiving, notifying or waiting failed.
    #[error("{op} failed on service {service:?}")]
    Io {
        /// Service name.
        service: String,
        /// Which operation.
        op: &'static str,
        /// iceoryx2's reason.
        #[source]
        source: Cause,
    },
}

/// A run's namespace: a validated id used as the iceoryx2 file prefix.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunId(String);

impl RunId {
    /// Longest run id accepted (the prefix is part of every file name).
    pub const MAX_LEN: usize = 48;

    /// Validates a run id: 1 to 48 of `[A-Za-z0-9_-]`.
    pub fn new(run: &str) -> Result<Self, BusError> {
        let bad = |reason| BusError::InvalidRunId {
            run: run.to_owned(),
            reason,
        };
        if run.is_empty() {
            return Err(bad("it is empty"));
        }
        if run.len() > Self::MAX_LEN {
            return Err(bad("it is longer than 48 characters"));
        }
        if !run
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(bad("only letters, digits, '_' and '-' are allowed"));
        }
        Ok(Self(run.to_owned()))
    }

    /// A run id nobody else can guess ([`crate::root::fresh_run_id`]).
    pub fn fresh() -> Result<Self, BusError> {
        Self::new(&crate::root::fresh_run_id().map_err(BusError::Root)?)
    }

    /// The run id as given.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The iceoryx2 file prefix of this run: every file it creates starts with this.
    pub fn prefix(&self) -> String {
        format!("rop_{}_", self.0)
    }

    /// The iceoryx2 configuration of this run: default settings, own prefix and root
    /// path, and an expired-connection buffer of [`EXPIRED_CONNECTIONS`].
    pub fn config(&self) -> Result<Config, BusError> {
        let mut config = Config::default();
        config
            .defaults
            .publish_subscribe
            .subscriber_expired_connection_buffer = EXPIRED_CONNECTIONS;
        let root = iox_root().map_err(BusError::Root)?;
        config
            .global
            .set_root_path(
                &Path::new(root.as_bytes()).map_err(|_| BusError::InvalidRunId {
                    run: self.0.clone(),
                    reason: "ROP_IOX_ROOT is not a valid iceoryx2 root path",
                })?,
            );
        config.global.prefix =
            FileName::new(self.prefix().as_bytes()).map_err(|_| BusError::InvalidRunId {
                run: self.0.clone(),
                reason: "not a valid file name",
            })?;
        Ok(config)
    }
}

/// Connections a subscriber keeps after their publisher left, until it has read what they
/// still hold: the most publishers any rop service admits ([`rop_contracts::names::MAX_PARTICIPANTS`],
/// the clock acknowledgements), so that every publisher of a service may leave with unread
/// samples and none is lost (`every_publisher_may_leave_with_unread_samples`).
///
/// iceoryx2's default is 128, and every `receive` and `has_samples` that finds nothing walks
/// that many slots plus one per possible publisher, even when no publisher ever left; the
/// waiting lockstep processes do that on every poll. Criterion `bus_receive`: 42 ns against
/// 66 ns per empty `receive`; a whole run does not show it beyond the noise.
pub const EXPIRED_CONNECTIONS: usize = rop_contracts::names::MAX_PARTICIPANTS;

pub use crate::root::iox_root;

impl std::fmt::Display for RunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// When a sample was published: tick and time, put into its [`Header`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stamp {
    /// Lockstep tick (or loop count in real time).
    pub tick: u64,
    /// Simulated or monotonic time, ns.
    pub time_ns: u64,
}

/// One process's attachment to a run's bus.
pub struct Bus {
    node: Node<ipc::Service>,
    config: Config,
    run: RunId,
    name: String,
    source: u64,
}

impl std::fmt::Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bus")
            .field("run", &self.run)
            .field("name", &self.name)
            .finish()
    }
}

impl Bus {
    /// Joins run `run` as process `name` (the node name others see, e.g. in `rop top`).
    pub fn new(run: &RunId, name: &str) -> Result<Self, BusError> {
        let config = run.config()?;
        let node_name = NodeName::new(name).map_err(|_| BusError::InvalidName {
            name: name.to_owned(),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            // rop handles SIGINT/SIGTERM itself (crate::runtime::Shutdown) so every process
            // leaves through the same clean path.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| BusError::Node {
                run: run.as_str().to_owned(),
                name: name.to_owned(),
                source: Box::new(e),
            })?;
        Ok(Self {
            node,
            config,
            run: run.clone(),
            name: name.to_owned(),
            source: source_id(name),
        })
    }

    /// The run this bus belongs to.
    pub fn run(&self) -> &RunId {
        &self.run
    }

    /// This process's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// This process's stable source id (see [`source_id`]).
    pub fn source(&self) -> u64 {
        self.source
    }

    /// The iceoryx2 configuration of the run.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The underlying iceoryx2 node.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// `name` as an iceoryx2 service name.
    pub(crate) fn service_name(name: &str) -> Result<ServiceName, BusError> {
        ServiceName::new(name).map_err(|e| BusError::Service {
            service: name.to_owned(),
            pattern: "name",
            source: Box::new(e),
        })
    }

    /// What an existing service really carries, for error messages.
    pub(crate) fn describe_existing(&self, name: &str) -> String {
        let Ok(sn) = ServiceName::new(name) else {
            return "an unreadable type".into();
        };
        match ipc::Service::details(&sn, &self.config, MessagingPattern::PublishSubscribe) {
            Ok(Some(d)) => {
                let t = d.static_details.publish_subscribe().message_type_details();
                let kind = match t.payload.variant() {
                    TypeVariant::FixedSize => "",
                    TypeVariant::Dynamic => " (slice)",
                };
                format!(
                    "{}{kind} ({} bytes, user header {} of {} bytes)",
                    t.payload.type_name(),
                    t.payload.size(),
                    t.user_header.type_name(),
                    t.user_header.size()
                )
            }
            _ => "another type".into(),
        }
    }

    /// The companion event service of the service `name`, opened or created with `q`.
    pub fn event(
        &self,
        name: &str,
        q: rop_contracts::names::Qos,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BusError> {
        self.node
            .service_builder(&Self::service_name(name)?)
            .event()
            .max_notifiers(q.publishers)
            .max_listeners(q.subscribers)
            .max_nodes(q.nodes)
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: name.to_owned(),
                pattern: "event",
                source: Box::new(e),
            })
    }

    /// A typed publisher on `topic` that notifies listeners after every send.
    pub fn publisher<T: Message>(&self, topic: &Topic<T>) -> Result<Publisher<T>, BusError> {
        Ok(Publisher {
            raw: self.raw_publisher(topic.name, &PayloadType::of::<T>(), topic.qos)?,
            _t: PhantomData,
        })
    }

    /// A typed subscriber on `topic` with its event listener.
    pub fn subscriber<T: Message>(&self, topic: &Topic<T>) -> Result<Subscriber<T>, BusError> {
        Ok(Subscriber {
            raw: self.raw_subscriber(topic.name, &PayloadType::of::<T>(), topic.qos, true)?,
            pending: Vec::new(),
        })
    }
}

/// A typed publisher: stamps, sends, notifies (a [`RawPublisher`] of `T`).
pub struct Publisher<T: Message> {
    raw: RawPublisher,
    _t: PhantomData<fn(&T)>,
}

impl<T: Message> Publisher<T> {
    /// Whether `send` notifies listeners (on by default). Lockstep participants wake on
    /// the clock tick and may switch data notifications off to save a system call.
    pub fn set_notify(&mut self, on: bool) {
        self.raw.set_notify(on);
    }

    /// Service name.
    pub fn topic(&self) -> &'static str {
        self.raw.topic()
    }

    /// Samples sent so far.
    pub fn sent(&self) -> u64 {
        self.raw.sent()
    }

    /// Sends a copy of `value` (one copy, straight into shared memory).
    pub fn send(&mut self, stamp: Stamp, value: &T) -> Result<(), BusError> {
        self.raw.send(stamp, bytemuck::bytes_of(value))
    }

    /// Builds the sample in place in shared memory: `fill` gets a zeroed payload.
    /// For large messages (a whole [`rop_contracts::msg::PlannedSegment`]) this avoids a stack copy.
    pub fn send_with(&mut self, stamp: Stamp, fill: impl FnOnce(&mut T)) -> Result<(), BusError> {
        let mut fill = Some(fill);
        self.raw.send_with(stamp, &mut |bytes| {
            // The raw port lends exactly size_of::<T>() bytes aligned for T (checked there).
            if let (Some(f), Ok(value)) = (fill.take(), bytemuck::try_from_bytes_mut(bytes)) {
                f(value)
            }
        })
    }

    /// Connects to subscribers that appeared since the last send.
    pub fn update_connections(&self) -> Result<(), BusError> {
        self.raw.update_connections()
    }
}

/// A received sample, read in place from shared memory.
pub struct Received<T: Message> {
    raw: RawReceived,
    _t: PhantomData<fn() -> T>,
}

impl<T: Message> Received<T> {
    /// Wraps a raw sample of `T`'s service.
    pub(crate) fn new(raw: RawReceived) -> Self {
        Self {
            raw,
            _t: PhantomData,
        }
    }

    /// The rop header.
    pub fn header(&self) -> &Header {
        self.raw.header()
    }

    /// The payload, in shared memory.
    pub fn payload(&self) -> &T {
        // The raw subscriber checked the size and alignment of every sample against T's
        // (the service's payload type) when it received it: this cast cannot fail.
        bytemuck::from_bytes(self.raw.bytes())
    }
}

impl<T: Message> std::ops::Deref for Received<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.payload()
    }
}

/// What a process reports of one of its inputs (see `rop_procs`'s `input_report`).
pub trait InputStats {
    /// Service name.
    fn topic(&self) -> &'static str;
    /// Samples lost (sequence gaps).
    fn lost(&self) -> u64;
    /// Samples refused by their type's check.
    fn refused(&self) -> u64;
    /// The first refused sample and its defect.
    fn first_refusal(&self) -> Option<&str>;
}

/// `refused` counts what [`Subscriber::take_before`] dropped; `topic` and `lost` are the
/// subscriber's own.
impl<T: Message> InputStats for Subscriber<T> {
    fn topic(&self) -> &'static str {
        self.raw.topic()
    }
    fn lost(&self) -> u64 {
        self.raw.lost()
    }
    fn refused(&self) -> u64 {
        self.raw.refused()
    }
    fn first_refusal(&self) -> Option<&str> {
        self.raw.first_refusal()
    }
}

/// A typed subscriber with gap counting and an event listener to sleep on (a
/// [`RawSubscriber`] of `T`).
pub struct Subscriber<T: Message> {
    raw: RawSubscriber,
    pending: Vec<(Header, T)>,
}

impl<T: Message> Subscriber<T> {
    /// Service name.
    pub fn topic(&self) -> &'static str {
        self.raw.topic()
    }

    /// Samples lost so far (gaps in a publisher's sequence).
    pub fn lost(&self) -> u64 {
        self.raw.lost()
    }

    /// Samples received so far.
    pub fn received(&self) -> u64 {
        self.raw.received()
    }

    /// Takes the next sample, if any, zero-copy.
    pub fn receive(&mut self) -> Result<Option<Received<T>>, BusError> {
        Ok(self.raw.receive()?.map(Received::new))
    }

    /// Lockstep delivery: every sample published before tick `tick`, in a canonical order
    /// (tick, source, seq) that does not depend on how the OS scheduled the publishers.
    /// Samples of tick `tick` or later stay pending for a later call; a sample stamped more
    /// than one tick ahead (no participant can publish it in a lockstep run) is refused and
    /// counted as [`InputStats::refused`], so it neither wins every later tick nor waits
    /// for ever. `tick = u64::MAX` (real time) delivers every sample, whatever its stamp.
    pub fn drain_before(&mut self, tick: u64, out: &mut Vec<(Header, T)>) -> Result<(), BusError> {
        let everything = tick == u64::MAX;
        while let Some(s) = self.receive()? {
            let h = *s.header();
            if !everything && h.tick > tick.saturating_add(1) {
                let topic = self.raw.topic();
                self.raw.note_refusal(|| {
                    format!(
                        "{topic}: sample {} of source {:#018x}: stamped tick {}, more than one \
                         tick ahead of the run's tick {tick}",
                        h.seq, h.source, h.tick
                    )
                });
                continue;
            }
            self.pending.push((h, *s.payload()));
        }
        let mut i = 0;
        while i < self.pending.len() {
            if everything || self.pending[i].0.tick < tick {
                out.push(self.pending.swap_remove(i));
            } else {
                i += 1;
            }
        }
        out.sort_by_key(|(h, _)| (h.tick, h.source, h.seq));
        Ok(())
    }

    /// [`drain_before`](Self::drain_before), keeping only the samples a process may act
    /// on ([`Message::check`]). A refused sample is as if never received: it is counted
    /// ([`InputStats::refused`]), the first is kept as text
    /// ([`InputStats::first_refusal`]), and the 1st, 10th, 100th, ... are
    /// logged as warnings. Only what this call appends to `out` is checked.
    pub fn take_before(&mut self, tick: u64, out: &mut Vec<(Header, T)>) -> Result<(), BusError> {
        let start = out.len();
        self.drain_before(tick, out)?;
        let mut i = 0;
        let mut refusals = Vec::new();
        out.retain(|(h, m)| {
            i += 1;
            if i <= start {
                return true;
            }
            match m.check() {
                Ok(()) => true,
                Err(d) => {
                    refusals.push((*h, d.to_string()));
                    false
                }
            }
        });
        for (h, d) in refusals {
            let topic = self.raw.topic();
            self.raw.note_refusal(|| {
                format!(
                    "{topic}: sample {} of source {:#018x} (tick {}): {d}",
                    h.seq, h.source, h.tick
                )
            });
        }
        Ok(())
    }

    /// Sleeps until a publisher notifies or `timeout` passes (see [`RawSubscriber::wait`]).
    /// True if notified or if samples are already waiting.
    pub fn wait(&self, timeout: Duration) -> Result<bool, BusError> {
        self.raw.wait(timeout)
    }

    /// Polls for up to `spin` (yielding the core between polls), then sleeps on the event
    /// for up to `timeout`. True if data is there or a publisher notified.
    pub fn wait_hybrid(&self, spin: Duration, timeout: Duration) -> Result<bool, BusError> {
        self.raw.wait_hybrid(spin, timeout)
    }

    /// Drops pending notifications without waiting.
    pub fn clear_notifications(&self) -> Result<(), BusError> {
        self.raw.clear_notifications()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raw::is_power_of_ten;
    use rop_contracts::msg::{AckKind, ClockAck};
    use rop_contracts::names::{CLOCK_ACK, MAX_PARTICIPANTS};

    #[test]
    fn every_publisher_may_leave_with_unread_samples() {
        // The clock acknowledgements admit the most publishers of any service: all of them
        // send and leave before the one subscriber reads; it must still get every sample.
        let run = RunId::new(&format!("expired-{}", std::process::id())).expect("run id");
        let config = run.config().expect("config");
        let slots = {
            let bus = Bus::new(&run, "expired").expect("bus");
            let mut sub = bus.subscriber(&CLOCK_ACK).expect("subscriber");
            let mut pubs: Vec<_> = (0..MAX_PARTICIPANTS)
                .map(|_| bus.publisher(&CLOCK_ACK).expect("publisher"))
                .collect();
            assert!(sub.receive().expect("connect").is_none());
            for (slot, p) in pubs.iter_mut().enumerate() {
                let ack = ClockAck {
                    tick: 7,
                    slot: slot as u32,
                    kind: AckKind::Leave as u32,
                };
                p.send(
                    Stamp {
                        tick: 7,
                        time_ns: 0,
                    },
                    &ack,
                )
                .expect("send");
            }
            drop(pubs);
            let mut slots = Vec::new();
            while let Some(a) = sub.receive().expect("receive") {
                slots.push(a.payload().slot);
            }
            slots.sort_unstable();
            slots
        };
        crate::health::remove_run_domain(&config).expect("run domain");
        let left = crate::health::leftovers(&config);
        assert!(left.is_empty(), "left behind: {left:?}");
        let all: Vec<u32> = (0..MAX_PARTICIPANTS as u32).collect();
        assert_eq!(slots, all, "samples of publishers that left were lost");
    }

    #[test]
    fn take_before_refuses_malformed_samples_and_counts_them() {
        use rop_contracts::msg::ActuatorCmd;
        use rop_contracts::names::ACTUATORS;
        let run = RunId::new(&format!("refuse-{}", std::process::id())).expect("run id");
        let config = run.config().expect("config");
        let (got, refused, first) = {
            let bus = Bus::new(&run, "refuse").expect("bus");
            let mut sub = bus.subscriber(&ACTUATORS).expect("subscriber");
            let mut publ = bus.publisher(&ACTUATORS).expect("publisher");
            assert!(sub.receive().expect("connect").is_none());
            let values = [0.1, f64::NAN, 0.2, f64::INFINITY, 0.3];
            for (tick, e) in values.iter().enumerate() {
                let cmd = ActuatorCmd {
                    time_s: tick as f64,
                    elevator_rad: *e,
                    ..Default::default()
                };
                let stamp = Stamp {
                    tick: tick as u64,
                    time_ns: 0,
                };
                publ.send(stamp, &cmd).expect("send");
            }
            let mut out = Vec::new();
            sub.take_before(3, &mut out).expect("take");
            assert_eq!(sub.refused(), 1, "tick 1 refused, tick 3 not yet due");
            sub.take_before(u64::MAX, &mut out).expect("take");
            let got: Vec<f64> = out.iter().map(|(_, c)| c.elevator_rad).collect();
            (got, sub.refused(), sub.first_refusal().map(str::to_owned))
        };
        crate::health::remove_run_domain(&config).expect("run domain");
        assert_eq!(got, [0.1, 0.2, 0.3], "the good ones, in order");
        assert_eq!(refused, 2);
        let first = first.expect("the first refusal is kept");
        assert!(
            first.starts_with("rop/vehicle/actuators: sample 2 of source")
                && first.ends_with("(tick 1): elevator_rad = NaN: not a finite number"),
            "{first}"
        );
        assert!([1, 10, 100, 1000].into_iter().all(is_power_of_ten));
        assert!(![0, 2, 11, 20, 101, 110].into_iter().any(is_power_of_ten));
    }

    #[test]
    fn a_sample_from_beyond_the_next_tick_is_refused_in_lockstep_and_delivered_in_real_time() {
        use rop_contracts::msg::ActuatorCmd;
        use rop_contracts::names::ACTUATORS;
        let run = RunId::new(&format!("future-{}", std::process::id())).expect("run id");
        let config = run.config().expect("config");
        let (lockstep, refused, first, later, realtime) = {
            let bus = Bus::new(&run, "future").expect("bus");
            let mut sub = bus.subscriber(&ACTUATORS).expect("subscriber");
            let mut rt = bus.subscriber(&ACTUATORS).expect("subscriber");
            let mut publ = bus.publisher(&ACTUATORS).expect("publisher");
            assert!(sub.receive().expect("connect").is_none());
            assert!(rt.receive().expect("connect").is_none());
            for tick in [2, 4, 9, u64::MAX] {
                let cmd = ActuatorCmd {
                    time_s: 1.0,
                    ..Default::default()
                };
                publ.send(Stamp { tick, time_ns: 0 }, &cmd).expect("send");
            }
            let mut out = Vec::new();
            sub.take_before(3, &mut out).expect("take");
            let lockstep: Vec<u64> = out.iter().map(|(h, _)| h.tick).collect();
            let refused = sub.refused();
            let first = sub.first_refusal().map(str::to_owned);
            // Tick 4 was one ahead: kept for tick 5. Nothing else waits.
            out.clear();
            sub.take_before(1_000, &mut out).expect("take");
            let later: Vec<u64> = out.iter().map(|(h, _)| h.tick).collect();
            out.clear();
            rt.take_before(u64::MAX, &mut out).expect("take");
            let realtime: Vec<u64> = out.iter().map(|(h, _)| h.tick).collect();
            (lockstep, refused, first, later, realtime)
        };
        crate::health::remove_run_domain(&config).expect("run domain");
        assert_eq!(lockstep, [2]);
        assert_eq!(
            refused, 2,
            "ticks 9 and u64::MAX are more than one tick ahead of 3"
        );
        let first = first.expect("kept");
        assert!(
            first.contains("stamped tick 9, more than one tick ahead of the run's tick 3"),
            "{first}"
        );
        assert_eq!(later, [4]);
        assert_eq!(realtime, [2, 4, 9, u64::MAX], "real time takes every stamp");
    }
}
