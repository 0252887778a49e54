//! Every message on the wire (see `docs/PROTOCOL.md`): serde types carrying
//! `"schema": 1`, encoded as JSON, decoded strictly.
//!
//! Decoding is the entry point for untrusted bytes: a payload above
//! [`MAX_PAYLOAD_BYTES`] is refused unread, unknown or missing fields, a
//! wrong schema, a NaN or infinite number and an out-of-range value are all
//! rejected with a [`WireError`] that names the field. What passes is safe
//! for the core. This module owns no sessions and no keys.

use crate::limits;
pub use crate::wire::mode::Mode;
use serde::{Deserialize, Serialize, de::DeserializeOwned};

/// The schema version every message carries.
pub const SCHEMA: u32 = 1;

/// The largest payload accepted, bytes. Real messages are under 400 bytes;
/// a config change under 4 KiB.
pub const MAX_PAYLOAD_BYTES: usize = 8192;

/// Why a payload was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// The payload exceeds [`MAX_PAYLOAD_BYTES`].
    #[error("payload of {len} bytes exceeds the {max}-byte cap")]
    TooLarge {
        /// Its length, bytes.
        len: usize,
        /// The cap, bytes.
        max: usize,
    },
    /// Not JSON, or JSON of the wrong shape; serde's message names the field
    /// (unknown, missing, duplicated or mistyped).
    #[error("malformed {message_kind} message: {reason}")]
    Malformed {
        /// Which message was expected (`pixels`, `state`, `cmd`, ...).
        message_kind: &'static str,
        /// The parser's reason.
        reason: String,
    },
    /// `schema` is not [`SCHEMA`].
    #[error("unsupported schema {0} (expected 1)")]
    Schema(u32),
    /// A number is NaN or infinite.
    #[error("`{0}` is not a finite number")]
    NotFinite(&'static str),
    /// A value lies outside its admissible range.
    #[error("`{field}` = {value} is out of range: {reason}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The admissible range.
        reason: &'static str,
    },
    /// A field required in this combination is absent.
    #[error("`{0}` is required: {1}")]
    Missing(&'static str, &'static str),
}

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

/// How the station hears a vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// Data arrives and the liveliness token is present.
    Alive,
    /// No data within the timeout, or the token vanished: no commands are sent.
    Stale,
}

/// One control step of one vehicle, as the dashboard plots it and the
/// recording keeps it: the step's [`Status`] (flattened: its fields sit at
/// the top level of the JSON) plus what only the dashboard and the
/// recording need. Angles in radians, distances in metres, pixels from the
/// image centre, times in seconds on the vehicle's clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
pub struct Sample {
    /// The status published for this step.
    #[serde(flatten)]
    pub status: Status,
    /// `R_d` in force.
    pub desired_radius_m: f64,
    /// `(u1, v1)`, the measured pixel.
    pub pixel: Option<[f64; 2]>,
    /// `(u2, v2)`, the ideal-state pixel.
    pub ideal_pixel: Option<[f64; 2]>,
    /// UAV ENU position `(x, y)`, for the map only.
    pub uav_xy: Option<[f64; 2]>,
    /// UAV heading, radians, for the map only.
    pub uav_yaw: Option<f64>,
    /// The simulator's truth target position `(x, y)`, for the map only.
    pub target_xy: Option<[f64; 2]>,
    /// Estimated target ground velocity `(v_east, v_north)`, m/s, when a
    /// method estimates it.
    pub target_velocity: Option<[f64; 2]>,
    /// One-sigma uncertainty of that estimate, m/s: the larger of its east
    /// and north components' standard deviations.
    pub target_velocity_std: Option<f64>,
    /// The estimated target position `(x, y)` for the map, ENU metres: the
    /// UAV's reported position plus the estimator's relative position (the
    /// estimator itself never uses the UAV's position).
    #[serde(default)]
    pub target_xy_estimate: Option<[f64; 2]>,
    /// The controller's wind estimate (the air mass's ENU velocity, m/s,
    /// blowing towards), when it has one (`controller::wind`).
    #[serde(default)]
    pub wind: Option<[f64; 2]>,
    /// Heading minus course (the crab angle), radians, when the ground
    /// velocity or the wind is known.
    #[serde(default)]
    pub crab_rad: Option<f64>,
    /// Who holds the gimbal, as the vehicle's `state.gimbal_control` says
    /// (`held`, `yielded`, ...), when it says.
    #[serde(default)]
    pub gimbal_control: Option<String>,
    /// The orbit radii that can hold the target now, metres: from the
    /// tightest orbit that keeps up with its estimated speed through the
    /// air, `(V_t + v)^2 / (V_t u_max)` (`controller::feasible`), to
    /// `R_M - dR`. No orbit holds it when the first exceeds the second.
    /// Present while the method estimates the target's motion.
    #[serde(default)]
    pub orbit_band_m: Option<[f64; 2]>,
}

