//! The MCAP file of a recording: a writer on top of the `mcap` crate and a checking reader.
//!
//! Layout written: one schema per message type (`ros2msg` named `rop/msg/<Type>`, or with
//! `--encoding json` a `jsonschema` named by the versioned type name), one channel per
//! service (`cdr` or `json` messages, metadata `rop.type` = the versioned type name,
//! `rop.type_size`, `rop.header`, `rop.qos.*`), one message per sample with `log_time` = `publish_time` =
//! `header.time_ns` (simulated time in lockstep) and `sequence` = `header.seq` (low 32 bits;
//! the full header is in the message). Metadata records: `rop.recording` (run, mode, start)
//! and, written on a clean finish, `rop.summary` (counts, lost samples, SHA-256).
//!
//! The reader walks the records itself so that it knows the byte offset of each one: a
//! truncated or corrupted file yields everything before the damage plus a [`ReadError`]
//! naming the offset, never a panic and never a silent stop. It checks every CRC the file
//! carries: each chunk's (its records, before any of them is visited), the data section's
//! (at the Data End record: every byte before it, so also the records outside chunks and
//! the chunks' headers) and the summary section's (at the footer); and since rop writes no
//! record of an opcode MCAP does not define, one in a rop recording is damage at its own
//! offset. A seeded test damages files at random (9,000 byte flips, overwrites and cuts)
//! and checks that every one is reported and that what was visited is what was written.
//! A file that ends inside a chunk (a recorder that died, a copy cut short) also yields
//! the whole records of that chunk before the cut (uncompressed, or as far as zstd
//! decompresses: whole 128 KiB blocks), counted in [`ReadReport::cut_chunk_messages`]:
//! they cannot be checked against the chunk's CRC, which covers the whole chunk.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{self, Record};

use super::codec::{Codec, Encoding};
use super::live::ServiceInfo;
use crate::msg::Header;
/// MCAP header profile of rop recordings.
pub const PROFILE: &str = "rop";

/// The file's user-space write buffer. A recorder killed with SIGKILL loses what is in it
/// (whatever reached the file before is kept: the reader salvages the whole records of a
/// chunk cut short), so it is small: 64 KiB is about 330 of the demo's samples, 0.7 s of
/// simulated time. 64 KiB, 256 KiB and 1 MiB measured the same on the demo.
pub const WRITE_BUFFER: usize = 64 << 10;

/// Errors of writing a recording.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The file could not be created.
    #[error("cannot create {path}")]
    Create {
        /// Path.
        path: PathBuf,
        /// OS reason.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP library failed (I/O or format limits).
    #[error("writing the MCAP file failed")]
    Mcap(#[from] mcap::McapError),
    /// A sample could not be encoded.
    #[error(transparent)]
    Codec(#[from] super::codec::CodecError),
}

/// Chunk compression of a recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Compression {
    /// No compression (fastest, largest).
    None,
    /// zstd level 1 (CDR compresses about 2.6-fold, JSON about tenfold).
    #[default]
    Zstd,
}

/// A recording being written.
pub struct RecordingWriter {
    w: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<&'static str, u16>,
    channels: Vec<(u16, Codec)>,
    encoding: Encoding,
    buf: Vec<u8>,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("channels", &self.channels.len())
            .finish()
    }
}

