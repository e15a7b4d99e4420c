//! `rop bridge`: carries chosen services of a run to a peer bridge on another host, over
//! UDP, and publishes what the peer sends that this side accepts.
//!
//! The datalink of the report (gcs, onboard1 and onboard2 exchanging `extman0`, replan
//! commands and the trajectory in `ExtTraj[0..19]` chunks) as a gateway: one bridge per
//! host, each the other's `--peer`. What goes out (`--send`) is found by name among the
//! run's services as they appear, received zero-copy and split into datagrams in the wire
//! form of [`rop_bridge`] (a trajectory sample's unused points are not sent). What comes in
//! is checked before anything local sees it, in this order, and refused (counted, the
//! first of each service logged and reported) when:
//!
//! 1. the datagram is not from `--peer` (*foreign*) or does not decode (*corrupt*: magic,
//!    version, CRC-32, every length; the error names the field and its offset);
//! 2. the service is not accepted by `--receive`, or is host-local (`rop/clock/`: the
//!    lockstep protocol never crosses hosts);
//! 3. its type is not a rop message type of this build, is not the type rop gives that
//!    service, or its size differs;
//! 4. the sample fails [`crate::msg::Message::check`] (a NaN, a count beyond its array);
//! 5. its sequence number is not newer than the last published from its source (*stale*:
//!    UDP may duplicate and reorder; a gap counts as *lost*).
//!
//! An accepted sample is published with its header as sent (sequence, tick, time, source),
//! so local subscribers count the link's losses like any other. Exact `--receive` names of
//! rop's own services are created at start, so local readers can subscribe before the link
//! is up. The bridge is not a lockstep participant: it moves samples in wall time (a
//! real-time run, a HIL rig, a ground station), and what it does is in its report (stdout,
//! and `--report FILE`).
//!
//! The link itself is supervised: the sending thread sends the peer a keepalive every
//! `--keepalive-s` (this side's [`LinkStatus`] as a sample of [`LINK_STATUS`], so the peer
//! learns whether it is heard, and the echo of the peer's last keepalive, for the round
//! trip); the receiving side's [`LinkMonitor`] calls the link lost after
//! `--link-timeout-s` without a valid datagram and restored at the next, logs both, and
//! publishes the status on this host's bus (not in lockstep). `--rate` thins a service
//! for a narrow link and numbers the samples kept anew.

use std::collections::BTreeMap;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use rop_bridge::{
    Assembled, Assembler, Encoder, Limits, LinkEvent, LinkMonitor, Sample, SampleHeader, WireQos,
};
use serde::Serialize;

use crate::bus::{Bus, Publisher, RunId, Stamp};
use crate::clock::Monotonic;
use crate::msg::{Header, LinkStatus, Message, source_id};
use crate::names::{self, LINK_STATUS, Qos};
use crate::record::Codec;
use crate::record::live::{self, Drain, Pending, RawPublisher, ServiceInfo};
use crate::record::recorder::{attach, matches, waitset};
use crate::record::watch::ServiceWatch;
use crate::runtime::Shutdown;

/// Services that never cross hosts: the lockstep protocol of one host's run.
pub const HOST_LOCAL: &str = "rop/clock/";
/// Most services a bridge publishes for its peer (a `--receive` prefix could otherwise let
/// the peer create services without end).
pub const MAX_SERVICES: usize = 64;
/// Most services the report lists by name; the counts of any others go under [`OTHERS`].
pub const MAX_REPORTED: usize = 256;
/// The report's entry for services beyond [`MAX_REPORTED`].
pub const OTHERS: &str = "(other services)";