impl std::ops::Deref for Sample {
    type Target = Status;

    /// A sample reads as its status (`sample.mode`, `sample.range_m`).
    fn deref(&self) -> &Status {
        &self.status
    }
}

/// One vehicle's row in the fleet table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct VehicleSummary {
    /// The vehicle id (one key-expression chunk).
    pub id: String,
    /// Link state.
    pub link: LinkState,
    /// Whether the operator paused its control.
    pub paused: bool,
    /// The controller method it runs.
    pub method: String,
    /// Frames accepted.
    pub frames: u64,
    /// Commands published.
    pub commands: u64,
    /// Messages rejected.
    pub rejected: u64,
    /// The last rejection's reason, if any.
    pub last_rejection: Option<String>,
    /// Mode switches seen (changes of `mode` between consecutive samples).
    pub mode_switches: u64,
    /// Alive but not under this station's control: no command sent for
    /// longer than `valid_ms`, or the vehicle reports its failsafe or
    /// follows another station. The reason is in `uncommanded_reason`.
    #[serde(default)]
    pub uncommanded: bool,
    /// Why the vehicle is uncommanded.
    #[serde(default)]
    pub uncommanded_reason: Option<String>,
    /// Commands the vehicle reports it refused (`state.cmds_refused`).
    #[serde(default)]
    pub vehicle_refused_cmds: u64,
    /// The station that commands it by the ownership rule (`None` until its
    /// first frame); the other stations stand by.
    #[serde(default)]
    pub owner: Option<String>,
    /// Whether the vehicle says it flies its onboard failsafe loiter (the
    /// `failsafe` of its latest state paired with a frame).
    #[serde(default)]
    pub failsafe: bool,
    /// The most recent sample.
    pub last: Option<Sample>,
}

/// What concerns the station as a whole, beside its vehicles.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StationSummary {
    /// Messages refused before any vehicle was known for them (invalid
    /// messages for an unknown id, ids beyond `max_tracked`).
    pub refused_unknown: u64,
    /// The last such refusal.
    pub last_refused_unknown: Option<String>,
    /// Vehicles forgotten after being stale for `forget_stale_s`.
    pub forgotten: u64,
    /// Set while the recording cannot be written: the error.
    pub recording_error: Option<String>,
    /// The alive stations this one sees (itself included), from their
    /// liveliness tokens.
    #[serde(default)]
    pub stations: Vec<String>,
    /// Vehicles this station commands now by the ownership rule.
    #[serde(default)]
    pub commanding: u64,
    /// The most it may command (`max_vehicles`).
    #[serde(default)]
    pub max_vehicles: u64,
    /// Its slots now: `max_vehicles`, or fewer while it sheds load.
    #[serde(default)]
    pub slots: u64,
    /// It commands as many vehicles as it may: it claims no more.
    #[serde(default)]
    pub full: bool,
    /// Its frames wait too long for their turn (over the last seconds, more
    /// than 5 % dropped as superseded or late): it is overloaded and sheds
    /// vehicles.
    #[serde(default)]
    pub saturated: bool,
    /// Frames received, and of them dropped because a newer one came
    /// before their turn, or because they waited past `max_frame_age_ms`.
    #[serde(default)]
    pub frames_received: u64,
    /// See `frames_received`.
    #[serde(default)]
    pub frames_superseded: u64,
    /// See `frames_received`.
    #[serde(default)]
    pub frames_late: u64,
    /// Vehicles given up to shed load, since the start.
    #[serde(default)]
    pub shed: u64,
    /// Vehicle ids admitted since the start (a new id is admitted once it
    /// has shown it is alive, at a bounded rate).
    #[serde(default)]
    pub admitted: u64,
    /// Messages of ids not admitted (yet), since the start: counted, never
    /// handed to a vehicle task (also in `refused_unknown`).
    #[serde(default)]
    pub unadmitted: u64,
    /// Operator changes and `config` patches refused, since the start (a
    /// value beyond its physical bound, an unknown field, ...).
    #[serde(default)]
    pub config_refused: u64,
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

