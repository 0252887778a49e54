//! `keepsight bench solver`: the MPC's per-solve figures on problems
//! sampled from the closed loops of the paper scenarios, side by side with
//! NLopt SLSQP (the paper's solver family) in the same run.
//!
//! Sampling: each paper scenario (`config/scenarios/paper-*.toml`) is flown
//! with the proposed method (Algorithm 1) at the requested horizon `N_p`;
//! every solve's problem (`s2(0|k)`, the previous command, the cost of the
//! switching mode) and its initial guess (the warm start of Eq. 31 or 32,
//! as in operation) are captured, and `--solves` of them are taken evenly
//! spaced over the pooled sequence. Each sampled problem is then solved
//! once by keepsight's solver in every formulation and once by NLopt SLSQP
//! (bounds for Eq. 12, the rate rows of Eq. 13 as one inequality
//! mconstraint), from the same initial guess, on the same smoothed cost and
//! gradient scaled by `solver::cost_scale`. Both answers are clipped into
//! Eqs. 12-13 as the controller would apply them and evaluated on the
//! paper's exact cost (`costs::exact_cost`).
//!
//! Times are wall-clock microseconds of one solve on the calling thread:
//! ours is `MpcSolver::solve` whole (including its checks and fallback),
//! NLopt's is `optimize` (its set-up is not counted). This module owns the
//! benchmark only; it never changes what the controller computes.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;

use crate::config::Params;
use crate::controller::costs::{self, Problem, Workspace};
use crate::controller::mpc::{Mpc, Variant};
use crate::controller::solver::{DEFAULT_FORMULATION, Formulation, MpcSolver, worst_violation};
use crate::controller::{Controller, SolveOutcome};
use crate::sim::metrics::quantile;
use crate::sim::runner::SIM_DEADLINE_US;
use crate::sim::scenario::{Scenario, shipped_names};
use crate::sim::world::{World, observation};