/// Arguments of `rop bridge`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run id (the run's namespace on this host).
    #[arg(long)]
    pub run: String,
    /// Local UDP address (`IP:PORT`): datagrams from the peer arrive here and go out from
    /// here.
    #[arg(long)]
    pub bind: SocketAddr,
    /// The peer bridge's `--bind` address (`IP:PORT` or `HOST:PORT`, resolved once at
    /// start); datagrams from any other address are refused.
    #[arg(long)]
    pub peer: String,
    /// Services sent to the peer (comma separated; a name ending in `/` is a prefix).
    #[arg(long, value_delimiter = ',')]
    pub send: Vec<String>,
    /// Services accepted from the peer and published here (same form). Nothing else is.
    #[arg(long, value_delimiter = ',')]
    pub receive: Vec<String>,
    /// Send at most this many samples a second of a service (`NAME=HZ`, comma separated or
    /// repeated; a name ending in `/` is a prefix of `--send`'s services; where several
    /// match, the exact name, else the longest prefix), counted in the samples' own time
    /// (`time_ns`: simulated time from a lockstep run; samples whose time does not advance
    /// are thinned to the first), per source. The samples kept are numbered anew (1, 2, 3,
    /// ...), so the far side's sequence gaps are the link's losses alone; their tick and
    /// time stay as published.
    #[arg(long, value_delimiter = ',')]
    pub rate: Vec<String>,
    /// Largest datagram, bytes (256 to 65507; 1200 fits a 1500-byte link MTU).
    #[arg(long, default_value_t = rop_bridge::DEFAULT_MTU)]
    pub mtu: usize,
    /// Look for new services to send this often, s (only when the run's service files
    /// changed).
    #[arg(long, default_value_t = 0.2)]
    pub discover_every_s: f64,
    /// A sample whose fragments have not all arrived this long after the first is dropped
    /// (counted as incomplete), s.
    #[arg(long, default_value_t = 1.0)]
    pub fragment_timeout_s: f64,
    /// Receive buffer of the socket, bytes (a burst of whole segments arrives at once;
    /// the kernel caps it at `net.core.rmem_max`, and the report says what it granted).
    #[arg(long, default_value_t = 4 << 20)]
    pub recv_buffer_bytes: usize,
    /// Send the peer a keepalive (this side's link status) this often, s, so each side
    /// knows whether the link is up even when no data flows.
    #[arg(long, default_value_t = 0.25)]
    pub keepalive_s: f64,
    /// Call the link lost when nothing valid came from the peer for this long, s (at least
    /// twice `--keepalive-s`).
    #[arg(long, default_value_t = 1.0)]
    pub link_timeout_s: f64,
    /// Publish no link status (`rop/health/link`) on this host's bus (`rop run` sets it in
    /// lockstep, where only the run's own clock may stamp samples).
    #[arg(long)]
    pub no_status: bool,
    /// Lockstep: send from the run as its lagging participant in this slot (`rop run` sets
    /// it), so the run never outruns the bridge and nothing is lost before sending.
    #[arg(long)]
    pub slot: Option<u32>,
    /// Lockstep: before joining, wait until the participants in slots 0..N have joined
    /// (they create their services first).
    #[arg(long, default_value_t = 0)]
    pub await_slots: u32,
    /// Lockstep: the run may be at most this many ticks ahead of the bridge (1 to 32).
    #[arg(long, default_value_t = crate::names::MAX_LAG_TICKS, value_parser = clap::value_parser!(u64).range(1..=crate::names::MAX_LAG_TICKS))]
    pub lag_ticks: u64,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Also write the report (JSON) to this file.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// Per service, what went out.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SentService {
    /// Samples sent.
    pub samples: u64,
    /// Samples not sent, by `--rate`.
    pub decimated: u64,
    /// Datagrams sent.
    pub datagrams: u64,
    /// Bytes sent (datagrams, UDP payload).
    pub bytes: u64,
}

/// What the sending side did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Sent {
    /// Samples sent, all services.
    pub samples: u64,
    /// Samples not sent, by `--rate`, all services.
    pub decimated: u64,
    /// Datagrams sent (keepalives included).
    pub datagrams: u64,
    /// Bytes sent.
    pub bytes: u64,
    /// Keepalives sent.
    pub keepalives: u64,
    /// Datagrams the socket would not send (e.g. the peer's port unreachable); not retried.
    pub send_errors: u64,
    /// The first of them.
    pub first_send_error: Option<String>,
    /// Samples found lost on the way from their publishers to the bridge (sequence gaps).
    pub lost_before_sending: u64,
    /// Services matched by `--send` that could not be subscribed to, with the reason.
    pub skipped: BTreeMap<String, String>,
    /// Per service.
    pub services: BTreeMap<String, SentService>,
}

/// Per service, what came in.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ReceivedService {
    /// Samples published here.
    pub published: u64,
    /// Samples refused (steps 2 to 4 of the module docs, or the local publish failed).
    pub refused: u64,
    /// The first refusal, with its reason.
    pub first_refusal: Option<String>,
    /// Samples missing between two published ones (sequence gaps, per source).
    pub lost: u64,
    /// Samples not newer than the last published from their source (dropped).
    pub stale: u64,
}

/// What the receiving side did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Received {
    /// Datagrams from the peer (keepalives included).
    pub datagrams: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Datagrams the peer sent that never arrived (gaps in its datagram counter).
    pub datagrams_lost: u64,
    /// Datagrams that did not decode, or contradicted earlier fragments of their sample.
    pub corrupt: u64,
    /// The first of them: what is wrong and where.
    pub first_corrupt: Option<String>,
    /// Datagrams from an address other than `--peer` (refused unread).
    pub foreign: u64,
    /// The first such address.
    pub first_foreign: Option<String>,
    /// Receive errors reporting the peer unreachable (ICMP), not fatal.
    pub peer_unreachable: u64,
    /// Samples dropped with fragments missing (timeout or too many incomplete at once).
    pub incomplete: u64,
    /// Datagrams of samples already complete (the link duplicated them), ignored.
    pub duplicates: u64,
    /// Samples published here, all services.
    pub published: u64,
    /// Samples refused, all services.
    pub refused: u64,
    /// Samples lost, all services.
    pub lost: u64,
    /// Stale samples, all services.
    pub stale: u64,
    /// Per service (including refused ones).
    pub services: BTreeMap<String, ReceivedService>,
}

/// The bridge's report.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Run id.
    pub run: String,
    /// Local address.
    pub bind: String,
    /// Peer address.
    pub peer: String,
    /// Largest datagram.
    pub mtu: usize,
    /// The socket's receive buffer as the kernel granted it, bytes (Linux reports twice
    /// what it counts against the limit).
    pub recv_buffer_bytes: usize,
    /// Wall time the bridge ran, s.
    pub wall_s: f64,
    /// The sending side.
    pub sent: Sent,
    /// The receiving side.
    pub received: Received,
    /// The link to the peer.
    pub link: LinkReport,
}

