//! Every message on the wire (see `docs/PROTOCOL.md`): serde types carrying
//! `"schema": 1`, encoded as JSON, decoded strictly.
//!
//! Decoding is the entry point for untrusted bytes: a payload above
//! [`MAX_PAYLOAD_BYTES`] is refused unread, unknown or missing fields, a
//! wrong schema, a NaN or infinite number and an out-of-range value are all
//! rejected with a [`WireError`] that names the field. What passes is safe
//! for the core. This module owns no sessions and no keys.

use crate::limits;
pub use crate::wire::error::WireError;
pub use crate::wire::mode::Mode;
use crate::wire::refusal::{self, AutopilotRefusal};
use serde::{Deserialize, Serialize, de::DeserializeOwned};

/// The schema version every message carries.
pub const SCHEMA: u32 = 1;

/// The largest payload accepted, bytes. Real messages are under 400 bytes;
/// a config change under 4 KiB.
pub const MAX_PAYLOAD_BYTES: usize = 8192;

/// `PREFIX/uav/<id>/pixels`: one camera frame, vehicle to station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Pixels {
    /// Always [`SCHEMA`].
    pub schema: u32,
    /// Capture time, seconds on the vehicle's clock.
    pub t: f64,
    /// Frame sequence number, increasing; echoed in the command.
    pub seq: u64,
    /// Whether the target was detected.
    pub detected: bool,
    /// Target pixel `u1`, from the image centre, positive right, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u: Option<f64>,
    /// Target pixel `v1`, from the image centre, positive down, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v: Option<f64>,
    /// Focal length `f`, pixels.
    pub f: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

/// `PREFIX/uav/<id>/state`: attitude, gimbal and flight condition, vehicle
/// to station, at least 20 Hz. Angles in radians (MODEL.md's signs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct State {
    /// Always [`SCHEMA`].
    pub schema: u32,
    /// Measurement time, seconds on the vehicle's clock.
    pub t: f64,
    /// Roll, positive right wing down, rad.
    pub roll: f64,
    /// Pitch, positive nose up, rad.
    pub pitch: f64,
    /// Heading from east, counter-clockwise, rad.
    pub yaw: f64,
    /// Pan, positive towards the left wing, rad.
    pub pan: f64,
    /// Tilt, positive up, rad.
    pub tilt: f64,
    /// Airspeed `V_t`, m/s.
    pub airspeed: f64,
    /// Altitude above the target's ground `H`, metres.
    pub altitude: f64,
    /// ENU east position, metres: for the map only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<f64>,
    /// ENU north position, metres: for the map only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y: Option<f64>,
    /// Simulator truth: target east, metres, for the dashboard only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_x: Option<f64>,
    /// Simulator truth: target north, metres, for the dashboard only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_y: Option<f64>,
    /// True while the vehicle flies its onboard failsafe loiter (no valid
    /// command for `valid_ms`). Absent means false.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failsafe: Option<bool>,
    /// Ground velocity east from the vehicle's GNSS/INS, m/s. Optional:
    /// sent only by a vehicle that has the sensor; `ground_vy` comes with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_vx: Option<f64>,
    /// Ground velocity north, m/s (with `ground_vx`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_vy: Option<f64>,
    /// The autopilot's own wind estimate: the air mass's velocity east,
    /// m/s (the direction the wind blows towards). Optional; `wind_y` comes
    /// with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wind_x: Option<f64>,
    /// The autopilot's wind estimate, north, m/s (with `wind_x`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wind_y: Option<f64>,
    /// The `seq` of the frame whose command the vehicle applied last.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmd_seq: Option<u64>,
    /// The station whose command the vehicle applied last.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmd_station: Option<String>,
    /// Commands the vehicle has refused so far (`docs/PROTOCOL.md`, "Who
    /// may command a vehicle").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmds_refused: Option<u64>,
    /// The term of the command the vehicle applied last.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmd_term: Option<u64>,
    /// Why the vehicle refused its last refused command (a refusal kind:
    /// `not_an_answer`, `too_old`, `repeated`, `superseded`, `conflict`,
    /// `beyond_limits`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmd_refusal: Option<String>,
    /// Who holds the gimbal (gimbal protocol v2): one of
    /// [`GIMBAL_CONTROL_VALUES`]; `yielded` while a ground operator has
    /// taken it. Optional: sent by the onboard bridge only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gimbal_control: Option<String>,
    /// The largest yaw, pan and tilt rates the vehicle applies, rad/s (its
    /// airframe's and gimbal's limits), each in [0.01, 10]: its gate
    /// refuses a command beyond any of them, and the station commands
    /// within them. Optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_limits: Option<[f64; 3]>,
    /// Requests the vehicle's autopilot refused so far (COMMAND_ACKs that
    /// did not accept a command of the vehicle's: a message interval, a
    /// mode, a loiter, a guidance change). Optional: sent by the onboard
    /// bridge only; absent means none reported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub autopilot_refused: Option<u64>,
    /// The last of those refusals: what was asked, the autopilot's answer
    /// and what the vehicle did instead. Optional; comes with
    /// `autopilot_refused` of at least 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub autopilot_refusal: Option<AutopilotRefusal>,
}

