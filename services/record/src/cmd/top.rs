//! `rop top`: a live table of a run's services (publishers, subscribers, rate, age, lost).
//!
//! Publishers and subscribers are iceoryx2's own counts for the service (`rop top`'s own
//! subscriber is not counted). Rate, last sample age and lost samples (sequence gaps per
//! source) come from a passive subscriber (no event listener, so publishers make no system
//! call for it) `rop top` opens on every rop service it discovers and drains every 5 ms;
//! it lists the services again only when the run's service files changed.
//! `--once --json` samples for one interval and prints one JSON document, for scripts.
//! When the run has datalinks (`rop bridge` publishes `rop/health/link`), a line under
//! the table per peer (and `links` in the JSON) shows each one's last state, stale when
//! its bridge has said nothing for longer than its link timeout.

use std::io::Write;
use std::time::Duration;

use anyhow::Context;
use serde::Serialize;

use crate::live::{self, Drain, Pending, ServiceInfo};
use crate::watch::ServiceWatch;
use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_bus::health;
use rop_bus::runtime::Shutdown;
use rop_contracts::msg::LinkStatus;
use rop_contracts::names::LINK_STATUS;

/// Arguments of `rop top`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run id (the run's namespace).
    #[arg(long)]
    pub run: String,
    /// Refresh interval, s.
    #[arg(long, default_value_t = 1.0, value_parser = rop_bus::clock::parse_period)]
    pub interval_s: f64,
    /// Sample one interval, print once, exit.
    #[arg(long)]
    pub once: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One row of the table.
#[derive(Debug, Serialize)]
pub struct Row {
    /// Service name.
    pub service: String,
    /// Payload type name.
    #[serde(rename = "type")]
    pub type_name: String,
    /// Publishers now.
    pub publishers: usize,
    /// Subscribers now (without `rop top`'s own).
    pub subscribers: usize,
    /// Samples per second over the last interval.
    pub rate_hz: f64,
    /// Samples seen since `rop top` started.
    pub samples: u64,
    /// Seconds since the last sample arrived (None: none yet).
    pub last_age_s: Option<f64>,
    /// Tick of the last sample.
    pub last_tick: Option<u64>,
    /// Samples lost (sequence gaps) since `rop top` started.
    pub lost: u64,
}

struct Watch {
    info: ServiceInfo,
    ch: Option<Box<dyn Drain>>,
    samples: u64,
    window: u64,
    last_at: Option<Duration>,
    last_tick: Option<u64>,
    last_seq: Vec<(u64, u64)>,
    lost: u64,
}

/// Runs `rop top`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    let run = RunId::new(&args.run)?;
    let bus = Bus::new(&run, &format!("rop-top-{}", std::process::id()))?;
    let clock = Monotonic::start();
    let interval = Duration::from_secs_f64(args.interval_s.max(0.01));
    let mut watches: Vec<Watch> = Vec::new();
    let mut buf = Pending::default();
    let mut links = rop_bus::link::LinkBoard::default();
    let mut changes = Changes {
        watch: ServiceWatch::of_run(bus.config()),
        failed: std::collections::BTreeMap::new(),
    };
    loop {
        refresh(&bus, &mut watches, &mut changes)?;
        watches.sort_by(|a, b| a.info.name.cmp(&b.info.name));
        let start = clock.elapsed();
        for w in &mut watches {
            w.window = 0;
        }
        let mut looked = clock.elapsed();
        while clock.elapsed() - start < interval && !shutdown.requested() {
            if clock.elapsed() - looked > Duration::from_millis(100) {
                refresh(&bus, &mut watches, &mut changes)?;
                looked = clock.elapsed();
            }
            for w in &mut watches {
                let Some(ch) = w.ch.as_mut() else { continue };
                buf.clear();
                ch.drain(0, &mut buf, usize::MAX)?;
                for s in buf.entries() {
                    let h = s.header;
                    if w.info.name == LINK_STATUS.name
                        && w.info.type_name
                            == <LinkStatus as rop_contracts::msg::Message>::TYPE_NAME
                    {
                        let raw = buf.payload(s);
                        if raw.len() == std::mem::size_of::<LinkStatus>() {
                            let v: LinkStatus = bytemuck::pod_read_unaligned(raw);
                            if rop_contracts::msg::Message::check(&v).is_ok() {
                                links.update(v, clock.now_ns());
                            }
                        }
                    }
                    w.samples += 1;
                    w.window += 1;
                    w.last_at = Some(clock.elapsed());
                    w.last_tick = Some(h.tick);
                    match w.last_seq.iter_mut().find(|(src, _)| *src == h.source) {
                        Some((_, last)) => {
                            if h.seq > *last + 1 {
                                w.lost += h.seq - *last - 1;
                            }
                            *last = h.seq;
                        }
                        None => w.last_seq.push((h.source, h.seq)),
                    }
                }
            }
            rop_bus::clock::sleep(Duration::from_millis(5));
        }
        let secs = (clock.elapsed() - start).as_secs_f64().max(1e-9);
        let now = clock.elapsed();
        let rows: Vec<Row> = watches
            .iter()
            .map(|w| {
                let (publishers, subs) = w.ch.as_ref().map_or((0, 0), |c| c.ports());
                Row {
                    service: w.info.name.clone(),
                    type_name: w.info.type_name.clone(),
                    publishers,
                    subscribers: subs.saturating_sub(usize::from(w.ch.is_some())),
                    rate_hz: w.window as f64 / secs,
                    samples: w.samples,
                    last_age_s: w.last_at.map(|t| (now - t).as_secs_f64()),
                    last_tick: w.last_tick,
                    lost: w.lost,
                }
            })
            .collect();
        let nodes = health::live_node_names(bus.config())?;
        links.expire(clock.now_ns());
        print(&args, &run, &rows, &nodes, &links, clock.now_ns())?;
        if args.once || shutdown.requested() {
            return Ok(());
        }
    }
}

