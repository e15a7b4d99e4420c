//! One module per `rop` subcommand; each exposes an `Args` (clap) and `run(args)`.

pub mod bench;
pub mod bench_record;
pub mod bridge;
pub mod clean;
pub mod echo;
pub mod inspect;
pub mod plan;
pub mod record;
pub mod replay;
pub mod run;
pub mod selftest;
pub mod sim;
pub mod top;
pub mod trim;
