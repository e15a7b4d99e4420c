//! Reassembly: the [`Assembler`] collects the fragments of each sample and hands back the
//! sample once all have arrived.
//!
//! Samples are keyed by (service, header.source, header.seq). Fragments may arrive in any
//! order and duplicated. The placement rule: the fragments of one sample carry distinct
//! indices, tile `[0, carried_len)` without overlap, and lie in index order (a fragment with
//! a higher index lies after one with a lower index). Together with what [`decode`] checks
//! of each fragment alone (fragment 0 starts at 0, the last ends at `carried_len`) that is
//! exactly the encoder's cut; the chunk size itself is not carried, so the rule does not
//! depend on it.
//!
//! A fragment that breaks the rule, or disagrees with earlier fragments of its sample on
//! type name, QoS, header, payload_len, carried_len or count, is a
//! [`WireError::Mismatch`] and drops the partial sample, so a corrupted sender cannot poison
//! it. A repeated fragment (same index, same placement, same bytes) is ignored.
//!
//! The assembler also remembers recently completed samples (the last `4 × max_partial`, at
//! least 64, for `timeout_ns`): a late duplicate of their fragments is ignored instead of
//! delivering the sample twice (or starting a partial that could never complete). A fragment
//! with the same key but a different header (a publisher restarted, counting from 1 again)
//! is a new sample.
//!
//! [`decode`]: crate::decode

use std::collections::{BTreeMap, HashMap, VecDeque};

use crate::wire::{Frame, SampleHeader, WireError, WireQos, validate};

/// Limits of an Assembler.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Incomplete samples held at most; when a new one would exceed it, the oldest (by
    /// first-fragment arrival) is dropped and counted. With 0, every sample of more than one
    /// fragment is dropped at its first fragment.
    pub max_partial: usize,
    /// An incomplete sample older than this (ns since its first fragment) is dropped by
    /// `expire` and counted.
    pub timeout_ns: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_partial: 64,
            timeout_ns: 1_000_000_000,
        }
    }
}

/// A completed sample: payload of full length (payload_len), zero-filled past carried_len.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Assembled {
    /// Service name.
    pub service: String,
    /// Type name.
    pub type_name: String,
    /// The service's QoS on the sending side.
    pub qos: WireQos,
    /// The sample's header.
    pub header: SampleHeader,
    /// The payload, full length.
    pub payload: Vec<u8>,
}

/// Which sample a fragment belongs to.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct Key {
    service: String,
    source: u64,
    seq: u64,
}

impl Key {
    fn of(f: &Frame<'_>) -> Self {
        Self {
            service: f.service.to_owned(),
            source: f.header.source,
            seq: f.header.seq,
        }
    }
}

/// An incomplete sample.
struct Partial {
    type_name: String,
    qos: WireQos,
    header: SampleHeader,
    payload_len: u32,
    carried_len: u32,
    count: u16,
    /// When its first fragment arrived, ns.
    first_ns: u64,
    /// Arrival rank of its first fragment among all partials (for eviction).
    order: u64,
    /// The carried bytes, `carried_len` long.
    buf: Vec<u8>,
    /// Fragments placed, by offset: (end, index).
    placed: BTreeMap<u32, (u32, u16)>,
    /// Indices placed, one bit each.
    seen: Vec<u64>,
    /// Bytes placed.
    bytes: u64,
}

/// What became of a fragment pushed into a partial.
enum Placed {
    New,
    Duplicate,
}

impl Partial {
    fn new(f: &Frame<'_>, now_ns: u64, order: u64) -> Self {
        Self {
            type_name: f.type_name.to_owned(),
            qos: f.qos,
            header: f.header,
            payload_len: f.payload_len,
            carried_len: f.carried_len,
            count: f.count,
            first_ns: now_ns,
            order,
            buf: vec![0; f.carried_len as usize],
            placed: BTreeMap::new(),
            seen: vec![0; usize::from(f.count).div_ceil(64)],
            bytes: 0,
        }
    }

