//! The checking reader: every record walked with its byte offset, every CRC checked, damage
//! reported where it is and everything before it kept.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use mcap::records::Record;

use super::write::PROFILE;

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
    /// The QoS stored in the channel metadata (defaults of a stream where absent). A value
    /// that is not a count, or outside rop's range ([`rop_contracts::names::Qos::check`]),
    /// is an error naming the channel and the key: replay never makes a service with it.
    pub fn qos(&self) -> Result<rop_contracts::names::Qos, String> {
        let d = rop_contracts::names::Qos::stream(8);
        let get = |k: &str, dflt: usize| match self.metadata.get(k) {
            None => Ok(dflt),
            Some(v) => v
                .parse()
                .map_err(|_| format!("channel {:?}: {k} = {v:?} is not a count", self.topic)),
        };
        let q = rop_contracts::names::Qos {
            history: get("rop.qos.history", d.history)?,
            buffer: get("rop.qos.buffer", d.buffer)?,
            publishers: get("rop.qos.publishers", d.publishers)?,
            subscribers: get("rop.qos.subscribers", d.subscribers)?,
            nodes: get("rop.qos.nodes", d.nodes)?,
        };
        q.check()
            .map_err(|e| format!("channel {:?}: rop.qos.{e}", self.topic))?;
        Ok(q)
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

pub(super) fn le_u64(b: &[u8]) -> u64 {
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
                    "zstd" => {
                        // Streamed, not into a buffer of the declared size: memory grows
                        // with what really decompresses, whatever the header claims.
                        use std::io::Read;
                        let mut out = Vec::new();
                        zstd::stream::read::Decoder::with_buffer(&data[..])
                            .and_then(|d| {
                                d.take(header.uncompressed_size + 1).read_to_end(&mut out)
                            })
                            .map_err(|e| corrupt(format!("chunk does not decompress: {e}")))?;
                        std::borrow::Cow::Owned(out)
                    }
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
