//! The Zenoh edge: the wire contract (`docs/PROTOCOL.md`), the ground
//! station that hosts one controller per vehicle, the simulated vehicle,
//! the one-process demo and the router (the fleet benchmark that drives
//! them is `bench::fleet`).
//!
//! It depends on the pure core (`config`, `controller`, `geometry`, `sim`)
//! and on `telemetry`; the core never depends on it. Key strings live only in
//! [`keys`], message types only in [`wire`].
//!
//! Only [`keys`], [`wire`], [`gate`] and [`ownership`] build without the default `net` feature (no
//! zenoh, no tokio runtime): the decoders `fuzz/` exercises.

#[cfg(feature = "net")]
pub mod commands;
#[cfg(feature = "net")]
pub mod demo;
pub mod gate;
pub mod keys;
pub mod ownership;
#[cfg(feature = "net")]
pub mod router;
#[cfg(feature = "net")]
pub mod session;
#[cfg(feature = "net")]
pub mod station;
#[cfg(feature = "net")]
pub mod vehicle;
pub mod wire;
