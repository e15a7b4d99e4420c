//! Liveness: finding processes of a run that died, and cleaning what they left behind.
//!
//! iceoryx2 keeps a file lock per node; when a process dies (even by SIGKILL) its node shows
//! up as dead at once. Clean-up is explicit: whoever notices calls [`reap_dead_nodes`], which
//! removes the dead node's ports from every service and deletes its shared-memory files.

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::msg::source_id;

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
