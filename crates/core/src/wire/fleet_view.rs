//! The fleet view's shapes on the wire: what the `PREFIX/fleet` and
//! `PREFIX/uav/<id>/config` queryables reply, and what the dashboard and
//! the recording carry of each vehicle ([`Sample`], [`VehicleSummary`]) and
//! of the station ([`StationSummary`]). Plain serde types; the topics'
//! messages and their decoding are `messages`'.

use super::messages::Status;
use super::refusal::AutopilotRefusal;
use serde::{Deserialize, Serialize};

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
    /// Requests the vehicle's autopilot refused, as the vehicle reports
    /// them (`state.autopilot_refused`; 0 when it reports none).
    #[serde(default)]
    pub autopilot_refused: u64,
    /// The last of them, as the vehicle reports it
    /// (`state.autopilot_refusal`).
    // Boxed: most vehicles have none, and the summary travels in every
    // live event.
    #[serde(default)]
    pub autopilot_refusal: Option<Box<AutopilotRefusal>>,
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

/// The reply of the `PREFIX/fleet` queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FleetReply {
    /// Always [`SCHEMA`](crate::wire::SCHEMA).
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
    /// Always [`SCHEMA`](crate::wire::SCHEMA).
    pub schema: u32,
    /// The vehicle id.
    pub id: String,
    /// The controller method.
    pub method: String,
    /// The controller parameters in force (as `config/default.toml`).
    #[schemars(with = "serde_json::Map<String, serde_json::Value>")]
    pub params: crate::config::Params,
}
