//! `keepsight sim` and `keepsight compare`: their arguments (clap), the
//! progress bar (indicatif, only when stderr is a terminal) and the
//! reports. The work is the simulator's (`sim::runner`, `sim::batch`,
//! `sim::sweep`, `sim::report`), which takes progress as a plain callback
//! and knows nothing of the terminal. No network, no runtime.

use crate::config::{Formulation, SwitchReading};
use crate::controller::Method;
use crate::shell::Report;
use crate::sim::batch::{paper_methods, run_many};
use crate::sim::metrics::{Summary, summarize};
use crate::sim::plot;
use crate::sim::report::{table, write_run};
use crate::sim::runner::{Run, run_with_progress};
use crate::sim::scenario::{Scenario, shipped_names};
use anyhow::{Context, Result};
use clap::Args;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

/// Which reading of Eq. 40 to run, overriding the scenario's params.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SwitchArg {
    /// `docs/MODEL.md`'s reading.
    Default,
    /// Eq. 40 as printed.
    Literal,
}

/// `--air-data`: what the sweep's simulated vehicles report in `state`
/// (`sim::sweep::AirData`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AirDataArg {
    /// Case (c): no ground velocity, no wind estimate.
    None,
    /// Case (b): the ground velocity (GNSS/INS).
    Ground,
    /// Case (a): the ground velocity and the autopilot's wind.
    Autopilot,
}

impl From<AirDataArg> for crate::sim::sweep::AirData {
    fn from(a: AirDataArg) -> Self {
        match a {
            AirDataArg::None => Self::None,
            AirDataArg::Ground => Self::Ground,
            AirDataArg::Autopilot => Self::Autopilot,
        }
    }
}

/// `keepsight sim`: one closed-loop run.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// Scenario name (a file in config/scenarios/) or path to a TOML file.
    #[arg(long)]
    pub scenario: String,
    /// The method to fly.
    #[arg(long, default_value = "proposed")]
    pub method: Method,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory [default: runs/SCENARIO/METHOD].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Override the reading of the switching rule (Eq. 40).
    #[arg(long, value_enum)]
    pub switching: Option<SwitchArg>,
    /// Override the MPC's solver (`solver.formulation`: `increments`,
    /// `rates` or `sqp`).
    #[arg(long)]
    pub solver: Option<Formulation>,
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
}

/// `keepsight compare`: the methods the paper compares in an experiment.
#[derive(Debug, Clone, Args)]
pub struct CompareArgs {
    /// Scenario names or paths, comma-separated.
    #[arg(long, value_delimiter = ',', conflicts_with = "all", required_unless_present_any = ["all", "wind_sweep", "team"])]
    pub scenario: Vec<String>,
    /// Every shipped scenario.
    #[arg(long)]
    pub all: bool,
    /// Methods to run, comma-separated [default: those the paper compares].
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<Method>,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory [default: runs/compare].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print a JSON array of the summaries on stdout.
    #[arg(long)]
    pub json: bool,
    /// Override the reading of the switching rule (Eq. 40).
    #[arg(long, value_enum)]
    pub switching: Option<SwitchArg>,
    /// Override the MPC's solver (`solver.formulation`: `increments`,
    /// `rates` or `sqp`).
    #[arg(long)]
    pub solver: Option<Formulation>,
    /// Skip the figures and the time series.
    #[arg(long)]
    pub no_files: bool,
    /// The wind sweep: the paper's scenarios and fast-11 (or `--scenario`),
    /// winds of `--wind-speeds` m/s from `--wind-directions` bearings, calm
    /// and moderate turbulence, `--sweep-seeds` seeds, every method (or
    /// `--methods`); a summary table, `--json` rows, and heat maps in `--out`
    /// [default: runs/wind-sweep].
    #[arg(long)]
    pub wind_sweep: bool,
    /// Wind speeds of the sweep, m/s.
    #[arg(long, value_delimiter = ',', default_values_t = crate::sim::sweep::SPEEDS)]
    pub wind_speeds: Vec<f64>,
    /// Wind directions of the sweep (evenly spaced bearings).
    #[arg(long, default_value_t = 8)]
    pub wind_directions: usize,
    /// Seeds of the sweep: `--seed`, `--seed + 1`, ...
    #[arg(long, default_value_t = 2)]
    pub sweep_seeds: u64,
    /// Cut each scenario of the sweep to at most this many seconds.
    #[arg(long)]
    pub max_duration: Option<f64>,
    /// The air data the simulated vehicles report in the sweep: `none`
    /// (case (c), no GNSS), `ground` (case (b), ground velocity), `autopilot`
    /// (case (a), ground velocity and the autopilot's wind).
    #[arg(long, value_enum, default_value_t = AirDataArg::None)]
    pub air_data: AirDataArg,
    /// Worker threads of the sweep [default: the available cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// Teams: fly teams of these sizes alone and as a team, side by side
    /// (`cli::team`), on `--scenario` [default: paper-4.1, fast-11], in the
    /// `--wind-speeds` (0 calm, others with moderate gusts) from
    /// `--wind-directions` bearings, `--sweep-seeds` seeds.
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["all", "wind_sweep"])]
    pub team: Vec<usize>,
}

