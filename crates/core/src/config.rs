//! Typed controller parameters, their defaults and their validation.
//!
//! Every default lives in `config/default.toml` as well, with the reason for
//! its value; a test keeps the two in step. Parsing is strict
//! (`deny_unknown_fields`), and [`Params::validate`] rejects bad values with
//! an error that names the parameter by its TOML path.
//!
//! This module owns no I/O beyond reading a file the caller names.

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default, schemars::JsonSchema)]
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
}

#[cfg(test)]
mod tests;

mod validate;
