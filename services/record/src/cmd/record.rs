//! `rop record`: records every rop service of a run into an MCAP file.
//!
//! In lockstep (`--slot N`) the recorder is lagging lockstep participant N: the master
//! wakes it every `--lag-ticks`/2 ticks and never runs more than `--lag-ticks` ahead of its
//! last acknowledgement, so it is off the run's per-tick path and still cannot fall behind
//! further than every service's buffer holds; it ends on the master's stop tick. In real time (no `--slot`) it sleeps on the services' events and
//! reports sequence gaps as lost samples. Either way it ends cleanly on SIGINT/SIGTERM,
//! closing the file with its summary. See [`crate`].

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;

use crate::recorder::YIELD_EVERY;
use crate::{Compression, Encoding, Recorder, RecorderOptions};
use rop_bus::bus::RunId;
use rop_bus::lockstep::WaitMode;
use rop_bus::runtime::Shutdown;
use rop_contracts::names::MAX_LAG_TICKS;

/// Arguments of `rop record`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run id (the run's namespace).
    #[arg(long)]
    pub run: String,
    /// Output MCAP file.
    #[arg(long)]
    pub out: PathBuf,
    /// Lockstep participant slot (lockstep mode); without it, record in real time.
    #[arg(long)]
    pub slot: Option<u32>,
    /// Lockstep: the master may run at most this many ticks ahead of the recorder (1 to
    /// 32; 1 = in step every tick). The recorder is woken every half of it.
    #[arg(long, default_value_t = MAX_LAG_TICKS, value_parser = clap::value_parser!(u64).range(1..=MAX_LAG_TICKS))]
    pub lag_ticks: u64,
    /// Accepted for older scripts and ignored: the lockstep recorder sleeps on the
    /// clock's wake event.
    #[arg(long, value_enum, hide = true)]
    pub mode: Option<WaitMode>,
    /// Record only these services (comma separated; a name ending in `/` is a prefix).
    #[arg(long, value_delimiter = ',')]
    pub services: Vec<String>,
    /// Never record these (default: rop/clock/ack, the lockstep protocol's own traffic).
    #[arg(long, value_delimiter = ',', default_value = "rop/clock/ack")]
    pub exclude: Vec<String>,
    /// Record but leave out of the SHA-256 (default: rop/health/, heartbeats carry pids).
    #[arg(long, value_delimiter = ',', default_value = "rop/health/")]
    pub hash_exclude: Vec<String>,
    /// Write the summary (counts, lost, sha256) as JSON to this file.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Chunk compression. Default: none in lockstep (`--slot`), where the recorder's CPU
    /// time is the run's wall time (zstd adds about a quarter to the flight demo's; the
    /// file is 2.6 times larger without it), zstd in real time.
    #[arg(long, value_enum)]
    pub compression: Option<Compression>,
    /// Message encoding: cdr (ROS 2 messages with ros2msg schemas, the exact bytes behind a
    /// 4-byte header; Foxglove plots every field) or json (JSON schema, fields and base64 of
    /// the bytes; about ten times the CPU).
    #[arg(long, value_enum, default_value_t = Encoding::Cdr)]
    pub encoding: Encoding,
    /// Lockstep: check every this many ticks (and on the first wake-up) whether the run's
    /// services changed, and if so look for new ones.
    #[arg(long, default_value_t = 100)]
    pub discover_every_ticks: u64,
    /// Lockstep: before the first listing, wait until the participants in slots 0..N have
    /// joined (they create their services first), so nothing is missed at the start.
    #[arg(long, default_value_t = 0)]
    pub await_slots: u32,
    /// Real time: look for new services this often, s.
    #[arg(long, default_value_t = 0.2, value_parser = rop_bus::clock::parse_period)]
    pub discover_every_s: f64,
    /// Real time: stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long, value_parser = rop_bus::clock::parse_seconds)]
    pub duration_s: Option<f64>,
    /// Node name of the recorder.
    #[arg(long, default_value = "record")]
    pub name: String,
    /// Give the core away (`sched_yield`) after this many samples drained or written, so
    /// the recorder never holds a core long while a process of the run waits for it (0:
    /// never).
    #[arg(long, default_value_t = YIELD_EVERY)]
    pub yield_every: usize,
}

/// Runs `rop record`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    let run = RunId::new(&args.run)?;
    let mut opts = RecorderOptions::new(args.out.clone());
    opts.compression = args.compression.unwrap_or(if args.slot.is_some() {
        Compression::None
    } else {
        Compression::Zstd
    });
    opts.encoding = args.encoding;
    opts.yield_every = args.yield_every;
    opts.services = args.services.clone();
    opts.exclude = args
        .exclude
        .iter()
        .filter(|s| !s.is_empty())
        .cloned()
        .collect();
    opts.hash_exclude = args
        .hash_exclude
        .iter()
        .filter(|s| !s.is_empty())
        .cloned()
        .collect();
    let mut rec = Recorder::new(&run, &args.name, opts)
        .with_context(|| format!("starting the recorder of run {run}"))?;
    if args.slot.is_none() {
        eprintln!(
            "rop record: recording run {run} into {}; services are picked up as they appear, \
             Ctrl-C stops and closes the file",
            args.out.display()
        );
    }
    let result = match args.slot {
        Some(slot) => rec.run_lockstep(
            slot,
            args.lag_ticks,
            args.discover_every_ticks,
            args.await_slots,
            &shutdown,
        ),
        None => rec.run_realtime(
            Duration::from_secs_f64(args.discover_every_s.max(0.01)),
            Duration::from_millis(50),
            args.duration_s.map(Duration::from_secs_f64),
            &shutdown,
        ),
    };
    let summary = match result {
        Ok(s) => s,
        Err(e) => {
            // Close the file with what was recorded, then report the failure.
            let _ = rec.finish();
            return Err(e).context("recording failed (the file was closed with what it had)");
        }
    };
    if let Some(path) = &args.summary {
        let mut v = serde_json::to_value(&summary)?;
        v["cpu"] = serde_json::to_value(rop_bus::cpu::this_process())?;
        std::fs::write(path, serde_json::to_vec_pretty(&v)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    eprintln!(
        "rop record: {} messages on {} channels into {}, lost {}, missed before subscribe {}, sha256 {}",
        summary.messages,
        summary.channels.len(),
        args.out.display(),
        summary.lost,
        summary.missed_before_subscribe,
        summary.sha256
    );
    Ok(())
}