/// The reply of the `PREFIX/fleet` queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FleetReply {
    /// Always [`SCHEMA`].
    pub schema: u32,
    /// The station's name.
    pub station: String,
    /// Every known vehicle, ordered by id.
    pub vehicles: Vec<VehicleSummary>,
    /// The station's own counters and the recording's state.
    #[serde(default)]
    pub summary: StationSummary,
}

/// The reply of a `PREFIX/uav/<id>/config` get.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ConfigReply {
    /// Always [`SCHEMA`].
    pub schema: u32,
    /// The vehicle id.
    pub id: String,
    /// The controller method.
    pub method: String,
    /// The controller parameters in force (as `config/default.toml`).
    #[schemars(with = "serde_json::Map<String, serde_json::Value>")]
    pub params: crate::config::Params,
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
        Ok(())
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

/// Decode the payload of a config change: a JSON object holding any subset
/// of the parameter tables of `config/default.toml`, e.g.
/// `{"perception": {"desired_radius_m": 60.0}}`. The station merges it into
/// the parameters in force and validates the result.
///
/// # Errors
/// [`WireError::TooLarge`] or [`WireError::Malformed`] when it is not a JSON object.
pub fn decode_config_patch(bytes: &[u8]) -> Result<serde_json::Map<String, serde_json::Value>, WireError> {
    match parse::<serde_json::Value>(bytes, "config")? {
        serde_json::Value::Object(m) => Ok(m),
        _ => Err(WireError::Malformed {
            message_kind: "config",
            reason: "expected a JSON object of parameter tables".to_owned(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pixels() -> Pixels {
        Pixels {
            schema: 1,
            t: 1.5,
            seq: 7,
            detected: true,
            u: Some(12.0),
            v: Some(-40.0),
            f: 700.0,
            width: 1280,
            height: 720,
        }
    }

    fn state() -> State {
        State {
            schema: 1,
            t: 1.5,
            roll: 0.1,
            pitch: 0.0,
            yaw: 1.57,
            pan: -1.5,
            tilt: -0.6,
            airspeed: 16.0,
            altitude: 50.0,
            x: Some(-85.0),
            y: None,
            target_x: None,
            target_y: None,
            failsafe: Some(false),
            ground_vx: None,
            ground_vy: None,
            wind_x: None,
            wind_y: None,
            cmd_seq: Some(3),
            cmd_station: Some("ground".into()),
            cmd_term: Some(9),
            cmds_refused: Some(0),
            cmd_refusal: None,
            gimbal_control: None,
            rate_limits: Some([0.5, 1.5, 1.5]),
        }
    }

    #[test]
    fn only_one_json_object_is_a_message() {
        // serde alone would take a struct from an array of its fields.
        let array = serde_json::to_vec(&serde_json::json!([1, 1.5, 7, true, 40.0, -20.0, 700.0, 1280, 720])).unwrap();
        for bytes in [array.as_slice(), b" [1]", b"\"text\"", b"12", b""] {
            let e = decode_pixels(bytes).unwrap_err();
            assert!(e.to_string().contains("one JSON object"), "{e}");
        }
        assert!(decode_state(&encode(&state())).is_ok());
    }

    #[test]
    fn an_error_naming_a_sent_field_cannot_forge_a_log_line() {
        let bytes = br#"{"schema":1,"evil\nWARN station: forged":1}"#;
        let e = decode_state(bytes).unwrap_err().to_string();
        assert!(!e.contains('\n'), "{e:?}");
        assert!(e.contains("evil\\nWARN"), "{e:?}");
        assert_eq!(printable("a\u{1b}[31mb\r"), "a\\u{1b}[31mb\\r");
        assert_eq!(printable("plain"), "plain");
    }

    #[test]
    fn the_new_state_fields_come_in_pairs_and_old_states_still_decode() {
        let old = br#"{"schema":1,"t":1.5,"roll":0.1,"pitch":0.0,"yaw":1.57,"pan":-1.5,"tilt":-0.6,"airspeed":16.0,"altitude":50.0}"#;
        let s = decode_state(old).unwrap();
        assert_eq!(
            (s.ground_vx, s.wind_x, s.cmd_seq, s.cmds_refused),
            (None, None, None, None)
        );
        let mut half = state();
        half.wind_x = Some(3.0);
        assert!(matches!(half.validate(), Err(WireError::Missing("wind_y", _))));
        let mut bad = state();
        bad.cmd_station = Some("../etc".into());
        assert!(bad.validate().is_err());
        let old_cmd =
            br#"{"schema":1,"t":1.5,"seq":7,"yaw_rate":0.1,"pan_rate":0.0,"tilt_rate":0.0,"mode":"J1","valid_ms":500}"#;
        let c = decode_cmd(old_cmd).unwrap();
        assert_eq!((c.station.as_str(), c.term), ("", 0));
    }

    #[test]
    fn bad_payloads_are_refused_naming_the_field() {
        let ok = encode(&pixels());
        assert_eq!(decode_pixels(&ok).unwrap(), pixels());
        let cases: &[(&str, &str)] = &[
            ("{", "malformed"),
            (
                r#"{"schema":2,"t":0,"seq":1,"detected":false,"f":700,"width":1280,"height":720}"#,
                "schema",
            ),
            (
                r#"{"t":0,"seq":1,"detected":false,"f":700,"width":1280,"height":720}"#,
                "schema",
            ),
            (
                r#"{"schema":1,"t":0,"seq":1,"detected":false,"f":700,"width":1280,"height":720,"zz":1}"#,
                "zz",
            ),
            (
                r#"{"schema":1,"t":0,"seq":1,"detected":true,"v":1,"f":700,"width":1280,"height":720}"#,
                "`u`",
            ),
            (
                r#"{"schema":1,"t":0,"seq":1,"detected":true,"u":900,"v":1,"f":700,"width":1280,"height":720}"#,
                "`u`",
            ),
            (
                r#"{"schema":1,"t":1e999,"seq":1,"detected":false,"f":700,"width":1280,"height":720}"#,
                "malformed",
            ),
            (
                r#"{"schema":1,"t":0,"seq":-1,"detected":false,"f":700,"width":1280,"height":720}"#,
                "malformed",
            ),
            (
                r#"{"schema":1,"t":0,"seq":1,"detected":false,"f":0,"width":1280,"height":720}"#,
                "`f`",
            ),
        ];
        for (text, needle) in cases {
            let e = decode_pixels(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
        let big = vec![b' '; MAX_PAYLOAD_BYTES + 1];
        assert!(matches!(decode_pixels(&big), Err(WireError::TooLarge { .. })));
        let mut s = state();
        s.altitude = 0.0;
        assert!(decode_state(&encode(&s)).unwrap_err().to_string().contains("altitude"));
        let mut s = state();
        s.roll = f64::NAN; // serialises as null: a type error naming nothing but refused
        assert!(decode_state(&encode(&s)).is_err());
        assert!(s.validate().unwrap_err().to_string().contains("roll"));
        let mut s = state();
        s.gimbal_control = Some("yielded".to_owned());
        assert_eq!(
            decode_state(&encode(&s)).unwrap().gimbal_control.as_deref(),
            Some("yielded")
        );
        s.gimbal_control = Some("mine".to_owned());
        assert!(
            decode_state(&encode(&s))
                .unwrap_err()
                .to_string()
                .contains("gimbal_control")
        );
    }

    #[test]
    fn config_patch_must_be_an_object() {
        assert!(decode_config_patch(b"[1]").is_err());
        assert_eq!(decode_config_patch(br#"{"mpc":{"n_max":3}}"#).unwrap().len(), 1);
    }

    /// serde_json's default float parser is within one ulp, not exact: compare
    /// two messages field by field with a relative tolerance of 1e-14.
    fn same<T: Serialize>(a: &T, b: &T) -> bool {
        fn eq(a: &serde_json::Value, b: &serde_json::Value) -> bool {
            use serde_json::Value as V;
            match (a, b) {
                (V::Number(x), V::Number(y)) => match (x.as_f64(), y.as_f64()) {
                    (Some(x), Some(y)) => (x - y).abs() <= 1e-14 * x.abs().max(y.abs()),
                    _ => x == y,
                },
                (V::Object(x), V::Object(y)) => {
                    x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| eq(v, w)))
                }
                (V::Array(x), V::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(v, w)| eq(v, w)),
                _ => a == b,
            }
        }
        match (serde_json::to_value(a), serde_json::to_value(b)) {
            (Ok(x), Ok(y)) => eq(&x, &y),
            _ => false,
        }
    }

    fn finite(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
        lo..hi
    }

    proptest! {
        #[test]
        fn pixels_round_trip(t in finite(-1e6, 1e6), seq in any::<u64>(), det in any::<bool>(),
                             u in finite(-640.0, 640.0), v in finite(-360.0, 360.0)) {
            let m = Pixels { schema: 1, t, seq, detected: det, u: det.then_some(u), v: det.then_some(v),
                             f: 700.0, width: 1280, height: 720 };
            let back = decode_pixels(&encode(&m)).unwrap();
            prop_assert!(same(&back, &m), "{:?} vs {:?}", back, m);
        }

        #[test]
        fn state_round_trip(t in finite(-1e6, 1e6), roll in finite(-1.4, 1.4), yaw in finite(-100.0, 100.0),
                            tilt in finite(-1.6, 1.6), alt in finite(1.0, 5000.0), x in proptest::option::of(finite(-1e6, 1e6)),
                            fs in proptest::option::of(any::<bool>())) {
            let m = State { schema: 1, t, roll, pitch: roll / 2.0, yaw, pan: -yaw, tilt, airspeed: 16.0,
                            altitude: alt, x, y: x, target_x: None, target_y: x, failsafe: fs,
                            ground_vx: x.map(|v| v / 1e5), ground_vy: x.map(|v| -v / 1e5), wind_x: None, wind_y: None,
                            cmd_seq: None, cmd_station: None, cmd_term: None, cmds_refused: fs.map(u64::from), cmd_refusal: None,
                            gimbal_control: fs.map(|f| if f { "yielded" } else { "held" }.to_owned()), rate_limits: None };
            let back = decode_state(&encode(&m)).unwrap();
            prop_assert!(same(&back, &m), "{:?} vs {:?}", back, m);
        }

        #[test]
        fn cmd_round_trip(t in finite(0.0, 1e6), seq in any::<u64>(), r in finite(-10.0, 10.0), ms in 1u32..60_000) {
            let m = Cmd { schema: 1, t, seq, yaw_rate: r, pan_rate: -r, tilt_rate: r / 3.0, mode: Mode::J1, valid_ms: ms,
                           station: "ground".into(), term: seq / 2 };
            let back = decode_cmd(&encode(&m)).unwrap();
            prop_assert!(same(&back, &m), "{:?} vs {:?}", back, m);
        }

        #[test]
        fn status_round_trip(t in finite(0.0, 1e6), g1 in proptest::option::of(finite(-10.0, 10.0)), n1 in proptest::option::of(0u32..100)) {
            let m = Status { schema: 1, t, mode: Mode::Jg, n1, g1, range_m: g1.map(f64::abs), range_limit_m: 100.0,
                             yaw_rate: 0.1, pan_rate: 0.2, tilt_rate: -0.3, solve_us: 120.0, solver: "converged".into(), rejected: 3 };
            let back = decode_status(&encode(&m)).unwrap();
            prop_assert!(same(&back, &m), "{:?} vs {:?}", back, m);
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let _ = decode_pixels(&bytes);
            let _ = decode_state(&bytes);
            let _ = decode_cmd(&bytes);
            let _ = decode_config_patch(&bytes);
        }
    }
}