impl RecordingWriter {
    /// Creates `path` (truncating it) with the given chunk compression and message encoding.
    pub fn create(
        path: &Path,
        compression: Compression,
        encoding: Encoding,
    ) -> Result<Self, WriteError> {
        let file = File::create(path).map_err(|source| WriteError::Create {
            path: path.to_owned(),
            source,
        })?;
        let opts = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("rop/", env!("CARGO_PKG_VERSION")))
            .compression(match compression {
                Compression::None => None,
                Compression::Zstd => Some(mcap::Compression::Zstd),
            })
            // zstd level 1: about twice as fast as the default 3 on rop's JSON, a little larger.
            .compression_level(1)
            // No compression threads: the recorder must not take cores from the run.
            .compression_threads(0);
        let w = opts.create(BufWriter::with_capacity(WRITE_BUFFER, file))?;
        Ok(Self {
            w,
            schemas: HashMap::new(),
            channels: Vec::new(),
            encoding,
            buf: Vec::with_capacity(4096),
        })
    }

    /// Adds the channel of a service; returns its index for [`Self::write`].
    pub fn add_channel(&mut self, info: &ServiceInfo, codec: Codec) -> Result<usize, WriteError> {
        let schema = match self.schemas.get(codec.type_name) {
            Some(id) => *id,
            None => {
                let data = codec.schema_data(self.encoding)?;
                let id = self.w.add_schema(
                    &codec.schema_name(self.encoding),
                    self.encoding.schema_encoding(),
                    &data,
                )?;
                self.schemas.insert(codec.type_name, id);
                id
            }
        };
        let q = info.qos;
        let meta: BTreeMap<String, String> = [
            ("rop.type", codec.type_name.to_owned()),
            ("rop.type_size", codec.size.to_string()),
            (
                "rop.header",
                <Header as crate::msg::Message>::TYPE_NAME.to_owned(),
            ),
            ("rop.qos.history", q.history.to_string()),
            ("rop.qos.buffer", q.buffer.to_string()),
            ("rop.qos.publishers", q.publishers.to_string()),
            ("rop.qos.subscribers", q.subscribers.to_string()),
            ("rop.qos.nodes", q.nodes.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        let id = self
            .w
            .add_channel(schema, &info.name, self.encoding.message_encoding(), &meta)?;
        self.channels.push((id, codec));
        Ok(self.channels.len() - 1)
    }

    /// Writes one sample on channel `channel` (an index from [`Self::add_channel`]).
    pub fn write(
        &mut self,
        channel: usize,
        header: &Header,
        payload: &[u8],
    ) -> Result<(), WriteError> {
        let Some((id, codec)) = self.channels.get(channel) else {
            return Err(WriteError::Mcap(mcap::McapError::UnknownChannel(
                header.seq as u32,
                channel as u16,
            )));
        };
        self.buf.clear();
        codec.encode_as(self.encoding, header, payload, &mut self.buf)?;
        self.w.write_to_known_channel(
            &records::MessageHeader {
                channel_id: *id,
                sequence: header.seq as u32,
                log_time: header.time_ns,
                publish_time: header.time_ns,
            },
            &self.buf,
        )?;
        Ok(())
    }

    /// Writes a metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        self.w.write_metadata(&mcap::records::Metadata {
            name: name.to_owned(),
            metadata: entries,
        })?;
        Ok(())
    }

    /// Ends the current chunk and flushes it to the file, so a crash later loses nothing
    /// written so far.
    pub fn flush(&mut self) -> Result<(), WriteError> {
        self.w.flush()?;
        Ok(())
    }

    /// Writes the summary section and the footer, and closes the file.
    pub fn finish(mut self) -> Result<(), WriteError> {
        self.w.finish()?;
        let mut inner = self.w.into_inner();
        std::io::Write::flush(&mut inner).map_err(mcap::McapError::from)?;
        Ok(())
    }
}

/// Where and how a recording is damaged.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReadError {
    /// Not an MCAP file.
    #[error("not an MCAP file: bad magic at byte offset {offset}")]
    BadMagic {
        /// Offset of the bad magic.
        offset: u64,
    },
    /// The file ends early.
    #[error("recording is truncated at byte offset {offset}: {detail}")]
    Truncated {
        /// Offset of the incomplete record (or of the end of the file).
        offset: u64,
        /// What is missing.
        detail: String,
    },
    /// A record cannot be parsed or fails its check.
    #[error("recording is corrupted at byte offset {offset} (record {opcode:#04x}): {detail}")]
    Corrupt {
        /// Offset of the damaged record.
        offset: u64,
        /// Its opcode.
        opcode: u8,
        /// What is wrong.
        detail: String,
    },
}

