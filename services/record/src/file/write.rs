//! The recording's writer, on top of the `mcap` crate.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{self};

use crate::codec::{Codec, Encoding};
use crate::live::ServiceInfo;
use rop_contracts::msg::Header;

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
    Codec(#[from] crate::codec::CodecError),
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
                <Header as rop_contracts::msg::Message>::TYPE_NAME.to_owned(),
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
