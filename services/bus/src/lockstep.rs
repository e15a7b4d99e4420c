//! Lockstep: simulated time advances only when every participant has finished the tick.
//!
//! The clock master publishes [`ClockTick`] k, does its own work for tick k, then waits for
//! a [`ClockAck`] `Done(k)` from every live participant before it publishes tick k+1. What a
//! process publishes in tick k carries `tick = k` in its header and is consumed by the others
//! from tick k+1 on ([`crate::bus::Subscriber::drain_before`]), in a canonical order: so a run
//! gives the same result however the OS schedules the processes.
//!
//! Participants join by sending `Join` (repeated until the first tick arrives, so start-up
//! order does not matter). A participant that dies is found through iceoryx2's node liveness
//! whenever the master has waited [`DEAD_CHECK`] without progress: it is dropped from the
//! live set (announced to everybody in [`ClockTick::live_mask`]), its resources are cleaned,
//! and the run goes on.
//!
//! A participant may also join *lagging* ([`Lagging`], `JoinLagged` with a lag bound L): the
//! master then runs at most L ticks ahead of its last `Done` instead of waiting for it every
//! tick, and wakes it on the [`CLOCK_WAKE`] event every L/2 ticks (it listens to nothing
//! else of the clock). The recorder is such a participant: it drains every service on each
//! wake-up, so what it has not read yet is at most L+1 ticks of samples, which every
//! service's buffer holds (see [`rop_contracts::names::MAX_LAG_TICKS`]).

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use crate::bus::{Bus, BusError, Publisher, Stamp, Subscriber};
use crate::clock::Monotonic;
use crate::health::{HealthError, live_node_names, reap_dead_nodes};
use crate::passive::{self, Passive};
use crate::shutdown::Shutdown;
use rop_contracts::msg::clock::TICK_FLAG_STOP;
use rop_contracts::msg::{AckKind, ClockAck, ClockTick, source_id};
use rop_contracts::names::{
    CLOCK_ACK, CLOCK_TICK, CLOCK_WAKE, CLOCK_WAKE_QOS, MAX_LAG_TICKS, MAX_PARTICIPANTS,
};

/// How long a hybrid wait polls before it sleeps on the event.
pub const HYBRID_SPIN: Duration = Duration::from_micros(50);
/// How long the master waits without progress before it checks for dead participants.
pub const DEAD_CHECK: Duration = Duration::from_millis(20);
/// How often a participant repeats `Join` until the first tick comes.
const JOIN_REPEAT: Duration = Duration::from_millis(20);
/// How long a participant waits for ticks before it checks that the master is alive.
const MASTER_CHECK: Duration = Duration::from_millis(250);

/// How a lockstep process waits for the others.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum WaitMode {
    /// Sleep on iceoryx2 event notifications.
    Event,
    /// Poll for up to [`HYBRID_SPIN`] (yielding the core), then sleep on the event
    /// (default: near-polling latency when the others answer quickly, no busy CPU otherwise).
    #[default]
    Hybrid,
    /// Spin on the subscriber, yielding the core between polls (lowest latency; burns CPU).
    Poll,
}

/// Errors of the lockstep protocol.
#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    /// Bus failure.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// Liveness check failure.
    #[error(transparent)]
    Health(#[from] HealthError),
    /// Not every expected participant joined in time.
    #[error("lockstep participants {missing:?} did not join within {waited:?}")]
    JoinTimeout {
        /// Slots that did not join.
        missing: Vec<u32>,
        /// How long the master waited.
        waited: Duration,
    },
    /// A slot number outside 0..64.
    #[error("lockstep slot {slot} is out of range (0..{MAX_PARTICIPANTS})")]
    BadSlot {
        /// The slot given.
        slot: u32,
    },
    /// A lagging participant asked for a lag bound outside `1..=MAX_LAG_TICKS` (the service
    /// buffers hold no more than that many ticks of samples).
    #[error("lockstep slot {slot}: a lag bound of {lag} ticks is outside 1..={MAX_LAG_TICKS}")]
    BadLag {
        /// The slot.
        slot: u32,
        /// The bound asked for.
        lag: u64,
    },
    /// Two processes claimed one slot.
    #[error("lockstep slot {slot} claimed by two processes")]
    SlotTaken {
        /// The slot.
        slot: u32,
    },
    /// The clock master died or left without a stop tick.
    #[error("the lockstep clock master is gone (no ticks, node not alive)")]
    MasterGone,
    /// SIGINT/SIGTERM arrived while waiting.
    #[error("interrupted by a termination request")]
    Interrupted,
}

