//! The sending side: the chosen services drained, encoded and sent, with keepalives.

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::Context;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use rop_bridge::{Encoder, Sample, SampleHeader, WireQos};

use crate::args::{HOST_LOCAL, rate_for};
use crate::decimate::Decimator;
use crate::report::Sent;
use crate::shared::{Shared, Stop};
use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_contracts::msg::{Header, LinkStatus, Message, source_id};
use rop_contracts::names::{LINK_STATUS, Qos};
use rop_record::live::{self, Drain, Pending, ServiceInfo};
use rop_record::recorder::{attach, matches, waitset};
use rop_record::watch::ServiceWatch;

pub(crate) fn wire_qos(q: Qos) -> WireQos {
    let n = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
    WireQos {
        history: n(q.history),
        buffer: n(q.buffer),
        publishers: n(q.publishers),
        subscribers: n(q.subscribers),
        nodes: n(q.nodes),
    }
}

pub(crate) fn wire_header(h: &Header) -> SampleHeader {
    SampleHeader {
        seq: h.seq,
        tick: h.tick,
        time_ns: h.time_ns,
        source: h.source,
    }
}

/// One service being sent (read without a listener of its own: the sending loop's
/// listeners are in a separate list, attached to its WaitSet).
pub(crate) struct TxChan {
    pub(crate) info: ServiceInfo,
    pub(crate) ch: Box<dyn Drain>,
    /// Last sequence number per source, for gaps before the bridge.
    pub(crate) last: BTreeMap<u64, u64>,
    /// `--rate`, if one matches.
    pub(crate) rate: Option<Decimator>,
}

/// What the sending side is told.
pub(crate) struct TxArgs {
    pub(crate) patterns: Vec<String>,
    pub(crate) rates: Vec<(String, u64)>,
    /// Lockstep: the lagging participant's slot, the slots to await, the lag bound.
    pub(crate) slot: Option<u32>,
    pub(crate) await_slots: u32,
    pub(crate) lag_ticks: u64,
    pub(crate) mtu: usize,
    pub(crate) discover_every: Duration,
    pub(crate) keepalive: Duration,
}

/// The sending side's channels: what it reads, and the listeners that wake it.
#[derive(Default)]
pub(crate) struct TxChans {
    pub(crate) chans: Vec<TxChan>,
    pub(crate) listeners: Vec<Listener<ipc::Service>>,
}

impl TxChans {
    /// Subscribes to the services `--send` matches that appeared since the last call;
    /// those for which `listen` holds also get a listener. True if any was added.
    pub(crate) fn discover(
        &mut self,
        bus: &Bus,
        tx: &TxArgs,
        sent: &mut Sent,
        listen: impl Fn(&ServiceInfo) -> bool,
    ) -> anyhow::Result<bool> {
        let mut added = false;
        for info in live::discover(bus.config())? {
            let wanted = info.is_rop()
                && matches(&tx.patterns, &info.name)
                && !info.name.starts_with(HOST_LOCAL)
                && info.name != LINK_STATUS.name;
            if !wanted
                || self.chans.iter().any(|c| c.info.name == info.name)
                || sent.skipped.contains_key(&info.name)
            {
                continue;
            }
            let opened = if listen(&info) {
                live::listener(bus, &info.name, info.qos).map(Some)
            } else {
                Ok(None)
            }
            .and_then(|l| Ok((l, live::subscribe_passive(bus, &info)?)));
            match opened {
                Ok((l, ch)) => {
                    tracing::info!("bridge: sending {} ({})", info.name, info.type_name);
                    self.listeners.extend(l);
                    let rate = rate_for(&tx.rates, &info.name).map(Decimator::new);
                    self.chans.push(TxChan {
                        info,
                        ch,
                        last: BTreeMap::new(),
                        rate,
                    });
                    added = true;
                }
                Err(e) => {
                    tracing::warn!("bridge: cannot send {}: {e}", info.name);
                    sent.skipped.insert(info.name.clone(), e.to_string());
                }
            }
        }
        Ok(added)
    }

