//! The controllers: one interface, [`Controller`], from an [`Observation`]
//! (one camera frame with the attitude at its time) to a [`Step`] (the
//! command and what the controller saw and decided).
//!
//! The proposed switching MPC (Algorithm 1) and the three baselines (LSM,
//! `P_1,soft`, PBVS) all sit behind it, so the simulator, the station and the
//! benches drive the same code. This module and its children are the pure
//! core: no tokio, no zenoh, no axum, no I/O.

pub mod costs;
pub mod escort;
pub mod est;
pub mod estimator;
pub mod feasible;
pub mod gimbal;
pub mod guard;
pub mod increments;
pub mod lsm;
pub mod mpc;
pub mod pbvs;
pub mod solver;
pub mod switching;
pub mod wind;

use crate::config::Params;
use crate::geometry::{self, Attitude, GimbalAngles, Perception, Pixel};
use crate::model::ModelParams;
use crate::wire::Mode;

/// One camera frame and the vehicle state at the frame's capture time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Capture time, seconds on the vehicle's clock.
    pub t: f64,
    /// The target's pixel `(u1, v1)` from the image centre, or `None` when it
    /// was not detected in this frame.
    pub pixel: Option<Pixel>,
    /// UAV attitude at capture time.
    pub attitude: Attitude,
    /// Gimbal angles at capture time.
    pub gimbal: GimbalAngles,
    /// Airspeed `V_t`, m/s.
    pub airspeed: f64,
    /// Altitude above the target's ground `H`, metres.
    pub altitude: f64,
    /// The UAV's ENU position `(x, y)` in metres from GPS. Only
    /// position-based methods (PBVS) may use it; the image-based controllers
    /// must not.
    pub gps_position: Option<[f64; 2]>,
    /// The UAV's ground velocity `[east, north]` (m/s) from its GNSS/INS,
    /// when the vehicle reports it. With the heading and the airspeed it
    /// gives the wind (`wind::WindEstimator`); it says nothing of where the
    /// UAV is, so the image-based methods may use it.
    pub ground_velocity: Option<[f64; 2]>,
    /// The autopilot's wind estimate `[east, north]` (ENU m/s, the
    /// direction the air mass moves towards), when it reports one.
    pub wind: Option<[f64; 2]>,
}

/// Why an observation was refused. No command is produced for it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObservationError {
    /// A field is NaN or infinite.
    #[error("`{0}` is not a finite number")]
    NotFinite(&'static str),
    /// The pixel lies outside the image.
    #[error("pixel ({u}, {v}) lies outside the {width}x{height} image")]
    OutsideImage {
        /// Horizontal pixel.
        u: f64,
        /// Vertical pixel.
        v: f64,
        /// Image width, pixels.
        width: u32,
        /// Image height, pixels.
        height: u32,
    },
    /// A physical quantity is out of range.
    #[error("`{field}` = {value} is out of range: {reason}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The admissible range.
        reason: &'static str,
    },
}

