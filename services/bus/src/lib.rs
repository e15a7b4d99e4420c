//! rop-bus: the bus and the process runtime every rop process is built on.
//!
//! - [`bus`]: a run's namespace and the typed publish/subscribe layer over iceoryx2.
//! - [`passive`]: subscribers without an event listener (publishers pay nothing for them).
//! - [`raw`]: the type-erased ports under both, and under recording, replay and the datalinks.
//! - [`discover`]: a run's services from iceoryx2's static configs; [`waiting`]: wait sets.
//! - [`clock`]: the one clock abstraction (monotonic time, sleeping, pacing).
//! - [`shutdown`]: SIGINT/SIGTERM handling shared by every loop.
//! - [`lockstep`]: the clock master and participants of deterministic runs.
//! - [`runtime`]: the tick source of every process loop, and jitter injection.
//! - [`root`]: the user's private directory of iceoryx2 files, unguessable run ids.
//! - [`health`]: dead-process detection and clean-up; [`clean`]: `rop clean`.
//! - [`link`]: the datalinks' state as a host's tools see it (ground station, `rop top`).
//! - [`cpu`]: CPU time of this process and of its children (reports, benchmarks).
//!
//! What it is not: it knows no process's job and no file format; the message types are
//! `rop-contracts`'.

pub mod bus;
pub mod clean;
pub mod clock;
pub mod cpu;
pub mod discover;
pub mod health;
pub mod link;
pub mod lockstep;
pub mod passive;
pub mod raw;
pub mod root;
pub mod runtime;
pub mod shutdown;
pub mod waiting;

/// The iceoryx2 version rop is built on, for code that needs its types (tests, tools).
pub use iceoryx2;
