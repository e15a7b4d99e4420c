//! `rop clean`: removes what runs whose processes are all gone left in shared memory.
//!
//! A run's processes clean up after themselves, and the survivors of a run clean up after
//! a process that died. When a whole run is killed (every process, launcher included),
//! nobody is left to do it: its files stay in `/dev/shm` and under iceoryx2's root until
//! the machine restarts. `rop clean` finds those runs and removes their files through
//! iceoryx2's own clean-up of dead nodes first (ports, connections, node directories), then
//! the run's remaining files.
//!
//! A run is found through its iceoryx2 management segment (one per run, in `/dev/shm`).
//! A run with a live process is never touched. Without `--run`, a run whose newest file is
//! younger than [`SETTLE`] is left alone too (it may be starting: its processes create
//! files before their nodes exist). Files of another run whose id extends this one's
//! (`a_b` and `a`: `rop_a_b_…` starts with `rop_a_`) are never counted as this run's
//! ([`health::owned_by`]).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use serde::Serialize;

use crate::bus::{BusError, RunId, iox_root};
use crate::health;

/// Without `--run`, runs whose newest file is younger than this are left alone.
pub const SETTLE: Duration = Duration::from_secs(10);

/// The file-name ending of a run's iceoryx2 management segment (iceoryx2 0.10).
const MGMT_SUFFIX: &str = ".global_mgmt";

/// Arguments of `rop clean`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Only this run (repeatable). Default: every run found whose processes are all gone.
    #[arg(long)]
    pub run: Vec<String>,
    /// List what would be removed; remove nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Print one JSON object instead of a line per run.
    #[arg(long)]
    pub json: bool,
}

/// What `rop clean` did to one run.
#[derive(Clone, Debug, Default, Serialize, PartialEq, Eq)]
pub struct RunReport {
    /// Run id.
    pub run: String,
    /// Files the run had.
    pub files: usize,
    /// Live processes (node names): the run was left alone.
    pub alive: Vec<String>,
    /// Why the run was left alone, if it was.
    pub skipped: Option<String>,
    /// Dead processes iceoryx2 cleaned up after.
    pub dead_nodes: usize,
    /// Files removed (by iceoryx2's clean-up or afterwards).
    pub removed: usize,
    /// Files that could not be removed.
    pub left: Vec<String>,
}

/// Runs `rop clean`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let explicit = !args.run.is_empty();
    let names = if explicit {
        args.run.clone()
    } else {
        found_runs(Path::new("/dev/shm"))
    };
    let runs = names
        .iter()
        .map(|r| RunId::new(r))
        .collect::<Result<Vec<_>, _>>()?;
    let mut reports = Vec::new();
    for r in &runs {
        reports.push(clean_run(r, explicit, args.dry_run)?);
    }
    let left: usize = reports.iter().map(|r| r.left.len()).sum();
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "dry_run": args.dry_run, "runs": reports })
        );
    } else {
        if reports.is_empty() {
            println!("no rop runs in shared memory");
        }
        for r in &reports {
            match &r.skipped {
                Some(why) => println!("{}: {} files, left alone: {why}", r.run, r.files),
                None if args.dry_run => println!("{}: {} files would be removed", r.run, r.files),
                None => println!(
                    "{}: {} files, {} removed ({} dead processes cleaned up){}",
                    r.run,
                    r.files,
                    r.removed,
                    r.dead_nodes,
                    if r.left.is_empty() {
                        String::new()
                    } else {
                        format!(", {} could not be removed: {:?}", r.left.len(), r.left)
                    }
                ),
            }
        }
    }
    anyhow::ensure!(left == 0, "{left} files could not be removed");
    Ok(())
}