    /// Collects the listeners' notifications (before draining: one that comes after wakes
    /// the next wait).
    pub(crate) fn clear(&self) -> anyhow::Result<()> {
        for l in &self.listeners {
            l.try_wait(|_| {})
                .map_err(|e| anyhow::anyhow!("collecting notifications: {e:?}"))?;
        }
        Ok(())
    }
}

/// The sending side: discovers, subscribes, forwards every sample as it comes, and sends a
/// keepalive every period. With `--slot`, as a lagging lockstep participant
/// ([`send_lockstep`]).
pub(crate) fn send_loop(
    run: &RunId,
    sock: &UdpSocket,
    peer: SocketAddr,
    tx: &TxArgs,
    shared: &Shared,
    stop: &Stop,
) -> anyhow::Result<Sent> {
    let bus = Bus::new(run, &format!("rop-bridge-tx-{}", std::process::id()))?;
    let mut fwd = Forwarder {
        sock,
        peer,
        enc: Encoder::new(tx.mtu)?,
        samples: Pending::default(),
        dgrams: Vec::new(),
        keepalive_seq: 0,
        next_keepalive: Duration::ZERO,
        keepalive_every: tx.keepalive,
    };
    let mut sent = Sent::default();
    let mut rx = TxChans::default();
    if let Some(slot) = tx.slot {
        send_lockstep(&bus, &mut fwd, &mut rx, tx, slot, shared, stop, &mut sent)?;
    }
    let mut watch = ServiceWatch::of_run(bus.config());
    while !stop.now() {
        if !tx.patterns.is_empty() && watch.changed() {
            watch.mark();
            rx.discover(&bus, tx, &mut sent, |_| true)?;
        }
        let ws = waitset()?;
        let guards = attach(&ws, &rx.listeners.iter().collect::<Vec<_>>())?;
        let round = Monotonic::start();
        loop {
            fwd.keepalive_if_due(shared, &mut sent, stop)?;
            let left = tx.discover_every.saturating_sub(round.elapsed());
            if left.is_zero() || stop.now() {
                break;
            }
            let wait = left
                .min(Duration::from_millis(100))
                .min(fwd.until_keepalive(stop));
            if guards.is_empty() {
                rop_bus::clock::sleep(wait);
            } else {
                ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait)
                    .map_err(|e| anyhow::anyhow!("waiting for samples: {e:?}"))?;
                rx.clear()?;
            }
            fwd.forward_all(&mut rx.chans, &mut sent)?;
            shared.sent.store(sent.datagrams, Ordering::Relaxed);
        }
        drop(guards);
    }
    // What arrived before the stop still goes out.
    fwd.forward_all(&mut rx.chans, &mut sent)?;
    Ok(sent)
}