/// The link, as the keepalives and the peer's data showed it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LinkReport {
    /// Keepalive period, s.
    pub keepalive_s: f64,
    /// Silence after which the link counts as lost, s.
    pub timeout_s: f64,
    /// The peer was heard within the timeout when the bridge stopped.
    pub up_at_end: bool,
    /// When the peer was first heard, s after the bridge started (`null`: never).
    pub first_heard_s: Option<f64>,
    /// Time since the last valid datagram from the peer when the bridge stopped, s
    /// (`null`: never heard).
    pub silent_at_end_s: Option<f64>,
    /// Outages: times the peer went unheard for longer than the timeout.
    pub outages: u64,
    /// Longest outage, s (the one still going on at the end included).
    pub longest_outage_s: f64,
    /// Keepalives received from the peer.
    pub keepalives_received: u64,
    /// Keepalives refused (wrong type or size, or failing the check); the first reason.
    pub keepalives_refused: u64,
    /// The first refused keepalive, and why.
    pub first_refused_keepalive: Option<String>,
    /// The peer's last keepalive said it heard this side.
    pub peer_hears_us: bool,
    /// Datagrams the peer said it received from this side (its last keepalive).
    pub peer_datagrams_received: u64,
    /// Datagrams of this side's the peer said it found missing (its last keepalive).
    pub peer_datagrams_lost: u64,
    /// Round trips of the keepalives measured (a keepalive out, the peer's echo of it back).
    pub round_trips: u64,
    /// Their shortest, last and longest, ms (`null`: none measured).
    pub rtt_min_ms: Option<f64>,
    /// The last.
    pub rtt_last_ms: Option<f64>,
    /// The longest.
    pub rtt_max_ms: Option<f64>,
    /// Link status samples published on this host's bus (`rop/health/link`).
    pub status_published: u64,
}

/// What the two sides of one bridge share: the receiving side's view of the link (the
/// sending side puts it in every keepalive) and the sending side's datagram count.
#[derive(Default)]
struct Shared {
    view: parking_lot::Mutex<LinkStatus>,
    /// The peer's last keepalive: its send time (the peer's clock) and when it arrived
    /// (ours), for the echo in the next keepalive.
    echo: parking_lot::Mutex<Option<(u64, u64)>>,
    sent: AtomicU64,
}

/// When to stop.
#[derive(Clone)]
struct Stop {
    shutdown: Shutdown,
    clock: Monotonic,
    duration: Option<Duration>,
}

impl Stop {
    fn now(&self) -> bool {
        self.shutdown.requested() || self.duration.is_some_and(|d| self.clock.elapsed() >= d)
    }
}

/// Checks one `--send` / `--receive` list.
fn check_patterns(flag: &str, patterns: &[String]) -> anyhow::Result<()> {
    for p in patterns {
        if p.is_empty() {
            bail!("{flag}: an empty service name");
        }
        if p == LINK_STATUS.name {
            bail!(
                "{flag} {p:?}: the link status is each bridge's own; its keepalive carries it \
                 to the peer, which reports it (`link` in its report)"
            );
        }
        // A wider prefix (`rop/`) may include it: those services are skipped.
        if p.starts_with(HOST_LOCAL) {
            bail!(
                "{flag} {p:?}: the lockstep protocol ({HOST_LOCAL}) is one host's own and never \
                 crosses to another"
            );
        }
    }
    Ok(())
}

/// Whether one pattern can match a name the other matches.
fn overlap(a: &str, b: &str) -> bool {
    a == b || (a.ends_with('/') && b.starts_with(a)) || (b.ends_with('/') && a.starts_with(b))
}

/// The `--rate` entries: (name or prefix, least time between two samples kept, ns).
fn rates(args: &Args) -> anyhow::Result<Vec<(String, u64)>> {
    args.rate
        .iter()
        .map(|r| {
            let (name, hz) = r
                .rsplit_once('=')
                .with_context(|| format!("--rate {r:?}: not NAME=HZ"))?;
            if name.is_empty() {
                bail!("--rate {r:?}: an empty service name");
            }
            if !args.send.iter().any(|s| overlap(s, name)) {
                bail!("--rate {r:?}: {name:?} is not among what --send sends");
            }
            let hz: f64 = hz
                .parse()
                .ok()
                .filter(|h: &f64| h.is_finite() && *h > 0.0 && *h <= 1e6)
                .with_context(|| {
                    format!("--rate {r:?}: {hz:?} is not a rate in Hz (above 0, at most 1e6)")
                })?;
            Ok((name.to_owned(), (1e9 / hz).round() as u64))
        })
        .collect()
}

/// The period of the `--rate` rule for `name`: the most specific one that matches (an
/// exact name, else the longest prefix).
fn rate_for(rates: &[(String, u64)], name: &str) -> Option<u64> {
    rates
        .iter()
        .filter(|(p, _)| matches(std::slice::from_ref(p), name))
        .max_by_key(|(p, _)| p.len())
        .map(|(_, ns)| *ns)
}