/// A participant that left the run during a tick.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Departure {
    /// Its slot.
    pub slot: u32,
    /// Tick during which it was found gone.
    pub tick: u64,
    /// True if it died (found dead), false if it left with `Leave`.
    pub died: bool,
}

type WakeService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Opens (or creates) the [`CLOCK_WAKE`] event service.
fn wake_service(bus: &Bus) -> Result<WakeService, LockstepError> {
    let q = CLOCK_WAKE_QOS;
    let err = |e: Box<dyn std::error::Error + Send + Sync>| BusError::Service {
        service: CLOCK_WAKE.to_owned(),
        pattern: "event",
        source: e,
    };
    let name = ServiceName::new(CLOCK_WAKE).map_err(|e| err(Box::new(e)))?;
    Ok(bus
        .node()
        .service_builder(&name)
        .event()
        .max_notifiers(q.publishers)
        .max_listeners(q.subscribers)
        .max_nodes(q.nodes)
        .open_or_create()
        .map_err(|e| err(Box::new(e)))?)
}

/// The listener a lagging participant sleeps on: the master notifies it every L/2 ticks
/// and on the stop tick (attach it to a `WaitSet` with whatever else the process waits on).
pub fn wake_listener(bus: &Bus) -> Result<Listener<ipc::Service>, LockstepError> {
    Ok(wake_service(bus)?
        .listener_builder()
        .create()
        .map_err(|e| BusError::Port {
            service: CLOCK_WAKE.to_owned(),
            port: "listener",
            source: Box::new(e),
        })?)
}

/// The slots `0..slots` but `own`, as a mask (the participants a late joiner waits for).
pub fn join_mask(own: u32, slots: u32) -> u64 {
    (0..slots.min(64))
        .filter(|s| *s != own)
        .fold(0, |m, s| m | (1u64 << s))
}

/// Waits (at most 30 s) until every participant in `want` (a [`join_mask`]) has sent
/// `Join` on `acks`, calling `meanwhile` between looks: it sets up whatever the joiner
/// needs while the others start, and returns true when it did some work (look again at
/// once) or false (sleep a millisecond on the acknowledgements first). A process that joins
/// lagging (the recorder, a lockstep run's bridge) subscribes to the services the others
/// create this way, and joins once they all have. `Ok(false)` if `stopped` said so first.
pub fn await_joins<E: From<LockstepError> + From<BusError>>(
    acks: &mut Subscriber<ClockAck>,
    want: u64,
    stopped: impl Fn() -> bool,
    mut meanwhile: impl FnMut() -> Result<bool, E>,
) -> Result<bool, E> {
    let mut seen = 0u64;
    let clock = Monotonic::start();
    loop {
        while let Some(a) = acks.receive()? {
            let a = *a.payload();
            if a.kind == AckKind::Join as u32 && a.slot < 64 {
                seen |= 1u64 << a.slot;
            }
        }
        if seen & want == want {
            return Ok(true);
        }
        if stopped() {
            return Ok(false);
        }
        if clock.elapsed() > Duration::from_secs(30) {
            return Err(LockstepError::JoinTimeout {
                missing: slots_of(want & !seen).collect(),
                waited: clock.elapsed(),
            }
            .into());
        }
        if !meanwhile()? {
            acks.wait(Duration::from_millis(1))?;
        }
    }
}

