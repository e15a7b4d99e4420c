//! `rop bench`: measurements of the bus and the lockstep runtime between real processes.
//!
//! `rop bench bus` measures one-way latency (round trip / 2) between this process and an
//! echo child, for `ExtMan1` and a full `PlannedSegment`, over rop's typed layer, raw
//! iceoryx2 with the same payload, and the same message framed by [`crate::wire`] over UDP on
//! loopback, each in event-driven and polling wait modes, all in one run. Across hosts'
//! way (`--transport bridge`): through two `rop bridge` processes linked by Zenoh, next to
//! plain Zenoh between two processes without rop (`--transport zenoh`).
//!
//! `rop bench lockstep` runs a clock master (this process) and idle participants (child
//! processes) and reports lockstep ticks per second.
//!
//! `rop bench record` runs whole lockstep scenarios with and without recording, side by
//! side ([`crate::record`]).

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::stats::median;
use anyhow::{Context, bail};
use clap::{Subcommand, ValueEnum};
use iceoryx2::prelude::*;
use serde_json::{Value, json};

use crate::wire;
use rop_bus::bus::{Bus, RunId, Stamp};
use rop_bus::clock::Monotonic;
use rop_bus::lockstep::{Master, Participant, WaitMode};
use rop_bus::runtime::Shutdown;
use rop_contracts::msg::{ExtMan1, Header, Message, PlannedSegment};
use rop_contracts::names::{Qos, Topic};

/// Arguments of `rop bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One-way latency between two processes: typed layer vs raw iceoryx2 vs UDP loopback.
    Bus {
        /// Round trips measured per case (after warm-up).
        #[arg(long, default_value_t = 20_000)]
        samples: usize,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Run id (iceoryx2 namespace) of the bench's services; default `bench-PID`.
        #[arg(long)]
        run: Option<String>,
        /// Rounds: every case is measured once per round, in turn, so compared cases run
        /// side by side; the figures are medians over the rounds.
        #[arg(long, default_value_t = 1)]
        rounds: usize,
        /// Transports to measure (default: all three).
        #[arg(long, value_enum, default_values_t = [Transport::Typed, Transport::Raw, Transport::Udp])]
        transport: Vec<Transport>,
        /// Wait modes to measure (`event`, `poll`).
        #[arg(long, value_enum, default_values_t = [WaitMode::Event, WaitMode::Poll])]
        mode: Vec<WaitMode>,
        /// Payloads to measure.
        #[arg(long, value_enum, default_values_t = [PayloadKind::Extman1, PayloadKind::Segment])]
        payload: Vec<PayloadKind>,
    },
    /// Lockstep ticks per second with idle participants in separate processes.
    Lockstep {
        /// Idle participants.
        #[arg(long, default_value_t = 3)]
        participants: u32,
        /// Ticks per measured run.
        #[arg(long, default_value_t = 50_000)]
        ticks: u64,
        /// Wait modes to measure.
        #[arg(long, value_enum, default_values_t = [WaitMode::Hybrid, WaitMode::Event, WaitMode::Poll])]
        mode: Vec<WaitMode>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// What recording costs a lockstep run: `rop run` without recording, with it and with
    /// each `--variant`, side by side over rounds (see `bench_record`).
    Record {
        /// Scenario file; without one, the built-in flight demonstration.
        scenario: Option<std::path::PathBuf>,
        /// Rounds: every variant runs once per round, the order rotating.
        #[arg(long, default_value_t = 5)]
        rounds: usize,
        /// One more variant, `NAME=ARGS` with ARGS the `rop run` arguments that make it
        /// (e.g. `nocomp=--record-arg=--compression=none`), optionally led by
        /// `--bin=PATH` to run another build of rop; repeatable.
        #[arg(long, value_parser = crate::record::parse_variant)]
        variant: Vec<crate::record::Variant>,
        /// Keep every run's output under this directory (default: a temporary one, removed).
        #[arg(long)]
        out: Option<std::path::PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// An idle participant of `bench lockstep` (started by it): acknowledges every tick.
    #[command(hide = true)]
    IdleNode {
        #[arg(long)]
        run: String,
        #[arg(long)]
        slot: u32,
        #[arg(long, value_enum)]
        mode: WaitMode,
    },
    /// The echo side of `bench bus` (started by it).
    #[command(hide = true)]
    Echo {
        #[arg(long)]
        run: String,
        #[arg(long, value_enum)]
        transport: Transport,
        #[arg(long, value_enum)]
        payload: PayloadKind,
        #[arg(long, value_enum)]
        mode: WaitMode,
        /// UDP: the measuring side's port.
        #[arg(long, default_value_t = 0)]
        peer_port: u16,
    },
}

/// Transports compared by `bench bus`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Transport {
    /// rop's typed layer (header, sequence accounting, notifier).
    Typed,
    /// iceoryx2 directly with the same payload.
    Raw,
    /// The wire frame over a UDP socket on loopback.
    Udp,
    /// Across two runs through a pair of `rop bridge` processes on loopback (rop's typed
    /// layer at both ends): ping → bridge → Zenoh → bridge → echo and back. Not in the
    /// default set; event mode only (the bridges sleep on events).
    Bridge,
    /// Plain Zenoh between this process and the echo, without rop: the payload's bytes put
    /// on a key over TCP on loopback (peer mode, nothing scouted), the publishers declared
    /// as the bridge declares a non-command service's. The baseline of `bridge`. Not in the
    /// default set; event mode only.
    Zenoh,
}

