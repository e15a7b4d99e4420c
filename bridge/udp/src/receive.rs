//! The receiving side: datagrams checked, reassembled, admitted and published.

use std::collections::BTreeMap;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Context, bail};
use rop_bridge::{Assembled, Assembler, Limits, LinkEvent, LinkMonitor, WireQos};

use crate::args::{Args, HOST_LOCAL, MAX_REPORTED, MAX_SERVICES, OTHERS};
use crate::report::{LinkReport, Received, ReceivedService};
use crate::shared::{Shared, Stop};
use rop_bus::bus::{Bus, Publisher, Stamp};
use rop_contracts::msg::{Header, LinkStatus, Message};
use rop_contracts::names::{self, LINK_STATUS, Qos};
use rop_record::Codec;
use rop_record::live::{self, RawPublisher, ServiceInfo};
use rop_record::recorder::matches;
use rop_record::watch::ServiceWatch;

/// One service being received.
#[derive(Default)]
pub(crate) struct RxChan {
    pub(crate) publisher: Option<Box<dyn RawPublisher>>,
    /// Why publishing it here failed (every later sample is refused for it).
    pub(crate) failed: Option<String>,
    /// Last published sequence number per source.
    pub(crate) last: BTreeMap<u64, u64>,
}

/// The receiving side.
pub(crate) struct Receiver<'b> {
    pub(crate) bus: &'b Bus,
    pub(crate) accept: Vec<String>,
    pub(crate) peer: SocketAddr,
    pub(crate) assembler: Assembler,
    pub(crate) chans: BTreeMap<String, RxChan>,
    /// The peer's last datagram counter.
    pub(crate) last_link: Option<u64>,
    /// The run's service files, to see a lockstep clock appear.
    pub(crate) watch: ServiceWatch,
    /// Why this run takes nothing from the peer (it went lockstep).
    pub(crate) lockstep: Option<String>,
    /// Partial samples the assembler dropped for a contradicting fragment.
    pub(crate) mismatches: u64,
    pub(crate) report: Received,
    /// Whether the peer is heard.
    pub(crate) monitor: LinkMonitor,
    /// The peer's last keepalive.
    pub(crate) peer_view: Option<LinkStatus>,
    /// Keepalive round trips: count, shortest, last, longest (ns).
    pub(crate) rtt: Option<(u64, u64, u64, u64)>,
    /// Valid datagrams from the peer.
    pub(crate) valid: u64,
    /// The view for the keepalives, and the sending side's count.
    pub(crate) shared: Arc<Shared>,
    /// `rop/health/link` here (`None`: `--no-status`, or the run is in lockstep).
    pub(crate) status: Option<Publisher<LinkStatus>>,
    /// Link status period, ns, and when the next is due.
    pub(crate) status_every_ns: u64,
    pub(crate) next_status_ns: u64,
    pub(crate) link: LinkReport,
}

impl<'b> Receiver<'b> {
    /// Creates the publishers of the exact `--receive` names of rop's own services.
    pub(crate) fn new(
        bus: &'b Bus,
        args: &Args,
        peer: SocketAddr,
        shared: Arc<Shared>,
    ) -> anyhow::Result<Self> {
        let timeout_ns = (args.fragment_timeout_s * 1e9).min(u64::MAX as f64) as u64;
        let link_timeout_ns = (args.link_timeout_s * 1e9).min(u64::MAX as f64) as u64;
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
        let (ip, port) = match peer.ip() {
            IpAddr::V4(v4) => (v4.to_ipv6_mapped().octets(), peer.port()),
            IpAddr::V6(v6) => (v6.octets(), peer.port()),
        };
        *shared.view.lock() = LinkStatus {
            silent_ns: u64::MAX,
            echo_ns: u64::MAX,
            rtt_ns: u64::MAX,
            peer_ip: ip,
            peer_port: port,
            timeout_ms: u32::try_from(link_timeout_ns / 1_000_000).unwrap_or(u32::MAX),
            ..LinkStatus::default()
        };
        let mut rx = Self {
            bus,
            accept: args.receive.clone(),
            peer,
            assembler: Assembler::new(Limits {
                timeout_ns,
                ..Limits::default()
            }),
            chans: BTreeMap::new(),
            last_link: None,
            watch: ServiceWatch::of_run(bus.config()),
            lockstep: None,
            mismatches: 0,
            report: Received::default(),
            monitor: LinkMonitor::new(link_timeout_ns),
            peer_view: None,
            rtt: None,
            valid: 0,
            shared,
            status,
            status_every_ns: (args.keepalive_s * 1e9) as u64,
            next_status_ns: 0,
            link: LinkReport {
                keepalive_s: args.keepalive_s,
                timeout_s: args.link_timeout_s,
                ..LinkReport::default()
            },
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

    pub(crate) fn run(&mut self, sock: &UdpSocket, stop: &Stop) -> anyhow::Result<()> {
        // Woken at least twice a status period, to publish it on time.
        let timeout = Duration::from_nanos(self.status_every_ns / 2)
            .clamp(Duration::from_millis(1), Duration::from_millis(50));
        sock.set_read_timeout(Some(timeout))
            .context("setting the socket's read timeout")?;
        let mut buf = vec![0u8; 65_536];
        while !stop.now() {
            self.assembler.expire(stop.clock.now_ns());
            self.supervise(stop.clock.now_ns())?;
            let (n, from) = match sock.recv_from(&mut buf) {
                Ok(x) => x,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    continue;
                }
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                    self.report.peer_unreachable += 1;
                    continue;
                }
                Err(e) => return Err(e).context("receiving from the UDP socket"),
            };
            self.datagram(&buf[..n], from, stop.clock.now_ns())?;
        }
        // What is in the socket's queue already arrived: handle it before leaving.
        sock.set_nonblocking(true)
            .context("setting the socket non-blocking")?;
        loop {
            match sock.recv_from(&mut buf) {
                Ok((n, from)) => self.datagram(&buf[..n], from, stop.clock.now_ns())?,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                    self.report.peer_unreachable += 1;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(_) => break,
            }
        }
        // Dropped for a timeout or for room, and those still waiting: they will not complete.
        self.report.incomplete =
            self.assembler.dropped() - self.mismatches + self.assembler.pending() as u64;
        self.report.duplicates = self.assembler.duplicates();
        let now = stop.clock.now_ns();
        if let Some(e) = self.monitor.check(now) {
            self.on_link(e, now)?;
        }
        Ok(())
    }