impl Observation {
    /// Check that every number is finite and in range for a camera of
    /// `width x height` pixels.
    ///
    /// # Errors
    /// The first problem found, naming the field.
    pub fn validate(&self, width: u32, height: u32) -> Result<(), ObservationError> {
        let finite = [
            ("t", self.t),
            ("roll", self.attitude.roll),
            ("pitch", self.attitude.pitch),
            ("yaw", self.attitude.yaw),
            ("pan", self.gimbal.pan),
            ("tilt", self.gimbal.tilt),
            ("airspeed", self.airspeed),
            ("altitude", self.altitude),
        ];
        for (name, x) in finite {
            if !x.is_finite() {
                return Err(ObservationError::NotFinite(name));
            }
        }
        if let Some(p) = self.pixel {
            if !p.u.is_finite() {
                return Err(ObservationError::NotFinite("u"));
            }
            if !p.v.is_finite() {
                return Err(ObservationError::NotFinite("v"));
            }
            if p.u.abs() > f64::from(width) / 2.0 || p.v.abs() > f64::from(height) / 2.0 {
                return Err(ObservationError::OutsideImage {
                    u: p.u,
                    v: p.v,
                    width,
                    height,
                });
            }
        }
        if let Some([x, y]) = self.gps_position {
            if !x.is_finite() || !y.is_finite() {
                return Err(ObservationError::NotFinite("gps_position"));
            }
        }
        for (name, pair) in [("ground_velocity", self.ground_velocity), ("wind", self.wind)] {
            if let Some([x, y]) = pair {
                if !x.is_finite() || !y.is_finite() {
                    return Err(ObservationError::NotFinite(name));
                }
                let speed = x.hypot(y);
                if speed > crate::limits::AIR_DATA_SPEED_MAX_MPS {
                    return Err(ObservationError::OutOfRange {
                        field: name,
                        value: speed,
                        reason: "its norm must be at most 100 m/s",
                    });
                }
            }
        }
        use crate::limits::{AIRSPEED, ALTITUDE, Limit, PITCH, ROLL, TILT};
        let range = |l: Limit, value: f64| {
            if l.admits(value) {
                Ok(())
            } else {
                Err(ObservationError::OutOfRange {
                    field: l.field,
                    value,
                    reason: l.reason,
                })
            }
        };
        range(ALTITUDE, self.altitude)?;
        range(AIRSPEED, self.airspeed)?;
        range(ROLL, self.attitude.roll)?;
        range(PITCH, self.attitude.pitch)?;
        range(TILT, self.gimbal.tilt)?;
        Ok(())
    }
}

/// Why a solve stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveOutcome {
    /// Converged to the tolerance.
    Converged,
    /// Hit the iteration limit.
    MaxIterations,
    /// Hit the wall-clock deadline.
    OutOfTime,
    /// The solver reported an error or a non-finite result.
    Failed,
    /// No numerical solve was needed (a closed-form law).
    NotApplicable,
}

impl SolveOutcome {
    /// The name used on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            SolveOutcome::Converged => "converged",
            SolveOutcome::MaxIterations => "max_iterations",
            SolveOutcome::OutOfTime => "out_of_time",
            SolveOutcome::Failed => "failed",
            SolveOutcome::NotApplicable => "none",
        }
    }
}

/// What one solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveStatus {
    /// Why it stopped.
    pub outcome: SolveOutcome,
    /// Inner iterations.
    pub iterations: usize,
    /// Wall-clock time, microseconds.
    pub time_us: f64,
    /// Final cost (the smoothed cost the solver minimised).
    pub cost: f64,
    /// Whether the returned command is the fallback.
    pub fallback: bool,
}

impl SolveStatus {
    /// The status of a closed-form law.
    pub fn closed_form(time_us: f64) -> Self {
        Self {
            outcome: SolveOutcome::NotApplicable,
            iterations: 0,
            time_us,
            cost: 0.0,
            fallback: false,
        }
    }
}

/// A command for the vehicle: yaw rate and gimbal rates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// `u_psi`, rad/s, positive counter-clockwise (left turn).
    pub yaw_rate: f64,
    /// Pan rate, rad/s, positive towards the left wing.
    pub pan_rate: f64,
    /// Tilt rate, rad/s, positive up.
    pub tilt_rate: f64,
}

/// The result of one control step: the command and the quantities behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The command to send.
    pub command: Command,
    /// The mode that produced it.
    pub mode: Mode,
    /// `(u2, v2)`: the target in the ideal-state camera, when detected.
    pub ideal_pixel: Option<Pixel>,
    /// Perception quantities (`u3, v3, R, g1, g2`), when detected.
    pub perception: Option<Perception>,
    /// The switching counter `n1` (Eqs. 41-43), for switching controllers.
    pub n1: Option<u32>,
    /// The solve, or a closed-form status.
    pub solve: SolveStatus,
}