/// Payloads compared by `bench bus`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PayloadKind {
    /// `ExtMan1`.
    Extman1,
    /// A full `PlannedSegment`.
    Segment,
}

/// Runs `rop bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        Cmd::Bus {
            samples,
            run,
            rounds,
            json,
            transport,
            mode,
            payload,
        } => {
            let run = RunId::new(&run.unwrap_or_else(|| format!("bench-{}", std::process::id())))?;
            bench_bus(&run, samples, rounds, json, &transport, &mode, &payload)
        }
        Cmd::Lockstep {
            participants,
            ticks,
            mode,
            json,
        } => bench_lockstep(participants, ticks, &mode, json),
        Cmd::Record {
            scenario,
            rounds,
            variant,
            out,
            json,
        } => crate::record::run(scenario, rounds, variant, out, json),
        Cmd::IdleNode { run, slot, mode } => idle_node(&RunId::new(&run)?, slot, mode),
        Cmd::Echo {
            run,
            transport,
            payload,
            mode,
            peer_port,
        } => {
            let run = RunId::new(&run)?;
            match payload {
                PayloadKind::Extman1 => echo::<ExtMan1>(&run, transport, mode, peer_port),
                PayloadKind::Segment => echo::<PlannedSegment>(&run, transport, mode, peer_port),
            }
        }
    }
}

/// A payload that carries a sequence number for matching pings and pongs.
trait Probe: Message + Copy {
    fn with_seq(seq: u64) -> Self;
    fn seq(&self) -> u64;
}

impl Probe for ExtMan1 {
    fn with_seq(seq: u64) -> Self {
        ExtMan1 {
            plan_id: seq,
            time_s: seq as f64,
            valid: 1,
            ..Default::default()
        }
    }
    fn seq(&self) -> u64 {
        self.plan_id
    }
}

impl Probe for PlannedSegment {
    fn with_seq(seq: u64) -> Self {
        let mut s = PlannedSegment {
            request_id: seq,
            n_points: 512,
            valid: 1,
            ..Default::default()
        };
        for (i, p) in s.points.iter_mut().enumerate() {
            p.t_s = i as f64 * 0.1;
            p.north_m = seq as f64;
        }
        s
    }
    fn seq(&self) -> u64 {
        self.request_id
    }
}

fn ping_topic<T: Message>() -> Topic<T> {
    Topic::new(
        "rop/bench/ping",
        Qos {
            history: 0,
            buffer: 4,
            publishers: 2,
            subscribers: 2,
            nodes: 4,
        },
    )
}
fn pong_topic<T: Message>() -> Topic<T> {
    Topic::new(
        "rop/bench/pong",
        Qos {
            history: 0,
            buffer: 4,
            publishers: 2,
            subscribers: 2,
            nodes: 4,
        },
    )
}

/// One side of a round trip: send a probe, wait for one back.
trait Link<T: Probe> {
    fn send(&mut self, v: &T) -> anyhow::Result<()>;
    /// Waits (by the mode) for the next probe; `None` on timeout.
    fn recv(&mut self, timeout: Duration) -> anyhow::Result<Option<T>>;
}

struct TypedLink<T: Message> {
    tx: rop_bus::bus::Publisher<T>,
    rx: rop_bus::bus::Subscriber<T>,
    mode: WaitMode,
    _bus: Bus,
}

