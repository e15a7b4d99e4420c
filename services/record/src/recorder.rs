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

use super::codec::{Codec, Encoding};
use super::file::{Compression, RecordingWriter, WriteError};
use super::live::{self, Drain, LiveError, Pending, ServiceInfo};
use super::watch::ServiceWatch;
use rop_bus::bus::{Bus, BusError, RunId};
use rop_bus::clock::Monotonic;
use rop_bus::lockstep::{self, Lagging, LockstepError, Seen};
use rop_bus::runtime::Shutdown;
pub use rop_bus::waiting::{attach, waitset};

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
    /// Give the core away (`sched_yield`) after this many samples drained or written (0:
    /// never); see [`YIELD_EVERY`].
    pub yield_every: usize,
}

/// Default of [`RecorderOptions::yield_every`]. The lockstep recorder wakes every few ticks
/// and then works for ~0.1 ms; a process of the run that the scheduler queued behind it on
/// its core waits for all of it (its own wait is a `sched_yield` poll, so it is never woken
/// to preempt), and while it waits the tick barrier holds everyone. Giving the core away
/// every 16 samples (~15 µs of work) bounds that wait. Flight demo, `rop bench record`, six
/// series of 9 to 21 rounds: ratio to no-record x1.28 / 1.21 / 1.38 / 1.38 / 1.23 / 1.27 with
/// it against x1.37 / 1.32 / 1.41 / 1.49 / 1.30 / 1.37 without (every 2, 4 or 8 samples: the yields
/// themselves cost more; 24 and 32: about the same as 16).
pub const YIELD_EVERY: usize = 16;

/// In real time, the recorder always listens to the events of services whose buffer holds
/// fewer samples than this; the others only while they are too fast to be drained on its
/// period (see `Recorder::run_realtime`).
pub const LISTEN_BELOW: usize = 16;

/// While the participants start, the recorder lists the services at most this often.
const EARLY_LISTING: Duration = Duration::from_millis(3);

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
            yield_every: YIELD_EVERY,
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
    /// Times the samples of finished ticks were written (one per wake-up in lockstep).
    pub commits: u64,
}

/// Why a discovered service is not recorded.
enum Refused {
    /// Subscribing failed: its creator may still be setting it up.
    Later(String),
    /// It can never be recorded (not a rop type, or the file is finished).
    Never(String),
}

struct Chan {
    name: &'static str,
    live: Box<dyn Drain>,
    qos: rop_contracts::names::Qos,
    last_seq: Vec<(u64, u64)>,
    stats: ChannelSummary,
}

