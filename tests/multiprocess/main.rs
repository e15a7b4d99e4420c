//! rop's multi-process tests: each starts real `rop` processes (and `rop-fixture`, the test
//! fixtures), uses a run id of its own, bounds every child in time and checks that nothing
//! of its run is left in shared memory.
//!
//! One test binary for all of them: the tests of every area run side by side (the
//! real-time flights, which mostly wait, next to the planner's CPU-bound checks), and the
//! workspace links one test binary instead of one per file.
//!
//! The test harness starts tests in the order of their names: `across_hosts`, a real-time
//! flight of several minutes that mostly waits, sorts first, so it runs next to the others
//! instead of alone after them.

mod common;

mod across_hosts;
mod bridge;
mod bus;
mod closed_loop;
mod link_client;
mod link_replay;
mod link_restart;
mod link_security;
mod link_serial;
mod planner_reference;
mod record;