impl<T: Probe> Link<T> for TypedLink<T> {
    fn send(&mut self, v: &T) -> anyhow::Result<()> {
        self.tx.send(Stamp::default(), v)?;
        Ok(())
    }
    fn recv(&mut self, timeout: Duration) -> anyhow::Result<Option<T>> {
        let clock = Monotonic::start();
        let mut polls: u64 = 0;
        loop {
            if let Some(s) = self.rx.receive()? {
                return Ok(Some(*s.payload()));
            }
            polls += 1;
            // Polling checks the clock every 256 polls; an event wait every time.
            let event = self.mode == WaitMode::Event;
            if (event || polls.is_multiple_of(256)) && clock.elapsed() > timeout {
                return Ok(None);
            }
            if event {
                self.rx.wait(timeout.saturating_sub(clock.elapsed()))?;
            }
        }
    }
}

fn typed_link<T: Probe>(
    run: &RunId,
    name: &str,
    echo: bool,
    mode: WaitMode,
) -> anyhow::Result<TypedLink<T>> {
    let bus = Bus::new(run, name)?;
    let (tx_t, rx_t) = if echo {
        (pong_topic::<T>(), ping_topic::<T>())
    } else {
        (ping_topic::<T>(), pong_topic::<T>())
    };
    let mut tx = bus.publisher(&tx_t)?;
    tx.set_notify(mode == WaitMode::Event);
    let rx = bus.subscriber(&rx_t)?;
    Ok(TypedLink {
        tx,
        rx,
        mode,
        _bus: bus,
    })
}

struct RawLink<T: Message> {
    tx: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    rx: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    mode: WaitMode,
    _node: Node<ipc::Service>,
}

impl<T: Probe> Link<T> for RawLink<T> {
    fn send(&mut self, v: &T) -> anyhow::Result<()> {
        let s = self
            .tx
            .loan_uninit()
            .map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
        s.write_payload(*v)
            .send()
            .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        if self.mode == WaitMode::Event {
            self.notifier
                .notify()
                .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
        }
        Ok(())
    }
    fn recv(&mut self, timeout: Duration) -> anyhow::Result<Option<T>> {
        let clock = Monotonic::start();
        let mut polls: u64 = 0;
        loop {
            if let Some(s) = self
                .rx
                .receive()
                .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
            {
                return Ok(Some(*s.payload()));
            }
            polls += 1;
            let event = self.mode == WaitMode::Event;
            if (event || polls.is_multiple_of(256)) && clock.elapsed() > timeout {
                return Ok(None);
            }
            if event {
                self.listener
                    .timed_wait(|_| {}, timeout.saturating_sub(clock.elapsed()))
                    .map_err(|e| anyhow::anyhow!("wait: {e:?}"))?;
            }
        }
    }
}

fn raw_link<T: Probe>(
    run: &RunId,
    name: &str,
    echo: bool,
    mode: WaitMode,
) -> anyhow::Result<RawLink<T>> {
    let config = run.config()?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|e| anyhow::anyhow!("{e:?}"))?)
        .config(&config)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    let (tx_n, rx_n) = if echo {
        ("rop/bench/raw-pong", "rop/bench/raw-ping")
    } else {
        ("rop/bench/raw-ping", "rop/bench/raw-pong")
    };
    let sn = |n: &str| ServiceName::new(n).map_err(|e| anyhow::anyhow!("{e:?}"));
    let pubsub = |n: &str| -> anyhow::Result<_> {
        node.service_builder(&sn(n)?)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(4)
            .max_publishers(2)
            .max_subscribers(2)
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("service {n}: {e:?}"))
    };
    let event = |n: &str| -> anyhow::Result<_> {
        node.service_builder(&sn(n)?)
            .event()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("event {n}: {e:?}"))
    };
    let tx = pubsub(tx_n)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let rx = pubsub(rx_n)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let notifier = event(tx_n)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let listener = event(rx_n)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(RawLink {
        tx,
        rx,
        notifier,
        listener,
        mode,
        _node: node,
    })
}

struct UdpLink {
    sock: UdpSocket,
    mode: WaitMode,
    buf: Vec<u8>,
    out: Vec<u8>,
    seq: u64,
    /// The read timeout last set on the socket (set again only when it changes, so the
    /// UDP baseline pays no `setsockopt` per message).
    timeout: Option<Duration>,
}

impl UdpLink {
    fn new(mode: WaitMode) -> anyhow::Result<Self> {
        let sock = UdpSocket::bind("127.0.0.1:0").context("binding a UDP socket on loopback")?;
        sock.set_nonblocking(mode == WaitMode::Poll)?;
        Ok(Self {
            sock,
            mode,
            buf: vec![0; 65536],
            out: Vec::with_capacity(65536),
            seq: 0,
            timeout: None,
        })
    }
    fn port(&self) -> anyhow::Result<u16> {
        Ok(self.sock.local_addr()?.port())
    }
}