/// The recorder; see the module docs.
pub struct Recorder {
    bus: Bus,
    opts: RecorderOptions,
    /// `None` once finished.
    writer: Option<RecordingWriter>,
    hasher: Sha256,
    sha256: Option<String>,
    flushed: Monotonic,
    commits: u64,
    chans: Vec<Chan>,
    known: BTreeSet<String>,
    skipped: BTreeMap<String, String>,
    late: BTreeSet<String>,
    pending: Pending,
    yielder: Yielder,
    order: Vec<u32>,
    watch: ServiceWatch,
    /// A listing found a service it could not subscribe to yet (see `discover_with`).
    unsettled: bool,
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
    /// Joins `run` as node `name` and creates the output file.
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
        let yielder = Yielder::new(opts.yield_every);
        let watch = ServiceWatch::of_run(bus.config());
        Ok(Self {
            bus,
            opts,
            writer: Some(writer),
            hasher: Sha256::new(),
            sha256: None,
            flushed: Monotonic::start(),
            commits: 0,
            chans: Vec::new(),
            known: BTreeSet::new(),
            skipped: BTreeMap::new(),
            late: BTreeSet::new(),
            pending: Pending::default(),
            yielder,
            order: Vec::new(),
            watch,
            unsettled: false,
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

    /// Whether the run's services changed since the last [`Self::discover`] (see
    /// [`ServiceWatch`]: one non-blocking inotify read; a full discovery reads every config
    /// and checks its nodes, about 10 ms). Errs on the side of "changed".
    pub fn services_changed(&mut self) -> bool {
        self.watch.changed()
    }

    /// Subscribes to every matching service that appeared since the last call; returns how
    /// many channels were added.
    pub fn discover(&mut self) -> Result<usize, RecordError> {
        self.discover_with(false)
    }

    /// [`Self::discover`]; with `retry`, a service that cannot be subscribed to yet (its
    /// creator may still be setting it up) is tried again at the next call instead of being
    /// listed as skipped.
    fn discover_with(&mut self, retry: bool) -> Result<usize, RecordError> {
        self.unsettled = false;
        // Mark first: a service created while listing shows as a change at the next check.
        self.watch.mark();
        self.discoveries += 1;
        let found = live::discover(self.bus.config())?;
        let mut added = 0;
        for info in found {
            if self.known.contains(&info.name) {
                continue;
            }
            if matches(&self.opts.exclude, &info.name)
                || (!self.opts.services.is_empty() && !matches(&self.opts.services, &info.name))
            {
                self.known.insert(info.name.clone());
                continue;
            }
            match self.add(&info) {
                Ok(()) => added += 1,
                // Not known yet: the next listing tries again.
                Err(Refused::Later(_)) if retry => {
                    self.unsettled = true;
                    continue;
                }
                Err(Refused::Later(reason) | Refused::Never(reason)) => {
                    tracing::warn!(service = %info.name, %reason, "not recorded");
                    self.skipped.insert(info.name.clone(), reason);
                }
            }
            self.known.insert(info.name.clone());
        }
        Ok(added)
    }

    fn add(&mut self, info: &ServiceInfo) -> Result<(), Refused> {
        if info.header_type
            != <rop_contracts::msg::Header as rop_contracts::msg::Message>::TYPE_NAME
        {
            return Err(Refused::Never(format!(
                "user header {:?} is not rop's",
                info.header_type
            )));
        }
        let Some(codec) = Codec::by_name(&info.type_name) else {
            return Err(Refused::Never(format!(
                "type {:?} is not a rop message type",
                info.type_name
            )));
        };
        let live =
            live::subscribe_passive(&self.bus, info).map_err(|e| Refused::Later(format!("{e}")))?;
        // In lockstep, a service that appears once the ticks run is found at a tick that
        // depends on scheduling, so what it had sent before is too: such a channel is
        // recorded but left out of the hash (and listed in the summary as `late`).
        let late = self.mode == "lockstep" && self.ticks > 0;
        let hashed = !late && !matches(&self.opts.hash_exclude, &info.name);
        if late {
            tracing::warn!(service = %info.name, tick = self.ticks, "service appeared during the run: recorded, not hashed");
            self.late.insert(info.name.clone());
        }
        let Some(writer) = self.writer.as_mut() else {
            return Err(Refused::Never("the recording is finished".into()));
        };
        let index = writer
            .add_channel(info, codec)
            .map_err(|e| Refused::Never(format!("{e}")))?;
        debug_assert_eq!(
            index,
            self.chans.len(),
            "file and recorder channel tables agree"
        );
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
            loop {
                let start = self.pending.len();
                let room = self.yielder.room();
                let got = c.live.drain(i, &mut self.pending, room)?;
                for e in &self.pending.entries()[start..] {
                    account(c, &e.header);
                }
                n += got;
                self.yielder.spent(got);
                if got < room {
                    break;
                }
            }
        }
        Ok(n)
    }

    /// Writes and hashes every pending sample published before tick `tick`, in canonical
    /// order (in lockstep the samples of a tick are all in shared memory once the next
    /// tick began, so whole ticks are written and the order is canonical over the file).
    pub fn commit_before(&mut self, tick: u64) -> Result<(), RecordError> {
        self.commit(|h| h.tick < tick)
    }

    /// Writes and hashes every pending sample.
    pub fn commit_all(&mut self) -> Result<(), RecordError> {
        self.commit(|_| true)
    }

    fn commit(
        &mut self,
        due: impl Fn(&rop_contracts::msg::Header) -> bool,
    ) -> Result<(), RecordError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let Some(writer) = self.writer.as_mut() else {
            return Err(RecordError::Wait("the recording is finished".into()));
        };
        let entries = self.pending.entries();
        self.order.clear();
        self.order
            .extend((0..entries.len() as u32).filter(|&i| due(&entries[i as usize].header)));
        if self.order.is_empty() {
            return Ok(());
        }
        let chans = &mut self.chans;
        self.order.sort_unstable_by(|&a, &b| {
            let (a, b) = (&entries[a as usize], &entries[b as usize]);
            (
                a.header.time_ns,
                chans[a.channel as usize].name,
                a.header.source,
                a.header.seq,
            )
                .cmp(&(
                    b.header.time_ns,
                    chans[b.channel as usize].name,
                    b.header.source,
                    b.header.seq,
                ))
        });
        for &i in &self.order {
            let e = &entries[i as usize];
            let payload = self.pending.payload(e);
            writer.write(e.channel as usize, &e.header, payload)?;
            let c = &mut chans[e.channel as usize];
            let st = &mut c.stats;
            st.messages += 1;
            st.first_time_ns.get_or_insert(e.header.time_ns);
            st.last_time_ns = Some(e.header.time_ns);
            if st.hashed {
                hash_sample(&mut self.hasher, c.name, &e.header, payload);
            }
            self.yielder.spent(1);
        }
        if self.order.len() == entries.len() {
            self.pending.clear();
        } else {
            self.pending.retain(|e| !due(&e.header));
        }
        self.commits += 1;
        if self.flushed.elapsed() >= self.opts.flush_every {
            writer.flush()?;
            self.flushed = Monotonic::start();
        }
        Ok(())
    }

