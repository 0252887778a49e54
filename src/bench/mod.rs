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
