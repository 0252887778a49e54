//! keepsight keeps a moving ground target in sight of fixed-wing UAVs that
//! carry pan-tilt cameras.
//!
//! The pure core ([`geometry`], [`model`], [`controller`], [`config`]) knows
//! nothing of the network; the edges depend on it, never the reverse.

pub mod bench;
pub mod bus;
pub mod cli;
pub mod config;
pub mod controller;
pub mod dashboard;
pub mod geometry;
pub mod model;
pub mod onboard;
pub mod record;
pub mod shutdown;
pub mod sim;
pub mod telemetry;
