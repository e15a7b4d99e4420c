//! The datagram: its layout, the [`Encoder`] that cuts a sample into datagrams and
//! [`decode`], which checks one datagram and borrows it as a [`Frame`].
//!
//! # Layout
//!
//! Every datagram is a fixed header of [`HEADER_LEN`] (92) bytes followed by the service
//! name, the type name and the fragment's data. All integers are little endian.
//!
//! | offset | size | field          | meaning                                                    |
//! |-------:|-----:|----------------|------------------------------------------------------------|
//! |      0 |    4 | `magic`        | `b"ROPB"` ([`MAGIC`])                                      |
//! |      4 |    1 | `version`      | [`VERSION`] (1)                                            |
//! |      5 |    1 | `flags`        | 0 (anything else is refused)                               |
//! |      6 |    2 | `index`        | fragment index, `< count`                                  |
//! |      8 |    2 | `count`        | fragments of this sample, `≥ 1`                            |
//! |     10 |    1 | `service_len`  | service name length, 1..=255                               |
//! |     11 |    1 | `type_name_len`| type name length, 1..=255                                  |
//! |     12 |    4 | `crc32`        | CRC-32 (IEEE) of the whole datagram, this field taken as 0 |
//! |     16 |    8 | `link_seq`     | per-encoder datagram counter, from 0, +1 per datagram      |
//! |     24 |    8 | `seq`          | sample header: sequence number                             |
//! |     32 |    8 | `tick`         | sample header: tick                                        |
//! |     40 |    8 | `time_ns`      | sample header: time, ns                                    |
//! |     48 |    8 | `source`       | sample header: source id                                   |
//! |     56 |    4 | `qos.history`  | QoS: history size                                          |
//! |     60 |    4 | `qos.buffer`   | QoS: subscriber buffer size                                |
//! |     64 |    4 | `qos.publishers` | QoS: max publishers                                      |
//! |     68 |    4 | `qos.subscribers` | QoS: max subscribers                                    |
//! |     72 |    4 | `qos.nodes`    | QoS: max nodes                                             |
//! |     76 |    4 | `payload_len`  | full payload size, `≤ MAX_PAYLOAD`                         |
//! |     80 |    4 | `carried_len`  | payload bytes carried (trailing zeros cut), `≤ payload_len`|
//! |     84 |    4 | `offset`       | where this fragment's data goes in the payload             |
//! |     88 |    4 | `data_len`     | this fragment's data length                                |
//! |     92 |    n | `service`      | service name, UTF-8                                        |
//! |  92+n  |    m | `type_name`    | type name, UTF-8                                           |
//! | 92+n+m |    d | `data`         | payload bytes `offset..offset + d`                         |
//!
//! The datagram ends right after `data`: nothing may follow.
//!
//! # Placement
//!
//! The encoder cuts the carried bytes `[0, carried_len)` into pieces of equal size (the room
//! an MTU leaves after the header and the names), the last one shorter. [`decode`] holds
//! every fragment to what any placement must satisfy: its data lies within
//! `[0, carried_len)`, fragment 0 starts at 0, the last fragment ends at `carried_len`, a
//! fragment carries data unless the sample carries none (`carried_len == 0`, and then it is
//! the only fragment). The [`Assembler`](crate::Assembler) checks the rest across fragments.

/// First four bytes of every datagram.
pub const MAGIC: [u8; 4] = *b"ROPB";
/// Version of the layout described in this module.
pub const VERSION: u8 = 1;
/// Default largest datagram (bytes), safe under a 1500-byte Ethernet/radio MTU.
pub const DEFAULT_MTU: usize = 1200;
/// Smallest datagram size an Encoder accepts.
pub const MIN_MTU: usize = 256;
/// Largest datagram size an Encoder accepts (UDP's limit).
pub const MAX_MTU: usize = 65_507;
/// Longest service or type name carried (bytes).
pub const MAX_NAME: usize = 255;
/// Largest payload carried (bytes): 1 MiB.
pub const MAX_PAYLOAD: usize = 1 << 20;
/// Size of the fixed part of a datagram, before the names and the data.
pub const HEADER_LEN: usize = 92;

