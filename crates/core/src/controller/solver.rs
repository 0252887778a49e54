//! The MPC's numerical solver: a wrapper over `optimization_engine` (OpEn)
//! 0.12, PANOC inside its augmented-Lagrangian method (ALM), and beside it
//! the structured SQP of [`sqp`] ([`Formulation::Sqp`]: the exact Hessian,
//! a condensed `N_p`-variable QP, a warm-started active set, [`qp`]) on the
//! same problem. `solver.formulation` of the parameters chooses; OpEn's
//! increments formulation is the reference and the default.
//!
//! The decision vector `U = (u_psi(0|k) .. u_psi(N_p-1|k))` (rad/s) lies in
//! the box `[-u_max, u_max]^N_p` (Eq. 12, a `constraints::Rectangle` PANOC
//! projects on), and the rate differences
//! `F1(U) = (u0 - u_prev, u1 - u0, ...)` lie in `[-a_max, a_max]^N_p`
//! (Eq. 13) through the ALM's `F1` mapping, whose Jacobian-transpose
//! product is `r_i = d_i - d_(i+1)` ([`Formulation::Rates`]). The default,
//! [`Formulation::Increments`] (module `increments`), solves over the
//! increments `d_i = u_i - u_(i-1)` instead, so Eq. 13 is the box and
//! Eq. 12 goes through the ALM; when that ends above the warm start's cost
//! (a worse local minimum) the rates formulation re-solves within the
//! remaining time and the better point is kept. The choice was made by
//! measurement (`keepsight bench solver`, `docs/PERFORMANCE.md`).
//!
//! This module owns the solver cache (one [`MpcSolver`] per vehicle,
//! allocated once and reused every step), the wall-clock deadline, the
//! [`SolveStatus`] of every solve and the safe fallback: when OpEn fails,
//! runs out of time or returns a non-finite or constraint-violating point
//! (OpEn issue #309), the result is the warm start clipped into Eqs. 12-13,
//! flagged `fallback`. Every returned sequence satisfies Eqs. 12-13 exactly
//! (checked here, not trusted). It knows nothing of the switching counter,
//! the vehicle or the network.

use std::cell::RefCell;
use std::time::{Duration, Instant};

use optimization_engine::alm::{AlmCache, AlmFactory, AlmOptimizer, AlmProblem, NO_JACOBIAN_MAPPING, NO_MAPPING};
use optimization_engine::constraints::{BallInf, Rectangle};
use optimization_engine::panoc::PANOCCache;
use optimization_engine::{FunctionCallResult, SolverError};

pub use crate::config::Formulation;
use crate::config::Params;
use crate::controller::costs::{self, CostParams, Problem, Workspace};
use crate::controller::increments::{self, IncrementScratch};
use sqp::{Sqp, SqpStats};

pub mod alm;
pub mod qp;
pub mod sqp;

use crate::controller::{SolveOutcome, SolveStatus, enforce_yaw_limits};
pub use alm::{ACCEPTED_VIOLATION, MAX_OUTER_ITERATIONS, SolverSettings, cost_scale, rate_differences};
use alm::{MULTIPLIER_BOUND, tuned_alm};

/// The formulation of the default parameters (`solver.formulation`),
/// chosen by measurement (`docs/PERFORMANCE.md`).
pub const DEFAULT_FORMULATION: Formulation = Formulation::Increments;

/// One vehicle's solver: the OpEn cache, the bounds, the cost workspace and
/// the scratch buffers, all allocated once.
pub struct MpcSolver {
    horizon: usize,
    settings: SolverSettings,
    costs: CostParams,
    u_max: f64,
    a_max: f64,
    cache: AlmCache,
    u_lo: Vec<f64>,
    u_hi: Vec<f64>,
    rate_lo: Vec<f64>,
    rate_hi: Vec<f64>,
    candidate: Vec<f64>,
    workspace: RefCell<Workspace>,
    formulation: Formulation,
    increments: IncrementScratch,
    guard: Vec<f64>,
    sqp: Sqp,
    last_sqp: Option<SqpStats>,
}

impl std::fmt::Debug for MpcSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpcSolver")
            .field("horizon", &self.horizon)
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

