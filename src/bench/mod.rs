//! Benchmarks run from the command line (`keepsight bench ...`): measured
//! figures of the controller and the station, side by side with reference
//! solvers.
//!
//! - [`fleet`]: `keepsight bench fleet`, N simulated vehicles against one
//!   station over Zenoh on loopback: latency, share answered, and with
//!   `--soak` the memory and the account of every unanswered frame.
//! - [`stations`]: `keepsight bench fleet --stations K`, K station
//!   processes and the vehicles in another: station CPU per frame, command
//!   age, takeover times and moves when a station is killed.
//! - [`vehicles`]: the hidden `keepsight bench vehicles`, the cheap
//!   vehicles process that `--stations` runs.
//! - [`solver`]: `keepsight bench solver`, the MPC's per-solve time,
//!   iterations and cost on problems sampled from the paper's closed loops,
//!   against NLopt SLSQP.
//!
//! This module owns the benchmark commands only. It drives the pure core
//! (controller, simulator) and the station through their public APIs and
//! never changes what the controller computes; `solver` opens no network
//! connection.

pub mod fleet;
pub mod solver;
pub mod stations;
pub mod vehicles;

use clap::Subcommand;

/// `keepsight bench fleet`: the in-process benchmark, or with `--stations
/// K` the several-process one.
///
/// # Errors
/// A station, the router or a vehicle failing to start.
pub async fn fleet_command(
    args: fleet::FleetArgs,
    shutdown: crate::shutdown::Shutdown,
) -> anyhow::Result<crate::shell::Report> {
    match args.stations {
        Some(k) => stations::command(args, k, shutdown).await,
        None => fleet::command(args).await,
    }
}

/// The build profile a benchmark runs in (its figures depend on it).
pub fn profile() -> &'static str {
    if cfg!(debug_assertions) { "dev" } else { "release" }
}

/// `part / whole`, 0 when `whole` is 0.
pub fn share(part: u64, whole: u64) -> f64 {
    if whole == 0 { 0.0 } else { part as f64 / whole as f64 }
}

/// The `bench` sub-subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum BenchCommand {
    /// N simulated vehicles at 16 Hz against one station: latency and share answered.
    Fleet(fleet::FleetArgs),
    /// Per-solve time, iterations and cost of the MPC solver against NLopt
    /// SLSQP, on problems sampled from the paper scenarios' closed loops.
    Solver(solver::SolverArgs),
    /// The vehicles process of `bench fleet --stations` (N replayed
    /// vehicles on one session, stopped by the end of stdin).
    #[command(hide = true)]
    Vehicles(vehicles::VehiclesArgs),
}
