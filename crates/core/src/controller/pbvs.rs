//! The PBVS baseline (paper ref. \[4\], `docs/MODEL.md`): position-based visual servoing.
//!
//! Each detection is geolocated on flat ground: the measured ray
//! `(u1, v1, f)` is turned into the world ENU frame with the attitude and
//! gimbal angles (the chain of `geometry`) and intersected with the plane
//! `H` metres below the camera, whose horizontal position is the noisy GPS
//! fix (`Observation::gps_position`; PBVS is the only method allowed to use
//! it). A Kalman filter with a near-constant-velocity model
//! (`pbvs.target_accel_std`, `pbvs.geolocation_std_m`) estimates the
//! target's ENU position and velocity. The Lyapunov guidance vector field of
//! Frew, Lawrence and Morris (JGCD 2008) then circles the estimate at `R_d`
//! CLOCKWISE (target on the right wing, as in the ideal state of Eq. 7); the
//! target's estimated velocity is added to the field, and the desired
//! heading becomes a yaw-rate command: the heading error times
//! `pbvs.heading_gain` plus the field's own turn rate along the current
//! motion, limited by [`enforce_yaw_limits`] (Eqs. 12-13). The pan-tilt law
//! is Eq. 9, as for every method.
//!
//! `pbvs+wind` adds the standard wind correction, since PBVS has GPS: the
//! wind `w` from differenced GPS positions against the air displacement
//! (`wind::WindEstimator::observe_gps`), and the field flown through the
//! air mass, where the UAV moves at `V_t (cos psi, sin psi)` and the circle's
//! centre at `v_T - w`: the desired heading is that of
//! `V_t d + v_T - w` (the wind triangle), and the field's turn rate follows
//! the relative motion `V_t e_psi + w - v_T`. `pbvs` is the paper's
//! baseline as published (`w = 0`).
//!
//! Without a detection for up to [`COAST_S`] seconds the filter's
//! prediction is still circled; after that, or with no GPS, the safe orbit
//! of [`lost_yaw_rate`] flies. This module owns the filter and the field; it
//! knows nothing of the image-based costs.

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector3, Vector4};

use crate::config::Params;
use crate::controller::wind::{WindEstimate, WindEstimator};
use crate::controller::{
    Command, Controller, Observation, ObservationError, Step, enforce_yaw_limits, gimbal, lost_yaw_rate,
};
use crate::geometry::{self, Attitude, GimbalAngles, Pixel};
use crate::wire::Mode;

/// How long (seconds) the filter's prediction is flown without a detection.
pub const COAST_S: f64 = 3.0;

/// Initial standard deviation of the target's velocity, m/s.
const INITIAL_SPEED_STD: f64 = 5.0;

/// Longest filter prediction step, seconds; a longer gap restarts the filter.
const MAX_GAP_S: f64 = 5.0;

/// Flat-ground geolocation: the ENU ground point `(x, y)` (metres) seen at
/// `pixel` (pixels from the image centre, focal length `f` pixels) by a
/// camera at horizontal position `camera` (metres) and `altitude` metres
/// above the ground, with the given attitude and gimbal angles. `None` when
/// the ray does not meet the ground in front of the camera.
pub fn geolocate(
    pixel: Pixel,
    f: f64,
    attitude: Attitude,
    gimbal_angles: GimbalAngles,
    camera: [f64; 2],
    altitude: f64,
) -> Option<[f64; 2]> {
    let ray = geometry::world_from_camera(attitude, gimbal_angles) * Vector3::new(pixel.u, pixel.v, f);
    if ray.z.is_nan() || ray.z >= -1e-9 * ray.norm() {
        return None;
    }
    let t = altitude / -ray.z;
    let p = [camera[0] + t * ray.x, camera[1] + t * ray.y];
    (p[0].is_finite() && p[1].is_finite()).then_some(p)
}

