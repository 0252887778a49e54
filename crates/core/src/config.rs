//! Typed controller parameters, their defaults and their validation.
//!
//! Every default lives in `config/default.toml` as well, with the reason for
//! its value; a test keeps the two in step. Parsing is strict
//! (`deny_unknown_fields`), and [`Params::validate`] rejects bad values with
//! an error that names the parameter by its TOML path.
//!
//! This module owns no I/O beyond reading a file the caller names.

use crate::limits::{Limit, params as L};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A configuration problem, naming the parameter at fault.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigError {
    /// A value is out of its admissible range.
    #[error("invalid parameter `{field}`: {reason}")]
    Invalid {
        /// TOML path of the parameter, e.g. `perception.desired_radius_m`.
        field: String,
        /// Why it is rejected, with the admissible range.
        reason: String,
    },
    /// The text is not valid TOML for these parameters.
    #[error("cannot parse {origin}: {message}")]
    Parse {
        /// Where the text came from (a path or "input").
        origin: String,
        /// The parser's message, which names the offending key.
        message: String,
    },
    /// The file cannot be read.
    #[error("cannot read {path}: {message}")]
    Read {
        /// The path given.
        path: String,
        /// The OS error.
        message: String,
    },
}

fn invalid(field: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field: field.to_owned(),
        reason: reason.into(),
    }
}

/// Which reading of the switching rule (Eq. 40) to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SwitchReading {
    /// `docs/MODEL.md`'s reading: outside (`n1 = 0`) runs `J_g,soft`, freshly
    /// back inside runs `J_2,soft`, settled inside (`n1 = n_max`) runs `J_1,soft`.
    #[default]
    Default,
    /// Eq. 40 as printed: `n1 = 0` runs `J_1,soft`, `n1 = n_max` runs `J_g,soft`.
    Literal,
}

/// Camera intrinsics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraParams {
    /// Focal length `f`, pixels.
    pub focal_px: f64,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
}

/// The aircraft's nominal flight condition and turn limits (Eqs. 1, 12, 13).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UavParams {
    /// Nominal airspeed `V_t`, m/s (the controller uses the measured one).
    pub airspeed_mps: f64,
    /// Nominal altitude above the target's ground `H`, metres.
    pub altitude_m: f64,
    /// `u_max`: the yaw-rate limit of Eq. 12, rad/s.
    pub yaw_rate_max: f64,
    /// `a_max`: the limit on the change of yaw rate between two consecutive
    /// commands (Eq. 13), rad/s per control step.
    pub yaw_rate_step_max: f64,
}

/// The perception constraint (Eqs. 16-20, 27) and the ideal state (Eq. 7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerceptionParams {
    /// `R_M`: maximum horizontal distance for clear perception, metres.
    pub range_limit_m: f64,
    /// `dR`: margin of `g2` (Eq. 27), metres.
    pub range_margin_m: f64,
    /// `R_d`: desired circling radius, metres; `alpha = atan(H / R_d)`.
    pub desired_radius_m: f64,
    /// A detection dropout up to this long is coasted through on the last
    /// plan; a longer one is a lost target (safe orbit), seconds.
    pub coast_s: f64,
}

/// The MPC of Algorithm 1 (Eqs. 22-43).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcParams {
    /// `N_p`: prediction horizon, steps.
    pub horizon: usize,
    /// `dt`: prediction step of Eq. 10, seconds.
    pub dt_s: f64,
    /// `Q_s = diag(q1, q2)`: weight on `s2` (Eq. 22), 1/px^2.
    pub q_s: [f64; 2],
    /// `Q_s,g = diag(q1g, q2g)`: weight on `s3` (Eq. 33), 1/px^2.
    pub q_s_g: [f64; 2],
    /// `Q_u`: weight on the yaw-rate change, 1/(rad/s)^2.
    pub q_u: f64,
    /// `beta_1`: weight of the soft perception constraint `max(g2, 0)` (Eq. 28).
    pub beta_1: f64,
    /// `beta_2`: weight of the soft contraction `max(CC_1, 0)` (Eq. 29), 1/px.
    pub beta_2: f64,
    /// `beta_g`: weight of the soft contraction `max(CC_g, 0)` (Eq. 36), 1/px.
    pub beta_g: f64,
    /// `a_2`: weight of the per-axis contractions `CC_2a`, `CC_2b` (Eq. 38), 1/px.
    pub a_2: f64,
    /// `delta` in (0, 1): the contraction factor of Eqs. 24, 35, 37.
    pub delta: f64,
    /// `n_max`: the switching counter's threshold (Eqs. 40-42).
    pub n_max: u32,
    /// Which reading of Eq. 40 runs.
    pub switching: SwitchReading,
    /// Smoothing width of the hinges `max(x, 0)` for the gradient solver,
    /// relative to each term's natural scale (see `controller::costs`).
    pub hinge_smoothing: f64,
}

