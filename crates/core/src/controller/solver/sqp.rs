//! The structured solver beside OpEn ([`super::Formulation::Sqp`]): a
//! sequential quadratic programming method with the exact Hessian on the
//! same problem PANOC solves, the smoothed cost of `costs` (`J_1,soft`,
//! `J_2,soft` or `J_g,soft`, Eqs. 29, 36, 38) under the hard limits of
//! Eqs. 12-13.
//!
//! It works on the increments `d_i = u_i - u_(i-1)` (rad/s per step, as
//! `increments` does), so the rate limit of Eq. 13 is a bound on each
//! variable and the magnitude limit of Eq. 12 is `N_p` general rows
//! `|u_prev + cumsum(d)| <= u_max`. Each iteration:
//!
//! 1. the gradient and the exact Hessian of the cost
//!    (`costs::hessian`: forward sensitivities and the second-order
//!    adjoint) at the current point, mapped to the increments and scaled
//!    by [`super::cost_scale`];
//! 2. the condensed `N_p`-variable QP, solved by the dense active-set
//!    method of [`super::qp`] warm-started with the constraints active at
//!    the current point (after the first iteration: the last QP's active
//!    set), its rows `u = u_prev + T d` the prefix sums of [`Rows::Prefix`];
//! 3. when the QP's factor finds the Hessian not positive definite on its
//!    free variables, the smallest Levenberg shift `tau I` that makes it
//!    positive definite (`1e-8, 1e-7, ...` times its largest diagonal) and
//!    the QP once more;
//! 4. an Armijo backtracking line search on the cost. The constraints are
//!    linear and every iterate feasible, so every trial point is feasible
//!    too and the cost itself is the merit function;
//! 5. after a full step (which lands on the QP's active set), the
//!    first-order optimality (KKT) residual of the new point with the QP's
//!    multipliers: stationarity `|grad + nu + T^T mu|_inf`,
//!    complementarity, dual and primal feasibility, all on the scaled cost;
//!    at most `solver.tolerance` is converged, without another Hessian.
//!    When no step decreases the cost (rounding at the minimiser), the
//!    residual of the point before the step decides.
//!
//! Every iterate satisfies Eqs. 12-13 and costs no more than the warm
//! start, so a solve stopped by its iteration cap returns a usable point.
//! This module owns the iteration, its buffers (allocated once per vehicle
//! by [`Sqp::new`]; a solve never allocates) and its statistics; the
//! acceptance checks, the fallback and the deadline's policy stay with
//! [`super::MpcSolver`].

use std::time::Instant;

use crate::controller::SolveOutcome;
use crate::controller::costs::hessian::{HessianScratch, hessian_after_gradient};
use crate::controller::costs::{self, CostParams, Problem, Workspace};
use crate::controller::increments::{rates_from_increments, reverse_cumsum};
use crate::controller::solver::alm::{SolverSettings, cost_scale};
use crate::controller::solver::clip_sequence;
use crate::controller::solver::qp::{ActiveSetQp, QpData, QpStatus, Rows, Side, cholesky};

/// Armijo's sufficient-decrease constant.
const ARMIJO: f64 = 1e-4;
/// Backtracking halvings before a line search gives up.
const MAX_HALVINGS: usize = 30;
/// Levenberg shifts tried, each ten times the last.
const MAX_SHIFTS: usize = 16;

/// What one SQP solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpStats {
    /// Why it stopped.
    pub outcome: SolveOutcome,
    /// SQP iterations (QPs solved).
    pub iterations: usize,
    /// Active-set iterations over all its QPs.
    pub qp_iterations: usize,
    /// The KKT residual of the returned point, scaled cost.
    pub kkt: f64,
    /// Iterations whose Hessian needed a Levenberg shift.
    pub shifted: usize,
}

/// One vehicle's SQP solver: every buffer for a horizon `N_p`.
#[derive(Debug, Clone)]
pub struct Sqp {
    n: usize,
    u_max: f64,
    a_max: f64,
    ws: Workspace,
    scratch: HessianScratch,
    qp: ActiveSetQp,
    d: Vec<f64>,
    u: Vec<f64>,
    trial_d: Vec<f64>,
    trial_u: Vec<f64>,
    grad_u: Vec<f64>,
    grad: Vec<f64>,
    hess: Vec<f64>,
    factor: Vec<f64>,
    step: Vec<f64>,
    lb: Vec<f64>,
    ub: Vec<f64>,
    clo: Vec<f64>,
    chi: Vec<f64>,
}