/// The direction (unit vector, ENU) of the clockwise Lyapunov guidance
/// vector field (Frew et al. 2008) at `rel` = UAV minus circle centre
/// (metres), for radius `radius` metres. `gain` weighs the radial
/// (convergence) part against the circulation; 1 is Frew's field.
pub fn field_direction(rel: [f64; 2], radius: f64, gain: f64) -> [f64; 2] {
    let (x, y) = (rel[0], rel[1]);
    let r = x.hypot(y);
    if r < 1e-9 {
        return [1.0, 0.0];
    }
    let k = gain * (r * r - radius * radius);
    let c = 2.0 * r * radius;
    // -( (r^2 - R^2) p + 2 r R J p ), J the clockwise quarter turn (x,y)->(-y,x)
    // reversed: at (0, R) the field points east.
    let vx = -(k * x - c * y);
    let vy = -(k * y + c * x);
    let n = vx.hypot(vy);
    if n < 1e-12 { [1.0, 0.0] } else { [vx / n, vy / n] }
}

/// The near-constant-velocity Kalman filter on the target's ENU position
/// (metres) and velocity (m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetFilter {
    /// `(x, y, vx, vy)`, metres and m/s.
    pub state: Vector4<f64>,
    /// Covariance of `state`.
    pub covariance: Matrix4<f64>,
    /// Time of the estimate, seconds on the vehicle's clock.
    pub t: f64,
}

impl TargetFilter {
    /// A filter started at a geolocated position, with zero velocity.
    pub fn start(position: [f64; 2], t: f64, position_std: f64) -> Self {
        let pv = position_std * position_std;
        let vv = INITIAL_SPEED_STD * INITIAL_SPEED_STD;
        Self {
            state: Vector4::new(position[0], position[1], 0.0, 0.0),
            covariance: Matrix4::from_diagonal(&Vector4::new(pv, pv, vv, vv)),
            t,
        }
    }

    /// Propagate to time `t` (seconds) with white acceleration noise of
    /// standard deviation `accel_std` m/s^2.
    pub fn predict(&mut self, t: f64, accel_std: f64) {
        self.predict_shifted(t, accel_std, [0.0, 0.0]);
    }

    /// As [`TargetFilter::predict`], with a known displacement `shift`
    /// (metres) added to the position over the step: for a position relative
    /// to a moving observer, minus the observer's own displacement
    /// (`r_dot = v_target - v_observer`). The covariance is the same.
    pub fn predict_shifted(&mut self, t: f64, accel_std: f64, shift: [f64; 2]) {
        let dt = t - self.t;
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        let mut f = Matrix4::identity();
        f[(0, 2)] = dt;
        f[(1, 3)] = dt;
        let q = accel_std * accel_std;
        let (a, b, c) = (dt.powi(4) / 4.0 * q, dt.powi(3) / 2.0 * q, dt * dt * q);
        let mut qm = Matrix4::zeros();
        qm[(0, 0)] = a;
        qm[(1, 1)] = a;
        qm[(0, 2)] = b;
        qm[(2, 0)] = b;
        qm[(1, 3)] = b;
        qm[(3, 1)] = b;
        qm[(2, 2)] = c;
        qm[(3, 3)] = c;
        let shift = if shift[0].is_finite() && shift[1].is_finite() {
            Vector4::new(shift[0], shift[1], 0.0, 0.0)
        } else {
            Vector4::zeros()
        };
        self.state = f * self.state + shift;
        self.covariance = f * self.covariance * f.transpose() + qm;
        self.t = t;
    }

    /// Fuse a geolocated position (metres) of standard deviation `std` m.
    pub fn update(&mut self, z: [f64; 2], std: f64) {
        self.update_with_covariance(z, Matrix2::identity() * (std * std));
    }

    /// Fuse a position measurement (metres) with a full 2x2 covariance `r`
    /// (m^2), e.g. the geolocation's error propagated from the pixel and
    /// angle noise. A singular innovation or a non-finite result leaves the
    /// filter unchanged.
    pub fn update_with_covariance(&mut self, z: [f64; 2], r: Matrix2<f64>) {
        let h = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        let innovation = Vector2::new(z[0], z[1]) - h * self.state;
        let s = h * self.covariance * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let k = self.covariance * h.transpose() * s_inv;
        let state = self.state + k * innovation;
        let cov = (Matrix4::identity() - k * h) * self.covariance;
        if state.iter().all(|x| x.is_finite()) && cov.iter().all(|x| x.is_finite()) {
            self.state = state;
            // Keep it symmetric.
            self.covariance = (cov + cov.transpose()) * 0.5;
        }
    }