/// Which solver minimises the MPC's cost (`solver.formulation`): OpEn's
/// PANOC inside its ALM on the yaw rates or on their increments, or the
/// structured SQP (`controller::solver`, `docs/PERFORMANCE.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Formulation {
    /// OpEn on the yaw rates `U` (rad/s) in the box of Eq. 12, the rate
    /// rows of Eq. 13 through the ALM.
    Rates,
    /// OpEn on the increments `d_i = u_i - u_(i-1)` (rad/s per step) in the
    /// box of Eq. 13, the magnitudes of Eq. 12 through the ALM.
    #[default]
    Increments,
    /// The exact-Hessian SQP on the increments with a condensed QP solved
    /// by a warm-started active set.
    Sqp,
}

impl Formulation {
    /// Every formulation, the default first.
    pub const ALL: [Formulation; 3] = [Formulation::Increments, Formulation::Rates, Formulation::Sqp];

    /// The name used in parameter files, on the command line and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Formulation::Rates => "rates",
            Formulation::Increments => "increments",
            Formulation::Sqp => "sqp",
        }
    }
}

impl std::str::FromStr for Formulation {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Formulation::ALL
            .into_iter()
            .find(|f| f.as_str() == s)
            .ok_or_else(|| format!("unknown formulation `{s}`; expected `increments`, `rates` or `sqp`"))
    }
}

/// The solver's budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// Which solver runs.
    pub formulation: Formulation,
    /// Stopping tolerance of the inner solver.
    pub tolerance: f64,
    /// Maximum inner iterations per solve.
    pub max_iterations: usize,
    /// Wall-clock deadline per solve, microseconds.
    pub deadline_us: u64,
    /// L-BFGS memory of PANOC.
    pub lbfgs_memory: usize,
}

/// The pan-tilt law (Eq. 9) and the gimbal's limits (Eq. 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GimbalParams {
    /// Gain on the angular offset `atan(u1/f)`, `atan(v1/f)`, 1/s.
    pub gain: f64,
    /// Pan rate limit, rad/s.
    pub pan_rate_max: f64,
    /// Tilt rate limit, rad/s.
    pub tilt_rate_max: f64,
    /// `gamma_1`: lowest tilt, radians.
    pub tilt_min: f64,
    /// `gamma_2`: highest tilt, radians.
    pub tilt_max: f64,
}

/// The LSM baseline (paper ref. \[7\]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LsmParams {
    /// `lambda`: imposed convergence rate of `s2_dot = -lambda s2`, 1/s.
    pub lambda: f64,
}

/// The PBVS baseline (paper ref. \[4\]): geolocation filter and Lyapunov vector field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PbvsParams {
    /// Weight of the radial (convergence) part of the Lyapunov guidance
    /// vector field against its circulation (Frew et al. 2008), dimensionless:
    /// 1 is Frew's field, larger converges onto the circle more sharply.
    pub field_gain: f64,
    /// Heading-loop gain of the guidance, 1/s.
    pub heading_gain: f64,
    /// Standard deviation of the filter's target acceleration, m/s^2.
    pub target_accel_std: f64,
    /// Standard deviation of a geolocated position, metres.
    pub geolocation_std_m: f64,
}

/// The target-velocity estimator of `proposed+est`
/// (`controller::estimator`) and how the controller uses its estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorParams {
    /// Standard deviation of the target's white acceleration (the
    /// near-constant-velocity model), m/s^2.
    pub accel_std: f64,
    /// Standard deviation of a detected pixel, per axis, pixels.
    pub pixel_std_px: f64,
    /// Standard deviation of roll, pitch, pan and tilt readings, radians.
    pub angle_std_rad: f64,
    /// Standard deviation of the heading reading, radians.
    pub yaw_std_rad: f64,
    /// Standard deviation of the altitude reading, metres.
    pub altitude_std_m: f64,
    /// A floor on a fix's standard deviation per axis, metres.
    pub min_fix_std_m: f64,
    /// Standard deviation of the target's velocity when the filter starts, m/s.
    pub initial_speed_std_mps: f64,
    /// The longest gap between detections the filter predicts over, seconds;
    /// a longer one restarts it.
    pub max_gap_s: f64,
    /// The prediction uses the estimated velocity only while both of its
    /// 1-sigma components are below this, m/s (a still target otherwise).
    pub trust_std_mps: f64,
}

