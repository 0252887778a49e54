//! `keepsight sim` and `keepsight compare`: argument structs and the work
//! behind them (runs, CSV time series, `summary.json`, figures, the
//! side-by-side table).
//!
//! This is the simulator's edge to the terminal and the file system; it
//! uses anyhow for errors, as the binary does, and no network. A progress
//! bar appears only when stderr is a terminal.

use crate::config::SwitchReading;
use crate::controller::Method;
use crate::sim::metrics::{Summary, summarize};
use crate::sim::plot;
use crate::sim::runner::{Run, run_with_progress};
use crate::sim::scenario::{Scenario, shipped_names};
use anyhow::{Context, Result};
use clap::Args;
use std::fmt::Write as _;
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
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
}

/// `keepsight compare`: the methods the paper compares in an experiment.
#[derive(Debug, Clone, Args)]
pub struct CompareArgs {
    /// Scenario name or path.
    #[arg(long, conflicts_with = "all", required_unless_present_any = ["all", "wind_sweep"])]
    pub scenario: Option<String>,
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
    /// Worker threads of the sweep [default: the available cores].
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The shipped scenarios of the wind sweep: the paper's and `fast-11`.
/// The goal scenarios (4.1, 4.3, 5.4) come first, then 4.2 and fast-11.
pub fn sweep_scenarios() -> Vec<String> {
    let mut names: Vec<String> = shipped_names()
        .into_iter()
        .filter(|n| n.starts_with("paper-") || n == "fast-11")
        .collect();
    names.sort_by_key(|n| (n == "paper-4.2" || n == "fast-11", n.clone()));
    names
}

/// `keepsight compare --wind-sweep`.
///
/// # Errors
/// A scenario that does not load or cannot take a wind, a bad argument,
/// or a file that cannot be written.
pub fn wind_sweep(args: &CompareArgs) -> Result<()> {
    use crate::sim::sweep;
    use crate::sim::wind::Turbulence;
    let names = match &args.scenario {
        Some(n) => vec![n.clone()],
        None => sweep_scenarios(),
    };
    anyhow::ensure!(!names.is_empty(), "no scenario to sweep");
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
    let scenarios = names
        .iter()
        .map(|n| load(n, args.switching))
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
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = progress_bar(cells.len() as f64);
    let started = std::time::Instant::now();
    let cpu0 = cpu_seconds();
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
    let wall = started.elapsed().as_secs_f64();
    let cpu = cpu_seconds().map(|c| c - cpu0.unwrap_or(0.0));
    anyhow::ensure!(
        rows.len() == cells.len(),
        "{} of {} runs failed",
        cells.len() - rows.len(),
        cells.len()
    );
    if !args.no_files {
        std::fs::write(base.join("rows.json"), serde_json::to_string(&rows)?)?;
        for t in turbulence {
            let mine: Vec<_> = rows.iter().filter(|r| r.turbulence == t).cloned().collect();
            let title = format!(
                "share of time outside R_M after {:.0} s, mean over scenarios and seeds, turbulence {}",
                sweep::SETTLE_S,
                t.as_str()
            );
            sweep::heatmap(
                &base.join(format!("heatmap-{}.png", t.as_str())),
                &mine,
                &methods,
                &title,
            )?;
        }
        if !args.json {
            eprintln!("wrote {}", base.display());
        }
    }
    let goal_scenarios = ["paper-4.1", "paper-4.3", "paper-5.4-circle", "paper-5.4-sharp-turn"];
    let g = sweep::goals(&rows, "proposed+est", &["proposed", "pbvs+wind"], &goal_scenarios);
    if g.cells > 0 {
        eprintln!(
            "goals, proposed+est on paper-4.1, 4.3, 5.4: {} cells ({} windy); beyond 1.3 R_M {}, in image < 99 % {}, \
             outside > 2 % after {:.0} s {}, calm cells outside {}; lower share outside than {}; \
             worst max R {:.2} R_M, least in image {:.3}, most outside {:.3}",
            g.cells,
            g.windy,
            g.beyond_1_3_rm,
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
        );
    }
    let cpu_text = cpu.map_or_else(|| "unknown".to_owned(), |c| format!("{c:.0} s"));
    eprintln!(
        "{} runs on {threads} threads: wall {wall:.0} s, CPU {cpu_text}",
        cells.len()
    );
    let mut stdout = std::io::stdout().lock();
    if args.json {
        writeln!(stdout, "{}", serde_json::to_string(&rows)?)?;
    } else {
        writeln!(
            stdout,
            "{:<22} {:<13} {:>6} {:<9} {:>9} {:>13} {:>10} {:>6}",
            "scenario", "method", "wind", "gusts", "maxR/R_M", "out>10s max", "in image", "cells"
        )?;
        for w in sweep::worst(&rows) {
            writeln!(
                stdout,
                "{:<22} {:<13} {:>6.0} {:<9} {:>9.2} {:>13.3} {:>10.3} {:>6}",
                w.0,
                w.1,
                w.2,
                w.3.as_str(),
                w.4,
                w.5,
                w.6,
                w.7
            )?;
        }
    }
    Ok(())
}

/// This process's CPU time (user + system), seconds, from
/// `/proc/self/stat` (Linux); `None` elsewhere.
fn cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The fields after the command name, which is in parentheses.
    let rest = text.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on every Linux platform Rust supports.
    Some(ticks / 100.0)
}