impl MpcSolver {
    /// A solver for validated parameters (horizon `mpc.horizon`).
    pub fn new(params: &Params) -> Self {
        let n = params.mpc.horizon;
        let settings = SolverSettings::from_params(params);
        let (u_max, a_max) = (params.uav.yaw_rate_max, params.uav.yaw_rate_step_max);
        Self {
            horizon: n,
            settings,
            costs: CostParams::from_params(params),
            u_max,
            a_max,
            cache: AlmCache::new(PANOCCache::new(n, settings.tolerance, settings.lbfgs_memory), n, 0),
            u_lo: vec![-u_max; n],
            u_hi: vec![u_max; n],
            rate_lo: vec![-a_max; n],
            rate_hi: vec![a_max; n],
            candidate: vec![0.0; n],
            workspace: RefCell::new(Workspace::new(n)),
            formulation: params.solver.formulation,
            increments: IncrementScratch::new(n, u_max, a_max),
            guard: vec![0.0; n],
            sqp: Sqp::new(n, u_max, a_max),
            last_sqp: None,
        }
    }

    /// Take new validated parameters, their `solver.formulation` included.
    /// The caches are rebuilt (their size and tolerance may change); this
    /// happens only on an operator's change.
    pub fn set_params(&mut self, params: &Params) {
        *self = Self::new(params);
    }

    /// What the SQP did in the last solve, when the last solve was the
    /// SQP's (`Formulation::Sqp`).
    pub fn last_sqp(&self) -> Option<&SqpStats> {
        self.last_sqp.as_ref()
    }

    /// The SQP's multipliers of the last solve (see
    /// `sqp::Sqp::multipliers`): meaningful after a `Formulation::Sqp` solve.
    pub fn sqp_multipliers(&self) -> (&[f64], &[f64]) {
        self.sqp.multipliers()
    }

    /// Overwrite the iteration limits of later solves: PANOC iterations per
    /// ALM outer iteration, and outer iterations (each at least 1).
    pub fn set_iteration_limits(&mut self, inner: usize, outer: usize) {
        self.settings.max_iterations = inner.max(1);
        self.settings.max_outer_iterations = outer.max(1);
    }

    /// Choose the formulation of later solves.
    pub fn set_formulation(&mut self, formulation: Formulation) {
        self.formulation = formulation;
    }

    /// The formulation in use.
    pub fn formulation(&self) -> Formulation {
        self.formulation
    }

    /// The limits `(u_max, a_max)` of Eqs. 12-13, rad/s and rad/s per step.
    pub fn limits(&self) -> (f64, f64) {
        (self.u_max, self.a_max)
    }

    /// The horizon `N_p`, steps.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The cost constants in use.
    pub fn cost_params(&self) -> &CostParams {
        &self.costs
    }

    /// Overwrite the wall-clock deadline of later solves.
    pub fn set_deadline(&mut self, deadline: Duration) {
        self.settings.deadline = deadline;
    }

    /// Minimise the smoothed cost of `problem` from the initial guess in `u`
    /// (rad/s, length `N_p`; the warm start of Eqs. 31-32). On return `u`
    /// holds the sequence to apply, inside Eqs. 12-13 exactly: the optimum,
    /// or the initial guess clipped into the constraints when the solve is
    /// refused (`status.fallback`).
    pub fn solve(&mut self, problem: &Problem, u: &mut [f64]) -> SolveStatus {
        let started = Instant::now();
        let n = self.horizon;
        if u.len() != n {
            // A caller bug, not a numerical event: keep the contract anyway.
            clip_sequence(u, problem.previous, self.u_max, self.a_max);
            return self.status(SolveOutcome::Failed, 0, started, problem, u, true);
        }
        for (c, x) in self.candidate.iter_mut().zip(u.iter()) {
            *c = if x.is_finite() {
                x.clamp(-self.u_max, self.u_max)
            } else {
                0.0
            };
        }
        self.last_sqp = None;
        let (outcome, iterations) = match self.formulation {
            Formulation::Rates => self.run_alm_rates(problem),
            Formulation::Increments => self.run_increments_guarded(problem, started),
            Formulation::Sqp => {
                let stats = self
                    .sqp
                    .solve(&self.settings, &self.costs, problem, started, &mut self.candidate);
                self.last_sqp = Some(stats);
                (stats.outcome, stats.iterations)
            }
        };
        let violation = worst_violation(&self.candidate, problem.previous, self.u_max, self.a_max);
        let usable =
            matches!(outcome, SolveOutcome::Converged | SolveOutcome::MaxIterations) && violation <= ACCEPTED_VIOLATION;
        let outcome = if matches!(outcome, SolveOutcome::Converged | SolveOutcome::MaxIterations) && !usable {
            SolveOutcome::Failed
        } else {
            outcome
        };
        if usable {
            u.copy_from_slice(&self.candidate);
        }
        clip_sequence(u, problem.previous, self.u_max, self.a_max);
        self.status(outcome, iterations, started, problem, u, !usable)
    }

