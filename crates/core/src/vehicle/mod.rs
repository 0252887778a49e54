//! The vehicle side of the contract, sans-IO: the command gate every
//! vehicle runs before it applies a `cmd` ([`gate`]), the failsafe timer
//! and its loiter decision ([`failsafe`]), and the one core that holds
//! them with the frame numbering and the latency accounting ([`side`]).
//! Its hosts (the simulated vehicle over Zenoh, the bench's vehicles, the
//! onboard bridge) live in the `keepsight` crate and only do I/O around
//! [`side::VehicleCore`].

pub mod failsafe;
pub mod gate;
pub mod side;

pub use failsafe::Decision;
pub use side::{CoreConfig, Echo, Event, Outcome, VehicleCore};