    /// The summary: counts of what was committed so far; the hash once [`Self::finish`]ed.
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
            sha256: self.sha256.clone().unwrap_or_default(),
            hash_exclude: self.opts.hash_exclude.clone(),
            ticks: self.ticks,
            lag_ticks: self.lag_ticks,
            max_lag_ticks: self.max_lag,
            woken_by: self.woken_by.clone(),
            channels,
            skipped: self.skipped.clone(),
            late: self.late.iter().cloned().collect(),
            discoveries: self.discoveries,
            commits: self.commits,
        }
    }

    /// Drains and commits what is left, writes the `rop.summary` metadata and the MCAP
    /// summary, closes the file, and returns the summary. Once finished, it returns the
    /// same summary again.
    pub fn finish(&mut self) -> Result<Summary, RecordError> {
        if self.writer.is_none() {
            return Ok(self.summary());
        }
        self.poll()?;
        self.commit_all()?;
        self.sha256 = Some(hex(&self.hasher.clone().finalize()));
        let summary = self.summary();
        let Some(mut w) = self.writer.take() else {
            return Ok(summary);
        };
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
        Ok(summary)
    }

    /// Records as lagging lockstep participant `slot` until the stop tick or shutdown.
    ///
    /// The recorder is not on the run's per-tick path: it joins with lag bound `lag` (see
    /// [`rop_bus::lockstep::Lagging`]), so the master wakes it every `lag / 2` ticks and never
    /// runs more than `lag` ticks ahead of its last acknowledgement. On each wake-up it
    /// reads the clock first (the latest tick L that began), then drains every channel
    /// (every sample of the ticks before L is in shared memory by then), acknowledges L,
    /// and writes and hashes the samples of the ticks before L. So what it has
    /// not read is at most `lag + 1` ticks of samples: nothing is overwritten on a service
    /// whose buffer holds that many samples per publisher. Services with smaller buffers
    /// (sporadic ones: maps, segments, commands) are listed in the summary as `woken_by`:
    /// their publishers notify the recorder, which drains at once. A sample lost anyway is
    /// a sequence gap, counted in `lost` (summary and file); the recorder never drops one
    /// itself. Its subscribers have no event listeners, so publishers make no system call
    /// for it. New services are looked for whenever the run's files in the service directory
    /// changed since the last listing (checked on the first wake-up and then every
    /// `discover_every` ticks, with one non-blocking inotify read; a full listing costs ~10 ms).
    /// Everything runs on the calling thread: samples are copied into one reused arena
    /// (no allocation per sample), ordered, encoded, hashed and written in place; a slow
    /// disk makes the master wait for the recorder at the lag bound, nothing is dropped.
    /// (The writer thread this replaced was no faster side by side on the flight demo:
    /// x1.60 with it, x1.56 without, over 7 rounds, both zstd; it was one more thread
    /// competing for the run's cores, and a second copy of every sample.)
    ///
    /// With `await_slots` > 0 the recorder first waits (up to 30 s) until the participants
    /// in slots `0..await_slots` have sent `Join`, and joins only then: they create their
    /// services before they join, so nothing is missed at the start (`rop run` starts the
    /// recorder together with the others this way). While they start it already lists and
    /// subscribes to the services that appear (at most every 3 ms); once the
    /// last one joined it lists again only if the run's service files changed since
    /// ([`ServiceWatch`]), so the master does not wait for a listing (~10 ms) and a dozen
    /// subscriptions (~1 ms each) after everybody else is ready.
    pub fn run_lockstep(
        &mut self,
        slot: u32,
        lag: u64,
        discover_every: u64,
        await_slots: u32,
        shutdown: &Shutdown,
    ) -> Result<Summary, RecordError> {
        self.mode = "lockstep";
        // Ports first (their services count as changes, seen by the listings below).
        let wake = lockstep::wake_listener(&self.bus)?;
        let mut part = Lagging::prepare(&self.bus, slot, lag)?;
        self.await_joins(slot, await_slots, shutdown)?;
        // Everything the participants made is in place once they joined: list once more
        // only if something changed since the last listing made while they started.
        if self.unsettled || self.services_changed() {
            self.discover()?;
        }
        part.announce()?;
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
            let ws = waitset()?;
            let wake_guard = attach(&ws, &[&wake])?.remove(0);
            let guards = attach(&ws, &woken_by.iter().collect::<Vec<_>>())?;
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
                        if last_round != Some(round) && self.services_changed() {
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

    /// Waits until the participants in slots `0..slots` (but `own`) have sent `Join`,
    /// meanwhile subscribing to the services as they appear (listing at most every
    /// [`EARLY_LISTING`]), so that little is left to do once the last one joined.
    fn await_joins(
        &mut self,
        own: u32,
        slots: u32,
        shutdown: &Shutdown,
    ) -> Result<(), RecordError> {
        let want = lockstep::join_mask(own, slots);
        if want == 0 {
            return Ok(());
        }
        let mut acks = self.bus.subscriber(&rop_contracts::names::CLOCK_ACK)?;
        let mut listed: Option<Monotonic> = None;
        let joined = lockstep::await_joins(
            &mut acks,
            want,
            || shutdown.requested(),
            || -> Result<bool, RecordError> {
                let due = listed.as_ref().is_none_or(|t| t.elapsed() >= EARLY_LISTING);
                if due && (self.unsettled || self.services_changed()) {
                    self.discover_with(true)?;
                    listed = Some(Monotonic::start());
                    return Ok(true);
                }
                Ok(false)
            },
        )?;
        if joined {
            Ok(())
        } else {
            Err(LockstepError::Interrupted.into())
        }
    }

    /// Records in real time. A new service is listened to (its publishers notify the
    /// recorder, which drains at once) until its rate is known; from then on a service
    /// whose buffer holds at least [`LISTEN_BELOW`] samples and fills at most a quarter of it
    /// per `poll_every` is only drained every `poll_every`, so its publishers make no system
    /// call for the recorder and the recorder does not wake per sample; one that fills half
    /// its buffer between two polls is listened to again. The summary's `woken_by` names the
    /// services with short buffers and those found too fast for the period. Every
    /// `discover_every` it looks for new services (listing them only if the run's service
    /// files changed, see [`ServiceWatch`]).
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
        // Per channel: its event listener while the recorder listens to it. Rates come from
        // `stats.messages`: in real time every poll is committed at once.
        let mut listening: Vec<Option<Listener<ipc::Service>>> = Vec::new();
        let mut at_round: Vec<u64> = Vec::new();
        // Channels found too fast to be drained on the period only.
        let mut loud: BTreeSet<usize> = BTreeSet::new();
        while !over(shutdown) {
            // A listing costs ~10 ms of CPU: only when the run's service files changed.
            if self.services_changed() {
                self.discover()?;
            }
            // A new channel is listened to until its rate is known (nothing is lost however
            // fast it publishes); see `quiet_enough` for when the recorder stops listening.
            while listening.len() < self.chans.len() {
                let c = &self.chans[listening.len()];
                listening.push(Some(live::listener(&self.bus, c.name, c.qos)?));
                at_round.push(c.stats.messages);
            }
            let ws = waitset()?;
            let guards = attach(&ws, &listening.iter().flatten().collect::<Vec<_>>())?;
            let round = Monotonic::start();
            let mut hot: Vec<usize> = Vec::new();
            while round.elapsed() < discover_every && !over(shutdown) && hot.is_empty() {
                if !guards.is_empty() {
                    ws.wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Continue,
                        poll_every,
                    )
                    .map_err(|e| RecordError::Wait(format!("{e:?}")))?;
                    for l in listening.iter().flatten() {
                        l.try_wait(|_| {})
                            .map_err(|e| RecordError::Wait(format!("{e:?}")))?;
                    }
                } else {
                    rop_bus::clock::sleep(poll_every);
                }
                let before: Vec<u64> = self.chans.iter().map(|c| c.stats.messages).collect();
                self.poll()?;
                self.commit_all()?;
                // A channel not listened to that filled half its buffer between two polls
                // is listened to again at once.
                hot.extend(self.chans.iter().enumerate().filter_map(|(i, c)| {
                    let burst = (c.stats.messages - before[i]) * 2 >= c.qos.buffer as u64;
                    (listening[i].is_none() && burst).then_some(i)
                }));
            }
            drop(guards);
            for &i in &hot {
                let c = &self.chans[i];
                listening[i] = Some(live::listener(&self.bus, c.name, c.qos)?);
                loud.insert(i);
            }
            let secs = round.elapsed().as_secs_f64();
            for (i, c) in self.chans.iter().enumerate() {
                let n = c.stats.messages - at_round[i];
                at_round[i] = c.stats.messages;
                let quiet = quiet_enough(n, secs, poll_every, c.qos.buffer);
                if n > 0 && !quiet && c.qos.buffer >= LISTEN_BELOW {
                    loud.insert(i);
                }
                // A channel that has delivered nothing yet keeps its listener: its rate is
                // not known.
                if hot.is_empty() && listening[i].is_some() && c.stats.messages > 0 && quiet {
                    listening[i] = None;
                }
            }
        }
        self.woken_by = self
            .chans
            .iter()
            .enumerate()
            .filter(|(i, c)| c.qos.buffer < LISTEN_BELOW || loud.contains(i))
            .map(|(_, c)| c.name.to_owned())
            .collect();
        self.finish()
    }
}

