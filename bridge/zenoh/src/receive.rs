//! The receiving side: samples from the other hosts checked, admitted and published, and
//! the peers' liveliness turned into link status.

use std::collections::{BTreeMap, BTreeSet};
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver as Chan, RecvTimeoutError, SyncSender};
use std::time::Duration;

use anyhow::{Context, bail};
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::sample::{Sample, SampleKind};

use crate::args::{Args, HOST_LOCAL, MAX_REPORTED, MAX_SERVICES, OTHERS};
use crate::keys::{Token, hears_key, ping_key, service_of, token_of};
use crate::refusals::{self, Refusals};
use crate::report::{LinkReport, PeerReport, Received, ReceivedService};
use crate::stop::Stop;
use rop_bus::bus::{Bus, Publisher, Stamp};
use rop_contracts::msg::{Header, LinkStatus};
use rop_contracts::names::{self, LINK_STATUS, Qos};
use rop_record::Codec;
use rop_record::codec::decode_cdr;
use rop_record::live::{self, RawPublisher, ServiceInfo};
use rop_record::recorder::matches;
use rop_record::watch::ServiceWatch;

/// What Zenoh hands the receiving side (from its own threads, through a channel).
pub(crate) enum Event {
    /// A sample on a subscribed service key.
    Data(Sample),
    /// A liveliness token of the link appeared or went away.
    Token(Sample),
    /// A peer's bridge answered the round-trip probe sent at `sent_ns`.
    Pong {
        /// The peer.
        host: String,
        /// When the probe was sent, on the bridge's clock.
        sent_ns: u64,
    },
}

/// One service being received.
#[derive(Default)]
pub(crate) struct RxChan {
    pub(crate) publisher: Option<Box<dyn RawPublisher>>,
    /// Why publishing it here failed (every later sample is refused for it).
    pub(crate) failed: Option<String>,
    /// Last published sequence number per source.
    pub(crate) last: BTreeMap<u64, u64>,
}

/// One peer host, from its liveliness tokens.
#[derive(Clone, Debug, Default)]
pub(crate) struct Peer {
    /// Its alive tokens now (normally one; two across a restart).
    pub(crate) alive: BTreeSet<String>,
    pub(crate) addr: Option<SocketAddr>,
    pub(crate) first_heard_ns: Option<u64>,
    /// When its last token went away (while it is down).
    pub(crate) lost_at_ns: Option<u64>,
    pub(crate) outages: u64,
    pub(crate) longest_outage_ns: u64,
    /// Status samples published for it.
    pub(crate) published: u64,
    /// The last round trip of the probe, ns.
    pub(crate) rtt_ns: Option<u64>,
    /// When the probe now unanswered was sent.
    pub(crate) ping_sent_ns: Option<u64>,
}

impl Peer {
    fn up(&self) -> bool {
        !self.alive.is_empty()
    }

    fn outage_ns(&self, now_ns: u64) -> u64 {
        self.lost_at_ns.map_or(0, |t| now_ns.saturating_sub(t))
    }
}

/// The receiving side.
pub(crate) struct Receiver<'b> {
    pub(crate) bus: &'b Bus,
    pub(crate) z: zenoh::Session,
    pub(crate) link_name: String,
    pub(crate) host: String,
    pub(crate) accept: Vec<String>,
    pub(crate) chans: BTreeMap<String, RxChan>,
    /// The run's service files, to see a lockstep clock appear.
    pub(crate) watch: ServiceWatch,
    /// Why this run takes nothing from the peer (it went lockstep).
    pub(crate) lockstep: Option<String>,
    pub(crate) report: Received,
    pub(crate) peers: BTreeMap<String, Peer>,
    /// `hears` tokens seen: (host, the peer it hears).
    pub(crate) hears: BTreeSet<(String, String)>,
    /// This host's `hears` tokens, per peer it hears.
    pub(crate) my_hears: BTreeMap<String, LivelinessToken>,
    /// Samples the sending side sent.
    pub(crate) sent: Arc<AtomicU64>,
    /// `rop/health/link` here (`None`: `--no-status`, or the run is in lockstep).
    pub(crate) status: Option<Publisher<LinkStatus>>,
    pub(crate) timeout_ns: u64,
    /// Link status period, ns, and when the next is due.
    pub(crate) status_every_ns: u64,
    pub(crate) next_status_ns: u64,
    pub(crate) link: LinkReport,
    /// Where the answers to round-trip probes go (the event channel), once it exists.
    pub(crate) pongs: Option<SyncSender<Event>>,
    /// Zenoh's refusals last logged.
    pub(crate) refusals: Refusals,
}