    /// The estimated position, metres.
    pub fn position(&self) -> [f64; 2] {
        [self.state[0], self.state[1]]
    }

    /// The estimated velocity, m/s.
    pub fn velocity(&self) -> [f64; 2] {
        [self.state[2], self.state[3]]
    }
}

/// The PBVS controller of one vehicle.
#[derive(Debug, Clone)]
pub struct Pbvs {
    params: Params,
    filter: Option<TargetFilter>,
    last_fix: f64,
    previous: f64,
    /// The wind estimator of `pbvs+wind`; `None` for the paper's PBVS.
    wind: Option<WindEstimator>,
    last_wind: Option<WindEstimate>,
}

impl Pbvs {
    /// A new PBVS controller with validated parameters.
    pub fn new(params: &Params) -> Self {
        Self {
            params: params.clone(),
            filter: None,
            last_fix: f64::NEG_INFINITY,
            previous: 0.0,
            wind: None,
            last_wind: None,
        }
    }

    /// `pbvs+wind`: PBVS with the standard wind correction.
    pub fn wind_corrected(params: &Params) -> Self {
        Self {
            wind: Some(WindEstimator::new(&params.wind)),
            ..Self::new(params)
        }
    }

    /// The current target estimate, if any.
    pub fn estimate(&self) -> Option<&TargetFilter> {
        self.filter.as_ref()
    }

    /// The guidance yaw rate (rad/s, before the rate limits) for a UAV at
    /// `position` (ENU metres) with heading `yaw` and airspeed `v` (m/s),
    /// circling a target at `target` moving at `target_velocity` (over the
    /// ground, m/s) in still air.
    pub fn guidance(&self, position: [f64; 2], yaw: f64, v: f64, target: [f64; 2], target_velocity: [f64; 2]) -> f64 {
        self.guidance_in_wind(position, yaw, v, target, target_velocity, [0.0, 0.0])
    }

    /// As [`Pbvs::guidance`], in a wind `wind` (ENU m/s, blowing towards):
    /// the field is flown through the air mass, where the circle's centre
    /// moves at `target_velocity - wind`.
    pub fn guidance_in_wind(
        &self,
        position: [f64; 2],
        yaw: f64,
        v: f64,
        target: [f64; 2],
        target_velocity: [f64; 2],
        wind: [f64; 2],
    ) -> f64 {
        let target_velocity = [target_velocity[0] - wind[0], target_velocity[1] - wind[1]];
        let b = &self.params.pbvs;
        let radius = self.params.perception.desired_radius_m;
        let desired_heading = |rel: [f64; 2]| {
            let d = field_direction(rel, radius, b.field_gain);
            (v * d[1] + target_velocity[1]).atan2(v * d[0] + target_velocity[0])
        };
        let rel = [position[0] - target[0], position[1] - target[1]];
        let psi_d = desired_heading(rel);
        // The field's own turn rate along the current relative motion.
        let rel_dot = [v * yaw.cos() - target_velocity[0], v * yaw.sin() - target_velocity[1]];
        let h = 1e-3;
        let ahead = desired_heading([rel[0] + h * rel_dot[0], rel[1] + h * rel_dot[1]]);
        let behind = desired_heading([rel[0] - h * rel_dot[0], rel[1] - h * rel_dot[1]]);
        let turn = geometry::wrap_pi(ahead - behind) / (2.0 * h);
        b.heading_gain * geometry::wrap_pi(psi_d - yaw) + turn
    }
}

