//! The writer and the reader together: round trips, damage at random, cut files.

#![allow(unused_imports)]
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use super::read::le_u64;
use super::*;
use crate::codec::{Codec, Encoding};
use crate::live::ServiceInfo;
use rop_contracts::msg::Header;
use rop_contracts::msg::{ExtMan0, Message};
use rop_contracts::names::Qos;

fn sample_file(dir: &Path, compression: Compression, encoding: Encoding, n: u64) -> PathBuf {
    sample_file_chunked(dir, compression, encoding, n, 100)
}

/// `n` messages, a chunk flushed every `per_chunk` of them.
fn sample_file_chunked(
    dir: &Path,
    compression: Compression,
    encoding: Encoding,
    n: u64,
    per_chunk: u64,
) -> PathBuf {
    let path = dir.join(format!(
        "t-{compression:?}-{encoding:?}-{n}-{per_chunk}.mcap"
    ));
    sample_writer(&path, compression, encoding, n, per_chunk)
        .finish()
        .expect("finish");
    path
}

/// A writer on `path` that has written `n` ExtMan0 samples on one channel, ending a
/// chunk every `per_chunk` of them, not finished.
fn sample_writer(
    path: &Path,
    compression: Compression,
    encoding: Encoding,
    n: u64,
    per_chunk: u64,
) -> RecordingWriter {
    let mut w = RecordingWriter::create(path, compression, encoding).expect("create");
    let info = ServiceInfo {
        name: "rop/test/a".into(),
        type_name: ExtMan0::TYPE_NAME.into(),
        size: std::mem::size_of::<ExtMan0>(),
        header_type: Header::TYPE_NAME.into(),
        qos: Qos::stream(4),
        nodes: 1,
    };
    let ch = w
        .add_channel(&info, Codec::by_name("ExtMan0").expect("codec"))
        .expect("channel");
    for k in 0..n {
        let v = ExtMan0 {
            time_s: k as f64,
            ..Default::default()
        };
        let h = Header {
            seq: k + 1,
            tick: k,
            time_ns: k * 1000,
            source: 9,
        };
        w.write(ch, &h, bytemuck::bytes_of(&v)).expect("write");
        if k % per_chunk == per_chunk - 1 {
            w.flush().expect("flush");
        }
    }
    w
}

/// File offsets of the chunk records of an MCAP file (opcode 0x06).
fn chunk_offsets(b: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut off = 8;
    while off + 9 <= b.len() {
        let len = u64::from_le_bytes(b[off + 1..off + 9].try_into().expect("8 bytes")) as usize;
        if b[off] == 0x06 {
            out.push(off);
        }
        off += 9 + len;
    }
    out
}