/// Keeps at most one sample per period of the samples' own time, per source, on the
/// period's grid (30 Hz from a 100 Hz stream keeps 30 a second, not 25), and numbers the
/// kept ones anew per source.
#[derive(Clone, Debug)]
struct Decimator {
    period_ns: u64,
    /// Per source: when the next sample is due, and how many were kept.
    sources: BTreeMap<u64, (u64, u64)>,
}

impl Decimator {
    fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            sources: BTreeMap::new(),
        }
    }

    /// The sequence number to send a sample of `source` at `time_ns` with, or `None` to
    /// skip it. A publisher that started again (`seq` 1, or time going back) starts anew.
    fn keep(&mut self, source: u64, seq: u64, time_ns: u64) -> Option<u64> {
        let p = self.period_ns;
        let (due, kept) = self.sources.entry(source).or_insert((time_ns, 0));
        if seq == 1 || time_ns.saturating_add(p) < *due {
            *due = time_ns;
        }
        if time_ns < *due {
            return None;
        }
        *due = due.saturating_add(p);
        if *due <= time_ns {
            // A silence longer than a period: the grid starts again here.
            *due = time_ns.saturating_add(p);
        }
        *kept += 1;
        Some(*kept)
    }
}

/// Checks the arguments before anything is opened; returns the peer's address.
fn check_args(args: &Args) -> anyhow::Result<SocketAddr> {
    if args.send.is_empty() && args.receive.is_empty() {
        bail!("nothing to bridge: give --send and/or --receive (service names or prefixes)");
    }
    check_patterns("--send", &args.send)?;
    check_patterns("--receive", &args.receive)?;
    for s in &args.send {
        if let Some(r) = args.receive.iter().find(|r| overlap(s, r)) {
            bail!(
                "--send {s:?} and --receive {r:?} overlap: a service both sent and received \
                 would loop between the hosts"
            );
        }
    }
    let peer = resolve(&args.peer, args.bind)?;
    if args.bind == peer {
        bail!("--bind and --peer are the same address ({})", args.bind);
    }
    if !(args.discover_every_s.is_finite() && args.discover_every_s > 0.0) {
        bail!(
            "--discover-every-s {}: must be a positive number of seconds",
            args.discover_every_s
        );
    }
    if !(args.fragment_timeout_s.is_finite() && args.fragment_timeout_s > 0.0) {
        bail!(
            "--fragment-timeout-s {}: must be a positive number of seconds",
            args.fragment_timeout_s
        );
    }
    if !(args.keepalive_s.is_finite() && (0.001..=3600.0).contains(&args.keepalive_s)) {
        bail!(
            "--keepalive-s {}: must be a number of seconds from 0.001 to 3600",
            args.keepalive_s
        );
    }
    if !(args.link_timeout_s.is_finite() && args.link_timeout_s >= 2.0 * args.keepalive_s) {
        bail!(
            "--link-timeout-s {}: must be at least twice --keepalive-s ({} s), or one late \
             keepalive would count as an outage",
            args.link_timeout_s,
            args.keepalive_s
        );
    }
    if args.link_timeout_s > 86_400.0 {
        bail!(
            "--link-timeout-s {}: at most 86400 s (a day)",
            args.link_timeout_s
        );
    }
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d >= 0.0)
    {
        bail!("--duration-s {d}: must be a number of seconds, 0 or more");
    }
    Encoder::new(args.mtu).with_context(|| format!("--mtu {}", args.mtu))?;
    rates(args)?;
    if let Some(slot) = args.slot {
        if !args.receive.is_empty() {
            bail!(
                "--slot {slot} with --receive: a lockstep run takes nothing from another host \
                 (its ticks are its own)"
            );
        }
        if args.send.is_empty() {
            bail!("--slot {slot}: nothing to send (--send)");
        }
        if slot as usize >= crate::names::MAX_PARTICIPANTS {
            bail!(
                "--slot {slot}: lockstep slots are 0..{}",
                crate::names::MAX_PARTICIPANTS
            );
        }
    }
    Ok(peer)
}

/// The address of `peer` (`IP:PORT` or `HOST:PORT`) in the family of `bind`.
fn resolve(peer: &str, bind: SocketAddr) -> anyhow::Result<SocketAddr> {
    use std::net::ToSocketAddrs;
    let all: Vec<SocketAddr> = peer
        .to_socket_addrs()
        .with_context(|| format!("--peer {peer:?}: not an address (IP:PORT or HOST:PORT)"))?
        .collect();
    all.iter()
        .copied()
        .find(|a| a.is_ipv4() == bind.is_ipv4())
        .with_context(|| {
            format!(
                "--peer {peer:?}: no {} address (found {all:?}) to reach from --bind {bind}",
                if bind.is_ipv4() { "IPv4" } else { "IPv6" }
            )
        })
}

/// Checks a `rop bridge` command line (`argv[0]` = `bridge`) as `rop bridge` would, without
/// opening anything: `rop run --bridge-arg` refuses a bad one before any process starts.
pub fn check(argv: &[String]) -> anyhow::Result<Args> {
    #[derive(clap::Parser)]
    struct Line {
        #[command(flatten)]
        args: Args,
    }
    let line = <Line as clap::Parser>::try_parse_from(argv)
        .map_err(|e| anyhow::anyhow!("{}", e.render().to_string().trim_end()))?;
    check_args(&line.args)?;
    Ok(line.args)
}