/// What tells `refresh` to list the services again.
struct Changes {
    watch: ServiceWatch,
    /// Failed subscriptions per service, retried up to [`SUBSCRIBE_TRIES`] times.
    failed: std::collections::BTreeMap<String, u32>,
}

/// How often `rop top` tries to subscribe to a service before listing it without figures.
const SUBSCRIBE_TRIES: u32 = 10;

/// Watches every service that appeared since the last call (listing them only if the
/// run's service files changed: a listing costs ~10 ms). The subscribers are passive (no
/// event listener): `rop top` polls, so publishers make no system call for it.
fn refresh(bus: &Bus, watches: &mut Vec<Watch>, changes: &mut Changes) -> anyhow::Result<()> {
    if !changes.watch.changed() {
        return Ok(());
    }
    changes.watch.mark();
    for info in live::discover(bus.config())? {
        if watches.iter().any(|w| w.info.name == info.name) {
            continue;
        }
        let ch = if info.is_rop() {
            match live::subscribe_passive(bus, &info) {
                Ok(ch) => Some(ch),
                Err(e) => {
                    // Its creator may still be setting it up: try again at the next refresh.
                    let n = changes.failed.entry(info.name.clone()).or_insert(0);
                    *n += 1;
                    if *n < SUBSCRIBE_TRIES {
                        changes.watch.touch();
                        continue;
                    }
                    tracing::warn!(service = %info.name, error = %e, "cannot subscribe: listed without figures");
                    None
                }
            }
        } else {
            None
        };
        watches.push(Watch {
            info,
            ch,
            samples: 0,
            window: 0,
            last_at: None,
            last_tick: None,
            last_seq: Vec::new(),
            lost: 0,
        });
    }
    watches.sort_by(|a, b| a.info.name.cmp(&b.info.name));
    Ok(())
}

/// One line on a datalink's last state.
fn link_line(e: &rop_bus::link::LinkEntry, now_ns: u64) -> String {
    let l = &e.last;
    let s = |ns: u64| ns as f64 * 1e-9;
    let heard = if l.silent_ns == u64::MAX {
        "never heard".to_owned()
    } else {
        format!("last heard {:.2} s ago", s(l.silent_ns))
    };
    let state = if l.up == 1 { "up" } else { "DOWN" };
    let state = if e.stale {
        format!(
            "STALE: no status from its bridge for {:.1} s; its last: {state}, {heard}",
            s(now_ns.saturating_sub(e.at_ns))
        )
    } else {
        format!("{state}, {heard}")
    };
    let rtt = if l.rtt_ns == u64::MAX {
        "-".to_owned()
    } else {
        format!("{:.2} ms", l.rtt_ns as f64 * 1e-6)
    };
    format!(
        "datalink to {}: {state}, rtt {rtt}, outages {} (longest {:.2} s), peer hears us: {}, \
         samples in {} (missing {}), out {}",
        l.peer(),
        l.outages,
        s(l.longest_outage_ns),
        if l.peer_hears_us == 1 { "yes" } else { "no" },
        l.samples_received,
        l.samples_lost,
        l.samples_sent
    )
}

fn print(
    args: &Args,
    run: &RunId,
    rows: &[Row],
    nodes: &[String],
    links: &rop_bus::link::LinkBoard,
    now_ns: u64,
) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    if args.json {
        let v = serde_json::json!({"run": run.as_str(), "nodes": nodes, "services": rows, "links": links.to_json()});
        writeln!(out, "{v}")?;
        return Ok(());
    }
    if !args.once {
        write!(out, "\x1b[2J\x1b[H")?;
    }
    writeln!(
        out,
        "run {run}: {} nodes, {} services",
        nodes.len(),
        rows.len()
    )?;
    writeln!(
        out,
        "{:<32} {:<24} {:>4} {:>4} {:>10} {:>10} {:>9} {:>8}",
        "SERVICE", "TYPE", "PUB", "SUB", "RATE_HZ", "SAMPLES", "AGE_S", "LOST"
    )?;
    for r in rows {
        let age = r
            .last_age_s
            .map_or_else(|| "-".to_owned(), |a| format!("{a:.3}"));
        writeln!(
            out,
            "{:<32} {:<24} {:>4} {:>4} {:>10.1} {:>10} {:>9} {:>8}",
            r.service, r.type_name, r.publishers, r.subscribers, r.rate_hz, r.samples, age, r.lost
        )?;
    }
    for (_, e) in links.entries() {
        writeln!(out, "{}", link_line(e, now_ns))?;
    }
    out.flush()?;
    Ok(())
}
