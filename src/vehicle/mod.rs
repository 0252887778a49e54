//! The vehicle side: its sans-IO core from `keepsight_core::vehicle`
//! ([`gate`], [`failsafe`], [`side`]: the one core every vehicle host
//! drives) and the simulated vehicle over Zenoh ([`simulated`]) with its
//! Zenoh endpoint, which the onboard bridge and the bench's vehicles share.
//! The station side is `station`; the aircraft's truth is `sim`.

pub use keepsight_core::vehicle::{CoreConfig, Decision, Echo, Event, Outcome, VehicleCore, failsafe, gate, side};
pub mod simulated;