/// Runs `rop bridge`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let peer = check_args(&args)?;
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    let run = RunId::new(&args.run)?;
    let sock = UdpSocket::bind(args.bind)
        .with_context(|| format!("cannot bind UDP address {}", args.bind))?;
    rustix::net::sockopt::set_socket_recv_buffer_size(&sock, args.recv_buffer_bytes)
        .context("setting the socket's receive buffer")?;
    let local = sock.local_addr().context("reading the socket's address")?;
    let granted = rustix::net::sockopt::socket_recv_buffer_size(&sock)
        .context("reading the socket's receive buffer")?;
    if granted < args.recv_buffer_bytes {
        tracing::warn!(
            "bridge: the kernel granted a receive buffer of {granted} bytes, not {} \
             (net.core.rmem_max)",
            args.recv_buffer_bytes
        );
    }
    let stop = Stop {
        shutdown,
        clock: Monotonic::start(),
        duration: args.duration_s.map(Duration::from_secs_f64),
    };
    let rx_bus = Bus::new(&run, &format!("rop-bridge-rx-{}", std::process::id()))?;
    let shared = Arc::new(Shared::default());
    let mut rx = Receiver::new(&rx_bus, &args, peer, Arc::clone(&shared))?;
    eprintln!(
        "rop bridge: run {run}, {local} <-> {peer}: sending {}, receiving {} (stop with Ctrl-C)",
        list(&args.send),
        list(&args.receive)
    );
    // The sending side runs even with nothing to send: it sends the keepalives.
    let tx = {
        let sock = sock.try_clone().context("cloning the UDP socket")?;
        let (run, stop, shared) = (run.clone(), stop.clone(), Arc::clone(&shared));
        let tx = TxArgs {
            patterns: args.send.clone(),
            rates: rates(&args)?,
            slot: args.slot,
            await_slots: args.await_slots,
            lag_ticks: args.lag_ticks,
            mtu: args.mtu,
            discover_every: Duration::from_secs_f64(args.discover_every_s),
            keepalive: Duration::from_secs_f64(args.keepalive_s),
        };
        std::thread::Builder::new()
            .name("bridge-tx".into())
            .spawn(move || {
                let sent = send_loop(&run, &sock, peer, &tx, &shared, &stop);
                // A sending side that failed stops the receiving side too: the error
                // is the bridge's.
                if sent.is_err() {
                    stop.shutdown.request();
                }
                sent
            })
            .context("starting the sending thread")?
    };
    let rx_result = rx.run(&sock, &stop);
    // Whatever ended the receiving side ends the sending side too.
    stop.shutdown.request();
    let sent = tx
        .join()
        .map_err(|_| anyhow::anyhow!("the sending thread panicked"))??;
    rx_result?;
    let link = rx.link_report(&args, stop.clock.now_ns());
    let report = Report {
        run: run.as_str().to_owned(),
        bind: local.to_string(),
        peer: peer.to_string(),
        mtu: args.mtu,
        recv_buffer_bytes: granted,
        wall_s: stop.clock.elapsed().as_secs_f64(),
        sent,
        received: rx.report,
        link,
    };
    let text = serde_json::to_string_pretty(&report)?;
    if let Some(path) = &args.report {
        std::fs::write(path, &text)
            .with_context(|| format!("writing the report to {}", path.display()))?;
    }
    let r = &report.received;
    let l = &report.link;
    eprintln!(
        "rop bridge: link {} at the end, {} outages (longest {:.2} s), {} keepalives received",
        if l.up_at_end { "up" } else { "down" },
        l.outages,
        l.longest_outage_s,
        l.keepalives_received
    );
    eprintln!(
        "rop bridge: sent {} samples ({} datagrams, {} bytes, {} send errors); received {} \
         datagrams: published {}, refused {}, lost {}, stale {}, incomplete {}, corrupt {}, \
         foreign {}",
        report.sent.samples,
        report.sent.datagrams,
        report.sent.bytes,
        report.sent.send_errors,
        r.datagrams,
        r.published,
        r.refused,
        r.lost,
        r.stale,
        r.incomplete,
        r.corrupt,
        r.foreign
    );
    println!("{text}");
    Ok(())
}

fn list(p: &[String]) -> String {
    if p.is_empty() {
        "nothing".into()
    } else {
        p.join(",")
    }
}

fn wire_qos(q: Qos) -> WireQos {
    let n = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
    WireQos {
        history: n(q.history),
        buffer: n(q.buffer),
        publishers: n(q.publishers),
        subscribers: n(q.subscribers),
        nodes: n(q.nodes),
    }
}

fn wire_header(h: &Header) -> SampleHeader {
    SampleHeader {
        seq: h.seq,
        tick: h.tick,
        time_ns: h.time_ns,
        source: h.source,
    }
}

