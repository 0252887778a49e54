//! The settings of `keepsight onboard` (`config/onboard.toml`): the MAVLink
//! address and autopilot kind, the mode required to command, the roll and
//! rate limits, the camera, the detector input, the vehicle id, the Zenoh
//! session and MAVLink 2 signing. Parsed strictly (an unknown key is an
//! error naming it), then validated; a bad value is refused naming its field.
//!
//! This module owns the settings only: it opens nothing.

use super::autopilot::AutopilotKind;
use super::mount::MountReport;
use super::offboard::Switch;
use crate::session::SessionParams;
use crate::wire::keys::{self, Keys};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A config that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("cannot read {path}: {message}")]
    Read {
        /// The file.
        path: String,
        /// The OS message.
        message: String,
    },
    /// The TOML is malformed or has an unknown or mistyped key (named).
    #[error("cannot parse {path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message, naming the key.
        message: String,
    },
    /// A value is out of its range.
    #[error("invalid onboard setting `{field}`: {reason}")]
    Invalid {
        /// The field, e.g. `limits.roll_max_rad`.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

fn invalid(field: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field,
        reason: reason.into(),
    }
}

/// The roll and rate limits no setpoint ever exceeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest |roll| setpoint, rad (coordinated-turn bank).
    pub roll_max_rad: f64,
    /// Largest |yaw rate| accepted from `cmd` before the roll conversion, rad/s.
    pub yaw_rate_max: f64,
    /// Largest |pan rate| sent to the gimbal, rad/s.
    pub pan_rate_max: f64,
    /// Largest |tilt rate| sent to the gimbal, rad/s.
    pub tilt_rate_max: f64,
    /// Largest |pitch| setpoint of the altitude hold, rad.
    pub pitch_max_rad: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            roll_max_rad: 0.7,
            yaw_rate_max: 0.5,
            pan_rate_max: 1.5,
            tilt_rate_max: 1.5,
            pitch_max_rad: 0.25,
        }
    }
}

/// The camera intrinsics published with every `pixels` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length, pixels.
    pub focal_px: f64,
}

impl Default for Camera {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 720,
            focal_px: 700.0,
        }
    }
}

/// Capture-to-arrival latency assumed for a frame without a capture time,
/// ms: tracker and video pipelines run 50-200 ms behind the exposure (0
/// would pair every frame with a later attitude).
pub const DEFAULT_LATENCY_MS: f64 = 100.0;

/// Which clock a detector's capture time `t` is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectorClock {
    /// Unix time, seconds (e.g. Python's `time.time()` at capture), on the
    /// same host or a synchronised one.
    Unix,
    /// `t` is ignored: the capture is the arrival minus `latency_ms`.
    Arrival,
}

/// The detector input: JSON lines over UDP (`docs/ONBOARD.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Detector {
    /// UDP address the bridge binds for the detector's datagrams.
    pub bind: String,
    /// Boxes below this confidence are ignored; none left is "no detection".
    pub min_confidence: f64,
    /// The clock of the detector's `t`.
    pub clock: DetectorClock,
    /// With `clock = "arrival"`: capture-to-arrival latency, milliseconds.
    pub latency_ms: f64,
}

impl Default for Detector {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1:14600".to_owned(),
            min_confidence: 0.5,
            clock: DetectorClock::Unix,
            latency_ms: DEFAULT_LATENCY_MS,
        }
    }
}

/// Which gimbal-manager message carries the pan-tilt rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GimbalSetpoint {
    /// By autopilot: PX4 `set_attitude`, ArduPilot `set_pitchyaw`.
    Auto,
    /// GIMBAL_MANAGER_SET_ATTITUDE (282): NaN quaternion and angular rates
    /// (PX4's MAVLink receiver forwards this one, not SET_PITCHYAW, to its
    /// gimbal module).
    SetAttitude,
    /// GIMBAL_MANAGER_SET_PITCHYAW (287): NaN angles, pitch and yaw rates.
    SetPitchyaw,
}

