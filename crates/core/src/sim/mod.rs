//! The closed-loop simulator: truth models, scenarios, the runner that drives
//! a controller with simulated frames, metrics and figures.
//!
//! - [`scenario`]: scenario files, parsed strictly and validated.
//! - [`sweep`]: `compare --wind-sweep`, every method over winds, gusts and seeds.
//! - [`wind`]: the mean wind, its veer and strengthening, Dryden gusts.
//! - [`world`]: the truth (UAV, gimbal, target, camera, sensor errors) that
//!   `keepsight vehicle` also steps in real time.
//! - [`runner`]: the closed loop, one control step per delivered frame.
//! - [`metrics`]: the summary (range excursions, RMSE of s2, solve times).
//! - [`plot`]: PNG figures like the paper's Figs. 4-6 and 14.
//! - [`claims`]: the paper's claims as checks, and their sensitivity.
//! - [`batch`]: many runs: the methods each paper experiment compares, a
//!   comparison's runs on threads.
//! - [`report`]: a run's `timeseries.csv`, `summary.json`, figures, and
//!   the side-by-side table.
//!
//! The simulator is pure core: it imports no tokio, zenoh or axum, no clap
//! and no indicatif (its commands, `keepsight sim` and `compare`, are
//! `cli::sim`; progress comes out as a plain callback), and it reads the
//! controller only through `controller::build` and the `Controller` trait.

pub mod batch;
pub mod claims;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod sweep;
pub mod team;
pub mod wind;
pub mod world;

pub use metrics::Summary;
pub use runner::{Record, Run, run};
pub use scenario::{Scenario, ScenarioError, ScenarioSpec};
pub use world::{Frame, Sensors, Truth, World, observation};