/// `keepsight compare --wind-sweep`.
///
/// # Errors
/// A scenario that does not load or cannot take a wind, a bad argument,
/// or a file that cannot be written.
pub fn wind_sweep(args: &CompareArgs) -> Result<Report> {
    use crate::sim::sweep;
    use crate::sim::wind::Turbulence;
    let names = if args.scenario.is_empty() {
        sweep::sweep_scenarios()
    } else {
        args.scenario.clone()
    };
    anyhow::ensure!(!names.is_empty(), "no scenario to sweep");
    check_sweep_args(args)?;
    let scenarios = names
        .iter()
        .map(|n| load(n, args.switching, args.solver))
        .collect::<Result<Vec<_>>>()?;
    let methods = if args.methods.is_empty() {
        Method::ALL.to_vec()
    } else {
        args.methods.clone()
    };
    let seeds: Vec<u64> = (0..args.sweep_seeds).map(|k| args.seed + k).collect();
    let turbulence = [Turbulence::None, Turbulence::Moderate];
    let cells = sweep::cells(
        &scenarios,
        &args.wind_speeds,
        args.wind_directions,
        &turbulence,
        &seeds,
        &methods,
        args.max_duration,
    )?;
    let air = sweep::AirData::from(args.air_data);
    let cells = sweep::with_air_data(cells, air)?;
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = progress_bar(cells.len() as f64);
    let started = std::time::Instant::now();
    let cpu0 = crate::shell::own_cpu_seconds();
    // Rows stream to DIR/rows.jsonl as they finish.
    let base = args.out.clone().unwrap_or_else(|| PathBuf::from("runs/wind-sweep"));
    let stream = if args.no_files {
        None
    } else {
        std::fs::create_dir_all(&base)?;
        Some(std::sync::Mutex::new(std::fs::File::create(base.join("rows.jsonl"))?))
    };
    let rows = sweep::run_cells(&cells, threads, &|row, n| {
        if let (Some(f), Ok(line)) = (&stream, serde_json::to_string(row)) {
            if let Ok(mut f) = f.lock() {
                let _ = writeln!(f, "{line}");
            }
        }
        if let Some(b) = &bar {
            b.set_position(n as u64);
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let mut out = Report::none();
    let wall = started.elapsed().as_secs_f64();
    let cpu = crate::shell::own_cpu_seconds().map(|c| c - cpu0.unwrap_or(0.0));
    anyhow::ensure!(
        rows.len() == cells.len(),
        "{} of {} runs failed",
        cells.len() - rows.len(),
        cells.len()
    );
    if !args.no_files {
        write_sweep_files(&base, &rows, &methods, &turbulence)?;
        if !args.json {
            out = out.and_note(format_args!("wrote {}", base.display()));
        }
    }
    if let Some(note) = goals_note(&rows, air) {
        out = out.and_note(note);
    }
    let cpu_text = cpu.map_or_else(|| "unknown".to_owned(), |c| format!("{c:.0} s"));
    out = out.and_note(format_args!(
        "{} runs on {threads} threads: wall {wall:.0} s, CPU {cpu_text}",
        cells.len()
    ));
    if args.json {
        out = out.and_line(serde_json::to_string(&rows)?);
    } else {
        out = worst_table(out, &rows);
    }
    Ok(out)
}

/// The wind sweep's arguments, each within its stated range.
pub(crate) fn check_sweep_args(args: &CompareArgs) -> Result<()> {
    anyhow::ensure!(
        args.wind_speeds
            .iter()
            .all(|v| v.is_finite() && (0.0..40.0).contains(v)),
        "--wind-speeds must be in [0, 40) m/s"
    );
    anyhow::ensure!(
        (1..=360).contains(&args.wind_directions),
        "--wind-directions must be in [1, 360]"
    );
    anyhow::ensure!(
        (1..=1000).contains(&args.sweep_seeds),
        "--sweep-seeds must be in [1, 1000]"
    );
    if let Some(d) = args.max_duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--max-duration must be a positive number of seconds"
        );
    }
    Ok(())
}

/// The sweep's files beside `rows.jsonl`: every row (`rows.json`) and one
/// heat map per turbulence.
fn write_sweep_files(
    base: &std::path::Path,
    rows: &[crate::sim::sweep::Row],
    methods: &[Method],
    turbulence: &[crate::sim::wind::Turbulence],
) -> Result<()> {
    use crate::sim::sweep;
    std::fs::write(base.join("rows.json"), serde_json::to_string(&rows)?)?;
    for &t in turbulence {
        let mine: Vec<_> = rows.iter().filter(|r| r.turbulence == t).cloned().collect();
        let title = format!(
            "share of time outside R_M after {:.0} s, mean over scenarios and seeds, turbulence {}",
            sweep::SETTLE_S,
            t.as_str()
        );
        sweep::heatmap(
            &base.join(format!("heatmap-{}.png", t.as_str())),
            &mine,
            methods,
            &title,
        )?;
    }
    Ok(())
}

/// The goal line of `proposed+est` on the paper's scenarios, if any row is
/// one of them.
fn goals_note(rows: &[crate::sim::sweep::Row], air: crate::sim::sweep::AirData) -> Option<String> {
    use crate::sim::sweep;
    let goal_scenarios = ["paper-4.1", "paper-4.3", "paper-5.4-circle", "paper-5.4-sharp-turn"];
    let g = sweep::goals(rows, "proposed+est", &["proposed", "pbvs+wind"], &goal_scenarios);
    (g.cells > 0).then(|| {
        format!(
            "goals, proposed+est on paper-4.1, 4.3, 5.4, case ({}): {} cells ({} windy); beyond 1.3 R_M {} ({} of them out of reach from the escort's station), in image < 99 % {}, \
             outside > 2 % after {:.0} s {}, calm cells outside {}; lower share outside than {}; \
             worst max R {:.2} R_M, least in image {:.3}, most outside {:.3}",
            air.case(),
            g.cells,
            g.windy,
            g.beyond_1_3_rm,
            g.beyond_out_of_reach,
            g.in_image_below_99,
            sweep::SETTLE_S,
            g.outside_above_2pct,
            g.calm_outside,
            g.better_than
                .iter()
                .map(|(m, n)| format!("{m} in {n}"))
                .collect::<Vec<_>>()
                .join(", "),
            g.worst.0,
            g.worst.1,
            g.worst.2
        )
    })
}

/// The worst cells, a line each, under a header.
fn worst_table(mut out: Report, rows: &[crate::sim::sweep::Row]) -> Report {
    use crate::sim::sweep;
    out = out.and_line(format_args!(
        "{:<22} {:<13} {:>6} {:<9} {:>9} {:>13} {:>10} {:>6}",
        "scenario", "method", "wind", "gusts", "maxR/R_M", "out>10s max", "in image", "cells"
    ));
    for w in sweep::worst(rows) {
        out = out.and_line(format_args!(
            "{:<22} {:<13} {:>6.0} {:<9} {:>9.2} {:>13.3} {:>10.3} {:>6}",
            w.0,
            w.1,
            w.2,
            w.3.as_str(),
            w.4,
            w.5,
            w.6,
            w.7
        ));
    }
    out
}

pub(crate) fn load(name: &str, switching: Option<SwitchArg>, solver: Option<Formulation>) -> Result<Scenario> {
    let s = Scenario::load(name).with_context(|| format!("loading scenario `{name}`"))?;
    if switching.is_none() && solver.is_none() {
        return Ok(s);
    }
    let mut spec = s.spec().clone();
    if let Some(sw) = switching {
        spec.params.mpc.switching = match sw {
            SwitchArg::Default => SwitchReading::Default,
            SwitchArg::Literal => SwitchReading::Literal,
        };
    }
    if let Some(f) = solver {
        spec.params.solver.formulation = f;
    }
    Ok(Scenario::from_spec(spec)?)
}

fn progress_bar(total_s: f64) -> Option<indicatif::ProgressBar> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new((total_s.max(0.0)) as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} simulated s ({eta})") {
        bar.set_style(style);
    }
    Some(bar)
}

