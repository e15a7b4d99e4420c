//! rop-bench: `rop bench`, measurements between real processes.
//!
//! - [`bus`]: one-way latency (rop's typed layer, raw iceoryx2, UDP, through two bridges;
//!   event and polling) and lockstep throughput.
//! - [`record`]: what recording costs a lockstep run, side by side with `--no-record`.
//! - [`wire`]: the type-checked one-datagram frame of the UDP baseline.
//! - [`stats`]: medians and quantiles.

#![forbid(unsafe_code)]

pub mod bus;
pub mod record;
pub mod stats;
pub mod wire;
