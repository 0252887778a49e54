//! Teams: several UAVs on one target. This room owns the two laws a team
//! adds to each member's own controller, both pure and clock-free:
//!
//! - [`phase`]: phase spacing at constant airspeed. Each member's desired
//!   orbit radius `R_d,i` is modulated by its phase error, within the band
//!   its turn-rate limit can fly (`docs/MODEL.md`, "Teams: phase
//!   spacing"), so `N` members settle `2 pi / N` apart around the target.
//! - [`fuse`]: one estimate of the target from every member's rays (camera
//!   pose, pixel, capture time), a Kalman filter over the target's 3-D
//!   position and ground velocity that needs no flat ground once two rays
//!   cross (`docs/MODEL.md`, "Teams: the fused estimate").
//!
//! The members' controllers take the fused estimate through
//! `Controller::share_estimate` and the modulated radius through their
//! parameters; the simulator's team runner (`sim::team`) wires them. This
//! room never reaches into a controller, the station or the wire: it sits
//! beside `telemetry`, above `controller`, whose estimate type it returns.

pub mod fuse;
pub mod phase;

pub use fuse::{FuseParams, Fused, Fuser, Ray};
pub use phase::{PhaseParams, Spacer};
