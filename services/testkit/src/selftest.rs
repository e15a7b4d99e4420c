//! `rop selftest`: small processes that the multi-process tests and `rop bench` start.
//!
//! Hidden from `--help`: these are test fixtures with a stable command line, not tools.

use std::io::Write;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Subcommand;
use rand::{RngExt, SeedableRng};
use sha2::{Digest, Sha256};

use rop_bus::bus::{Bus, RunId, Stamp};
use rop_bus::clock::Monotonic;
use rop_bus::lockstep::{Master, Participant, WaitMode};
use rop_bus::runtime::{Jitter, Shutdown};
use rop_contracts::msg::{self, ExtMan0, Heartbeat, Message, TypeVisitor, name32};
use rop_contracts::names::{Qos, Topic};

/// Arguments of `rop selftest`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Publish one sample of every message type with a seeded byte pattern.
    Send {
        #[arg(long)]
        run: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Receive one sample of every message type; print `TYPE SIZE SHA256` per type.
    Recv {
        #[arg(long)]
        run: String,
        #[arg(long, default_value_t = 20.0)]
        timeout_s: f64,
    },
    /// Create a service of a given type and hold it open.
    Hold {
        #[arg(long)]
        run: String,
        #[arg(long)]
        service: String,
        #[arg(long = "type")]
        type_name: String,
        #[arg(long, default_value_t = 10.0)]
        secs: f64,
    },
    /// Open a service as a given type (fails if it carries another).
    Open {
        #[arg(long)]
        run: String,
        #[arg(long)]
        service: String,
        #[arg(long = "type")]
        type_name: String,
    },
    /// Lockstep clock master for N participants.
    LockstepMaster {
        #[arg(long)]
        run: String,
        #[arg(long)]
        participants: u32,
        #[arg(long)]
        ticks: u64,
        #[arg(long, default_value_t = 0)]
        jitter_us: u64,
        #[arg(long, value_enum, default_value_t = WaitMode::Hybrid)]
        mode: WaitMode,
        /// Print `{"ticks":..,"wall_s":..,"ticks_per_s":..}` at the end.
        #[arg(long)]
        json: bool,
    },
    /// Lockstep participant exchanging samples with its peers and logging what it sees.
    LockstepNode {
        #[arg(long)]
        run: String,
        #[arg(long)]
        slot: u32,
        #[arg(long, default_value_t = 0)]
        jitter_us: u64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_enum, default_value_t = WaitMode::Hybrid)]
        mode: WaitMode,
        /// Do nothing in a tick but acknowledge it (for the overhead benchmark).
        #[arg(long)]
        idle: bool,
        /// Log file (one line per tick).
        #[arg(long)]
        log: Option<std::path::PathBuf>,
    },
}

/// Runs `rop selftest`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        Cmd::Send { run, seed } => send_all(&RunId::new(&run)?, seed),
        Cmd::Recv { run, timeout_s } => recv_all(&RunId::new(&run)?, timeout_s),
        Cmd::Hold {
            run,
            service,
            type_name,
            secs,
        } => {
            let run = RunId::new(&run)?;
            msg::visit_type(
                &type_name,
                Hold {
                    run: &run,
                    service: &service,
                    secs,
                },
            )
            .with_context(|| format!("unknown message type {type_name:?}"))?
        }
        Cmd::Open {
            run,
            service,
            type_name,
        } => {
            let run = RunId::new(&run)?;
            msg::visit_type(
                &type_name,
                Open {
                    run: &run,
                    service: &service,
                },
            )
            .with_context(|| format!("unknown message type {type_name:?}"))?
        }
        Cmd::LockstepMaster {
            run,
            participants,
            ticks,
            jitter_us,
            mode,
            json,
        } => lockstep_master(
            &RunId::new(&run)?,
            participants,
            ticks,
            jitter_us,
            mode,
            json,
        ),
        Cmd::LockstepNode {
            run,
            slot,
            jitter_us,
            seed,
            mode,
            idle,
            log,
        } => lockstep_node(&RunId::new(&run)?, slot, jitter_us, seed, mode, idle, log),
    }
}

/// The seeded byte pattern of a message type (any bytes are a valid `Pod` message).
pub fn pattern<T: Message>(seed: u64) -> T {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ msg::source_id(T::TYPE_NAME));
    let mut v: T = bytemuck::Zeroable::zeroed();
    for b in bytemuck::bytes_of_mut(&mut v) {
        *b = rng.random();
    }
    v
}

/// `TYPE SIZE SHA256` of a message, as `recv` prints it.
pub fn digest_line<T: Message>(v: &T) -> String {
    let bytes = bytemuck::bytes_of(v);
    let hash = Sha256::digest(bytes);
    let hex: String = hash.iter().map(|b| format!("{b:02x}")).collect();
    format!("{} {} {hex}", T::TYPE_NAME, bytes.len())
}

