//! The `rop` command line: one subcommand per process and tool.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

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
    Run(rop_procs::launch::Args),
    /// The plant process (lockstep clock master).
    Sitl(rop_procs::ProcArgs),
    /// The adaptive autopilot process.
    Autopilot(rop_procs::ProcArgs),
    /// The trajectory interpolator process.
    Interp(rop_procs::ProcArgs),
    /// The on-line planner process.
    Planner(rop_procs::ProcArgs),
    /// The world database process.
    Wdb(rop_procs::ProcArgs),
    /// The ground station (scripted, or interactive with --interactive).
    Gcs(rop_procs::gcs::GcsArgs),
    /// Solve a planning scenario offline and print the result.
    Plan(rop_tools::plan::Args),
    /// Trim the fixed-wing plant and print the trim and its linear modes.
    Trim(rop_tools::trim::Args),
    /// Fly the plant open loop from trim with surface/throttle increments from a CSV.
    Sim(rop_tools::sim::Args),
    /// Record every service of a run into an MCAP file.
    Record(rop_record::cmd::record::Args),
    /// Publish a recording back onto the bus.
    Replay(rop_record::cmd::replay::Args),
    /// Live table of the services of a running system.
    Top(rop_record::cmd::top::Args),
    /// Carry chosen services to the other hosts of a link (Zenoh, mutual TLS), and publish
    /// what they send that this host accepts.
    Bridge(rop_bridge::Args),
    /// The datalink's set-up: `rop link certs` makes its CA and one certificate per host.
    #[command(subcommand)]
    Link(rop_bridge::LinkCommand),
    /// Print the samples of one service as JSON lines.
    Echo(rop_record::cmd::echo::Args),
    /// Summarise a recording or export a channel to CSV.
    Inspect(rop_record::cmd::inspect::Args),
    /// Measure the bus and the lockstep runtime between real processes.
    Bench(rop_bench::bus::Args),
    /// Remove what runs whose processes are all gone left in shared memory.
    Clean(rop_bus::clean::Args),
}

/// Parses the command line, runs the subcommand, and maps errors to exit codes.
pub(crate) fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing();
    let result = match cli.command {
        Command::Run(a) => rop_procs::launch::run(a),
        Command::Sitl(a) => rop_procs::sitl::run(a),
        Command::Autopilot(a) => rop_procs::autopilot::run(a),
        Command::Interp(a) => rop_procs::interp::run(a),
        Command::Planner(a) => rop_procs::planner::run(a),
        Command::Wdb(a) => rop_procs::wdb::run(a),
        Command::Gcs(a) => rop_procs::gcs::run(a),
        Command::Plan(a) => rop_tools::plan::run(a),
        Command::Trim(a) => rop_tools::trim::run(a),
        Command::Sim(a) => rop_tools::sim::run(a),
        Command::Record(a) => rop_record::cmd::record::run(a),
        Command::Replay(a) => rop_record::cmd::replay::run(a),
        Command::Top(a) => rop_record::cmd::top::run(a),
        Command::Bridge(a) => rop_bridge::run(a),
        Command::Link(c) => rop_bridge::run_link(c),
        Command::Echo(a) => rop_record::cmd::echo::run(a),
        Command::Inspect(a) => rop_record::cmd::inspect::run(a),
        Command::Bench(a) => rop_bench::bus::run(a),
        Command::Clean(a) => rop_bus::clean::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rop: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Logging goes to stderr; `RUST_LOG` selects the levels (default `warn`): a level
/// (`info`), or targets with levels (`rop_bus=debug,warn`). A value that is not a filter is
/// named in a warning and logging stays at `warn`.
fn init_tracing() {
    use tracing_subscriber::filter::{LevelFilter, Targets};
    use tracing_subscriber::prelude::*;
    let default = || Targets::new().with_default(LevelFilter::WARN);
    let (filter, bad) = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => match v.parse::<Targets>() {
            Ok(t) => (t, None),
            Err(e) => (default(), Some((v, e))),
        },
        _ => (default(), None),
    };
    // What Zenoh refuses is counted whatever is printed (the bridge reports it).
    let _ = tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
                .with_filter(filter),
        )
        .with(rop_bridge::refusals::layer())
        .try_init();
    if let Some((v, e)) = bad {
        tracing::warn!(
            "RUST_LOG={v:?} is not a log filter (level, or target=level,...): {e}; logging warnings only"
        );
    }
}