/// The methods the paper compares in the experiment a scenario reproduces:
/// 4.1 proposed vs LSM, 4.2 proposed vs `P_1,soft`, 4.3 proposed vs LSM vs
/// PBVS, 5.4 the proposed method alone; any other scenario runs all four.
pub fn paper_methods(scenario: &str) -> Vec<Method> {
    if scenario.starts_with("paper-4.1") {
        vec![Method::Proposed, Method::Lsm]
    } else if scenario.starts_with("paper-4.2") {
        vec![Method::Proposed, Method::P1soft]
    } else if scenario.starts_with("paper-4.3") {
        vec![Method::Proposed, Method::Lsm, Method::Pbvs]
    } else if scenario.starts_with("paper-5.4") {
        vec![Method::Proposed]
    } else {
        Method::ALL.to_vec()
    }
}

fn load(name: &str, switching: Option<SwitchArg>) -> Result<Scenario> {
    let s = Scenario::load(name).with_context(|| format!("loading scenario `{name}`"))?;
    let Some(sw) = switching else {
        return Ok(s);
    };
    let mut spec = s.spec().clone();
    spec.params.mpc.switching = match sw {
        SwitchArg::Default => SwitchReading::Default,
        SwitchArg::Literal => SwitchReading::Literal,
    };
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
pub fn sim(args: &SimArgs) -> Result<()> {
    let scenario = load(&args.scenario, args.switching)?;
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
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print!("{}", table(&[summary]));
        eprintln!("wrote {}", dir.display());
    }
    Ok(())
}

/// Write `timeseries.csv`, `summary.json` and (if `figures`) the figures of
/// one run into `dir`.
///
/// # Errors
/// The file that could not be written.
pub fn write_run(dir: &Path, run: &Run, summary: &Summary, figures: bool) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let csv = dir.join("timeseries.csv");
    std::fs::write(&csv, timeseries_csv(run)).with_context(|| format!("writing {}", csv.display()))?;
    let js = dir.join("summary.json");
    std::fs::write(&js, serde_json::to_string_pretty(summary)?).with_context(|| format!("writing {}", js.display()))?;
    if figures {
        plot::figures(dir, &[run])?;
    }
    Ok(())
}

/// The CSV header of [`timeseries_csv`].
pub const CSV_HEADER: &str = "t,uav_x,uav_y,uav_yaw,uav_roll,target_x,target_y,u1,v1,u2,v2,u3,v3,range_m,range_est_m,\
g1,n1,mode,yaw_rate_cmd,pan_rate_cmd,tilt_rate_cmd,pan,tilt,solve_us,solve_status,iterations,in_image,u2_true,v2_true";

/// A number written with `D` decimals (the CSV's fixed precision per column).
#[derive(Debug, Clone, Copy)]
struct Fixed<const D: usize>(f64);

impl<const D: usize> serde::Serialize for Fixed<D> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:.*}", D, self.0))
    }
}

/// One row of `timeseries.csv`: its field names are the header, in order,
/// so the header cannot drift from the columns. `None` is an empty cell.
#[derive(Debug, serde::Serialize)]
struct CsvRow<'a> {
    t: Fixed<4>,
    uav_x: Fixed<3>,
    uav_y: Fixed<3>,
    uav_yaw: Fixed<5>,
    uav_roll: Fixed<5>,
    target_x: Fixed<3>,
    target_y: Fixed<3>,
    u1: Option<Fixed<6>>,
    v1: Option<Fixed<6>>,
    u2: Option<Fixed<6>>,
    v2: Option<Fixed<6>>,
    u3: Option<Fixed<6>>,
    v3: Option<Fixed<6>>,
    range_m: Fixed<3>,
    range_est_m: Option<Fixed<6>>,
    g1: Option<Fixed<6>>,
    n1: Option<u32>,
    mode: &'a str,
    yaw_rate_cmd: Option<Fixed<6>>,
    pan_rate_cmd: Option<Fixed<6>>,
    tilt_rate_cmd: Option<Fixed<6>>,
    pan: Fixed<5>,
    tilt: Fixed<5>,
    solve_us: Option<Fixed<6>>,
    solve_status: &'a str,
    iterations: Option<usize>,
    in_image: u8,
    u2_true: Option<Fixed<6>>,
    v2_true: Option<Fixed<6>>,
}

