//! What a recording holds: per-channel counts, time spans, sequence gaps, the hash again.
//!
//! [`analyze`] reads a file once (with [`super::file::read_bytes`], so a damaged file is
//! analysed up to the damage) and recomputes the recording hash from the raw payloads in
//! the same canonical order as the recorder, so `rop inspect` can check a file on its own.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use sha2::{Digest, Sha256};

use super::codec::{Codec, decode_message};
use super::file::{ReadReport, read_bytes};
use super::recorder::{hash_sample, hex, matches};
use rop_contracts::msg::Header;

/// Per-channel figures read back from a file.
#[derive(Clone, Debug, Default, Serialize, PartialEq, Eq)]
pub struct ChannelStats {
    /// Message type (schema name).
    #[serde(rename = "type")]
    pub type_name: String,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Messages.
    pub messages: u64,
    /// First log time, ns.
    pub first_ns: Option<u64>,
    /// Last log time, ns.
    pub last_ns: Option<u64>,
    /// First and last header tick.
    pub first_tick: Option<u64>,
    /// Last header tick.
    pub last_tick: Option<u64>,
    /// Sequence gaps inside the file (per source), in samples.
    pub seq_gaps: u64,
    /// Messages whose JSON could not be decoded.
    pub undecodable: u64,
    /// Messages a live process would refuse ([`rop_contracts::msg::Message::check`]: a NaN where
    /// the type allows none, a count beyond its array, an unknown code).
    pub malformed: u64,
    /// The first of them: sequence, source, tick and the defect.
    pub first_malformed: Option<String>,
    /// SHA-256 of this channel alone (same sample encoding and order as the recording
    /// hash): two recordings of one stream compare equal bit for bit iff these match.
    pub sha256: String,
}

/// The analysis of one recording.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Analysis {
    /// File size, bytes.
    pub file_bytes: u64,
    /// Whether the file is complete (footer and closing magic).
    pub complete: bool,
    /// The damage, if any (message with the byte offset).
    pub damage: Option<String>,
    /// Byte offset of the damage.
    pub damage_offset: Option<u64>,
    /// Messages read.
    pub messages: u64,
    /// Of them, read from the part before the cut of a chunk the file ends inside (whole
    /// records, not checked against the chunk's CRC).
    pub cut_chunk_messages: u64,
    /// Earliest log time, ns.
    pub start_ns: Option<u64>,
    /// Latest log time, ns.
    pub end_ns: Option<u64>,
    /// Per channel, by name.
    pub channels: BTreeMap<String, ChannelStats>,
    /// Hash recomputed from the file (see [`super::recorder`]), over the channels not in
    /// the recording's `hash_exclude`.
    pub sha256: String,
    /// The recorder's own summary (`rop.summary` metadata), if the file has one.
    pub recorder_summary: Option<serde_json::Value>,
    /// Lost samples as the recorder reported them (from `rop.summary`).
    pub recorder_lost: Option<u64>,
}

/// (time_ns, channel, source, seq, header, raw payload, part of the recording hash)
type Decoded = (u64, usize, u64, u64, Header, Vec<u8>, bool);

