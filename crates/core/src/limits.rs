//! The ranges a vehicle's numbers must lie in, declared once: the wire
//! decoders (`wire`) refuse a message outside them, and the
//! controller's own check of an observation (`controller::Observation::validate`)
//! holds every input to the same bounds, so a caller that skips the wire
//! (the simulator, a bench) meets the same rules.

/// A closed range `[lo, hi]` for one named field, with its rule in words.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    /// The field's name on the wire.
    pub field: &'static str,
    /// The smallest value admitted.
    pub lo: f64,
    /// The largest value admitted.
    pub hi: f64,
    /// The rule, as an error message says it.
    pub reason: &'static str,
}

impl Limit {
    /// Whether `x` is finite and inside the range.
    pub fn admits(&self, x: f64) -> bool {
        x.is_finite() && x >= self.lo && x <= self.hi
    }
}

/// Roll, positive right wing down, rad.
pub const ROLL: Limit = Limit {
    field: "roll",
    lo: -1.4,
    hi: 1.4,
    reason: "must be within +-1.4 rad",
};

/// Pitch, positive nose up, rad.
pub const PITCH: Limit = Limit {
    field: "pitch",
    lo: -1.4,
    hi: 1.4,
    reason: "must be within +-1.4 rad",
};

/// Gimbal tilt, positive up, rad.
pub const TILT: Limit = Limit {
    field: "tilt",
    lo: -1.6,
    hi: 1.6,
    reason: "must be within +-1.6 rad",
};

/// Airspeed `V_t`, m/s.
pub const AIRSPEED: Limit = Limit {
    field: "airspeed",
    lo: 1.0,
    hi: 100.0,
    reason: "must be in [1, 100] m/s",
};

/// Altitude above the target's ground `H`, m.
pub const ALTITUDE: Limit = Limit {
    field: "altitude",
    lo: 1.0,
    hi: 5000.0,
    reason: "must be in [1, 5000] m",
};

/// The norm of a ground velocity or a wind the controller takes, m/s.
pub const AIR_DATA_SPEED_MAX_MPS: f64 = 100.0;