impl<'b> Receiver<'b> {
    /// Creates the publishers of the exact `--receive` names of rop's own services.
    pub(crate) fn new(
        bus: &'b Bus,
        z: zenoh::Session,
        args: &Args,
        sent: Arc<AtomicU64>,
    ) -> anyhow::Result<Self> {
        let timeout_ns = (args.link_timeout_s * 1e9) as u64;
        let status = if args.no_status {
            None
        } else if let Some(why) = in_lockstep(bus, &live::discover(bus.config())?) {
            tracing::info!("bridge: no link status on this bus: {why}");
            None
        } else {
            Some(
                bus.publisher(&LINK_STATUS)
                    .with_context(|| format!("publishing {}", LINK_STATUS.name))?,
            )
        };
        let mut rx = Self {
            bus,
            z,
            link_name: args.link.clone(),
            host: args.host.clone(),
            accept: args.receive.clone(),
            chans: BTreeMap::new(),
            watch: ServiceWatch::of_run(bus.config()),
            lockstep: None,
            report: Received::default(),
            peers: BTreeMap::new(),
            hears: BTreeSet::new(),
            my_hears: BTreeMap::new(),
            sent,
            status,
            timeout_ns,
            status_every_ns: (timeout_ns / 4).clamp(10_000_000, 250_000_000),
            next_status_ns: 0,
            link: LinkReport {
                timeout_s: args.link_timeout_s,
                ..LinkReport::default()
            },
            pongs: None,
            refusals: Refusals::default(),
        };
        for name in args.receive.iter().filter(|n| !n.ends_with('/')) {
            if let Some(k) = names::known(name) {
                let qos = existing_qos(bus, name)
                    .with_context(|| format!("--receive {name}"))?
                    .unwrap_or(k.qos);
                let p = live::publisher(bus, name, k.type_name, qos)
                    .with_context(|| format!("--receive {name}: cannot publish it here"))?;
                rx.chans.entry(name.clone()).or_default().publisher = Some(p);
            }
        }
        Ok(rx)
    }