/// The run's time series as CSV (through the `csv` crate, one `CsvRow`
/// per frame): times in seconds, positions in metres ENU, angles in
/// radians, pixels from the image centre, rates in rad/s. `range_m` is the
/// true horizontal range, `range_est_m` and `g1` the controller's
/// (Eqs. 16, 20); empty cells where undefined.
pub fn timeseries_csv(run: &Run) -> String {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::with_capacity(run.records.len() * 200 + 300));
    let opt = |x: Option<f64>| x.map(Fixed::<6>);
    for r in &run.records {
        let st = r.step.as_ref();
        let per = st.and_then(|x| x.perception);
        let tr = &r.truth;
        let row = CsvRow {
            t: Fixed(r.t),
            uav_x: Fixed(tr.uav_xy[0]),
            uav_y: Fixed(tr.uav_xy[1]),
            uav_yaw: Fixed(tr.yaw),
            uav_roll: Fixed(tr.roll),
            target_x: Fixed(tr.target_xy[0]),
            target_y: Fixed(tr.target_xy[1]),
            u1: opt(r.pixel.map(|p| p.u)),
            v1: opt(r.pixel.map(|p| p.v)),
            u2: opt(st.and_then(|x| x.ideal_pixel).map(|p| p.u)),
            v2: opt(st.and_then(|x| x.ideal_pixel).map(|p| p.v)),
            u3: opt(per.map(|p| p.horizontal.u)),
            v3: opt(per.map(|p| p.horizontal.v)),
            range_m: Fixed(tr.range_m),
            range_est_m: opt(per.map(|p| p.range)),
            g1: opt(per.map(|p| p.g1)),
            n1: st.and_then(|x| x.n1),
            mode: st.map_or("rejected", |x| x.mode.as_str()),
            yaw_rate_cmd: opt(st.map(|x| x.command.yaw_rate)),
            pan_rate_cmd: opt(st.map(|x| x.command.pan_rate)),
            tilt_rate_cmd: opt(st.map(|x| x.command.tilt_rate)),
            pan: Fixed(tr.gimbal.pan),
            tilt: Fixed(tr.gimbal.tilt),
            solve_us: opt(st.map(|x| x.solve.time_us)),
            solve_status: st.map_or("", |x| x.solve.outcome.as_str()),
            iterations: st.map(|x| x.solve.iterations),
            in_image: u8::from(r.in_image),
            u2_true: opt(r.truth_ideal_pixel.map(|p| p.u)),
            v2_true: opt(r.truth_ideal_pixel.map(|p| p.v)),
        };
        if let Err(e) = w.serialize(&row) {
            tracing::warn!("timeseries.csv row at t = {} could not be written: {e}", r.t);
        }
    }
    if run.records.is_empty() {
        // The csv crate writes the header with the first row.
        let mut s = CSV_HEADER.to_owned();
        s.push('\n');
        return s;
    }
    match w.into_inner() {
        Ok(bytes) => String::from_utf8(bytes).unwrap_or_default(),
        Err(e) => {
            tracing::warn!("timeseries.csv could not be flushed: {e}");
            String::new()
        }
    }
}