/// The gimbal protocol v2 settings (`docs/ONBOARD.md`, Gimbal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gimbal {
    /// Take primary control with MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE and send
    /// rates only while GIMBAL_MANAGER_STATUS names this bridge; yield while
    /// another component holds it. Off: stream without asking (a gimbal
    /// manager that does not arbitrate).
    pub handshake: bool,
    /// The setpoint message.
    pub setpoint: GimbalSetpoint,
    /// Ask again once nobody holds primary control (a GCS released it).
    pub reclaim: bool,
    /// The gimbal device addressed (0: the manager's primary gimbal).
    pub device_id: u8,
    /// What the mount's GIMBAL_DEVICE_ATTITUDE_STATUS quaternion means
    /// (`onboard::mount`): `auto` (ArduPilot `servo_joints`, PX4 `body`),
    /// `servo_joints`, `body` or `horizon` (the specification's frame).
    pub report: MountReport,
}

impl Default for Gimbal {
    fn default() -> Self {
        Self {
            handshake: true,
            setpoint: GimbalSetpoint::Auto,
            reclaim: true,
            device_id: 0,
            report: MountReport::Auto,
        }
    }
}

/// Where the loss-of-command loiter circles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoiterCentre {
    /// Around the last estimate of the target at `radius_m` (PX4:
    /// MAV_CMD_DO_ORBIT, ArduPlane: MAV_CMD_DO_REPOSITION), or where the
    /// aircraft is when there is no recent estimate.
    Target,
    /// Where the aircraft is: MAV_CMD_DO_SET_MODE to the loiter mode.
    Here,
}

/// The loss-of-command loiter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Loiter {
    /// Around the target or where the aircraft is.
    pub centre: LoiterCentre,
    /// Loiter radius, m: the station's `R_d` (config/default.toml).
    pub radius_m: f64,
    /// Circle clockwise seen from above, as keepsight's guidance does.
    pub clockwise: bool,
    /// A target estimate older than this is not used, s.
    pub max_estimate_age_s: f64,
    /// A lapse of the station's commands shorter than this is bridged: the
    /// last setpoint keeps streaming and the loiter is asked only if no
    /// command came within it, s (0: at the lapse).
    pub grace_s: f64,
    /// PX4: point the camera at the orbit's centre (DO_SET_ROI_LOCATION)
    /// instead of holding it still, so that a station that comes back sees
    /// the target.
    pub roi: bool,
}

impl Default for Loiter {
    fn default() -> Self {
        Self {
            centre: LoiterCentre::Target,
            radius_m: 70.0,
            clockwise: true,
            max_estimate_age_s: 10.0,
            grace_s: 0.0,
            roi: false,
        }
    }
}

/// PX4's OFFBOARD entry and guidance (`onboard::offboard`,
/// `docs/ONBOARD.md`, PX4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Px4 {
    /// Who switches into OFFBOARD: the bridge, once commands are in force
    /// and its setpoints have flowed, or the pilot.
    pub switch: Switch,
    /// The modes the bridge takes OFFBOARD from (names as `command_mode`):
    /// never a mode the pilot flies by hand, or a failsafe's.
    pub take_from: Vec<String>,
    /// How this PX4 reads the sign of the setpoint's acceleration.
    pub curvature: Curvature,
    /// The farthest above or below the aircraft a path setpoint's altitude
    /// is asked, m: below PX4's NAV_FW_ALT_RAD (10 m by default), beyond
    /// which PX4 drops the path and loiters to the altitude
    /// (`setpoints::PathFrom::alt_window_m`).
    pub altitude_window_m: f64,
}

impl Default for Px4 {
    fn default() -> Self {
        Self {
            switch: Switch::Bridge,
            take_from: vec!["AUTO.LOITER".to_owned()],
            curvature: Curvature::Reversed,
            altitude_window_m: 8.0,
        }
    }
}