impl<T: Probe> Link<T> for UdpLink {
    fn send(&mut self, v: &T) -> anyhow::Result<()> {
        self.seq += 1;
        self.out.clear();
        wire::encode(
            &Header {
                seq: self.seq,
                ..Default::default()
            },
            v,
            &mut self.out,
        );
        self.sock.send(&self.out).context("udp send")?;
        Ok(())
    }
    fn recv(&mut self, timeout: Duration) -> anyhow::Result<Option<T>> {
        let clock = Monotonic::start();
        if self.mode == WaitMode::Event && self.timeout != Some(timeout) {
            self.sock.set_read_timeout(Some(timeout))?;
            self.timeout = Some(timeout);
        }
        loop {
            match self.sock.recv(&mut self.buf) {
                Ok(n) => {
                    let (_, v, _) = wire::decode::<T>(&self.buf[..n])?;
                    return Ok(Some(v));
                }
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut =>
                {
                    if clock.elapsed() > timeout {
                        return Ok(None);
                    }
                    std::hint::spin_loop();
                }
                Err(e) => return Err(e).context("udp recv"),
            }
        }
    }
}

fn echo<T: Probe>(
    run: &RunId,
    transport: Transport,
    mode: WaitMode,
    peer_port: u16,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let mut link: Box<dyn Link<T>> = match transport {
        Transport::Typed => Box::new(typed_link::<T>(run, "bench-echo", true, mode)?),
        Transport::Raw => Box::new(raw_link::<T>(run, "bench-echo", true, mode)?),
        Transport::Bridge => bail!("the bridge's echo side is the typed one, in the far run"),
        Transport::Zenoh => Box::new(ZenohLink::<T>::new(true, peer_port)?),
        Transport::Udp => {
            let l = UdpLink::new(mode)?;
            l.sock.connect(("127.0.0.1", peer_port))?;
            // Tell the measuring side our port: an empty datagram.
            l.sock.send(&[])?;
            Box::new(l)
        }
    };
    let idle = Duration::from_millis(200);
    let mut quiet = Monotonic::start();
    while !shutdown.requested() {
        match link.recv(idle)? {
            Some(v) => {
                if v.seq() == u64::MAX {
                    break;
                }
                link.send(&v)?;
                quiet = Monotonic::start();
            }
            None if quiet.elapsed() > Duration::from_secs(10) => bail!("no pings for 10 s"),
            None => {}
        }
    }
    Ok(())
}

fn spawn_self(args: &[String]) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("locating the rop binary")?;
    Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting a bench child process")
}

/// Percentile of sorted samples (nearest rank).
fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// The software cost of one hop with no second core involved: both ends in this process
/// and thread, polling, so there is no cache-line transfer and no wake-up. A cross-process
/// one-way latency cannot be below this figure for the same transport.
fn in_process_hop_ns<T: Probe>(
    run: &RunId,
    transport: Transport,
    samples: usize,
) -> anyhow::Result<f64> {
    let (mut a, mut b): (Box<dyn Link<T>>, Box<dyn Link<T>>) = match transport {
        Transport::Typed => (
            Box::new(typed_link::<T>(run, "bench-main", false, WaitMode::Poll)?),
            Box::new(typed_link::<T>(run, "bench-echo", true, WaitMode::Poll)?),
        ),
        Transport::Raw => (
            Box::new(raw_link::<T>(run, "bench-main", false, WaitMode::Poll)?),
            Box::new(raw_link::<T>(run, "bench-echo", true, WaitMode::Poll)?),
        ),
        Transport::Udp | Transport::Bridge | Transport::Zenoh => {
            bail!("the in-process hop is measured for iceoryx2 transports only")
        }
    };
    let hop = |a: &mut Box<dyn Link<T>>, b: &mut Box<dyn Link<T>>, i: u64| -> anyhow::Result<()> {
        a.send(&T::with_seq(i))?;
        let Some(v) = b.recv(Duration::from_secs(1))? else {
            bail!("in-process probe {i} was not delivered");
        };
        b.send(&v)?;
        match a.recv(Duration::from_secs(1))? {
            Some(w) if w.seq() == i => Ok(()),
            _ => bail!("in-process probe {i} did not come back"),
        }
    };
    for i in 0..(samples / 10 + 100) as u64 {
        hop(&mut a, &mut b, i)?;
    }
    let clock = Monotonic::start();
    for i in 0..samples as u64 {
        hop(&mut a, &mut b, i)?;
    }
    let ns = clock.now_ns() as f64 / (2.0 * samples as f64);
    drop((a, b));
    let _ = rop_bus::health::remove_run_domain(&run.config()?);
    Ok(ns)
}