/// A directory of the calling test's own (tests run in parallel in one process).
fn tmp() -> PathBuf {
    let test = std::thread::current()
        .name()
        .unwrap_or("main")
        .replace("::", "-");
    let d = std::env::temp_dir().join(format!("rop-record-unit-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp");
    d
}

#[test]
fn written_files_read_back_whole() {
    let dir = tmp();
    for (c, e) in [
        (Compression::None, Encoding::Cdr),
        (Compression::Zstd, Encoding::Cdr),
        (Compression::Zstd, Encoding::Json),
    ] {
        let p = sample_file(&dir, c, e, 250);
        let mut seqs = Vec::new();
        let mut times = Vec::new();
        let r = read_file(&p, |r, m| {
            seqs.push(m.sequence);
            let enc = &r.channels[m.channel].message_encoding;
            let codec = Codec::by_name("ExtMan0").expect("codec");
            let (h, raw) = codec.decode(enc, m.data).expect("decodes");
            assert_eq!(h.seq, u64::from(m.sequence));
            let v: ExtMan0 = bytemuck::pod_read_unaligned(&raw);
            times.push(v.time_s);
        })
        .expect("read");
        assert!(r.complete, "{:?}", r.damage);
        assert_eq!(r.damage, None);
        assert_eq!(r.messages, 250);
        assert_eq!(seqs, (1..=250).collect::<Vec<u32>>());
        assert_eq!(times, (0..250).map(|k| k as f64).collect::<Vec<_>>());
        assert_eq!(r.channels.len(), 1);
        assert_eq!(r.channels[0].type_name(), "rop.ExtMan0.v1");
        assert_eq!(r.channels[0].message_encoding, e.message_encoding());
        assert_eq!(r.channels[0].schema_encoding, e.schema_encoding());
        let want = match e {
            Encoding::Cdr => "rop/msg/ExtMan0",
            Encoding::Json => "rop.ExtMan0.v1",
        };
        assert_eq!(r.channels[0].schema, want);
        assert_eq!(r.profile, PROFILE);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_file_cut_inside_a_chunk_keeps_the_whole_records_before_the_cut() {
    let dir = tmp();
    // zstd decompresses whole blocks (128 KiB) only: its chunks here hold several.
    for (c, n, per_chunk, cut) in [
        (Compression::None, 500, 100, 0.5),
        (Compression::Zstd, 3000, 1500, 0.8),
    ] {
        let p = sample_file_chunked(&dir, c, Encoding::Cdr, n, per_chunk);
        let bytes = std::fs::read(&p).expect("read");
        let take = |b: &[u8]| {
            let mut got = Vec::new();
            let r = read_bytes(b, |_, m| {
                got.push((m.sequence, m.log_time, m.data.to_vec()))
            });
            (r, got)
        };
        let (_, all) = take(&bytes);
        assert_eq!(all.len(), n as usize);
        let chunks = chunk_offsets(&bytes);
        let at = chunks[1];
        let len = le_u64(&bytes[at + 1..]) as usize;
        // Cut at the chunk's start: only the first chunk's messages.
        let (r0, whole) = take(&bytes[..at + 9]);
        assert_eq!(r0.cut_chunk_messages, 0);
        // Cut in its middle: those plus the whole records before the cut, exactly as
        // written, and the error still names the chunk's offset.
        let (r, got) = take(&bytes[..at + 9 + (len as f64 * cut) as usize]);
        assert!(r.cut_chunk_messages > 0, "{c:?}: {:?}", r.damage);
        assert_eq!(got.len(), whole.len() + r.cut_chunk_messages as usize);
        assert_eq!(
            got[..],
            all[..got.len()],
            "{c:?}: a prefix of the file's messages"
        );
        let d = r.damage.expect("damaged");
        assert_eq!(d.offset(), at as u64, "{d}");
        assert!(
            format!("{d}").contains("messages read from the chunk"),
            "{d}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recorder_killed_mid_chunk_loses_at_most_its_write_buffer() {
    // SIGKILL: the process ends without flushing; what it wrote to the file stays.
    // Leaking the writer does the same (no flush, no drop).
    let dir = tmp();
    let path = dir.join("killed.mcap");
    // Less than a chunk (so the open chunk is what is cut), more than the buffer.
    let n = 3000u64;
    let w = sample_writer(&path, Compression::None, Encoding::Cdr, n, u64::MAX);
    std::mem::forget(w);
    let bytes = std::fs::read(&path).expect("read");
    let mut seqs = Vec::new();
    let r = read_bytes(&bytes, |_, m| seqs.push(m.sequence));
    assert!(r.damage.is_some(), "an unfinished file is reported damaged");
    assert!(r.cut_chunk_messages > 0, "{:?}", r.damage);
    assert_eq!(
        seqs,
        (1..=seqs.len() as u32).collect::<Vec<_>>(),
        "a prefix"
    );
    // A message record: opcode, length, channel, sequence, two times; then the data.
    let record = 1 + 8 + 2 + 4 + 8 + 8 + 4 + 32 + std::mem::size_of::<ExtMan0>();
    let lost = n as usize - seqs.len();
    assert!(
        lost <= WRITE_BUFFER / record + 1,
        "{lost} messages lost, the buffer holds {}",
        WRITE_BUFFER / record
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn truncation_and_corruption_name_the_offset_and_keep_the_prefix() {
    let dir = tmp();
    for (c, e) in [
        (Compression::None, Encoding::Cdr),
        (Compression::Zstd, Encoding::Cdr),
        (Compression::Zstd, Encoding::Json),
    ] {
        let p = sample_file(&dir, c, e, 500);
        let bytes = std::fs::read(&p).expect("read");
        // Every cut point gives a report, never a panic; most lose only the last chunk.
        let mut last = 0;
        for cut in (0..bytes.len()).step_by(97) {
            let r = read_bytes(&bytes[..cut], |_, _| {});
            let d = r.damage.expect("a cut file is damaged");
            assert!(d.offset() <= cut as u64, "{d}");
            assert!(r.messages >= last || cut < 16);
            last = r.messages;
        }
        let half = bytes.len() / 2;
        let r = read_bytes(&bytes[..half], |_, _| {});
        assert!(r.messages >= 100, "prefix kept: {}", r.messages);
        assert!(format!("{}", r.damage.expect("damaged")).contains("truncated at byte offset"));
        // Flip one byte inside the third chunk's records.
        let at = chunk_offsets(&bytes)[2] + 9 + 100;
        let mut bad = bytes.clone();
        bad[at] ^= 0x5a;
        let r = read_bytes(&bad, |_, _| {});
        let d = r.damage.expect("corruption found");
        assert!(d.offset() <= at as u64, "{d}");
        assert!(format!("{d}").contains("corrupted at byte offset"), "{d}");
        assert!(r.messages > 0 && r.messages < 500, "{}", r.messages);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A message as visited: channel topic, sequence, log and publish time, bytes.
type Visited = (String, u32, u64, u64, Vec<u8>);

/// Every message a read visits.
fn visited(b: &[u8]) -> (ReadReport, Vec<Visited>) {
    let mut got = Vec::new();
    let r = read_bytes(b, |r, m| {
        got.push((
            r.channels[m.channel].topic.clone(),
            m.sequence,
            m.log_time,
            m.publish_time,
            m.data.to_vec(),
        ))
    });
    (r, got)
}

#[test]
fn random_damage_is_reported_and_what_is_visited_is_exactly_what_was_written() {
    use rand::{RngExt, SeedableRng};
    let dir = tmp();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for (c, e) in [
        (Compression::None, Encoding::Cdr),
        (Compression::Zstd, Encoding::Cdr),
        (Compression::Zstd, Encoding::Json),
    ] {
        let p = sample_file_chunked(&dir, c, e, 300, 60);
        let bytes = std::fs::read(&p).expect("read");
        let (_, all) = visited(&bytes);
        assert_eq!(all.len(), 300);
        for round in 0..3000 {
            let mut bad = bytes.clone();
            let at = rng.random_range(0..bad.len());
            let what = match rng.random_range(0..3) {
                0 => {
                    bad[at] ^= rng.random_range(1..=255u8);
                    "flip"
                }
                1 => {
                    let end = (at + 8).min(bad.len());
                    let v = [u64::MAX, 1 << 40, rng.random::<u64>()][rng.random_range(0..3)];
                    bad[at..end].copy_from_slice(&v.to_le_bytes()[..end - at]);
                    "overwrite"
                }
                _ => {
                    bad[at] ^= 0x01;
                    bad.truncate(rng.random_range(at..bytes.len()));
                    "flip+cut"
                }
            };
            let ctx = format!("{c:?}/{e:?} round {round}: {what} at {at}");
            let (r, got) = std::panic::catch_unwind(|| visited(&bad))
                .unwrap_or_else(|_| panic!("{ctx}: the reader panicked"));
            assert!(
                r.damage.is_some() || bad == bytes,
                "{ctx}: damage not reported"
            );
            assert!(got.len() <= all.len(), "{ctx}");
            // Messages come out of chunks whose CRCs matched, so each is exactly as
            // written; not so the records salvaged from a chunk the file ends inside
            // (the chunk's CRC covers the whole chunk), which the report counts apart.
            // A channel record outside the chunks is checked only by the data
            // section's CRC at its end, after the messages were visited: the damage
            // is reported then (above), so topics are not compared here.
            let checked = got.len() - r.cut_chunk_messages as usize;
            let key = |m: &Visited| (m.1, m.2, m.3, m.4.clone());
            let written: Vec<_> = all.iter().map(key).collect();
            let mut next = 0;
            for (k, g) in got[..checked].iter().enumerate() {
                // In file order, each one of the messages written: usually a prefix;
                // a chunk whose header was damaged (its CRC covers only its records)
                // may be skipped, and the data section's CRC reports that at its end.
                let at = written[next..].iter().position(|w| *w == key(g));
                let at = at.unwrap_or_else(|| {
                    panic!(
                        "{ctx}: message {k} is not one written, in order: {:?}",
                        key(g)
                    )
                });
                next += at + 1;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recorded_qos_out_of_range_or_not_a_count_is_refused_with_the_channel_and_key() {
    let meta = |k: &str, v: &str| ChannelMeta {
        id: 1,
        topic: "rop/test/a".into(),
        schema: "rop/msg/ExtMan0".into(),
        schema_encoding: "ros2msg".into(),
        schema_data: Vec::new(),
        message_encoding: "cdr".into(),
        metadata: [(k.to_owned(), v.to_owned())].into_iter().collect(),
    };
    let q = meta("rop.qos.buffer", "64").qos().expect("in range");
    assert_eq!((q.buffer, q.history), (64, Qos::stream(8).history));
    for (k, v, says) in [
        (
            "rop.qos.buffer",
            "1000000000",
            "rop.qos.buffer = 1000000000 is outside 1..=4096",
        ),
        (
            "rop.qos.buffer",
            "0",
            "rop.qos.buffer = 0 is outside 1..=4096",
        ),
        (
            "rop.qos.nodes",
            "-3",
            "rop.qos.nodes = \"-3\" is not a count",
        ),
        (
            "rop.qos.history",
            "1e3",
            "rop.qos.history = \"1e3\" is not a count",
        ),
        (
            "rop.qos.subscribers",
            "257",
            "rop.qos.subscribers = 257 is outside 1..=256",
        ),
    ] {
        let e = meta(k, v).qos().expect_err(v);
        assert!(
            e.contains("\"rop/test/a\"") && e.contains(says),
            "{k}={v}: {e}"
        );
    }
}