impl Sqp {
    /// Buffers for `n` steps with the limits `u_max` (rad/s, Eq. 12) and
    /// `a_max` (rad/s per step, Eq. 13).
    pub fn new(n: usize, u_max: f64, a_max: f64) -> Self {
        Self {
            n,
            u_max,
            a_max,
            ws: Workspace::new(n),
            scratch: HessianScratch::new(n),
            qp: ActiveSetQp::new(n, n),
            d: vec![0.0; n],
            u: vec![0.0; n],
            trial_d: vec![0.0; n],
            trial_u: vec![0.0; n],
            grad_u: vec![0.0; n],
            grad: vec![0.0; n],
            hess: vec![0.0; n * n],
            factor: vec![0.0; n * n],
            step: vec![0.0; n],
            lb: vec![0.0; n],
            ub: vec![0.0; n],
            clo: vec![0.0; n],
            chi: vec![0.0; n],
        }
    }

    /// The multipliers of the last QP, on the scaled cost, in the increments:
    /// `(nu, mu)` with `nu_i` on the bound of `d_i` (Eq. 13) and `mu_r` on
    /// the row `u_r` (Eq. 12), positive at an upper limit and negative at a
    /// lower one (see `qp::ActiveSetQp::multipliers`).
    pub fn multipliers(&self) -> (&[f64], &[f64]) {
        self.qp.multipliers()
    }

    /// Minimise the smoothed cost of `pb` from the rates in `candidate`
    /// (rad/s, `N_p` elements, clipped into Eqs. 12-13 first); on return
    /// `candidate` holds the rates of the last iterate. Stops converged
    /// (KKT residual at most `settings.tolerance`), at
    /// `settings.max_iterations` SQP iterations, at `settings.deadline`
    /// after `started`, or failed on a non-finite cost.
    pub fn solve(
        &mut self,
        settings: &SolverSettings,
        c: &CostParams,
        pb: &Problem,
        started: Instant,
        candidate: &mut [f64],
    ) -> SqpStats {
        let mut stats = SqpStats {
            outcome: SolveOutcome::Failed,
            iterations: 0,
            qp_iterations: 0,
            kkt: f64::INFINITY,
            shifted: 0,
        };
        if candidate.len() != self.n {
            return stats;
        }
        let prev = pb.previous.clamp(-self.u_max, self.u_max);
        self.start(candidate, prev);
        let scale = cost_scale(pb, c);
        let mut f = costs::smooth_cost_gradient(pb, c, &self.u, &mut self.ws, &mut self.grad_u) * scale;
        if !self.gradient_to_increments(scale) || !f.is_finite() {
            return stats;
        }
        stats.outcome = SolveOutcome::MaxIterations;
        while stats.iterations < settings.max_iterations.max(1) {
            if started.elapsed() >= settings.deadline {
                stats.outcome = SolveOutcome::OutOfTime;
                break;
            }
            stats.iterations += 1;
            let Some((qp_it, shifted)) = self.step_qp(pb, c, scale) else {
                stats.outcome = SolveOutcome::Failed;
                break;
            };
            stats.qp_iterations += qp_it;
            stats.shifted += usize::from(shifted);
            // The residual here, before the step: it decides only if no
            // step can be taken (the step lands on the QP's active set, so
            // the point after a full step is the better answer).
            let here = self.kkt_residual(&self.d, &self.u);
            let Some((f_new, full)) = self.line_search(pb, c, scale, f) else {
                // No decrease along a descent direction: rounding at the
                // minimiser, or a Hessian far from the truth. Stop here.
                stats.kkt = here;
                if here <= settings.tolerance {
                    stats.outcome = SolveOutcome::Converged;
                }
                break;
            };
            f = f_new;
            if !self.gradient_to_increments(scale) {
                stats.outcome = SolveOutcome::Failed;
                break;
            }
            if full {
                stats.kkt = self.kkt_residual(&self.d, &self.u);
                if stats.kkt <= settings.tolerance {
                    stats.outcome = SolveOutcome::Converged;
                    break;
                }
            }
        }
        candidate.copy_from_slice(&self.u);
        stats
    }