fn measure<T: Probe>(link: &mut dyn Link<T>, samples: usize) -> anyhow::Result<Value> {
    let clock = Monotonic::start();
    // Handshake: ping until the echo answers (it may still be starting).
    let mut up = false;
    for i in 0..200 {
        link.send(&T::with_seq(1_000_000_000 + i))?;
        if let Some(_v) = link.recv(Duration::from_millis(50))? {
            up = true;
            break;
        }
    }
    if !up {
        bail!("the echo process did not answer");
    }
    // Drain answers to handshake pings that crossed.
    while link.recv(Duration::from_millis(20))?.is_some() {}
    let warmup = samples / 10 + 100;
    let mut one_way = Vec::with_capacity(samples);
    for i in 0..(warmup + samples) as u64 {
        let probe = T::with_seq(i);
        let t0 = clock.now_ns();
        link.send(&probe)?;
        let back = loop {
            match link.recv(Duration::from_secs(2))? {
                Some(v) if v.seq() == i => break v,
                Some(_) => continue,
                None => bail!("probe {i} was not echoed within 2 s"),
            }
        };
        let t1 = clock.now_ns();
        debug_assert_eq!(back.seq(), i);
        if i as usize >= warmup {
            one_way.push((t1 - t0) / 2);
        }
    }
    link.send(&T::with_seq(u64::MAX))?;
    one_way.sort_unstable();
    Ok(json!({
        "p50_ns": percentile(&one_way, 50.0),
        "p99_ns": percentile(&one_way, 99.0),
        "samples": one_way.len(),
    }))
}

