//! rop-services: the shared-memory contracts, the process runtime and the processes of rop.
//!
//! - [`msg`]: every message on the bus, as `#[repr(C)]` zero-copy types with versioned names.
//! - [`names`]: every service (name, type, QoS) in one place.
//! - [`bus`]: a run's namespace and the typed publish/subscribe layer over iceoryx2.
//! - [`clock`]: the one clock abstraction (monotonic time, sleeping, pacing).
//! - [`lockstep`]: the clock master and participants of deterministic runs.
//! - [`runtime`]: shutdown handling, the tick source of every process loop, jitter injection.
//! - [`health`]: dead-process detection and clean-up.
//! - [`link`]: the datalinks' state as a host's tools see it (ground station, `rop top`).
//! - [`cpu`]: CPU time of this process and of its children (reports, benchmarks).
//! - [`mission`]: closed-loop scenarios and the world model.
//! - [`procs`]: the processes of a run (sitl, autopilot, interp, planner, wdb, gcs).
//! - [`report`]: the plots of a run.
//! - [`wire`]: the type-checked one-datagram frame of `rop bench bus`'s UDP baseline (the
//!   datalink's fragmenting wire form is `rop-bridge`'s).
//! - [`cli`]: the `rop` multi-call binary's command line; [`cmd`] holds one module per subcommand.

pub mod bus;
pub mod cli;
pub mod clock;
pub mod cmd;
pub mod cpu;
pub mod health;
pub mod link;
pub mod lockstep;
pub mod mission;
pub mod msg;
pub mod names;
pub mod procs;
pub mod record;
pub mod report;
pub mod runtime;
pub mod wire;

/// The iceoryx2 version rop is built on, for code that needs its types (tests, tools).
pub use iceoryx2;
