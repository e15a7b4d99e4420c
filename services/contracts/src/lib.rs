//! rop-contracts: what the processes of a run agree on, and nothing else.
//!
//! - [`msg`]: every message on the bus, as `#[repr(C)]` zero-copy types with versioned
//!   names, one file per direction of flow, each with the `check` a process applies
//!   before acting on a sample.
//! - [`names`]: every service (name, type, QoS) in one place, so creator and opener agree.
//!
//! What it is not: no IPC, no I/O. The bus that carries these types is `rop-bus`.

pub mod msg;
pub mod names;
