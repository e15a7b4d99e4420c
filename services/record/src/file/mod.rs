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

mod read;
mod write;

pub use read::{ChannelMeta, MessageRef, ReadError, ReadReport, read_bytes, read_file};
pub use write::{Compression, PROFILE, RecordingWriter, WRITE_BUFFER, WriteError};

#[cfg(test)]
mod tests;
