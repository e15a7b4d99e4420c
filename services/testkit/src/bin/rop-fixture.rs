//! `rop-fixture`: the test fixtures rop's multi-process tests start (not part of the product).

#![forbid(unsafe_code)]

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// rop-fixture: processes with a stable command line for rop's multi-process tests.
#[derive(Debug, Parser)]
#[command(name = "rop-fixture", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Bus and lockstep fixtures.
    Selftest(rop_testkit::selftest::Args),
    /// Fixtures of the recording tests.
    RecordFixture(rop_testkit::fixture::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Selftest(a) => rop_testkit::selftest::run(a),
        Command::RecordFixture(a) => rop_testkit::fixture::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rop-fixture: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
