//! `keepsight compare --team N[,M...]`: the same `N` UAVs alone and as a
//! team (`sim::team`), side by side, on each scenario and wind cell, on
//! threads; a table, `--json` rows, and `team.json` in `--out`. The work is
//! the simulator's; this file owns the arguments' reading and the report.

use crate::cli::sim::{CompareArgs, check_sweep_args, load};
use crate::shell::Report;
use crate::sim::scenario::Scenario;
use crate::sim::team::{self, TeamSpec, TeamSummary};
use crate::sim::wind::Turbulence;
use anyhow::Result;
use std::path::PathBuf;

/// One run to make: a scenario with its wind, the wind's name, a team size,
/// the arm and the seed.
struct Job {
    scenario: Scenario,
    wind: String,
    members: usize,
    cooperate: bool,
    seed: u64,
}

/// The wind cells of the team table: calm for a speed of 0, moderate gusts
/// for every other speed, from `directions` bearings.
fn cells(args: &CompareArgs, scenarios: &[Scenario], seeds: &[u64]) -> Result<Vec<(Scenario, String, u64)>> {
    use crate::sim::sweep;
    let mut out = Vec::new();
    for &speed in &args.wind_speeds {
        let turbulence = if speed == 0.0 {
            Turbulence::None
        } else {
            Turbulence::Moderate
        };
        let method = [crate::controller::Method::ProposedEst];
        let made = sweep::cells(
            scenarios,
            &[speed],
            args.wind_directions,
            &[turbulence],
            seeds,
            &method,
            args.max_duration,
        )?;
        for c in made {
            let name = if speed == 0.0 {
                "calm".to_owned()
            } else {
                format!(
                    "{speed:.0} m/s from {:.0} deg, {}",
                    c.wind.from_deg,
                    turbulence.as_str()
                )
            };
            out.push((c.scenario, name, c.seed));
        }
    }
    Ok(out)
}

/// `keepsight compare --team`.
///
/// # Errors
/// A scenario that does not load, a team size out of range, a bad wind
/// argument, a run that fails, or a file that cannot be written.
pub fn compare_teams(args: &CompareArgs) -> Result<Report> {
    anyhow::ensure!(
        args.team.iter().all(|n| (1..=team::MAX_MEMBERS).contains(n)),
        "--team sizes must be in [1, {}]",
        team::MAX_MEMBERS
    );
    check_sweep_args(args)?;
    let names = if args.scenario.is_empty() {
        vec!["paper-4.1".to_owned(), "fast-11".to_owned()]
    } else {
        args.scenario.clone()
    };
    let scenarios = names
        .iter()
        .map(|n| load(n, args.switching, args.solver))
        .collect::<Result<Vec<_>>>()?;
    let seeds: Vec<u64> = (0..args.sweep_seeds).map(|k| args.seed + k).collect();
    let mut jobs = Vec::new();
    for (scenario, wind, seed) in cells(args, &scenarios, &seeds)? {
        for &members in &args.team {
            for cooperate in [false, true] {
                jobs.push(Job {
                    scenario: scenario.clone(),
                    wind: wind.clone(),
                    members,
                    cooperate,
                    seed,
                });
            }
        }
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let rows = run_jobs(&jobs, threads)?;
    let mut out = Report::none();
    if !args.no_files {
        let base = args.out.clone().unwrap_or_else(|| PathBuf::from("runs/team"));
        std::fs::create_dir_all(&base)?;
        std::fs::write(base.join("team.json"), serde_json::to_string_pretty(&rows)?)?;
        if !args.json {
            out = out.and_note(format_args!("wrote {}", base.join("team.json").display()));
        }
    }
    if args.json {
        return Ok(out.and_line(serde_json::to_string(&rows)?));
    }
    Ok(table(out, &rows))
}

/// One row of the report: the wind cell's name and the run's figures.
#[derive(Debug, Clone, serde::Serialize)]
struct Row {
    wind: String,
    #[serde(flatten)]
    summary: TeamSummary,
}

/// Run `jobs` on `threads` threads, in the jobs' order.
fn run_jobs(jobs: &[Job], threads: usize) -> Result<Vec<Row>> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..threads.min(jobs.len()) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let spec = TeamSpec::new(job.members, job.cooperate);
                    let row = team::run(&job.scenario, &spec, job.seed).map(|r| Row {
                        wind: job.wind.clone(),
                        summary: team::summarize(&r),
                    });
                    if let Ok(mut d) = done.lock() {
                        d.push((i, row));
                    }
                }
            });
        }
    });
    let mut done = done.into_inner().map_err(|_| anyhow::anyhow!("a team run panicked"))?;
    done.sort_by_key(|(i, _)| *i);
    anyhow::ensure!(
        done.len() == jobs.len(),
        "{} of {} team runs failed",
        jobs.len() - done.len(),
        jobs.len()
    );
    done.into_iter().map(|(_, r)| Ok(r?)).collect()
}

/// The side-by-side table: one line per scenario, wind, size and arm.
fn table(mut out: Report, rows: &[Row]) -> Report {
    out = out.and_line(format_args!(
        "{:<11} {:<28} {:>2} {:<5} {:>8} {:>8} {:>7} {:>13} {:>13} {:>8} {:>7}",
        "scenario", "wind", "N", "arm", "in img", "in R_M", "phase", "pos m f/1", "vel m/s f/1", "out max", "max|u|"
    ));
    for r in rows {
        let s = &r.summary;
        let pair = |f: Option<f64>, o: Option<f64>| {
            let show = |x: Option<f64>| x.map_or_else(|| "-".to_owned(), |x| format!("{x:.2}"));
            format!("{}/{}", show(f), show(o))
        };
        let worst = s.outside_share.iter().cloned().fold(0.0, f64::max);
        out = out.and_line(format_args!(
            "{:<11} {:<28} {:>2} {:<5} {:>8.4} {:>8.4} {:>6.1}° {:>13} {:>13} {:>8.3} {:>7.3}",
            s.scenario,
            r.wind,
            s.members,
            if s.team { "team" } else { "alone" },
            s.in_image_any,
            s.within_rm_any,
            s.lap_rms_deg.unwrap_or(f64::NAN),
            pair(s.fused_relative_rms_m, s.single_position_rms_m),
            pair(s.fused_velocity_rms_mps, s.single_velocity_rms_mps),
            worst,
            s.max_yaw_rate
        ));
    }
    out
}