impl Controller for Pbvs {
    fn name(&self) -> &'static str {
        if self.wind.is_some() { "pbvs+wind" } else { "pbvs" }
    }

    fn wind_estimate(&self) -> Option<WindEstimate> {
        self.last_wind
    }

    fn step(&mut self, obs: &Observation) -> Result<Step, ObservationError> {
        let p = &self.params;
        obs.validate(p.camera.width_px, p.camera.height_px)?;
        let started = std::time::Instant::now();
        let (u_max, a_max) = (p.uav.yaw_rate_max, p.uav.yaw_rate_step_max);
        let seen = crate::controller::perceive(obs, p);
        let fix = match (obs.pixel, obs.gps_position) {
            (Some(px), Some(gps)) => geolocate(px, p.camera.focal_px, obs.attitude, obs.gimbal, gps, obs.altitude),
            _ => None,
        };
        // Filter: restart after a long gap or a clock going backwards.
        if let Some(f) = &self.filter {
            let dt = obs.t - f.t;
            if !(0.0..=MAX_GAP_S).contains(&dt) {
                self.filter = None;
            }
        }
        if let Some(z) = fix {
            match &mut self.filter {
                Some(f) => {
                    f.predict(obs.t, p.pbvs.target_accel_std);
                    f.update(z, p.pbvs.geolocation_std_m);
                }
                None => self.filter = Some(TargetFilter::start(z, obs.t, p.pbvs.geolocation_std_m)),
            }
            self.last_fix = obs.t;
        } else if let Some(f) = &mut self.filter {
            f.predict(obs.t, p.pbvs.target_accel_std);
        }
        if let Some(w) = &mut self.wind {
            self.last_wind = w.observe_gps(obs);
        }
        let wind = self.last_wind.map_or([0.0, 0.0], |w| w.wind);
        let coasting = obs.t - self.last_fix <= COAST_S;
        let guided = match (&self.filter, obs.gps_position) {
            (Some(f), Some(gps)) if coasting => {
                Some(self.guidance_in_wind(gps, obs.attitude.yaw, obs.airspeed, f.position(), f.velocity(), wind))
            }
            _ => None,
        };
        let (yaw_rate, mode) = match guided {
            Some(u) => (enforce_yaw_limits(u, self.previous, u_max, a_max), Mode::Pbvs),
            None => (lost_yaw_rate(obs, p, self.previous), Mode::Lost),
        };
        let (pan_rate, tilt_rate) = match obs.pixel {
            Some(px) if seen.is_some() => {
                gimbal::pan_tilt_rates(px, p.camera.focal_px, obs.gimbal, yaw_rate, p.mpc.dt_s, &p.gimbal)
            }
            _ => gimbal::hold(obs.gimbal, p.mpc.dt_s, &p.gimbal),
        };
        self.previous = yaw_rate;
        let command = Command {
            yaw_rate,
            pan_rate,
            tilt_rate,
        };
        Ok(Step::closed_form(command, mode, seen, started))
    }

    fn reset(&mut self) {
        self.filter = None;
        self.last_fix = f64::NEG_INFINITY;
        self.previous = 0.0;
        if let Some(w) = &mut self.wind {
            w.reset();
        }
        self.last_wind = None;
    }

    fn set_params(&mut self, params: &Params) {
        self.params = params.clone();
        if let Some(w) = &mut self.wind {
            w.set_params(&params.wind);
        }
        self.previous = self.previous.clamp(-params.uav.yaw_rate_max, params.uav.yaw_rate_max);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_circles_clockwise_and_converges() {
        // North of the centre on the circle: east.
        let d = field_direction([0.0, 70.0], 70.0, 1.0);
        assert!((d[0] - 1.0).abs() < 1e-12 && d[1].abs() < 1e-12);
        // Far away: straight towards the centre.
        let d = field_direction([1e5, 0.0], 70.0, 1.0);
        assert!(d[0] < -0.99);
        // Inside: outward component.
        let d = field_direction([10.0, 0.0], 70.0, 1.0);
        assert!(d[0] > 0.0);
    }

    #[test]
    fn filter_tracks_a_constant_velocity() {
        let mut f = TargetFilter::start([0.0, 0.0], 0.0, 3.0);
        for k in 1..=200 {
            let t = f64::from(k) * 0.0625;
            f.predict(t, 1.0);
            f.update([2.0 * t, -t], 3.0);
        }
        let v = f.velocity();
        assert!((v[0] - 2.0).abs() < 0.1 && (v[1] + 1.0).abs() < 0.1, "{v:?}");
    }

    #[test]
    fn geolocation_of_the_ideal_state_centre_is_at_the_desired_radius() {
        let p = Params::default();
        let alpha = p.alpha();
        let z = geolocate(
            Pixel::default(),
            p.camera.focal_px,
            Attitude::default(),
            geometry::ideal_gimbal(alpha),
            [0.0, 0.0],
            50.0,
        )
        .unwrap();
        assert!(z[0].abs() < 1e-9 && (z[1] + 70.0).abs() < 1e-9, "{z:?}");
    }
}
