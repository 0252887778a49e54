//! keepsight keeps a moving ground target in sight of fixed-wing UAVs that
//! carry pan-tilt cameras.
//!
//! The pure core ([`geometry`], [`model`], [`controller`], [`config`]) knows
//! nothing of the network; the edges depend on it, never the reverse.
//!
//! The edges (Zenoh, the dashboard, the command line) sit behind the default
//! feature `net`; without it only the core, [`telemetry`], [`record`] and
//! the wire contract ([`wire`]) and the vehicle's command gate ([`vehicle::gate`]) build (what `fuzz/` uses).

#[cfg(feature = "net")]
pub mod bench;
#[cfg(feature = "net")]
pub mod cli;
pub mod config;
pub mod control;
pub mod controller;
#[cfg(feature = "net")]
pub mod dashboard;
#[cfg(feature = "net")]
pub mod export;
pub mod geometry;
pub mod limits;
pub mod model;
#[cfg(feature = "net")]
pub mod onboard;
pub mod record;
pub mod schemas;
#[cfg(feature = "net")]
pub mod session;
#[cfg(feature = "net")]
pub mod shell;
#[cfg(feature = "net")]
pub mod shutdown;
pub mod sim;
#[cfg(feature = "net")]
pub mod station;
pub mod telemetry;
pub mod vehicle;
pub mod wire;