/// The escort law of `proposed+est` (`controller::escort`): a weaving
/// standoff behind a target too fast to orbit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EscortParams {
    /// Whether `proposed+est` may escort at all (off: it always orbits).
    pub enabled: bool,
    /// The escort starts when the tightest orbit that keeps up with the
    /// target through the air mass, `(V_t + |v_T - w|)^2 / (V_t u_max)`,
    /// needs at least this share of `R_M`.
    pub enter_orbit_share: f64,
    /// ... and stops when it needs less than this share (below the start).
    pub exit_orbit_share: f64,
    /// The escort starts only once both 1-sigmas of the estimated velocity
    /// are below this, m/s.
    pub enter_std_mps: f64,
    /// The station's distance from the target, as a share of `R_M`
    /// (`perception.range_limit_m`) ...
    pub standoff_share: f64,
    /// ... in this direction from the target's course, degrees,
    /// counter-clockwise: 180 behind it, 90 on its left (the target on the
    /// UAV's right wing, as in the ideal state).
    pub station_bearing_deg: f64,
    /// Ground-speed correction per metre off station, 1/s.
    pub speed_gain: f64,
    /// The largest ground-speed correction, as a share of the airspeed
    /// (`uav.airspeed_mps`).
    pub correction_share: f64,
    /// The weave turns back past this offset across the track, as a share
    /// of the turn radius `V_t / u_max` (`uav.airspeed_mps /
    /// uav.yaw_rate_max`).
    pub weave_share: f64,
    /// Yaw rate per radian of heading error, 1/s.
    pub heading_gain: f64,
    /// The station's distance in metres, overriding `standoff_share` (an
    /// airframe-independent setting, as parameter files before the shares
    /// had; omitted, the share applies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub standoff_m: Option<f64>,
    /// The largest ground-speed correction in m/s, overriding
    /// `correction_share`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction_max_mps: Option<f64>,
    /// The weave's half width in metres, overriding `weave_share`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weave_half_width_m: Option<f64>,
}

/// The escort's distances and speeds resolved for one airframe
/// ([`Params::escort_geometry`]): the shares of [`EscortParams`] times the
/// aircraft's own `R_M`, turn radius and airspeed, or their overrides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EscortGeometry {
    /// The station's distance from the target, metres.
    pub standoff_m: f64,
    /// The largest ground-speed correction, m/s.
    pub correction_max_mps: f64,
    /// The weave's half width across the track, metres.
    pub weave_half_width_m: f64,
}

/// Every controller parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Camera intrinsics.
    pub camera: CameraParams,
    /// Flight condition and turn limits.
    pub uav: UavParams,
    /// Perception range and ideal state.
    pub perception: PerceptionParams,
    /// The MPC.
    pub mpc: MpcParams,
    /// The solver's budget.
    pub solver: SolverParams,
    /// The pan-tilt law.
    pub gimbal: GimbalParams,
    /// The LSM baseline.
    pub lsm: LsmParams,
    /// The PBVS baseline.
    pub pbvs: PbvsParams,
    /// The target-velocity estimator of `proposed+est`.
    pub estimator: EstimatorParams,
    /// The escort law of `proposed+est`.
    pub escort: EscortParams,
    /// `proposed+est`'s orbit radius, adapted to the target's speed.
    pub orbit: OrbitParams,
    /// The station's wind estimate (`controller::wind`).
    pub wind: WindParams,
    /// The no-runaway guard around every method (`controller::guard`).
    pub guard: GuardParams,
}

/// `proposed+est`'s orbit radius chosen online (`controller::est`): the
/// desired radius `R_d` is raised, inside `[R_d, R_M - dR]`, to the tightest
/// orbit that keeps up with the target's estimated speed through the air
/// (`controller::feasible`), and falls back to `R_d` as the target slows.
/// The paper's `proposed` keeps its fixed `R_d`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrbitParams {
    /// Whether `proposed+est` adapts its radius (off: the fixed `R_d`).
    pub adaptive: bool,
    /// Added to the estimated speed through the air before the tightest
    /// orbit is taken, m/s: the orbit needs some turn rate to spare.
    pub speed_margin_mps: f64,
    /// Time constant of the radius's first-order filter, seconds.
    pub time_s: f64,
}

impl Default for OrbitParams {
    fn default() -> Self {
        Self {
            // Off: it helps in still air and hurts in wind (default.toml
            // gives the measured figures).
            adaptive: false,
            speed_margin_mps: 1.0,
            time_s: 3.0,
        }
    }
}

/// The station's wind estimate (`controller::wind`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindParams {
    /// Time constant of the filter on the station's ground-velocity wind
    /// samples (ground velocity minus air velocity), seconds.
    pub time_s: f64,
    /// Time constant of PBVS's filter on its differenced-GPS wind samples,
    /// seconds.
    pub gps_time_s: f64,
    /// A gap between samples longer than this restarts the filter, seconds.
    pub max_gap_s: f64,
    /// The 1-sigma given to the autopilot's wind estimate, m/s per axis.
    pub autopilot_std_mps: f64,
    /// The 1-sigma of one ground-velocity wind sample, m/s per axis (gusts,
    /// airspeed and heading errors).
    pub ground_sample_std_mps: f64,
    /// PBVS differences GPS positions over spans of at least this, seconds.
    pub gps_span_s: f64,
    /// The GPS position's white noise, metres (1 sigma per axis).
    pub gps_position_std_m: f64,
}