/// Who holds altitude and airspeed while the bridge steers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Longitudinal {
    /// By autopilot: `autopilot` for both.
    Auto,
    /// The autopilot's own speed and height controller (TECS). ArduPlane
    /// (GUIDED): a roll-only attitude target plus
    /// MAV_CMD_GUIDED_CHANGE_ALTITUDE and _SPEED. PX4 (OFFBOARD):
    /// SET_POSITION_TARGET_GLOBAL_INT, a path PX4's guidance follows with
    /// TECS on (`setpoints::Shaper::path`).
    Autopilot,
    /// The bridge's proportional pitch hold and `cruise_thrust` in the
    /// attitude target (ArduPlane only: PX4's attitude offboard turns TECS
    /// off on a fixed wing).
    Bridge,
}

/// How the bridge guides the aircraft.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Guidance {
    /// Altitude and airspeed hold.
    pub longitudinal: Longitudinal,
    /// Airspeed held by the autopilot, m/s; absent: the airspeed when
    /// commanding began.
    pub airspeed_m_s: Option<f64>,
    /// GUIDED_CHANGE_* are repeated this often while commanding, s (ArduPlane
    /// ignores a repeat of the same value).
    pub resend_s: f64,
}

impl Default for Guidance {
    fn default() -> Self {
        Self {
            longitudinal: Longitudinal::Auto,
            airspeed_m_s: None,
            resend_s: 1.0,
        }
    }
}

/// Where `pixels` come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PixelSource {
    /// The JSON-lines detector (`[detector]`).
    Detector,
    /// CAMERA_TRACKING_IMAGE_STATUS of a tracking camera (MAVLink camera
    /// protocol).
    Camera,
    /// Both: whichever frame arrives (frames kept in time order).
    Both,
}

/// The MAVLink camera tracking input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tracking {
    /// The pixel source.
    pub source: PixelSource,
    /// The camera's MAVLink component id (100: MAV_COMP_ID_CAMERA).
    pub camera_component: u8,
    /// CAMERA_TRACKING_IMAGE_STATUS rate asked of the camera, Hz.
    pub rate_hz: f64,
    /// Capture-to-arrival latency of a tracking message (it carries no
    /// capture time), milliseconds.
    pub latency_ms: f64,
}

impl Default for Tracking {
    fn default() -> Self {
        Self {
            source: PixelSource::Detector,
            camera_component: 100,
            rate_hz: 20.0,
            latency_ms: DEFAULT_LATENCY_MS,
        }
    }
}

/// TIMESYNC with the autopilot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timesync {
    /// Send TIMESYNC requests; the answers set the clock offset.
    pub enabled: bool,
    /// Request rate, Hz.
    pub rate_hz: f64,
}

impl Default for Timesync {
    fn default() -> Self {
        Self {
            enabled: true,
            rate_hz: 1.0,
        }
    }
}

/// MAVLink 2 message signing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Signing {
    /// The 32-byte secret key as 64 hex digits.
    pub key_hex: Option<String>,
    /// A file holding the key as 64 hex digits (relative to the config file).
    pub key_file: Option<PathBuf>,
    /// The link id stamped on signed messages (0-255).
    pub link_id: u8,
    /// Accept unsigned messages from the autopilot (off: only signed ones).
    pub allow_unsigned: bool,
}

