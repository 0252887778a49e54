//! The vehicle side: its sans-IO core from `keepsight_core::vehicle`
//! ([`gate`]) and the simulated vehicle over Zenoh ([`simulated`]) with its
//! Zenoh endpoint, which the onboard bridge and the bench's vehicles share.
//! The station side is `station`; the aircraft's truth is `sim`.

pub use keepsight_core::vehicle::gate;
pub mod simulated;