impl ReadError {
    /// Byte offset of the damage.
    pub fn offset(&self) -> u64 {
        match self {
            Self::BadMagic { offset }
            | Self::Truncated { offset, .. }
            | Self::Corrupt { offset, .. } => *offset,
        }
    }
}

/// A channel of a recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelMeta {
    /// MCAP channel id.
    pub id: u16,
    /// Service name.
    pub topic: String,
    /// Schema name (`rop/msg/<Type>` for CDR, the versioned type name for JSON).
    pub schema: String,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Schema data (the ROS 2 message definition or the JSON schema).
    pub schema_data: Vec<u8>,
    /// Message encoding.
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

impl ChannelMeta {
    /// The QoS stored in the channel metadata (defaults of a stream where absent).
    pub fn qos(&self) -> crate::names::Qos {
        let d = crate::names::Qos::stream(8);
        let get = |k: &str, dflt: usize| {
            self.metadata
                .get(k)
                .and_then(|v| v.parse().ok())
                .unwrap_or(dflt)
        };
        crate::names::Qos {
            history: get("rop.qos.history", d.history),
            buffer: get("rop.qos.buffer", d.buffer),
            publishers: get("rop.qos.publishers", d.publishers),
            subscribers: get("rop.qos.subscribers", d.subscribers),
            nodes: get("rop.qos.nodes", d.nodes),
        }
    }

    /// The message type name (`rop.type` metadata, else the schema name).
    pub fn type_name(&self) -> &str {
        self.metadata.get("rop.type").map_or(&self.schema, |s| s)
    }
}

/// One message as read.
#[derive(Clone, Copy, Debug)]
pub struct MessageRef<'a> {
    /// Index of its channel in [`ReadReport::channels`].
    pub channel: usize,
    /// MCAP sequence.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// Message data (CDR or JSON, as the channel's `message_encoding` says).
    pub data: &'a [u8],
    /// File offset of the record holding it (the chunk, for chunked messages).
    pub offset: u64,
}

/// What a read found: everything up to the end or up to the damage.
#[derive(Clone, Debug, Default)]
pub struct ReadReport {
    /// MCAP header profile.
    pub profile: String,
    /// MCAP header library.
    pub library: String,
    /// Channels in order of appearance.
    pub channels: Vec<ChannelMeta>,
    /// Metadata records in order.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Messages read.
    pub messages: u64,
    /// Whether the file ended with a footer and the closing magic.
    pub complete: bool,
    /// Of [`Self::messages`], those read from the part before the cut of a chunk the file
    /// ends inside (a recorder that died mid-chunk): whole records only, not checked
    /// against the chunk's CRC, which covers the whole chunk.
    pub cut_chunk_messages: u64,
    /// The damage that stopped the read, if any.
    pub damage: Option<ReadError>,
    /// Bytes of the file.
    pub file_len: u64,
}

impl ReadReport {
    /// A metadata record by name (the last one of that name).
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// Index of the channel of a topic.
    pub fn channel_index(&self, topic: &str) -> Option<usize> {
        self.channels.iter().position(|c| c.topic == topic)
    }
}

/// Reads a recording file; see [`read_bytes`].
pub fn read_file(
    path: &Path,
    visit: impl FnMut(&ReadReport, MessageRef<'_>),
) -> std::io::Result<ReadReport> {
    let bytes = std::fs::read(path)?;
    Ok(read_bytes(&bytes, visit))
}

/// Largest chunk the reader decompresses (a bound against corrupt size fields).
const MAX_CHUNK: u64 = 1 << 30;

struct Walker<'v, F> {
    report: ReadReport,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    by_id: HashMap<u16, usize>,
    visit: &'v mut F,
}