/// `keepsight bench solver`.
#[derive(Debug, Clone, Args)]
pub struct SolverArgs {
    /// Prediction horizon `N_p`, steps.
    #[arg(long, default_value_t = 20)]
    pub horizon: usize,
    /// Number of sampled problems to solve.
    #[arg(long, default_value_t = 1000)]
    pub solves: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Wall-clock deadline of every solve, microseconds (ours and
    /// NLopt's `maxtime`) [default: the parameters' `solver.deadline_us`].
    #[arg(long)]
    pub deadline_us: Option<u64>,
    /// Formulation of keepsight's solver reported as "ours" (`increments`
    /// or `rates`) [default: the solver's default]; every formulation is
    /// also reported under `alternatives`.
    #[arg(long)]
    pub formulation: Option<Formulation>,
    /// Seed of the closed-loop runs that supply the problems.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulate at most this many seconds of each scenario, s
    /// [default: the whole scenario].
    #[arg(long)]
    pub sim_seconds: Option<f64>,
    /// Override PANOC's iterations per ALM outer iteration (tuning).
    #[arg(long)]
    pub max_inner: Option<usize>,
    /// Override the ALM's outer iterations (tuning).
    #[arg(long)]
    pub max_outer: Option<usize>,
    /// Scenarios to sample, comma-separated [default: every `paper-*`].
    #[arg(long, value_delimiter = ',')]
    pub scenarios: Vec<String>,
}

/// The parameters of one scenario's closed loop.
#[derive(Debug, Clone)]
struct Group {
    params: Params,
    /// The scenario's own `solver.deadline_us` (the closed loop lifts it).
    deadline_us: u64,
}

/// One captured solve: the problem and the initial guess, rad/s.
#[derive(Debug, Clone)]
struct Sample {
    group: usize,
    problem: Problem,
    initial: Vec<f64>,
}

/// What one solver did on one sample.
#[derive(Debug, Clone, Copy)]
struct Solved {
    time_us: f64,
    iterations: usize,
    converged: bool,
    fallback: bool,
    /// The paper's exact cost of the applied (clipped) sequence.
    exact_cost: f64,
    /// Worst violation of Eqs. 12-13 by the sequence as the solver
    /// returned it, rad/s (before any clipping).
    violation: f64,
    /// Worst violation after the clipping every command goes through.
    applied_violation: f64,
    /// Why the solve stopped.
    outcome: &'static str,
}

/// The distribution of one solver's figures.
#[derive(Debug, Clone, Serialize)]
pub struct SolverFigures {
    /// Solver name.
    pub name: String,
    /// Median solve time, us.
    pub us_p50: f64,
    /// 90th percentile, us.
    pub us_p90: f64,
    /// 99th percentile, us.
    pub us_p99: f64,
    /// Worst solve, us.
    pub us_max: f64,
    /// Mean solve time, us.
    pub us_mean: f64,
    /// Mean iterations (ours: PANOC inner iterations; NLopt: objective
    /// evaluations).
    pub iterations_mean: f64,
    /// 99th percentile of the iterations.
    pub iterations_p99: f64,
    /// Most iterations of one solve.
    pub iterations_max: f64,
    /// Fraction of solves that converged to the tolerance.
    pub converged_frac: f64,
    /// Fraction of solves that fell back on the clipped warm start.
    pub fallback_frac: f64,
    /// Median exact cost (Eqs. 29, 36, 38 as printed).
    pub exact_cost_median: f64,
    /// Worst violation of Eqs. 12-13 as returned by the solver, rad/s.
    pub max_violation: f64,
    /// Worst violation of the applied (clipped) commands, rad/s: 0 means
    /// every command satisfied Eqs. 12-13.
    pub max_applied_violation: f64,
    /// Median over the samples of this solver's exact cost over NLopt's
    /// (`None` without NLopt).
    pub cost_ratio_median: Option<f64>,
    /// 90th percentile of the same ratio.
    pub cost_ratio_p90: Option<f64>,
    /// How many solves stopped for each reason.
    pub outcomes: std::collections::BTreeMap<String, usize>,
}

/// The JSON object `bench solver --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// `N_p`, steps.
    pub horizon: usize,
    /// Number of solves per solver.
    pub solves: usize,
    /// The scenarios sampled.
    pub scenarios: Vec<String>,
    /// Problems captured before sampling.
    pub captured: usize,
    /// The formulation reported as ours.
    pub formulation: String,
    /// The deadline of every solve, us.
    pub deadline_us: u64,
    /// Ours: median solve time, us.
    pub ours_us_p50: f64,
    /// Ours: 99th percentile, us.
    pub ours_us_p99: f64,
    /// Ours: worst solve, us.
    pub ours_us_max: f64,
    /// Ours: fraction converged.
    pub ours_converged_frac: f64,
    /// Ours: mean inner iterations.
    pub ours_iterations_mean: f64,
    /// NLopt SLSQP: median solve time, us (`None` without the feature).
    pub nlopt_us_p50: Option<f64>,
    /// NLopt SLSQP: 99th percentile, us.
    pub nlopt_us_p99: Option<f64>,
    /// NLopt SLSQP: worst solve, us.
    pub nlopt_us_max: Option<f64>,
    /// NLopt's median time over ours.
    pub speedup_p50: Option<f64>,
    /// Median over the samples of ours/NLopt on the exact cost.
    pub cost_ratio_median: Option<f64>,
    /// Worst solve time over the deadline (1.2 = 20 % overrun).
    pub deadline_overrun: f64,
    /// Whether every applied command of every solver satisfied Eqs. 12-13.
    pub constraints_ok: bool,
    /// Ours in full.
    pub ours: SolverFigures,
    /// NLopt SLSQP in full (`None` without the feature).
    pub nlopt: Option<SolverFigures>,
    /// Every formulation of keepsight's solver.
    pub alternatives: Vec<SolverFigures>,
    /// Why NLopt figures are missing, if they are.
    pub note: Option<String>,
}

/// The `paper-*` scenarios shipped in `config/scenarios/`.
pub fn paper_scenarios() -> Vec<String> {
    shipped_names()
        .into_iter()
        .filter(|n| n.starts_with("paper-"))
        .collect()
}

