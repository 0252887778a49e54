//! Scenario files: what the truth simulator flies, parsed strictly and
//! validated into a [`Scenario`].
//!
//! A scenario is a TOML file in `config/scenarios/` (see
//! `docs/REPRODUCTION.md` for every key, its unit and its default). It sets
//! the controller parameters it needs (`[params]`, any subset of
//! `config/default.toml`), the UAV's initial state and truth dynamics, the
//! gimbal's and camera's truth behaviour, the sensor and calibration errors,
//! and the target's scripted motion as piecewise segments. Parsing is strict
//! (`deny_unknown_fields`); [`ScenarioSpec::validate`] names the first bad
//! field by its TOML path.
//!
//! This module owns no state and no randomness; it reads only the file the
//! caller names (or the shipped one of that name). It must not touch the
//! controller's internals or any network.

use crate::config::{ConfigError, Params};
use crate::sim::wind::WindSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A scenario problem, naming the file or the field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// No file of that name was found.
    #[error("no scenario `{name}`: looked for {searched}")]
    NotFound {
        /// The name asked for.
        name: String,
        /// The paths tried.
        searched: String,
    },
    /// The file cannot be read.
    #[error("cannot read scenario {path}: {message}")]
    Read {
        /// The path.
        path: String,
        /// The OS error.
        message: String,
    },
    /// The text is not valid TOML for a scenario (the message names the key).
    #[error("cannot parse scenario {origin}: {message}")]
    Parse {
        /// Where the text came from.
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// A value is out of its admissible range.
    #[error("invalid scenario field `{field}`: {reason}")]
    Invalid {
        /// TOML path of the field, e.g. `target.segments[1].duration_s`.
        field: String,
        /// Why it is rejected.
        reason: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// The UAV's initial state and truth dynamics (Eq. 1 with a first-order yaw
/// lag, a coordinated-turn bank and optional steady wind). World frame ENU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UavTruth {
    /// Initial position `[x, y]`, metres, ENU. The paper's: `(-85, 0)`.
    pub position_m: [f64; 2],
    /// Initial heading `psi`, radians, counter-clockwise from east. The
    /// paper's: `pi/2` (north).
    pub yaw_rad: f64,
    /// True airspeed, m/s; `None` takes `params.uav.airspeed_mps`.
    pub airspeed_mps: Option<f64>,
    /// True altitude above the target's ground, metres; `None` takes
    /// `params.uav.altitude_m`.
    pub altitude_m: Option<f64>,
    /// Time constant of the yaw-rate response to the command, seconds.
    pub yaw_lag_s: f64,
    /// The airframe's physical yaw-rate limit, rad/s; `None` takes
    /// `params.uav.yaw_rate_max`.
    pub yaw_rate_limit: Option<f64>,
    /// Steady wind `[east, north]` (ENU m/s, the direction it blows
    /// towards), added to the ground velocity. Kept for older scenario
    /// files: the `[wind]` table says the same with a speed and a bearing
    /// and adds a veer, a strengthening and gusts; a file may set one or the
    /// other, not both.
    pub wind_mps: [f64; 2],
}

impl Default for UavTruth {
    fn default() -> Self {
        Self {
            position_m: [-85.0, 0.0],
            yaw_rad: std::f64::consts::FRAC_PI_2,
            airspeed_mps: None,
            altitude_m: None,
            yaw_lag_s: 0.3,
            yaw_rate_limit: None,
            wind_mps: [0.0, 0.0],
        }
    }
}

/// The pan-tilt unit's truth behaviour (Eq. 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GimbalTruth {
    /// Initial `[pan, tilt]`, radians; `None` points the camera at the
    /// target's initial position (tilt clamped to the range).
    pub initial_rad: Option<[f64; 2]>,
    /// Delay from a command's arrival to the gimbal acting on it, seconds.
    pub delay_s: f64,
    /// Pan rate limit of the hardware, rad/s.
    pub pan_rate_max: f64,
    /// Tilt rate limit of the hardware, rad/s.
    pub tilt_rate_max: f64,
    /// Mechanical tilt stops `[min, max]`, radians (the paper's `[-1.55, 0.17]`).
    pub tilt_range_rad: [f64; 2],
}

impl Default for GimbalTruth {
    fn default() -> Self {
        Self {
            initial_rad: None,
            delay_s: 0.05,
            pan_rate_max: 1.5,
            tilt_rate_max: 1.5,
            tilt_range_rad: [-1.55, 0.17],
        }
    }
}

