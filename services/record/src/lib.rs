//! rop-record: recording, replay and live introspection of a run's bus, in MCAP.
//!
//! - [`live`]: discovering a run's services from iceoryx2's static configs and opening them
//!   by type name (type-erased subscribers, and publishers that keep the recorded header).
//! - [`codec`]: a recorded message as CDR (default: header + exact bytes, a ROS 2 message
//!   Foxglove decodes field by field) or JSON (header, payload, exact bytes), and its schema.
//! - [`ros2`]: the ROS 2 message definition of each type, checked to be its bytes in CDR.
//! - [`file`](mod@file): the MCAP writer (on the `mcap` crate) and a reader that names the byte offset
//!   of any damage and keeps everything before it.
//! - [`recorder`]: the [`Recorder`] core (discover, drain, canonical order, SHA-256, write)
//!   and its lockstep and real-time loops.
//! - [`cmd`]: the commands `rop record`, `replay`, `inspect`, `echo` and `top`.
//! - [`analyze`]: counts, spans, gaps and the hash recomputed from a file (`rop inspect`).
//!
//! What this is not: a general MCAP toolkit. It writes one layout (`ros2msg` schemas and
//! CDR messages, or `--encoding json`: JSON schemas and JSON messages) and reads back what
//! it, or any MCAP writer of that layout using uncompressed or zstd chunks, wrote.
//!
//! ## Embedding in `rop run`
//! `rop run` records by default (`--no-record` turns it off): it starts
//! `rop record --run RUN --slot N --await-slots N --out DIR/run.mcap --summary
//! DIR/record.json` with the other processes, as a separate process (its own failure
//! domain) and lagging lockstep participant N (woken every 16 ticks, at most 32 behind:
//! off the per-tick path); in real time, the same without `--slot`. The recorder drains,
//! orders, encodes, hashes and writes on one thread, with uncompressed chunks in lockstep
//! (where its CPU time is the run's wall time) and zstd in real time. The same loop is available in-process as [`Recorder::new`] +
//! [`Recorder::run_lockstep`] (or [`Recorder::run_realtime`]).

#![forbid(unsafe_code)]

pub mod analyze;
pub mod cmd;
pub mod codec;
pub mod file;
pub mod live;
pub mod recorder;
pub mod ros2;
pub mod watch;

pub use codec::{Codec, Encoding};
pub use file::{Compression, ReadError, ReadReport, RecordingWriter, read_bytes, read_file};
pub use recorder::{RecordError, Recorder, RecorderOptions, Summary};
