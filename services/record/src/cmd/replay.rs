//! `rop replay FILE`: publishes a recording back onto a run's bus, with the event
//! notifications that wake event-driven subscribers.
//!
//! Timing rule (lockstep): a sample recorded with `header.tick = k` is republished in tick
//! k with its header as recorded (`seq`, `tick`, `time_ns`, `source`), so a live process
//! consumes it in tick k+1 exactly as it did in the recorded run. By default replay is the
//! clock master (`--participants N`: the live processes to wait for, in slots 0..N), with the
//! tick length of the recorded `rop/clock/tick` stream; with `--slot S` it joins another
//! master's lockstep as participant S instead. `--realtime` paces by `time_ns` instead.
//!
//! Replayed by default: every recorded channel except `rop/clock/` and `rop/health/`;
//! choose with `--services a,b` (exact names or `/`-ended prefixes).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};

use crate::codec::decode_message;
use crate::live::{self, RawPublisher};
use crate::read_file;
use crate::recorder::matches;
use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_bus::lockstep::{Master, Participant, WaitMode};
use rop_bus::runtime::Shutdown;
use rop_contracts::msg::{ClockTick, Header};

/// Arguments of `rop replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP recording.
    pub file: PathBuf,
    /// Run id to publish into.
    #[arg(long)]
    pub run: String,
    /// Services to replay (comma separated; `/`-ended names are prefixes).
    #[arg(long, value_delimiter = ',')]
    pub services: Vec<String>,
    /// Lockstep master: number of live participants to wait for (slots 0..N).
    #[arg(long, default_value_t = 0)]
    pub participants: u32,
    /// Join another master's lockstep as this participant slot instead of being the master.
    #[arg(long, conflicts_with = "realtime")]
    pub slot: Option<u32>,
    /// Pace by the recorded times instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Real time: speed factor (2 = twice as fast).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Tick length, ns (default: from the recorded rop/clock/tick stream).
    #[arg(long)]
    pub dt_ns: Option<u64>,
    /// Lockstep: ticks to run (default: up to the last recorded tick).
    #[arg(long)]
    pub ticks: Option<u64>,
    /// How the lockstep ports wait.
    #[arg(long, value_enum, default_value_t = WaitMode::Hybrid)]
    pub mode: WaitMode,
    /// How long the master waits for the participants to join, s.
    #[arg(long, default_value_t = 30.0, value_parser = rop_bus::clock::parse_seconds)]
    pub join_timeout_s: f64,
}

struct Item {
    header: Header,
    chan: usize,
    raw: Vec<u8>,
}