/// The camera and detector's truth behaviour. Image size and the nominal
/// focal length come from `params.camera`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraTruth {
    /// Detection rate, frames per second (the paper's YOLOv7-tiny: 16).
    pub rate_hz: f64,
    /// Delay from capture to delivery of a detection, seconds.
    pub latency_s: f64,
    /// Standard deviation of the detected centre, pixels, per axis.
    pub pixel_noise_px: f64,
    /// Probability that a visible target is not detected in a frame.
    pub dropout_prob: f64,
    /// Calibration error of the focal length, as a fraction: the truth
    /// camera's `f` is `params.camera.focal_px * (1 + focal_error)`, while
    /// the controller uses the nominal `f`.
    pub focal_error: f64,
}

impl Default for CameraTruth {
    fn default() -> Self {
        Self {
            rate_hz: 16.0,
            latency_s: 0.06,
            pixel_noise_px: 2.0,
            dropout_prob: 0.03,
            focal_error: 0.02,
        }
    }
}

/// The radio link between the vehicle and the station: spans of simulated
/// time in which nothing the vehicle sends reaches the station (its states
/// and frames are lost, so no command answers them; the simulated vehicle
/// flies on with the last command it applied, as the world models no
/// failsafe). Default: no outage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LinkTruth {
    /// `[start, end]` of each outage, seconds of simulated time (at the
    /// frame's delivery).
    pub outages_s: Vec<[f64; 2]>,
}

impl LinkTruth {
    /// Whether what the vehicle sends at `t` reaches the station.
    pub fn up_at(&self, t: f64) -> bool {
        !self.outages_s.iter().any(|[a, b]| t >= *a && t < *b)
    }
}

/// Sensor and calibration errors, applied equally to every method.
/// Defaults from real hardware: see `docs/REPRODUCTION.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorErrors {
    /// White noise on `[roll, pitch, yaw]`, radians (1 sigma).
    pub attitude_noise_rad: [f64; 3],
    /// Constant bias on `[roll, pitch, yaw]`, radians.
    pub attitude_bias_rad: [f64; 3],
    /// Constant encoder bias on `[pan, tilt]`, radians.
    pub gimbal_bias_rad: [f64; 2],
    /// White noise on each GPS axis, metres (1 sigma).
    pub gps_noise_m: f64,
    /// Slowly wandering GPS error (first-order Gauss-Markov), metres (1 sigma per axis).
    pub gps_drift_m: f64,
    /// Correlation time of the GPS drift, seconds.
    pub gps_drift_time_s: f64,
    /// White noise on the airspeed, m/s (1 sigma).
    pub airspeed_noise_mps: f64,
    /// White noise on the altitude, metres (1 sigma).
    pub altitude_noise_m: f64,
    /// Whether the vehicle reports its ground velocity (GNSS/INS) in its
    /// state and observations.
    pub ground_velocity: bool,
    /// White noise on each ground-velocity axis, m/s (1 sigma).
    pub ground_velocity_noise_mps: f64,
    /// Whether the autopilot reports its own wind estimate.
    pub wind_estimate: bool,
    /// The autopilot's wind estimate lags the true air-mass velocity with
    /// this time constant, seconds.
    pub wind_estimate_lag_s: f64,
    /// White noise on each axis of the autopilot's wind estimate, m/s (1 sigma).
    pub wind_estimate_noise_mps: f64,
}

impl Default for SensorErrors {
    fn default() -> Self {
        Self {
            attitude_noise_rad: [0.0035, 0.0035, 0.0087],
            attitude_bias_rad: [0.0087, -0.0052, 0.0175],
            gimbal_bias_rad: [0.0087, -0.0087],
            gps_noise_m: 0.5,
            gps_drift_m: 1.5,
            gps_drift_time_s: 60.0,
            airspeed_noise_mps: 0.3,
            altitude_noise_m: 0.3,
            ground_velocity: false,
            ground_velocity_noise_mps: 0.1,
            wind_estimate: false,
            wind_estimate_lag_s: 5.0,
            wind_estimate_noise_mps: 0.3,
        }
    }
}

