//! Liveness: finding processes of a run that died, and cleaning what they left behind.
//!
//! iceoryx2 keeps a file lock per node; when a process dies (even by SIGKILL) its node shows
//! up as dead at once. Clean-up is explicit: whoever notices calls [`reap_dead_nodes`], which
//! removes the dead node's ports from every service and deletes its shared-memory files.

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use rop_contracts::msg::source_id;

/// A process of the run found dead.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeadNode {
    /// Its node (process) name, if its details could be read.
    pub name: Option<String>,
    /// [`source_id`] of the name (0 if unknown).
    pub source: u64,
    /// Whether its stale resources were removed.
    pub cleaned: bool,
}

/// Errors of the liveness checks.
#[derive(Debug, thiserror::Error)]
pub enum HealthError {
    /// The node list of the run could not be read.
    #[error("cannot list the nodes of the run")]
    List(#[source] Box<dyn std::error::Error + Send + Sync>),
}

/// Lists the dead nodes of the run and removes their stale resources.
pub fn reap_dead_nodes(config: &Config) -> Result<Vec<DeadNode>, HealthError> {
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| HealthError::List(Box::new(e)))?;
    Ok(dead
        .into_iter()
        .map(|view| {
            let name = view
                .details()
                .as_ref()
                .map(|d| d.name().as_str().to_owned());
            let source = name.as_deref().map(source_id).unwrap_or(0);
            let cleaned = view.try_remove_stale_resources().is_ok();
            DeadNode {
                name,
                source,
                cleaned,
            }
        })
        .collect())
}

/// Names of the live nodes of the run.
pub fn live_node_names(config: &Config) -> Result<Vec<String>, HealthError> {
    let mut names = Vec::new();
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Alive(view) = state
            && let Some(d) = view.details()
        {
            names.push(d.name().as_str().to_owned());
        }
        CallbackProgression::Continue
    })
    .map_err(|e| HealthError::List(Box::new(e)))?;
    names.sort();
    Ok(names)
}

/// Removes the last file of a run's iceoryx2 domain (its node counter segment), once every
/// process of the run has ended. Refuses while any node of the run is alive.
pub fn remove_run_domain(config: &Config) -> Result<(), DomainError> {
    reap_dead_nodes(config)?;
    let alive = live_node_names(config)?;
    if !alive.is_empty() {
        return Err(DomainError::StillAlive { nodes: alive });
    }
    // iceoryx2 0.10 keeps a domain's global management segment for ever by design and has
    // no API to remove it but this one, which it files under `testing`; a run's domain is
    // its own prefix, so without it every run would leave this file behind.
    // SAFETY: no process of this run's domain (its own prefix) is alive, checked just above;
    // the run id is unique, so no later process can have opened it meanwhile.
    unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(config) }
        .map_err(|e| DomainError::Remove(format!("{e:?}")))?;
    Ok(())
}

/// Errors of [`remove_run_domain`].
#[derive(Debug, thiserror::Error)]
pub enum DomainError {
    /// Liveness check failed.
    #[error(transparent)]
    Health(#[from] HealthError),
    /// Processes of the run are still alive.
    #[error("processes of the run are still alive: {nodes:?}")]
    StillAlive {
        /// Their names.
        nodes: Vec<String>,
    },
    /// The segment could not be removed.
    #[error("cannot remove the run's management segment: {0}")]
    Remove(String),
}

/// Whether the file `name` is one of the run with file prefix `prefix`. iceoryx2 follows
/// the prefix with a hash or id of at least 20 hex digits, or with `node.`: so the files of
/// a run whose id extends this one's (`a_b` against `a`: `rop_a_b_…` also starts with
/// `rop_a_`) are not this run's.
pub fn owned_by(name: &str, prefix: &str) -> bool {
    name.strip_prefix(prefix).is_some_and(|rest| {
        rest.starts_with("node.") || rest.bytes().take_while(u8::is_ascii_hexdigit).count() >= 20
    })
}

/// Every file a run (by its iceoryx2 file prefix, see [`owned_by`]) still has in
/// `/dev/shm` or under iceoryx2's root directory. Empty after a clean run.
pub fn leftovers(config: &Config) -> Vec<std::path::PathBuf> {
    let prefix = config.global.prefix.to_string();
    let root = std::path::PathBuf::from(config.global.root_path().to_string());
    let mut found = Vec::new();
    let mut stack = vec![std::path::PathBuf::from("/dev/shm")];
    if !root.starts_with("/dev/shm") {
        stack.push(root); // a root under /dev/shm is walked from there
    }
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let path = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(path);
            } else if owned_by(&e.file_name().to_string_lossy(), &prefix) {
                found.push(path);
            }
        }
    }
    found.sort();
    found
}

#[cfg(test)]
mod tests {
    use super::owned_by;

    #[test]
    fn a_file_belongs_to_its_run_and_not_to_a_run_whose_id_it_extends() {
        let (a, ab) = ("rop_a_", "rop_a_b_");
        for name in [
            "rop_a_0354a209029e7d094a819e2d4030ea331e6caaf0_158456492672919862211487217324.data",
            "rop_a_475369319210191436827391458760.event",
            "rop_a_node.details",
            "rop_a_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
        ] {
            assert!(owned_by(name, a), "{name}");
            assert!(!owned_by(name, ab), "{name}");
            let other = name.replacen("rop_a_", "rop_a_b_", 1);
            assert!(owned_by(&other, ab), "{other}");
            assert!(!owned_by(&other, a), "{other} is run a_b's");
        }
        assert!(!owned_by(
            "iox2_0354a209029e7d094a819e2d4030ea331e6caaf0.data",
            a
        ));
    }
}
