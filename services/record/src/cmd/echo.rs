//! `rop echo SERVICE`: prints the samples of one service of a run as JSON lines.
//!
//! One line per sample: `{"service":..,"header":{seq,tick,time_ns,source},"payload":{..}}`
//! (serde_json; non-finite floats print as `null`). The service is found by name among the
//! run's services and opened with the type its static config names.

use std::io::Write;
use std::time::Duration;

use anyhow::{Context, bail};

use crate::Codec;
use crate::live::{self, RawSample};
use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_bus::runtime::Shutdown;

/// Arguments of `rop echo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Service name, e.g. `rop/vehicle/extman0`.
    pub service: String,
    /// Run id (the run's namespace).
    #[arg(long)]
    pub run: String,
    /// Stop after this many samples (default: until interrupted).
    #[arg(long)]
    pub count: Option<u64>,
    /// Give up if the service does not appear within this many seconds.
    #[arg(long, default_value_t = 10.0)]
    pub wait_s: f64,
    /// Stop after this many seconds in total (default: no limit).
    #[arg(long)]
    pub timeout_s: Option<f64>,
}

/// Runs `rop echo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    let run = RunId::new(&args.run)?;
    let bus = Bus::new(&run, &format!("rop-echo-{}", std::process::id()))?;
    let clock = Monotonic::start();
    let info = loop {
        let found = live::discover(bus.config())?;
        if let Some(i) = found.into_iter().find(|s| s.name == args.service) {
            break i;
        }
        if shutdown.requested() {
            bail!(
                "interrupted while waiting for service {:?} to appear in run {run}",
                args.service
            );
        }
        if clock.elapsed().as_secs_f64() > args.wait_s {
            bail!(
                "service {:?} does not exist in run {} (waited {} s)",
                args.service,
                run,
                args.wait_s
            );
        }
        rop_bus::clock::sleep(Duration::from_millis(20));
    };
    let codec = Codec::by_name(&info.type_name)
        .with_context(|| format!("service carries {:?}, not a rop type", info.type_name))?;
    let mut ch = live::subscribe(&bus, &info)?;
    let mut buf: Vec<RawSample> = Vec::new();
    let mut printed = 0u64;
    let mut out = std::io::stdout().lock();
    let over = |clock: &Monotonic| {
        args.timeout_s
            .is_some_and(|t| clock.elapsed().as_secs_f64() > t)
    };
    while !shutdown.requested() && !over(&clock) {
        buf.clear();
        ch.drain(0, &mut buf)?;
        for s in &buf {
            let line = serde_json::json!({
                "service": info.name,
                "header": s.header,
                "payload": codec.payload_value(&s.payload)?,
            });
            writeln!(out, "{line}")?;
            printed += 1;
            if args.count.is_some_and(|c| printed >= c) {
                out.flush()?;
                return Ok(());
            }
        }
        out.flush()?;
        if buf.is_empty() {
            // A signal (SIGINT/SIGTERM) ends the wait early: the loop's shutdown check
            // ends it cleanly.
            ch.wait(Duration::from_millis(50))
                .with_context(|| format!("waiting on {}", info.name))?;
        }
    }
    Ok(())
}