/// Fly `scenario` with the proposed method at `horizon` and capture every
/// solve.
fn capture(
    scenario: &Scenario,
    horizon: usize,
    seed: u64,
    sim_seconds: Option<f64>,
    out: &mut Vec<Problem>,
    initials: &mut Vec<Vec<f64>>,
) -> Params {
    let mut params = scenario.params().clone();
    params.mpc.horizon = horizon;
    params.solver.deadline_us = SIM_DEADLINE_US;
    let mut world = World::new(scenario, seed);
    let mut ctl = Mpc::new(&params, Variant::Switching);
    let end = sim_seconds.map_or(scenario.duration_s(), |s| s.min(scenario.duration_s()));
    let rate = scenario.spec().camera.rate_hz;
    let expected = (end * rate).ceil() as usize + 2;
    for _ in 0..4 * expected + 100 {
        if world.time() >= end - 1e-9 {
            break;
        }
        let due = world.next_delivery_t().min(end);
        world.advance((due - world.time()).max(0.0));
        for frame in world.take_frames() {
            let obs = observation(&frame);
            if let Ok(step) = ctl.step(&obs) {
                world.apply(&step.command);
                if let Some((pb, init)) = ctl.last_problem() {
                    if step.solve.outcome != SolveOutcome::NotApplicable {
                        out.push(*pb);
                        initials.push(init.to_vec());
                    }
                }
            }
        }
    }
    params
}

fn sample(args: &SolverArgs, names: &[String]) -> Result<(Vec<Group>, Vec<Sample>, usize)> {
    let mut groups = Vec::new();
    let mut all = Vec::new();
    for name in names {
        let scenario = Scenario::load(name).with_context(|| format!("loading scenario `{name}`"))?;
        let mut problems = Vec::new();
        let mut initials = Vec::new();
        let params = capture(
            &scenario,
            args.horizon,
            args.seed,
            args.sim_seconds,
            &mut problems,
            &mut initials,
        );
        let g = groups.len();
        groups.push(Group {
            params,
            deadline_us: scenario.params().solver.deadline_us,
        });
        for (problem, initial) in problems.into_iter().zip(initials) {
            all.push(Sample {
                group: g,
                problem,
                initial,
            });
        }
    }
    let captured = all.len();
    if captured == 0 {
        bail!("the closed loops produced no solve to sample");
    }
    let k = args.solves.min(captured);
    let picked = (0..k).map(|i| all[i * captured / k].clone()).collect();
    Ok((groups, picked, captured))
}

fn solve_ours(
    groups: &[Group],
    samples: &[Sample],
    formulation: Formulation,
    deadline: Duration,
    limits: (Option<usize>, Option<usize>),
) -> Vec<Solved> {
    let mut solvers: Vec<MpcSolver> = groups
        .iter()
        .map(|g| {
            let mut s = MpcSolver::new(&g.params);
            s.set_formulation(formulation);
            s.set_deadline(deadline);
            if limits.0.is_some() || limits.1.is_some() {
                s.set_iteration_limits(
                    limits.0.unwrap_or(g.params.solver.max_iterations),
                    limits.1.unwrap_or(crate::controller::solver::MAX_OUTER_ITERATIONS),
                );
            }
            s
        })
        .collect();
    let mut ws: Vec<Workspace> = groups.iter().map(|g| Workspace::new(g.params.mpc.horizon)).collect();
    let mut u = Vec::new();
    let mut one = |s: &Sample| -> Solved {
        let solver = &mut solvers[s.group];
        u.clear();
        u.extend_from_slice(&s.initial);
        let started = Instant::now();
        let status = solver.solve(&s.problem, &mut u);
        let time_us = started.elapsed().as_secs_f64() * 1e6;
        let (u_max, a_max) = solver.limits();
        let violation = worst_violation(&u, s.problem.previous, u_max, a_max);
        let c = *solver.cost_params();
        Solved {
            time_us,
            iterations: status.iterations,
            converged: status.outcome == SolveOutcome::Converged && !status.fallback,
            fallback: status.fallback,
            exact_cost: costs::exact_cost(&s.problem, &c, &u, &mut ws[s.group]),
            violation,
            applied_violation: violation,
            outcome: if status.fallback {
                "fallback"
            } else {
                status.outcome.as_str()
            },
        }
    };
    // Warm the caches (not timed).
    for s in samples.iter().take(20) {
        one(s);
    }
    samples.iter().map(one).collect()
}

/// A violation of Eqs. 12-13 at or below this (rad/s) is floating-point
/// rounding of `u_i - u_(i-1)`, not a violation.
pub const ROUNDING: f64 = 1e-12;