impl SensorErrors {
    /// No errors at all: perfect sensors and calibration.
    pub fn none() -> Self {
        Self {
            attitude_noise_rad: [0.0; 3],
            attitude_bias_rad: [0.0; 3],
            gimbal_bias_rad: [0.0; 2],
            gps_noise_m: 0.0,
            gps_drift_m: 0.0,
            gps_drift_time_s: 60.0,
            airspeed_noise_mps: 0.0,
            altitude_noise_m: 0.0,
            ground_velocity_noise_mps: 0.0,
            wind_estimate_noise_mps: 0.0,
            ..Self::default()
        }
    }
}

/// One piece of the target's scripted motion: for `duration_s` seconds its
/// speed goes linearly from `speed_mps` to `speed_end_mps` (or stays at
/// `speed_mps`) while it turns at `turn_rate_radps` (positive
/// counter-clockwise, ENU).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Length of the segment, seconds.
    pub duration_s: f64,
    /// Ground speed at the segment's start, m/s.
    pub speed_mps: f64,
    /// Ground speed at the segment's end, m/s; `None` holds `speed_mps`.
    #[serde(default)]
    pub speed_end_mps: Option<f64>,
    /// Turn rate, rad/s, positive counter-clockwise.
    #[serde(default)]
    pub turn_rate_radps: f64,
}

/// The target's scripted motion. After the last segment the target keeps
/// that segment's final speed and turn rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetScript {
    /// Initial position `[x, y]`, metres, ENU (the paper's: the origin).
    #[serde(default)]
    pub position_m: [f64; 2],
    /// Initial heading, radians, counter-clockwise from east.
    #[serde(default)]
    pub heading_rad: f64,
    /// The motion, in order. Empty means a static target.
    #[serde(default)]
    pub segments: Vec<Segment>,
}

impl TargetScript {
    /// Speed (m/s) and turn rate (rad/s) at time `t` seconds.
    pub fn motion_at(&self, t: f64) -> (f64, f64) {
        let mut t0 = 0.0;
        for s in &self.segments {
            if t < t0 + s.duration_s {
                let frac = ((t - t0) / s.duration_s).clamp(0.0, 1.0);
                let end = s.speed_end_mps.unwrap_or(s.speed_mps);
                return (s.speed_mps + frac * (end - s.speed_mps), s.turn_rate_radps);
            }
            t0 += s.duration_s;
        }
        match self.segments.last() {
            Some(s) => (s.speed_end_mps.unwrap_or(s.speed_mps), s.turn_rate_radps),
            None => (0.0, 0.0),
        }
    }

    /// Multiply every speed by `factor` (for sensitivity sweeps).
    pub fn scale_speed(&mut self, factor: f64) {
        for s in &mut self.segments {
            s.speed_mps *= factor;
            s.speed_end_mps = s.speed_end_mps.map(|v| v * factor);
        }
    }
}

/// A scenario as written in its TOML file, before validation. Every field
/// is public so sweeps can derive variants; [`Scenario::from_spec`]
/// validates them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// The scenario's name (defaults to the file stem).
    #[serde(default)]
    pub name: String,
    /// One paragraph: what it reproduces.
    #[serde(default)]
    pub description: String,
    /// Simulated duration, seconds.
    pub duration_s: f64,
    /// The controller parameters the scenario sets (any subset).
    #[serde(default)]
    pub params: Params,
    /// The UAV truth.
    #[serde(default)]
    pub uav: UavTruth,
    /// The gimbal truth.
    #[serde(default)]
    pub gimbal: GimbalTruth,
    /// The camera truth.
    #[serde(default)]
    pub camera: CameraTruth,
    /// Sensor and calibration errors.
    #[serde(default)]
    pub sensors: SensorErrors,
    /// The wind: mean, veer, strengthening and gusts (`sim::wind`).
    #[serde(default)]
    pub wind: WindSpec,
    /// The link's outages.
    #[serde(default)]
    pub link: LinkTruth,
    /// The target's scripted motion.
    pub target: TargetScript,
}

fn finite(field: &str, x: f64) -> Result<(), ScenarioError> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(invalid(field, format!("must be a finite number, got {x}")))
    }
}

fn in_range(field: &str, x: f64, lo: f64, hi: f64, unit: &str) -> Result<(), ScenarioError> {
    if x.is_finite() && x >= lo && x <= hi {
        Ok(())
    } else {
        Err(invalid(field, format!("must be in [{lo}, {hi}] {unit}, got {x}")))
    }
}

fn positive(field: &str, x: f64, hi: f64, unit: &str) -> Result<(), ScenarioError> {
    if x.is_finite() && x > 0.0 && x <= hi {
        Ok(())
    } else {
        Err(invalid(field, format!("must be in (0, {hi}] {unit}, got {x}")))
    }
}

