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
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use serde::Serialize;
use sha2::{Digest, Sha256};

use super::codec::{Codec, Encoding};
use super::file::{Compression, RecordingWriter, WriteError};
use super::live::{self, Drain, LiveError, RawSample, ServiceInfo};
use crate::bus::{Bus, BusError, RunId};
use crate::clock::Monotonic;
use crate::lockstep::{self, Lagging, LockstepError, Seen};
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
    /// Message encoding (CDR by default).
    pub encoding: Encoding,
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
            encoding: Encoding::Cdr,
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
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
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
    /// Lockstep: the lag bound, ticks (the master never ran further ahead of the recorder).
    pub lag_ticks: u64,
    /// Lockstep: the most ticks that began between two consecutive drains.
    pub max_lag_ticks: u64,
    /// Lockstep: channels whose buffer is shorter than `lag_ticks + 1`, whose publishers
    /// wake the recorder (the others are drained on the clock's wake-ups only).
    pub woken_by: Vec<String>,
    /// Per channel.
    pub channels: BTreeMap<String, ChannelSummary>,
    /// Services seen but not recorded, with the reason.
    pub skipped: BTreeMap<String, String>,
    /// Lockstep: services that appeared once the ticks ran (recorded, not hashed).
    pub late: Vec<String>,
    /// Full discoveries of the run's services (the first, and one per change seen).
    pub discoveries: u64,
    /// Batches handed to the writer thread.
    pub writer_jobs: u64,
    /// Times the writer thread was [`WRITER_QUEUE`] batches behind and the recorder waited.
    pub writer_stalls: u64,
    /// CPU time of the recorder's threads (not part of any comparison: wall-clock figures).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<CpuSummary>,
}

/// CPU time of the recorder's threads, s.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct CpuSummary {
    /// The thread that discovers, drains and acknowledges.
    pub recorder: Option<f64>,
    /// The thread that encodes, compresses, writes and hashes.
    pub writer: Option<f64>,
}

struct Chan {
    name: &'static str,
    live: Box<dyn Drain>,
    qos: crate::names::Qos,
    last_seq: Vec<(u64, u64)>,
    stats: ChannelSummary,
}

/// Work for the writer thread, in order.
enum Job {
    /// A new channel (its index is the number of channels sent before).
    Channel(ServiceInfo, Codec, bool),
    /// Samples to write and hash, in any order (the writer sorts them).
    Batch(Vec<RawSample>),
}

/// What the writer thread owns: the file, the hash, the per-channel write counts.
struct WriterSide {
    writer: RecordingWriter,
    names: Vec<&'static str>,
    hashed: Vec<bool>,
    written: Vec<(u64, Option<u64>, Option<u64>)>,
    hasher: Sha256,
    flushed: Monotonic,
    flush_every: Duration,
}

impl WriterSide {
    fn run(mut self, jobs: Receiver<Job>, back: SyncSender<Vec<RawSample>>) -> WriterDone {
        let mut error = None;
        for job in jobs {
            if error.is_some() {
                continue; // keep draining, so the recorder never blocks on a dead writer
            }
            let r = match job {
                Job::Channel(info, codec, hashed) => self.channel(&info, codec, hashed),
                Job::Batch(mut batch) => {
                    let r = self.batch(&mut batch);
                    batch.clear();
                    let _ = back.try_send(batch);
                    r
                }
            };
            if let Err(e) = r {
                error = Some(e);
            }
        }
        WriterDone {
            side: self,
            error: error.map(|e: WriteError| e.to_string()),
            cpu_s: thread_cpu_s(),
        }
    }

    fn channel(
        &mut self,
        info: &ServiceInfo,
        codec: Codec,
        hashed: bool,
    ) -> Result<(), WriteError> {
        self.writer.add_channel(info, codec)?;
        self.names.push(live::intern(&info.name));
        self.hashed.push(hashed);
        self.written.push((0, None, None));
        Ok(())
    }