/// One service being sent (read without a listener of its own: the sending loop's
/// listeners are in a separate list, attached to its WaitSet).
struct TxChan {
    info: ServiceInfo,
    ch: Box<dyn Drain>,
    /// Last sequence number per source, for gaps before the bridge.
    last: BTreeMap<u64, u64>,
    /// `--rate`, if one matches.
    rate: Option<Decimator>,
}

/// What the sending side is told.
struct TxArgs {
    patterns: Vec<String>,
    rates: Vec<(String, u64)>,
    /// Lockstep: the lagging participant's slot, the slots to await, the lag bound.
    slot: Option<u32>,
    await_slots: u32,
    lag_ticks: u64,
    mtu: usize,
    discover_every: Duration,
    keepalive: Duration,
}

/// The sending side's channels: what it reads, and the listeners that wake it.
#[derive(Default)]
struct TxChans {
    chans: Vec<TxChan>,
    listeners: Vec<Listener<ipc::Service>>,
}

impl TxChans {
    /// Subscribes to the services `--send` matches that appeared since the last call;
    /// those for which `listen` holds also get a listener. True if any was added.
    fn discover(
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
    fn clear(&self) -> anyhow::Result<()> {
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
fn send_loop(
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
        let guards = attach(&ws, &rx.listeners)?;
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
                crate::clock::sleep(wait);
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
fn send_lockstep(
    bus: &Bus,
    fwd: &mut Forwarder<'_>,
    rx: &mut TxChans,
    tx: &TxArgs,
    slot: u32,
    shared: &Shared,
    stop: &Stop,
    sent: &mut Sent,
) -> anyhow::Result<()> {
    use crate::lockstep::{Lagging, Seen};
    let wake = crate::lockstep::wake_listener(bus)?;
    let mut part = Lagging::prepare(bus, slot, tx.lag_ticks)?;
    let short = |i: &ServiceInfo| i.qos.buffer < tx.lag_ticks as usize + 1;
    let mut watch = ServiceWatch::of_run(bus.config());
    // Until the others joined: subscribe as their services appear.
    let want = crate::lockstep::join_mask(slot, tx.await_slots);
    if want != 0 {
        let mut acks = bus.subscriber(&crate::names::CLOCK_ACK)?;
        let joined = crate::lockstep::await_joins(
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
        let wake_guard = attach(&ws, [&wake])?;
        let guards = attach(&ws, &rx.listeners)?;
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
struct Forwarder<'s> {
    sock: &'s UdpSocket,
    peer: SocketAddr,
    enc: Encoder,
    samples: Pending,
    dgrams: Vec<Vec<u8>>,
    /// Keepalives tried (their sequence numbers).
    keepalive_seq: u64,
    /// When the next keepalive is due (time since the bridge started), and the period.
    next_keepalive: Duration,
    keepalive_every: Duration,
}

impl Forwarder<'_> {
    /// Drains every channel and sends what it held.
    fn forward_all(&mut self, chans: &mut [TxChan], sent: &mut Sent) -> anyhow::Result<()> {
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
    fn keepalive_if_due(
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
    fn until_keepalive(&self, stop: &Stop) -> Duration {
        self.next_keepalive.saturating_sub(stop.clock.elapsed())
    }

    /// Sends the receiving side's view of the link to the peer.
    fn keepalive(&mut self, shared: &Shared, sent: &mut Sent, now_ns: u64) -> anyhow::Result<()> {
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
fn transmit(sock: &UdpSocket, peer: SocketAddr, dgrams: &[Vec<u8>], sent: &mut Sent) -> (u64, u64) {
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

/// One service being received.
#[derive(Default)]
struct RxChan {
    publisher: Option<Box<dyn RawPublisher>>,
    /// Why publishing it here failed (every later sample is refused for it).
    failed: Option<String>,
    /// Last published sequence number per source.
    last: BTreeMap<u64, u64>,
}

/// The receiving side.
struct Receiver<'b> {
    bus: &'b Bus,
    accept: Vec<String>,
    peer: SocketAddr,
    assembler: Assembler,
    chans: BTreeMap<String, RxChan>,
    /// The peer's last datagram counter.
    last_link: Option<u64>,
    /// The run's service files, to see a lockstep clock appear.
    watch: ServiceWatch,
    /// Why this run takes nothing from the peer (it went lockstep).
    lockstep: Option<String>,
    /// Partial samples the assembler dropped for a contradicting fragment.
    mismatches: u64,
    report: Received,
    /// Whether the peer is heard.
    monitor: LinkMonitor,
    /// The peer's last keepalive.
    peer_view: Option<LinkStatus>,
    /// Keepalive round trips: count, shortest, last, longest (ns).
    rtt: Option<(u64, u64, u64, u64)>,
    /// Valid datagrams from the peer.
    valid: u64,
    /// The view for the keepalives, and the sending side's count.
    shared: Arc<Shared>,
    /// `rop/health/link` here (`None`: `--no-status`, or the run is in lockstep).
    status: Option<Publisher<LinkStatus>>,
    /// Link status period, ns, and when the next is due.
    status_every_ns: u64,
    next_status_ns: u64,
    link: LinkReport,
}

impl<'b> Receiver<'b> {
    /// Creates the publishers of the exact `--receive` names of rop's own services.
    fn new(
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

    fn run(&mut self, sock: &UdpSocket, stop: &Stop) -> anyhow::Result<()> {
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
    fn supervise(&mut self, now_ns: u64) -> anyhow::Result<()> {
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
    fn on_link(&mut self, e: LinkEvent, now_ns: u64) -> anyhow::Result<()> {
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
    fn view(&self, now_ns: u64) -> LinkStatus {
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
    fn publish_status(&mut self, now_ns: u64) -> anyhow::Result<()> {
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
    fn link_report(&mut self, args: &Args, now_ns: u64) -> LinkReport {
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
    fn keepalive(&mut self, s: &Assembled, now_ns: u64) {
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
    fn datagram(&mut self, d: &[u8], from: SocketAddr, now_ns: u64) -> anyhow::Result<()> {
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

    fn corrupt(&mut self, what: String) {
        self.report.corrupt += 1;
        if self.report.first_corrupt.is_none() {
            tracing::warn!("bridge: refused a corrupt datagram: {what}");
            self.report.first_corrupt = Some(what);
        }
    }

    /// Checks one complete sample and publishes it.
    fn deliver(&mut self, s: Assembled, now_ns: u64) -> anyhow::Result<()> {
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
    fn lockstep_now(&mut self) -> Option<&str> {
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
    fn admit(&mut self, s: &Assembled) -> Admit {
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

enum Admit {
    Publish,
    Stale,
    Refuse(String),
}

fn refuse(r: &mut Received, service: &str, why: String) {
    r.refused += 1;
    let per = entry(&mut r.services, service);
    per.refused += 1;
    if per.first_refusal.is_none() {
        tracing::warn!("bridge: refused a sample of {service}: {why}");
        per.first_refusal = Some(why);
    }
}

/// The report's entry for `service` (or [`OTHERS`] once [`MAX_REPORTED`] are listed).
fn entry<'r>(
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
fn existing_qos(bus: &Bus, name: &str) -> anyhow::Result<Option<Qos>> {
    let services = live::discover(bus.config())?;
    if let Some(why) = in_lockstep(bus, &services) {
        bail!(why);
    }
    Ok(services.into_iter().find(|i| i.name == name).map(|i| i.qos))
}

/// Why nothing from the peer may enter the run, if it is in lockstep.
fn in_lockstep(bus: &Bus, services: &[ServiceInfo]) -> Option<String> {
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
fn open_publisher(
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

    fn args(send: &[&str], receive: &[&str]) -> Args {
        Args {
            run: "r".into(),
            bind: "127.0.0.1:7000".parse().unwrap_or_else(|_| unreachable!()),
            peer: "127.0.0.1:7001".into(),
            send: send.iter().map(|s| s.to_string()).collect(),
            receive: receive.iter().map(|s| s.to_string()).collect(),
            mtu: rop_bridge::DEFAULT_MTU,
            discover_every_s: 0.2,
            fragment_timeout_s: 1.0,
            recv_buffer_bytes: 1 << 20,
            rate: Vec::new(),
            slot: None,
            await_slots: 0,
            lag_ticks: crate::names::MAX_LAG_TICKS,
            keepalive_s: 0.25,
            link_timeout_s: 1.0,
            no_status: false,
            duration_s: None,
            report: None,
        }
    }

    fn refused(a: &Args) -> String {
        match check_args(a) {
            Ok(_) => String::new(),
            Err(e) => format!("{e:#}"),
        }
    }

    #[test]
    fn bad_arguments_are_refused_with_the_reason() {
        assert_eq!(refused(&args(&["rop/vehicle/"], &["rop/gcs/commands"])), "");
        let cases: [(Args, &str); 7] = [
            (args(&[], &[]), "nothing to bridge"),
            (args(&["rop/vehicle/"], &["rop/vehicle/extman1"]), "overlap"),
            (args(&["rop/"], &["rop/gcs/"]), "overlap"),
            (args(&["rop/clock/tick"], &[]), "lockstep protocol"),
            (args(&[], &["rop/clock/"]), "lockstep protocol"),
            (args(&[""], &[]), "empty service name"),
            (
                Args {
                    mtu: 10,
                    ..args(&["rop/vehicle/"], &[])
                },
                "--mtu 10",
            ),
        ];
        for (a, want) in cases {
            let got = refused(&a);
            assert!(got.contains(want), "{:?}/{:?}: {got:?}", a.send, a.receive);
        }
        let same = Args {
            peer: "127.0.0.1:7000".into(),
            ..args(&["rop/vehicle/"], &[])
        };
        assert!(refused(&same).contains("same address"));
        let v = || args(&["rop/vehicle/"], &[]);
        let more: [(Args, &str); 9] = [
            (
                Args {
                    fragment_timeout_s: f64::NAN,
                    ..v()
                },
                "--fragment-timeout-s",
            ),
            (
                Args {
                    link_timeout_s: 0.4,
                    ..v()
                },
                "at least twice --keepalive-s",
            ),
            (
                Args {
                    keepalive_s: 0.0,
                    ..v()
                },
                "--keepalive-s 0",
            ),
            (
                Args {
                    keepalive_s: 1e20,
                    link_timeout_s: 1e21,
                    ..v()
                },
                "from 0.001 to 3600",
            ),
            (
                Args {
                    link_timeout_s: 1e6,
                    ..v()
                },
                "at most 86400 s",
            ),
            (
                Args {
                    slot: Some(6),
                    ..args(&["rop/vehicle/"], &["rop/gcs/commands"])
                },
                "takes nothing from another host",
            ),
            (
                Args {
                    slot: Some(64),
                    ..v()
                },
                "lockstep slots are 0..64",
            ),
            (
                args(&["rop/health/link"], &[]),
                "the link status is each bridge's own",
            ),
            (
                args(&[], &["rop/health/link"]),
                "the link status is each bridge's own",
            ),
        ];
        for (a, want) in more {
            let got = refused(&a);
            assert!(got.contains(want), "{want}: {got:?}");
        }
        for (rate, want) in [
            ("rop/vehicle/extman0", "not NAME=HZ"),
            ("=5", "an empty service name"),
            ("rop/gcs/commands=5", "not among what --send sends"),
            ("rop/vehicle/extman0=0", "is not a rate in Hz"),
            ("rop/vehicle/extman0=fast", "is not a rate in Hz"),
            ("rop/vehicle/extman0=inf", "is not a rate in Hz"),
        ] {
            let a = Args {
                rate: vec![rate.into()],
                ..args(&["rop/vehicle/"], &[])
            };
            let got = refused(&a);
            assert!(got.contains(want), "--rate {rate}: {got:?}");
        }
        let ok = Args {
            rate: vec!["rop/vehicle/extman0=2.5".into(), "rop/vehicle/=50".into()],
            ..args(&["rop/vehicle/"], &[])
        };
        assert_eq!(refused(&ok), "");
        assert_eq!(
            rates(&ok).ok(),
            Some(vec![
                ("rop/vehicle/extman0".into(), 400_000_000),
                ("rop/vehicle/".into(), 20_000_000)
            ])
        );
        let not_an_address = Args {
            peer: "ground station".into(),
            ..args(&["rop/vehicle/"], &[])
        };
        assert!(refused(&not_an_address).contains("not an address"));
        let other_family = Args {
            peer: "[::1]:7001".into(),
            ..args(&["rop/vehicle/"], &[])
        };
        assert!(refused(&other_family).contains("no IPv4 address"));
        let by_name = Args {
            peer: "localhost:7001".into(),
            ..args(&["rop/vehicle/"], &[])
        };
        assert_eq!(
            check_args(&by_name).map_err(|e| e.to_string()).ok(),
            Some("127.0.0.1:7001".parse().unwrap_or_else(|_| unreachable!()))
        );
    }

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

    #[test]
    fn the_most_specific_rate_applies() {
        let rates = [
            ("rop/vehicle/".to_owned(), 20),
            ("rop/vehicle/extman0".to_owned(), 100),
            ("rop/".to_owned(), 1000),
        ];
        assert_eq!(rate_for(&rates, "rop/vehicle/extman0"), Some(100));
        assert_eq!(rate_for(&rates, "rop/vehicle/extman1"), Some(20));
        assert_eq!(rate_for(&rates, "rop/plan/segment"), Some(1000));
        assert_eq!(rate_for(&rates[..2], "rop/plan/segment"), None);
    }

    #[test]
    fn a_rate_keeps_samples_on_its_grid_per_source_and_numbers_them_anew() {
        const MS: u64 = 1_000_000;
        // 30 Hz from 100 Hz: 30 of every 100, not 25 (a period from the last kept).
        let mut d = Decimator::new(1_000_000_000 / 30);
        let kept: Vec<u64> = (1..=100u64)
            .filter_map(|k| d.keep(7, k, k * 10 * MS))
            .collect();
        assert_eq!(kept, (1..=30).collect::<Vec<_>>());
        // Another source has its own grid and numbers.
        assert_eq!(d.keep(8, 1, 500 * MS), Some(1));
        assert_eq!(d.keep(8, 2, 510 * MS), None);
        // 10 Hz: exactly every tenth, the first one kept.
        let mut d = Decimator::new(100 * MS);
        let times: Vec<u64> = (1..=50u64)
            .filter(|k| d.keep(1, *k, k * 10 * MS).is_some())
            .collect();
        assert_eq!(times, [1, 11, 21, 31, 41]);
        // A silence: the grid starts again at the next sample.
        assert_eq!(d.keep(1, 51, 5_000 * MS), Some(6));
        assert_eq!(d.keep(1, 52, 5_050 * MS), None);
        assert_eq!(d.keep(1, 53, 5_100 * MS), Some(7));
        // A publisher that started again (time back to the start) is kept at once.
        assert_eq!(d.keep(1, 1, 10 * MS), Some(8));
        assert_eq!(d.keep(1, 2, 20 * MS), None);
    }

    #[test]
    fn overlap_is_symmetric_and_exact() {
        assert!(overlap("rop/a/", "rop/a/b"));
        assert!(overlap("rop/a/b", "rop/a/"));
        assert!(overlap("rop/a/b", "rop/a/b"));
        assert!(!overlap("rop/a/b", "rop/a/c"));
        assert!(!overlap("rop/a/", "rop/b/"));
        assert!(!overlap("rop/a", "rop/a/b"));
    }
}