impl ScenarioSpec {
    /// Check every value; the error names the first bad field by its TOML path.
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`].
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.name.is_empty() || self.name.len() > 64 {
            return Err(invalid("name", "must be 1 to 64 characters"));
        }
        positive("duration_s", self.duration_s, 86_400.0, "s")?;
        self.params.validate().map_err(|e| match e {
            ConfigError::Invalid { field, reason } => invalid(format!("params.{field}"), reason),
            other => invalid("params", other.to_string()),
        })?;
        self.check_uav()?;
        self.check_wind()?;
        self.check_gimbal()?;
        self.check_camera()?;
        self.check_link()?;
        self.check_sensors()?;
        self.check_target()
    }

    /// The UAV's airspeed: the scenario's, else the parameters'.
    fn airspeed_mps(&self) -> f64 {
        self.uav.airspeed_mps.unwrap_or(self.params.uav.airspeed_mps)
    }

    /// The `[uav]` table: start, airspeed, altitude, lag, the steady wind.
    fn check_uav(&self) -> Result<(), ScenarioError> {
        let u = &self.uav;
        for (i, x) in u.position_m.iter().enumerate() {
            in_range(&format!("uav.position_m[{i}]"), *x, -1e6, 1e6, "m")?;
        }
        finite("uav.yaw_rad", u.yaw_rad)?;
        if let Some(v) = u.airspeed_mps {
            positive("uav.airspeed_mps", v, 100.0, "m/s")?;
        }
        if let Some(h) = u.altitude_m {
            in_range("uav.altitude_m", h, 1.0, 5000.0, "m")?;
        }
        in_range("uav.yaw_lag_s", u.yaw_lag_s, 0.0, 10.0, "s")?;
        if let Some(r) = u.yaw_rate_limit {
            positive("uav.yaw_rate_limit", r, 5.0, "rad/s")?;
        }
        for (i, w) in u.wind_mps.iter().enumerate() {
            in_range(&format!("uav.wind_mps[{i}]"), *w, -50.0, 50.0, "m/s")?;
        }
        let airspeed = self.airspeed_mps();
        if u.wind_mps[0].hypot(u.wind_mps[1]) >= airspeed {
            return Err(invalid("uav.wind_mps", "the wind must be slower than the airspeed"));
        }
        Ok(())
    }

    /// The `[wind]` table: slower than the airspeed throughout, and not beside `uav.wind_mps`.
    fn check_wind(&self) -> Result<(), ScenarioError> {
        let u = &self.uav;
        let airspeed = self.airspeed_mps();
        let w = &self.wind;
        in_range("wind.speed_mps", w.speed_mps, 0.0, 40.0, "m/s")?;
        in_range("wind.from_deg", w.from_deg, -360.0, 360.0, "deg")?;
        in_range("wind.veer_deg", w.veer_deg, -360.0, 360.0, "deg")?;
        in_range("wind.strengthen_mps", w.strengthen_mps, -40.0, 40.0, "m/s")?;
        let end = w.speed_mps + w.strengthen_mps;
        if end < 0.0 {
            return Err(invalid(
                "wind.strengthen_mps",
                format!("the mean speed would end at {end} m/s, below zero"),
            ));
        }
        if w.speed_mps.max(end) >= airspeed {
            return Err(invalid(
                "wind.speed_mps",
                format!("the mean wind must stay slower than the airspeed ({airspeed} m/s)"),
            ));
        }
        if !w.is_calm() && (u.wind_mps[0] != 0.0 || u.wind_mps[1] != 0.0) {
            return Err(invalid(
                "uav.wind_mps",
                "set the wind in the [wind] table or in uav.wind_mps, not both",
            ));
        }
        Ok(())
    }

    /// The `[gimbal]` table.
    fn check_gimbal(&self) -> Result<(), ScenarioError> {
        let g = &self.gimbal;
        if let Some([pan, tilt]) = g.initial_rad {
            finite("gimbal.initial_rad[0]", pan)?;
            in_range(
                "gimbal.initial_rad[1]",
                tilt,
                g.tilt_range_rad[0],
                g.tilt_range_rad[1],
                "rad",
            )?;
        }
        in_range("gimbal.delay_s", g.delay_s, 0.0, 2.0, "s")?;
        positive("gimbal.pan_rate_max", g.pan_rate_max, 20.0, "rad/s")?;
        positive("gimbal.tilt_rate_max", g.tilt_rate_max, 20.0, "rad/s")?;
        let [lo, hi] = g.tilt_range_rad;
        in_range("gimbal.tilt_range_rad[0]", lo, -1.55, 1.55, "rad")?;
        in_range("gimbal.tilt_range_rad[1]", hi, -1.55, 1.55, "rad")?;
        if lo >= hi {
            return Err(invalid(
                "gimbal.tilt_range_rad",
                "the minimum must be below the maximum",
            ));
        }
        Ok(())
    }

    /// The `[camera]` table.
    fn check_camera(&self) -> Result<(), ScenarioError> {
        let c = &self.camera;
        in_range("camera.rate_hz", c.rate_hz, 0.5, 200.0, "Hz")?;
        in_range("camera.latency_s", c.latency_s, 0.0, 2.0, "s")?;
        in_range("camera.pixel_noise_px", c.pixel_noise_px, 0.0, 100.0, "px")?;
        in_range("camera.dropout_prob", c.dropout_prob, 0.0, 1.0, "")?;
        in_range("camera.focal_error", c.focal_error, -0.5, 0.5, "")?;
        Ok(())
    }

    /// The `[link]` table: each outage `[start, end]`, 0 <= start <= end.
    fn check_link(&self) -> Result<(), ScenarioError> {
        for (i, [a, b]) in self.link.outages_s.iter().enumerate() {
            in_range(&format!("link.outages_s[{i}][0]"), *a, 0.0, 1e6, "s")?;
            in_range(&format!("link.outages_s[{i}][1]"), *b, *a, 1e6, "s")?;
        }
        Ok(())
    }

    /// The `[sensors]` table: noises, biases, drifts, the wind estimate.
    fn check_sensors(&self) -> Result<(), ScenarioError> {
        let s = &self.sensors;
        for (i, x) in s.attitude_noise_rad.iter().enumerate() {
            in_range(&format!("sensors.attitude_noise_rad[{i}]"), *x, 0.0, 0.2, "rad")?;
        }
        for (i, x) in s.attitude_bias_rad.iter().enumerate() {
            in_range(&format!("sensors.attitude_bias_rad[{i}]"), *x, -0.2, 0.2, "rad")?;
        }
        for (i, x) in s.gimbal_bias_rad.iter().enumerate() {
            in_range(&format!("sensors.gimbal_bias_rad[{i}]"), *x, -0.2, 0.2, "rad")?;
        }
        in_range("sensors.gps_noise_m", s.gps_noise_m, 0.0, 100.0, "m")?;
        in_range("sensors.gps_drift_m", s.gps_drift_m, 0.0, 100.0, "m")?;
        positive("sensors.gps_drift_time_s", s.gps_drift_time_s, 1e6, "s")?;
        in_range("sensors.airspeed_noise_mps", s.airspeed_noise_mps, 0.0, 10.0, "m/s")?;
        in_range("sensors.altitude_noise_m", s.altitude_noise_m, 0.0, 20.0, "m")?;
        in_range(
            "sensors.ground_velocity_noise_mps",
            s.ground_velocity_noise_mps,
            0.0,
            10.0,
            "m/s",
        )?;
        in_range("sensors.wind_estimate_lag_s", s.wind_estimate_lag_s, 0.0, 600.0, "s")?;
        in_range(
            "sensors.wind_estimate_noise_mps",
            s.wind_estimate_noise_mps,
            0.0,
            10.0,
            "m/s",
        )?;
        Ok(())
    }

    /// The `[target]` table and its segments.
    fn check_target(&self) -> Result<(), ScenarioError> {
        let t = &self.target;
        for (i, x) in t.position_m.iter().enumerate() {
            in_range(&format!("target.position_m[{i}]"), *x, -1e6, 1e6, "m")?;
        }
        finite("target.heading_rad", t.heading_rad)?;
        if t.segments.len() > 1000 {
            return Err(invalid("target.segments", "at most 1000 segments"));
        }
        for (i, seg) in t.segments.iter().enumerate() {
            positive(
                &format!("target.segments[{i}].duration_s"),
                seg.duration_s,
                86_400.0,
                "s",
            )?;
            in_range(
                &format!("target.segments[{i}].speed_mps"),
                seg.speed_mps,
                0.0,
                60.0,
                "m/s",
            )?;
            if let Some(v) = seg.speed_end_mps {
                in_range(&format!("target.segments[{i}].speed_end_mps"), v, 0.0, 60.0, "m/s")?;
            }
            in_range(
                &format!("target.segments[{i}].turn_rate_radps"),
                seg.turn_rate_radps,
                -3.0,
                3.0,
                "rad/s",
            )?;
        }
        Ok(())
    }
}

/// A parsed, validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    spec: ScenarioSpec,
}

/// The shipped scenarios a fleet flies (the demo's and the fleet bench's
/// vehicles), vehicle `i` taking entry `i`, cycling.
pub const FLEET_SCENARIOS: [&str; 6] = [
    "paper-4.2",
    "paper-4.1",
    "paper-5.4-circle",
    "paper-4.3",
    "paper-5.4-sharp-turn",
    "static",
];

/// The scenario vehicle `i` of a fleet flies ([`FLEET_SCENARIOS`], cycling).
pub fn fleet_scenario(i: usize) -> &'static str {
    FLEET_SCENARIOS[i % FLEET_SCENARIOS.len()]
}

/// The directories searched for a scenario given by name: `config/scenarios`
/// under the working directory, then under the source tree keepsight was
/// built from.
pub fn scenario_dirs() -> Vec<PathBuf> {
    let local = PathBuf::from("config/scenarios");
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
    let same = match (local.canonicalize(), built.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same { vec![local] } else { vec![local, built] }
}

/// The names of the shipped scenarios (file stems in the first directory
/// of [`scenario_dirs`] that exists), sorted.
pub fn shipped_names() -> Vec<String> {
    for dir in scenario_dirs() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut names: Vec<String> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
            .collect();
        names.sort();
        return names;
    }
    Vec::new()
}

impl Scenario {
    /// Load a scenario by name (a file `config/scenarios/NAME.toml`, see
    /// [`scenario_dirs`]) or by path (anything with a `/` or ending in
    /// `.toml`).
    ///
    /// # Errors
    /// [`ScenarioError::NotFound`], `Read`, `Parse` or `Invalid`.
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        let looks_like_path = name_or_path.contains('/') || name_or_path.ends_with(".toml");
        let path = if looks_like_path {
            PathBuf::from(name_or_path)
        } else {
            let candidates: Vec<PathBuf> = scenario_dirs()
                .into_iter()
                .map(|d| d.join(format!("{name_or_path}.toml")))
                .collect();
            match candidates.iter().find(|p| p.is_file()) {
                Some(p) => p.clone(),
                None => {
                    return Err(ScenarioError::NotFound {
                        name: name_or_path.to_owned(),
                        searched: candidates
                            .iter()
                            .map(|p| p.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", "),
                    });
                }
            }
        };
        let text = std::fs::read_to_string(&path).map_err(|e| ScenarioError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Self::from_toml(&text, &path.display().to_string(), &stem)
    }

    /// Parse and validate TOML text; `default_name` names the scenario when
    /// the text does not.
    ///
    /// # Errors
    /// [`ScenarioError::Parse`] naming the key, or `Invalid` naming the field.
    pub fn from_toml(text: &str, origin: &str, default_name: &str) -> Result<Scenario, ScenarioError> {
        let mut spec: ScenarioSpec = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        if spec.name.is_empty() {
            spec.name = default_name.to_owned();
        }
        Self::from_spec(spec)
    }

    /// Validate a spec into a scenario.
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`] naming the field.
    pub fn from_spec(spec: ScenarioSpec) -> Result<Scenario, ScenarioError> {
        spec.validate()?;
        Ok(Scenario { spec })
    }

    /// The scenario's name.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// Simulated duration, seconds.
    pub fn duration_s(&self) -> f64 {
        self.spec.duration_s
    }

    /// The controller parameters the scenario sets (validated).
    pub fn params(&self) -> &Params {
        &self.spec.params
    }

    /// The whole validated spec.
    pub fn spec(&self) -> &ScenarioSpec {
        &self.spec
    }

    /// The truth airspeed, m/s.
    pub fn airspeed_mps(&self) -> f64 {
        self.spec.uav.airspeed_mps.unwrap_or(self.spec.params.uav.airspeed_mps)
    }

    /// The truth altitude, metres.
    pub fn altitude_m(&self) -> f64 {
        self.spec.uav.altitude_m.unwrap_or(self.spec.params.uav.altitude_m)
    }
}

#[cfg(test)]
mod tests;