/// Reads every record of an MCAP file in memory, calling `visit` for each message in file
/// order. The report says what was found; `damage` is set if the file is truncated or
/// corrupted, and everything before the damage has been read and visited.
pub fn read_bytes(bytes: &[u8], mut visit: impl FnMut(&ReadReport, MessageRef<'_>)) -> ReadReport {
    let mut w = Walker {
        report: ReadReport {
            file_len: bytes.len() as u64,
            ..Default::default()
        },
        schemas: HashMap::new(),
        by_id: HashMap::new(),
        visit: &mut visit,
    };
    if let Err(e) = w.file(bytes) {
        w.report.damage = Some(e);
    }
    w.report
}

/// Checks the CRC-32 that the first four bytes of `stored` hold (0: none was written)
/// against the bytes it covers; `what` names them in the error.
fn check_crc(
    covered: &[u8],
    stored: &[u8],
    offset: u64,
    opcode: u8,
    what: &str,
) -> Result<(), ReadError> {
    let Some(saved) = stored.get(..4) else {
        return Err(ReadError::Corrupt {
            offset,
            opcode,
            detail: format!("the CRC of {what} is missing"),
        });
    };
    let saved = u32::from_le_bytes([saved[0], saved[1], saved[2], saved[3]]);
    let computed = crc32fast::hash(covered);
    if saved != 0 && saved != computed {
        return Err(ReadError::Corrupt {
            offset,
            opcode,
            detail: format!(
                "the CRC of {what} does not match (stored {saved:08x}, computed {computed:08x}): \
                 a byte there differs from what was written"
            ),
        });
    }
    Ok(())
}

fn le_u64(b: &[u8]) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    u64::from_le_bytes(a)
}

