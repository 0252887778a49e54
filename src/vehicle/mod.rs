//! The vehicle side of the contract: the command gate every vehicle runs
//! before it applies a `cmd` ([`gate`], pure), and the simulated vehicle
//! over Zenoh ([`simulated`], the `net` edge) with its Zenoh endpoint, which
//! the onboard bridge shares. The station side is `station`; the aircraft's
//! truth is `sim`.

pub mod gate;
#[cfg(feature = "net")]
pub mod simulated;