/// Whether a channel that delivered `n` samples in `secs` may be drained on the recorder's
/// period instead of waking it: its buffer holds at least [`LISTEN_BELOW`] samples and a
/// period at that rate fills at most a quarter of it (four times the headroom, for a rate
/// that rises; a channel that fills half its buffer between two polls is listened to again).
fn quiet_enough(n: u64, secs: f64, period: Duration, buffer: usize) -> bool {
    if buffer < LISTEN_BELOW || secs <= 0.0 {
        return false;
    }
    let per_period = n as f64 / secs * period.as_secs_f64();
    per_period * 4.0 <= buffer as f64
}

/// Counts samples and gives the core away every `every` of them (see
/// [`RecorderOptions::yield_every`]).
#[derive(Debug)]
struct Yielder {
    every: usize,
    left: usize,
}

impl Yielder {
    fn new(every: usize) -> Self {
        Self { every, left: every }
    }

    /// Samples that may be handled before the next yield.
    fn room(&self) -> usize {
        if self.every == 0 {
            usize::MAX
        } else {
            self.left
        }
    }

    fn spent(&mut self, n: usize) {
        if self.every == 0 {
            return;
        }
        self.left = self.left.saturating_sub(n);
        if self.left == 0 {
            std::thread::yield_now();
            self.left = self.every;
        }
    }
}

fn account(c: &mut Chan, h: &rop_contracts::msg::Header) {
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
pub fn hash_sample(
    h: &mut Sha256,
    channel: &str,
    header: &rop_contracts::msg::Header,
    payload: &[u8],
) {
    h.update(channel.as_bytes());
    h.update([0u8]);
    h.update(bytemuck::bytes_of(header));
    h.update((payload.len() as u64).to_le_bytes());
    h.update(payload);
}

#[cfg(test)]
mod tests {
    use super::Yielder;

    #[test]
    fn the_yielder_counts_samples_down_to_the_next_yield() {
        let mut never = Yielder::new(0);
        assert_eq!(never.room(), usize::MAX);
        never.spent(1_000_000);
        assert_eq!(never.room(), usize::MAX);
        let mut p = Yielder::new(3);
        assert_eq!(p.room(), 3);
        p.spent(2);
        assert_eq!(p.room(), 1);
        p.spent(1);
        assert_eq!(p.room(), 3, "yielded, a new budget");
        p.spent(7);
        assert_eq!(p.room(), 3, "more than the budget: one yield, a new budget");
    }
}
