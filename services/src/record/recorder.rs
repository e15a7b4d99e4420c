//! The recorder core: discover, drain, order, hash, write.
//!
//! [`Recorder`] owns its bus node and the open MCAP file. The caller drives it (it spawns no
//! threads): [`Recorder::discover`] subscribes to services that appeared, [`Recorder::poll`]
//! copies every waiting sample out of shared memory, [`Recorder::commit_before`] writes the
//! samples of finished ticks in canonical order and hashes them, [`Recorder::finish`] closes
//! the file and returns the [`Summary`]. [`Recorder::run_lockstep`] and
//! [`Recorder::run_realtime`] are the two ready-made loops `rop record` uses.
//!
//! ## The hash
//! `sha256` is SHA-256 over every recorded sample of the hashed channels, in canonical order
//! (time_ns, channel name, source, seq), each as: channel name bytes, one zero byte, the
//! 32-byte header (`seq`, `tick`, `time_ns`, `source`, little endian), the payload length
//! as u64 little endian, the payload bytes. In lockstep the samples of tick k are final when
//! tick k+1 begins, so the order is canonical over the whole file and two runs of one
//! scenario give one hash. Channels matching `hash_exclude` (by default `rop/health/`,
//! whose heartbeats carry process ids) are recorded but not hashed.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use serde::Serialize;
use sha2::{Digest, Sha256};

use super::codec::Codec;
use super::file::{Compression, RecordingWriter, WriteError};
use super::live::{self, LiveChannel, LiveError, RawSample, ServiceInfo};
use crate::bus::{Bus, BusError, RunId};
use crate::clock::Monotonic;
use crate::lockstep::{LockstepError, Participant, WaitMode};
use crate::runtime::Shutdown;

/// Errors of the recorder.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Bus failure.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// Discovery or port failure.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// Writing the file failed.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// Lockstep protocol failure.
    #[error(transparent)]
    Lockstep(#[from] LockstepError),
    /// The WaitSet failed.
    #[error("waiting for samples failed: {0}")]
    Wait(String),
}

/// What to record and how.
#[derive(Clone, Debug)]
pub struct RecorderOptions {
    /// Output MCAP file.
    pub out: PathBuf,
    /// Chunk compression.
    pub compression: Compression,
    /// Record only these services (exact names, or prefixes ending in `/`); empty: all.
    pub services: Vec<String>,
    /// Never record these (exact names or `/`-ended prefixes). Default: `rop/clock/ack`,
    /// the lockstep protocol's own acknowledgements.
    pub exclude: Vec<String>,
    /// Record but do not hash these. Default: `rop/health/`.
    pub hash_exclude: Vec<String>,
    /// Flush a chunk to the file at least this often (wall time), so a crash loses little.
    pub flush_every: Duration,
}

impl RecorderOptions {
    /// Defaults for recording into `out`.
    pub fn new(out: PathBuf) -> Self {
        Self {
            out,
            compression: Compression::Zstd,
            services: Vec::new(),
            exclude: vec!["rop/clock/ack".into()],
            hash_exclude: vec!["rop/health/".into()],
            flush_every: Duration::from_secs(1),
        }
    }
}

/// Whether `name` matches a pattern list (exact names or `/`-ended prefixes).
pub fn matches(patterns: &[String], name: &str) -> bool {
    patterns
        .iter()
        .any(|p| p == name || (p.ends_with('/') && name.starts_with(p.as_str())))
}

/// Per-channel figures of a recording.
#[derive(Clone, Debug, Default, Serialize, PartialEq, Eq)]
pub struct ChannelSummary {
    /// Message type.
    #[serde(rename = "type")]
    pub type_name: String,
    /// Samples recorded.
    pub messages: u64,
    /// Samples lost to sequence gaps while subscribed (the recorder fell behind, or a
    /// publisher overwrote a full queue).
    pub lost: u64,
    /// Samples a publisher had sent before the recorder subscribed (sequence of the first
    /// sample seen minus one, per source).
    pub missed_before_subscribe: u64,
    /// Whether it is part of the hash.
    pub hashed: bool,
    /// First and last `time_ns`.
    pub first_time_ns: Option<u64>,
    /// Last `time_ns`.
    pub last_time_ns: Option<u64>,
}