    fn status(
        &self,
        outcome: SolveOutcome,
        iterations: usize,
        started: Instant,
        problem: &Problem,
        u: &[f64],
        fallback: bool,
    ) -> SolveStatus {
        let cost = if u.len() == self.horizon {
            costs::smooth_cost(problem, &self.costs, u, &mut self.workspace.borrow_mut())
        } else {
            f64::NAN
        };
        SolveStatus {
            outcome,
            iterations,
            time_us: started.elapsed().as_secs_f64() * 1e6,
            cost,
            fallback,
        }
    }

    /// The increments formulation on `self.candidate` in place, guarded:
    /// its change of variables makes the first steps move every later rate
    /// at once, and on a few problems PANOC then settles in a worse local
    /// minimum (a hard turn into the magnitude limit) than the warm start's.
    /// When the result is unusable or its smoothed cost exceeds the warm
    /// start's, the rates formulation re-solves from the warm start within
    /// the remaining time, and the better usable point is kept.
    fn run_increments_guarded(&mut self, problem: &Problem, started: Instant) -> (SolveOutcome, usize) {
        let initial = {
            let mut ws = self.workspace.borrow_mut();
            self.guard.copy_from_slice(&self.candidate);
            clip_sequence(&mut self.guard, problem.previous, self.u_max, self.a_max);
            costs::smooth_cost(problem, &self.costs, &self.guard, &mut ws)
        };
        self.guard.copy_from_slice(&self.candidate);
        let (outcome, iterations) = increments::solve(
            &mut self.cache,
            &self.settings,
            &self.costs,
            problem,
            &mut self.increments,
            &self.workspace,
            &mut self.candidate,
        );
        let usable = |o: SolveOutcome, u: &[f64], s: &Self| {
            matches!(o, SolveOutcome::Converged | SolveOutcome::MaxIterations)
                && worst_violation(u, problem.previous, s.u_max, s.a_max) <= ACCEPTED_VIOLATION
        };
        let cost_of = |u: &[f64], s: &Self| {
            let v = costs::smooth_cost(problem, &s.costs, u, &mut s.workspace.borrow_mut());
            if v.is_finite() { v } else { f64::INFINITY }
        };
        let first_ok = usable(outcome, &self.candidate, self);
        let first_cost = if first_ok {
            cost_of(&self.candidate, self)
        } else {
            f64::INFINITY
        };
        if first_ok && first_cost <= initial {
            return (outcome, iterations);
        }
        // Re-solve in rates from the warm start; keep the increments result
        // aside in `guard`.
        std::mem::swap(&mut self.guard, &mut self.candidate);
        let full = self.settings.deadline;
        self.settings.deadline = full.saturating_sub(started.elapsed()).max(Duration::from_micros(1));
        let (outcome2, iterations2) = self.run_alm_rates(problem);
        self.settings.deadline = full;
        let second_ok = usable(outcome2, &self.candidate, self);
        let second_cost = if second_ok {
            cost_of(&self.candidate, self)
        } else {
            f64::INFINITY
        };
        if second_ok && second_cost <= first_cost || !first_ok {
            (outcome2, iterations + iterations2)
        } else {
            std::mem::swap(&mut self.guard, &mut self.candidate);
            (outcome, iterations + iterations2)
        }
    }