/// The values `state.gimbal_control` may take (docs/PROTOCOL.md).
pub const GIMBAL_CONTROL_VALUES: [&str; 5] = ["unmanaged", "requested", "held", "yielded", "released"];

impl Default for State {
    /// A level, wings-level state at `t` = 0 with every optional field
    /// absent: a base for `State { .., ..State::default() }`.
    fn default() -> Self {
        Self {
            schema: SCHEMA,
            t: 0.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
            pan: 0.0,
            tilt: 0.0,
            airspeed: 16.0,
            altitude: 50.0,
            x: None,
            y: None,
            target_x: None,
            target_y: None,
            failsafe: None,
            ground_vx: None,
            ground_vy: None,
            wind_x: None,
            wind_y: None,
            cmd_seq: None,
            cmd_station: None,
            cmd_term: None,
            cmds_refused: None,
            cmd_refusal: None,
            gimbal_control: None,
            rate_limits: None,
            autopilot_refused: None,
            autopilot_refusal: None,
        }
    }
}

/// `PREFIX/uav/<id>/cmd`: one command per control step, station to vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Cmd {
    /// Always [`SCHEMA`].
    pub schema: u32,
    /// Capture time of the frame this answers, vehicle clock, s.
    pub t: f64,
    /// Sequence number of the frame this answers.
    pub seq: u64,
    /// `u_psi`, rad/s, positive counter-clockwise (left turn).
    pub yaw_rate: f64,
    /// Pan rate, rad/s, positive towards the left wing.
    pub pan_rate: f64,
    /// Tilt rate, rad/s, positive up.
    pub tilt_rate: f64,
    /// The mode that produced it (`J1`, `J2`, `Jg`, a baseline, `lost`,
    /// `paused`, `fallback`, ...: [`Mode`]).
    pub mode: Mode,
    /// How long the command stays valid after its arrival, milliseconds.
    /// The vehicle caps it at its own `max_valid_ms`.
    pub valid_ms: u32,
    /// The commanding station's name (one key chunk). Empty in commands of
    /// stations that predate it.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub station: String,
    /// The commanding station's term: it only grows for a station (its
    /// start time in milliseconds since the Unix epoch). A vehicle that
    /// follows a station refuses another station's command of a lower or
    /// equal term while its current command is valid (`docs/PROTOCOL.md`,
    /// "Who may command a vehicle").
    #[serde(default)]
    pub term: u64,
}

/// `PREFIX/uav/<id>/status`: the station's view after each step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Status {
    /// Always [`SCHEMA`] (absent in samples recorded before it was there).
    #[serde(default = "current_schema")]
    pub schema: u32,
    /// Frame capture time, vehicle clock, s.
    pub t: f64,
    /// `J1`, `J2`, `Jg`, a baseline's name, `lost`, `stale`, `paused` or
    /// `fallback` ([`Mode`]).
    pub mode: Mode,
    /// The switching counter `n1` (Eqs. 41-43), for switching controllers.
    pub n1: Option<u32>,
    /// `g1` (Eq. 20), when the target is seen.
    pub g1: Option<f64>,
    /// Estimated horizontal range `R` (Eq. 16), m, when seen.
    pub range_m: Option<f64>,
    /// `R_M` in force, m.
    pub range_limit_m: f64,
    /// Commanded yaw rate, rad/s (0 when no command went out).
    pub yaw_rate: f64,
    /// Commanded pan rate, rad/s.
    pub pan_rate: f64,
    /// Commanded tilt rate, rad/s.
    pub tilt_rate: f64,
    /// Solve time, microseconds.
    pub solve_us: f64,
    /// The solver's outcome (`converged`, `out_of_time`, `none`, ...).
    pub solver: String,
    /// Messages rejected from this vehicle so far.
    pub rejected: u64,
}