/// The lockstep clock master.
pub struct Master {
    tick_pub: Publisher<ClockTick>,
    ack_sub: Subscriber<ClockAck>,
    wake_service: WakeService,
    config: iceoryx2::config::Config,
    mode: WaitMode,
    dt_ns: u64,
    next_tick: u64,
    expected: u64,
    live: u64,
    sources: [u64; MAX_PARTICIPANTS],
    /// Per slot: how many ticks the master may run ahead of its last `Done` (1: none).
    lag: [u64; MAX_PARTICIPANTS],
    /// Per slot: the highest tick acknowledged `Done`, plus one (0: none yet).
    acked: [u64; MAX_PARTICIPANTS],
    /// Slots that joined lagging.
    lagging: u64,
    /// Wake lagging participants on ticks that are multiples of this.
    wake_every: u64,
    /// Notifier of [`CLOCK_WAKE`], made when the first lagging participant joins.
    wake: Option<Notifier<ipc::Service>>,
    departures: Vec<Departure>,
}

fn bit(slot: u32) -> u64 {
    1u64 << slot
}

/// The slots set in `mask`, lowest first (no allocation: the master's wait loop asks
/// this on every poll).
fn slots_of(mask: u64) -> impl Iterator<Item = u32> {
    let mut rest = mask;
    std::iter::from_fn(move || {
        (rest != 0).then(|| {
            let slot = rest.trailing_zeros();
            rest &= rest - 1;
            slot
        })
    })
}

impl Master {
    /// A master for participants in slots `0..participants`, ticking by `dt_ns`.
    pub fn new(
        bus: &Bus,
        participants: u32,
        dt_ns: u64,
        mode: WaitMode,
    ) -> Result<Self, LockstepError> {
        if participants as usize > MAX_PARTICIPANTS {
            return Err(LockstepError::BadSlot { slot: participants });
        }
        let expected = if participants == 64 {
            u64::MAX
        } else {
            (1u64 << participants) - 1
        };
        let mut tick_pub = bus.publisher(&CLOCK_TICK)?;
        // In polling runs nobody sleeps on the event, so nobody must be notified (an
        // unread notification queue would only fill up).
        tick_pub.set_notify(mode != WaitMode::Poll);
        Ok(Self {
            tick_pub,
            ack_sub: bus.subscriber(&CLOCK_ACK)?,
            wake_service: wake_service(bus)?,
            config: bus.config().clone(),
            mode,
            dt_ns,
            next_tick: 0,
            expected,
            live: 0,
            sources: [0; MAX_PARTICIPANTS],
            lag: [1; MAX_PARTICIPANTS],
            acked: [0; MAX_PARTICIPANTS],
            lagging: 0,
            wake_every: 1,
            wake: None,
            departures: Vec::new(),
        })
    }

    /// Whether `slot` is done enough with tick `k` for tick `k + 1` to begin: it
    /// acknowledged tick `k` (lag 1), or one no more than `lag - 1` ticks before it
    /// (`acked` is the tick acknowledged plus one).
    fn satisfied(&self, slot: u32, k: u64) -> bool {
        let s = slot as usize;
        self.acked[s] + self.lag[s] > k + 1
    }

    fn join_lagged(&mut self, slot: u32, lag: u64) -> Result<(), LockstepError> {
        if !(1..=MAX_LAG_TICKS).contains(&lag) {
            return Err(LockstepError::BadLag { slot, lag });
        }
        self.lag[slot as usize] = lag;
        self.lagging |= bit(slot);
        self.wake_every = slots_of(self.lagging)
            .map(|s| (self.lag[s as usize] / 2).max(1))
            .min()
            .unwrap_or(1);
        if self.wake.is_none() {
            let n = self.wake_service.notifier_builder().create();
            self.wake = Some(n.map_err(|e| BusError::Port {
                service: CLOCK_WAKE.to_owned(),
                port: "notifier",
                source: Box::new(e),
            })?);
        }
        Ok(())
    }

    fn wake_lagging(&self) -> Result<(), LockstepError> {
        if let Some(w) = &self.wake
            && self.live & self.lagging != 0
        {
            w.notify().map_err(|e| BusError::Io {
                service: CLOCK_WAKE.to_owned(),
                op: "notify",
                source: Box::new(e),
            })?;
        }
        Ok(())
    }

