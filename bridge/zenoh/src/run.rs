//! `rop bridge` as a whole: the Zenoh session, its subscribers, tokens and queryable, the
//! two sides, the report.

use std::sync::Arc;
use std::sync::atomic::AtomicU64;
use std::sync::mpsc::sync_channel;
use std::time::Duration;

use anyhow::Context;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::sample::Locality;

use crate::args::{Args, check_args, rates};
use crate::config::{Plan, Security, config};
use crate::keys::{alive_key, pattern_key, ping_key, prefix, schema_key};
use crate::receive::{Event, Receiver};
use crate::report::Report;
use crate::send::{Catalog, TxArgs, send_loop};
use crate::stop::Stop;
use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_bus::runtime::Shutdown;
use rop_record::Codec;
use rop_record::codec::Encoding as RecEncoding;

/// Samples and token changes Zenoh may queue for the receiving side before its threads
/// wait (a full queue holds the link back, it loses nothing).
const QUEUE: usize = 4096;

fn zerr(what: &str) -> impl FnOnce(zenoh::Error) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("{what}: {e}")
}

/// Runs `rop bridge`.
pub fn run(args: Args) -> anyhow::Result<()> {
    check_args(&args)?;
    let security = args.security()?;
    if matches!(security, Security::Insecure) {
        let msg = "rop bridge: WARNING: --insecure: plain TCP, no certificates, no access \
                   control, nothing encrypted: anyone who reaches these ports can publish into \
                   this run what --receive accepts, and read what --send sends";
        tracing::warn!("{msg}");
        eprintln!("{msg}");
    }
    let serial: Vec<&String> = args
        .listen
        .iter()
        .chain(&args.connect)
        .filter(|e| crate::serial::is_serial(e))
        .collect();
    if !serial.is_empty() {
        let auth = if matches!(security, Security::Insecure) {
            "not authenticated at all (--insecure)"
        } else {
            "authenticated when it opens (user and password, HMAC challenge)"
        };
        let msg = format!(
            "rop bridge: WARNING: serial link {}: {auth}, but neither encrypted nor \
             integrity-protected by Zenoh afterwards: whoever can listen to or transmit on \
             the line or radio reads what --send sends and can alter or inject what \
             --receive accepts, unless the modem encrypts and authenticates (e.g. its AES)",
            list(&serial.into_iter().cloned().collect::<Vec<_>>())
        );
        tracing::warn!("{msg}");
        eprintln!("{msg}");
    }
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    let run = RunId::new(&args.run)?;
    let stop = Stop {
        shutdown,
        clock: Monotonic::start(),
        duration: args.duration_s.map(Duration::from_secs_f64),
    };
    let rx_bus = Bus::new(&run, &format!("rop-bridge-rx-{}", std::process::id()))?;
    let plan = Plan {
        link: &args.link,
        host: &args.host,
        listen: &args.listen,
        connect: &args.connect,
        security: &security,
        lease_ms: (args.link_timeout_s * 1e3).round() as u64,
        usrpwd: args.usrpwd,
        ground_host: args.ground_hosts.contains(&args.host),
    };
    let security_name = match security {
        Security::Tls { .. } if plan.uses_usrpwd() => "tls+usrpwd",
        Security::Tls { .. } => "tls",
        Security::Insecure => "insecure",
    };
    let z = zenoh::open(config(&plan)?).wait().map_err(zerr(
        "opening the Zenoh session (are the endpoints free and the certificates readable?)",
    ))?;
    let counter = Arc::new(AtomicU64::new(0));
    let mut rx = Receiver::new(&rx_bus, z.clone(), &args, Arc::clone(&counter))?;
    let (events, queue) = sync_channel::<Event>(QUEUE);
    let mut subs = Vec::new();
    for p in &args.receive {
        let key = pattern_key(&args.link, p)?;
        let t = events.clone();
        subs.push(
            z.declare_subscriber(key.clone())
                .allowed_origin(Locality::Remote)
                .callback(move |s| {
                    let _ = t.send(Event::Data(s));
                })
                .wait()
                .map_err(zerr(&format!("subscribing to {key}")))?,
        );
    }
    let live_sub = {
        let t = events.clone();
        z.liveliness()
            .declare_subscriber(format!("{}/**", prefix(&args.link)))
            .history(true)
            .callback(move |s| {
                let _ = t.send(Event::Token(s));
            })
            .wait()
            .map_err(zerr("subscribing to the link's liveliness"))?
    };
    // The round-trip probes' answers come through the same channel.
    rx.pongs = Some(events);
    let token = z
        .liveliness()
        .declare_token(alive_key(&args.link, &args.host, args.advertised()))
        .wait()
        .map_err(zerr("declaring this bridge's liveliness token"))?;
    let ping = z
        .declare_queryable(ping_key(&args.link, &args.host))
        .callback(|q| {
            if let Err(e) = q.reply(q.key_expr().clone(), Vec::<u8>::new()).wait() {
                tracing::debug!("bridge: answering a round-trip probe: {e}");
            }
        })
        .wait()
        .map_err(zerr("declaring the round-trip probe's queryable"))?;
    let catalog = Catalog::default();
    let queryable = {
        let (catalog, link) = (Arc::clone(&catalog), args.link.clone());
        z.declare_queryable(format!("{}/schema/**", prefix(&args.link)))
            .callback(move |q| answer(&link, &catalog, &q))
            .wait()
            .map_err(zerr("declaring the schema queryable"))?
    };
    eprintln!(
        "rop bridge: run {run}, host {} on link {} ({}): listening on {}, connecting to {}; \
         sending {}, receiving {} (stop with Ctrl-C)",
        args.host,
        args.link,
        security_name,
        list(&args.listen),
        list(&args.connect),
        list(&args.send),
        list(&args.receive)
    );
    let tx = {
        let (run, stop, z, catalog) = (run.clone(), stop.clone(), z.clone(), Arc::clone(&catalog));
        let tx = TxArgs {
            patterns: args.send.clone(),
            rates: rates(&args)?,
            slot: args.slot,
            await_slots: args.await_slots,
            lag_ticks: args.lag_ticks,
            discover_every: Duration::from_secs_f64(args.discover_every_s),
            link: args.link.clone(),
            block: args.block.clone(),
        };
        let counter = Arc::clone(&counter);
        std::thread::Builder::new()
            .name("bridge-tx".into())
            .spawn(move || {
                let sent = send_loop(&run, &z, &catalog, &tx, &stop, counter);
                // A sending side that failed stops the receiving side too: the error
                // is the bridge's.
                if sent.is_err() {
                    stop.shutdown.request();
                }
                sent
            })
            .context("starting the sending thread")?
    };
    let rx_result = rx.run(&queue, &stop);
    // Whatever ended the receiving side ends the sending side too.
    stop.shutdown.request();
    let sent = tx
        .join()
        .map_err(|_| anyhow::anyhow!("the sending thread panicked"))??;
    rx_result?;
    let link = rx.link_report(stop.clock.now_ns());
    drop((subs, live_sub, token, queryable, ping));
    rx.my_hears.clear();
    if let Err(e) = z.close().wait() {
        tracing::warn!("bridge: closing the Zenoh session: {e}");
    }
    let report = Report {
        run: run.as_str().to_owned(),
        link_name: args.link.clone(),
        host: args.host.clone(),
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        security: security_name.into(),
        wall_s: stop.clock.elapsed().as_secs_f64(),
        sent,
        received: std::mem::take(&mut rx.report),
        link,
        refused_by_zenoh: crate::refusals::snapshot(),
    };
    let text = serde_json::to_string_pretty(&report)?;
    if let Some(path) = &args.report {
        std::fs::write(path, &text)
            .with_context(|| format!("writing the report to {}", path.display()))?;
    }
    let r = &report.received;
    let l = &report.link;
    eprintln!(
        "rop bridge: {} peers, {} up at the end, {} outages (longest {:.2} s)",
        l.peers.len(),
        l.peers.values().filter(|p| p.up_at_end).count(),
        l.outages,
        l.longest_outage_s,
    );
    eprintln!(
        "rop bridge: sent {} samples ({} bytes, {} send errors); received {} samples: \
         published {}, refused {} (malformed {}), lost {}, stale {}",
        report.sent.samples,
        report.sent.bytes,
        report.sent.send_errors,
        r.samples,
        r.published,
        r.refused,
        r.malformed,
        r.lost,
        r.stale,
    );
    let z = &report.refused_by_zenoh;
    if z.total() > 0 {
        eprintln!(
            "rop bridge: Zenoh refused {} connections, {} samples and {} declarations",
            z.connections, z.puts, z.declarations
        );
    }
    println!("{text}");
    Ok(())
}

/// Answers a schema query: the ROS 2 message definition of each sent service's type whose
/// schema key the query names.
fn answer(link: &str, catalog: &Catalog, q: &zenoh::query::Query) {
    let list: Vec<(String, &'static str)> = catalog
        .lock()
        .iter()
        .map(|(k, v)| (k.clone(), *v))
        .collect();
    for (service, type_name) in list {
        let Ok(key) = schema_key(link, &service) else {
            continue;
        };
        let Ok(ke) = KeyExpr::new(key) else {
            continue;
        };
        if !q.key_expr().intersects(&ke) {
            continue;
        }
        let Some(codec) = Codec::by_name(type_name) else {
            continue;
        };
        let Ok(text) = codec.ros2msg() else {
            continue;
        };
        let enc = Encoding::TEXT_PLAIN.with_schema(codec.schema_name(RecEncoding::Cdr));
        if let Err(e) = q.reply(ke, text).encoding(enc).wait() {
            tracing::warn!("bridge: answering a schema query: {e}");
        }
    }
}

pub(crate) fn list(p: &[String]) -> String {
    if p.is_empty() {
        "nothing".into()
    } else {
        p.join(",")
    }
}