/// Cleans one run.
fn clean_run(id: &RunId, explicit: bool, dry_run: bool) -> anyhow::Result<RunReport> {
    let run = id.as_str();
    let config = id.config()?;
    let files = health::leftovers(&config);
    let mut report = RunReport {
        run: run.to_owned(),
        files: files.len(),
        ..Default::default()
    };
    report.alive = health::live_node_names(&config)
        .with_context(|| format!("listing the processes of run {run}"))?;
    if !report.alive.is_empty() {
        report.skipped = Some(format!("processes alive: {:?}", report.alive));
        return Ok(report);
    }
    if !explicit && newest_age(&files).is_some_and(|age| age < SETTLE) {
        report.skipped = Some(format!(
            "files younger than {} s (it may be starting; name it with --run to clean it now)",
            SETTLE.as_secs()
        ));
        return Ok(report);
    }
    if dry_run {
        return Ok(report);
    }
    report.dead_nodes = health::reap_dead_nodes(&config)
        .with_context(|| format!("cleaning up after the dead processes of run {run}"))?
        .len();
    // The management segment, through iceoryx2: it checks again that no node lives. A
    // process that started meanwhile stops the clean-up here, before any file is removed.
    match health::remove_run_domain(&config) {
        Err(health::DomainError::StillAlive { nodes }) => {
            report.skipped = Some(format!("processes alive: {nodes:?}"));
            report.alive = nodes;
            return Ok(report);
        }
        Err(e) => tracing::debug!(run, error = %e, "management segment not removed by iceoryx2"),
        Ok(()) => {}
    }
    let mut dirs = Vec::new();
    for f in health::leftovers(&config) {
        if let Err(e) = std::fs::remove_file(&f) {
            report.left.push(format!("{}: {e}", f.display()));
        } else if let Some(d) = f.parent() {
            dirs.push(d.to_owned());
        }
    }
    // Node directories emptied here (iceoryx2 names them by node id, under its root).
    let root = PathBuf::from(iox_root().map_err(BusError::Root)?);
    dirs.sort();
    dirs.dedup();
    for d in dirs {
        if d.starts_with(&root) && d != root && d.parent() != Some(root.as_path()) {
            let _ = std::fs::remove_dir(&d); // only if empty
        }
    }
    report.removed = report.files.saturating_sub(report.left.len());
    Ok(report)
}

/// Age of the newest of `files`.
fn newest_age(files: &[PathBuf]) -> Option<Duration> {
    files.iter().filter_map(|f| crate::clock::file_age(f)).min()
}

/// The runs that have a management segment in `shm`, sorted.
pub fn found_runs(shm: &Path) -> Vec<String> {
    let mut runs: Vec<String> = std::fs::read_dir(shm)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| run_of_mgmt(&e.file_name().to_string_lossy()))
        .collect();
    runs.sort();
    runs.dedup();
    runs
}

/// The run id in the name of a run's management segment:
/// `rop_<run>_<40 hex digits>_node.<…>.global_mgmt`.
fn run_of_mgmt(name: &str) -> Option<String> {
    let body = name.strip_prefix("rop_")?.strip_suffix(MGMT_SUFFIX)?;
    let node = body.rfind("_node.")?;
    let hash_at = node.checked_sub(40)?;
    let hash = body.get(hash_at..node)?;
    if !hash.bytes().all(|b| b.is_ascii_hexdigit()) || hash_at == 0 {
        return None;
    }
    let run = body.get(..hash_at - 1)?;
    (body.as_bytes()[hash_at - 1] == b'_' && RunId::new(run).is_ok()).then(|| run.to_owned())
}

#[cfg(test)]
mod tests {
    use super::run_of_mgmt;

    #[test]
    fn run_ids_come_out_of_management_segment_names() {
        let h = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        for run in ["run123", "bench-9088", "a_b", "trec-echo-5c50632f"] {
            let name = format!("rop_{run}_{h}_node.0_10_0.global_mgmt");
            assert_eq!(run_of_mgmt(&name).as_deref(), Some(run), "{name}");
        }
        for bad in [
            format!("iox2_{h}_node.0_10_0.global_mgmt"),
            format!("rop_x_{h}_node.0_10_0.data"),
            format!("rop_{h}_node.0_10_0.global_mgmt"),
            "rop_x_1234_node.0_10_0.global_mgmt".to_owned(),
            format!("rop_bad!id_{h}_node.0_10_0.global_mgmt"),
        ] {
            assert_eq!(run_of_mgmt(&bad), None, "{bad}");
        }
    }
}