    /// Waits until every expected participant has joined.
    pub fn wait_join(
        &mut self,
        timeout: Duration,
        shutdown: &Shutdown,
    ) -> Result<(), LockstepError> {
        let clock = Monotonic::start();
        while self.live != self.expected {
            self.read_acks()?;
            if self.live == self.expected {
                break;
            }
            if shutdown.requested() {
                return Err(LockstepError::Interrupted);
            }
            if clock.elapsed() > timeout {
                return Err(LockstepError::JoinTimeout {
                    missing: slots_of(self.expected & !self.live).collect(),
                    waited: timeout,
                });
            }
            self.ack_sub.wait(Duration::from_millis(10))?;
        }
        Ok(())
    }

    /// Reads acknowledgements: joins, `Done`s (up to the current tick) and leaves.
    fn read_acks(&mut self) -> Result<(), LockstepError> {
        while let Some(a) = self.ack_sub.receive()? {
            let slot = a.slot;
            if slot as usize >= MAX_PARTICIPANTS {
                continue;
            }
            match AckKind::from_u32(a.kind) {
                Some(kind @ (AckKind::Join | AckKind::JoinLagged)) => {
                    let (src, lag) = (a.header().source, a.tick);
                    let s = &mut self.sources[slot as usize];
                    if *s != 0 && *s != src {
                        return Err(LockstepError::SlotTaken { slot });
                    }
                    *s = src;
                    if self.next_tick == 0 && self.expected & bit(slot) != 0 {
                        self.live |= bit(slot);
                        if kind == AckKind::JoinLagged {
                            self.join_lagged(slot, lag)?;
                        }
                    }
                }
                Some(AckKind::Done) if a.tick <= self.next_tick => {
                    let s = &mut self.acked[slot as usize];
                    *s = (*s).max(a.tick + 1);
                }
                Some(AckKind::Leave) if self.live & bit(slot) != 0 => {
                    self.live &= !bit(slot);
                    self.departures.push(Departure {
                        slot,
                        tick: self.next_tick,
                        died: false,
                    });
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Publishes the next tick; the master then does its own work for it.
    pub fn begin(&mut self) -> Result<ClockTick, LockstepError> {
        self.publish(0)
    }

    fn publish(&mut self, flags: u64) -> Result<ClockTick, LockstepError> {
        let k = self.next_tick;
        let t = ClockTick {
            tick: k,
            time_ns: k.saturating_mul(self.dt_ns),
            dt_ns: self.dt_ns,
            live_mask: self.live,
            flags,
        };
        self.tick_pub.send(
            Stamp {
                tick: k,
                time_ns: t.time_ns,
            },
            &t,
        )?;
        if k.is_multiple_of(self.wake_every) || flags & TICK_FLAG_STOP != 0 {
            self.wake_lagging()?;
        }
        Ok(t)
    }

    /// Waits until every live participant finished the current tick, then advances.
    /// Participants found dead meanwhile are dropped and cleaned; see [`Self::departures`].
    pub fn end(&mut self, shutdown: &Shutdown) -> Result<(), LockstepError> {
        let k = self.next_tick;
        let mut idle = Monotonic::start();
        loop {
            self.read_acks()?;
            let waiting = slots_of(self.live)
                .filter(|s| !self.satisfied(*s, k))
                .fold(0u64, |m, s| m | bit(s));
            if waiting == 0 {
                break;
            }
            if shutdown.requested() {
                return Err(LockstepError::Interrupted);
            }
            let progressed = match self.mode {
                WaitMode::Event => self.ack_sub.wait(DEAD_CHECK)?,
                WaitMode::Hybrid => self.ack_sub.wait_hybrid(HYBRID_SPIN, DEAD_CHECK)?,
                WaitMode::Poll => {
                    std::thread::yield_now();
                    idle.elapsed() < DEAD_CHECK
                }
            };
            if !progressed || idle.elapsed() >= DEAD_CHECK {
                self.check_dead(k)?;
                if waiting & self.lagging != 0 {
                    self.wake_lagging()?; // a lagging participant holds the run: wake it again
                }
                idle = Monotonic::start();
            }
        }
        self.next_tick += 1;
        Ok(())
    }

    fn check_dead(&mut self, k: u64) -> Result<(), LockstepError> {
        for d in reap_dead_nodes(&self.config)? {
            for slot in slots_of(self.live) {
                if self.sources[slot as usize] == d.source && d.source != 0 {
                    self.live &= !bit(slot);
                    self.departures.push(Departure {
                        slot,
                        tick: k,
                        died: true,
                    });
                    tracing::warn!(slot, tick = k, name = ?d.name, "lockstep participant died; dropped");
                }
            }
        }
        Ok(())
    }

    /// Ends the run: publishes a stop tick and waits (bounded) for participants to leave.
    pub fn finish(&mut self, timeout: Duration) -> Result<(), LockstepError> {
        self.publish(TICK_FLAG_STOP)?;
        let clock = Monotonic::start();
        while self.live != 0 && clock.elapsed() < timeout {
            self.read_acks()?;
            if self.live == 0 {
                break;
            }
            if !self.ack_sub.wait(DEAD_CHECK)? {
                let k = self.next_tick;
                self.check_dead(k)?;
            }
        }
        Ok(())
    }

    /// Participants that left or died, in order.
    pub fn departures(&self) -> &[Departure] {
        &self.departures
    }

    /// Live participant slots.
    pub fn live_mask(&self) -> u64 {
        self.live
    }

    /// The tick that `begin` will publish next.
    pub fn next_tick(&self) -> u64 {
        self.next_tick
    }
}

/// A lockstep participant.
pub struct Participant {
    tick_sub: Subscriber<ClockTick>,
    ack_pub: Publisher<ClockAck>,
    config: iceoryx2::config::Config,
    mode: WaitMode,
    slot: u32,
    current: Option<u64>,
    master_source: u64,
    left: bool,
}

impl Participant {
    /// Joins the run's lockstep in `slot`.
    pub fn join(bus: &Bus, slot: u32) -> Result<Self, LockstepError> {
        Self::join_with(bus, slot, WaitMode::Event)
    }

    /// Joins with an explicit wait mode.
    pub fn join_with(bus: &Bus, slot: u32, mode: WaitMode) -> Result<Self, LockstepError> {
        if slot as usize >= MAX_PARTICIPANTS {
            return Err(LockstepError::BadSlot { slot });
        }
        let tick_sub = bus.subscriber(&CLOCK_TICK)?;
        let mut ack_pub = bus.publisher(&CLOCK_ACK)?;
        ack_pub.set_notify(mode != WaitMode::Poll);
        let mut p = Self {
            tick_sub,
            ack_pub,
            config: bus.config().clone(),
            mode,
            slot,
            current: None,
            master_source: 0,
            left: false,
        };
        p.send(AckKind::Join, 0)?;
        Ok(p)
    }

    fn send(&mut self, kind: AckKind, tick: u64) -> Result<(), LockstepError> {
        let a = ClockAck {
            tick,
            slot: self.slot,
            kind: kind as u32,
        };
        self.ack_pub.send(Stamp { tick, time_ns: 0 }, &a)?;
        Ok(())
    }

    /// Waits for the next tick; `None` when the master stops the run or on shutdown.
    pub fn next_tick(&mut self, shutdown: &Shutdown) -> Result<Option<ClockTick>, LockstepError> {
        let mut since = Monotonic::start();
        let mut since_join = Monotonic::start();
        loop {
            while let Some(s) = self.tick_sub.receive()? {
                let t = *s.payload();
                if self.current.is_some_and(|c| t.tick <= c) && t.flags & TICK_FLAG_STOP == 0 {
                    continue;
                }
                self.master_source = s.header().source;
                if t.flags & TICK_FLAG_STOP != 0 {
                    self.leave()?;
                    return Ok(None);
                }
                self.current = Some(t.tick);
                return Ok(Some(t));
            }
            if shutdown.requested() {
                self.leave()?;
                return Ok(None);
            }
            if self.current.is_none() && since_join.elapsed() >= JOIN_REPEAT {
                self.send(AckKind::Join, 0)?;
                since_join = Monotonic::start();
            }
            match self.mode {
                WaitMode::Event => {
                    self.tick_sub.wait(JOIN_REPEAT)?;
                }
                WaitMode::Hybrid => {
                    self.tick_sub.wait_hybrid(HYBRID_SPIN, JOIN_REPEAT)?;
                }
                WaitMode::Poll => std::thread::yield_now(),
            }
            if self.master_source != 0 && since.elapsed() >= MASTER_CHECK {
                let alive = live_node_names(&self.config)?
                    .iter()
                    .any(|n| source_id(n) == self.master_source);
                if !alive {
                    let _ = reap_dead_nodes(&self.config);
                    return Err(LockstepError::MasterGone);
                }
                since = Monotonic::start();
            }
        }
    }

    /// Acknowledges the current tick.
    pub fn done(&mut self) -> Result<(), LockstepError> {
        if let Some(k) = self.current {
            self.send(AckKind::Done, k)?;
        }
        Ok(())
    }

    /// Leaves the run (also done on stop ticks and shutdown).
    pub fn leave(&mut self) -> Result<(), LockstepError> {
        if !self.left {
            self.left = true;
            let k = self.current.unwrap_or(0);
            self.send(AckKind::Leave, k)?;
        }
        Ok(())
    }

    /// This participant's slot.
    pub fn slot(&self) -> u32 {
        self.slot
    }

    /// The current tick, once one arrived.
    pub fn current(&self) -> Option<u64> {
        self.current
    }
}

/// What a lagging participant found when it looked at the clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seen {
    /// No tick since the last look.
    Nothing,
    /// Ticks up to this one began (the latest; the others in between are skipped).
    Tick(ClockTick),
    /// The master stopped the run, or shutdown was requested: the participant has left.
    Stop,
}

/// A lagging lockstep participant; see the module docs.
///
/// It has no listener on the tick service (the master's tick notifications do not reach it)
/// and sleeps on [`wake_listener`] instead. [`Lagging::look`] reads the ticks that came;
/// [`Lagging::done`] acknowledges the latest. The master runs at most `lag` ticks ahead of
/// the last tick acknowledged, so between two looks at most `lag + 1` ticks of samples are
/// published.
pub struct Lagging {
    ticks: Passive<ClockTick>,
    ack_pub: Publisher<ClockAck>,
    config: iceoryx2::config::Config,
    slot: u32,
    lag: u64,
    latest: Option<u64>,
    master_source: u64,
    left: bool,
    since_join: Monotonic,
    since_check: Monotonic,
}

impl std::fmt::Debug for Lagging {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lagging")
            .field("slot", &self.slot)
            .field("lag", &self.lag)
            .field("latest", &self.latest)
            .finish()
    }
}

impl Lagging {
    /// Joins the run's lockstep in `slot`, lagging at most `lag` ticks (`1..=MAX_LAG_TICKS`,
    /// else [`LockstepError::BadLag`]). Make the [`wake_listener`] first, so no wake-up is
    /// missed.
    pub fn join(bus: &Bus, slot: u32, lag: u64) -> Result<Self, LockstepError> {
        let mut p = Self::prepare(bus, slot, lag)?;
        p.announce()?;
        Ok(p)
    }

    /// Makes the participant's ports without joining yet: the master does not count on it
    /// before [`Self::announce`] (so a process can set up while the others start, and join
    /// once it is ready).
    pub fn prepare(bus: &Bus, slot: u32, lag: u64) -> Result<Self, LockstepError> {
        if slot as usize >= MAX_PARTICIPANTS {
            return Err(LockstepError::BadSlot { slot });
        }
        if !(1..=MAX_LAG_TICKS).contains(&lag) {
            return Err(LockstepError::BadLag { slot, lag });
        }
        Ok(Self {
            ticks: passive::subscribe(bus, &CLOCK_TICK)?,
            ack_pub: bus.publisher(&CLOCK_ACK)?,
            config: bus.config().clone(),
            slot,
            lag,
            latest: None,
            master_source: 0,
            left: false,
            since_join: Monotonic::start(),
            since_check: Monotonic::start(),
        })
    }

    /// Sends `JoinLagged` (repeated by [`Self::look`] until the first tick comes).
    pub fn announce(&mut self) -> Result<(), LockstepError> {
        self.since_join = Monotonic::start();
        self.send(AckKind::JoinLagged, self.lag)
    }

    fn send(&mut self, kind: AckKind, tick: u64) -> Result<(), LockstepError> {
        let a = ClockAck {
            tick,
            slot: self.slot,
            kind: kind as u32,
        };
        self.ack_pub.send(Stamp { tick, time_ns: 0 }, &a)?;
        Ok(())
    }

    /// Reads the ticks that came since the last look. Before the first tick it repeats
    /// its join; when nothing came for a while it checks that the master is alive.
    pub fn look(&mut self, shutdown: &Shutdown) -> Result<Seen, LockstepError> {
        let mut newest: Option<ClockTick> = None;
        let mut stop = false;
        while let Some(s) = self.ticks.receive()? {
            let t = *s.payload();
            self.master_source = s.header().source;
            if t.flags & TICK_FLAG_STOP != 0 {
                stop = true;
            } else if self.latest.is_none_or(|c| t.tick > c)
                && newest.is_none_or(|n| t.tick > n.tick)
            {
                newest = Some(t);
            }
        }
        if stop || shutdown.requested() {
            self.leave()?;
            return Ok(Seen::Stop);
        }
        if let Some(t) = newest {
            self.latest = Some(t.tick);
            self.since_check = Monotonic::start();
            return Ok(Seen::Tick(t));
        }
        if self.latest.is_none() && self.since_join.elapsed() >= JOIN_REPEAT {
            self.send(AckKind::JoinLagged, self.lag)?;
            self.since_join = Monotonic::start();
        }
        if self.master_source != 0 && self.since_check.elapsed() >= MASTER_CHECK {
            let alive = live_node_names(&self.config)?
                .iter()
                .any(|n| source_id(n) == self.master_source);
            if !alive {
                let _ = reap_dead_nodes(&self.config);
                return Err(LockstepError::MasterGone);
            }
            self.since_check = Monotonic::start();
        }
        Ok(Seen::Nothing)
    }

    /// How long to sleep before the next look when nothing wakes the participant (join
    /// repeats before the first tick, master checks after).
    pub fn idle_timeout(&self) -> Duration {
        if self.latest.is_none() {
            JOIN_REPEAT
        } else {
            MASTER_CHECK
        }
    }

    /// Acknowledges tick `tick` (everything published before it has been taken care of).
    pub fn done(&mut self, tick: u64) -> Result<(), LockstepError> {
        self.send(AckKind::Done, tick)
    }

    /// Leaves the run (also done on the stop tick and on shutdown).
    pub fn leave(&mut self) -> Result<(), LockstepError> {
        if !self.left {
            self.left = true;
            let k = self.latest.unwrap_or(0);
            self.send(AckKind::Leave, k)?;
        }
        Ok(())
    }

    /// The lag bound in ticks.
    pub fn lag(&self) -> u64 {
        self.lag
    }

    /// The latest tick seen.
    pub fn latest(&self) -> Option<u64> {
        self.latest
    }
}

#[cfg(test)]
mod tests {
    use super::slots_of;

    #[test]
    fn slots_of_lists_the_set_bits_lowest_first() {
        let mask = 1 | 1 << 5 | 1 << 7 | 1 << 63;
        assert_eq!(slots_of(mask).collect::<Vec<_>>(), vec![0, 5, 7, 63]);
        assert_eq!(slots_of(0).count(), 0);
        assert_eq!(slots_of(u64::MAX).count(), 64);
    }
}