/// Everything `keepsight onboard --config FILE` needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnboardConfig {
    /// The vehicle id on the bus: one key chunk.
    pub id: String,
    /// Key prefix.
    pub prefix: String,
    /// MAVLink address: `udpin:HOST:PORT`, `udpout:HOST:PORT` or
    /// `serial:DEVICE:BAUD`.
    pub mavlink: String,
    /// PX4 or ArduPilot Plane.
    pub autopilot: AutopilotKind,
    /// The flight mode in which the bridge commands (`OFFBOARD` for PX4,
    /// `GUIDED` for ArduPlane; see `docs/ONBOARD.md` for the names known).
    pub command_mode: String,
    /// Setpoint streaming rate, Hz (PX4 needs at least 2).
    pub setpoint_rate_hz: f64,
    /// Rate asked of the autopilot for ATTITUDE and the gimbal status, Hz.
    pub attitude_rate_hz: f64,
    /// Rate asked for VFR_HUD and the position messages, Hz.
    pub position_rate_hz: f64,
    /// Thrust of the attitude setpoint, 0..1 (the cruise throttle).
    pub cruise_thrust: f64,
    /// Altitude-hold gain: pitch setpoint per metre of altitude error, rad/m.
    pub altitude_gain: f64,
    /// Height of the target's ground above the home position, metres
    /// (altitude above the target = relative altitude - this).
    pub ground_above_home_m: f64,
    /// Our MAVLink system id.
    pub system_id: u8,
    /// Our MAVLink component id (191: onboard computer).
    pub component_id: u8,
    /// Limits.
    pub limits: Limits,
    /// Camera intrinsics.
    pub camera: Camera,
    /// Detector input.
    pub detector: Detector,
    /// Gimbal protocol v2.
    pub gimbal: Gimbal,
    /// The loss-of-command loiter.
    pub loiter: Loiter,
    /// Altitude and airspeed.
    pub guidance: Guidance,
    /// PX4's OFFBOARD entry and guidance.
    pub px4: Px4,
    /// The camera tracking input.
    pub tracking: Tracking,
    /// TIMESYNC.
    pub timesync: Timesync,
    /// MAVLink 2 signing; absent: unsigned.
    pub signing: Option<Signing>,
    /// The Zenoh session (same shape as the station's `[zenoh]`).
    pub zenoh: SessionParams,
}

impl Default for OnboardConfig {
    fn default() -> Self {
        Self {
            id: "uav1".to_owned(),
            prefix: keys::DEFAULT_PREFIX.to_owned(),
            mavlink: "udpin:127.0.0.1:14550".to_owned(),
            autopilot: AutopilotKind::Px4,
            command_mode: "OFFBOARD".to_owned(),
            setpoint_rate_hz: 20.0,
            attitude_rate_hz: 50.0,
            position_rate_hz: 10.0,
            cruise_thrust: 0.5,
            altitude_gain: 0.02,
            ground_above_home_m: 0.0,
            system_id: 1,
            component_id: 191,
            limits: Limits::default(),
            camera: Camera::default(),
            detector: Detector::default(),
            gimbal: Gimbal::default(),
            loiter: Loiter::default(),
            guidance: Guidance::default(),
            px4: Px4::default(),
            tracking: Tracking::default(),
            timesync: Timesync::default(),
            signing: None,
            zenoh: SessionParams::connecting_to(crate::session::DEFAULT_ENDPOINT),
        }
    }
}

fn finite_in(field: &'static str, x: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if x.is_finite() && (lo..=hi).contains(&x) {
        Ok(())
    } else {
        Err(invalid(field, format!("{x} is not in [{lo}, {hi}]")))
    }
}

/// Parse 64 hex digits into a 32-byte key.
///
/// # Errors
/// [`ConfigError::Invalid`] naming `field`.
pub fn parse_key(field: &'static str, text: &str) -> Result<[u8; 32], ConfigError> {
    let t = text.trim();
    if t.len() != 64 || !t.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(invalid(field, "must be 64 hex digits (a 32-byte key)"));
    }
    let mut key = [0u8; 32];
    for (i, k) in key.iter_mut().enumerate() {
        let byte = t.get(2 * i..2 * i + 2).unwrap_or("00");
        *k = u8::from_str_radix(byte, 16).map_err(|_| invalid(field, "must be hex digits"))?;
    }
    Ok(key)
}