/// The sending side in a lockstep run, as lagging participant `slot`: the master never runs
/// more than `--lag-ticks` ahead of what the bridge has sent, so nothing is lost before
/// sending however fast the run goes. It subscribes while the participants in slots
/// `0..--await-slots` join (they create their services first), joins, and on every
/// wake-up sends what came and acknowledges the latest tick; it leaves on the stop tick.
/// Only services whose buffers hold less than the lag wake it (like the recorder's).
#[allow(clippy::too_many_arguments)]
pub(crate) fn send_lockstep(
    bus: &Bus,
    fwd: &mut Forwarder<'_>,
    rx: &mut TxChans,
    tx: &TxArgs,
    slot: u32,
    shared: &Shared,
    stop: &Stop,
    sent: &mut Sent,
) -> anyhow::Result<()> {
    use rop_bus::lockstep::{Lagging, Seen};
    let wake = rop_bus::lockstep::wake_listener(bus)?;
    let mut part = Lagging::prepare(bus, slot, tx.lag_ticks)?;
    let short = |i: &ServiceInfo| i.qos.buffer < tx.lag_ticks as usize + 1;
    let mut watch = ServiceWatch::of_run(bus.config());
    // Until the others joined: subscribe as their services appear.
    let want = rop_bus::lockstep::join_mask(slot, tx.await_slots);
    if want != 0 {
        let mut acks = bus.subscriber(&rop_contracts::names::CLOCK_ACK)?;
        let joined = rop_bus::lockstep::await_joins(
            &mut acks,
            want,
            || stop.now(),
            || -> anyhow::Result<bool> {
                if watch.changed() {
                    watch.mark();
                    rx.discover(bus, tx, sent, short)?;
                }
                Ok(false)
            },
        )?;
        if !joined {
            return Ok(());
        }
    }
    if watch.changed() {
        watch.mark();
        rx.discover(bus, tx, sent, short)?;
    }
    part.announce()?;
    'rebuild: loop {
        let ws = waitset()?;
        let wake_guard = attach(&ws, &[&wake])?;
        let guards = attach(&ws, &rx.listeners.iter().collect::<Vec<_>>())?;
        loop {
            let wait = part.idle_timeout().min(fwd.until_keepalive(stop));
            ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait)
                .map_err(|e| anyhow::anyhow!("waiting for the clock: {e:?}"))?;
            wake.try_wait(|_| {})
                .map_err(|e| anyhow::anyhow!("collecting the clock's wake-ups: {e:?}"))?;
            rx.clear()?;
            fwd.keepalive_if_due(shared, sent, stop)?;
            match part.look(&stop.shutdown)? {
                Seen::Stop => break 'rebuild,
                Seen::Nothing => fwd.forward_all(&mut rx.chans, sent)?,
                Seen::Tick(t) => {
                    if watch.changed() {
                        // New services: subscribe, then wait on their listeners too.
                        drop((guards, wake_guard));
                        watch.mark();
                        rx.discover(bus, tx, sent, short)?;
                        fwd.forward_all(&mut rx.chans, sent)?;
                        part.done(t.tick)?;
                        shared.sent.store(sent.datagrams, Ordering::Relaxed);
                        continue 'rebuild;
                    }
                    fwd.forward_all(&mut rx.chans, sent)?;
                    part.done(t.tick)?;
                }
            }
            shared.sent.store(sent.datagrams, Ordering::Relaxed);
        }
    }
    // The run has ended: what it published still goes out.
    fwd.forward_all(&mut rx.chans, sent)?;
    shared.sent.store(sent.datagrams, Ordering::Relaxed);
    Ok(())
}

/// The sending side's encoder and reused buffers.
pub(crate) struct Forwarder<'s> {
    pub(crate) sock: &'s UdpSocket,
    pub(crate) peer: SocketAddr,
    pub(crate) enc: Encoder,
    pub(crate) samples: Pending,
    pub(crate) dgrams: Vec<Vec<u8>>,
    /// Keepalives tried (their sequence numbers).
    pub(crate) keepalive_seq: u64,
    /// When the next keepalive is due (time since the bridge started), and the period.
    pub(crate) next_keepalive: Duration,
    pub(crate) keepalive_every: Duration,
}