impl Step {
    /// The step of a closed-form law (no numerical solve): `seen` is the
    /// ideal-state pixel and perception when the target was seen, `started`
    /// when the step began (for its time).
    pub fn closed_form(
        command: Command,
        mode: Mode,
        seen: Option<(Pixel, Perception)>,
        started: std::time::Instant,
    ) -> Self {
        Self {
            command,
            mode,
            ideal_pixel: seen.map(|s| s.0),
            perception: seen.map(|s| s.1),
            n1: None,
            solve: SolveStatus::closed_form(started.elapsed().as_secs_f64() * 1e6),
        }
    }
}

/// A controller: one camera frame in, one command out.
pub trait Controller: Send {
    /// A short name: `proposed`, `p1soft`, `lsm`, `pbvs`, ...
    fn name(&self) -> &'static str;

    /// Compute the command for one frame.
    ///
    /// # Errors
    /// A non-finite or out-of-range observation is refused; no command is
    /// produced and the controller's state is unchanged.
    fn step(&mut self, obs: &Observation) -> Result<Step, ObservationError>;

    /// Forget all state (the warm start, the switching counter, filters).
    fn reset(&mut self);

    /// Replace the parameters (already validated), keeping what state still
    /// makes sense.
    fn set_params(&mut self, params: &Params);

    /// Take `previous_yaw_rate` (rad/s) as the command applied just before
    /// the next frame (`u_psi(k-1)` of Eq. 13), for a controller taking over
    /// mid-flight; the MPC also warm-starts from it held over the horizon.
    /// The default ignores it.
    fn prime(&mut self, previous_yaw_rate: f64) {
        let _ = previous_yaw_rate;
    }

    /// The controller's estimate of the target's motion relative to the UAV
    /// after its last step (`estimator::TargetEstimate`: ENU metres and m/s,
    /// with its covariance), for the status, the dashboard and the figures.
    /// `None` for controllers without an image-based estimator (the
    /// default).
    fn target_estimate(&self) -> Option<estimator::TargetEstimate> {
        None
    }

    /// The controller's wind estimate after its last step
    /// (`wind::WindEstimate`), for the status and the dashboard. `None`
    /// when it makes none (the default) or cannot (case (c)).
    fn wind_estimate(&self) -> Option<wind::WindEstimate> {
        None
    }

    /// Take a team's fused estimate of the target (`team::fuse`, seen from
    /// this vehicle: relative ENU metres and ground m/s) for the next step
    /// only, in place of the controller's own; `None` (or no call) leaves
    /// the controller's own estimate. The default ignores it (controllers
    /// without an estimator).
    fn share_estimate(&mut self, shared: Option<estimator::TargetEstimate>) {
        let _ = shared;
    }
}

/// Enforce Eqs. 12 and 13 on a yaw-rate command: `|u| <= u_max` and
/// `|u - previous| <= a_max`, where `previous` is the last command returned.
/// A non-finite input yields the value nearest to `previous` that is
/// admissible. The result is exactly inside both boxes whenever `previous`
/// is inside `[-u_max, u_max]`.
pub fn enforce_yaw_limits(u: f64, previous: f64, u_max: f64, a_max: f64) -> f64 {
    let prev = previous.clamp(-u_max, u_max);
    let u = if u.is_finite() { u } else { prev };
    let lo = (prev - a_max).max(-u_max);
    let hi = (prev + a_max).min(u_max);
    u.clamp(lo, hi)
}

/// The ideal-state model constants for one observation: its altitude and
/// airspeed, the configured focal length and `alpha = atan(H / R_d)`.
pub fn model_for(obs: &Observation, params: &Params) -> ModelParams {
    ModelParams {
        focal_px: params.camera.focal_px,
        alpha: geometry::ideal_tilt(obs.altitude, params.perception.desired_radius_m),
        altitude: obs.altitude,
        airspeed: obs.airspeed,
    }
}

