//! One module per `rop` subcommand; each exposes an `Args` (clap) and `run(args)`.

pub mod bench;
pub mod plan;
pub mod selftest;
pub mod sim;
pub mod trim;
