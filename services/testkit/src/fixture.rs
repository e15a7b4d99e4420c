//! `rop record-fixture`: small processes the recording tests start (hidden from `--help`).
//!
//! - `publish`: real-time publishers of seeded samples on named services of given types.
//! - `ls-source`: a lockstep participant publishing a deterministic `ExtMan0` stream on
//!   `rop/selftest/rec/in` every tick and a `WorldEvent` on `rop/selftest/rec/events`
//!   every tenth tick (the stand-in for the autopilot and the world database).
//! - `ls-echo`: a lockstep participant that answers every `in` sample of tick k-1 with an
//!   `ExtMan1` on `rop/selftest/rec/out` in tick k, folding the events into its state
//!   (the stand-in for the interpolator; replay must reproduce its output bit for bit).

use std::time::Duration;

use anyhow::{Context, bail};
use clap::Subcommand;

use crate::selftest::pattern;
use rop_bus::bus::{Bus, RunId, Stamp};
use rop_bus::clock::Monotonic;
use rop_bus::lockstep::{Participant, WaitMode};
use rop_bus::runtime::Shutdown;
use rop_contracts::msg::{ExtMan0, ExtMan1, Message, TypeVisitor, WorldEvent};
use rop_contracts::names::{Qos, Topic};
use rop_record::live;

/// The lockstep input stream of the fixtures.
pub const IN: Topic<ExtMan0> = Topic::new("rop/selftest/rec/in", Qos::stream(64));
/// The lockstep events of the fixtures.
pub const EVENTS: Topic<WorldEvent> = Topic::new("rop/selftest/rec/events", Qos::stream(64));
/// The lockstep output stream of the fixtures.
pub const OUT: Topic<ExtMan1> = Topic::new("rop/selftest/rec/out", Qos::stream(64));

/// Arguments of `rop record-fixture`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Publish `--count` seeded samples on each `--topic NAME=TYPE`, in real time.
    Publish {
        #[arg(long)]
        run: String,
        /// `NAME=TYPE`, repeatable.
        #[arg(long = "topic", required = true)]
        topics: Vec<String>,
        #[arg(long, default_value_t = 10)]
        count: u64,
        #[arg(long, default_value_t = 200.0)]
        rate_hz: f64,
        /// Wait until every topic has this many subscribers before publishing.
        #[arg(long, default_value_t = 0)]
        wait_subscribers: usize,
        /// `NAME=N`: wait for N subscribers on this topic instead (repeatable).
        #[arg(long)]
        wait_for: Vec<String>,
        /// Keep the publishers this long after the last sample, s.
        #[arg(long, default_value_t = 0.5)]
        linger_s: f64,
    },
    /// Lockstep source participant.
    LsSource {
        #[arg(long)]
        run: String,
        #[arg(long)]
        slot: u32,
    },
    /// Lockstep answering participant.
    LsEcho {
        #[arg(long)]
        run: String,
        #[arg(long)]
        slot: u32,
    },
}

/// Runs `rop record-fixture`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        Cmd::Publish {
            run,
            topics,
            count,
            rate_hz,
            wait_subscribers,
            wait_for,
            linger_s,
        } => publish(
            &RunId::new(&run)?,
            &topics,
            count,
            rate_hz,
            (wait_subscribers, &wait_for),
            linger_s,
        ),
        Cmd::LsSource { run, slot } => ls_source(&RunId::new(&run)?, slot),
        Cmd::LsEcho { run, slot } => ls_echo(&RunId::new(&run)?, slot),
    }
}

trait Send1 {
    fn send(&mut self, stamp: Stamp, seed: u64) -> anyhow::Result<()>;
    fn subscribers(&self) -> usize;
}

struct P<T: Message> {
    p: rop_bus::bus::Publisher<T>,
    /// A passive subscriber of our own, only for the service's port counts.
    probe: Box<dyn live::Drain>,
}
impl<T: Message> Send1 for P<T> {
    fn send(&mut self, stamp: Stamp, seed: u64) -> anyhow::Result<()> {
        self.p.send(stamp, &pattern::<T>(seed))?;
        Ok(())
    }
    fn subscribers(&self) -> usize {
        // The probe is a subscriber of our own; do not count it.
        self.probe.ports().1.saturating_sub(1)
    }
}

struct MakeP<'a> {
    bus: &'a Bus,
    name: &'static str,
}
impl TypeVisitor for MakeP<'_> {
    type Out = anyhow::Result<Box<dyn Send1>>;
    fn visit<T: Message>(self) -> Self::Out {
        let topic = Topic::<T>::new(self.name, Qos::stream(64));
        let p = self.bus.publisher(&topic)?;
        let info = live::ServiceInfo {
            name: self.name.to_owned(),
            type_name: T::TYPE_NAME.to_owned(),
            size: std::mem::size_of::<T>(),
            header_type: rop_contracts::msg::Header::TYPE_NAME.to_owned(),
            qos: topic.qos,
            nodes: 0,
        };
        let probe = live::subscribe_passive(self.bus, &info)?;
        Ok(Box::new(P { p, probe }))
    }
}

