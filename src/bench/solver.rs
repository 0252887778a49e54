//! `keepsight bench solver`: the MPC's per-solve figures, every solver
//! side by side in one run on the same problems: OpEn's two formulations
//! (`increments`, the reference, and `rates`), the structured SQP (`sqp`)
//! and, with the `nlopt` feature, NLopt SLSQP (the paper's solver family).
//!
//! Two sets of problems ([`problems`]): **captured** from the closed loops
//! of the paper scenarios and **fleet**, those of the fleet bench's
//! replayed loiter. Each sampled problem is solved once by each solver from
//! the same initial guess (the warm start of Eq. 31 or 32, as in
//! operation), on the same smoothed cost; every answer is clipped into
//! Eqs. 12-13 as the controller would apply it and scored on the paper's
//! exact cost (`costs::exact_cost`). Per solver: time quantiles,
//! iterations, the converged share, and the exact cost's ratio to the best
//! any solver found on the same problem and to OpEn's (`increments`).
//!
//! Times are wall-clock microseconds of one solve on the calling thread:
//! ours is `MpcSolver::solve` whole (including its checks and fallback),
//! NLopt's is `optimize` (its set-up is not counted). This module owns the
//! benchmark only; it never changes what the controller computes.

use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::Args;
use serde::Serialize;

use crate::controller::SolveOutcome;
use crate::controller::costs::{self, Workspace};
use crate::controller::solver::{DEFAULT_FORMULATION, Formulation, MpcSolver, worst_violation};
use crate::sim::metrics::quantile;

pub mod problems;
pub use problems::{FLEET_SCENARIO, paper_scenarios};
use problems::{Group, ProblemSet, Sample};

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
    /// Formulation of keepsight's solver reported as "ours" (`increments`,
    /// `rates` or `sqp`) [default: the parameters' default]; every
    /// formulation is also reported under `alternatives`.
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
    /// Number of problems sampled from the fleet bench's loiter track
    /// (0: no fleet set).
    #[arg(long, default_value_t = 1000)]
    pub fleet_solves: usize,
}

/// What one solver did on one sample.
#[derive(Debug, Clone, Copy)]
struct Solved {
    time_us: f64,
    iterations: usize,
    /// The SQP's active-set iterations over its QPs (0 for the others).
    inner_iterations: usize,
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

/// Quantiles of one solver's exact cost over a reference's, per problem.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Ratios {
    /// Median ratio.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest ratio.
    pub max: f64,
    /// Share of problems with a ratio at most 1.001.
    pub within_1e3: f64,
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
    /// Mean iterations (OpEn: PANOC inner iterations; SQP: QPs solved;
    /// NLopt: objective evaluations).
    pub iterations_mean: f64,
    /// 99th percentile of the iterations.
    pub iterations_p99: f64,
    /// Most iterations of one solve.
    pub iterations_max: f64,
    /// SQP: mean active-set iterations per solve, over all its QPs.
    pub qp_iterations_mean: f64,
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
    /// The exact cost over the best (lowest) any solver of the run found on
    /// the same problem.
    pub cost_ratio_best: Ratios,
    /// The exact cost over OpEn's (`increments`) on the same problem.
    pub cost_ratio_open: Ratios,
    /// How many solves stopped for each reason.
    pub outcomes: std::collections::BTreeMap<String, usize>,
}

/// Every solver on one set of problems.
#[derive(Debug, Clone, Serialize)]
pub struct SetReport {
    /// `captured` (the paper scenarios' closed loops) or `fleet` (the
    /// fleet bench's loiter track).
    pub name: String,
    /// The scenarios flown.
    pub scenarios: Vec<String>,
    /// Problems captured before sampling.
    pub captured: usize,
    /// Problems solved by each solver.
    pub solves: usize,
    /// Every formulation of keepsight's solver, then NLopt if built.
    pub solvers: Vec<SolverFigures>,
}

/// The JSON object `bench solver --json` prints. The top-level figures are
/// those of the captured set.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// `N_p`, steps.
    pub horizon: usize,
    /// Number of solves per solver (captured set).
    pub solves: usize,
    /// The scenarios sampled (captured set).
    pub scenarios: Vec<String>,
    /// Problems captured before sampling (captured set).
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
    /// Ours: mean iterations.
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
    /// Ours: worst solve time over the deadline (1.2 = 20 % overrun), every
    /// set.
    pub deadline_overrun: f64,
    /// Whether every applied command of every solver in every set
    /// satisfied Eqs. 12-13.
    pub constraints_ok: bool,
    /// Ours in full.
    pub ours: SolverFigures,
    /// NLopt SLSQP in full (`None` without the feature).
    pub nlopt: Option<SolverFigures>,
    /// Every formulation of keepsight's solver (captured set).
    pub alternatives: Vec<SolverFigures>,
    /// Every set, every solver: `captured`, then `fleet`.
    pub sets: Vec<SetReport>,
    /// Why NLopt figures are missing, if they are.
    pub note: Option<String>,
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
            inner_iterations: solver.last_sqp().map_or(0, |q| q.qp_iterations),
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