impl<F: FnMut(&ReadReport, MessageRef<'_>)> Walker<'_, F> {
    fn file(&mut self, b: &[u8]) -> Result<(), ReadError> {
        if b.len() < mcap::MAGIC.len() || &b[..mcap::MAGIC.len()] != mcap::MAGIC {
            return Err(
                if b.len() < mcap::MAGIC.len() && mcap::MAGIC.starts_with(b) {
                    ReadError::Truncated {
                        offset: b.len() as u64,
                        detail: "the file ends inside the opening magic".into(),
                    }
                } else {
                    ReadError::BadMagic { offset: 0 }
                },
            );
        }
        let mut off = mcap::MAGIC.len();
        // Where the summary section begins (right after the Data End record), once seen.
        let mut summary_from = None;
        loop {
            let rest = b.len() - off;
            if rest == 0 {
                return Err(ReadError::Truncated {
                    offset: off as u64,
                    detail: "the file ends without a footer (recorder stopped before finishing)"
                        .into(),
                });
            }
            if rest < 9 {
                return Err(ReadError::Truncated {
                    offset: off as u64,
                    detail: format!("record header needs 9 bytes, {rest} remain"),
                });
            }
            let opcode = b[off];
            let len = le_u64(&b[off + 1..]);
            if len > (rest - 9) as u64 {
                let mut detail = if len == u64::MAX {
                    format!(
                        "record {opcode:#04x} was never finished (its length is the writer's \
                         placeholder), {} bytes of it remain",
                        rest - 9
                    )
                } else {
                    format!(
                        "record {opcode:#04x} declares {len} bytes, {} remain",
                        rest - 9
                    )
                };
                if opcode == 0x06 {
                    let n = self.cut_chunk(&b[off + 9..], off as u64);
                    if n > 0 {
                        detail.push_str(&format!(
                            "; {n} messages read from the chunk's part before the cut \
                             (whole records, not checked against the chunk's CRC)"
                        ));
                    }
                }
                return Err(ReadError::Truncated {
                    offset: off as u64,
                    detail,
                });
            }
            let body = &b[off + 9..off + 9 + len as usize];
            let footer = self.record(opcode, body, off as u64, None)?;
            if opcode == mcap::records::op::DATA_END {
                check_crc(
                    &b[..off],
                    body,
                    off as u64,
                    opcode,
                    "the data section (every byte before this record)",
                )?;
                summary_from = Some(off + 9 + len as usize);
            }
            if footer {
                // The footer's CRC covers the summary section and the footer itself up to
                // the CRC field: opcode, length, summary start and summary offset start.
                let Some(from) = summary_from else {
                    return Err(ReadError::Corrupt {
                        offset: off as u64,
                        opcode,
                        detail: "the footer has no Data End record before it".into(),
                    });
                };
                // A footer that parsed has its 20 bytes.
                check_crc(
                    &b[from..off + 9 + 16],
                    &body[16..],
                    off as u64,
                    opcode,
                    "the summary section",
                )?;
            }
            off += 9 + len as usize;
            if footer {
                let tail = &b[off..];
                if tail == mcap::MAGIC {
                    self.report.complete = true;
                    return Ok(());
                }
                if tail.len() < mcap::MAGIC.len() && mcap::MAGIC.starts_with(tail) {
                    return Err(ReadError::Truncated {
                        offset: off as u64,
                        detail: "the file ends inside the closing magic".into(),
                    });
                }
                return Err(ReadError::Corrupt {
                    offset: off as u64,
                    opcode: 0,
                    detail: "no closing magic after the footer".into(),
                });
            }
        }
    }

    /// Reads the whole records in the part of a chunk before the end of the file (`body`:
    /// the chunk's bytes after its 9-byte record header); returns how many messages it read.
    /// Uncompressed chunks are read as they are, zstd chunks as far as they decompress.
    /// Stops at the first record that is cut or does not parse.
    fn cut_chunk(&mut self, body: &[u8], offset: u64) -> u64 {
        // start time, end time, uncompressed size (8 each), uncompressed CRC (4), then the
        // compression string (u32 length + bytes) and the records (u64 length + bytes).
        const FIXED: usize = 8 + 8 + 8 + 4;
        if body.len() < FIXED + 4 {
            return 0;
        }
        let clen = u32::from_le_bytes([body[28], body[29], body[30], body[31]]) as usize;
        let start = FIXED + 4 + clen + 8;
        if clen > 64 || body.len() < start {
            return 0;
        }
        let data = &body[start..];
        let raw: std::borrow::Cow<[u8]> = match &body[FIXED + 4..FIXED + 4 + clen] {
            b"" => std::borrow::Cow::Borrowed(data),
            b"zstd" => {
                use std::io::Read;
                let mut out = Vec::new();
                if let Ok(mut d) = zstd::stream::read::Decoder::new(data) {
                    let mut buf = [0u8; 1 << 16];
                    // Keep what decompresses before the cut (the read fails there).
                    while let Ok(n) = d.read(&mut buf) {
                        if n == 0 || out.len() as u64 + n as u64 > MAX_CHUNK {
                            break;
                        }
                        out.extend_from_slice(&buf[..n]);
                    }
                }
                std::borrow::Cow::Owned(out)
            }
            _ => return 0,
        };
        let before = self.report.messages;
        // Its end is cut: the walk stops at the first record that is cut or does not parse.
        let _ = self.chunk_records(&raw, offset);
        let n = self.report.messages - before;
        self.report.cut_chunk_messages += n;
        n
    }

    /// Handles the records in the uncompressed bytes `raw` of the chunk at `offset`, in
    /// order; the first one that is cut or does not parse ends the walk with its error (the
    /// records before it have been handled).
    fn chunk_records(&mut self, raw: &[u8], offset: u64) -> Result<(), ReadError> {
        let corrupt = |detail: String| ReadError::Corrupt {
            offset,
            opcode: 0x06,
            detail,
        };
        let mut p = 0usize;
        while p < raw.len() {
            let rest = raw.len() - p;
            let op = raw[p];
            if rest < 9 {
                return Err(corrupt(format!("chunk record at +{p} is cut")));
            }
            let len = le_u64(&raw[p + 1..]);
            if len > (rest - 9) as u64 {
                return Err(corrupt(format!(
                    "chunk record {op:#04x} at +{p} declares {len} bytes, {} remain",
                    rest - 9
                )));
            }
            let inner = &raw[p + 9..p + 9 + len as usize];
            self.record(op, inner, offset, Some(offset))
                .map_err(|e| match e {
                    ReadError::Corrupt { detail, .. } => {
                        corrupt(format!("record {op:#04x} at +{p} in the chunk: {detail}"))
                    }
                    e => e,
                })?;
            p += 9 + len as usize;
        }
        Ok(())
    }

    /// Handles one record; returns true for the footer.
    fn record(
        &mut self,
        opcode: u8,
        body: &[u8],
        offset: u64,
        chunk: Option<u64>,
    ) -> Result<bool, ReadError> {
        let corrupt = |detail: String| ReadError::Corrupt {
            offset,
            opcode,
            detail,
        };
        let rec = mcap::parse_record(opcode, body).map_err(|e| corrupt(format!("{e}")))?;
        match rec {
            Record::Header(h) => {
                self.report.profile = h.profile;
                self.report.library = h.library;
            }
            Record::Footer(_) => return Ok(chunk.is_none()),
            Record::Schema { header, data } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) if !self.by_id.contains_key(&c.id) => {
                let (schema, schema_encoding, schema_data) = match self.schemas.get(&c.schema_id) {
                    Some(s) => s.clone(),
                    None if c.schema_id == 0 => Default::default(),
                    None => {
                        return Err(corrupt(format!(
                            "channel {:?} refers to unknown schema {}",
                            c.topic, c.schema_id
                        )));
                    }
                };
                self.by_id.insert(c.id, self.report.channels.len());
                self.report.channels.push(ChannelMeta {
                    id: c.id,
                    topic: c.topic,
                    schema,
                    schema_encoding,
                    schema_data,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                });
            }
            Record::Message { header, data } => {
                let Some(&channel) = self.by_id.get(&header.channel_id) else {
                    return Err(corrupt(format!(
                        "message refers to unknown channel {}",
                        header.channel_id
                    )));
                };
                self.report.messages += 1;
                (self.visit)(
                    &self.report,
                    MessageRef {
                        channel,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: &data,
                        offset: chunk.unwrap_or(offset),
                    },
                );
            }
            Record::Chunk { header, data } => {
                if chunk.is_some() {
                    return Err(corrupt("chunk inside a chunk".into()));
                }
                if header.uncompressed_size > MAX_CHUNK {
                    return Err(corrupt(format!(
                        "chunk declares {} uncompressed bytes",
                        header.uncompressed_size
                    )));
                }
                let raw: std::borrow::Cow<[u8]> = match header.compression.as_str() {
                    "" => std::borrow::Cow::Borrowed(&data[..]),
                    "zstd" => std::borrow::Cow::Owned(
                        zstd::bulk::decompress(&data, header.uncompressed_size as usize)
                            .map_err(|e| corrupt(format!("chunk does not decompress: {e}")))?,
                    ),
                    other => return Err(corrupt(format!("unsupported compression {other:?}"))),
                };
                if raw.len() as u64 != header.uncompressed_size {
                    return Err(corrupt(format!(
                        "chunk holds {} bytes, declares {}",
                        raw.len(),
                        header.uncompressed_size
                    )));
                }
                if header.uncompressed_crc != 0 {
                    let crc = crc32fast::hash(&raw);
                    if crc != header.uncompressed_crc {
                        return Err(corrupt(format!(
                            "chunk CRC mismatch (stored {:08x}, computed {crc:08x})",
                            header.uncompressed_crc
                        )));
                    }
                }
                self.chunk_records(&raw, offset)?;
            }
            Record::Metadata(m) => self.report.metadata.push((m.name, m.metadata)),
            // MCAP lets readers skip records of opcodes they do not know, but rop writes
            // none: in a rop recording one is a damaged opcode (a chunk's, say, whose
            // messages would otherwise go missing without a word until the data section's
            // CRC, at its end, reports the damage without its place).
            Record::Unknown { .. } if self.report.profile == PROFILE => {
                return Err(corrupt("unknown record opcode (rop writes none)".into()));
            }
            _ => {}
        }
        Ok(false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{ExtMan0, Message};
    use crate::names::Qos;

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
}
