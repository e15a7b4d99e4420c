//! `rop bridge` as a whole: the socket, the two sides, the report.

use std::net::UdpSocket;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;

use crate::args::{Args, check_args, rates};
use crate::receive::Receiver;
use crate::report::Report;
use crate::send::{TxArgs, send_loop};
use crate::shared::{Shared, Stop};
use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_bus::runtime::Shutdown;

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

pub(crate) fn list(p: &[String]) -> String {
    if p.is_empty() {
        "nothing".into()
    } else {
        p.join(",")
    }
}
