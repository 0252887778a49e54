//! NLopt SLSQP (the paper's solver family) on `bench solver`'s sampled
//! problems, with the `nlopt` feature: bounds for Eq. 12, the `2 N_p` rate
//! rows of Eq. 13 as one inequality mconstraint, the same smoothed cost and
//! gradient scaled by `solver::cost_scale`, from the same initial guess.
//! Its answer is clipped into Eqs. 12-13 as the controller would apply it.

use super::Solved;
use super::problems::{Group, Sample};
use crate::controller::costs::{self, CostParams, Workspace};
use crate::controller::solver::{clip_sequence, worst_violation};
use std::time::{Duration, Instant};

pub(super) fn solve_nlopt(groups: &[Group], samples: &[Sample], deadline: Duration) -> Vec<Solved> {
    use nlopt::{Algorithm, Nlopt, Target};
    use std::cell::{Cell, RefCell};

    let mut ws: Vec<Workspace> = groups.iter().map(|g| Workspace::new(g.params.mpc.horizon)).collect();
    let mut one = |s: &Sample| -> Solved {
        let p = &groups[s.group].params;
        let c = CostParams::from_params(p);
        let n = s.initial.len();
        let (u_max, a_max) = (p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
        let scale = crate::controller::solver::cost_scale(&s.problem, &c);
        let evals = Cell::new(0usize);
        let work = RefCell::new(Workspace::new(n));
        let problem = s.problem;
        let obj = |x: &[f64], grad: Option<&mut [f64]>, _: &mut ()| -> f64 {
            evals.set(evals.get() + 1);
            let mut w = work.borrow_mut();
            match grad {
                Some(g) => {
                    let v = costs::smooth_cost_gradient(&problem, &c, x, &mut w, g);
                    g.iter_mut().for_each(|gi| *gi *= scale);
                    v * scale
                }
                None => costs::smooth_cost(&problem, &c, x, &mut w) * scale,
            }
        };
        let mut opt = Nlopt::new(Algorithm::Slsqp, n, obj, Target::Minimize, ());
        let previous = problem.previous;
        // Rows 0..n: d_i - a_max <= 0; rows n..2n: -d_i - a_max <= 0, with
        // d_i = u_i - u_(i-1) and u_(-1) the previous command.
        let rates = move |out: &mut [f64], x: &[f64], grad: Option<&mut [f64]>, _: &mut ()| {
            let mut prev = previous;
            for i in 0..n {
                let d = x[i] - prev;
                out[i] = d - a_max;
                out[n + i] = -d - a_max;
                prev = x[i];
            }
            if let Some(g) = grad {
                g.iter_mut().for_each(|v| *v = 0.0);
                for i in 0..n {
                    g[i * n + i] = 1.0;
                    g[(n + i) * n + i] = -1.0;
                    if i > 0 {
                        g[i * n + i - 1] = -1.0;
                        g[(n + i) * n + i - 1] = 1.0;
                    }
                }
            }
        };
        let tols = vec![1e-9; 2 * n];
        let setup = opt
            .set_lower_bound(-u_max)
            .and_then(|_| opt.set_upper_bound(u_max))
            .and_then(|_| opt.add_inequality_mconstraint(2 * n, rates, (), &tols))
            .and_then(|_| opt.set_xtol_rel(NLOPT_XTOL_REL))
            .and_then(|_| opt.set_ftol_rel(NLOPT_FTOL_REL))
            .and_then(|_| opt.set_maxeval(NLOPT_MAX_EVALS))
            .and_then(|_| opt.set_maxtime(deadline.as_secs_f64()));
        let mut x: Vec<f64> = s.initial.iter().map(|v| v.clamp(-u_max, u_max)).collect();
        let started = Instant::now();
        let result = match setup {
            Ok(_) => opt.optimize(&mut x).map(|(state, _)| state).map_err(|(e, _)| e),
            Err(e) => Err(e),
        };
        let time_us = started.elapsed().as_secs_f64() * 1e6;
        let finite = x.iter().all(|v| v.is_finite());
        let violation = worst_violation(&x, previous, u_max, a_max);
        let converged = finite
            && matches!(
                result,
                Ok(nlopt::SuccessState::Success | nlopt::SuccessState::FtolReached | nlopt::SuccessState::XtolReached)
            );
        if !finite {
            x.clone_from(&s.initial);
        }
        clip_sequence(&mut x, previous, u_max, a_max);
        Solved {
            time_us,
            iterations: evals.get(),
            inner_iterations: 0,
            converged,
            fallback: !finite,
            exact_cost: costs::exact_cost(&problem, &c, &x, &mut ws[s.group]),
            violation,
            applied_violation: worst_violation(&x, previous, u_max, a_max),
            outcome: match result {
                Ok(state) => nlopt_state(state),
                Err(_) => "failed",
            },
        }
    };
    for s in samples.iter().take(20) {
        one(s);
    }
    samples.iter().map(one).collect()
}

/// NLopt's relative tolerance on `U`.
const NLOPT_XTOL_REL: f64 = 1e-6;
/// NLopt's relative tolerance on the cost.
const NLOPT_FTOL_REL: f64 = 1e-8;
/// NLopt's evaluation budget.
const NLOPT_MAX_EVALS: u32 = 1000;

fn nlopt_state(s: nlopt::SuccessState) -> &'static str {
    match s {
        nlopt::SuccessState::Success => "success",
        nlopt::SuccessState::StopValReached => "stopval",
        nlopt::SuccessState::FtolReached => "ftol",
        nlopt::SuccessState::XtolReached => "xtol",
        nlopt::SuccessState::MaxEvalReached => "max_evals",
        nlopt::SuccessState::MaxTimeReached => "max_time",
    }
}