/// Byte offsets of the fixed fields (see the module's table).
mod at {
    pub const FLAGS: usize = 5;
    pub const INDEX: usize = 6;
    pub const COUNT: usize = 8;
    pub const SERVICE_LEN: usize = 10;
    pub const TYPE_NAME_LEN: usize = 11;
    pub const CRC: usize = 12;
    pub const PAYLOAD_LEN: usize = 76;
    pub const CARRIED_LEN: usize = 80;
    pub const OFFSET: usize = 84;
    pub const DATA_LEN: usize = 88;
}

/// The rop sample header as carried (mirrors rop's `Header`: seq, tick, time_ns, source).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
pub struct SampleHeader {
    /// Per-publisher sequence number.
    pub seq: u64,
    /// Tick in which the sample was published.
    pub tick: u64,
    /// Time of publication, ns.
    pub time_ns: u64,
    /// Stable id of the publishing process.
    pub source: u64,
}

/// The service's QoS as the sending side has it (so the receiving side can create it alike).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct WireQos {
    /// History size.
    pub history: u32,
    /// Subscriber buffer size.
    pub buffer: u32,
    /// Most publishers.
    pub publishers: u32,
    /// Most subscribers.
    pub subscribers: u32,
    /// Most nodes.
    pub nodes: u32,
}

/// One sample to send.
#[derive(Clone, Copy, Debug)]
pub struct Sample<'a> {
    /// Service name.
    pub service: &'a str,
    /// Type name of the payload.
    pub type_name: &'a str,
    /// The service's QoS.
    pub qos: WireQos,
    /// The sample's header.
    pub header: SampleHeader,
    /// The payload, full length.
    pub payload: &'a [u8],
}

/// What is wrong with a datagram, a sample to send or a fragment to assemble.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// The datagram ends inside a field (or inside the bytes a length field announces).
    #[error(
        "datagram truncated: field `{field}` at offset {offset} needs {need} bytes, {have} left"
    )]
    Truncated {
        /// The field that does not fit.
        field: &'static str,
        /// Where it starts.
        offset: usize,
        /// Bytes it needs.
        need: usize,
        /// Bytes left in the datagram from `offset`.
        have: usize,
    },
    /// The first four bytes are not [`MAGIC`].
    #[error("bad magic: field `magic` at offset 0 is {found:02x?}, expected \"ROPB\"")]
    BadMagic {
        /// The four bytes found.
        found: [u8; 4],
    },
    /// The version byte is not [`VERSION`].
    #[error(
        "unsupported version: field `version` at offset 4 is {found}, this build reads {VERSION}"
    )]
    Version {
        /// The version found.
        found: u8,
    },
    /// The CRC-32 does not match the datagram's contents.
    #[error(
        "checksum mismatch: field `crc32` at offset 12 holds {stored:#010x}, the datagram hashes to {computed:#010x}"
    )]
    Checksum {
        /// The CRC in the datagram.
        stored: u32,
        /// The CRC of the datagram as received.
        computed: u32,
    },
    /// A field holds a value the layout does not allow (bad UTF-8, index ≥ count,
    /// inconsistent lengths, nonzero flags...).
    #[error("invalid datagram: field `{field}` at offset {offset}: {problem}")]
    Invalid {
        /// The offending field.
        field: &'static str,
        /// Its offset in the datagram.
        offset: usize,
        /// What is wrong with it.
        problem: String,
    },
    /// Bytes follow the data.
    #[error("datagram has {extra} bytes left over after its end at offset {offset}")]
    TrailingBytes {
        /// Where the datagram should end.
        offset: usize,
        /// Bytes after it.
        extra: usize,
    },
    /// The MTU is outside `MIN_MTU..=MAX_MTU`, or too small for a sample's names.
    #[error(
        "mtu {mtu} is unusable: it must lie within {MIN_MTU}..={MAX_MTU} and leave room for the {HEADER_LEN}-byte header, the names and data"
    )]
    Mtu {
        /// The MTU asked for.
        mtu: usize,
    },
    /// A service or type name is empty or longer than [`MAX_NAME`].
    #[error("field `{field}` is {len} bytes long: it must be 1..={MAX_NAME} bytes")]
    NameTooLong {
        /// `service` or `type_name`.
        field: &'static str,
        /// Its length.
        len: usize,
    },
    /// The payload is larger than [`MAX_PAYLOAD`].
    #[error("field `payload` is {len} bytes long: at most {MAX_PAYLOAD} bytes are carried")]
    PayloadTooLarge {
        /// Its length.
        len: usize,
    },
    /// The sample would need more than `u16::MAX` fragments at this MTU.
    #[error("field `count`: the sample needs {needed} fragments, at most 65535 are carried")]
    TooManyFragments {
        /// Fragments needed.
        needed: usize,
    },
    /// A fragment disagrees with earlier fragments of the same sample; the partial sample
    /// was dropped.
    #[error(
        "fragment disagrees with earlier fragments of its sample on field `{field}`; the partial sample is dropped"
    )]
    Mismatch {
        /// The field that disagrees (`type_name`, `qos`, `header`, `payload_len`,
        /// `carried_len`, `count`, `index`, `offset`, `data`).
        field: &'static str,
    },
}