    fn batch(&mut self, batch: &mut [RawSample]) -> Result<(), WriteError> {
        let names = &self.names;
        batch.sort_unstable_by(|a, b| {
            (
                a.header.time_ns,
                names[a.channel],
                a.header.source,
                a.header.seq,
            )
                .cmp(&(
                    b.header.time_ns,
                    names[b.channel],
                    b.header.source,
                    b.header.seq,
                ))
        });
        for s in batch.iter() {
            self.writer.write(s.channel, &s.header, &s.payload)?;
            let w = &mut self.written[s.channel];
            w.0 += 1;
            w.1.get_or_insert(s.header.time_ns);
            w.2 = Some(s.header.time_ns);
            if self.hashed[s.channel] {
                hash_sample(
                    &mut self.hasher,
                    self.names[s.channel],
                    &s.header,
                    &s.payload,
                );
            }
        }
        if self.flushed.elapsed() >= self.flush_every {
            self.writer.flush()?;
            self.flushed = Monotonic::start();
        }
        Ok(())
    }
}

struct WriterDone {
    side: WriterSide,
    error: Option<String>,
    cpu_s: Option<f64>,
}

/// CPU time of the calling thread, s (Linux `/proc/thread-self/schedstat`; `None` elsewhere).
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns as f64 * 1e-9)
}

/// The writer thread and its queue.
struct WriterThread {
    jobs: Option<SyncSender<Job>>,
    back: Receiver<Vec<RawSample>>,
    handle: Option<std::thread::JoinHandle<WriterDone>>,
    queued: u64,
    stalls: u64,
}

/// How many batches may wait for the writer thread before the recorder waits for it
/// (bounded memory: at most this many times [`BATCH`] samples are queued).
pub const WRITER_QUEUE: usize = 128;
/// Samples gathered before they are handed to the writer thread in one batch (so the writer
/// wakes once per a few hundred ticks, not every tick).
pub const BATCH: usize = 1024;

impl WriterThread {
    fn start(side: WriterSide) -> Result<Self, RecordError> {
        let (tx, rx) = std::sync::mpsc::sync_channel(WRITER_QUEUE);
        let (btx, brx) = std::sync::mpsc::sync_channel(64);
        let handle = std::thread::Builder::new()
            .name("record-writer".into())
            .spawn(move || side.run(rx, btx))
            .map_err(|e| RecordError::Wait(format!("cannot start the writer thread: {e}")))?;
        Ok(Self {
            jobs: Some(tx),
            back: brx,
            handle: Some(handle),
            queued: 0,
            stalls: 0,
        })
    }

    fn send(&mut self, job: Job) -> Result<(), RecordError> {
        let Some(tx) = &self.jobs else {
            return Err(RecordError::Wait("the writer thread is finished".into()));
        };
        self.queued += 1;
        match tx.try_send(job) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(job)) => {
                // The writer fell behind: wait for it (nothing is dropped), and say so.
                if self.stalls == 0 {
                    tracing::warn!(
                        queue = WRITER_QUEUE,
                        "the recording writer fell behind; the recorder waits for it"
                    );
                }
                self.stalls += 1;
                tx.send(job).map_err(|_| writer_gone())
            }
            Err(TrySendError::Disconnected(_)) => Err(writer_gone()),
        }
    }

    fn recycled(&self) -> Vec<RawSample> {
        self.back.try_recv().unwrap_or_default()
    }

    fn join(&mut self) -> Option<WriterDone> {
        self.jobs = None;
        self.handle.take().and_then(|h| h.join().ok())
    }
}

fn writer_gone() -> RecordError {
    RecordError::Wait("the writer thread died".into())
}

