//! The LSM baseline of the authors' earlier work (paper ref. \[7\]), as `docs/MODEL.md`
//! reconstructs it: impose `s2_dot = -lambda s2` on Eq. 8 and solve for the
//! scalar `u_psi` by least squares,
//! `u_psi = -J^T (lambda s2 + b) / (J^T J)`, with `J` the `u_psi` column of
//! Eq. 8 and `b = (f V_t / z_c, 0)`, then saturate (Eq. 12). The same law,
//! propagated through Eq. 10, gives the MPC's first warm start (Eq. 31).

use crate::config::Params;
use crate::controller::{
    Controller, Observation, ObservationError, Step, enforce_yaw_limits, gimbal, lost_yaw_rate, perceive,
};
use crate::geometry::Pixel;
use crate::model::ModelParams;
use crate::wire::Mode;

/// The LSM law, rad/s, saturated at `+-u_max`.
pub fn lsm_yaw_rate(model: &ModelParams, s2: Pixel, lambda: f64, u_max: f64) -> f64 {
    let j = model.yaw_column(s2);
    let b = model.drift(s2);
    let jj = j[0] * j[0] + j[1] * j[1];
    if jj <= f64::EPSILON {
        return 0.0;
    }
    let u = -(j[0] * (lambda * s2.u + b[0]) + j[1] * (lambda * s2.v + b[1])) / jj;
    u.clamp(-u_max, u_max)
}

/// The LSM law applied along the prediction model over `out.len()` steps of
/// `mpc.dt_s` seconds (Eq. 31), each element also kept within the rate limit
/// `a_max` of the one before, starting from `previous` (rad/s). Writes the
/// sequence into `out`.
pub fn lsm_sequence(model: &ModelParams, s2: Pixel, previous: f64, params: &Params, out: &mut [f64]) {
    let (dt, lambda) = (params.mpc.dt_s, params.lsm.lambda);
    let (u_max, a_max) = (params.uav.yaw_rate_max, params.uav.yaw_rate_step_max);
    let mut s = s2;
    let mut prev = previous;
    for u in out.iter_mut() {
        let raw = lsm_yaw_rate(model, s, lambda, u_max);
        *u = enforce_yaw_limits(raw, prev, u_max, a_max);
        prev = *u;
        s = model.step(s, *u, dt);
    }
}

/// The LSM controller (paper ref. \[7\]) with the pan-tilt law of Eq. 9.
#[derive(Debug, Clone)]
pub struct Lsm {
    params: Params,
    previous: f64,
    /// Capture time of the last frame with the target seen, seconds.
    last_seen: Option<f64>,
}

impl Lsm {
    /// A new LSM controller with validated parameters.
    pub fn new(params: &Params) -> Self {
        Self {
            params: params.clone(),
            previous: 0.0,
            last_seen: None,
        }
    }
}

impl Controller for Lsm {
    fn name(&self) -> &'static str {
        "lsm"
    }

    fn step(&mut self, obs: &Observation) -> Result<Step, ObservationError> {
        let p = &self.params;
        obs.validate(p.camera.width_px, p.camera.height_px)?;
        let started = std::time::Instant::now();
        let seen = perceive(obs, p);
        // A dropout up to `coast_s` holds the last command (the law has no
        // plan to follow); a longer one is a lost target.
        let coasting = seen.is_none()
            && self
                .last_seen
                .is_some_and(|t| obs.t >= t && obs.t - t <= p.perception.coast_s);
        let (yaw_rate, mode) = match seen {
            None if coasting => (
                enforce_yaw_limits(
                    self.previous,
                    self.previous,
                    p.uav.yaw_rate_max,
                    p.uav.yaw_rate_step_max,
                ),
                Mode::Lsm,
            ),
            Some((s2, _)) => {
                let m = crate::controller::model_for(obs, p);
                let raw = lsm_yaw_rate(&m, s2, p.lsm.lambda, p.uav.yaw_rate_max);
                (
                    enforce_yaw_limits(raw, self.previous, p.uav.yaw_rate_max, p.uav.yaw_rate_step_max),
                    Mode::Lsm,
                )
            }
            None => (lost_yaw_rate(obs, p, self.previous), Mode::Lost),
        };
        let (pan_rate, tilt_rate) = match obs.pixel {
            Some(px) if seen.is_some() => {
                gimbal::pan_tilt_rates(px, p.camera.focal_px, obs.gimbal, yaw_rate, p.mpc.dt_s, &p.gimbal)
            }
            _ if coasting => gimbal::coast(obs.gimbal, yaw_rate, p.mpc.dt_s, &p.gimbal),
            _ => gimbal::hold(obs.gimbal, p.mpc.dt_s, &p.gimbal),
        };
        self.previous = yaw_rate;
        if seen.is_some() {
            self.last_seen = Some(obs.t);
        } else if !coasting {
            self.last_seen = None;
        }
        let command = crate::controller::Command {
            yaw_rate,
            pan_rate,
            tilt_rate,
        };
        Ok(Step::closed_form(command, mode, seen, started))
    }

    fn reset(&mut self) {
        self.previous = 0.0;
        self.last_seen = None;
    }

    fn set_params(&mut self, params: &Params) {
        self.params = params.clone();
    }

    fn prime(&mut self, previous_yaw_rate: f64) {
        let u_max = self.params.uav.yaw_rate_max;
        self.previous = if previous_yaw_rate.is_finite() {
            previous_yaw_rate.clamp(-u_max, u_max)
        } else {
            0.0
        };
    }
}
