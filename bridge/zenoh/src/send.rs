//! The sending side: the chosen services drained, encoded as the recording's CDR messages
//! and put on their Zenoh keys.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use anyhow::Context;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

use crate::args::{HOST_LOCAL, blocks, rate_for};
use crate::decimate::Decimator;
use crate::keys::key_of;
use crate::report::{Sent, SentService};
use crate::stop::Stop;
use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_contracts::names::{LINK_STATUS, Qos};
use rop_record::Codec;
use rop_record::codec::Encoding as RecEncoding;
use rop_record::live::{self, Drain, Pending, ServiceInfo};
use rop_record::recorder::{attach, matches, waitset};
use rop_record::watch::ServiceWatch;

/// The services sent, by name, with their sample type: what the schema queryable answers.
pub(crate) type Catalog = Arc<parking_lot::Mutex<BTreeMap<String, &'static str>>>;

/// The Zenoh encoding of a rop sample of type `type_name`: CDR, the type as its schema.
pub fn encoding_of(type_name: &str) -> Encoding {
    Encoding::APPLICATION_CDR.with_schema(type_name)
}

/// One service being sent (read without a listener of its own: the sending loop's
/// listeners are in a separate list, attached to its WaitSet).
pub(crate) struct TxChan {
    pub(crate) info: ServiceInfo,
    pub(crate) codec: Codec,
    pub(crate) ch: Box<dyn Drain>,
    pub(crate) publisher: Publisher<'static>,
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
    pub(crate) discover_every: Duration,
    pub(crate) link: String,
    pub(crate) block: Vec<String>,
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
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn discover(
        &mut self,
        bus: &Bus,
        z: &zenoh::Session,
        catalog: &Catalog,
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
            let block = blocks(&tx.block, &info.name);
            let opened = (|| -> anyhow::Result<_> {
                let codec = Codec::by_name(&info.type_name)
                    .with_context(|| format!("type {} is not rop's", info.type_name))?;
                codec.ros2msg()?;
                let key = key_of(&tx.link, &info.name)?;
                let publisher = declare(z, &key, codec.type_name, &info.name, block)?;
                let l = if listen(&info) {
                    Some(live::listener(bus, &info.name, info.qos)?)
                } else {
                    None
                };
                Ok((
                    codec,
                    key,
                    publisher,
                    l,
                    live::subscribe_passive(bus, &info)?,
                ))
            })();
            match opened {
                Ok((codec, key, publisher, l, ch)) => {
                    tracing::info!(
                        "bridge: sending {} ({}) on {key}{}",
                        info.name,
                        info.type_name,
                        if block {
                            ", blocking when congested"
                        } else {
                            ""
                        }
                    );
                    self.listeners.extend(l);
                    let rate = rate_for(&tx.rates, &info.name).map(Decimator::new);
                    catalog.lock().insert(info.name.clone(), codec.type_name);
                    sent.services.insert(
                        info.name.clone(),
                        SentService {
                            key,
                            block,
                            ..SentService::default()
                        },
                    );
                    self.chans.push(TxChan {
                        info,
                        codec,
                        ch,
                        publisher,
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

/// A sample's attachment: the settings its service was created with on the sending host
/// (history, buffer, publishers, subscribers, nodes; `u32` little endian each), so the
/// receiving host creates a service rop does not know alike.
pub fn qos_attachment(q: Qos) -> [u8; 20] {
    let mut out = [0u8; 20];
    for (i, v) in [q.history, q.buffer, q.publishers, q.subscribers, q.nodes]
        .into_iter()
        .enumerate()
    {
        let v = u32::try_from(v).unwrap_or(u32::MAX);
        out[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
    }
    out
}

/// The settings in a sample's attachment, if it holds sane ones.
pub fn qos_from_attachment(a: &[u8]) -> Option<Qos> {
    if a.len() != 20 {
        return None;
    }
    let v = |i: usize| {
        let mut b = [0u8; 4];
        b.copy_from_slice(&a[4 * i..4 * i + 4]);
        u32::from_le_bytes(b) as usize
    };
    let q = Qos {
        history: v(0),
        buffer: v(1),
        publishers: v(2),
        subscribers: v(3),
        nodes: v(4),
    };
    let sane = q.buffer >= 1
        && q.history <= q.buffer
        && (1..=64).contains(&q.publishers)
        && (1..=256).contains(&q.subscribers)
        && (1..=256).contains(&q.nodes)
        && q.buffer <= 4096;
    sane.then_some(q)
}

/// Declares the publisher of one service: commands reliable at high priority, express;
/// `--block` services wait for room on a congested link, the others are dropped there.
pub(crate) fn declare(
    z: &zenoh::Session,
    key: &str,
    type_name: &str,
    name: &str,
    block: bool,
) -> anyhow::Result<Publisher<'static>> {
    let command = name.starts_with("rop/gcs/");
    let (priority, cc) = match (command, block) {
        (true, _) => (Priority::InteractiveHigh, CongestionControl::Block),
        (false, true) => (Priority::Data, CongestionControl::Block),
        (false, false) => (Priority::Data, CongestionControl::Drop),
    };
    z.declare_publisher(key.to_owned())
        .encoding(encoding_of(type_name))
        .priority(priority)
        .congestion_control(cc)
        .express(command)
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the publisher of {key}: {e}"))
}

/// What the sending side works with.
pub(crate) struct Tx<'a> {
    pub(crate) bus: &'a Bus,
    pub(crate) z: &'a zenoh::Session,
    pub(crate) catalog: &'a Catalog,
    pub(crate) args: &'a TxArgs,
    pub(crate) stop: &'a Stop,
}

/// The sending side: discovers, subscribes, forwards every sample as it comes. With
/// `--slot`, as a lagging lockstep participant ([`send_lockstep`]).
pub(crate) fn send_loop(
    run: &RunId,
    z: &zenoh::Session,
    catalog: &Catalog,
    tx: &TxArgs,
    stop: &Stop,
    counter: Arc<AtomicU64>,
) -> anyhow::Result<Sent> {
    let bus = Bus::new(run, &format!("rop-bridge-tx-{}", std::process::id()))?;
    let t = Tx {
        bus: &bus,
        z,
        catalog,
        args: tx,
        stop,
    };
    let mut fwd = Forwarder {
        counter,
        ..Forwarder::default()
    };
    let mut sent = Sent::default();
    let mut rx = TxChans::default();
    if let Some(slot) = tx.slot {
        send_lockstep(&t, &mut fwd, &mut rx, slot, &mut sent)?;
    }
    let mut watch = ServiceWatch::of_run(bus.config());
    while !stop.now() {
        if !tx.patterns.is_empty() && watch.changed() {
            watch.mark();
            rx.discover(&bus, z, catalog, tx, &mut sent, |_| true)?;
        }
        let ws = waitset()?;
        let guards = attach(&ws, &rx.listeners.iter().collect::<Vec<_>>())?;
        let round = Monotonic::start();
        loop {
            let left = tx.discover_every.saturating_sub(round.elapsed());
            if left.is_zero() || stop.now() {
                break;
            }
            let wait = left.min(Duration::from_millis(100));
            if guards.is_empty() {
                rop_bus::clock::sleep(wait);
            } else {
                ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait)
                    .map_err(|e| anyhow::anyhow!("waiting for samples: {e:?}"))?;
                rx.clear()?;
            }
            fwd.forward_all(&mut rx.chans, &mut sent)?;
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
pub(crate) fn send_lockstep(
    t: &Tx<'_>,
    fwd: &mut Forwarder,
    rx: &mut TxChans,
    slot: u32,
    sent: &mut Sent,
) -> anyhow::Result<()> {
    use rop_bus::lockstep::{Lagging, Seen};
    let (bus, tx, stop) = (t.bus, t.args, t.stop);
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
                    rx.discover(bus, t.z, t.catalog, tx, sent, short)?;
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
        rx.discover(bus, t.z, t.catalog, tx, sent, short)?;
    }
    part.announce()?;
    'rebuild: loop {
        let ws = waitset()?;
        let wake_guard = attach(&ws, &[&wake])?;
        let guards = attach(&ws, &rx.listeners.iter().collect::<Vec<_>>())?;
        loop {
            let wait = part.idle_timeout();
            ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait)
                .map_err(|e| anyhow::anyhow!("waiting for the clock: {e:?}"))?;
            wake.try_wait(|_| {})
                .map_err(|e| anyhow::anyhow!("collecting the clock's wake-ups: {e:?}"))?;
            rx.clear()?;
            match part.look(&stop.shutdown)? {
                Seen::Stop => break 'rebuild,
                Seen::Nothing => fwd.forward_all(&mut rx.chans, sent)?,
                Seen::Tick(tick) => {
                    if watch.changed() {
                        // New services: subscribe, then wait on their listeners too.
                        drop((guards, wake_guard));
                        watch.mark();
                        rx.discover(bus, t.z, t.catalog, tx, sent, short)?;
                        fwd.forward_all(&mut rx.chans, sent)?;
                        part.done(tick.tick)?;
                        continue 'rebuild;
                    }
                    fwd.forward_all(&mut rx.chans, sent)?;
                    part.done(tick.tick)?;
                }
            }
        }
    }
    // The run has ended: what it published still goes out.
    fwd.forward_all(&mut rx.chans, sent)?;
    Ok(())
}

/// The sending side's reused buffers, and its count for the link status.
#[derive(Default)]
pub(crate) struct Forwarder {
    pub(crate) samples: Pending,
    pub(crate) message: Vec<u8>,
    pub(crate) counter: Arc<AtomicU64>,
}

impl Forwarder {
    /// Drains every channel and puts what it held on the link.
    pub(crate) fn forward_all(
        &mut self,
        chans: &mut [TxChan],
        sent: &mut Sent,
    ) -> anyhow::Result<()> {
        let Self {
            samples,
            message,
            counter,
        } = self;
        for (i, c) in chans.iter_mut().enumerate() {
            samples.clear();
            c.ch.drain(i, samples, usize::MAX)?;
            for e in samples.entries() {
                let h = &e.header;
                if let Some(last) = c.last.insert(h.source, h.seq)
                    && h.seq > last + 1
                {
                    sent.lost_before_sending += h.seq - last - 1;
                    sent.services
                        .entry(c.info.name.clone())
                        .or_default()
                        .lost_before_sending += h.seq - last - 1;
                }
                let mut header = *h;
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
                message.clear();
                c.codec
                    .encode_as(RecEncoding::Cdr, &header, samples.payload(e), message)
                    .with_context(|| format!("encoding a sample of {}", c.info.name))?;
                let n = message.len() as u64;
                // No subscriber on any host yet (no peer, or none that wants it): Zenoh
                // drops it here; counted, so the far side's count can be compared.
                let matched = c
                    .publisher
                    .matching_status()
                    .wait()
                    .is_ok_and(|m| m.matching());
                if !matched {
                    sent.unmatched += 1;
                    sent.services
                        .entry(c.info.name.clone())
                        .or_default()
                        .unmatched += 1;
                }
                match c
                    .publisher
                    .put(std::mem::take(message))
                    .attachment(qos_attachment(c.info.qos).to_vec())
                    .wait()
                {
                    Ok(()) => {
                        sent.samples += 1;
                        sent.bytes += n;
                        let per = sent.services.entry(c.info.name.clone()).or_default();
                        per.samples += 1;
                        per.bytes += n;
                    }
                    Err(e) => {
                        sent.send_errors += 1;
                        if sent.first_send_error.is_none() {
                            tracing::warn!("bridge: putting a sample of {}: {e}", c.info.name);
                            sent.first_send_error = Some(format!("{}: {e}", c.info.name));
                        }
                    }
                }
            }
        }
        counter.store(sent.samples, Ordering::Relaxed);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_cross_in_the_attachment_and_insane_ones_are_refused() {
        let q = Qos::stream(64);
        assert_eq!(qos_from_attachment(&qos_attachment(q)), Some(q));
        assert_eq!(qos_from_attachment(&[0u8; 19]), None);
        let huge = Qos {
            buffer: 1 << 20,
            ..q
        };
        assert_eq!(qos_from_attachment(&qos_attachment(huge)), None);
    }
}