/// One decoded datagram (borrows it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Per-encoder datagram counter, starts at 0, +1 per datagram: lets a receiver count
    /// lost datagrams.
    pub link_seq: u64,
    /// Service name.
    pub service: &'a str,
    /// Type name.
    pub type_name: &'a str,
    /// The service's QoS on the sending side.
    pub qos: WireQos,
    /// The sample's header.
    pub header: SampleHeader,
    /// Full payload size of the sample.
    pub payload_len: u32,
    /// Bytes actually carried over all fragments (payload_len minus trailing zeros).
    pub carried_len: u32,
    /// Fragment index, `< count`.
    pub index: u16,
    /// Fragments of this sample, `≥ 1`.
    pub count: u16,
    /// Where `data` goes in the payload.
    pub offset: u32,
    /// This fragment's bytes: `offset + data.len() ≤ carried_len`.
    pub data: &'a [u8],
}

/// Splits samples into datagrams.
#[derive(Clone, Debug)]
pub struct Encoder {
    mtu: usize,
    link_seq: u64,
}

/// How one sample is cut, all lengths checked and converted.
struct Plan {
    service_len: u8,
    type_name_len: u8,
    payload_len: u32,
    carried_len: u32,
    chunk: usize,
    count: u16,
}

impl Encoder {
    /// An encoder whose datagrams are at most `mtu` bytes.
    ///
    /// Errors: [`WireError::Mtu`] if mtu is outside `MIN_MTU..=MAX_MTU`.
    pub fn new(mtu: usize) -> Result<Self, WireError> {
        if !(MIN_MTU..=MAX_MTU).contains(&mtu) {
            return Err(WireError::Mtu { mtu });
        }
        Ok(Self { mtu, link_seq: 0 })
    }

    /// Largest datagram this encoder writes.
    pub fn mtu(&self) -> usize {
        self.mtu
    }

    /// The `link_seq` the next datagram will carry.
    pub fn next_link_seq(&self) -> u64 {
        self.link_seq
    }