/// Runs `rop replay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    let run = RunId::new(&args.run)?;
    let wanted = |t: &str| {
        if args.services.is_empty() {
            !t.starts_with("rop/clock/") && !t.starts_with("rop/health/")
        } else {
            matches(&args.services, t)
        }
    };
    let mut items: Vec<Item> = Vec::new();
    let mut clock_dt: Option<u64> = None;
    let mut last_clock_tick: Option<u64> = None;
    let mut bad: Option<anyhow::Error> = None;
    let report = read_file(&args.file, |r, m| {
        let topic = &r.channels[m.channel].topic;
        let decoded = decode_message(&r.channels[m.channel].message_encoding, m.data);
        if topic == "rop/clock/tick" {
            if let Ok((_, raw)) = &decoded
                && let Ok(t) = bytemuck::try_pod_read_unaligned::<ClockTick>(raw)
                && t.flags & rop_contracts::msg::clock::TICK_FLAG_STOP == 0
            {
                clock_dt.get_or_insert(t.dt_ns);
                last_clock_tick = Some(last_clock_tick.map_or(t.tick, |x| x.max(t.tick)));
            }
            return;
        }
        if !wanted(topic) || bad.is_some() {
            return;
        }
        match decoded {
            Ok((header, raw)) => items.push(Item {
                header,
                chan: m.channel,
                raw,
            }),
            Err(e) => {
                bad =
                    Some(anyhow::Error::from(e).context(format!("message at offset {}", m.offset)))
            }
        }
    })
    .with_context(|| format!("reading {}", args.file.display()))?;
    if let Some(d) = &report.damage {
        bail!(
            "{}: {d}; refusing to replay a damaged recording",
            args.file.display()
        );
    }
    if let Some(e) = bad {
        return Err(e);
    }
    if !args.services.is_empty() {
        for s in &args.services {
            if !s.ends_with('/') && report.channel_index(s).is_none() {
                bail!("no channel {s:?} in {}", args.file.display());
            }
        }
    }
    // Stable: keeps the recorded canonical order within a tick.
    items.sort_by_key(|i| i.header.tick);

    let bus = Bus::new(&run, "replay")?;
    let mut pubs: Vec<Option<Box<dyn RawPublisher>>> =
        (0..report.channels.len()).map(|_| None).collect();
    for it in &items {
        if pubs[it.chan].is_none() {
            let c = &report.channels[it.chan];
            pubs[it.chan] = Some(
                live::publisher(
                    &bus,
                    &c.topic,
                    c.type_name(),
                    c.qos()
                        .map_err(|e| anyhow::anyhow!("{}: {e}", args.file.display()))?,
                )
                .with_context(|| format!("opening {} for replay", c.topic))?,
            );
        }
    }
    let mut sent = 0u64;
    let mut publish = |it: &Item| -> anyhow::Result<()> {
        if let Some(p) = pubs[it.chan].as_mut() {
            p.send(&it.header, &it.raw)?;
            sent += 1;
        }
        Ok(())
    };
    let last_tick = items
        .iter()
        .map(|i| i.header.tick)
        .chain(last_clock_tick)
        .max()
        .unwrap_or(0);
    let ticks = args.ticks.unwrap_or(last_tick + 1);
    let mut next = 0usize;
    if args.realtime {
        items.sort_by_key(|i| i.header.time_ns);
        let t0 = items.first().map_or(0, |i| i.header.time_ns);
        let clock = Monotonic::start();
        for it in &items {
            if shutdown.requested() {
                break;
            }
            let due = Duration::from_nanos(
                ((it.header.time_ns - t0) as f64 / args.speed.max(1e-6)) as u64,
            );
            let now = clock.elapsed();
            if due > now {
                rop_bus::clock::sleep(due - now);
            }
            publish(it)?;
        }
    } else if let Some(slot) = args.slot {
        let mut part = Participant::join_with(&bus, slot, args.mode)?;
        while let Some(t) = part.next_tick(&shutdown)? {
            while next < items.len() && items[next].header.tick <= t.tick {
                publish(&items[next])?;
                next += 1;
            }
            part.done()?;
        }
    } else {
        let dt_ns = args
            .dt_ns
            .or(clock_dt)
            .or_else(|| {
                items
                    .iter()
                    .find(|i| i.header.tick > 0)
                    .map(|i| i.header.time_ns / i.header.tick)
            })
            .context("no tick length: the recording has no rop/clock/tick stream; give --dt-ns")?;
        let mut master = Master::new(&bus, args.participants, dt_ns, args.mode)?;
        master.wait_join(Duration::from_secs_f64(args.join_timeout_s), &shutdown)?;
        for _ in 0..ticks {
            let t = master.begin()?;
            while next < items.len() && items[next].header.tick <= t.tick {
                publish(&items[next])?;
                next += 1;
            }
            master.end(&shutdown)?;
        }
        master.finish(Duration::from_secs(5))?;
        for d in master.departures() {
            if d.died {
                eprintln!("rop replay: participant {} died at tick {}", d.slot, d.tick);
            }
        }
    }
    eprintln!(
        "rop replay: {sent} samples on {} channels over {ticks} ticks from {}",
        pubs.iter().filter(|p| p.is_some()).count(),
        args.file.display()
    );
    Ok(())
}