impl OnboardConfig {
    /// Load, resolve paths relative to the file, and validate.
    ///
    /// # Errors
    /// A [`ConfigError`] naming the file or the field.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let mut c = Self::from_toml(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse {
                path: path.display().to_string(),
                message,
            },
            other => other,
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        if let Some(s) = c.signing.as_mut() {
            if let Some(f) = s.key_file.as_mut() {
                if f.is_relative() {
                    *f = dir.join(&*f);
                }
            }
        }
        if let Some(f) = c.zenoh.config_file.as_mut() {
            if f.is_relative() {
                *f = dir.join(&*f);
            }
        }
        c.validate()?;
        Ok(c)
    }

    /// Parse TOML text (no path resolution, no validation).
    ///
    /// # Errors
    /// [`ConfigError::Parse`] naming the key.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: "<text>".to_owned(),
            message: e.to_string(),
        })
    }

    /// Check every value; the error names the field.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`].
    pub fn validate(&self) -> Result<(), ConfigError> {
        keys::validate_id(&self.id).map_err(|e| invalid("id", e.to_string()))?;
        Keys::new(&self.prefix).map_err(|e| invalid("prefix", e.to_string()))?;
        let addr_ok = ["udpin:", "udpout:", "serial:"]
            .iter()
            .any(|p| self.mavlink.strip_prefix(p).is_some_and(|rest| rest.contains(':')));
        if !addr_ok {
            return Err(invalid(
                "mavlink",
                format!(
                    "`{}` is not udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE:BAUD",
                    self.mavlink
                ),
            ));
        }
        super::autopilot::custom_mode(self.autopilot, &self.command_mode).ok_or_else(|| {
            invalid(
                "command_mode",
                format!(
                    "`{}` is not a {:?} mode this bridge knows",
                    self.command_mode, self.autopilot
                ),
            )
        })?;
        let min_rate = if self.autopilot == AutopilotKind::Px4 { 2.0 } else { 1.0 };
        finite_in("setpoint_rate_hz", self.setpoint_rate_hz, min_rate, 100.0)?;
        finite_in("attitude_rate_hz", self.attitude_rate_hz, 20.0, 200.0)?;
        finite_in("position_rate_hz", self.position_rate_hz, 1.0, 100.0)?;
        finite_in("cruise_thrust", self.cruise_thrust, 0.0, 1.0)?;
        finite_in("altitude_gain", self.altitude_gain, 0.0, 1.0)?;
        finite_in("ground_above_home_m", self.ground_above_home_m, -1e4, 1e4)?;
        if self.system_id == 0 {
            return Err(invalid("system_id", "must be 1-255"));
        }
        let l = &self.limits;
        finite_in("limits.roll_max_rad", l.roll_max_rad, 0.0, 1.2)?;
        finite_in("limits.yaw_rate_max", l.yaw_rate_max, 0.0, 5.0)?;
        finite_in("limits.pan_rate_max", l.pan_rate_max, 0.0, 10.0)?;
        finite_in("limits.tilt_rate_max", l.tilt_rate_max, 0.0, 10.0)?;
        finite_in("limits.pitch_max_rad", l.pitch_max_rad, 0.0, 0.8)?;
        let c = &self.camera;
        for (field, n) in [("camera.width", c.width), ("camera.height", c.height)] {
            if !(2..=16384).contains(&n) {
                return Err(invalid(field, format!("{n} is not in [2, 16384] px")));
            }
        }
        finite_in("camera.focal_px", c.focal_px, 1.0, 1e5)?;
        let d = &self.detector;
        d.bind
            .parse::<std::net::SocketAddr>()
            .map_err(|e| invalid("detector.bind", format!("`{}`: {e}", d.bind)))?;
        finite_in("detector.min_confidence", d.min_confidence, 0.0, 1.0)?;
        finite_in("detector.latency_ms", d.latency_ms, 0.0, 10_000.0)?;
        let lo = &self.loiter;
        finite_in("loiter.radius_m", lo.radius_m, 10.0, 5000.0)?;
        finite_in("loiter.max_estimate_age_s", lo.max_estimate_age_s, 0.0, 600.0)?;
        finite_in("loiter.grace_s", lo.grace_s, 0.0, 10.0)?;
        let g = &self.guidance;
        if let Some(v) = g.airspeed_m_s {
            finite_in("guidance.airspeed_m_s", v, 3.0, 100.0)?;
        }
        finite_in("guidance.resend_s", g.resend_s, 0.1, 60.0)?;
        if self.autopilot == AutopilotKind::Px4 && g.longitudinal == Longitudinal::Bridge {
            return Err(invalid(
                "guidance.longitudinal",
                "PX4's attitude offboard turns TECS off on a fixed wing (no height or airspeed hold: \
                 110 to 105 m and 13.5 to 9.6 m/s in a minute on the SIH airplane): use \"autopilot\" \
                 (a position setpoint flown with TECS)",
            ));
        }
        finite_in("px4.altitude_window_m", self.px4.altitude_window_m, 1.0, 100.0)?;
        for name in &self.px4.take_from {
            let known = super::autopilot::custom_mode(AutopilotKind::Px4, name);
            if known.is_none() || name.eq_ignore_ascii_case("OFFBOARD") {
                return Err(invalid(
                    "px4.take_from",
                    format!("`{name}` is not a PX4 mode to take OFFBOARD from"),
                ));
            }
        }
        let t = &self.tracking;
        finite_in("tracking.rate_hz", t.rate_hz, 1.0, 100.0)?;
        finite_in("tracking.latency_ms", t.latency_ms, 0.0, 10_000.0)?;
        if t.camera_component == 0 {
            return Err(invalid("tracking.camera_component", "must be 1-255"));
        }
        finite_in("timesync.rate_hz", self.timesync.rate_hz, 0.1, 10.0)?;
        if let Some(s) = &self.signing {
            self.signing_key(s)?;
        }
        Ok(())
    }

    /// The gimbal setpoint message for this autopilot.
    pub fn gimbal_setpoint(&self) -> GimbalSetpoint {
        match (self.gimbal.setpoint, self.autopilot) {
            (GimbalSetpoint::Auto, AutopilotKind::Px4) => GimbalSetpoint::SetAttitude,
            (GimbalSetpoint::Auto, AutopilotKind::Ardupilot) => GimbalSetpoint::SetPitchyaw,
            (s, _) => s,
        }
    }

    /// What this autopilot's mount reports (SITL-FINDINGS: ArduPlane's
    /// servo mount its joint angles, PX4's AUX gimbal its body attitude).
    pub fn mount_report(&self) -> MountReport {
        match (self.gimbal.report, self.autopilot) {
            (MountReport::Auto, AutopilotKind::Px4) => MountReport::Body,
            (MountReport::Auto, AutopilotKind::Ardupilot) => MountReport::ServoJoints,
            (r, _) => r,
        }
    }

    /// Who holds altitude and airspeed for this autopilot.
    pub fn longitudinal(&self) -> Longitudinal {
        match (self.guidance.longitudinal, self.autopilot) {
            (Longitudinal::Auto, _) => Longitudinal::Autopilot,
            (l, _) => l,
        }
    }

    /// The signing key of `s`: `key_hex`, or the contents of `key_file`.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming `signing.key_hex` or `signing.key_file`.
    pub fn signing_key(&self, s: &Signing) -> Result<[u8; 32], ConfigError> {
        match (&s.key_hex, &s.key_file) {
            (Some(h), None) => parse_key("signing.key_hex", h),
            (None, Some(f)) => {
                let text = std::fs::read_to_string(f)
                    .map_err(|e| invalid("signing.key_file", format!("{}: {e}", f.display())))?;
                parse_key("signing.key_file", &text)
            }
            _ => Err(invalid("signing.key_hex", "give exactly one of key_hex and key_file")),
        }
    }
}