    /// Run OpEn on the rates `self.candidate` in place.
    fn run_alm_rates(&mut self, problem: &Problem) -> (SolveOutcome, usize) {
        let Self {
            settings,
            costs: cost_params,
            cache,
            u_lo,
            u_hi,
            rate_lo,
            rate_hi,
            candidate,
            workspace,
            ..
        } = self;
        let n = candidate.len();
        let previous = problem.previous;
        let scale = cost_scale(problem, cost_params);
        let f = |u: &[f64], out: &mut f64| -> FunctionCallResult {
            let v = costs::smooth_cost(problem, cost_params, u, &mut workspace.borrow_mut());
            if v.is_finite() {
                *out = v * scale;
                Ok(())
            } else {
                Err(SolverError::NotFiniteComputation("MPC cost"))
            }
        };
        let df = |u: &[f64], grad: &mut [f64]| -> FunctionCallResult {
            let v = costs::smooth_cost_gradient(problem, cost_params, u, &mut workspace.borrow_mut(), grad);
            grad.iter_mut().for_each(|g| *g *= scale);
            if v.is_finite() && grad.iter().all(|g| g.is_finite()) {
                Ok(())
            } else {
                Err(SolverError::NotFiniteComputation("MPC gradient"))
            }
        };
        let f1 = move |u: &[f64], out: &mut [f64]| -> FunctionCallResult {
            rate_differences(u, previous, out);
            Ok(())
        };
        let jf1t = |_u: &[f64], d: &[f64], out: &mut [f64]| -> FunctionCallResult {
            for i in 0..out.len() {
                out[i] = d[i] - d.get(i + 1).copied().unwrap_or(0.0);
            }
            Ok(())
        };
        let factory = AlmFactory::new(
            f,
            df,
            Some(f1),
            Some(jf1t),
            NO_MAPPING,
            NO_JACOBIAN_MAPPING,
            Some(Rectangle::new(Some(rate_lo.as_slice()), Some(rate_hi.as_slice()))),
            0,
        );
        let problem_alm = AlmProblem::new(
            Rectangle::new(Some(u_lo.as_slice()), Some(u_hi.as_slice())),
            Some(Rectangle::new(Some(rate_lo.as_slice()), Some(rate_hi.as_slice()))),
            Some(BallInf::new(None, MULTIPLIER_BOUND)),
            |u: &[f64], xi: &[f64], cost: &mut f64| -> FunctionCallResult { factory.psi(u, xi, cost) },
            |u: &[f64], xi: &[f64], grad: &mut [f64]| -> FunctionCallResult { factory.d_psi(u, xi, grad) },
            Some(f1),
            NO_MAPPING,
            n,
            0,
        );
        let mut optimizer = tuned_alm!(AlmOptimizer::new(cache, problem_alm), settings);
        let result = optimizer.solve(candidate);
        alm::outcome(&result, candidate)
    }
}

/// The worst violation of Eqs. 12-13 by the sequence `u` (rad/s) after the
/// command `previous`: `max_i max(|u_i| - u_max, |u_i - u_(i-1)| - a_max, 0)`,
/// `+inf` for a non-finite element.
pub fn worst_violation(u: &[f64], previous: f64, u_max: f64, a_max: f64) -> f64 {
    let mut prev = previous;
    let mut worst = 0.0_f64;
    for &x in u {
        if !x.is_finite() {
            return f64::INFINITY;
        }
        worst = worst.max(x.abs() - u_max).max((x - prev).abs() - a_max);
        prev = x;
    }
    worst
}

/// Clip a sequence (rad/s) into Eqs. 12-13 in place, element by element
/// from `previous` with [`enforce_yaw_limits`]: afterwards
/// `|u_i| <= u_max` and `|u_i - u_(i-1)| <= a_max` hold exactly.
pub fn clip_sequence(u: &mut [f64], previous: f64, u_max: f64, a_max: f64) {
    let mut prev = previous.clamp(-u_max, u_max);
    for x in u.iter_mut() {
        *x = enforce_yaw_limits(*x, prev, u_max, a_max);
        prev = *x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::costs::CostKind;
    use crate::geometry::Pixel;
    use crate::model::ModelParams;

    fn problem(start: Pixel, previous: f64) -> (Params, Problem) {
        let p = Params::default();
        let model = ModelParams::nominal(&p);
        (
            p,
            Problem {
                model,
                start,
                previous,
                kind: CostKind::J1,
                motion: crate::model::TargetMotion::default(),
            },
        )
    }

    #[test]
    fn jacobian_transpose_of_f1_is_consistent() {
        // <F1 increment, d> = <du, JF1^T d> for a linear map.
        let d = [0.3, -1.0, 2.0, 0.5];
        let du = [0.1, 0.2, -0.4, 0.7];
        let mut f = [0.0; 4];
        rate_differences(&du, 0.0, &mut f);
        let lhs: f64 = f.iter().zip(&d).map(|(a, b)| a * b).sum();
        let r: Vec<f64> = (0..4).map(|i| d[i] - d.get(i + 1).copied().unwrap_or(0.0)).collect();
        let rhs: f64 = du.iter().zip(&r).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12);
    }

    #[test]
    fn solve_lowers_the_cost_and_keeps_the_constraints() {
        let (p, pb) = problem(Pixel::new(200.0, -100.0), -0.2);
        let mut solver = MpcSolver::new(&p);
        let mut u = vec![-0.2; p.mpc.horizon];
        let start_cost = costs::smooth_cost(&pb, solver.cost_params(), &u, &mut Workspace::new(20));
        let status = solver.solve(&pb, &mut u);
        assert!(!status.fallback, "{status:?}");
        assert!(status.cost < start_cost, "{status:?} from {start_cost}");
        assert!(worst_violation(&u, pb.previous, p.uav.yaw_rate_max, p.uav.yaw_rate_step_max) <= 0.0);
    }
}