/// `keepsight sim`.
///
/// # Errors
/// A scenario that does not load, or a file that cannot be written.
pub fn sim(args: &SimArgs) -> Result<Report> {
    let scenario = load(&args.scenario, args.switching, args.solver)?;
    let bar = progress_bar(scenario.duration_s());
    let mut done = 0u64;
    let run = run_with_progress(&scenario, args.method, args.seed, &mut |t| {
        if let Some(b) = &bar {
            let now = t as u64;
            b.inc(now.saturating_sub(done));
            done = done.max(now);
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let summary = summarize(&run);
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("runs").join(scenario.name()).join(args.method.as_str()));
    write_run(&dir, &run, &summary, !args.no_figures)?;
    if args.json {
        Report::json(&summary)
    } else {
        Ok(Report::none()
            .and_text(table(&[summary]))
            .and_note(format_args!("wrote {}", dir.display())))
    }
}

/// `keepsight compare`.
///
/// # Errors
/// A scenario that does not load, a run that panicked, or a file that
/// cannot be written.
pub fn compare(args: &CompareArgs) -> Result<Report> {
    if args.wind_sweep {
        return wind_sweep(args);
    }
    let names: Vec<String> = if args.all {
        shipped_names()
    } else {
        args.scenario.clone()
    };
    anyhow::ensure!(!names.is_empty(), "no scenario to compare");
    let mut jobs = Vec::new();
    for n in &names {
        let s = load(n, args.switching, args.solver)?;
        let methods = if args.methods.is_empty() {
            paper_methods(s.name())
        } else {
            args.methods.clone()
        };
        jobs.push((s, methods));
    }
    let total: f64 = jobs.iter().map(|(s, m)| s.duration_s() * m.len() as f64).sum();
    let bar = progress_bar(total);
    let acc = std::sync::Mutex::new(0.0f64);
    let runs = run_many(&jobs, args.seed, &|dt| {
        if let Some(b) = &bar {
            if let Ok(mut a) = acc.lock() {
                *a += dt;
                let want = *a as u64;
                if want > b.position() {
                    b.set_position(want);
                }
            }
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let expected: usize = jobs.iter().map(|(_, m)| m.len()).sum();
    anyhow::ensure!(
        runs.len() == expected,
        "{} of {expected} runs failed",
        expected - runs.len()
    );
    let summaries: Vec<Summary> = runs.iter().map(|(_, r)| summarize(r)).collect();
    let mut out = Report::none();
    if !args.no_files {
        let base = args.out.clone().unwrap_or_else(|| PathBuf::from("runs/compare"));
        for (i, (scenario, _)) in jobs.iter().enumerate() {
            let dir = base.join(scenario.name());
            let mine: Vec<&Run> = runs.iter().filter(|(j, _)| *j == i).map(|(_, r)| r).collect();
            for r in &mine {
                write_run(&dir.join(r.method.as_str()), r, &summarize(r), false)?;
            }
            std::fs::create_dir_all(&dir)?;
            let sums: Vec<&Summary> = summaries.iter().filter(|s| s.scenario == scenario.name()).collect();
            std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&sums)?)?;
            plot::figures(&dir, &mine)?;
        }
        if !args.json {
            out = out.and_note(format_args!("wrote {}", base.display()));
        }
    }
    if args.json {
        Ok(out.and_line(serde_json::to_string(&summaries)?))
    } else {
        Ok(out.and_text(table(&summaries)))
    }
}