    /// Calls the link lost once the peer has been silent too long, and publishes the link
    /// status at its period.
    pub(crate) fn supervise(&mut self, now_ns: u64) -> anyhow::Result<()> {
        if let Some(e) = self.monitor.check(now_ns) {
            self.on_link(e, now_ns)?;
        }
        if now_ns >= self.next_status_ns {
            self.publish_status(now_ns)?;
            // On the period's grid; a late round (a stalled machine) does not catch up.
            self.next_status_ns = (self.next_status_ns + self.status_every_ns)
                .max(now_ns.saturating_add(self.status_every_ns));
        }
        Ok(())
    }

    /// Logs a change of the link and publishes the status at once.
    pub(crate) fn on_link(&mut self, e: LinkEvent, now_ns: u64) -> anyhow::Result<()> {
        let peer = self.peer;
        let s = |ns: u64| ns as f64 * 1e-9;
        match e {
            LinkEvent::Up => tracing::info!("bridge: link to {peer} up"),
            LinkEvent::Lost { silent_ns } => tracing::warn!(
                "bridge: link to {peer} lost: nothing heard for {:.2} s",
                s(silent_ns)
            ),
            LinkEvent::Restored { outage_ns } => tracing::warn!(
                "bridge: link to {peer} restored after {:.2} s without a datagram",
                s(outage_ns)
            ),
        }
        self.publish_status(now_ns)
    }

    /// The link as this side sees it now.
    pub(crate) fn view(&self, now_ns: u64) -> LinkStatus {
        let st = self.monitor.state(now_ns);
        let peer = self.peer_view.unwrap_or_default();
        LinkStatus {
            silent_ns: st.silent_ns,
            outages: st.outages,
            longest_outage_ns: st.longest_outage_ns,
            datagrams_received: self.valid,
            datagrams_lost: self.report.datagrams_lost,
            datagrams_sent: self.shared.sent.load(Ordering::Relaxed),
            peer_datagrams_received: peer.datagrams_received,
            peer_datagrams_lost: peer.datagrams_lost,
            rtt_ns: self.rtt.map_or(u64::MAX, |(_, _, last, _)| last),
            up: u8::from(st.up),
            peer_hears_us: u8::from(st.up && peer.up == 1),
            ..*self.shared.view.lock()
        }
    }