    /// Appends the datagrams of one sample to `out` (each a complete datagram ≤ mtu bytes)
    /// and returns how many.
    ///
    /// The payload's trailing zero bytes are not sent (the receiver zero-fills up to the full
    /// length, so the round trip is bit for bit). A sample whose payload is all zeros still
    /// yields one datagram. On an error nothing is appended and no link sequence is used.
    ///
    /// Errors: [`WireError::NameTooLong`] (a name empty or longer than [`MAX_NAME`]),
    /// [`WireError::PayloadTooLarge`], [`WireError::TooManyFragments`], [`WireError::Mtu`]
    /// if the names leave no room for data in one datagram.
    pub fn encode(&mut self, s: &Sample<'_>, out: &mut Vec<Vec<u8>>) -> Result<usize, WireError> {
        let plan = self.plan(s)?;
        let carried = s.payload.get(..plan.carried_len as usize).unwrap_or(&[]);
        out.reserve(usize::from(plan.count));
        if carried.is_empty() {
            out.push(self.datagram(s, &plan, 0, 0, &[]));
        } else {
            for (index, data) in (0u16..).zip(carried.chunks(plan.chunk)) {
                let offset = usize::from(index) * plan.chunk;
                // offset < carried_len ≤ MAX_PAYLOAD, so it fits.
                out.push(self.datagram(s, &plan, index, offset as u32, data));
            }
        }
        Ok(usize::from(plan.count))
    }

    /// Checks the sample against the limits and works out the cut.
    fn plan(&self, s: &Sample<'_>) -> Result<Plan, WireError> {
        let service_len = name_len("service", s.service)?;
        let type_name_len = name_len("type_name", s.type_name)?;
        let payload_len = u32::try_from(s.payload.len())
            .ok()
            .filter(|&n| n as usize <= MAX_PAYLOAD)
            .ok_or(WireError::PayloadTooLarge {
                len: s.payload.len(),
            })?;
        let fixed = HEADER_LEN + usize::from(service_len) + usize::from(type_name_len);
        let chunk = self.mtu.saturating_sub(fixed);
        if chunk == 0 {
            return Err(WireError::Mtu { mtu: self.mtu });
        }
        let carried = carried_len(s.payload);
        let needed = carried.div_ceil(chunk).max(1);
        let count = u16::try_from(needed).map_err(|_| WireError::TooManyFragments { needed })?;
        Ok(Plan {
            service_len,
            type_name_len,
            payload_len,
            carried_len: carried as u32, // ≤ payload_len
            chunk,
            count,
        })
    }

    /// One complete datagram, sealed; uses the next link sequence.
    fn datagram(
        &mut self,
        s: &Sample<'_>,
        p: &Plan,
        index: u16,
        offset: u32,
        data: &[u8],
    ) -> Vec<u8> {
        let mut d =
            Vec::with_capacity(HEADER_LEN + s.service.len() + s.type_name.len() + data.len());
        d.extend_from_slice(&MAGIC);
        d.push(VERSION);
        d.push(0); // flags
        d.extend_from_slice(&index.to_le_bytes());
        d.extend_from_slice(&p.count.to_le_bytes());
        d.push(p.service_len);
        d.push(p.type_name_len);
        d.extend_from_slice(&[0; 4]); // crc32, sealed below
        d.extend_from_slice(&self.link_seq.to_le_bytes());
        for v in [
            s.header.seq,
            s.header.tick,
            s.header.time_ns,
            s.header.source,
        ] {
            d.extend_from_slice(&v.to_le_bytes());
        }
        let q = s.qos;
        let data_len = data.len() as u32; // ≤ chunk < mtu
        for v in [
            q.history,
            q.buffer,
            q.publishers,
            q.subscribers,
            q.nodes,
            p.payload_len,
            p.carried_len,
            offset,
            data_len,
        ] {
            d.extend_from_slice(&v.to_le_bytes());
        }
        d.extend_from_slice(s.service.as_bytes());
        d.extend_from_slice(s.type_name.as_bytes());
        d.extend_from_slice(data);
        let crc = crc(&d);
        if let Some(field) = d.get_mut(at::CRC..at::CRC + 4) {
            field.copy_from_slice(&crc.to_le_bytes());
        }
        self.link_seq = self.link_seq.wrapping_add(1);
        d
    }
}

/// A name's length, checked: 1..=MAX_NAME bytes.
fn name_len(field: &'static str, name: &str) -> Result<u8, WireError> {
    u8::try_from(name.len())
        .ok()
        .filter(|&n| n > 0)
        .ok_or(WireError::NameTooLong {
            field,
            len: name.len(),
        })
}

