//! The pieces both OpEn formulations share ([`super::MpcSolver`]'s rates
//! and [`crate::controller::increments`]): the ALM settings and penalty
//! schedule, the cost normalisation, the rate differences of Eq. 13 and the
//! mapping of OpEn's exit status to a [`SolveOutcome`]. Both formulations
//! import it; it imports neither.

use std::time::Duration;

use optimization_engine::SolverError;
use optimization_engine::alm::AlmOptimizerStatus;
use optimization_engine::core::ExitStatus;

use crate::config::Params;
use crate::controller::SolveOutcome;
use crate::controller::costs::{CostParams, Problem};

/// A returned point whose worst violation of Eqs. 12-13 exceeds this
/// (rad/s) is refused and replaced by the fallback; smaller violations (the
/// ALM's own tolerance) are clipped away.
pub const ACCEPTED_VIOLATION: f64 = 1e-4;

/// Radius of the box the ALM keeps its Lagrange multipliers in.
pub(crate) const MULTIPLIER_BOUND: f64 = 1e9;

/// ALM outer iterations per solve.
pub const MAX_OUTER_ITERATIONS: usize = 10;

/// The ALM settings both formulations share, applied to an `AlmOptimizer`
/// builder: the iteration caps and the deadline of a [`SolverSettings`], its
/// tolerance, the accepted constraint violation and the penalty schedule.
macro_rules! tuned_alm {
    ($optimizer:expr, $settings:expr) => {{
        let s = &$settings;
        $optimizer
            .with_max_outer_iterations(s.max_outer_iterations)
            .with_max_inner_iterations(s.max_iterations)
            .with_max_duration(s.deadline)
            .with_epsilon_tolerance(s.tolerance)
            .with_delta_tolerance($crate::controller::solver::alm::ACCEPTED_VIOLATION * 0.1)
            .with_initial_inner_tolerance(s.tolerance.max(1e-2))
            .with_initial_penalty($crate::controller::solver::alm::INITIAL_PENALTY)
            .with_penalty_update_factor($crate::controller::solver::alm::PENALTY_UPDATE_FACTOR)
    }};
}
pub(crate) use tuned_alm;

/// The solver's budget, from `[solver]` of the parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSettings {
    /// PANOC's stopping tolerance (fixed-point residual) and the ALM's
    /// final inner tolerance.
    pub tolerance: f64,
    /// Inner (PANOC) iterations per ALM outer iteration.
    pub max_iterations: usize,
    /// Outer ALM iterations per solve.
    pub max_outer_iterations: usize,
    /// Wall-clock deadline of one solve.
    pub deadline: Duration,
    /// L-BFGS memory of PANOC.
    pub lbfgs_memory: usize,
}

impl SolverSettings {
    /// The settings of validated parameters.
    pub fn from_params(p: &Params) -> Self {
        Self {
            tolerance: p.solver.tolerance,
            max_iterations: p.solver.max_iterations,
            max_outer_iterations: MAX_OUTER_ITERATIONS,
            deadline: Duration::from_micros(p.solver.deadline_us),
            lbfgs_memory: p.solver.lbfgs_memory,
        }
    }
}

/// The ALM's initial penalty on the rate constraints (for the normalised
/// cost of [`cost_scale`]) and its growth per outer iteration. Chosen on
/// closed-loop trajectories of the prediction model with a drifting target
/// (`benches/step.rs`): from 1e3 to 1e5 and factors 1.5 to 10, 3e4 and 2
/// gave the fewest unconverged solves (a strong initial penalty keeps the
/// rate constraints nearly satisfied from the first outer iteration, and a
/// gentle growth keeps the inner problems well conditioned).
pub(crate) const INITIAL_PENALTY: f64 = 3e4;
pub(crate) const PENALTY_UPDATE_FACTOR: f64 = 2.0;

/// The factor the solver multiplies the cost by, so that its tolerances and
/// penalties mean the same whatever the weights: one over the cost of a
/// one-focal-length error held for one stage, `1 / (max(Q_s) f^2)`.
pub fn cost_scale(problem: &Problem, c: &CostParams) -> f64 {
    let f = problem.model.focal_px;
    let q = c.q_s[0].max(c.q_s[1]).max(f64::MIN_POSITIVE);
    1.0 / (q * f * f)
}

/// `F1(U) = (u0 - u_prev, u1 - u0, ...)`, rad/s: the rate differences of
/// Eq. 13, into `out` (same length as `u`).
pub fn rate_differences(u: &[f64], previous: f64, out: &mut [f64]) {
    let mut prev = previous;
    for (o, &x) in out.iter_mut().zip(u) {
        *o = x - prev;
        prev = x;
    }
}

/// OpEn's answer as a [`SolveOutcome`] and its inner iterations: its exit
/// status, except that a non-finite `candidate` (the point it left) or an
/// error is `Failed`.
pub fn outcome(result: &Result<AlmOptimizerStatus, SolverError>, candidate: &[f64]) -> (SolveOutcome, usize) {
    match result {
        Ok(status) => {
            let outcome = match status.exit_status() {
                ExitStatus::Converged => SolveOutcome::Converged,
                ExitStatus::NotConvergedIterations => SolveOutcome::MaxIterations,
                ExitStatus::NotConvergedOutOfTime => SolveOutcome::OutOfTime,
            };
            if candidate.iter().all(|x| x.is_finite()) {
                (outcome, status.num_inner_iterations())
            } else {
                (SolveOutcome::Failed, status.num_inner_iterations())
            }
        }
        Err(_) => (SolveOutcome::Failed, 0),
    }
}
