//! What a solve found, as a command line reports it: every extremal with its cost (the
//! chosen one marked), the chosen one's initial heading and costates, and the global
//! stage's value with the gap between it and the chosen extremal's cost.

use crate::solve::{Extremal, Solution};

/// One extremal found.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ExtremalSummary {
    /// Whether it is the one returned (the cheapest).
    pub chosen: bool,
    /// Cost J.
    pub cost: f64,
    /// Final time, s.
    pub tf_s: f64,
    /// Initial heading, degrees from north toward east.
    pub heading0_deg: f64,
    /// Initial Hamiltonian.
    pub h0: f64,
    /// Initial costates (λx, λy).
    pub costates0: Option<[f64; 2]>,
}

/// The global stage beside the chosen extremal.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct GlobalSummary {
    /// The grid's value at the start (its estimate of the global optimum).
    pub grid_value: f64,
    /// Cost of flying the grid's corridor (a real path: an upper bound of the optimum).
    pub corridor_cost: f64,
    /// (chosen cost − grid value) / grid value; `None` without a valid extremal.
    pub gap: Option<f64>,
    /// The grid's initial heading, degrees.
    pub heading0_deg: f64,
    /// The grid's initial costates λ = ∇W.
    pub costates0: [f64; 2],
    /// The grid's cell, m.
    pub cell_m: f64,
    /// Whether the grid's seed was searched (the sweep's best was worse than the grid).
    pub seeded: bool,
    /// Whether the problem moves: the value is then the forward march's, a seed only.
    pub moving: bool,
    /// Why the grid could not run, if so.
    pub error: Option<String>,
}

/// The summary of a solve.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SolveSummary {
    /// The chosen extremal's initial costates.
    pub costates0: Option<[f64; 2]>,
    /// The global stage, when it ran.
    pub global: Option<GlobalSummary>,
    /// Every extremal found, cheapest (the chosen one) first.
    pub extremals: Vec<ExtremalSummary>,
}

fn extremal(e: &Extremal, chosen: bool) -> ExtremalSummary {
    ExtremalSummary {
        chosen,
        cost: e.cost,
        tf_s: e.tf_s,
        heading0_deg: e.heading0_rad.to_degrees(),
        h0: e.h0,
        costates0: e.run.nodes.first().map(|n| n.costates),
    }
}

/// The summary of `s`.
#[must_use]
pub fn summary(s: &Solution) -> SolveSummary {
    let extremals: Vec<ExtremalSummary> = s
        .best
        .iter()
        .map(|e| extremal(e, true))
        .chain(s.others.iter().map(|e| extremal(e, false)))
        .collect();
    let global = s.diagnostics.global.as_ref().map(|g| GlobalSummary {
        grid_value: g.grid_value,
        corridor_cost: g.corridor_cost,
        gap: s
            .best
            .as_ref()
            .map(|b| (b.cost - g.grid_value) / g.grid_value),
        heading0_deg: g.heading0_rad.to_degrees(),
        costates0: g.costates0,
        cell_m: g.cell_m,
        seeded: g.seeded,
        moving: g.moving,
        error: g.error.clone(),
    });
    SolveSummary {
        costates0: extremals.first().and_then(|e| e.costates0),
        global,
        extremals,
    }
}
