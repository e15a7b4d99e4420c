//! rop-services: the shared-memory contracts, the process runtime and the processes of rop.
//!
//! - [`msg`]: every message on the bus, as `#[repr(C)]` zero-copy types with versioned names.
//! - [`cli`]: the `rop` multi-call binary's command line; [`cmd`] holds one module per subcommand.

pub mod cli;
pub mod cmd;