/// Payload length without its trailing zero bytes.
fn carried_len(payload: &[u8]) -> usize {
    // Whole zero blocks first (vectorizes), then the bytes of the last block in use.
    let zero_blocks = payload
        .rchunks_exact(32)
        .take_while(|block| block.iter().fold(0, |acc, &b| acc | b) == 0)
        .count();
    let used = payload
        .get(..payload.len() - 32 * zero_blocks)
        .unwrap_or(&[]);
    used.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1)
}

/// CRC-32 of a datagram with its `crc32` field taken as zero.
fn crc(datagram: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    let (head, rest) = datagram.split_at(datagram.len().min(at::CRC));
    h.update(head);
    h.update(&[0; 4]);
    h.update(rest.get(4..).unwrap_or(&[]));
    h.finalize()
}

/// Reads fields front to back, naming the field that does not fit.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    fn take(&mut self, field: &'static str, need: usize) -> Result<&'a [u8], WireError> {
        let rest = self.buf.get(self.pos..).unwrap_or(&[]);
        let bytes = rest.get(..need).ok_or(WireError::Truncated {
            field,
            offset: self.pos,
            need,
            have: rest.len(),
        })?;
        self.pos += need;
        Ok(bytes)
    }

    fn array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], WireError> {
        let at = self.pos;
        let bytes = self.take(field, N)?;
        <[u8; N]>::try_from(bytes).map_err(|_| WireError::Truncated {
            field,
            offset: at,
            need: N,
            have: bytes.len(),
        })
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, WireError> {
        Ok(u8::from_le_bytes(self.array(field)?))
    }

    fn u16(&mut self, field: &'static str) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.array(field)?))
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }

    fn u64(&mut self, field: &'static str) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }

    /// Refuses bytes left over.
    fn finish(&self) -> Result<(), WireError> {
        match self.buf.len().saturating_sub(self.pos) {
            0 => Ok(()),
            extra => Err(WireError::TrailingBytes {
                offset: self.pos,
                extra,
            }),
        }
    }
}

/// Decodes and validates one datagram: magic, version, the datagram's size against every
/// length it announces, CRC-32, then every field (see the module docs).
///
/// Never panics: any input gives a [`Frame`] or an error naming the field and its offset.
pub fn decode(datagram: &[u8]) -> Result<Frame<'_>, WireError> {
    let mut r = Reader::new(datagram);
    let magic = r.array::<4>("magic")?;
    if magic != MAGIC {
        return Err(WireError::BadMagic { found: magic });
    }
    let version = r.u8("version")?;
    if version != VERSION {
        return Err(WireError::Version { found: version });
    }
    let flags = r.u8("flags")?;
    let index = r.u16("index")?;
    let count = r.u16("count")?;
    let service_len = r.u8("service_len")?;
    let type_name_len = r.u8("type_name_len")?;
    let stored = r.u32("crc32")?;
    let link_seq = r.u64("link_seq")?;
    let header = SampleHeader {
        seq: r.u64("seq")?,
        tick: r.u64("tick")?,
        time_ns: r.u64("time_ns")?,
        source: r.u64("source")?,
    };
    let qos = WireQos {
        history: r.u32("qos.history")?,
        buffer: r.u32("qos.buffer")?,
        publishers: r.u32("qos.publishers")?,
        subscribers: r.u32("qos.subscribers")?,
        nodes: r.u32("qos.nodes")?,
    };
    let payload_len = r.u32("payload_len")?;
    let carried_len = r.u32("carried_len")?;
    let offset = r.u32("offset")?;
    let data_len = r.u32("data_len")?;
    let service_at = r.pos;
    let service = r.take("service", usize::from(service_len))?;
    let type_name_at = r.pos;
    let type_name = r.take("type_name", usize::from(type_name_len))?;
    let data = r.take("data", usize::try_from(data_len).unwrap_or(usize::MAX))?;
    r.finish()?;
    let computed = crc(datagram);
    if stored != computed {
        return Err(WireError::Checksum { stored, computed });
    }
    if flags != 0 {
        return Err(invalid(
            "flags",
            at::FLAGS,
            format!("is {flags:#04x}, must be 0"),
        ));
    }
    let frame = Frame {
        link_seq,
        service: utf8("service", service_at, service)?,
        type_name: utf8("type_name", type_name_at, type_name)?,
        qos,
        header,
        payload_len,
        carried_len,
        index,
        count,
        offset,
        data,
    };
    validate(&frame)?;
    Ok(frame)
}