/// A side-by-side table of summaries, one column per run.
pub fn table(summaries: &[Summary]) -> String {
    let mut out = String::new();
    let mut by_scenario: Vec<(&str, Vec<&Summary>)> = Vec::new();
    for s in summaries {
        match by_scenario.iter_mut().find(|(n, _)| *n == s.scenario) {
            Some((_, v)) => v.push(s),
            None => by_scenario.push((&s.scenario, vec![s])),
        }
    }
    type Row = (&'static str, fn(&Summary) -> String);
    let rows: [Row; 14] = [
        ("max R [m]", |s| format!("{:.1}", s.max_range_m)),
        ("R_M [m]", |s| format!("{:.0}", s.range_limit_m)),
        ("RMSE s2 truth [px]", |s| format!("{:.1}", s.rmse_s2_px)),
        ("RMSE s2 measured [px]", |s| format!("{:.1}", s.rmse_s2_measured_px)),
        ("frac outside", |s| format!("{:.3}", s.frac_outside)),
        ("excursions", |s| s.excursions.to_string()),
        ("longest exc. [s]", |s| format!("{:.2}", s.longest_excursion_s)),
        ("mean exc. [s]", |s| format!("{:.2}", s.mean_excursion_s)),
        ("frac in image", |s| format!("{:.3}", s.frac_target_in_image)),
        ("solve p50 [us]", |s| format!("{:.0}", s.solve_us_p50)),
        ("solve p99 [us]", |s| format!("{:.0}", s.solve_us_p99)),
        ("solve max [us]", |s| format!("{:.0}", s.solve_us_max)),
        ("fallbacks", |s| s.fallbacks.to_string()),
        ("est. vel. err [m/s]", |s| {
            s.velocity_rms_error_settled_mps
                .map_or_else(|| "-".to_owned(), |v| format!("{v:.2}"))
        }),
    ];
    for (name, runs) in by_scenario {
        let _ = writeln!(
            out,
            "{name} ({:.0} s)",
            runs.first().map(|s| s.duration_s).unwrap_or(0.0)
        );
        let _ = write!(out, "  {:<24}", "");
        for s in &runs {
            let _ = write!(out, "{:>12}", s.method);
        }
        out.push('\n');
        for (label, f) in rows {
            let _ = write!(out, "  {label:<24}");
            for s in &runs {
                let _ = write!(out, "{:>12}", f(s));
            }
            out.push('\n');
        }
        out.push('\n');
    }
    out
}

/// Run every `(scenario, method)` pair, the methods of a scenario in
/// parallel threads, scenarios one after another. `progress` receives
/// simulated seconds as they pass (from any thread).
pub fn run_many(jobs: &[(Scenario, Vec<Method>)], seed: u64, progress: &(dyn Fn(f64) + Sync)) -> Vec<(usize, Run)> {
    let mut out = Vec::new();
    for (i, (scenario, methods)) in jobs.iter().enumerate() {
        let runs: Vec<Run> = std::thread::scope(|scope| {
            let handles: Vec<_> = methods
                .iter()
                .map(|m| {
                    scope.spawn(move || {
                        let mut last = 0.0;
                        run_with_progress(scenario, *m, seed, &mut |t| {
                            progress(t - last);
                            last = t;
                        })
                    })
                })
                .collect();
            handles.into_iter().filter_map(|h| h.join().ok()).collect()
        });
        out.extend(runs.into_iter().map(|r| (i, r)));
    }
    out
}

/// `keepsight compare`.
///
/// # Errors
/// A scenario that does not load, a run that panicked, or a file that
/// cannot be written.
pub fn compare(args: &CompareArgs) -> Result<()> {
    if args.wind_sweep {
        return wind_sweep(args);
    }
    let names: Vec<String> = if args.all {
        shipped_names()
    } else {
        args.scenario.iter().cloned().collect()
    };
    anyhow::ensure!(!names.is_empty(), "no scenario to compare");
    let mut jobs = Vec::new();
    for n in &names {
        let s = load(n, args.switching)?;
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
            eprintln!("wrote {}", base.display());
        }
    }
    let mut stdout = std::io::stdout().lock();
    if args.json {
        writeln!(stdout, "{}", serde_json::to_string(&summaries)?)?;
    } else {
        write!(stdout, "{}", table(&summaries))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The header the csv crate writes from [`CsvRow`]'s fields is
    /// [`CSV_HEADER`], and a row has as many cells as the header.
    #[test]
    fn the_csv_header_is_the_row_type() {
        let row = CsvRow {
            t: Fixed(1.0),
            uav_x: Fixed(0.0),
            uav_y: Fixed(0.0),
            uav_yaw: Fixed(0.0),
            uav_roll: Fixed(0.0),
            target_x: Fixed(0.0),
            target_y: Fixed(0.0),
            u1: None,
            v1: None,
            u2: None,
            v2: None,
            u3: None,
            v3: None,
            range_m: Fixed(100.0),
            range_est_m: None,
            g1: None,
            n1: Some(2),
            mode: "J1",
            yaw_rate_cmd: Some(Fixed(0.1)),
            pan_rate_cmd: None,
            tilt_rate_cmd: None,
            pan: Fixed(0.0),
            tilt: Fixed(0.0),
            solve_us: None,
            solve_status: "converged",
            iterations: Some(7),
            in_image: 1,
            u2_true: None,
            v2_true: None,
        };
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&row).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next().unwrap(), CSV_HEADER);
        let cells: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(cells.len(), CSV_HEADER.split(',').count());
        assert_eq!(
            (cells[0], cells[13], cells[16], cells[18]),
            ("1.0000", "100.000", "2", "0.100000")
        );
    }
}