#[cfg(feature = "nlopt")]
mod slsqp;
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

/// Per-problem ratios of `a`'s exact cost over `reference`'s (the problems
/// where both are finite and the reference positive).
fn ratios(a: &[Solved], reference: &[f64]) -> Vec<f64> {
    a.iter()
        .zip(reference)
        .filter(|(x, y)| x.exact_cost.is_finite() && y.is_finite() && **y > 0.0)
        .map(|(x, y)| x.exact_cost / y)
        .collect()
}

fn ratio_quantile(a: &[Solved], b: &[Solved], q: f64) -> Option<f64> {
    if a.len() != b.len() || a.is_empty() {
        return None;
    }
    let costs: Vec<f64> = b.iter().map(|s| s.exact_cost).collect();
    let r = ratios(a, &costs);
    (!r.is_empty()).then(|| quantile(&sorted(r), q))
}

fn summarise(r: Vec<f64>) -> Ratios {
    let n = r.len().max(1) as f64;
    let within = r.iter().filter(|x| **x <= 1.001).count() as f64 / n;
    let r = sorted(r);
    Ratios {
        median: quantile(&r, 0.5),
        p99: quantile(&r, 0.99),
        max: r.last().copied().unwrap_or(f64::NAN),
        within_1e3: within,
    }
}

/// What one solver's figures are compared with: NLopt's solves (if built),
/// the best exact cost per problem and OpEn's.
struct References<'a> {
    nlopt: Option<&'a [Solved]>,
    best: &'a [f64],
    open: &'a [f64],
}

fn figures(name: &str, r: &[Solved], refs: &References<'_>) -> SolverFigures {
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
        qp_iterations_mean: r.iter().map(|s| s.inner_iterations as f64).sum::<f64>() / n,
        converged_frac: r.iter().filter(|s| s.converged).count() as f64 / n,
        fallback_frac: r.iter().filter(|s| s.fallback).count() as f64 / n,
        exact_cost_median: quantile(&cost, 0.5),
        max_violation: r.iter().map(|s| s.violation).fold(0.0, f64::max),
        max_applied_violation: r.iter().map(|s| s.applied_violation).fold(0.0, f64::max),
        cost_ratio_median: refs.nlopt.and_then(|b| ratio_quantile(r, b, 0.5)),
        cost_ratio_p90: refs.nlopt.and_then(|b| ratio_quantile(r, b, 0.9)),
        cost_ratio_best: summarise(ratios(r, refs.best)),
        cost_ratio_open: summarise(ratios(r, refs.open)),
        outcomes: r.iter().fold(std::collections::BTreeMap::new(), |mut m, s| {
            *m.entry(s.outcome.to_owned()).or_insert(0) += 1;
            m
        }),
    }
}

/// Every solver on one set: the figures (formulations in
/// `Formulation::ALL` order, then NLopt), and the raw results of the
/// chosen formulation and of NLopt.
struct SetRun {
    report: SetReport,
    chosen: Vec<Solved>,
    nlopt: Vec<Solved>,
}