fn current_schema() -> u32 {
    SCHEMA
}

impl Default for Status {
    /// The status of no step: `stale`, no command, no solve.
    fn default() -> Self {
        Self {
            schema: SCHEMA,
            t: 0.0,
            mode: Mode::Stale,
            n1: None,
            g1: None,
            range_m: None,
            range_limit_m: 0.0,
            yaw_rate: 0.0,
            pan_rate: 0.0,
            tilt_rate: 0.0,
            solve_us: 0.0,
            solver: "none".to_owned(),
            rejected: 0,
        }
    }
}

/// Encode any message as JSON bytes.
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    // Serialising these plain structs cannot fail: no maps with non-string
    // keys, no custom serialisers. An empty payload would be refused by
    // every decoder, so a failure could never pass as a message.
    serde_json::to_vec(msg).unwrap_or_default()
}

fn parse<T: DeserializeOwned>(bytes: &[u8], kind: &'static str) -> Result<T, WireError> {
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return Err(WireError::TooLarge {
            len: bytes.len(),
            max: MAX_PAYLOAD_BYTES,
        });
    }
    let malformed = |reason: String| WireError::Malformed {
        message_kind: kind,
        reason,
    };
    // The contract says "one JSON object": serde would also take a struct
    // from an array of its fields.
    if bytes.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(malformed("expected one JSON object".to_owned()));
    }
    serde_json::from_slice(bytes).map_err(|e| malformed(printable(&e.to_string())))
}

/// `text` with control characters escaped, so that an error naming a field
/// the sender chose cannot forge a log line.
pub fn printable(text: &str) -> String {
    if !text.chars().any(char::is_control) {
        return text.to_owned();
    }
    text.chars()
        .flat_map(|c| {
            let escaped: Vec<char> = if c.is_control() {
                c.escape_default().collect()
            } else {
                vec![c]
            };
            escaped
        })
        .collect()
}

/// A name carried in a message (a station, a refusal kind): one key chunk.
fn short_name(field: &'static str, name: &str) -> Result<(), WireError> {
    super::keys::validate_id(name).map_err(|_| WireError::OutOfRange {
        field,
        value: name.len() as f64,
        reason: "must be one key chunk: 1 to 64 ASCII letters, digits, '-', '_' or '.'",
    })
}

fn schema(s: u32) -> Result<(), WireError> {
    if s == SCHEMA { Ok(()) } else { Err(WireError::Schema(s)) }
}

/// The three commanded rates of `cmd` and `status`, rad/s.
fn command_rates(yaw_rate: f64, pan_rate: f64, tilt_rate: f64) -> Result<(), WireError> {
    for (field, x) in [("yaw_rate", yaw_rate), ("pan_rate", pan_rate), ("tilt_rate", tilt_rate)] {
        within(field, x, -MAX_CMD_RATE, MAX_CMD_RATE, "must be within +-10 rad/s")?;
    }
    Ok(())
}

fn within_limit(l: limits::Limit, x: f64) -> Result<(), WireError> {
    within(l.field, x, l.lo, l.hi, l.reason)
}

fn within(field: &'static str, x: f64, lo: f64, hi: f64, reason: &'static str) -> Result<(), WireError> {
    if !x.is_finite() {
        return Err(WireError::NotFinite(field));
    }
    if x < lo || x > hi {
        return Err(WireError::OutOfRange {
            field,
            value: x,
            reason,
        });
    }
    Ok(())
}

fn within_opt(field: &'static str, x: Option<f64>, lo: f64, hi: f64, reason: &'static str) -> Result<(), WireError> {
    x.map_or(Ok(()), |x| within(field, x, lo, hi, reason))
}

