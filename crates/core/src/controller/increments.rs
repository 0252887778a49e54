//! An alternative formulation of the MPC's solve that exploits the
//! problem's structure: a change of variables from the yaw rates
//! `U = (u_0 .. u_(N_p-1))` (rad/s) to their increments
//! `D = (d_0 .. d_(N_p-1))`, `d_i = u_i - u_(i-1)` with `u_(-1)` the previous
//! command (rad/s per step).
//!
//! The rate constraint of Eq. 13, `|d_i| <= a_max`, becomes the box PANOC
//! projects on exactly and cheaply, and the magnitude constraint of Eq. 12,
//! `|u_i| <= u_max` with `u = u_prev + cumsum(D)`, becomes the ALM's `F1`
//! mapping (Jacobian-transpose product: the reverse cumulative sum). Along
//! the closed loops of the paper the rate constraint is the one that is
//! active (a turn is rate-limited long before it is magnitude-limited), so
//! the ALM rarely needs more than one outer iteration, while the direct
//! formulation of `solver` pays outer iterations and a penalty-stiffened
//! inner problem whenever a rate row is active.
//!
//! This module owns the arithmetic of the change of variables and the OpEn
//! set-up for it; it is called by `solver::MpcSolver` (which keeps the
//! cache, the deadline, the acceptance checks and the fallback) and knows
//! nothing of the switching counter, the vehicle or the network.

use std::cell::RefCell;

use optimization_engine::alm::{AlmCache, AlmFactory, AlmOptimizer, AlmProblem, NO_JACOBIAN_MAPPING, NO_MAPPING};
use optimization_engine::constraints::{BallInf, Rectangle};
use optimization_engine::{FunctionCallResult, SolverError};

use crate::controller::SolveOutcome;
use crate::controller::costs::{self, CostParams, Problem, Workspace};
use crate::controller::solver::alm::{self, MULTIPLIER_BOUND, SolverSettings, cost_scale, tuned_alm};

/// Preallocated buffers of the increment formulation (one per solver).
#[derive(Debug, Clone)]
pub struct IncrementScratch {
    d: Vec<f64>,
    d_lo: Vec<f64>,
    d_hi: Vec<f64>,
    u_lo: Vec<f64>,
    u_hi: Vec<f64>,
    u: RefCell<Vec<f64>>,
    grad_u: RefCell<Vec<f64>>,
}

impl IncrementScratch {
    /// Buffers for a horizon of `n` steps with the limits `u_max` (rad/s,
    /// Eq. 12) and `a_max` (rad/s per step, Eq. 13).
    pub fn new(n: usize, u_max: f64, a_max: f64) -> Self {
        Self {
            d: vec![0.0; n],
            d_lo: vec![-a_max; n],
            d_hi: vec![a_max; n],
            u_lo: vec![-u_max; n],
            u_hi: vec![u_max; n],
            u: RefCell::new(vec![0.0; n]),
            grad_u: RefCell::new(vec![0.0; n]),
        }
    }
}

/// `u = previous + cumsum(d)` (rad/s), into `u` (same length as `d`).
pub fn rates_from_increments(d: &[f64], previous: f64, u: &mut [f64]) {
    let mut acc = previous;
    for (x, &di) in u.iter_mut().zip(d) {
        acc += di;
        *x = acc;
    }
}

/// `d_i = u_i - u_(i-1)` with `u_(-1) = previous`, into `d`.
pub fn increments_from_rates(u: &[f64], previous: f64, d: &mut [f64]) {
    alm::rate_differences(u, previous, d);
}

/// The transpose of the Jacobian of `rates_from_increments` applied to `y`:
/// the reverse cumulative sum `out_j = sum_(i >= j) y_i`, into `out`.
pub fn reverse_cumsum(y: &[f64], out: &mut [f64]) {
    let mut acc = 0.0;
    for (o, &yi) in out.iter_mut().zip(y).rev() {
        acc += yi;
        *o = acc;
    }
}