fn run_set(args: &SolverArgs, set: &ProblemSet, deadline: Duration, chosen: Formulation) -> SetRun {
    let nlopt = solve_nlopt(&set.groups, &set.samples, deadline);
    let ours: Vec<(Formulation, Vec<Solved>)> = Formulation::ALL
        .into_iter()
        .map(|f| {
            let r = solve_ours(&set.groups, &set.samples, f, deadline, (args.max_inner, args.max_outer));
            (f, r)
        })
        .collect();
    let n = set.samples.len();
    let best: Vec<f64> = (0..n)
        .map(|i| {
            ours.iter()
                .map(|(_, r)| r[i].exact_cost)
                .chain(nlopt.get(i).map(|s| s.exact_cost))
                .filter(|c| c.is_finite())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let open: Vec<f64> = ours
        .iter()
        .find(|(f, _)| *f == Formulation::Increments)
        .map(|(_, r)| r.iter().map(|s| s.exact_cost).collect())
        .unwrap_or_default();
    let refs = References {
        nlopt: (!nlopt.is_empty()).then_some(nlopt.as_slice()),
        best: &best,
        open: &open,
    };
    let mut solvers: Vec<SolverFigures> = ours
        .iter()
        .map(|(f, r)| figures(&format!("keepsight-{}", f.as_str()), r, &refs))
        .collect();
    if let Some(nl) = refs.nlopt {
        solvers.push(figures("nlopt-slsqp", nl, &References { nlopt: None, ..refs }));
    }
    let chosen = ours
        .into_iter()
        .find(|(f, _)| *f == chosen)
        .map(|(_, r)| r)
        .unwrap_or_default();
    SetRun {
        report: SetReport {
            name: set.name.to_owned(),
            scenarios: set.scenarios.clone(),
            captured: set.captured,
            solves: n,
            solvers,
        },
        chosen,
        nlopt,
    }
}

/// Sample, solve and summarise (the work of `bench solver`).
///
/// # Errors
/// A scenario that does not load, or runs that produce no solve.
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
    let mut sets = vec![problems::closed_loops(args, &names)?];
    if args.fleet_solves > 0 {
        sets.push(problems::fleet_track(args)?);
    }
    let deadline_us = args
        .deadline_us
        .unwrap_or_else(|| sets[0].groups.first().map_or(20_000, |g| g.deadline_us));
    if deadline_us == 0 {
        bail!("--deadline-us must be at least 1");
    }
    let deadline = Duration::from_micros(deadline_us);
    let chosen = args.formulation.unwrap_or(DEFAULT_FORMULATION);
    let runs: Vec<SetRun> = sets.iter().map(|s| run_set(args, s, deadline, chosen)).collect();
    let constraints_ok = runs.iter().all(|r| {
        r.chosen.iter().chain(&r.nlopt).all(|s| s.applied_violation <= ROUNDING)
            && r.report.solvers.iter().all(|f| f.max_applied_violation <= ROUNDING)
    });
    let worst = runs
        .iter()
        .flat_map(|r| r.chosen.iter())
        .map(|s| s.time_us)
        .fold(0.0, f64::max);
    let first = &runs[0].report;
    let name = format!("keepsight-{}", chosen.as_str());
    let Some(ours) = first.solvers.iter().find(|f| f.name == name).cloned() else {
        bail!("formulation {} was not measured", chosen.as_str());
    };
    let nlopt_fig = first.solvers.iter().find(|f| f.name == "nlopt-slsqp").cloned();
    let alternatives: Vec<SolverFigures> = first
        .solvers
        .iter()
        .filter(|f| f.name.starts_with("keepsight-"))
        .cloned()
        .collect();
    Ok(Report {
        horizon: args.horizon,
        solves: first.solves,
        scenarios: first.scenarios.clone(),
        captured: first.captured,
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
        sets: runs.into_iter().map(|r| r.report).collect(),
        note: cfg!(not(feature = "nlopt")).then(|| {
            "NLopt figures need the `nlopt` feature: cargo run --release --features nlopt -- bench solver".to_owned()
        }),
    })
}

/// A plain-text table of a report.
pub fn table(r: &Report) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "N_p = {}, deadline {} us", r.horizon, r.deadline_us);
    for set in &r.sets {
        let _ = writeln!(
            s,
            "\n{}: {} solves sampled from {} captured ({})",
            set.name,
            set.solves,
            set.captured,
            set.scenarios.join(", ")
        );
        let _ = writeln!(
            s,
            "{:<22} {:>7} {:>7} {:>7} {:>8} {:>6} {:>7} {:>6} {:>9} {:>9} {:>9} {:>9} {:>8}",
            "solver",
            "p50 us",
            "p90 us",
            "p99 us",
            "max us",
            "iters",
            "qp its",
            "conv",
            "/best med",
            "/best max",
            "/OpEn med",
            "/OpEn max",
            "max viol"
        );
        for f in &set.solvers {
            let _ = writeln!(
                s,
                "{:<22} {:>7.1} {:>7.1} {:>7.1} {:>8.1} {:>6.1} {:>7.1} {:>6.4} {:>9.5} {:>9.4} {:>9.5} {:>9.4} {:>8.1e}",
                f.name,
                f.us_p50,
                f.us_p90,
                f.us_p99,
                f.us_max,
                f.iterations_mean,
                f.qp_iterations_mean,
                f.converged_frac,
                f.cost_ratio_best.median,
                f.cost_ratio_best.max,
                f.cost_ratio_open.median,
                f.cost_ratio_open.max,
                f.max_violation
            );
            let _ = writeln!(
                s,
                "{:<22} within 1.001 of OpEn {:.4}, p99 ratio to OpEn {:.5}; outcomes {:?}",
                "", f.cost_ratio_open.within_1e3, f.cost_ratio_open.p99, f.outcomes
            );
        }
    }
    let _ = writeln!(
        s,
        "\nours = keepsight-{}: worst {:.0} us = {:.2} x deadline; every applied command within Eqs. 12-13: {}",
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
