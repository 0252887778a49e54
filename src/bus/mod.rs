//! The Zenoh edge: the wire contract (`docs/PROTOCOL.md`), the ground
//! station that hosts one controller per vehicle, the simulated vehicle,
//! the one-process demo and the fleet benchmark.
//!
//! It depends on the pure core (`config`, `controller`, `geometry`, `sim`)
//! and on `telemetry`; the core never depends on it. Key strings live only in
//! [`keys`], message types only in [`wire`].

pub mod bench;
pub mod commands;
pub mod demo;
pub mod keys;
pub mod router;
pub mod session;
pub mod station;
pub mod vehicle;
pub mod wire;
