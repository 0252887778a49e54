//! The command line: one subcommand per job. This module parses and
//! dispatches; each subcommand's work lives in the library module that owns
//! it, and [`crate::shell`] runs it (runtime, logging, signals, printing).
//!
//! - [`sim`]: `keepsight sim` and `keepsight compare` (the simulator's
//!   terminal side: arguments, progress bar, reports);
//! - [`team`]: `keepsight compare --team`, the same UAVs alone and as a
//!   team;
//! - [`serve`]: `keepsight serve` and `keepsight vehicle` (the station and
//!   one simulated vehicle over Zenoh);
//! - [`demo`]: `keepsight demo`, the station, N simulated vehicles and the
//!   dashboard in one process;
//! - [`router`]: `keepsight router`, a Zenoh router.

pub mod demo;
pub mod router;
pub mod serve;
pub mod sim;
pub mod team;

use crate::bench::BenchCommand;
use crate::shell::{self, Report};
use anyhow::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// keepsight: keep a moving ground target in sight of fixed-wing UAVs.
#[derive(Debug, Parser)]
#[command(name = "keepsight", version, about)]
pub struct Cli {
    /// Log format on stderr: `text` or `json` (one object per line); default
    /// from `KEEPSIGHT_LOG_FORMAT`, else text.
    #[arg(long, global = true, value_enum)]
    pub log_format: Option<shell::LogFormat>,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the default controller parameters as TOML, or check a file
    /// against what its airframe can fly (`--check FILE`).
    Params(ParamsArgs),
    /// Run one closed-loop simulation: CSV time series, summary.json, figures.
    Sim(sim::SimArgs),
    /// Run the methods the paper compares on a scenario (or all of them).
    Compare(sim::CompareArgs),
    /// Serve a recorded session on the dashboard, with play, pause and seek.
    Replay(crate::dashboard::replay::ReplayArgs),
    /// Export a recording for other tools: `--mcap OUT.mcap` (Foxglove, ...).
    Export(crate::export::ExportArgs),
    /// Run the ground station on Zenoh: one controller per discovered vehicle.
    Serve(crate::cli::serve::ServeArgs),
    /// Fly one simulated vehicle over Zenoh.
    Vehicle(crate::cli::serve::VehicleArgs),
    /// The onboard bridge: a MAVLink autopilot and a detector to the station.
    Onboard(crate::onboard::OnboardArgs),
    /// One process: the station, N simulated vehicles and the dashboard.
    Demo(crate::cli::demo::DemoArgs),
    /// A Zenoh router (as zenohd), e.g. with `deploy/secure/router.json5`.
    Router(crate::cli::router::RouterArgs),
    /// Benchmarks.
    Bench {
        /// Which benchmark.
        #[command(subcommand)]
        which: BenchCommand,
    },
}

/// The binary's whole life: parse `std::env::args`, set up logging, run the
/// chosen subcommand, print its report (or `error: ...`) and choose the exit
/// code.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(format) = cli.log_format {
        shell::set_log_format(format);
    }
    shell::init_tracing();
    shell::finish(run(cli.command))
}

/// `keepsight params`: the defaults as TOML, or `--check FILE`.
#[derive(Debug, clap::Args)]
pub struct ParamsArgs {
    /// Check this parameter file against its airframe: the fastest target
    /// each orbit holds, in still air and in `--wind`, and the settings that
    /// cannot work (`controller::feasible`). Exits non-zero on an error.
    #[arg(long, value_name = "FILE")]
    pub check: Option<std::path::PathBuf>,
    /// The wind speed (m/s, any direction) of the check's windy column.
    #[arg(long, default_value_t = 5.0, value_parser = wind_speed)]
    pub wind: f64,
    /// Print the check as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// A wind speed for `--wind`: finite, in [0, 100) m/s.
fn wind_speed(text: &str) -> Result<f64, String> {
    let v: f64 = text.parse().map_err(|e| format!("`{text}` is not a number: {e}"))?;
    if v.is_finite() && (0.0..100.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} m/s is outside [0, 100) m/s"))
    }
}

/// Run `keepsight params`.
fn params(args: &ParamsArgs) -> Result<Report> {
    let Some(path) = &args.check else {
        return Ok(Report::line(toml::to_string_pretty(&crate::config::Params::default())?));
    };
    let params = crate::config::Params::from_file(path)?;
    let f = crate::controller::feasible::check(&params, args.wind);
    let text = if args.json {
        serde_json::to_string(&f)?
    } else {
        crate::controller::feasible::render(&f)
    };
    if f.has_errors() {
        anyhow::bail!("{}: this airframe cannot fly these settings\n{text}", path.display());
    }
    Ok(Report::line(text.trim_end()))
}

/// Run one subcommand: the network ones on the shell's runtime with its
/// shutdown, the computing ones on this thread.
///
/// # Errors
/// Whatever the subcommand reports.
pub fn run(command: Command) -> Result<Report> {
    match command {
        Command::Params(args) => params(&args),
        Command::Sim(args) => sim::sim(&args),
        Command::Compare(args) if !args.team.is_empty() => team::compare_teams(&args),
        Command::Compare(args) => sim::compare(&args),
        Command::Export(args) => crate::export::run(&args),
        Command::Bench {
            which: BenchCommand::Solver(args),
        } => crate::bench::solver::run(&args),
        Command::Bench {
            which: BenchCommand::Fleet(args),
        } => shell::block_on(|stop| crate::bench::fleet_command(args, stop)),
        Command::Bench {
            which: BenchCommand::Vehicles(args),
        } => shell::block_on(|stop| crate::bench::vehicles::command(args, stop)),
        Command::Replay(args) => shell::block_on(|stop| crate::dashboard::replay::run(args, stop)),
        Command::Serve(args) => shell::block_on(|stop| serve::serve(args, stop)),
        Command::Vehicle(args) => shell::block_on(|stop| serve::vehicle(args, stop)),
        Command::Demo(args) => shell::block_on(|stop| serve::demo(args, stop)),
        Command::Router(args) => shell::block_on(|stop| router::run(args, stop)),
        Command::Onboard(args) => shell::block_on(|stop| crate::onboard::command(args, stop)),
    }
}