impl Default for WindParams {
    fn default() -> Self {
        Self {
            time_s: 3.0,
            gps_time_s: 10.0,
            max_gap_s: 5.0,
            autopilot_std_mps: 0.5,
            ground_sample_std_mps: 1.5,
            gps_span_s: 2.0,
            gps_position_std_m: 0.5,
        }
    }
}

/// The no-runaway guard around every method (`controller::guard`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuardParams {
    /// Whether the guard may take over at all.
    pub enabled: bool,
    /// It takes over when the estimated range passes this share of `R_M` ...
    pub range_share: f64,
    /// ... and hands back below this share (or on a detection inside `R_M`).
    pub release_share: f64,
    /// Yaw rate per radian of heading error while it flies back, 1/s.
    pub heading_gain: f64,
}

impl Default for GuardParams {
    fn default() -> Self {
        Self {
            enabled: true,
            range_share: 1.5,
            release_share: 1.2,
            heading_gain: 1.0,
        }
    }
}

impl Default for CameraParams {
    fn default() -> Self {
        Self {
            focal_px: 700.0,
            width_px: 1280,
            height_px: 720,
        }
    }
}

impl Default for UavParams {
    fn default() -> Self {
        Self {
            airspeed_mps: 16.0,
            altitude_m: 50.0,
            yaw_rate_max: 0.5,
            yaw_rate_step_max: 0.05,
        }
    }
}

impl Default for PerceptionParams {
    fn default() -> Self {
        Self {
            range_limit_m: 100.0,
            range_margin_m: 12.0,
            desired_radius_m: 70.0,
            coast_s: 0.0,
        }
    }
}

impl Default for MpcParams {
    fn default() -> Self {
        Self {
            horizon: 20,
            dt_s: 0.0625,
            q_s: [1.0, 12.0],
            q_s_g: [1.0, 1.0],
            q_u: 1.0e4,
            beta_1: 3.0e5,
            beta_2: 1.0e2,
            beta_g: 1.0e2,
            a_2: 1.0e2,
            delta: 0.9,
            n_max: 5,
            switching: SwitchReading::Default,
            hinge_smoothing: 0.05,
        }
    }
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            formulation: Formulation::Increments,
            tolerance: 1e-4,
            max_iterations: 200,
            deadline_us: 20_000,
            lbfgs_memory: 10,
        }
    }
}

impl Default for GimbalParams {
    fn default() -> Self {
        Self {
            gain: 4.0,
            pan_rate_max: 1.5,
            tilt_rate_max: 1.5,
            tilt_min: -1.55,
            tilt_max: 0.17,
        }
    }
}

impl Default for LsmParams {
    fn default() -> Self {
        Self { lambda: 0.5 }
    }
}

impl Default for EstimatorParams {
    fn default() -> Self {
        Self {
            accel_std: 0.5,
            pixel_std_px: 3.0,
            angle_std_rad: 0.005,
            yaw_std_rad: 0.01,
            altitude_std_m: 0.5,
            min_fix_std_m: 0.1,
            initial_speed_std_mps: 8.0,
            max_gap_s: 5.0,
            trust_std_mps: 3.0,
        }
    }
}

impl Default for EscortParams {
    fn default() -> Self {
        Self {
            enabled: true,
            enter_orbit_share: 0.87,
            exit_orbit_share: 0.82,
            enter_std_mps: 1.0,
            // 60 m at R_M = 100 m; 6 m/s at 16 m/s; 10 m at the 32 m turn
            // radius of 16 m/s and 0.5 rad/s (all exact in binary).
            standoff_share: 0.6,
            station_bearing_deg: 160.0,
            speed_gain: 0.15,
            correction_share: 0.375,
            weave_share: 0.3125,
            heading_gain: 1.0,
            standoff_m: None,
            correction_max_mps: None,
            weave_half_width_m: None,
        }
    }
}

impl Default for PbvsParams {
    fn default() -> Self {
        Self {
            field_gain: 1.0,
            heading_gain: 1.0,
            target_accel_std: 1.0,
            geolocation_std_m: 3.0,
        }
    }
}

/// `x` within `limit`, or the error naming `field` (the TOML path) with
/// the limit's rule and the value given.
fn within(field: &str, limit: &Limit, x: f64) -> Result<(), ConfigError> {
    if limit.admits(x) {
        Ok(())
    } else {
        Err(invalid(field, format!("{}, got {x}", limit.reason)))
    }
}