fn case<T: Probe>(
    run: &RunId,
    payload: PayloadKind,
    transport: Transport,
    mode: WaitMode,
    samples: usize,
) -> anyhow::Result<Value> {
    let name = |v: &dyn std::fmt::Debug| format!("{v:?}").to_lowercase();
    let mut args: Vec<String> = ["bench", "echo", "--run", run.as_str(), "--transport"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.extend([
        name(&transport),
        "--payload".into(),
        name(&payload),
        "--mode".into(),
        name(&mode),
    ]);
    let result = match transport {
        Transport::Typed | Transport::Raw => {
            let mut link: Box<dyn Link<T>> = match transport {
                Transport::Typed => Box::new(typed_link::<T>(run, "bench-main", false, mode)?),
                _ => Box::new(raw_link::<T>(run, "bench-main", false, mode)?),
            };
            let mut child = spawn_self(&args)?;
            let r = measure(link.as_mut(), samples);
            let _ = child.wait();
            r
        }
        Transport::Bridge => bridge_case::<T>(run, payload, mode, samples),
        Transport::Zenoh => {
            if mode != WaitMode::Event {
                bail!("plain Zenoh is measured in event mode only (its threads sleep)");
            }
            // This side listens on a free loopback port; the echo connects to it.
            let port = free_tcp_port()?;
            let mut link = ZenohLink::<T>::new(false, port)?;
            args.extend(["--peer-port".into(), port.to_string()]);
            let mut child = spawn_self(&args)?;
            let r = measure::<T>(&mut link, samples);
            let _ = child.wait();
            r
        }
        Transport::Udp => {
            let link = UdpLink::new(mode)?;
            args.extend(["--peer-port".into(), link.port()?.to_string()]);
            let mut child = spawn_self(&args)?;
            // Learn the echo's port from its first (empty) datagram.
            link.sock.set_nonblocking(false)?;
            link.sock.set_read_timeout(Some(Duration::from_secs(10)))?;
            let mut b = [0u8; 16];
            let (_, from) = link
                .sock
                .recv_from(&mut b)
                .context("the UDP echo did not start")?;
            link.sock.connect(from)?;
            link.sock.set_nonblocking(mode == WaitMode::Poll)?;
            let mut link = link;
            let r = measure::<T>(&mut link, samples);
            let _ = child.wait();
            r
        }
    };
    let _ = rop_bus::health::remove_run_domain(&run.config()?);
    result
}

/// The bridge case: the measuring side in `run`, the echo in a second run, a `rop bridge`
/// for each, linked by Zenoh over TCP on loopback.
fn bridge_case<T: Probe>(
    run: &RunId,
    payload: PayloadKind,
    mode: WaitMode,
    samples: usize,
) -> anyhow::Result<Value> {
    if mode != WaitMode::Event {
        bail!("the bridge is measured in event mode only (its processes sleep on events)");
    }
    let far = RunId::new(&format!("{}-far", run.as_str()))?;
    // The near bridge listens on a free loopback port, the far one connects to it; plain
    // TCP (`--insecure`): the bench measures rop's path, not the cipher.
    let port = free_tcp_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (ping, pong) = (ping_topic::<T>().name, pong_topic::<T>().name);
    let link_name = format!("bench{}", std::process::id());
    let bridge = |run: &RunId, host: &str, how: &str, send: &str, receive: &str| {
        let a: Vec<String> = [
            "bridge",
            "--run",
            run.as_str(),
            "--insecure",
            "--link",
            &link_name,
            "--host",
            host,
            how,
            &endpoint,
            "--send",
            send,
            "--receive",
            receive,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        spawn_self(&a)
    };
    let mut link = typed_link::<T>(run, "bench-main", false, mode)?;
    let mut children = vec![
        bridge(run, "near", "--listen", ping, pong)?,
        bridge(&far, "far", "--connect", pong, ping)?,
    ];
    let name = |v: &dyn std::fmt::Debug| format!("{v:?}").to_lowercase();
    let echo: Vec<String> = [
        "bench",
        "echo",
        "--run",
        far.as_str(),
        "--transport",
        "typed",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([
        "--payload".into(),
        name(&payload),
        "--mode".into(),
        name(&mode),
    ])
    .collect();
    children.push(spawn_self(&echo)?);
    let r = measure(&mut link, samples);
    drop(link);
    for c in &mut children[..2] {
        let _ = Command::new("kill")
            .args(["-TERM", &c.id().to_string()])
            .status();
    }
    for mut c in children {
        let _ = c.wait();
    }
    let _ = rop_bus::health::remove_run_domain(&far.config()?);
    r
}

/// Transports measured in event mode only.
fn event_only(t: Transport) -> bool {
    matches!(t, Transport::Bridge | Transport::Zenoh)
}

/// A TCP port free on loopback right now.
fn free_tcp_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .context("finding a free TCP port on loopback")?
        .port())
}

/// Plain Zenoh: a session of its own (peer mode, TCP on loopback, no scouting), a publisher
/// and a subscriber; the payload travels as its bytes.
struct ZenohLink<T> {
    publisher: zenoh::pubsub::Publisher<'static>,
    subscriber:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    _session: zenoh::Session,
    _payload: std::marker::PhantomData<T>,
}

impl<T: Probe> ZenohLink<T> {
    /// The measuring side listens on `port`, the echo connects to it.
    fn new(echo: bool, port: u16) -> anyhow::Result<Self> {
        use zenoh::Wait;
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let (listen, connect): (Vec<&str>, Vec<&str>) = if echo {
            (vec![], vec![&endpoint])
        } else {
            (vec![&endpoint], vec![])
        };
        let config = json!({
            "mode": "peer",
            "listen": { "endpoints": listen },
            "connect": { "endpoints": connect },
            "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
            "transport": { "shared_memory": { "enabled": false } },
        });
        let z = |what: &str| {
            let what = what.to_owned();
            move |e: zenoh::Error| anyhow::anyhow!("plain Zenoh: {what}: {e}")
        };
        let config = zenoh::Config::from_json5(&config.to_string()).map_err(z("configuration"))?;
        let session = zenoh::open(config).wait().map_err(z("opening a session"))?;
        let (tx, rx) = if echo {
            ("rop/bench/zenoh/pong", "rop/bench/zenoh/ping")
        } else {
            ("rop/bench/zenoh/ping", "rop/bench/zenoh/pong")
        };
        let publisher = session
            .declare_publisher(tx)
            .priority(zenoh::qos::Priority::Data)
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .express(false)
            .wait()
            .map_err(z("declaring the publisher"))?;
        let subscriber = session
            .declare_subscriber(rx)
            .wait()
            .map_err(z("declaring the subscriber"))?;
        Ok(Self {
            publisher,
            subscriber,
            _session: session,
            _payload: std::marker::PhantomData,
        })
    }
}

impl<T: Probe> Link<T> for ZenohLink<T> {
    fn send(&mut self, v: &T) -> anyhow::Result<()> {
        use zenoh::Wait;
        self.publisher
            .put(bytemuck::bytes_of(v).to_vec())
            .wait()
            .map_err(|e| anyhow::anyhow!("plain Zenoh: put: {e}"))
    }
    fn recv(&mut self, timeout: Duration) -> anyhow::Result<Option<T>> {
        let Some(s) = self
            .subscriber
            .recv_timeout(timeout)
            .map_err(|e| anyhow::anyhow!("plain Zenoh: receive: {e}"))?
        else {
            return Ok(None);
        };
        let bytes = s.payload().to_bytes();
        if bytes.len() != std::mem::size_of::<T>() {
            bail!(
                "plain Zenoh: a sample of {} bytes where {} were sent",
                bytes.len(),
                std::mem::size_of::<T>()
            );
        }
        Ok(Some(bytemuck::pod_read_unaligned(&bytes)))
    }
}

fn bench_bus(
    run: &RunId,
    samples: usize,
    rounds: usize,
    json_out: bool,
    transports: &[Transport],
    modes_wanted: &[WaitMode],
    payloads: &[PayloadKind],
) -> anyhow::Result<()> {
    if let Some(m) = modes_wanted
        .iter()
        .find(|m| !matches!(m, WaitMode::Event | WaitMode::Poll))
    {
        bail!("bench bus measures the `event` and `poll` wait modes, not `{m:?}`");
    }
    if rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    let key = |v: &dyn std::fmt::Debug| format!("{v:?}").to_lowercase();
    // Every round measures every case once, in the same order, so cases that are compared
    // ran side by side under the same machine load; figures are medians over the rounds.
    let mut per_round: Vec<serde_json::Map<String, Value>> = Vec::new();
    for round in 0..rounds {
        let mut r = serde_json::Map::new();
        for &payload in payloads {
            let n = match payload {
                PayloadKind::Extman1 => samples,
                PayloadKind::Segment => (samples / 4).max(100),
            };
            for &transport in transports {
                for &mode in modes_wanted {
                    if event_only(transport) && mode != WaitMode::Event {
                        continue;
                    }
                    if !json_out {
                        eprintln!(
                            "round {}/{rounds}: {payload:?} over {transport:?} ({mode:?}) ...",
                            round + 1
                        );
                    }
                    let v = match payload {
                        PayloadKind::Extman1 => case::<ExtMan1>(run, payload, transport, mode, n)?,
                        PayloadKind::Segment => {
                            case::<PlannedSegment>(run, payload, transport, mode, n)?
                        }
                    };
                    r.insert(
                        format!("{}/{}/{}", key(&payload), key(&transport), key(&mode)),
                        v,
                    );
                }
            }
        }
        per_round.push(r);
    }
    let field = |case: &str, f: &str| -> Vec<f64> {
        per_round
            .iter()
            .filter_map(|r| r.get(case).and_then(|v| v[f].as_f64()))
            .collect()
    };
    let mut out = serde_json::Map::new();
    let mut checks = serde_json::Map::new();
    for &payload in payloads {
        let bytes = match payload {
            PayloadKind::Extman1 => std::mem::size_of::<ExtMan1>(),
            PayloadKind::Segment => std::mem::size_of::<PlannedSegment>(),
        };
        let pk = key(&payload);
        let mut entry = serde_json::Map::new();
        entry.insert("payload_bytes".into(), json!(bytes));
        for &transport in transports {
            let mut modes = serde_json::Map::new();
            for &mode in modes_wanted {
                if event_only(transport) && mode != WaitMode::Event {
                    continue;
                }
                let case = format!("{pk}/{}/{}", key(&transport), key(&mode));
                let p50s = field(&case, "p50_ns");
                modes.insert(
                    key(&mode),
                    json!({
                        "p50_ns": median(&p50s) as u64,
                        "p99_ns": median(&field(&case, "p99_ns")) as u64,
                        "samples": field(&case, "samples").iter().sum::<f64>() as u64,
                        "p50_ns_per_round": p50s.iter().map(|&x| x as u64).collect::<Vec<_>>(),
                    }),
                );
            }
            entry.insert(key(&transport), Value::Object(modes));
        }
        // Ratios are taken within each round (side by side), then the median over rounds.
        let ratio = |num: &str, den: &str, m: &str| -> Option<f64> {
            let a = field(&format!("{pk}/{num}/{m}"), "p50_ns");
            let b = field(&format!("{pk}/{den}/{m}"), "p50_ns");
            if a.is_empty() || a.len() != b.len() {
                return None;
            }
            let q: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x / y).collect();
            Some(median(&q))
        };
        for m in ["event", "poll"] {
            if let Some(q) = ratio("typed", "raw", m) {
                checks.insert(format!("{pk}_{m}_typed_over_raw_p50"), json!(q));
            }
            if let Some(q) = ratio("udp", "typed", m) {
                checks.insert(format!("{pk}_{m}_udp_over_typed_p50"), json!(q));
            }
            if let Some(q) = ratio("bridge", "udp", m) {
                checks.insert(format!("{pk}_{m}_bridge_over_udp_p50"), json!(q));
            }
            // rop's path through two bridges against what it is made of: plain Zenoh
            // between two processes plus a local hop at each end (publisher → bridge,
            // bridge → subscriber: rop's typed layer between processes). Per round.
            let (b, z, t) = (
                field(&format!("{pk}/bridge/{m}"), "p50_ns"),
                field(&format!("{pk}/zenoh/{m}"), "p50_ns"),
                field(&format!("{pk}/typed/{m}"), "p50_ns"),
            );
            if !b.is_empty() && b.len() == z.len() && z.len() == t.len() {
                let q: Vec<f64> = (0..b.len()).map(|i| b[i] / (z[i] + 2.0 * t[i])).collect();
                checks.insert(
                    format!("{pk}_{m}_bridge_over_zenoh_plus_two_hops_p50"),
                    json!(median(&q)),
                );
            }
        }
        // The floor: what one hop costs in software alone (median over the rounds' worth of
        // repetitions, measured after the cross-process cases).
        let mut hop = serde_json::Map::new();
        for &transport in transports {
            if matches!(
                transport,
                Transport::Udp | Transport::Bridge | Transport::Zenoh
            ) {
                continue;
            }
            let n = match payload {
                PayloadKind::Extman1 => samples,
                PayloadKind::Segment => (samples / 4).max(100),
            };
            let mut v = Vec::new();
            for _ in 0..rounds {
                v.push(match payload {
                    PayloadKind::Extman1 => in_process_hop_ns::<ExtMan1>(run, transport, n)?,
                    PayloadKind::Segment => in_process_hop_ns::<PlannedSegment>(run, transport, n)?,
                });
            }
            hop.insert(key(&transport), json!(median(&v).round() as u64));
        }
        if !hop.is_empty() {
            entry.insert("in_process_hop_ns".into(), Value::Object(hop));
        }
        out.insert(pk, Value::Object(entry));
    }
    out.insert("rounds".into(), json!(rounds));
    out.insert("ratios".into(), Value::Object(checks));
    let v = Value::Object(out);
    if json_out {
        println!("{v}");
    } else {
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    Ok(())
}

/// A lockstep participant that does nothing in a tick but acknowledge it.
fn idle_node(run: &RunId, slot: u32, mode: WaitMode) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let bus = Bus::new(run, &format!("bench-idle-{slot}"))?;
    let mut part = Participant::join_with(&bus, slot, mode)?;
    while part.next_tick(&shutdown)?.is_some() {
        part.done()?;
    }
    Ok(())
}