/// The summary of a recording (`--summary FILE`, and the `rop.summary` metadata record).
#[derive(Clone, Debug, Default, Serialize, PartialEq, Eq)]
pub struct Summary {
    /// Output file.
    pub file: String,
    /// Run id.
    pub run: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// Samples recorded.
    pub messages: u64,
    /// Samples lost (sum over channels).
    pub lost: u64,
    /// Samples missed before subscribing (sum over channels).
    pub missed_before_subscribe: u64,
    /// SHA-256 of the recorded sequence (see the module docs), hex.
    pub sha256: String,
    /// Channel patterns left out of the hash.
    pub hash_exclude: Vec<String>,
    /// Lockstep ticks recorded (0 in real time).
    pub ticks: u64,
    /// Per channel.
    pub channels: BTreeMap<String, ChannelSummary>,
    /// Services seen but not recorded, with the reason.
    pub skipped: BTreeMap<String, String>,
}

struct Chan {
    name: &'static str,
    live: Box<dyn LiveChannel>,
    out: usize,
    hashed: bool,
    qos: crate::names::Qos,
    last_seq: Vec<(u64, u64)>,
    stats: ChannelSummary,
}

/// The recorder; see the module docs.
pub struct Recorder {
    bus: Bus,
    opts: RecorderOptions,
    writer: Option<RecordingWriter>,
    chans: Vec<Chan>,
    known: BTreeSet<String>,
    skipped: BTreeMap<String, String>,
    pending: Vec<RawSample>,
    batch: Vec<RawSample>,
    hasher: Sha256,
    flushed: Monotonic,
    ticks: u64,
    mode: &'static str,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("bus", &self.bus)
            .field("channels", &self.chans.len())
            .finish()
    }
}

impl Recorder {
    /// Joins `run` as node `name` and creates the output file.
    pub fn new(run: &RunId, name: &str, opts: RecorderOptions) -> Result<Self, RecordError> {
        let bus = Bus::new(run, name)?;
        let mut writer = RecordingWriter::create(&opts.out, opts.compression)?;
        writer.metadata(
            "rop.recording",
            [
                ("run".to_owned(), run.as_str().to_owned()),
                ("recorder".to_owned(), name.to_owned()),
                ("hash_exclude".to_owned(), opts.hash_exclude.join(",")),
                ("exclude".to_owned(), opts.exclude.join(",")),
            ]
            .into_iter()
            .collect(),
        )?;
        Ok(Self {
            bus,
            opts,
            writer: Some(writer),
            chans: Vec::new(),
            known: BTreeSet::new(),
            skipped: BTreeMap::new(),
            pending: Vec::new(),
            batch: Vec::new(),
            hasher: Sha256::new(),
            flushed: Monotonic::start(),
            ticks: 0,
            mode: "realtime",
        })
    }