/// Two optional fields that only mean something together: both or neither.
fn pair(a: &'static str, x: Option<f64>, b: &'static str, y: Option<f64>) -> Result<(), WireError> {
    match (x, y) {
        (Some(_), None) => Err(WireError::Missing(b, "when its pair is present")),
        (None, Some(_)) => Err(WireError::Missing(a, "when its pair is present")),
        _ => Ok(()),
    }
}

/// The largest |time| accepted, seconds (about 31 years).
pub const MAX_TIME_S: f64 = 1.0e9;

/// Largest |yaw| or |pan| accepted, radians: vehicles may send unwrapped
/// angles, but not absurd ones.
pub const MAX_WRAPPING_ANGLE: f64 = 1.0e4;

impl Pixels {
    /// Check ranges: `t` finite, `f` in (0, 1e5] px, an image of 2..=16384 px
    /// per side, and when detected a pixel inside the image.
    ///
    /// # Errors
    /// The first problem, naming the field.
    pub fn validate(&self) -> Result<(), WireError> {
        schema(self.schema)?;
        within("t", self.t, -MAX_TIME_S, MAX_TIME_S, "must be within +-1e9 s")?;
        within("f", self.f, 1.0, 1.0e5, "must be in [1, 1e5] px")?;
        for (field, n) in [("width", self.width), ("height", self.height)] {
            if !(2..=16384).contains(&n) {
                return Err(WireError::OutOfRange {
                    field,
                    value: f64::from(n),
                    reason: "must be in [2, 16384] px",
                });
            }
        }
        if self.detected {
            let u = self.u.ok_or(WireError::Missing("u", "when detected is true"))?;
            let v = self.v.ok_or(WireError::Missing("v", "when detected is true"))?;
            let (hw, hh) = (f64::from(self.width) / 2.0, f64::from(self.height) / 2.0);
            within("u", u, -hw, hw, "must lie inside the image (|u| <= width / 2)")?;
            within("v", v, -hh, hh, "must lie inside the image (|v| <= height / 2)")?;
        } else {
            // Ignored when not detected, but never allowed to be garbage.
            within_opt("u", self.u, -1e6, 1e6, "must be finite")?;
            within_opt("v", self.v, -1e6, 1e6, "must be finite")?;
        }
        Ok(())
    }

    /// The detected pixel `(u1, v1)`, or `None`.
    pub fn pixel(&self) -> Option<crate::geometry::Pixel> {
        if !self.detected {
            return None;
        }
        Some(crate::geometry::Pixel::new(self.u?, self.v?))
    }
}

impl State {
    /// Check ranges: roll and pitch within +-1.4 rad, tilt within +-1.6 rad,
    /// yaw and pan finite (|.| <= 1e4 rad, unwrapped allowed), airspeed in
    /// (0, 100] m/s, altitude in (0, 5000] m, positions within +-1e7 m.
    ///
    /// # Errors
    /// The first problem, naming the field.
    pub fn validate(&self) -> Result<(), WireError> {
        schema(self.schema)?;
        within("t", self.t, -MAX_TIME_S, MAX_TIME_S, "must be within +-1e9 s")?;
        within_limit(limits::ROLL, self.roll)?;
        within_limit(limits::PITCH, self.pitch)?;
        within(
            "yaw",
            self.yaw,
            -MAX_WRAPPING_ANGLE,
            MAX_WRAPPING_ANGLE,
            "must be within +-1e4 rad",
        )?;
        within(
            "pan",
            self.pan,
            -MAX_WRAPPING_ANGLE,
            MAX_WRAPPING_ANGLE,
            "must be within +-1e4 rad",
        )?;
        within_limit(limits::TILT, self.tilt)?;
        within_limit(limits::AIRSPEED, self.airspeed)?;
        within_limit(limits::ALTITUDE, self.altitude)?;
        within_opt("x", self.x, -1e7, 1e7, "must be within +-1e7 m")?;
        within_opt("y", self.y, -1e7, 1e7, "must be within +-1e7 m")?;
        within_opt("target_x", self.target_x, -1e7, 1e7, "must be within +-1e7 m")?;
        within_opt("target_y", self.target_y, -1e7, 1e7, "must be within +-1e7 m")?;
        within_opt("ground_vx", self.ground_vx, -150.0, 150.0, "must be within +-150 m/s")?;
        within_opt("ground_vy", self.ground_vy, -150.0, 150.0, "must be within +-150 m/s")?;
        within_opt("wind_x", self.wind_x, -60.0, 60.0, "must be within +-60 m/s")?;
        within_opt("wind_y", self.wind_y, -60.0, 60.0, "must be within +-60 m/s")?;
        pair("ground_vx", self.ground_vx, "ground_vy", self.ground_vy)?;
        pair("wind_x", self.wind_x, "wind_y", self.wind_y)?;
        for r in self.rate_limits.iter().flatten() {
            within(
                "rate_limits",
                *r,
                0.01,
                MAX_CMD_RATE,
                "must each be in [0.01, 10] rad/s",
            )?;
        }
        for (field, name) in [("cmd_station", &self.cmd_station), ("cmd_refusal", &self.cmd_refusal)] {
            if let Some(n) = name {
                short_name(field, n)?;
            }
        }
        if let Some(g) = &self.gimbal_control {
            if !GIMBAL_CONTROL_VALUES.contains(&g.as_str()) {
                return Err(WireError::Malformed {
                    message_kind: "state",
                    reason: "`gimbal_control` must be one of unmanaged, requested, held, yielded, released".to_owned(),
                });
            }
        }
        refusal::check(self.autopilot_refused, self.autopilot_refusal.as_ref())
    }
}