fn test_topic<T: Message>() -> Topic<T> {
    let name: &'static str = Box::leak(format!("rop/selftest/{}", T::TYPE_NAME).into_boxed_str());
    Topic::new(name, Qos::stream(4))
}

const READY: Topic<Heartbeat> = Topic::new("rop/selftest/ready", Qos::stream(4));

struct SendOne<'a> {
    bus: &'a Bus,
    seed: u64,
}
impl TypeVisitor for SendOne<'_> {
    type Out = anyhow::Result<Box<dyn std::any::Any>>;
    fn visit<T: Message>(self) -> Self::Out {
        let mut p = self.bus.publisher(&test_topic::<T>())?;
        let v = pattern::<T>(self.seed);
        p.send(
            Stamp {
                tick: 1,
                time_ns: 1,
            },
            &v,
        )?;
        // The publisher owns the sample's memory: keep it until the receiver is done.
        Ok(Box::new(p))
    }
}

fn type_names() -> impl Iterator<Item = &'static str> {
    msg::ALL_TYPES
        .iter()
        .map(|(n, _)| *n)
        .filter(|n| *n != msg::Header::TYPE_NAME)
}

fn send_all(run: &RunId, seed: u64) -> anyhow::Result<()> {
    let bus = Bus::new(run, "selftest-send")?;
    let mut ready = bus.subscriber(&READY)?;
    let clock = Monotonic::start();
    // The receiver announces itself once all its subscribers exist (history keeps it).
    loop {
        if ready.receive()?.is_some() {
            break;
        }
        if clock.elapsed() > Duration::from_secs(20) {
            bail!("no receiver announced itself within 20 s");
        }
        ready.wait(Duration::from_millis(50))?;
    }
    let mut keep = Vec::new();
    for name in type_names() {
        keep.push(msg::visit_type(name, SendOne { bus: &bus, seed }).context("type list")??);
    }
    // Stay until the receiver is done, so no sample is dropped with our ports.
    let clock = Monotonic::start();
    while clock.elapsed() < Duration::from_secs(20) {
        if let Some(h) = ready.receive()?
            && h.state == 2
        {
            return Ok(());
        }
        ready.wait(Duration::from_millis(50))?;
    }
    bail!("receiver did not confirm within 20 s")
}

struct RecvOne<'a> {
    bus: &'a Bus,
}
impl TypeVisitor for RecvOne<'_> {
    type Out = anyhow::Result<Box<dyn FnMut() -> anyhow::Result<Option<String>> + 'static>>;
    fn visit<T: Message>(self) -> Self::Out {
        let mut s = self.bus.subscriber(&test_topic::<T>())?;
        Ok(Box::new(move || {
            Ok(s.receive()?.map(|r| digest_line::<T>(r.payload())))
        }))
    }
}

fn recv_all(run: &RunId, timeout_s: f64) -> anyhow::Result<()> {
    let bus = Bus::new(run, "selftest-recv")?;
    let mut subs = Vec::new();
    for name in type_names() {
        subs.push((
            name,
            msg::visit_type(name, RecvOne { bus: &bus }).context("type list")??,
        ));
    }
    let mut ready = bus.publisher(&READY)?;
    let hb = Heartbeat {
        name: name32("selftest-recv"),
        state: 1,
        ..Default::default()
    };
    ready.send(Stamp::default(), &hb)?;
    let mut got: Vec<Option<String>> = vec![None; subs.len()];
    let clock = Monotonic::start();
    while got.iter().any(Option::is_none) {
        for (i, (_, f)) in subs.iter_mut().enumerate() {
            if got[i].is_none() {
                got[i] = f()?;
            }
        }
        if clock.elapsed().as_secs_f64() > timeout_s {
            let missing: Vec<_> = subs
                .iter()
                .zip(&got)
                .filter(|(_, g)| g.is_none())
                .map(|((n, _), _)| *n)
                .collect();
            bail!("timed out waiting for {missing:?}");
        }
        rop_bus::clock::sleep(Duration::from_millis(1));
    }
    ready.send(Stamp::default(), &Heartbeat { state: 2, ..hb })?;
    let mut out = std::io::stdout().lock();
    for g in got.into_iter().flatten() {
        writeln!(out, "{g}")?;
    }
    Ok(())
}