    /// The recorder's bus node.
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Names of the channels being recorded.
    pub fn channels(&self) -> Vec<&'static str> {
        self.chans.iter().map(|c| c.name).collect()
    }

    /// Subscribes to every matching service that appeared since the last call; returns how
    /// many channels were added.
    pub fn discover(&mut self) -> Result<usize, RecordError> {
        let found = live::discover(self.bus.config())?;
        let mut added = 0;
        for info in found {
            if self.known.contains(&info.name) {
                continue;
            }
            self.known.insert(info.name.clone());
            if matches(&self.opts.exclude, &info.name)
                || (!self.opts.services.is_empty() && !matches(&self.opts.services, &info.name))
            {
                continue;
            }
            if let Err(reason) = self.add(&info) {
                tracing::warn!(service = %info.name, %reason, "not recorded");
                self.skipped.insert(info.name.clone(), reason);
            } else {
                added += 1;
            }
        }
        Ok(added)
    }

    fn add(&mut self, info: &ServiceInfo) -> Result<(), String> {
        if info.header_type != <crate::msg::Header as crate::msg::Message>::TYPE_NAME {
            return Err(format!("user header {:?} is not rop's", info.header_type));
        }
        let Some(codec) = Codec::by_name(&info.type_name) else {
            return Err(format!(
                "type {:?} is not a rop message type",
                info.type_name
            ));
        };
        let live = live::subscribe(&self.bus, info).map_err(|e| format!("{e}"))?;
        let Some(writer) = self.writer.as_mut() else {
            return Err("recording finished".into());
        };
        let out = writer
            .add_channel(info, codec)
            .map_err(|e| format!("{e}"))?;
        self.chans.push(Chan {
            name: live.name(),
            live,
            out,
            hashed: !matches(&self.opts.hash_exclude, &info.name),
            qos: info.qos,
            last_seq: Vec::new(),
            stats: ChannelSummary {
                type_name: codec.type_name.to_owned(),
                hashed: !matches(&self.opts.hash_exclude, &info.name),
                ..Default::default()
            },
        });
        Ok(())
    }

    /// Copies every waiting sample of every channel out of shared memory; returns how many.
    pub fn poll(&mut self) -> Result<usize, RecordError> {
        let mut n = 0;
        for (i, c) in self.chans.iter_mut().enumerate() {
            let start = self.pending.len();
            n += c.live.drain(i, &mut self.pending)?;
            for s in &self.pending[start..] {
                account(c, &s.header);
            }
        }
        Ok(n)
    }

    /// Writes and hashes every pending sample published before tick `tick`, in canonical order.
    pub fn commit_before(&mut self, tick: u64) -> Result<(), RecordError> {
        let mut i = 0;
        while i < self.pending.len() {
            if self.pending[i].header.tick < tick {
                self.batch.push(self.pending.swap_remove(i));
            } else {
                i += 1;
            }
        }
        self.write_batch()
    }

    /// Writes and hashes every pending sample.
    pub fn commit_all(&mut self) -> Result<(), RecordError> {
        self.batch.append(&mut self.pending);
        self.write_batch()
    }

    fn write_batch(&mut self) -> Result<(), RecordError> {
        let chans = &self.chans;
        self.batch.sort_by(|a, b| {
            (
                a.header.time_ns,
                chans[a.channel].name,
                a.header.source,
                a.header.seq,
            )
                .cmp(&(
                    b.header.time_ns,
                    chans[b.channel].name,
                    b.header.source,
                    b.header.seq,
                ))
        });
        let Some(writer) = self.writer.as_mut() else {
            self.batch.clear();
            return Ok(());
        };
        for s in self.batch.drain(..) {
            let c = &mut self.chans[s.channel];
            writer.write(c.out, &s.header, &s.payload)?;
            c.stats.messages += 1;
            c.stats.first_time_ns.get_or_insert(s.header.time_ns);
            c.stats.last_time_ns = Some(s.header.time_ns);
            if c.hashed {
                hash_sample(&mut self.hasher, c.name, &s.header, &s.payload);
            }
        }
        if self.flushed.elapsed() >= self.opts.flush_every {
            writer.flush()?;
            self.flushed = Monotonic::start();
        }
        Ok(())
    }

    /// The summary so far (the hash of what was committed so far).
    pub fn summary(&self) -> Summary {
        let channels: BTreeMap<String, ChannelSummary> = self
            .chans
            .iter()
            .map(|c| (c.name.to_owned(), c.stats.clone()))
            .collect();
        Summary {
            file: self.opts.out.display().to_string(),
            run: self.bus.run().as_str().to_owned(),
            mode: self.mode.to_owned(),
            messages: channels.values().map(|c| c.messages).sum(),
            lost: channels.values().map(|c| c.lost).sum(),
            missed_before_subscribe: channels.values().map(|c| c.missed_before_subscribe).sum(),
            sha256: hex(&self.hasher.clone().finalize()),
            hash_exclude: self.opts.hash_exclude.clone(),
            ticks: self.ticks,
            channels,
            skipped: self.skipped.clone(),
        }
    }

    /// Drains and commits what is left, writes the `rop.summary` metadata and the MCAP
    /// summary, closes the file, and returns the summary.
    pub fn finish(&mut self) -> Result<Summary, RecordError> {
        self.poll()?;
        self.commit_all()?;
        let summary = self.summary();
        if let Some(mut w) = self.writer.take() {
            let json = serde_json::to_string(&summary).unwrap_or_default();
            w.metadata(
                "rop.summary",
                [
                    ("messages".to_owned(), summary.messages.to_string()),
                    ("lost".to_owned(), summary.lost.to_string()),
                    (
                        "missed_before_subscribe".to_owned(),
                        summary.missed_before_subscribe.to_string(),
                    ),
                    ("sha256".to_owned(), summary.sha256.clone()),
                    ("json".to_owned(), json),
                ]
                .into_iter()
                .collect(),
            )?;
            w.finish()?;
        }
        Ok(summary)
    }

    /// Records as lockstep participant `slot` until the stop tick or shutdown.
    ///
    /// Each tick: discover (on the first ticks, then every `discover_every` ticks), drain
    /// every channel, acknowledge, then write the samples of the ticks before. Draining
    /// before the acknowledgement means no publisher can run ahead of the recorder, so no
    /// sample is lost however slowly the file is written; writing after it lets the
    /// encoding overlap the other processes' next tick.
    pub fn run_lockstep(
        &mut self,
        slot: u32,
        mode: WaitMode,
        discover_every: u64,
        shutdown: &Shutdown,
    ) -> Result<Summary, RecordError> {
        self.mode = "lockstep";
        self.discover()?;
        let mut part = Participant::join_with(&self.bus, slot, mode)?;
        let every = discover_every.max(1);
        while let Some(t) = part.next_tick(shutdown)? {
            if t.tick < 3 || t.tick % every == 0 {
                self.discover()?;
            }
            self.poll()?;
            part.done()?;
            self.ticks = t.tick + 1;
            self.commit_before(t.tick)?;
        }
        self.finish()
    }

    /// Records in real time: sleeps on the services' events (a `WaitSet`), drains on every
    /// wake-up (and at least every `poll_every`, for publishers that do not notify), and
    /// re-discovers every `discover_every`. Ends on shutdown or after `duration`.
    pub fn run_realtime(
        &mut self,
        discover_every: Duration,
        poll_every: Duration,
        duration: Option<Duration>,
        shutdown: &Shutdown,
    ) -> Result<Summary, RecordError> {
        self.mode = "realtime";
        let clock = Monotonic::start();
        let over = |shutdown: &Shutdown| {
            shutdown.requested() || duration.is_some_and(|d| clock.elapsed() >= d)
        };
        let mut listeners: Vec<Listener<ipc::Service>> = Vec::new();
        while !over(shutdown) {
            if self.discover()? > 0 || listeners.len() != self.chans.len() {
                for c in &self.chans[listeners.len()..] {
                    listeners.push(live::listener(&self.bus, c.name, c.qos)?);
                }
            }
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(|e| RecordError::Wait(format!("{e:?}")))?;
            let mut guards = Vec::with_capacity(listeners.len());
            for l in &listeners {
                guards.push(
                    ws.attach_notification(l)
                        .map_err(|e| RecordError::Wait(format!("{e:?}")))?,
                );
            }
            let round = Monotonic::start();
            while round.elapsed() < discover_every && !over(shutdown) {
                if !guards.is_empty() {
                    ws.wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Continue,
                        poll_every,
                    )
                    .map_err(|e| RecordError::Wait(format!("{e:?}")))?;
                    for l in &listeners {
                        l.try_wait(|_| {})
                            .map_err(|e| RecordError::Wait(format!("{e:?}")))?;
                    }
                } else {
                    crate::clock::sleep(poll_every);
                }
                self.poll()?;
                self.commit_all()?;
            }
        }
        self.finish()
    }
}

fn account(c: &mut Chan, h: &crate::msg::Header) {
    let last = match c.last_seq.iter_mut().find(|(s, _)| *s == h.source) {
        Some((_, last)) => last,
        None => {
            c.last_seq.push((h.source, 0));
            let i = c.last_seq.len() - 1;
            &mut c.last_seq[i].1
        }
    };
    if *last == 0 {
        c.stats.missed_before_subscribe += h.seq.saturating_sub(1);
    } else if h.seq > *last + 1 {
        c.stats.lost += h.seq - *last - 1;
    } else if h.seq <= *last {
        // The publisher restarted (its sequence began again): a new stream.
        c.stats.missed_before_subscribe += h.seq.saturating_sub(1);
    }
    *last = h.seq;
}

/// Lower-case hex of bytes.
pub fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Feeds one sample into a recording hash, exactly as the recorder does.
pub fn hash_sample(h: &mut Sha256, channel: &str, header: &crate::msg::Header, payload: &[u8]) {
    h.update(channel.as_bytes());
    h.update([0u8]);
    h.update(bytemuck::bytes_of(header));
    h.update((payload.len() as u64).to_le_bytes());
    h.update(payload);
}