fn bench_lockstep(
    participants: u32,
    ticks: u64,
    modes: &[WaitMode],
    json_out: bool,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let mut results = serde_json::Map::new();
    for &mode in modes {
        let run = RunId::new(&format!("benchls-{}-{mode:?}", std::process::id()))?;
        let bus = Bus::new(&run, "clock-master")?;
        let mut master = Master::new(&bus, participants, 1_000_000, mode)?;
        let mut children = Vec::new();
        for slot in 0..participants {
            let args: Vec<String> = [
                "bench",
                "idle-node",
                "--run",
                run.as_str(),
                "--slot",
                &slot.to_string(),
                "--mode",
                &format!("{mode:?}").to_lowercase(),
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            children.push(spawn_self(&args)?);
        }
        master.wait_join(Duration::from_secs(30), &shutdown)?;
        // Warm-up, then the measured ticks.
        for _ in 0..ticks / 10 {
            master.begin()?;
            master.end(&shutdown)?;
        }
        let clock = Monotonic::start();
        for _ in 0..ticks {
            master.begin()?;
            master.end(&shutdown)?;
        }
        let wall = clock.elapsed().as_secs_f64();
        master.finish(Duration::from_secs(5))?;
        for mut c in children {
            let _ = c.wait();
        }
        drop(master);
        drop(bus);
        let _ = rop_bus::health::remove_run_domain(&run.config()?);
        let tps = ticks as f64 / wall;
        if !json_out {
            eprintln!("{mode:?}: {tps:.0} ticks/s ({participants} participants, {ticks} ticks)");
        }
        results.insert(
            format!("{mode:?}").to_lowercase(),
            json!({ "ticks_per_s": tps, "ticks": ticks, "wall_s": wall, "tick_us": 1e6 / tps }),
        );
    }
    let first = modes
        .first()
        .map(|m| format!("{m:?}").to_lowercase())
        .unwrap_or_default();
    let tps = results
        .get(&first)
        .and_then(|v| v["ticks_per_s"].as_f64())
        .unwrap_or(0.0);
    let v = json!({ "participants": participants, "ticks_per_s": tps, "modes": results });
    println!(
        "{}",
        if json_out {
            v.to_string()
        } else {
            serde_json::to_string_pretty(&v)?
        }
    );
    Ok(())
}
