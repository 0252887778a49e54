//! The command line: one subcommand per job. Each subcommand's work lives in
//! the library module that owns it; this file only parses and dispatches.

use anyhow::Result;
use clap::{Parser, Subcommand};

/// keepsight: keep a moving ground target in sight of fixed-wing UAVs.
#[derive(Debug, Parser)]
#[command(name = "keepsight", version, about)]
pub struct Cli {
    /// Log format on stderr: `text` or `json` (one object per line); default
    /// from `KEEPSIGHT_LOG_FORMAT`, else text.
    #[arg(long, global = true, value_enum)]
    pub log_format: Option<crate::bus::commands::LogFormat>,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the default controller parameters as TOML.
    Params,
    /// Run one closed-loop simulation: CSV time series, summary.json, figures.
    Sim(crate::sim::cli::SimArgs),
    /// Run the methods the paper compares on a scenario (or all of them).
    Compare(crate::sim::cli::CompareArgs),
    /// Serve a recorded session on the dashboard, with play, pause and seek.
    Replay(crate::dashboard::replay::ReplayArgs),
    /// Export a recording for other tools: `--mcap OUT.mcap` (Foxglove, ...).
    Export(crate::export::ExportArgs),
    /// Run the ground station on Zenoh: one controller per discovered vehicle.
    Serve(crate::bus::commands::ServeArgs),
    /// Fly one simulated vehicle over Zenoh.
    Vehicle(crate::bus::commands::VehicleArgs),
    /// The onboard bridge: a MAVLink autopilot and a detector to the station.
    Onboard(crate::onboard::OnboardArgs),
    /// One process: the station, N simulated vehicles and the dashboard.
    Demo(crate::bus::demo::DemoArgs),
    /// A Zenoh router (as zenohd), e.g. with `deploy/secure/router.json5`.
    Router(crate::bus::router::RouterArgs),
    /// Benchmarks.
    Bench {
        /// Which benchmark.
        #[command(subcommand)]
        which: crate::bench::BenchCommand,
    },
}

/// Parse `std::env::args` and run the chosen subcommand.
///
/// # Errors
/// Whatever the subcommand reports; the binary prints it with `{:#}`.
pub fn run() -> Result<()> {
    let cli = Cli::parse();
    if let Some(format) = cli.log_format {
        crate::bus::commands::set_log_format(format);
    }
    match cli.command {
        Command::Params => {
            println!("{}", toml::to_string_pretty(&crate::config::Params::default())?);
            Ok(())
        }
        Command::Sim(args) => crate::sim::cli::sim(&args),
        Command::Compare(args) => crate::sim::cli::compare(&args),
        Command::Replay(args) => crate::dashboard::replay::run(&args),
        Command::Export(args) => crate::export::run(&args),
        Command::Serve(args) => crate::bus::commands::serve(args),
        Command::Vehicle(args) => crate::bus::commands::vehicle(args),
        Command::Demo(args) => crate::bus::commands::demo(args),
        Command::Router(args) => crate::bus::router::run(args),
        Command::Onboard(args) => crate::onboard::command(&args),
        Command::Bench { which } => crate::bench::run(which),
    }
}