    /// Checks the fragment against the sample and places it; `Err` names the field.
    fn accept(&mut self, f: &Frame<'_>) -> Result<Placed, &'static str> {
        self.agrees(f)?;
        self.place(f)
    }

    fn agrees(&self, f: &Frame<'_>) -> Result<(), &'static str> {
        let checks = [
            (self.type_name == f.type_name, "type_name"),
            (self.qos == f.qos, "qos"),
            (self.header == f.header, "header"),
            (self.payload_len == f.payload_len, "payload_len"),
            (self.carried_len == f.carried_len, "carried_len"),
            (self.count == f.count, "count"),
        ];
        match checks.into_iter().find(|(ok, _)| !ok) {
            Some((_, field)) => Err(field),
            None => Ok(()),
        }
    }

    fn place(&mut self, f: &Frame<'_>) -> Result<Placed, &'static str> {
        let start = f.offset;
        let end = u32::try_from(u64::from(start) + f.data.len() as u64).map_err(|_| "offset")?;
        let (word, bit) = (usize::from(f.index) / 64, 1u64 << (f.index % 64));
        let seen = self.seen.get(word).ok_or("index")? & bit != 0;
        if seen {
            return self.duplicate(f, start, end);
        }
        if let Some((_, &(prev_end, prev_index))) = self.placed.range(..=start).next_back() {
            if prev_end > start {
                return Err("offset");
            }
            if prev_index > f.index {
                return Err("index");
            }
        }
        if let Some((&next_start, &(_, next_index))) = self.placed.range(start..).next() {
            if next_start < end {
                return Err("offset");
            }
            if next_index < f.index {
                return Err("index");
            }
        }
        let dest = self
            .buf
            .get_mut(start as usize..end as usize)
            .ok_or("offset")?;
        dest.copy_from_slice(f.data);
        self.placed.insert(start, (end, f.index));
        if let Some(w) = self.seen.get_mut(word) {
            *w |= bit;
        }
        self.bytes += f.data.len() as u64;
        Ok(Placed::New)
    }

    /// A fragment whose index was placed already: fine if it is the same fragment.
    fn duplicate(&self, f: &Frame<'_>, start: u32, end: u32) -> Result<Placed, &'static str> {
        match self.placed.get(&start) {
            Some(&(e, i)) if e == end && i == f.index => {
                let same = self.buf.get(start as usize..end as usize) == Some(f.data);
                if same {
                    Ok(Placed::Duplicate)
                } else {
                    Err("data")
                }
            }
            _ => Err("index"),
        }
    }

    /// All fragments placed? `Err` if all indices arrived but they leave a gap.
    fn complete(&self) -> Result<bool, &'static str> {
        let indices: u32 = self.seen.iter().map(|w| w.count_ones()).sum();
        if indices < u32::from(self.count) {
            return Ok(false);
        }
        if self.bytes == u64::from(self.carried_len) {
            Ok(true)
        } else {
            Err("offset")
        }
    }

    fn finish(self, service: String) -> Assembled {
        let mut payload = self.buf;
        payload.resize(self.payload_len as usize, 0);
        Assembled {
            service,
            type_name: self.type_name,
            qos: self.qos,
            header: self.header,
            payload,
        }
    }
}

/// Reassembles fragments; samples are keyed by (service, header.source, header.seq).
///
/// Fragments may arrive in any order and duplicated (a duplicate fragment of an incomplete
/// sample is ignored). A single-fragment sample completes at once. See the module docs for
/// the placement rule and what counts as a mismatch.
pub struct Assembler {
    limits: Limits,
    partials: HashMap<Key, Partial>,
    next_order: u64,
    /// Recently completed samples: header and completion time, with a stamp matching the
    /// entry of `recent_order` that may forget it.
    recent: HashMap<Key, (SampleHeader, u64, u64)>,
    recent_order: VecDeque<(Key, u64)>,
    dropped: u64,
    duplicates: u64,
}

impl Assembler {
    /// An empty assembler.
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            partials: HashMap::new(),
            next_order: 0,
            recent: HashMap::new(),
            recent_order: VecDeque::new(),
            dropped: 0,
            duplicates: 0,
        }
    }

    /// Takes one fragment; returns the sample when this fragment completes it.
    ///
    /// Errors: [`WireError::Invalid`] if the frame breaks what [`decode`](crate::decode)
    /// checks (only possible for frames built by hand; nothing is changed then);
    /// [`WireError::Mismatch`] if it disagrees with earlier fragments of the same key (see
    /// the module docs); the partial sample is dropped and counted then.
    pub fn push(&mut self, f: &Frame<'_>, now_ns: u64) -> Result<Option<Assembled>, WireError> {
        validate(f)?;
        let key = Key::of(f);
        if self.recently_completed(&key, f, now_ns) {
            self.duplicates += 1;
            return Ok(None);
        }
        let Some(partial) = self.partials.get_mut(&key) else {
            return self.start(key, f, now_ns);
        };
        let outcome = partial.accept(f).and_then(|placed| match placed {
            Placed::Duplicate => Ok(None),
            Placed::New => partial.complete().map(Some),
        });
        match outcome {
            Ok(None) => {
                self.duplicates += 1;
                Ok(None)
            }
            Ok(Some(false)) => Ok(None),
            Ok(Some(true)) => Ok(self
                .partials
                .remove(&key)
                .map(|p| self.finish(key, p, now_ns))),
            Err(field) => {
                self.partials.remove(&key);
                self.dropped += 1;
                Err(WireError::Mismatch { field })
            }
        }
    }

    /// The first fragment of a sample.
    fn start(
        &mut self,
        key: Key,
        f: &Frame<'_>,
        now_ns: u64,
    ) -> Result<Option<Assembled>, WireError> {
        let mut p = Partial::new(f, now_ns, self.next_order);
        self.next_order += 1;
        let complete = p.accept(f).and_then(|_| p.complete());
        match complete {
            Ok(true) => Ok(Some(self.finish(key, p, now_ns))),
            Ok(false) => {
                self.make_room();
                if self.partials.len() < self.limits.max_partial {
                    self.partials.insert(key, p);
                } else {
                    self.dropped += 1;
                }
                Ok(None)
            }
            Err(field) => {
                self.dropped += 1;
                Err(WireError::Mismatch { field })
            }
        }
    }

    /// Drops the oldest partials until one more fits.
    fn make_room(&mut self) {
        while self.partials.len() >= self.limits.max_partial.max(1) {
            let oldest = self
                .partials
                .iter()
                .min_by_key(|(_, p)| p.order)
                .map(|(k, _)| k.clone());
            let Some(oldest) = oldest else { return };
            self.partials.remove(&oldest);
            self.dropped += 1;
        }
    }

    fn finish(&mut self, key: Key, p: Partial, now_ns: u64) -> Assembled {
        self.remember(&key, p.header, now_ns);
        p.finish(key.service)
    }

    fn recent_capacity(&self) -> usize {
        self.limits.max_partial.saturating_mul(4).max(64)
    }

    fn remember(&mut self, key: &Key, header: SampleHeader, now_ns: u64) {
        let stamp = self.next_order;
        self.next_order += 1;
        self.recent.insert(key.clone(), (header, now_ns, stamp));
        self.recent_order.push_back((key.clone(), stamp));
        while self.recent_order.len() > self.recent_capacity() {
            self.forget_oldest();
        }
    }

    fn forget_oldest(&mut self) {
        if let Some((key, stamp)) = self.recent_order.pop_front()
            && self.recent.get(&key).is_some_and(|&(_, _, s)| s == stamp)
        {
            self.recent.remove(&key);
        }
    }

    fn recently_completed(&self, key: &Key, f: &Frame<'_>, now_ns: u64) -> bool {
        self.recent.get(key).is_some_and(|&(header, at, _)| {
            header == f.header && now_ns.saturating_sub(at) <= self.limits.timeout_ns
        })
    }

    /// Drops incomplete samples older than the timeout; returns how many were dropped now.
    pub fn expire(&mut self, now_ns: u64) -> usize {
        let timeout = self.limits.timeout_ns;
        let before = self.partials.len();
        self.partials
            .retain(|_, p| now_ns.saturating_sub(p.first_ns) <= timeout);
        let n = before - self.partials.len();
        self.dropped += n as u64;
        while let Some((key, _)) = self.recent_order.front() {
            let old = self
                .recent
                .get(key)
                .is_none_or(|&(_, at, _)| now_ns.saturating_sub(at) > timeout);
            if !old {
                break;
            }
            self.forget_oldest();
        }
        n
    }

    /// Incomplete samples held now.
    pub fn pending(&self) -> usize {
        self.partials.len()
    }

    /// Incomplete samples dropped so far (timeout, capacity, mismatch).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Duplicate fragments ignored so far (of incomplete or recently completed samples).
    pub fn duplicates(&self) -> u64 {
        self.duplicates
    }
}