    /// Handles what Zenoh delivers until the stop, then what is still queued.
    pub(crate) fn run(&mut self, events: &Chan<Event>, stop: &Stop) -> anyhow::Result<()> {
        let timeout = Duration::from_nanos(self.status_every_ns / 2)
            .clamp(Duration::from_millis(1), Duration::from_millis(50));
        while !stop.now() {
            self.supervise(stop.clock.now_ns())?;
            match events.recv_timeout(timeout) {
                Ok(e) => self.event(e, stop.clock.now_ns())?,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        while let Ok(e) = events.try_recv() {
            self.event(e, stop.clock.now_ns())?;
        }
        Ok(())
    }

    pub(crate) fn event(&mut self, e: Event, now_ns: u64) -> anyhow::Result<()> {
        match e {
            Event::Data(s) => self.data(&s),
            Event::Token(s) => self.token(&s, now_ns),
            Event::Pong { host, sent_ns } => {
                if let Some(p) = self.peers.get_mut(&host)
                    && p.ping_sent_ns == Some(sent_ns)
                {
                    p.rtt_ns = Some(now_ns.saturating_sub(sent_ns));
                    p.ping_sent_ns = None;
                }
                Ok(())
            }
        }
    }

    /// Sends the round-trip probe to every peer that is up and has none unanswered (one
    /// unanswered for longer than the link timeout counts as lost and is sent again).
    fn ping(&mut self, now_ns: u64) {
        let Some(tx) = &self.pongs else {
            return;
        };
        for (host, p) in self.peers.iter_mut().filter(|(_, p)| p.up()) {
            if p.ping_sent_ns
                .is_some_and(|t| now_ns.saturating_sub(t) < self.timeout_ns)
            {
                continue;
            }
            let (tx, h) = (tx.clone(), host.clone());
            let sent = self
                .z
                .get(ping_key(&self.link_name, host))
                .timeout(Duration::from_nanos(self.timeout_ns))
                .callback(move |reply| {
                    if reply.result().is_ok() {
                        // Never block a Zenoh thread: a full queue drops the answer.
                        let _ = tx.try_send(Event::Pong {
                            host: h.clone(),
                            sent_ns: now_ns,
                        });
                    }
                })
                .wait();
            match sent {
                Ok(()) => p.ping_sent_ns = Some(now_ns),
                Err(e) => tracing::warn!("bridge: probing the round trip to {host}: {e}"),
            }
        }
    }

    /// A liveliness token came or went.
    pub(crate) fn token(&mut self, s: &Sample, now_ns: u64) -> anyhow::Result<()> {
        let key = s.key_expr().as_str().to_owned();
        let put = s.kind() == SampleKind::Put;
        match token_of(&self.link_name, &key) {
            Some(Token::Alive { host, addr }) if host != self.host => {
                let p = self.peers.entry(host.clone()).or_default();
                let was_up = p.up();
                if put {
                    p.alive.insert(key);
                    p.addr = addr;
                } else {
                    p.alive.remove(&key);
                }
                match (was_up, p.up()) {
                    (false, true) => {
                        if p.first_heard_ns.is_none() {
                            p.first_heard_ns = Some(now_ns);
                            tracing::info!("bridge: link to {host} up ({})", show(p.addr));
                        } else {
                            let out = p.outage_ns(now_ns);
                            p.longest_outage_ns = p.longest_outage_ns.max(out);
                            tracing::warn!(
                                "bridge: link to {host} restored after {:.2} s",
                                out as f64 * 1e-9
                            );
                        }
                        p.lost_at_ns = None;
                        let hk = hears_key(&self.link_name, &self.host, &host);
                        match self.z.liveliness().declare_token(hk).wait() {
                            Ok(t) => {
                                self.my_hears.insert(host.clone(), t);
                            }
                            Err(e) => tracing::warn!("bridge: declaring that it hears {host}: {e}"),
                        }
                        self.publish_status(&host, now_ns)?;
                    }
                    (true, false) => {
                        p.lost_at_ns = Some(now_ns);
                        p.outages += 1;
                        tracing::warn!(
                            "bridge: link to {host} lost (its liveliness token went away: \
                             nothing heard for the lease, or its bridge ended)"
                        );
                        self.my_hears.remove(&host);
                        self.publish_status(&host, now_ns)?;
                    }
                    _ => {}
                }
            }
            Some(Token::Hears { host, peer }) => {
                if put {
                    self.hears.insert((host, peer));
                } else {
                    self.hears.remove(&(host, peer));
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Publishes every peer's link status at its period.
    pub(crate) fn supervise(&mut self, now_ns: u64) -> anyhow::Result<()> {
        if now_ns >= self.next_status_ns {
            self.ping(now_ns);
            let hosts: Vec<String> = self.peers.keys().cloned().collect();
            for h in hosts {
                self.publish_status(&h, now_ns)?;
            }
            self.log_refusals();
            // On the period's grid; a late round (a stalled machine) does not catch up.
            self.next_status_ns = (self.next_status_ns + self.status_every_ns)
                .max(now_ns.saturating_add(self.status_every_ns));
        }
        Ok(())
    }

    /// Says what Zenoh refused since the last time (once per status period at most: a peer
    /// retrying with a bad certificate is one line a period, not one per attempt).
    fn log_refusals(&mut self) {
        let now = refusals::snapshot();
        if now != self.refusals {
            tracing::warn!(
                "bridge: Zenoh refused {} connections (no certificate, another CA's, not TLS), \
                 {} samples and {} declarations (a role publishing what it may not) so far",
                now.connections,
                now.puts,
                now.declarations
            );
            if self.refusals.first.is_none()
                && let Some(f) = &now.first
            {
                tracing::warn!("bridge: the first thing Zenoh refused: {f}");
            }
            self.refusals = now;
        }
    }

    /// The link to `host` as this side sees it now.
    pub(crate) fn view(&self, host: &str, now_ns: u64) -> LinkStatus {
        let p = self.peers.get(host).cloned().unwrap_or_default();
        let addr = p.addr.unwrap_or(SocketAddr::new(
            IpAddr::V6(std::net::Ipv6Addr::UNSPECIFIED),
            0,
        ));
        let ip = match addr.ip() {
            IpAddr::V4(v4) => v4.to_ipv6_mapped().octets(),
            IpAddr::V6(v6) => v6.octets(),
        };
        let up = p.up();
        LinkStatus {
            silent_ns: if up {
                0
            } else if p.first_heard_ns.is_none() {
                u64::MAX
            } else {
                p.outage_ns(now_ns)
            },
            outages: p.outages,
            longest_outage_ns: p.longest_outage_ns.max(p.outage_ns(now_ns)),
            samples_received: self.report.samples,
            samples_lost: self.report.lost,
            samples_sent: self.sent.load(Ordering::Relaxed),
            rtt_ns: p.rtt_ns.unwrap_or(u64::MAX),
            peer_ip: ip,
            timeout_ms: u32::try_from(self.timeout_ns / 1_000_000).unwrap_or(u32::MAX),
            peer_port: addr.port(),
            up: u8::from(up),
            peer_hears_us: u8::from(
                up && self.hears.contains(&(host.to_owned(), self.host.clone())),
            ),
        }
    }

    /// Publishes the status of the link to `host` here.
    pub(crate) fn publish_status(&mut self, host: &str, now_ns: u64) -> anyhow::Result<()> {
        // A wall-clock stamp has no place in a lockstep run, should one begin here.
        if self.status.is_some() && self.lockstep_now().is_some() {
            tracing::warn!("bridge: no more link status on this bus: the run went lockstep");
            self.status = None;
        }
        let v = self.view(host, now_ns);
        if let Some(p) = &mut self.status {
            self.link.status_published += 1;
            let peer = self.peers.entry(host.to_owned()).or_default();
            peer.published += 1;
            let stamp = Stamp {
                tick: self.link.status_published,
                time_ns: now_ns,
            };
            p.send(stamp, &v)
                .with_context(|| format!("publishing {}", LINK_STATUS.name))?;
        }
        Ok(())
    }

    /// The link part of the report.
    pub(crate) fn link_report(&mut self, now_ns: u64) -> LinkReport {
        let s = |ns: u64| ns as f64 * 1e-9;
        let mut l = std::mem::take(&mut self.link);
        for (h, p) in &self.peers {
            let longest = p.longest_outage_ns.max(p.outage_ns(now_ns));
            l.outages += p.outages;
            l.longest_outage_s = l.longest_outage_s.max(s(longest));
            l.up_at_end |= p.up();
            l.peers.insert(
                h.clone(),
                PeerReport {
                    addr: p.addr.map(|a| a.to_string()),
                    up_at_end: p.up(),
                    first_heard_s: p.first_heard_ns.map(s),
                    outages: p.outages,
                    longest_outage_s: s(longest),
                    peer_hears_us: p.up() && self.hears.contains(&(h.clone(), self.host.clone())),
                    rtt_ms: p.rtt_ns.map(|r| r as f64 * 1e-6),
                },
            );
        }
        l
    }

    pub(crate) fn malformed(&mut self, service: &str, what: String) {
        let r = &mut self.report;
        r.malformed += 1;
        if r.first_malformed.is_none() {
            tracing::warn!("bridge: refused a malformed sample: {what}");
            r.first_malformed = Some(what.clone());
        }
        refuse(r, service, what);
    }

    /// One sample from another host: read, checked and published.
    pub(crate) fn data(&mut self, s: &Sample) -> anyhow::Result<()> {
        let key = s.key_expr().as_str();
        let bytes = s.payload().to_bytes();
        self.report.samples += 1;
        self.report.bytes += bytes.len() as u64;
        let Some(service) = service_of(&self.link_name, key) else {
            self.malformed(OTHERS, format!("key {key} names no service of the link"));
            return Ok(());
        };
        if s.kind() != SampleKind::Put {
            self.malformed(&service, "a delete, not a sample".into());
            return Ok(());
        }
        let encoding = s.encoding().to_string();
        let Some(type_name) = encoding.strip_prefix("application/cdr;") else {
            self.malformed(
                &service,
                format!("encoding {encoding:?}, not application/cdr;TYPE"),
            );
            return Ok(());
        };
        let (header, payload) = match decode_cdr(&bytes) {
            Ok(x) => x,
            Err(e) => {
                self.malformed(&service, format!("{} bytes: {e}", bytes.len()));
                return Ok(());
            }
        };
        let qos = s
            .attachment()
            .and_then(|a| crate::send::qos_from_attachment(&a.to_bytes()));
        let verdict = self.admit(&service, type_name, &header, &payload, qos);
        let r = &mut self.report;
        let per = entry(&mut r.services, &service);
        match verdict {
            Admit::Publish => {
                let chan = self.chans.entry(service.clone()).or_default();
                let p = chan.publisher.as_mut().context("publisher")?;
                match p.send(&header, &payload) {
                    Ok(()) => {
                        if let Some(last) = chan.last.insert(header.source, header.seq)
                            && header.seq > last + 1
                        {
                            per.lost += header.seq - last - 1;
                            r.lost += header.seq - last - 1;
                        }
                        per.published += 1;
                        r.published += 1;
                    }
                    Err(e) => refuse(r, &service, format!("publishing it here failed: {e}")),
                }
            }
            Admit::Stale => {
                per.stale += 1;
                r.stale += 1;
            }
            Admit::Refuse(why) => refuse(r, &service, why),
        }
        Ok(())
    }

    /// Why nothing may be published here, if the run is in lockstep. A lockstep clock may
    /// appear at any time: one inotify read when nothing changed.
    pub(crate) fn lockstep_now(&mut self) -> Option<&str> {
        if self.lockstep.is_none() && self.watch.changed() {
            self.watch.mark();
            match live::discover(self.bus.config()) {
                Ok(list) => {
                    self.lockstep = in_lockstep(self.bus, &list);
                    if let Some(why) = &self.lockstep {
                        tracing::warn!("bridge: {why}");
                    }
                }
                // Listed again at the next change; the publisher's own open checks too.
                Err(e) => {
                    tracing::warn!("bridge: listing the run's services: {e}");
                    self.watch.touch();
                }
            }
        }
        self.lockstep.as_deref()
    }

    /// What to do with a sample: its service accepted here, its type rop's and the
    /// service's, its size the type's, its contents passing the type's check, and newer than
    /// the last from its source; opens the service's publisher on its first accepted sample.
    pub(crate) fn admit(
        &mut self,
        name: &str,
        type_name: &str,
        header: &Header,
        payload: &[u8],
        qos: Option<Qos>,
    ) -> Admit {
        if name.starts_with(HOST_LOCAL) {
            return Admit::Refuse(format!("{HOST_LOCAL} is host-local"));
        }
        if name == LINK_STATUS.name {
            return Admit::Refuse("the link status is each bridge's own".into());
        }
        if !matches(&self.accept, name) {
            return Admit::Refuse("not accepted here (--receive)".into());
        }
        if let Some(why) = self.lockstep_now() {
            return Admit::Refuse(why.to_owned());
        }
        let Some(codec) = Codec::by_name(type_name) else {
            return Admit::Refuse(format!(
                "type {type_name:?} is not a rop message type of this build"
            ));
        };
        if let Some(k) = names::known(name)
            && k.type_name != codec.type_name
        {
            return Admit::Refuse(format!(
                "type {type_name:?}, but {name} carries {:?}",
                k.type_name
            ));
        }
        if payload.len() != codec.size {
            return Admit::Refuse(format!(
                "payload of {} bytes, {} has {}",
                payload.len(),
                codec.type_name,
                codec.size
            ));
        }
        if let Err(d) = codec.check(payload) {
            return Admit::Refuse(format!(
                "seq {} from source {:#x}: {d}",
                header.seq, header.source
            ));
        }
        if !self.chans.contains_key(name) && self.chans.len() >= MAX_SERVICES {
            return Admit::Refuse(format!(
                "the bridge publishes at most {MAX_SERVICES} services for its peers"
            ));
        }
        let chan = self.chans.entry(name.to_owned()).or_default();
        if let Some(why) = &chan.failed {
            return Admit::Refuse(why.clone());
        }
        if let Some(&last) = chan.last.get(&header.source)
            && header.seq <= last
            && header.seq != 1
        {
            return Admit::Stale;
        }
        if header.seq == 1 {
            // A publisher that started again: a new stream from this source.
            chan.last.remove(&header.source);
        }
        if chan.publisher.is_none() {
            match open_publisher(self.bus, name, codec.type_name, qos) {
                Ok(p) => chan.publisher = Some(p),
                Err(e) => {
                    let why = format!("cannot publish it here: {e:#}");
                    tracing::warn!("bridge: {name}: {why}");
                    chan.failed = Some(why.clone());
                    return Admit::Refuse(why);
                }
            }
        }
        Admit::Publish
    }
}

pub(crate) enum Admit {
    Publish,
    Stale,
    Refuse(String),
}

pub(crate) fn refuse(r: &mut Received, service: &str, why: String) {
    r.refused += 1;
    let per = entry(&mut r.services, service);
    per.refused += 1;
    if per.first_refusal.is_none() {
        tracing::warn!("bridge: refused a sample of {service}: {why}");
        per.first_refusal = Some(why);
    }
}

/// The report's entry for `service` (or [`OTHERS`] once [`MAX_REPORTED`] are listed).
pub(crate) fn entry<'r>(
    services: &'r mut BTreeMap<String, ReceivedService>,
    service: &str,
) -> &'r mut ReceivedService {
    let key = if services.contains_key(service) || services.len() < MAX_REPORTED {
        service
    } else {
        OTHERS
    };
    services.entry(key.to_owned()).or_default()
}

/// The QoS of `name` if the service exists in the run already.
/// Refuses to publish into a lockstep run: its processes take a sample by the tick in its
/// header, and a tick of another host's clock has no place among theirs.
pub(crate) fn existing_qos(bus: &Bus, name: &str) -> anyhow::Result<Option<Qos>> {
    let services = live::discover(bus.config())?;
    if let Some(why) = in_lockstep(bus, &services) {
        bail!(why);
    }
    Ok(services.into_iter().find(|i| i.name == name).map(|i| i.qos))
}

/// Why nothing from the peer may enter the run, if it is in lockstep.
pub(crate) fn in_lockstep(bus: &Bus, services: &[ServiceInfo]) -> Option<String> {
    let clock = names::CLOCK_TICK.name;
    services.iter().any(|i| i.name == clock).then(|| {
        format!(
            "run {} is in lockstep ({clock} exists): samples from another host cannot join \
             its ticks; bridge a real-time run (rop run --realtime), or only --send from this one",
            bus.run()
        )
    })
}

/// The settings of a service rop does not know, created here for a peer's samples.
const OTHER_QOS: Qos = Qos::stream(16);

/// Opens `name` for publishing: as it exists here, else as rop creates it, else as the
/// sending host created it (the sample's attachment), else with [`OTHER_QOS`].
pub(crate) fn open_publisher(
    bus: &Bus,
    name: &str,
    type_name: &str,
    sender: Option<Qos>,
) -> anyhow::Result<Box<dyn RawPublisher>> {
    let qos = match existing_qos(bus, name)? {
        Some(q) => q,
        None => names::known(name).map_or(sender.unwrap_or(OTHER_QOS), |k| k.qos),
    };
    Ok(live::publisher(bus, name, type_name, qos)?)
}

fn show(a: Option<SocketAddr>) -> String {
    a.map_or_else(
        || "no IP address: it connects only, or is serial".into(),
        |a| a.to_string(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_lists_a_bounded_number_of_services() {
        let mut m = BTreeMap::new();
        for i in 0..MAX_REPORTED + 10 {
            entry(&mut m, &format!("rop/x/{i}")).refused += 1;
        }
        entry(&mut m, "rop/x/0").refused += 1;
        assert_eq!(m.len(), MAX_REPORTED + 1);
        assert_eq!(m[OTHERS].refused, 10);
        assert_eq!(m["rop/x/0"].refused, 2);
    }
}