impl Forwarder<'_> {
    /// Drains every channel and sends what it held.
    pub(crate) fn forward_all(
        &mut self,
        chans: &mut [TxChan],
        sent: &mut Sent,
    ) -> anyhow::Result<()> {
        let Self {
            sock,
            peer,
            enc,
            samples,
            dgrams,
            ..
        } = self;
        let (sock, peer) = (*sock, *peer);
        for (i, c) in chans.iter_mut().enumerate() {
            samples.clear();
            c.ch.drain(i, samples, usize::MAX)?;
            for e in samples.entries() {
                let h = &e.header;
                if let Some(last) = c.last.insert(h.source, h.seq)
                    && h.seq > last + 1
                {
                    sent.lost_before_sending += h.seq - last - 1;
                }
                let mut header = wire_header(h);
                if let Some(r) = &mut c.rate {
                    match r.keep(h.source, h.seq, h.time_ns) {
                        Some(seq) => header.seq = seq,
                        None => {
                            sent.decimated += 1;
                            sent.services
                                .entry(c.info.name.clone())
                                .or_default()
                                .decimated += 1;
                            continue;
                        }
                    }
                }
                dgrams.clear();
                let sample = Sample {
                    service: &c.info.name,
                    type_name: &c.info.type_name,
                    qos: wire_qos(c.info.qos),
                    header,
                    payload: samples.payload(e),
                };
                enc.encode(&sample, dgrams)
                    .with_context(|| format!("encoding a sample of {}", c.info.name))?;
                sent.samples += 1;
                let (d, n) = transmit(sock, peer, dgrams, sent);
                let per = sent.services.entry(c.info.name.clone()).or_default();
                per.samples += 1;
                per.datagrams += d;
                per.bytes += n;
            }
        }
        Ok(())
    }

    /// Sends a keepalive if one is due (the first at once: the peer learns the link is up
    /// without waiting).
    pub(crate) fn keepalive_if_due(
        &mut self,
        shared: &Shared,
        sent: &mut Sent,
        stop: &Stop,
    ) -> anyhow::Result<()> {
        let now = stop.clock.elapsed();
        if now >= self.next_keepalive {
            self.keepalive(shared, sent, stop.clock.now_ns())?;
            // A late round (a stalled machine) sends one, not a burst to catch up.
            self.next_keepalive =
                (self.next_keepalive + self.keepalive_every).max(now + self.keepalive_every);
        }
        Ok(())
    }

    /// Time until the next keepalive is due.
    pub(crate) fn until_keepalive(&self, stop: &Stop) -> Duration {
        self.next_keepalive.saturating_sub(stop.clock.elapsed())
    }

    /// Sends the receiving side's view of the link to the peer.
    pub(crate) fn keepalive(
        &mut self,
        shared: &Shared,
        sent: &mut Sent,
        now_ns: u64,
    ) -> anyhow::Result<()> {
        let mut status = *shared.view.lock();
        // This datagram included: the peer compares it with what it counted.
        status.datagrams_sent = sent.datagrams + 1;
        status.echo_ns = shared
            .echo
            .lock()
            .map_or(u64::MAX, |(peer_ns, arrived_ns)| {
                peer_ns.saturating_add(now_ns.saturating_sub(arrived_ns))
            });
        self.keepalive_seq += 1;
        let sample = Sample {
            service: LINK_STATUS.name,
            type_name: LinkStatus::TYPE_NAME,
            qos: wire_qos(LINK_STATUS.qos),
            header: SampleHeader {
                seq: self.keepalive_seq,
                tick: 0,
                time_ns: now_ns,
                source: source_id("bridge"),
            },
            payload: bytemuck::bytes_of(&status),
        };
        self.dgrams.clear();
        self.enc
            .encode(&sample, &mut self.dgrams)
            .context("encoding a keepalive")?;
        if transmit(self.sock, self.peer, &self.dgrams, sent).0 > 0 {
            sent.keepalives += 1;
        }
        shared.sent.store(sent.datagrams, Ordering::Relaxed);
        Ok(())
    }
}

/// Sends `dgrams` to `peer`, counting them in `sent`; returns the datagrams and bytes that
/// went out. A datagram the socket refuses is counted and not retried.
pub(crate) fn transmit(
    sock: &UdpSocket,
    peer: SocketAddr,
    dgrams: &[Vec<u8>],
    sent: &mut Sent,
) -> (u64, u64) {
    let (mut count, mut bytes) = (0, 0);
    for d in dgrams {
        match sock.send_to(d, peer) {
            Ok(n) => {
                count += 1;
                bytes += n as u64;
            }
            Err(e) => {
                sent.send_errors += 1;
                if sent.first_send_error.is_none() {
                    tracing::warn!("bridge: sending to {peer}: {e}");
                    sent.first_send_error = Some(format!("sending to {peer}: {e}"));
                }
            }
        }
    }
    sent.datagrams += count;
    sent.bytes += bytes;
    (count, bytes)
}