/// `(u2, v2)` and the perception quantities of a detected target, or `None`
/// for no detection or a ray that misses the ground.
pub fn perceive(obs: &Observation, params: &Params) -> Option<(Pixel, Perception)> {
    let m = model_for(obs, params);
    let s2 = geometry::ideal_state_pixel(obs.pixel?, obs.attitude, obs.gimbal, m.focal_px, m.alpha)?;
    let p = geometry::perception(
        s2,
        m.focal_px,
        m.alpha,
        m.altitude,
        params.perception.range_limit_m,
        params.perception.range_margin_m,
    )?;
    Some((s2, p))
}

/// The safe orbit for a lost target: the equilibrium clockwise circle
/// `u_psi = -V_t / R_d`, reached within the rate limits.
pub fn lost_yaw_rate(obs: &Observation, params: &Params, previous: f64) -> f64 {
    let target = -obs.airspeed / params.perception.desired_radius_m;
    enforce_yaw_limits(target, previous, params.uav.yaw_rate_max, params.uav.yaw_rate_step_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_limits_hold_for_any_input() {
        for &(u, prev) in &[
            (10.0, 0.0),
            (-10.0, 0.49),
            (f64::NAN, 0.3),
            (0.2, 0.8),
            (f64::INFINITY, -0.5),
        ] {
            let out = enforce_yaw_limits(u, prev, 0.5, 0.05);
            assert!(out.abs() <= 0.5);
            assert!((out - prev.clamp(-0.5, 0.5)).abs() <= 0.05 + 1e-15);
        }
    }
}

/// The methods keepsight can fly, by their command-line names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The paper's switching soft-constrained MPC (Algorithm 1).
    Proposed,
    /// `P_1,soft` (Eq. 30): `J_1,soft` always, no switching.
    P1soft,
    /// The LSM baseline (paper ref. \[7\]).
    Lsm,
    /// The PBVS baseline (paper ref. \[4\]).
    Pbvs,
    /// The PBVS baseline with the standard wind correction: the wind from
    /// differenced GPS positions, the field flown through the air mass.
    #[serde(rename = "pbvs+wind")]
    PbvsWind,
    /// Beyond the paper: the proposed method predicting with the target's
    /// velocity estimated from the image (`est`, `estimator`).
    #[serde(rename = "proposed+est")]
    ProposedEst,
}

impl Method {
    /// Every method, in the order tables list them.
    pub const ALL: [Method; 6] = [
        Method::Proposed,
        Method::P1soft,
        Method::Lsm,
        Method::Pbvs,
        Method::PbvsWind,
        Method::ProposedEst,
    ];

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Proposed => "proposed",
            Method::P1soft => "p1soft",
            Method::Lsm => "lsm",
            Method::Pbvs => "pbvs",
            Method::PbvsWind => "pbvs+wind",
            Method::ProposedEst => "proposed+est",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL.into_iter().find(|m| m.as_str() == s).ok_or_else(|| {
            let names: Vec<_> = Method::ALL.iter().map(|m| m.as_str()).collect();
            format!("unknown method `{s}`; expected one of {}", names.join(", "))
        })
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A controller for `method` with validated `params`, behind the
/// no-runaway guard (`guard`; `guard.enabled = false` leaves the method
/// alone).
pub fn build(method: Method, params: &Params) -> Box<dyn Controller> {
    Box::new(guard::Guarded::new(build_unguarded(method, params), params))
}

/// The bare method, without the guard.
pub fn build_unguarded(method: Method, params: &Params) -> Box<dyn Controller> {
    match method {
        Method::Proposed => Box::new(mpc::Mpc::new(params, mpc::Variant::Switching)),
        Method::P1soft => Box::new(mpc::Mpc::new(params, mpc::Variant::P1Soft)),
        Method::Lsm => Box::new(lsm::Lsm::new(params)),
        Method::Pbvs => Box::new(pbvs::Pbvs::new(params)),
        Method::PbvsWind => Box::new(pbvs::Pbvs::wind_corrected(params)),
        Method::ProposedEst => Box::new(est::ProposedEst::new(params)),
    }
}