    /// The feasible start: `candidate` clipped into Eqs. 12-13, its
    /// increments clamped into Eq. 13 exactly.
    fn start(&mut self, candidate: &[f64], prev: f64) {
        self.u.copy_from_slice(candidate);
        clip_sequence(&mut self.u, prev, self.u_max, self.a_max);
        let mut last = prev;
        for (d, &u) in self.d.iter_mut().zip(&self.u) {
            *d = (u - last).clamp(-self.a_max, self.a_max);
            last = u;
        }
        rates_from_increments(&self.d, prev, &mut self.u);
    }

    /// `grad = scale T^T grad_u`; false if not finite.
    fn gradient_to_increments(&mut self, scale: f64) -> bool {
        reverse_cumsum(&self.grad_u, &mut self.grad);
        self.grad.iter_mut().for_each(|g| *g *= scale);
        self.grad.iter().all(|g| g.is_finite())
    }

    /// The Hessian at the current point in the increments (scaled,
    /// shifted to positive definite) and the QP's step into `self.step`.
    /// Returns the QP's iterations and whether a shift was needed; `None`
    /// when no Hessian or no QP solution could be had.
    fn step_qp(&mut self, pb: &Problem, c: &CostParams, scale: f64) -> Option<(usize, bool)> {
        let n = self.n;
        hessian_after_gradient(pb, c, &self.u, &self.ws, &mut self.scratch, &mut self.hess).ok()?;
        // T^T H T: reverse cumulative sums along the rows, then the columns.
        for row in self.hess.chunks_exact_mut(n) {
            let mut acc = 0.0;
            for x in row.iter_mut().rev() {
                acc += *x;
                *x = acc * scale;
            }
        }
        for a in (0..n.saturating_sub(1)).rev() {
            for b in 0..n {
                self.hess[a * n + b] += self.hess[(a + 1) * n + b];
            }
        }
        if !self.hess.iter().all(|h| h.is_finite()) {
            return None;
        }
        for i in 0..n {
            self.lb[i] = -self.a_max - self.d[i];
            self.ub[i] = self.a_max - self.d[i];
            self.clo[i] = -self.u_max - self.u[i];
            self.chi[i] = self.u_max - self.u[i];
        }
        // The QP factors `H` on its free variables as it goes, so it is
        // the test of positive definiteness where it matters. When its
        // factor breaks down: the smallest Levenberg shift that makes all
        // of `H` positive definite, and the QP once more.
        let mut iterations = 0;
        for shifted in [false, true] {
            if shifted {
                self.shift_to_positive_definite()?;
            }
            self.step.fill(0.0);
            let data = QpData {
                h: &self.hess,
                g: &self.grad,
                lb: &self.lb,
                ub: &self.ub,
                c: Rows::Prefix,
                clo: &self.clo,
                chi: &self.chi,
            };
            let (status, it) = self.qp.solve(&data, &mut self.step);
            iterations += it;
            if status != QpStatus::NotConvex {
                return Some((iterations, shifted));
            }
        }
        None
    }

    /// Add the smallest Levenberg shift `tau I` (`tau` one of `1e-8, 1e-7,
    /// ...` times the largest diagonal) that makes the Hessian positive
    /// definite, tested by a Cholesky factor. `None` if none of
    /// [`MAX_SHIFTS`] did.
    fn shift_to_positive_definite(&mut self) -> Option<()> {
        let n = self.n;
        let top = (0..n).map(|i| self.hess[i * n + i].abs()).fold(0.0_f64, f64::max);
        let mut tau = 1e-8 * top.max(f64::MIN_POSITIVE);
        for _ in 0..MAX_SHIFTS {
            self.factor.copy_from_slice(&self.hess);
            for i in 0..n {
                self.factor[i * n + i] += tau;
            }
            if cholesky(&mut self.factor, n, n) {
                for i in 0..n {
                    self.hess[i * n + i] += tau;
                }
                return Some(());
            }
            tau *= 10.0;
        }
        None
    }

    /// The KKT residual of the point `(d, u)` with the last QP's
    /// multipliers and `self.grad` (its scaled gradient in the increments).
    fn kkt_residual(&self, d: &[f64], u: &[f64]) -> f64 {
        let (nu, mu) = self.qp.multipliers();
        let (bound_side, row_side) = self.qp.working_set();
        kkt_residual(
            &KktPoint {
                grad: &self.grad,
                d,
                u,
                nu,
                mu,
                bound_side,
                row_side,
            },
            self.u_max,
            self.a_max,
        )
    }