/// The dotted path of the first non-finite number in `v` (serde_json writes
/// NaN and the infinities as `null`; no parameter is optional).
fn first_non_finite(v: &serde_json::Value, path: &mut String) -> Option<String> {
    use serde_json::Value;
    match v {
        Value::Null => Some(path.clone()),
        Value::Number(n) => (!n.as_f64().is_some_and(f64::is_finite)).then(|| path.clone()),
        Value::Array(items) => items.iter().enumerate().find_map(|(i, item)| {
            let len = path.len();
            path.push_str(&format!("[{i}]"));
            let found = first_non_finite(item, path);
            path.truncate(len);
            found
        }),
        Value::Object(fields) => fields.iter().find_map(|(k, item)| {
            let len = path.len();
            if !path.is_empty() {
                path.push('.');
            }
            path.push_str(k);
            let found = first_non_finite(item, path);
            path.truncate(len);
            found
        }),
        _ => None,
    }
}

/// [`within`] for an integer field.
fn within_count(field: &str, limit: &Limit, n: u64) -> Result<(), ConfigError> {
    within(field, limit, n as f64)
}

impl Params {
    /// Parse TOML text (strict: unknown keys are errors) and validate it.
    /// Missing keys take their defaults.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] naming the key, or [`ConfigError::Invalid`]
    /// naming the parameter.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let params: Params = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        params.validate()?;
        Ok(params)
    }

    /// Read, parse and validate a TOML file.
    ///
    /// # Errors
    /// As [`Params::from_toml`], plus [`ConfigError::Read`].
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The ideal-state tilt `alpha = atan(H / R_d)` at the nominal altitude, radians.
    pub fn alpha(&self) -> f64 {
        crate::geometry::ideal_tilt(self.uav.altitude_m, self.perception.desired_radius_m)
    }

    /// Check every value against its physical bound
    /// ([`crate::limits::params`]) and the relations between them; the
    /// error names the first bad parameter.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the parameter and its admissible range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_flight()?;
        self.validate_mpc()?;
        self.validate_gimbal()?;
        self.validate_baselines()?;
        self.validate_escort()?;
        self.validate_wind_and_guard()?;
        self.validate_all_finite()
    }

    /// The net under the bounds above: no number anywhere in the parameters
    /// is NaN or infinite, so a field whose bound is forgotten still cannot
    /// carry a NaN into a command. The error names the field's path.
    fn validate_all_finite(&self) -> Result<(), ConfigError> {
        let value =
            serde_json::to_value(self).map_err(|e| invalid("parameters", format!("cannot be serialised: {e}")))?;
        match first_non_finite(&value, &mut String::new()) {
            Some(path) => Err(invalid(&path, "must be a finite number".to_owned())),
            None => Ok(()),
        }
    }

    /// The camera, the airframe and the perception range (Eqs. 12-13,
    /// 17-18, 27).
    fn validate_flight(&self) -> Result<(), ConfigError> {
        let c = &self.camera;
        within("camera.focal_px", &L::FOCAL_PX, c.focal_px)?;
        within_count("camera.width_px", &L::IMAGE_PX, c.width_px.into())?;
        within_count("camera.height_px", &L::IMAGE_PX, c.height_px.into())?;
        let u = &self.uav;
        within("uav.airspeed_mps", &L::AIRSPEED_MPS, u.airspeed_mps)?;
        within("uav.altitude_m", &L::ALTITUDE_M, u.altitude_m)?;
        within("uav.yaw_rate_max", &L::YAW_RATE_MAX, u.yaw_rate_max)?;
        within("uav.yaw_rate_step_max", &L::YAW_RATE_STEP_MAX, u.yaw_rate_step_max)?;
        let p = &self.perception;
        within("perception.range_limit_m", &L::RANGE_LIMIT_M, p.range_limit_m)?;
        within("perception.range_margin_m", &L::RANGE_MARGIN_M, p.range_margin_m)?;
        if p.range_margin_m >= p.range_limit_m {
            return Err(invalid(
                "perception.range_margin_m",
                format!("must be below perception.range_limit_m ({})", p.range_limit_m),
            ));
        }
        within("perception.desired_radius_m", &L::DESIRED_RADIUS_M, p.desired_radius_m)?;
        within("perception.coast_s", &L::COAST_S, p.coast_s)?;
        let alpha = self.alpha();
        let (lo, hi) = crate::geometry::alpha_bounds(u.altitude_m, p.range_limit_m, u.airspeed_mps, u.yaw_rate_max);
        if alpha < lo - 1e-12 || alpha > hi + 1e-12 {
            let r_min = u.airspeed_mps / u.yaw_rate_max;
            return Err(invalid(
                "perception.desired_radius_m",
                format!(
                    "alpha = atan(H / R_d) = {alpha:.4} rad lies outside [{lo:.4}, {hi:.4}] (Eqs. 17-18): \
                     R_d must be in [{r_min:.1}, {:.1}] m (V_t / u_max .. R_M)",
                    p.range_limit_m
                ),
            ));
        }
        Ok(())
    }

    /// The MPC's horizon, weights and switching, and the solver's budget.
    fn validate_mpc(&self) -> Result<(), ConfigError> {
        let m = &self.mpc;
        within_count("mpc.horizon", &L::HORIZON, m.horizon as u64)?;
        within("mpc.dt_s", &L::DT_S, m.dt_s)?;
        for (i, q) in m.q_s.iter().enumerate() {
            within(&format!("mpc.q_s[{i}]"), &L::WEIGHT, *q)?;
        }
        for (i, q) in m.q_s_g.iter().enumerate() {
            within(&format!("mpc.q_s_g[{i}]"), &L::WEIGHT, *q)?;
        }
        within("mpc.q_u", &L::WEIGHT, m.q_u)?;
        within("mpc.beta_1", &L::PENALTY, m.beta_1)?;
        within("mpc.beta_2", &L::PENALTY, m.beta_2)?;
        within("mpc.beta_g", &L::PENALTY, m.beta_g)?;
        within("mpc.a_2", &L::PENALTY, m.a_2)?;
        if !(m.delta > 0.0 && m.delta < 1.0) {
            return Err(invalid("mpc.delta", format!("must be in (0, 1), got {}", m.delta)));
        }
        within_count("mpc.n_max", &L::N_MAX, m.n_max.into())?;
        within("mpc.hinge_smoothing", &L::HINGE_SMOOTHING, m.hinge_smoothing)?;
        let s = &self.solver;
        within("solver.tolerance", &L::TOLERANCE, s.tolerance)?;
        within_count("solver.max_iterations", &L::MAX_ITERATIONS, s.max_iterations as u64)?;
        within_count("solver.deadline_us", &L::DEADLINE_US, s.deadline_us)?;
        within_count("solver.lbfgs_memory", &L::LBFGS_MEMORY, s.lbfgs_memory as u64)
    }

    /// The pan-tilt law and the gimbal's range (Eqs. 2, 9).
    fn validate_gimbal(&self) -> Result<(), ConfigError> {
        let g = &self.gimbal;
        within("gimbal.gain", &L::GAIN, g.gain)?;
        within("gimbal.pan_rate_max", &L::GIMBAL_RATE_MAX, g.pan_rate_max)?;
        within("gimbal.tilt_rate_max", &L::GIMBAL_RATE_MAX, g.tilt_rate_max)?;
        if !(g.tilt_min.is_finite() && g.tilt_min > -std::f64::consts::FRAC_PI_2) {
            return Err(invalid("gimbal.tilt_min", "must be finite and > -pi/2 (Eq. 2)"));
        }
        if !(g.tilt_max.is_finite() && g.tilt_max > g.tilt_min && g.tilt_max < std::f64::consts::FRAC_PI_2) {
            return Err(invalid("gimbal.tilt_max", "must be in (gimbal.tilt_min, pi/2)"));
        }
        let alpha = self.alpha();
        if -alpha < g.tilt_min || -alpha > g.tilt_max {
            return Err(invalid(
                "perception.desired_radius_m",
                format!(
                    "the ideal tilt -alpha = {:.4} rad is outside the gimbal's tilt range",
                    -alpha
                ),
            ));
        }
        Ok(())
    }

    /// The baselines (LSM, PBVS) and the target-velocity estimator.
    fn validate_baselines(&self) -> Result<(), ConfigError> {
        within("lsm.lambda", &L::GAIN, self.lsm.lambda)?;
        let b = &self.pbvs;
        within("pbvs.field_gain", &L::GAIN, b.field_gain)?;
        within("pbvs.heading_gain", &L::GAIN, b.heading_gain)?;
        within("pbvs.target_accel_std", &L::ACCEL_MPS2, b.target_accel_std)?;
        within("pbvs.geolocation_std_m", &L::POSITIVE_DISTANCE_M, b.geolocation_std_m)?;
        let e = &self.estimator;
        within("estimator.accel_std", &L::ACCEL_MPS2, e.accel_std)?;
        within("estimator.pixel_std_px", &L::PIXEL_STD_PX, e.pixel_std_px)?;
        within("estimator.angle_std_rad", &L::ANGLE_STD_RAD, e.angle_std_rad)?;
        within("estimator.yaw_std_rad", &L::ANGLE_STD_RAD, e.yaw_std_rad)?;
        within("estimator.altitude_std_m", &L::DISTANCE_M, e.altitude_std_m)?;
        within("estimator.min_fix_std_m", &L::POSITIVE_DISTANCE_M, e.min_fix_std_m)?;
        within(
            "estimator.initial_speed_std_mps",
            &L::SPEED_MPS,
            e.initial_speed_std_mps,
        )?;
        within("estimator.max_gap_s", &L::TIME_S, e.max_gap_s)?;
        within("estimator.trust_std_mps", &L::SPEED_MPS, e.trust_std_mps)
    }

    /// The escort law of `proposed+est`.
    fn validate_escort(&self) -> Result<(), ConfigError> {
        let o = &self.orbit;
        within("orbit.speed_margin_mps", &L::SPEED_MPS, o.speed_margin_mps)?;
        within("orbit.time_s", &L::TIME_S, o.time_s)?;
        let s = &self.escort;
        within("escort.enter_orbit_share", &L::SHARE, s.enter_orbit_share)?;
        within("escort.exit_orbit_share", &L::SHARE, s.exit_orbit_share)?;
        if s.exit_orbit_share >= s.enter_orbit_share || s.enter_orbit_share > 10.0 {
            return Err(invalid(
                "escort.exit_orbit_share",
                format!(
                    "must be below escort.enter_orbit_share ({}), which must be at most 10",
                    s.enter_orbit_share
                ),
            ));
        }
        within("escort.enter_std_mps", &L::SPEED_MPS, s.enter_std_mps)?;
        within("escort.standoff_share", &L::SHARE, s.standoff_share)?;
        within("escort.correction_share", &L::SHARE, s.correction_share)?;
        within("escort.weave_share", &L::SHARE, s.weave_share)?;
        let overrides = [
            ("escort.standoff_m", &L::POSITIVE_DISTANCE_M, s.standoff_m),
            ("escort.correction_max_mps", &L::SPEED_MPS, s.correction_max_mps),
            ("escort.weave_half_width_m", &L::DISTANCE_M, s.weave_half_width_m),
        ];
        for (field, limit, value) in overrides {
            value.map_or(Ok(()), |x| within(field, limit, x))?;
        }
        let range_limit = self.perception.range_limit_m;
        let g = self.escort_geometry();
        if g.standoff_m >= range_limit {
            let field = if s.standoff_m.is_some() {
                "escort.standoff_m"
            } else {
                "escort.standoff_share"
            };
            return Err(invalid(
                field,
                format!(
                    "puts the station {} m from the target, not below perception.range_limit_m ({range_limit})",
                    g.standoff_m
                ),
            ));
        }
        within("escort.station_bearing_deg", &L::BEARING_DEG, s.station_bearing_deg)?;
        within("escort.speed_gain", &L::GAIN, s.speed_gain)?;
        within("escort.heading_gain", &L::GAIN, s.heading_gain)
    }

    /// The escort's distances and speeds for this airframe: each share of
    /// [`EscortParams`] times `R_M`, the turn radius `V_t / u_max` or the
    /// airspeed (nominal, so the geometry does not move with the measured
    /// airspeed), unless its metre or m/s override is set.
    pub fn escort_geometry(&self) -> EscortGeometry {
        let e = &self.escort;
        let turn_radius = self.uav.airspeed_mps / self.uav.yaw_rate_max;
        EscortGeometry {
            standoff_m: e.standoff_m.unwrap_or(e.standoff_share * self.perception.range_limit_m),
            correction_max_mps: e
                .correction_max_mps
                .unwrap_or(e.correction_share * self.uav.airspeed_mps),
            weave_half_width_m: e.weave_half_width_m.unwrap_or(e.weave_share * turn_radius),
        }
    }

    /// The station's wind estimate and the no-runaway guard.
    fn validate_wind_and_guard(&self) -> Result<(), ConfigError> {
        let w = &self.wind;
        within("wind.time_s", &L::TIME_S, w.time_s)?;
        within("wind.gps_time_s", &L::TIME_S, w.gps_time_s)?;
        within("wind.max_gap_s", &L::TIME_S, w.max_gap_s)?;
        within("wind.autopilot_std_mps", &L::SPEED_MPS, w.autopilot_std_mps)?;
        within("wind.ground_sample_std_mps", &L::SPEED_MPS, w.ground_sample_std_mps)?;
        within("wind.gps_span_s", &L::TIME_S, w.gps_span_s)?;
        within("wind.gps_position_std_m", &L::POSITIVE_DISTANCE_M, w.gps_position_std_m)?;
        let g = &self.guard;
        within("guard.release_share", &L::SHARE, g.release_share)?;
        within("guard.range_share", &L::SHARE, g.range_share)?;
        if g.release_share < 1.0 || g.range_share <= g.release_share || g.range_share > 20.0 {
            return Err(invalid(
                "guard.range_share",
                format!(
                    "must be above guard.release_share ({}), which must be at least 1, and at most 20",
                    g.release_share
                ),
            ));
        }
        within("guard.heading_gain", &L::GAIN, g.heading_gain)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_toml_equals_the_built_in_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/default.toml");
        assert_eq!(Params::from_file(&path).unwrap(), Params::default());
    }

    #[test]
    fn defaults_are_valid() {
        Params::default().validate().unwrap();
    }

    #[test]
    fn alpha_outside_eqs_17_18_is_rejected_by_name() {
        let mut p = Params::default();
        p.perception.desired_radius_m = 20.0; // below V_t / u_max = 32 m
        let e = p.validate().unwrap_err();
        assert!(e.to_string().contains("perception.desired_radius_m"), "{e}");
        p.perception.desired_radius_m = 120.0; // beyond R_M
        assert!(
            p.validate()
                .unwrap_err()
                .to_string()
                .contains("perception.desired_radius_m")
        );
    }

    #[test]
    fn values_no_airframe_or_camera_has_are_refused_by_name() {
        // The config queryable's patches of issue 30, and their neighbours.
        for (toml, field) in [
            ("[uav]\nyaw_rate_max = 1e9\n", "uav.yaw_rate_max"),
            ("[uav]\nyaw_rate_max = 2.01\n", "uav.yaw_rate_max"),
            ("[perception]\nrange_limit_m = 1e308\n", "perception.range_limit_m"),
            ("[perception]\ndesired_radius_m = 1e6\n", "perception.desired_radius_m"),
            ("[gimbal]\npan_rate_max = 11.0\n", "gimbal.pan_rate_max"),
            ("[mpc]\nq_u = 1e300\n", "mpc.q_u"),
            ("[solver]\nmax_iterations = 100000000\n", "solver.max_iterations"),
            ("[wind]\ntime_s = 1e9\n", "wind.time_s"),
        ] {
            let e = Params::from_toml(toml, "input").unwrap_err().to_string();
            assert!(e.contains(field), "{toml}: {e}");
        }
        // The bounds themselves are admitted (R_d and R_M kept in Eqs. 17-18).
        let edge = "[uav]\nyaw_rate_max = 2.0\n[gimbal]\npan_rate_max = 10.0\ntilt_rate_max = 10.0\n";
        Params::from_toml(edge, "input").unwrap();
    }

    #[test]
    fn the_escort_is_in_the_airframes_units_and_its_defaults_are_the_metres_they_replace() {
        // Exactly the 60 m, 6 m/s and 10 m the defaults had in metres, so
        // every default flight is unchanged to the bit.
        let p = Params::default();
        let g = p.escort_geometry();
        assert_eq!(
            (g.standoff_m, g.correction_max_mps, g.weave_half_width_m),
            (60.0, 6.0, 10.0)
        );
        // Another airframe's file needs only its own numbers ...
        let cub = Params::from_toml(
            "[uav]\nairspeed_mps = 25.7\nyaw_rate_max = 0.3\naltitude_m = 80.0\n\
             [perception]\nrange_limit_m = 160.0\ndesired_radius_m = 115.0\n",
            "input",
        )
        .unwrap();
        let g = cub.escort_geometry();
        assert!((g.standoff_m - 96.0).abs() < 1e-9, "{g:?}");
        assert!((g.correction_max_mps - 9.6375).abs() < 1e-9, "{g:?}");
        assert!((g.weave_half_width_m - 0.3125 * 25.7 / 0.3).abs() < 1e-9, "{g:?}");
        // ... a metre setting (as older files and recordings carry) wins,
        // and one beyond R_M is refused by its name.
        let fixed = Params::from_toml("[escort]\nstandoff_m = 60.0\n", "input").unwrap();
        assert_eq!(fixed.escort_geometry().standoff_m, 60.0);
        let e = Params::from_toml("[escort]\nstandoff_m = 150.0\n", "input").unwrap_err();
        assert!(e.to_string().contains("escort.standoff_m"), "{e}");
        let e = Params::from_toml("[escort]\nstandoff_share = 1.5\n", "input").unwrap_err();
        assert!(e.to_string().contains("escort.standoff_share"), "{e}");
    }

    #[test]
    fn a_nan_in_any_field_is_refused_by_name() {
        // guard.range_share = nan once slipped past its relational check
        // (every comparison with NaN is false).
        let e = Params::from_toml("[guard]\nrange_share = nan\n", "input").unwrap_err();
        assert!(e.to_string().contains("guard.range_share"), "{e}");
        // The net under the bounds names the path of any non-finite number.
        let mut p = Params::default();
        p.mpc.q_s[1] = f64::INFINITY;
        assert_eq!(
            first_non_finite(&serde_json::to_value(&p).unwrap(), &mut String::new()).as_deref(),
            Some("mpc.q_s[1]")
        );
        assert!(p.validate_all_finite().unwrap_err().to_string().contains("mpc.q_s[1]"));
        Params::default().validate_all_finite().unwrap();
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_field() {
        let e = Params::from_toml("[mpc]\nhorizn = 3\n", "input").unwrap_err();
        assert!(e.to_string().contains("horizn"), "{e}");
        let e = Params::from_toml("[mpc]\ndelta = 1.5\n", "input").unwrap_err();
        assert!(e.to_string().contains("mpc.delta"), "{e}");
        let e = Params::from_toml("[uav]\naltitude_m = -3.0\n", "input").unwrap_err();
        assert!(e.to_string().contains("uav.altitude_m"), "{e}");
    }
}