/// NLopt SLSQP on the sampled problems (the `nlopt` feature); without it
/// the report has no NLopt column.
#[cfg(feature = "nlopt")]
mod slsqp {
    use super::{Group, Sample, Solved};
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
                    Ok(nlopt::SuccessState::Success
                        | nlopt::SuccessState::FtolReached
                        | nlopt::SuccessState::XtolReached)
                );
            if !finite {
                x.clone_from(&s.initial);
            }
            clip_sequence(&mut x, previous, u_max, a_max);
            Solved {
                time_us,
                iterations: evals.get(),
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
}

#[cfg(feature = "nlopt")]
use slsqp::solve_nlopt;

#[cfg(not(feature = "nlopt"))]
fn solve_nlopt(_groups: &[Group], _samples: &[Sample], _deadline: Duration) -> Vec<Solved> {
    Vec::new()
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

fn ratio_quantile(a: &[Solved], b: &[Solved], q: f64) -> Option<f64> {
    if a.len() != b.len() || a.is_empty() {
        return None;
    }
    let ratios: Vec<f64> = a
        .iter()
        .zip(b)
        .filter(|(x, y)| x.exact_cost.is_finite() && y.exact_cost.is_finite() && y.exact_cost > 0.0)
        .map(|(x, y)| x.exact_cost / y.exact_cost)
        .collect();
    if ratios.is_empty() {
        None
    } else {
        Some(quantile(&sorted(ratios), q))
    }
}

fn figures(name: &str, r: &[Solved], reference: Option<&[Solved]>) -> SolverFigures {
    let n = r.len().max(1) as f64;
    let t = sorted(r.iter().map(|s| s.time_us).collect());
    let it = sorted(r.iter().map(|s| s.iterations as f64).collect());
    let cost = sorted(r.iter().map(|s| s.exact_cost).filter(|c| c.is_finite()).collect());
    SolverFigures {
        name: name.to_owned(),
        us_p50: quantile(&t, 0.5),
        us_p90: quantile(&t, 0.9),
        us_p99: quantile(&t, 0.99),
        us_max: t.last().copied().unwrap_or(0.0),
        us_mean: t.iter().sum::<f64>() / n,
        iterations_mean: it.iter().sum::<f64>() / n,
        iterations_p99: quantile(&it, 0.99),
        iterations_max: it.last().copied().unwrap_or(0.0),
        converged_frac: r.iter().filter(|s| s.converged).count() as f64 / n,
        fallback_frac: r.iter().filter(|s| s.fallback).count() as f64 / n,
        exact_cost_median: quantile(&cost, 0.5),
        max_violation: r.iter().map(|s| s.violation).fold(0.0, f64::max),
        max_applied_violation: r.iter().map(|s| s.applied_violation).fold(0.0, f64::max),
        cost_ratio_median: reference.and_then(|b| ratio_quantile(r, b, 0.5)),
        cost_ratio_p90: reference.and_then(|b| ratio_quantile(r, b, 0.9)),
        outcomes: r.iter().fold(std::collections::BTreeMap::new(), |mut m, s| {
            *m.entry(s.outcome.to_owned()).or_insert(0) += 1;
            m
        }),
    }
}

/// Sample, solve and summarise (the work of `bench solver`).
///
/// # Errors
/// A scenario that does not load, or closed loops that produce no solve.
pub fn measure(args: &SolverArgs) -> Result<Report> {
    if args.horizon == 0 || args.horizon > 400 {
        bail!("--horizon must be in [1, 400], got {}", args.horizon);
    }
    if args.solves == 0 {
        bail!("--solves must be at least 1");
    }
    let names = if args.scenarios.is_empty() {
        paper_scenarios()
    } else {
        args.scenarios.clone()
    };
    let (groups, samples, captured) = sample(args, &names)?;
    let deadline_us = args
        .deadline_us
        .unwrap_or_else(|| groups.first().map_or(20_000, |g| g.deadline_us));
    if deadline_us == 0 {
        bail!("--deadline-us must be at least 1");
    }
    let deadline = Duration::from_micros(deadline_us);
    let chosen = args.formulation.unwrap_or(DEFAULT_FORMULATION);
    let nlopt = solve_nlopt(&groups, &samples, deadline);
    let reference = (!nlopt.is_empty()).then_some(nlopt.as_slice());
    let mut ours = None;
    let mut alternatives = Vec::new();
    for f in Formulation::ALL {
        let r = solve_ours(&groups, &samples, f, deadline, (args.max_inner, args.max_outer));
        let fig = figures(&format!("keepsight-{}", f.as_str()), &r, reference);
        if f == chosen {
            ours = Some((r, fig.clone()));
        }
        alternatives.push(fig);
    }
    let Some((ours_raw, ours)) = ours else {
        bail!("formulation {} was not measured", chosen.as_str());
    };
    let nlopt_fig = reference.map(|r| figures("nlopt-slsqp", r, None));
    let worst = ours.us_max;
    let constraints_ok = ours_raw.iter().all(|s| s.applied_violation <= ROUNDING)
        && nlopt.iter().all(|s| s.applied_violation <= ROUNDING);
    Ok(Report {
        horizon: args.horizon,
        solves: samples.len(),
        scenarios: names,
        captured,
        formulation: chosen.as_str().to_owned(),
        deadline_us,
        ours_us_p50: ours.us_p50,
        ours_us_p99: ours.us_p99,
        ours_us_max: ours.us_max,
        ours_converged_frac: ours.converged_frac,
        ours_iterations_mean: ours.iterations_mean,
        nlopt_us_p50: nlopt_fig.as_ref().map(|f| f.us_p50),
        nlopt_us_p99: nlopt_fig.as_ref().map(|f| f.us_p99),
        nlopt_us_max: nlopt_fig.as_ref().map(|f| f.us_max),
        speedup_p50: nlopt_fig.as_ref().map(|f| f.us_p50 / ours.us_p50.max(1e-9)),
        cost_ratio_median: ours.cost_ratio_median,
        deadline_overrun: worst / deadline_us as f64,
        constraints_ok,
        ours,
        nlopt: nlopt_fig,
        alternatives,
        note: reference.is_none().then(|| {
            "NLopt figures need the `nlopt` feature: cargo run --release --features nlopt -- bench solver".to_owned()
        }),
    })
}

/// A plain-text table of a report.
pub fn table(r: &Report) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "N_p = {}, {} solves sampled from {} captured ({}), deadline {} us",
        r.horizon,
        r.solves,
        r.captured,
        r.scenarios.join(", "),
        r.deadline_us
    );
    let _ = writeln!(
        s,
        "{:<22} {:>8} {:>8} {:>8} {:>9} {:>7} {:>7} {:>9} {:>9} {:>10}",
        "solver", "p50 us", "p90 us", "p99 us", "max us", "iters", "conv", "fallback", "cost/nl", "max viol"
    );
    let rows = r.alternatives.iter().chain(r.nlopt.iter());
    for f in rows {
        let ratio = f.cost_ratio_median.map_or("-".to_owned(), |x| format!("{x:.4}"));
        let _ = writeln!(
            s,
            "{:<22} {:>8.1} {:>8.1} {:>8.1} {:>9.1} {:>7.1} {:>7.3} {:>9.4} {:>9} {:>10.1e}",
            f.name,
            f.us_p50,
            f.us_p90,
            f.us_p99,
            f.us_max,
            f.iterations_mean,
            f.converged_frac,
            f.fallback_frac,
            ratio,
            f.max_violation
        );
        let _ = writeln!(s, "{:<22} outcomes {:?}", "", f.outcomes);
    }
    let _ = writeln!(
        s,
        "ours = keepsight-{}: worst {:.0} us = {:.2} x deadline; every applied command within Eqs. 12-13: {}",
        r.formulation, r.ours_us_max, r.deadline_overrun, r.constraints_ok
    );
    if let Some(x) = r.speedup_p50 {
        let _ = writeln!(s, "speedup at the median over NLopt SLSQP: {x:.2}");
    }
    if let Some(n) = &r.note {
        let _ = writeln!(s, "{n}");
    }
    s
}

/// `keepsight bench solver`: measure; the table (or one JSON object) to
/// print, and the note, if any, on stderr.
///
/// # Errors
/// As [`measure`], or a report that does not serialise.
pub fn run(args: &SolverArgs) -> Result<crate::shell::Report> {
    let report = measure(args)?;
    let mut out = if args.json {
        crate::shell::Report::json(&report)?
    } else {
        crate::shell::Report::none().and_text(table(&report))
    };
    if let Some(n) = &report.note {
        out = out.and_note(n);
    }
    Ok(out)
}
