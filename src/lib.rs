//! keepsight keeps a moving ground target in sight of fixed-wing UAVs that
//! carry pan-tilt cameras.
//!
//! This crate is the edges: the Zenoh station ([`station`]) and its
//! sessions ([`session`]), the simulated vehicle ([`vehicle`]), the
//! dashboard ([`dashboard`]), the onboard MAVLink bridge ([`onboard`]), the
//! MCAP export ([`export`]), the benches ([`mod@bench`]) and the command line
//! ([`cli`], [`shell`], [`shutdown`]). Everything that decides is the pure
//! core, the `keepsight_core` crate, re-exported here under its own names
//! ([`geometry`], [`model`], [`controller`], [`config`], [`wire`],
//! [`control`], [`sim`], ...): the core knows nothing of the network, the
//! edges depend on it, never the reverse (`docs/ARCHITECTURE.md`).

pub use keepsight_core::{
    config, control, controller, geometry, limits, model, record, schemas, sim, team, telemetry, wire,
};

pub mod bench;
pub mod cli;
pub mod dashboard;
pub mod export;
#[cfg(feature = "onboard")]
pub mod onboard;
#[cfg(not(feature = "onboard"))]
#[path = "onboard/absent.rs"]
pub mod onboard;
pub mod session;
pub mod shell;
pub mod shutdown;
pub mod station;
pub mod vehicle;