/// Minimise the smoothed cost of `problem` over the increments, starting
/// from the rates in `candidate` (rad/s, already inside Eq. 12); on return
/// `candidate` holds the rates of the solution. Returns OpEn's outcome and
/// its inner iterations.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve(
    cache: &mut AlmCache,
    settings: &SolverSettings,
    cost_params: &CostParams,
    problem: &Problem,
    scratch: &mut IncrementScratch,
    workspace: &RefCell<Workspace>,
    candidate: &mut [f64],
) -> (SolveOutcome, usize) {
    let IncrementScratch {
        d,
        d_lo,
        d_hi,
        u_lo,
        u_hi,
        u: u_buf,
        grad_u,
    } = scratch;
    let n = candidate.len();
    let previous = problem.previous;
    let a_max = d_hi.first().copied().unwrap_or(0.0);
    increments_from_rates(candidate, previous, d);
    d.iter_mut().for_each(|x| *x = x.clamp(-a_max, a_max));
    let scale = cost_scale(problem, cost_params);
    let f = |dv: &[f64], out: &mut f64| -> FunctionCallResult {
        let mut u = u_buf.borrow_mut();
        rates_from_increments(dv, previous, &mut u);
        let v = costs::smooth_cost(problem, cost_params, &u, &mut workspace.borrow_mut());
        if v.is_finite() {
            *out = v * scale;
            Ok(())
        } else {
            Err(SolverError::NotFiniteComputation("MPC cost"))
        }
    };
    let df = |dv: &[f64], grad: &mut [f64]| -> FunctionCallResult {
        let mut u = u_buf.borrow_mut();
        let mut gu = grad_u.borrow_mut();
        rates_from_increments(dv, previous, &mut u);
        let v = costs::smooth_cost_gradient(problem, cost_params, &u, &mut workspace.borrow_mut(), &mut gu);
        reverse_cumsum(&gu, grad);
        grad.iter_mut().for_each(|g| *g *= scale);
        if v.is_finite() && grad.iter().all(|g| g.is_finite()) {
            Ok(())
        } else {
            Err(SolverError::NotFiniteComputation("MPC gradient"))
        }
    };
    let f1 = move |dv: &[f64], out: &mut [f64]| -> FunctionCallResult {
        rates_from_increments(dv, previous, out);
        Ok(())
    };
    let jf1t = |_d: &[f64], y: &[f64], out: &mut [f64]| -> FunctionCallResult {
        reverse_cumsum(y, out);
        Ok(())
    };
    let u_set = || Rectangle::new(Some(u_lo.as_slice()), Some(u_hi.as_slice()));
    let factory = AlmFactory::new(
        f,
        df,
        Some(f1),
        Some(jf1t),
        NO_MAPPING,
        NO_JACOBIAN_MAPPING,
        Some(u_set()),
        0,
    );
    let problem_alm = AlmProblem::new(
        Rectangle::new(Some(d_lo.as_slice()), Some(d_hi.as_slice())),
        Some(u_set()),
        Some(BallInf::new(None, MULTIPLIER_BOUND)),
        |dv: &[f64], xi: &[f64], cost: &mut f64| -> FunctionCallResult { factory.psi(dv, xi, cost) },
        |dv: &[f64], xi: &[f64], grad: &mut [f64]| -> FunctionCallResult { factory.d_psi(dv, xi, grad) },
        Some(f1),
        NO_MAPPING,
        n,
        0,
    );
    let mut optimizer = tuned_alm!(AlmOptimizer::new(cache, problem_alm), settings);
    let result = optimizer.solve(d);
    rates_from_increments(d, previous, candidate);
    alm::outcome(&result, candidate)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn change_of_variables_round_trips_and_its_adjoint_is_consistent() {
        let u = [0.1, 0.13, 0.09, -0.02];
        let mut d = [0.0; 4];
        increments_from_rates(&u, 0.05, &mut d);
        let mut back = [0.0; 4];
        rates_from_increments(&d, 0.05, &mut back);
        for (a, b) in u.iter().zip(&back) {
            assert!((a - b).abs() < 1e-15, "{a} vs {b}");
        }
        // <J dd, y> = <dd, J^T y> for the linear part of the map.
        let dd = [0.3, -0.2, 0.5, 0.1];
        let y = [1.0, -2.0, 0.5, 3.0];
        let mut jdd = [0.0; 4];
        rates_from_increments(&dd, 0.0, &mut jdd);
        let mut jty = [0.0; 4];
        reverse_cumsum(&y, &mut jty);
        let lhs: f64 = jdd.iter().zip(&y).map(|(a, b)| a * b).sum();
        let rhs: f64 = dd.iter().zip(&jty).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12, "{lhs} vs {rhs}");
    }
}
