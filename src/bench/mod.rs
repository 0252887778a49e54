//! Benchmarks run from the command line (`keepsight bench ...`): measured
//! figures of the controller, side by side with reference solvers.
//!
//! - `fleet`: `keepsight bench fleet`, owned by `bus::bench` (dispatched
//!   here so both benchmarks sit under one subcommand).
//! - [`solver`]: `keepsight bench solver`, the MPC's per-solve time,
//!   iterations and cost on problems sampled from the paper's closed loops,
//!   against NLopt SLSQP.
//!
//! This module owns the benchmark commands only. It drives the pure core
//! (controller, simulator) through its public API and never changes what
//! the controller computes; `solver` opens no network connection.

pub mod solver;

use clap::Subcommand;

/// The `bench` sub-subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// N simulated vehicles at 16 Hz against one station: latency and share answered.
    Fleet(crate::bus::bench::FleetArgs),
    /// Per-solve time, iterations and cost of the MPC solver against NLopt
    /// SLSQP, on problems sampled from the paper scenarios' closed loops.
    Solver(solver::SolverArgs),
}

/// Run a `bench` sub-subcommand.
///
/// # Errors
/// Whatever the benchmark reports (a scenario that does not load, an
/// output that cannot be written).
pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Fleet(args) => crate::bus::commands::bench(crate::bus::commands::BenchCommand::Fleet(args)),
        BenchCommand::Solver(args) => solver::run(&args),
    }
}
