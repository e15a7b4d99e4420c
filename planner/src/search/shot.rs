//! What every search shares: the problem as the search sees it, one shot, one candidate.

/// The outcome of one shot, as the search sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct Shot {
    /// Whether the run ended at its terminal condition (closest approach), so that its
    /// residual means something.
    pub reached: bool,
    /// Terminal residuals, one per unknown, scaled to be comparable to one another.
    pub residual: Vec<f64>,
    /// Cost J of the run.
    pub cost: f64,
    /// The GA's figure of merit (the report's J + miss, plus penalties).
    pub fitness: f64,
}

/// A problem the search can solve.
pub trait ShootingProblem {
    /// Lower and upper bound of each unknown.
    fn bounds(&self) -> &[(f64, f64)];
    /// Runs one shot.
    fn shoot(&mut self, p: &[f64]) -> Shot;
    /// Whether a shot meets the terminal conditions to tolerance.
    fn converged(&self, s: &Shot) -> bool;
    /// Whether the GA may stop once its best member is this close: the refinement
    /// takes over from there. Default: never (run to the stall or generation limit).
    fn good_enough(&self, _s: &Shot) -> bool {
        false
    }
    /// A cheaper, less accurate shot for locating brackets (the sweep's grid and its
    /// first refinement); its results are never returned as candidates. Default: none.
    fn shoot_coarse(&mut self, _p: &[f64]) -> Option<Shot> {
        None
    }
}

/// A point of the search with its shot.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Unknowns.
    pub p: Vec<f64>,
    /// Its shot.
    pub shot: Shot,
}
