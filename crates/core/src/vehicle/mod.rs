//! The vehicle side of the contract, sans-IO: the command gate every
//! vehicle runs before it applies a `cmd` ([`gate`]). Its hosts (the
//! simulated vehicle over Zenoh, the bench's vehicles, the onboard bridge)
//! live in the `keepsight` crate and only do I/O around it.

pub mod gate;