/// Analyses the bytes of a recording; never fails (damage is reported in the result).
pub fn analyze_bytes(bytes: &[u8]) -> (Analysis, ReadReport) {
    let mut stats: Vec<ChannelStats> = Vec::new();
    // The codec of each channel's type (for the malformed count), looked up once.
    let mut codecs: Vec<Option<Codec>> = Vec::new();
    let mut last_seq: Vec<Vec<(u64, u64)>> = Vec::new();
    let mut hashed: Vec<Decoded> = Vec::new();
    let mut start_ns: Option<u64> = None;
    let mut end_ns: Option<u64> = None;
    let mut hash_exclude: Option<Vec<String>> = None;
    let report = read_bytes(bytes, |r, m| {
        while stats.len() < r.channels.len() {
            let c = &r.channels[stats.len()];
            stats.push(ChannelStats {
                type_name: c.type_name().to_owned(),
                schema_encoding: c.schema_encoding.clone(),
                message_encoding: c.message_encoding.clone(),
                ..Default::default()
            });
            codecs.push(Codec::by_name(c.type_name()));
            last_seq.push(Vec::new());
        }
        let ex = hash_exclude.get_or_insert_with(|| {
            r.metadata("rop.recording")
                .and_then(|m| m.get("hash_exclude"))
                .map(|s| {
                    s.split(',')
                        .filter(|x| !x.is_empty())
                        .map(str::to_owned)
                        .collect()
                })
                .unwrap_or_default()
        });
        let s = &mut stats[m.channel];
        s.messages += 1;
        s.first_ns = Some(s.first_ns.map_or(m.log_time, |t| t.min(m.log_time)));
        s.last_ns = Some(s.last_ns.map_or(m.log_time, |t| t.max(m.log_time)));
        start_ns = Some(start_ns.map_or(m.log_time, |t| t.min(m.log_time)));
        end_ns = Some(end_ns.map_or(m.log_time, |t| t.max(m.log_time)));
        match decode_message(&r.channels[m.channel].message_encoding, m.data) {
            Ok((h, raw)) => {
                s.first_tick = Some(s.first_tick.map_or(h.tick, |t| t.min(h.tick)));
                s.last_tick = Some(s.last_tick.map_or(h.tick, |t| t.max(h.tick)));
                let seqs = &mut last_seq[m.channel];
                match seqs.iter_mut().find(|(src, _)| *src == h.source) {
                    Some((_, last)) => {
                        if h.seq > *last + 1 {
                            s.seq_gaps += h.seq - *last - 1;
                        }
                        *last = h.seq;
                    }
                    None => seqs.push((h.source, h.seq)),
                }
                let topic = &r.channels[m.channel].topic;
                let check = codecs[m.channel].map(|c| c.check(&raw));
                if let Some(Err(d)) = check {
                    s.malformed += 1;
                    s.first_malformed.get_or_insert_with(|| {
                        format!(
                            "sample {} of source {:#018x} (tick {}): {d}",
                            h.seq, h.source, h.tick
                        )
                    });
                }
                let global = !matches(ex, topic);
                hashed.push((h.time_ns, m.channel, h.source, h.seq, h, raw, global));
            }
            Err(_) => s.undecodable += 1,
        }
    });
    hashed.sort_by(|a, b| {
        (a.0, &report.channels[a.1].topic, a.2, a.3).cmp(&(
            b.0,
            &report.channels[b.1].topic,
            b.2,
            b.3,
        ))
    });
    let mut h = Sha256::new();
    let mut per: Vec<Sha256> = vec![Sha256::new(); report.channels.len()];
    for (_, ch, _, _, header, raw, global) in &hashed {
        let topic = &report.channels[*ch].topic;
        if *global {
            hash_sample(&mut h, topic, header, raw);
        }
        if let Some(p) = per.get_mut(*ch) {
            hash_sample(p, topic, header, raw);
        }
    }
    let mut channels = BTreeMap::new();
    for (i, c) in report.channels.iter().enumerate() {
        let mut s = stats.get(i).cloned().unwrap_or_else(|| ChannelStats {
            type_name: c.type_name().to_owned(),
            schema_encoding: c.schema_encoding.clone(),
            message_encoding: c.message_encoding.clone(),
            ..Default::default()
        });
        if let Some(p) = per.get(i) {
            s.sha256 = hex(&p.clone().finalize());
        }
        channels.insert(c.topic.clone(), s);
    }
    let summary = report.metadata("rop.summary");
    let a = Analysis {
        file_bytes: report.file_len,
        complete: report.complete,
        damage: report.damage.as_ref().map(|d| d.to_string()),
        damage_offset: report.damage.as_ref().map(|d| d.offset()),
        messages: report.messages,
        cut_chunk_messages: report.cut_chunk_messages,
        start_ns,
        end_ns,
        channels,
        sha256: hex(&h.finalize()),
        recorder_summary: summary
            .and_then(|m| m.get("json"))
            .and_then(|j| serde_json::from_str(j).ok()),
        recorder_lost: summary
            .and_then(|m| m.get("lost"))
            .and_then(|v| v.parse().ok()),
    };
    (a, report)
}

/// Analyses a recording file.
pub fn analyze(path: &Path) -> std::io::Result<(Analysis, ReadReport)> {
    let bytes = std::fs::read(path)?;
    Ok(analyze_bytes(&bytes))
}