struct Hold<'a> {
    run: &'a RunId,
    service: &'a str,
    secs: f64,
}
impl TypeVisitor for Hold<'_> {
    type Out = anyhow::Result<()>;
    fn visit<T: Message>(self) -> anyhow::Result<()> {
        let bus = Bus::new(self.run, "selftest-hold")?;
        let name: &'static str = Box::leak(self.service.to_owned().into_boxed_str());
        let _p = bus.publisher(&Topic::<T>::new(name, Qos::stream(4)))?;
        println!("holding {name} as {}", T::TYPE_NAME);
        let shutdown = Shutdown::install()?;
        let clock = Monotonic::start();
        while clock.elapsed().as_secs_f64() < self.secs && !shutdown.requested() {
            rop_bus::clock::sleep(Duration::from_millis(10));
        }
        Ok(())
    }
}

struct Open<'a> {
    run: &'a RunId,
    service: &'a str,
}
impl TypeVisitor for Open<'_> {
    type Out = anyhow::Result<()>;
    fn visit<T: Message>(self) -> anyhow::Result<()> {
        let bus = Bus::new(self.run, "selftest-open")?;
        let name: &'static str = Box::leak(self.service.to_owned().into_boxed_str());
        let _s = bus.subscriber(&Topic::<T>::new(name, Qos::stream(4)))?;
        println!("opened {name} as {}", T::TYPE_NAME);
        Ok(())
    }
}

/// The topic the lockstep test nodes exchange samples on.
const LOCKSTEP_TOPIC: Topic<ExtMan0> = Topic::new(
    "rop/selftest/lockstep",
    Qos {
        history: 0,
        buffer: 64,
        publishers: 16,
        subscribers: 16,
        nodes: 40,
    },
);

fn lockstep_master(
    run: &RunId,
    participants: u32,
    ticks: u64,
    jitter_us: u64,
    mode: WaitMode,
    json: bool,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let bus = Bus::new(run, "clock-master")?;
    let mut master = Master::new(&bus, participants, 1_000_000, mode)?;
    master.wait_join(Duration::from_secs(30), &shutdown)?;
    let mut jitter = Jitter::new(jitter_us, 0xC10C);
    let clock = Monotonic::start();
    for _ in 0..ticks {
        master.begin()?;
        jitter.delay();
        master.end(&shutdown)?;
    }
    let wall = clock.elapsed().as_secs_f64();
    master.finish(Duration::from_secs(5))?;
    for d in master.departures() {
        eprintln!(
            "participant {} {} at tick {}",
            d.slot,
            if d.died { "died" } else { "left" },
            d.tick
        );
    }
    if json {
        let v = serde_json::json!({
            "ticks": ticks,
            "participants": participants,
            "wall_s": wall,
            "ticks_per_s": ticks as f64 / wall,
            "departures": master.departures().iter().map(|d| serde_json::json!({
                "slot": d.slot, "tick": d.tick, "died": d.died })).collect::<Vec<_>>(),
        });
        println!("{v}");
    }
    Ok(())
}

fn lockstep_node(
    run: &RunId,
    slot: u32,
    jitter_us: u64,
    seed: u64,
    mode: WaitMode,
    idle: bool,
    log: Option<std::path::PathBuf>,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let bus = Bus::new(run, &format!("lockstep-node-{slot}"))?;
    let (mut pub_, mut sub) = if idle {
        (None, None)
    } else {
        let mut p = bus.publisher(&LOCKSTEP_TOPIC)?;
        p.set_notify(false);
        (Some(p), Some(bus.subscriber(&LOCKSTEP_TOPIC)?))
    };
    let mut part = Participant::join_with(&bus, slot, mode)?;
    let mut jitter = Jitter::new(jitter_us, seed.wrapping_add(u64::from(slot)));
    let mut out: Vec<u8> = Vec::new();
    let mut state: u64 = msg::source_id(&format!("slot{slot}"));
    let mut inbox = Vec::new();
    let mut last_mask = None;
    while let Some(t) = part.next_tick(&shutdown)? {
        if last_mask != Some(t.live_mask) {
            if last_mask.is_some() {
                writeln!(out, "tick {} live_mask {:#x}", t.tick, t.live_mask)?;
            }
            last_mask = Some(t.live_mask);
        }
        if let (Some(p), Some(s)) = (pub_.as_mut(), sub.as_mut()) {
            jitter.delay();
            inbox.clear();
            s.drain_before(t.tick, &mut inbox)?;
            for (h, m) in &inbox {
                state = state.rotate_left(7) ^ h.source ^ m.pos_ned_m[0].to_bits() ^ h.tick;
            }
            writeln!(out, "{} {} {:016x}", t.tick, inbox.len(), state)?;
            let m = ExtMan0 {
                time_s: t.tick as f64,
                pos_ned_m: [f64::from_bits(state >> 12), 0.0, 0.0],
                ..Default::default()
            };
            p.send(
                Stamp {
                    tick: t.tick,
                    time_ns: t.time_ns,
                },
                &m,
            )?;
            jitter.delay();
        }
        part.done()?;
    }
    if let Some(path) = log {
        std::fs::write(&path, &out).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