    /// Armijo backtracking along `self.step` from the current point of
    /// scaled cost `f`. On success the trial point becomes the current one,
    /// `self.grad_u` holds its gradient, and the new cost and whether the
    /// full step was taken are returned.
    fn line_search(&mut self, pb: &Problem, c: &CostParams, scale: f64, f: f64) -> Option<(f64, bool)> {
        let slope: f64 = self.grad.iter().zip(&self.step).map(|(g, p)| g * p).sum();
        // Not a descent direction (or a NaN slope): no step.
        let descent = slope < 0.0;
        if !descent {
            return None;
        }
        let prev = pb.previous.clamp(-self.u_max, self.u_max);
        let (bound_side, _) = self.qp.working_set();
        let mut t = 1.0;
        for halving in 0..=MAX_HALVINGS {
            for (i, (trial, side)) in self.trial_d.iter_mut().zip(bound_side).enumerate() {
                let x = self.d[i] + t * self.step[i];
                // A full step lands exactly on the QP's active bounds.
                *trial = match (halving, side) {
                    (0, Side::Lower) => -self.a_max,
                    (0, Side::Upper) => self.a_max,
                    _ => x.clamp(-self.a_max, self.a_max),
                };
            }
            rates_from_increments(&self.trial_d, prev, &mut self.trial_u);
            let ft = if halving == 0 {
                costs::smooth_cost_gradient(pb, c, &self.trial_u, &mut self.ws, &mut self.grad_u)
            } else {
                costs::smooth_cost(pb, c, &self.trial_u, &mut self.ws)
            } * scale;
            if ft.is_finite() && ft <= f + ARMIJO * t * slope {
                std::mem::swap(&mut self.d, &mut self.trial_d);
                std::mem::swap(&mut self.u, &mut self.trial_u);
                if halving > 0 {
                    costs::smooth_cost_gradient(pb, c, &self.u, &mut self.ws, &mut self.grad_u);
                }
                return Some((ft, halving == 0));
            }
            t *= 0.5;
        }
        None
    }
}

/// A point of the SQP's problem in the increments and the multipliers to
/// test it with (see [`kkt_residual`]).
#[derive(Debug, Clone, Copy)]
pub struct KktPoint<'a> {
    /// The scaled cost's gradient in the increments, `T^T dJ/dU`.
    pub grad: &'a [f64],
    /// The increments `d` (rad/s per step).
    pub d: &'a [f64],
    /// The rates `u = u_prev + T d` (rad/s).
    pub u: &'a [f64],
    /// Multipliers of the bounds `|d_i| <= a_max` (Eq. 13).
    pub nu: &'a [f64],
    /// Multipliers of the rows `|u_r| <= u_max` (Eq. 12).
    pub mu: &'a [f64],
    /// Which side of each bound `nu` belongs to.
    pub bound_side: &'a [Side],
    /// Which side of each row `mu` belongs to.
    pub row_side: &'a [Side],
}

/// The KKT residual of `p`: the largest of the stationarity
/// `|grad + nu + T^T mu|_inf`, the complementarity `|nu_i| slack_i` and
/// `|mu_r| slack_r`, the dual infeasibility (a multiplier of the wrong
/// sign) and the primal infeasibility (rad/s), all in the units of the
/// scaled cost.
pub fn kkt_residual(p: &KktPoint<'_>, u_max: f64, a_max: f64) -> f64 {
    let n = p.grad.len();
    let mut worst = 0.0_f64;
    // (T^T mu)_i = sum_(r >= i) mu_r.
    let mut tail = 0.0;
    for i in (0..n).rev() {
        tail += p.mu[i];
        worst = worst.max((p.grad[i] + p.nu[i] + tail).abs());
    }
    let term = |side: Side, mult: f64, to_lower: f64, to_upper: f64| -> f64 {
        let (slack, signed) = match side {
            Side::Inactive => return mult.abs(),
            Side::Lower => (to_lower, -mult),
            Side::Upper => (to_upper, mult),
        };
        (mult.abs() * slack.max(0.0)).max(-signed)
    };
    for i in 0..n {
        worst = worst.max(term(p.bound_side[i], p.nu[i], p.d[i] + a_max, a_max - p.d[i]));
        worst = worst.max(term(p.row_side[i], p.mu[i], p.u[i] + u_max, u_max - p.u[i]));
        worst = worst.max(p.d[i].abs() - a_max).max(p.u[i].abs() - u_max);
    }
    worst
}
