//! The `rop` command line: one subcommand per process and tool.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

use crate::cmd;

/// rop: zero-copy shared-memory real-time planning middleware for autonomous fixed-wing aircraft.
#[derive(Debug, Parser)]
#[command(name = "rop", version, about, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a whole closed-loop scenario (default: the built-in flight demonstration).
    Run(cmd::run::Args),
    /// The plant process (lockstep clock master).
    Sitl(crate::procs::ProcArgs),
    /// The adaptive autopilot process.
    Autopilot(crate::procs::ProcArgs),
    /// The trajectory interpolator process.
    Interp(crate::procs::ProcArgs),
    /// The on-line planner process.
    Planner(crate::procs::ProcArgs),
    /// The world database process.
    Wdb(crate::procs::ProcArgs),
    /// The ground station (scripted, or interactive with --interactive).
    Gcs(crate::procs::gcs::GcsArgs),
    /// Solve a planning scenario offline and print the result.
    Plan(cmd::plan::Args),
    /// Trim the fixed-wing plant and print the trim and its linear modes.
    Trim(cmd::trim::Args),
    /// Fly the plant open loop from trim with surface/throttle increments from a CSV.
    Sim(cmd::sim::Args),
    /// Record every service of a run into an MCAP file.
    Record(cmd::record::Args),
    /// Publish a recording back onto the bus.
    Replay(cmd::replay::Args),
    /// Live table of the services of a running system.
    Top(cmd::top::Args),
    /// Carry chosen services to a peer bridge on another host (UDP), and publish what it sends.
    Bridge(cmd::bridge::Args),
    /// Print the samples of one service as JSON lines.
    Echo(cmd::echo::Args),
    /// Summarise a recording or export a channel to CSV.
    Inspect(cmd::inspect::Args),
    /// Measure the bus and the lockstep runtime between real processes.
    Bench(cmd::bench::Args),
    /// Remove what runs whose processes are all gone left in shared memory.
    Clean(cmd::clean::Args),
    /// Test fixtures started by the multi-process tests and benchmarks.
    #[command(hide = true)]
    Selftest(cmd::selftest::Args),
    /// Test fixtures of the recording tests.
    #[command(hide = true)]
    RecordFixture(cmd::record::fixture::Args),
}

/// Parses the command line, runs the subcommand, and maps errors to exit codes.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing();
    let result = match cli.command {
        Command::Run(a) => cmd::run::run(a),
        Command::Sitl(a) => crate::procs::sitl::run(a),
        Command::Autopilot(a) => crate::procs::autopilot::run(a),
        Command::Interp(a) => crate::procs::interp::run(a),
        Command::Planner(a) => crate::procs::planner::run(a),
        Command::Wdb(a) => crate::procs::wdb::run(a),
        Command::Gcs(a) => crate::procs::gcs::run(a),
        Command::Plan(a) => cmd::plan::run(a),
        Command::Trim(a) => cmd::trim::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Record(a) => cmd::record::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Top(a) => cmd::top::run(a),
        Command::Bridge(a) => cmd::bridge::run(a),
        Command::Echo(a) => cmd::echo::run(a),
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Clean(a) => cmd::clean::run(a),
        Command::Selftest(a) => cmd::selftest::run(a),
        Command::RecordFixture(a) => cmd::record::fixture::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rop: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Logging goes to stderr; `RUST_LOG` selects the level (default `warn`).
fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