/// The largest |rate| a command may carry, rad/s.
pub const MAX_CMD_RATE: f64 = 10.0;

impl Cmd {
    /// Check ranges: rates finite and within +-10 rad/s, `valid_ms` in
    /// [1, 60000] (the mode is one of [`Mode`]'s names: serde checks it).
    ///
    /// # Errors
    /// The first problem, naming the field.
    pub fn validate(&self) -> Result<(), WireError> {
        schema(self.schema)?;
        within("t", self.t, -MAX_TIME_S, MAX_TIME_S, "must be within +-1e9 s")?;
        command_rates(self.yaw_rate, self.pan_rate, self.tilt_rate)?;
        if !(1..=60_000).contains(&self.valid_ms) {
            return Err(WireError::OutOfRange {
                field: "valid_ms",
                value: f64::from(self.valid_ms),
                reason: "must be in [1, 60000] ms",
            });
        }
        if !self.station.is_empty() {
            short_name("station", &self.station)?;
        }
        Ok(())
    }
}

impl Status {
    /// Check the numbers are finite.
    ///
    /// # Errors
    /// The first non-finite field.
    pub fn validate(&self) -> Result<(), WireError> {
        schema(self.schema)?;
        let big = 1e12;
        within("t", self.t, -MAX_TIME_S, MAX_TIME_S, "must be within +-1e9 s")?;
        within_opt("g1", self.g1, -big, big, "must be finite")?;
        within_opt("range_m", self.range_m, 0.0, big, "must be finite and >= 0")?;
        within("range_limit_m", self.range_limit_m, 0.0, big, "must be finite and >= 0")?;
        command_rates(self.yaw_rate, self.pan_rate, self.tilt_rate)?;
        within("solve_us", self.solve_us, 0.0, big, "must be finite and >= 0")?;
        Ok(())
    }
}

/// Decode and validate a `pixels` payload.
///
/// # Errors
/// See [`WireError`].
pub fn decode_pixels(bytes: &[u8]) -> Result<Pixels, WireError> {
    let m: Pixels = parse(bytes, "pixels")?;
    m.validate()?;
    Ok(m)
}

/// Decode and validate a `state` payload.
///
/// # Errors
/// See [`WireError`].
pub fn decode_state(bytes: &[u8]) -> Result<State, WireError> {
    let m: State = parse(bytes, "state")?;
    m.validate()?;
    Ok(m)
}

/// Decode and validate a `cmd` payload.
///
/// # Errors
/// See [`WireError`].
pub fn decode_cmd(bytes: &[u8]) -> Result<Cmd, WireError> {
    let m: Cmd = parse(bytes, "cmd")?;
    m.validate()?;
    Ok(m)
}

/// Decode and validate a `status` payload.
///
/// # Errors
/// See [`WireError`].
pub fn decode_status(bytes: &[u8]) -> Result<Status, WireError> {
    let m: Status = parse(bytes, "status")?;
    m.validate()?;
    Ok(m)
}

#[cfg(test)]
mod tests;