fn publish(
    run: &RunId,
    topics: &[String],
    count: u64,
    rate_hz: f64,
    (wait_subscribers, wait_for): (usize, &[String]),
    linger_s: f64,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let bus = Bus::new(run, "record-fixture-pub")?;
    let mut pubs = Vec::new();
    let mut want = Vec::new();
    for t in topics {
        let (name, ty) = t
            .split_once('=')
            .with_context(|| format!("--topic {t:?} is not NAME=TYPE"))?;
        let mut n = wait_subscribers;
        for w in wait_for {
            let (wn, count) = w
                .split_once('=')
                .with_context(|| format!("--wait-for {w:?} is not NAME=N"))?;
            if wn == name {
                n = count
                    .parse()
                    .with_context(|| format!("--wait-for {w:?}: N is not a count"))?;
            }
        }
        want.push(n);
        let name = live::intern(name);
        pubs.push(
            rop_contracts::msg::visit_type(ty, MakeP { bus: &bus, name })
                .with_context(|| format!("unknown type {ty:?}"))??,
        );
    }
    let clock = Monotonic::start();
    while pubs.iter().zip(&want).any(|(p, &n)| p.subscribers() < n) {
        if clock.elapsed() > Duration::from_secs(20) || shutdown.requested() {
            bail!("subscribers did not come within 20 s");
        }
        rop_bus::clock::sleep(Duration::from_millis(5));
    }
    println!("publishing");
    let period = Duration::from_secs_f64(1.0 / rate_hz.max(1e-3));
    let mut pacer = rop_bus::clock::Pacer::new(Monotonic::start(), period);
    for k in 0..count {
        if shutdown.requested() {
            break;
        }
        for p in &mut pubs {
            p.send(
                Stamp {
                    tick: k,
                    time_ns: k * 1_000_000,
                },
                k,
            )?;
        }
        pacer.wait();
    }
    println!("done");
    rop_bus::clock::sleep(Duration::from_secs_f64(linger_s));
    Ok(())
}

fn ls_source(run: &RunId, slot: u32) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let bus = Bus::new(run, "rec-source")?;
    let mut p = bus.publisher(&IN)?;
    let mut e = bus.publisher(&EVENTS)?;
    let mut part = Participant::join_with(&bus, slot, WaitMode::Hybrid)?;
    println!("ready");
    while let Some(t) = part.next_tick(&shutdown)? {
        let k = t.tick as f64;
        let m = ExtMan0 {
            time_s: k * 1e-3,
            pos_ned_m: [k.sin() * 100.0, k.cos() * 50.0, -100.0 - k * 0.01],
            vel_ned_mps: [20.0, (k * 0.1).sin(), 0.0],
            airspeed_mps: 20.0 + (k * 0.01).cos(),
            agl_m: if t.tick % 7 == 0 { f64::NAN } else { 100.0 },
            maneuver: (t.tick / 100) as u32,
            ..Default::default()
        };
        p.send(t.into_stamp(), &m)?;
        if t.tick % 10 == 0 {
            let mut ev: WorldEvent = pattern(t.tick);
            ev.revision = t.tick;
            e.send(t.into_stamp(), &ev)?;
        }
        part.done()?;
    }
    Ok(())
}

trait IntoStamp {
    fn into_stamp(self) -> Stamp;
}
impl IntoStamp for rop_contracts::msg::ClockTick {
    fn into_stamp(self) -> Stamp {
        Stamp {
            tick: self.tick,
            time_ns: self.time_ns,
        }
    }
}

fn ls_echo(run: &RunId, slot: u32) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let bus = Bus::new(run, "rec-echo")?;
    let mut sub = bus.subscriber(&IN)?;
    let mut ev = bus.subscriber(&EVENTS)?;
    let mut p = bus.publisher(&OUT)?;
    let mut part = Participant::join_with(&bus, slot, WaitMode::Hybrid)?;
    println!("ready");
    let mut inbox = Vec::new();
    let mut events = Vec::new();
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    while let Some(t) = part.next_tick(&shutdown)? {
        events.clear();
        ev.drain_before(t.tick, &mut events)?;
        for (h, e) in &events {
            state = state.rotate_left(5)
                ^ h.seq
                ^ bytemuck::bytes_of(e)
                    .iter()
                    .map(|&b| u64::from(b))
                    .sum::<u64>();
        }
        inbox.clear();
        sub.drain_before(t.tick, &mut inbox)?;
        for (h, m) in &inbox {
            state = state.rotate_left(3) ^ m.pos_ned_m[0].to_bits() ^ h.seq;
            let out = ExtMan1 {
                time_s: m.time_s,
                pos_ned_m: [
                    m.pos_ned_m[0] * 2.0,
                    m.pos_ned_m[1],
                    f64::from_bits(state >> 12),
                ],
                vel_ned_mps: m.vel_ned_mps,
                maneuver: m.maneuver,
                ..Default::default()
            };
            p.send(t.into_stamp(), &out)?;
        }
        part.done()?;
    }
    Ok(())
}
