//! rop-testkit: the fixtures of rop's multi-process tests, run as the `rop-fixture` binary.
//!
//! - [`selftest`]: `rop-fixture selftest`: bus and lockstep fixtures with a stable
//!   command line (seeded senders, receivers, lockstep masters and nodes).
//! - [`fixture`]: `rop-fixture record-fixture`: publishers and lockstep echoes of the
//!   recording tests.
//!
//! Not part of the product: nothing in the `rop` binary depends on it.

#![forbid(unsafe_code)]

pub mod fixture;
pub mod selftest;
