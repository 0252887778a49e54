//! The wire contract (`docs/PROTOCOL.md`): every message type
//! ([`messages`]), the fleet view's shapes ([`fleet_view`]), the change of
//! a vehicle's configuration ([`change`]), the record of a request the
//! vehicle's autopilot refused ([`refusal`]), every key expression
//! ([`keys`]), the mode a command carries ([`mode`]) and the station
//! ownership rule ([`ownership`]). It is the bottom room of the house: the
//! fuzz target, the schemas, the Python peers' view and every program
//! agree on it, and it imports nothing above `geometry`, `limits` and
//! `config` (no controller, no runtime, no sessions).

pub mod change;
pub mod error;
pub mod fleet_view;
pub mod keys;
pub mod messages;
pub mod mode;
pub mod ownership;
pub mod refusal;

pub use change::{Change, decode_change};
pub use fleet_view::*;
pub use messages::*;
pub use mode::Mode;
pub use refusal::{AutopilotRefusal, MAX_REFUSAL_TEXT};