    /// Shares the view with the keepalives and publishes it here.
    pub(crate) fn publish_status(&mut self, now_ns: u64) -> anyhow::Result<()> {
        let v = self.view(now_ns);
        *self.shared.view.lock() = v;
        // A wall-clock stamp has no place in a lockstep run, should one begin here.
        if self.status.is_some() && self.lockstep_now().is_some() {
            tracing::warn!("bridge: no more link status on this bus: the run went lockstep");
            self.status = None;
        }
        if let Some(p) = &mut self.status {
            self.link.status_published += 1;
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
    pub(crate) fn link_report(&mut self, args: &Args, now_ns: u64) -> LinkReport {
        let st = self.monitor.state(now_ns);
        let s = |ns: u64| ns as f64 * 1e-9;
        let peer = self.peer_view.unwrap_or_default();
        LinkReport {
            keepalive_s: args.keepalive_s,
            timeout_s: args.link_timeout_s,
            up_at_end: st.up,
            first_heard_s: st.first_heard_ns.map(s),
            silent_at_end_s: st.heard.then(|| s(st.silent_ns)),
            outages: st.outages,
            longest_outage_s: s(st.longest_outage_ns),
            peer_hears_us: st.up && peer.up == 1,
            peer_datagrams_received: peer.datagrams_received,
            peer_datagrams_lost: peer.datagrams_lost,
            round_trips: self.rtt.map_or(0, |r| r.0),
            rtt_min_ms: self.rtt.map(|r| r.1 as f64 * 1e-6),
            rtt_last_ms: self.rtt.map(|r| r.2 as f64 * 1e-6),
            rtt_max_ms: self.rtt.map(|r| r.3 as f64 * 1e-6),
            ..std::mem::take(&mut self.link)
        }
    }

    /// A keepalive from the peer, arrived at `now_ns`: its view of the link, and the echo
    /// of this side's last keepalive (a round trip).
    pub(crate) fn keepalive(&mut self, s: &Assembled, now_ns: u64) {
        let why = if s.type_name != LinkStatus::TYPE_NAME {
            Some(format!(
                "type {:?}, not {}",
                s.type_name,
                LinkStatus::TYPE_NAME
            ))
        } else if s.payload.len() != std::mem::size_of::<LinkStatus>() {
            Some(format!(
                "payload of {} bytes, {} has {}",
                s.payload.len(),
                LinkStatus::TYPE_NAME,
                std::mem::size_of::<LinkStatus>()
            ))
        } else {
            let v: LinkStatus = bytemuck::pod_read_unaligned(&s.payload);
            match v.check() {
                Ok(()) => {
                    self.link.keepalives_received += 1;
                    self.peer_view = Some(v);
                    *self.shared.echo.lock() = Some((s.header.time_ns, now_ns));
                    if v.echo_ns != u64::MAX && v.echo_ns <= now_ns {
                        let rtt = now_ns - v.echo_ns;
                        let (n, lo, _, hi) = self.rtt.unwrap_or((0, u64::MAX, 0, 0));
                        self.rtt = Some((n + 1, lo.min(rtt), rtt, hi.max(rtt)));
                    }
                    None
                }
                Err(d) => Some(format!("seq {}: {d}", s.header.seq)),
            }
        };
        if let Some(why) = why {
            self.link.keepalives_refused += 1;
            if self.link.first_refused_keepalive.is_none() {
                tracing::warn!("bridge: refused a keepalive: {why}");
                self.link.first_refused_keepalive = Some(why);
            }
        }
    }

    /// Handles one datagram.
    pub(crate) fn datagram(
        &mut self,
        d: &[u8],
        from: SocketAddr,
        now_ns: u64,
    ) -> anyhow::Result<()> {
        let r = &mut self.report;
        if from != self.peer {
            r.foreign += 1;
            if r.first_foreign.is_none() {
                tracing::warn!("bridge: refused a datagram from {from} (not the peer)");
                r.first_foreign = Some(from.to_string());
            }
            return Ok(());
        }
        r.datagrams += 1;
        r.bytes += d.len() as u64;
        let frame = match rop_bridge::decode(d) {
            Ok(f) => f,
            Err(e) => {
                self.corrupt(format!("datagram of {} bytes: {e}", d.len()));
                return Ok(());
            }
        };
        match self.last_link {
            // A counter that starts again: the peer restarted.
            Some(last) if frame.link_seq > last => {
                self.report.datagrams_lost += frame.link_seq - last - 1;
            }
            _ => {}
        }
        self.last_link = Some(frame.link_seq);
        self.valid += 1;
        if let Some(e) = self.monitor.heard(now_ns) {
            self.on_link(e, now_ns)?;
        }
        match self.assembler.push(&frame, now_ns) {
            Ok(Some(s)) => self.deliver(s, now_ns),
            Ok(None) => Ok(()),
            Err(e) => {
                // The partial sample it contradicted is the assembler's drop, and counted
                // as corrupt here, not as incomplete.
                if matches!(e, rop_bridge::WireError::Mismatch { .. }) {
                    self.mismatches += 1;
                }
                self.corrupt(format!(
                    "fragment {} of {}: {e}",
                    frame.index, frame.service
                ));
                Ok(())
            }
        }
    }

    pub(crate) fn corrupt(&mut self, what: String) {
        self.report.corrupt += 1;
        if self.report.first_corrupt.is_none() {
            tracing::warn!("bridge: refused a corrupt datagram: {what}");
            self.report.first_corrupt = Some(what);
        }
    }

    /// Checks one complete sample and publishes it.
    pub(crate) fn deliver(&mut self, s: Assembled, now_ns: u64) -> anyhow::Result<()> {
        if s.service == LINK_STATUS.name {
            self.keepalive(&s, now_ns);
            return Ok(());
        }
        let verdict = self.admit(&s);
        let r = &mut self.report;
        let per = entry(&mut r.services, &s.service);
        match verdict {
            Admit::Publish => {
                let chan = self.chans.entry(s.service.clone()).or_default();
                let header = Header {
                    seq: s.header.seq,
                    tick: s.header.tick,
                    time_ns: s.header.time_ns,
                    source: s.header.source,
                };
                let p = chan.publisher.as_mut().context("publisher")?;
                match p.send(&header, &s.payload) {
                    Ok(()) => {
                        if let Some(last) = chan.last.insert(s.header.source, s.header.seq)
                            && s.header.seq > last + 1
                        {
                            per.lost += s.header.seq - last - 1;
                            r.lost += s.header.seq - last - 1;
                        }
                        per.published += 1;
                        r.published += 1;
                    }
                    Err(e) => refuse(r, &s.service, format!("publishing it here failed: {e}")),
                }
            }
            Admit::Stale => {
                per.stale += 1;
                r.stale += 1;
            }
            Admit::Refuse(why) => refuse(r, &s.service, why),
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

    /// What to do with a complete sample (steps 2 to 5 of the module docs); opens the
    /// service's publisher on its first accepted sample.
    pub(crate) fn admit(&mut self, s: &Assembled) -> Admit {
        let name = s.service.as_str();
        if name.starts_with(HOST_LOCAL) {
            return Admit::Refuse(format!("{HOST_LOCAL} is host-local"));
        }
        if !matches(&self.accept, name) {
            return Admit::Refuse("not accepted here (--receive)".into());
        }
        if let Some(why) = self.lockstep_now() {
            return Admit::Refuse(why.to_owned());
        }
        let Some(codec) = Codec::by_name(&s.type_name) else {
            return Admit::Refuse(format!(
                "type {:?} is not a rop message type of this build",
                s.type_name
            ));
        };
        if let Some(k) = names::known(name)
            && k.type_name != codec.type_name
        {
            return Admit::Refuse(format!(
                "type {:?}, but {name} carries {:?}",
                s.type_name, k.type_name
            ));
        }
        if s.payload.len() != codec.size {
            return Admit::Refuse(format!(
                "payload of {} bytes, {} has {}",
                s.payload.len(),
                codec.type_name,
                codec.size
            ));
        }
        if let Err(d) = codec.check(&s.payload) {
            return Admit::Refuse(format!(
                "seq {} from source {:#x}: {d}",
                s.header.seq, s.header.source
            ));
        }
        if !self.chans.contains_key(name) && self.chans.len() >= MAX_SERVICES {
            return Admit::Refuse(format!(
                "the bridge publishes at most {MAX_SERVICES} services for its peer"
            ));
        }
        let chan = self.chans.entry(name.to_owned()).or_default();
        if let Some(why) = &chan.failed {
            return Admit::Refuse(why.clone());
        }
        if let Some(&last) = chan.last.get(&s.header.source)
            && s.header.seq <= last
            && s.header.seq != 1
        {
            return Admit::Stale;
        }
        if s.header.seq == 1 {
            // A publisher that started again: a new stream from this source.
            chan.last.remove(&s.header.source);
        }
        if chan.publisher.is_none() {
            let opened = open_publisher(self.bus, name, codec.type_name, s.qos);
            match opened {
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

/// Opens `name` for publishing: as it exists here, else as rop creates it, else with the
/// peer's settings (checked).
pub(crate) fn open_publisher(
    bus: &Bus,
    name: &str,
    type_name: &str,
    peer: WireQos,
) -> anyhow::Result<Box<dyn RawPublisher>> {
    let qos = match existing_qos(bus, name)? {
        Some(q) => q,
        None => match names::known(name) {
            Some(k) => k.qos,
            None => {
                let q = Qos {
                    history: peer.history as usize,
                    buffer: peer.buffer as usize,
                    publishers: peer.publishers as usize,
                    subscribers: peer.subscribers as usize,
                    nodes: peer.nodes as usize,
                };
                let sane = q.buffer >= 1
                    && q.history <= q.buffer
                    && (1..=64).contains(&q.publishers)
                    && (1..=256).contains(&q.subscribers)
                    && (1..=256).contains(&q.nodes)
                    && q.buffer <= 4096;
                if !sane {
                    bail!("the peer's settings for it are out of range: {q:?}");
                }
                q
            }
        },
    };
    Ok(live::publisher(bus, name, type_name, qos)?)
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