/// The recorder; see the module docs.
pub struct Recorder {
    bus: Bus,
    opts: RecorderOptions,
    writer: WriterThread,
    done: Option<WriterDone>,
    chans: Vec<Chan>,
    known: BTreeSet<String>,
    skipped: BTreeMap<String, String>,
    late: BTreeSet<String>,
    pending: Vec<RawSample>,
    outgoing: Vec<RawSample>,
    service_dir: PathBuf,
    dir_stamp: Option<(u64, u64)>,
    prefix: String,
    discoveries: u64,
    ticks: u64,
    mode: &'static str,
    lag_ticks: u64,
    max_lag: u64,
    listened: usize,
    woken_by: Vec<String>,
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
    /// Joins `run` as node `name`, creates the output file and starts the writer thread.
    pub fn new(run: &RunId, name: &str, opts: RecorderOptions) -> Result<Self, RecordError> {
        let bus = Bus::new(run, name)?;
        let mut writer = RecordingWriter::create(&opts.out, opts.compression, opts.encoding)?;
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
        let side = WriterSide {
            writer,
            names: Vec::new(),
            hashed: Vec::new(),
            written: Vec::new(),
            hasher: Sha256::new(),
            flushed: Monotonic::start(),
            flush_every: opts.flush_every,
        };
        let service_dir = PathBuf::from(bus.config().global.service_dir().to_string());
        Ok(Self {
            bus,
            opts,
            writer: WriterThread::start(side)?,
            done: None,
            chans: Vec::new(),
            known: BTreeSet::new(),
            skipped: BTreeMap::new(),
            late: BTreeSet::new(),
            pending: Vec::new(),
            outgoing: Vec::with_capacity(BATCH),
            service_dir,
            dir_stamp: None,
            prefix: run.prefix(),
            discoveries: 0,
            ticks: 0,
            mode: "realtime",
            lag_ticks: 0,
            max_lag: 0,
            listened: 0,
            woken_by: Vec::new(),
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

    /// Whether the run's services changed since the last [`Self::discover`]: one listing
    /// of the service directory, where iceoryx2 adds a static config file for every new
    /// service, looking only at this run's files (the directory is shared by every run on
    /// the machine, so its modification time changes whenever any other run or test
    /// creates a service; a full discovery reads every config and checks its nodes). Errs
    /// on the side of "changed".
    pub fn services_changed(&self) -> bool {
        self.dir_stamp.is_none() || self.dir_stamp != dir_stamp(&self.service_dir, &self.prefix)
    }

    /// Subscribes to every matching service that appeared since the last call; returns how
    /// many channels were added.
    pub fn discover(&mut self) -> Result<usize, RecordError> {
        // Stamp first: a service created while listing changes the stamp again.
        self.dir_stamp = dir_stamp(&self.service_dir, &self.prefix);
        self.discoveries += 1;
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
        let live = live::subscribe_passive(&self.bus, info).map_err(|e| format!("{e}"))?;
        // In lockstep, a service that appears once the ticks run is found at a tick that
        // depends on scheduling, so what it had sent before is too: such a channel is
        // recorded but left out of the hash (and listed in the summary as `late`).
        let late = self.mode == "lockstep" && self.ticks > 0;
        let hashed = !late && !matches(&self.opts.hash_exclude, &info.name);
        if late {
            tracing::warn!(service = %info.name, tick = self.ticks, "service appeared during the run: recorded, not hashed");
            self.late.insert(info.name.clone());
        }
        self.writer
            .send(Job::Channel(info.clone(), codec, hashed))
            .map_err(|e| format!("{e}"))?;
        self.chans.push(Chan {
            name: live.name(),
            live,
            qos: info.qos,
            last_seq: Vec::new(),
            stats: ChannelSummary {
                type_name: codec.type_name.to_owned(),
                hashed,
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

    /// Hands every pending sample published before tick `tick` to the writer thread, which
    /// writes and hashes them in canonical order.
    /// (Batches of whole ticks, at least [`BATCH`] samples, so the order stays canonical.)
    pub fn commit_before(&mut self, tick: u64) -> Result<(), RecordError> {
        let mut i = 0;
        while i < self.pending.len() {
            if self.pending[i].header.tick < tick {
                let s = self.pending.swap_remove(i);
                self.count(&s);
                self.outgoing.push(s);
            } else {
                i += 1;
            }
        }
        if self.outgoing.len() >= BATCH {
            self.send_batch()?;
        }
        Ok(())
    }

    /// Hands every pending sample to the writer thread.
    pub fn commit_all(&mut self) -> Result<(), RecordError> {
        let pending = std::mem::take(&mut self.pending);
        for s in &pending {
            self.count(s);
        }
        self.outgoing.extend(pending);
        self.send_batch()
    }

    fn count(&mut self, s: &RawSample) {
        let st = &mut self.chans[s.channel].stats;
        st.messages += 1;
        st.first_time_ns.get_or_insert(s.header.time_ns);
        st.last_time_ns = Some(s.header.time_ns);
    }

    fn send_batch(&mut self) -> Result<(), RecordError> {
        if self.outgoing.is_empty() {
            return Ok(());
        }
        let mut next = self.writer.recycled();
        next.reserve(BATCH);
        let batch = std::mem::replace(&mut self.outgoing, next);
        self.writer.send(Job::Batch(batch))
    }

    /// The summary: counts of what was committed so far; the hash once [`Self::finish`]ed
    /// (the writer thread holds it until then).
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
            sha256: self
                .done
                .as_ref()
                .map(|d| hex(&d.side.hasher.clone().finalize()))
                .unwrap_or_default(),
            hash_exclude: self.opts.hash_exclude.clone(),
            ticks: self.ticks,
            lag_ticks: self.lag_ticks,
            max_lag_ticks: self.max_lag,
            woken_by: self.woken_by.clone(),
            channels,
            skipped: self.skipped.clone(),
            late: self.late.iter().cloned().collect(),
            discoveries: self.discoveries,
            writer_jobs: self.writer.queued,
            writer_stalls: self.writer.stalls,
            cpu_s: Some(CpuSummary {
                recorder: thread_cpu_s(),
                writer: self.done.as_ref().and_then(|d| d.cpu_s),
            }),
        }
    }

    /// Drains and commits what is left, waits for the writer thread, writes the
    /// `rop.summary` metadata and the MCAP summary, closes the file, and returns the summary.
    pub fn finish(&mut self) -> Result<Summary, RecordError> {
        if self.done.is_none() {
            self.poll()?;
            self.commit_all()?;
            self.done = self.writer.join();
        }
        let Some(done) = self.done.as_mut() else {
            return Err(writer_gone());
        };
        if let Some(e) = &done.error {
            return Err(RecordError::Wait(format!(
                "writing the recording failed: {e}"
            )));
        }
        let summary = self.summary();
        let Some(done) = self.done.as_mut() else {
            return Err(writer_gone());
        };
        let w = &mut done.side.writer;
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
        if let Some(done) = self.done.take() {
            done.side.writer.finish()?;
        }
        self.done = None;
        Ok(summary)
    }

    /// Records as lagging lockstep participant `slot` until the stop tick or shutdown.
    ///
    /// The recorder is not on the run's per-tick path: it joins with lag bound `lag` (see
    /// [`crate::lockstep::Lagging`]), so the master wakes it every `lag / 2` ticks and never
    /// runs more than `lag` ticks ahead of its last acknowledgement. On each wake-up it
    /// reads the clock first (the latest tick L that began), then drains every channel
    /// (every sample of the ticks before L is in shared memory by then), acknowledges L,
    /// and hands the samples of the ticks before L to the writer thread. So what it has
    /// not read is at most `lag + 1` ticks of samples: nothing is overwritten on a service
    /// whose buffer holds that many samples per publisher. Services with smaller buffers
    /// (sporadic ones: maps, segments, commands) are listed in the summary as `woken_by`:
    /// their publishers notify the recorder, which drains at once. A sample lost anyway is
    /// a sequence gap, counted in `lost` (summary and file); the recorder never drops one
    /// itself. Its subscribers have no event listeners, so publishers make no system call
    /// for it. New services are looked for on the first wake-up and, afterwards, when the
    /// service directory changed (checked every `discover_every` ticks with one `stat`).
    /// Encoding, compressing, writing and hashing run on the writer thread (and if it falls
    /// [`WRITER_QUEUE`] batches behind, the recorder waits for it: `writer_stalls`, and the
    /// master then waits for the recorder: nothing is dropped).
    ///
    /// With `await_slots` > 0 the recorder first waits (up to 30 s) until the participants
    /// in slots `0..await_slots` have sent `Join`: they create their services before they
    /// join, so the first listing finds every service and nothing is missed at the start
    /// (`rop run` starts the recorder together with the others this way).
    pub fn run_lockstep(
        &mut self,
        slot: u32,
        lag: u64,
        discover_every: u64,
        await_slots: u32,
        shutdown: &Shutdown,
    ) -> Result<Summary, RecordError> {
        self.mode = "lockstep";
        self.await_joins(slot, await_slots, shutdown)?;
        self.discover()?;
        let wake = lockstep::wake_listener(&self.bus)?;
        let mut part = Lagging::join(&self.bus, slot, lag)?;
        self.lag_ticks = part.lag();
        let every = discover_every.max(1);
        let mut woken_by: Vec<Listener<ipc::Service>> = Vec::new();
        let mut last_round = None;
        'rebuild: loop {
            // Channels whose buffer does not hold `lag + 1` samples wake the recorder.
            for c in &self.chans[self.listened..] {
                if c.qos.buffer < part.lag() as usize + 1 {
                    woken_by.push(live::listener(&self.bus, c.name, c.qos)?);
                    self.woken_by.push(c.name.to_owned());
                }
            }
            self.listened = self.chans.len();
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(|e| RecordError::Wait(format!("{e:?}")))?;
            let wake_guard = ws
                .attach_notification(&wake)
                .map_err(|e| RecordError::Wait(format!("{e:?}")))?;
            let mut guards = Vec::with_capacity(woken_by.len());
            for l in &woken_by {
                guards.push(
                    ws.attach_notification(l)
                        .map_err(|e| RecordError::Wait(format!("{e:?}")))?,
                );
            }
            loop {
                let mut fired = Vec::new();
                ws.wait_and_process_once_with_timeout(
                    |id| {
                        fired.push(id);
                        CallbackProgression::Continue
                    },
                    part.idle_timeout(),
                )
                .map_err(|e| RecordError::Wait(format!("{e:?}")))?;
                let clear = |l: &Listener<ipc::Service>| {
                    l.try_wait(|_| {})
                        .map(|_| ())
                        .map_err(|e| RecordError::Wait(format!("{e:?}")))
                };
                if fired.iter().any(|id| id.has_event_from(&wake_guard)) {
                    clear(&wake)?;
                }
                for (l, g) in woken_by.iter().zip(&guards) {
                    if fired.iter().any(|id| id.has_event_from(g)) {
                        clear(l)?;
                    }
                }
                match part.look(shutdown)? {
                    Seen::Stop => break 'rebuild,
                    Seen::Nothing => {
                        self.poll()?;
                    }
                    Seen::Tick(t) => {
                        let k = t.tick;
                        let prev = self.ticks;
                        let round = k / every;
                        if last_round.is_none()
                            || (last_round != Some(round) && self.services_changed())
                        {
                            // Found now: late if the ticks already ran (tick 0 is not late).
                            self.ticks = k;
                            self.discover()?;
                        }
                        last_round = Some(round);
                        self.poll()?;
                        part.done(k)?;
                        self.max_lag = self.max_lag.max((k + 1).saturating_sub(prev));
                        self.ticks = k + 1;
                        self.commit_before(k)?;
                    }
                }
                if self.listened != self.chans.len() {
                    continue 'rebuild;
                }
            }
        }
        self.finish()
    }

    fn await_joins(&self, own: u32, slots: u32, shutdown: &Shutdown) -> Result<(), RecordError> {
        let want: u64 = (0..slots.min(64))
            .filter(|s| *s != own)
            .fold(0, |m, s| m | (1u64 << s));
        if want == 0 {
            return Ok(());
        }
        let mut acks = self.bus.subscriber(&crate::names::CLOCK_ACK)?;
        let mut seen = 0u64;
        let clock = Monotonic::start();
        while seen & want != want {
            while let Some(a) = acks.receive()? {
                let a = *a.payload();
                if a.kind == crate::msg::AckKind::Join as u32 && a.slot < 64 {
                    seen |= 1u64 << a.slot;
                }
            }
            if shutdown.requested() {
                return Err(LockstepError::Interrupted.into());
            }
            if clock.elapsed() > Duration::from_secs(30) {
                return Err(LockstepError::JoinTimeout {
                    missing: (0..64)
                        .filter(|s| want & !seen & (1u64 << s) != 0)
                        .collect(),
                    waited: clock.elapsed(),
                }
                .into());
            }
            acks.wait(Duration::from_millis(5))?;
        }
        Ok(())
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

/// The number of the run's files (names starting with `prefix`) in the service directory
/// and an order-independent hash of their names, if the directory can be read.
fn dir_stamp(dir: &Path, prefix: &str) -> Option<(u64, u64)> {
    let (mut n, mut sum) = (0u64, 0u64);
    for e in std::fs::read_dir(dir).ok()? {
        let name = e.ok()?.file_name();
        let b = name.as_encoded_bytes();
        if b.starts_with(prefix.as_bytes()) {
            n += 1;
            let mut h: u64 = 0xcbf2_9ce4_8422_2325;
            for &c in b {
                h = (h ^ u64::from(c)).wrapping_mul(0x0000_0100_0000_01b3);
            }
            sum = sum.wrapping_add(h);
        }
    }
    Some((n, sum))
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