/// A name as UTF-8; `at` is where its bytes start in the datagram.
fn utf8<'a>(field: &'static str, at: usize, bytes: &'a [u8]) -> Result<&'a str, WireError> {
    std::str::from_utf8(bytes).map_err(|e| WireError::Invalid {
        field,
        offset: at + e.valid_up_to(),
        problem: format!("not UTF-8 ({e})"),
    })
}

fn invalid(field: &'static str, offset: usize, problem: String) -> WireError {
    WireError::Invalid {
        field,
        offset,
        problem,
    }
}

/// Checks a frame's fields against each other (what [`decode`] checks past the layout and
/// the checksum; the [`Assembler`](crate::Assembler) checks frames built by hand the same way).
pub(crate) fn validate(f: &Frame<'_>) -> Result<(), WireError> {
    for (field, at, name) in [
        ("service_len", at::SERVICE_LEN, f.service),
        ("type_name_len", at::TYPE_NAME_LEN, f.type_name),
    ] {
        if name.is_empty() || name.len() > MAX_NAME {
            let problem = format!("is {}, must be 1..={MAX_NAME}", name.len());
            return Err(invalid(field, at, problem));
        }
    }
    if f.count == 0 {
        return Err(invalid(
            "count",
            at::COUNT,
            "is 0, must be at least 1".into(),
        ));
    }
    if f.index >= f.count {
        let problem = format!("is {}, must be below count {}", f.index, f.count);
        return Err(invalid("index", at::INDEX, problem));
    }
    if f.payload_len as usize > MAX_PAYLOAD {
        let problem = format!("is {}, at most {MAX_PAYLOAD} is carried", f.payload_len);
        return Err(invalid("payload_len", at::PAYLOAD_LEN, problem));
    }
    if f.carried_len > f.payload_len {
        let problem = format!("is {}, above payload_len {}", f.carried_len, f.payload_len);
        return Err(invalid("carried_len", at::CARRIED_LEN, problem));
    }
    validate_placement(f)
}

/// Checks where the fragment's data goes (see "Placement" in the module docs).
fn validate_placement(f: &Frame<'_>) -> Result<(), WireError> {
    let carried = u64::from(f.carried_len);
    let end = u64::from(f.offset) + f.data.len() as u64;
    if end > carried {
        let problem = format!(
            "offset {} + data_len {} = {end} overruns carried_len {carried}",
            f.offset,
            f.data.len()
        );
        return Err(invalid("data_len", at::DATA_LEN, problem));
    }
    if f.data.is_empty() != (carried == 0) {
        let problem = format!(
            "is {} with carried_len {carried}: a fragment carries data unless the sample carries none",
            f.data.len()
        );
        return Err(invalid("data_len", at::DATA_LEN, problem));
    }
    if carried == 0 && f.count != 1 {
        let problem = format!("is {}, a sample carrying no data has 1 fragment", f.count);
        return Err(invalid("count", at::COUNT, problem));
    }
    if f.index == 0 && f.offset != 0 {
        let problem = format!("is {} in fragment 0, which starts at 0", f.offset);
        return Err(invalid("offset", at::OFFSET, problem));
    }
    if f.index + 1 == f.count && end != carried {
        let problem = format!("last fragment ends at {end}, not at carried_len {carried}");
        return Err(invalid("data_len", at::DATA_LEN, problem));
    }
    Ok(())
}