/// How PX4 reads the acceleration of a position setpoint as the path's
/// curvature (`docs/ONBOARD.md`, PX4): the direction of the turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Curvature {
    /// PX4 1.15 and 1.16: `FixedwingPositionControl` takes the loiter
    /// direction as `-(v x a_n)`, which turns the aircraft away from the
    /// acceleration (measured on the SIH: 0.17 rad/s to the left for an
    /// acceleration to the right); the bridge sends it mirrored.
    Reversed,
    /// The NED convention (the acceleration points into the turn): PX4
    /// with the fix of PX4-Autopilot pull request 27582.
    Ned,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_config_loads_and_equals_the_built_in_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/onboard.toml");
        let c = OnboardConfig::from_file(&path).unwrap();
        assert_eq!(c, OnboardConfig::default());
        OnboardConfig::default().validate().unwrap();
    }

    #[test]
    fn frames_without_a_capture_time_are_not_assumed_instantaneous() {
        let c = OnboardConfig::default();
        for ms in [c.tracking.latency_ms, c.detector.latency_ms] {
            assert!((50.0..=200.0).contains(&ms), "latency default {ms} ms");
        }
    }

    #[test]
    fn bad_values_are_refused_naming_the_field() {
        let cases = [
            ("id = \"a/b\"", "`id`"),
            ("mavlink = \"tcp:1.2.3.4\"", "`mavlink`"),
            ("command_mode = \"BANANA\"", "`command_mode`"),
            ("setpoint_rate_hz = 1.0", "`setpoint_rate_hz`"),
            ("[limits]\nroll_max_rad = 2.0", "`limits.roll_max_rad`"),
            ("[limits]\npan_rate_max = nan", "`limits.pan_rate_max`"),
            ("[camera]\nwidth = 1", "`camera.width`"),
            ("[detector]\nbind = \"nowhere\"", "`detector.bind`"),
            ("[detector]\nmin_confidence = 1.5", "`detector.min_confidence`"),
            ("[signing]\nkey_hex = \"abc\"", "`signing.key_hex`"),
            ("[signing]\nlink_id = 1", "`signing.key_hex`"),
            ("[loiter]\nradius_m = 2.0", "`loiter.radius_m`"),
            ("[loiter]\ngrace_s = -1.0", "`loiter.grace_s`"),
            ("[guidance]\nlongitudinal = \"bridge\"", "`guidance.longitudinal`"),
            ("[px4]\ntake_from = [\"OFFBOARD\"]", "`px4.take_from`"),
            ("[px4]\ntake_from = [\"LOITER\"]", "`px4.take_from`"),
            ("[px4]\nswitch = \"gcs\"", "switch"),
            ("[guidance]\nairspeed_m_s = nan", "`guidance.airspeed_m_s`"),
            ("[tracking]\nrate_hz = 0.0", "`tracking.rate_hz`"),
            ("[timesync]\nrate_hz = 100.0", "`timesync.rate_hz`"),
        ];
        for (text, needle) in cases {
            let e = OnboardConfig::from_toml(text)
                .and_then(|c| c.validate().map(|()| c))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
        let e = OnboardConfig::from_toml("rol_max = 1").unwrap_err().to_string();
        assert!(e.contains("rol_max"), "{e}");
        // ArduPlane knows GUIDED, not OFFBOARD.
        let e = OnboardConfig::from_toml("autopilot = \"ardupilot\"")
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string();
        assert!(e.contains("command_mode"), "{e}");
        assert!(
            OnboardConfig::from_toml("autopilot = \"ardupilot\"\ncommand_mode = \"GUIDED\"\nsetpoint_rate_hz = 1.0")
                .unwrap()
                .validate()
                .is_ok()
        );
    }

    #[test]
    fn keys_parse_from_hex() {
        let k = parse_key("k", &"0f".repeat(32)).unwrap();
        assert!(k.iter().all(|b| *b == 15));
        assert!(parse_key("k", &"zz".repeat(32)).is_err());
    }
}
