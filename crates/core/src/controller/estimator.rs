//! The target-velocity estimator of `proposed+est`: a near-constant-velocity
//! Kalman filter on the flat-ground position of the target RELATIVE to the
//! UAV, from the image alone (no GPS).
//!
//! Each detection is geolocated with the camera at the origin
//! (`pbvs::geolocate` with `camera = [0, 0]`): the measured ray `(u1, v1, f)`
//! through the attitude and gimbal chain of `docs/MODEL.md`, intersected with
//! the ground `H` metres below, gives `r = target - UAV` in ENU metres. The
//! state is `[r_x, r_y, v_x, v_y]` (metres, m/s; `v` the target's ground
//! velocity) and `r_dot = v - v_uav`. The UAV's own velocity is its ground
//! velocity when the station knows the wind (`controller::wind`, cases (a)
//! and (b)): the measured ground velocity, else `V_t (cos psi, sin psi) + w`;
//! then `v` is the target's ground velocity. Without a wind (case (c)) it is
//! the air velocity `V_t (cos psi, sin psi)`, and `v` is the target's
//! velocity RELATIVE TO THE AIR MASS, `v_T - w`: exactly what the
//! prediction needs, and in still air the ground velocity. The prediction
//! shifts `r` by minus the UAV's displacement
//! ([`TargetFilter::predict_shifted`], the same filter the PBVS baseline
//! runs on absolute positions). The measurement covariance is not a
//! constant: it is `J Sigma J^T`, with `J` the geolocation's Jacobian (by
//! central differences) in the pixel, the attitude, the gimbal angles and
//! the altitude, and `Sigma` their configured variances (`[estimator]`), so
//! a far, grazing ray weighs less than a near one.
//!
//! Detection dropouts predict only, so the covariance grows; a gap longer
//! than `estimator.max_gap_s` (or a clock going backwards) restarts the
//! filter at the next detection. This module owns the filter's bookkeeping
//! only: it never touches the costs, the solver or the switching counter.

use nalgebra::{Matrix2, Matrix4};

use crate::config::EstimatorParams;
use crate::controller::Observation;
use crate::controller::pbvs::{TargetFilter, geolocate};
use crate::geometry::{Attitude, GimbalAngles, Pixel};
use crate::model::TargetMotion;

/// What the estimator knows of the target at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetEstimate {
    /// Time of the estimate, seconds on the vehicle's clock (a frame's
    /// capture time).
    pub t: f64,
    /// `r = target - UAV`, ENU metres, on flat ground.
    pub relative: [f64; 2],
    /// The target's velocity, ENU m/s: over the ground when `wind` is
    /// known, relative to the air mass otherwise (the same in still air).
    pub velocity: [f64; 2],
    /// The wind the estimate was made in (ENU m/s, blowing towards), when
    /// the station knows it; `None` when only air-relative motion is
    /// observable.
    pub wind: Option<[f64; 2]>,
    /// The 4x4 covariance of `[r_x, r_y, v_x, v_y]` (m^2, m^2/s, m^2/s^2),
    /// row-major.
    pub covariance: [[f64; 4]; 4],
    /// The UAV heading the estimate was made at, radians (ENU, from east).
    pub yaw: f64,
    /// Seconds since the last detection fused (0 on a detection frame).
    pub since_fix_s: f64,
}

#[cfg(test)]
impl TargetEstimate {
    /// A settled estimate for tests: the target at `relative` moving at
    /// `velocity` (ENU m/s), 0.1 m and 0.1 m/s 1-sigmas, no wind, at t = 0.
    pub(crate) fn settled(relative: [f64; 2], velocity: [f64; 2]) -> Self {
        Self {
            t: 0.0,
            relative,
            velocity,
            wind: None,
            covariance: [
                [0.01, 0.0, 0.0, 0.0],
                [0.0, 0.01, 0.0, 0.0],
                [0.0, 0.0, 0.01, 0.0],
                [0.0, 0.0, 0.0, 0.01],
            ],
            yaw: 0.0,
            since_fix_s: 0.0,
        }
    }
}

impl TargetEstimate {
    /// The 1-sigma of the velocity's east and north components, m/s.
    pub fn velocity_std(&self) -> [f64; 2] {
        [
            self.covariance[2][2].max(0.0).sqrt(),
            self.covariance[3][3].max(0.0).sqrt(),
        ]
    }

    /// The target's velocity relative to the air mass, `v_T - w`, ENU m/s.
    pub fn air_velocity(&self) -> [f64; 2] {
        let w = self.wind.unwrap_or([0.0, 0.0]);
        [self.velocity[0] - w[0], self.velocity[1] - w[1]]
    }

    /// The air-relative velocity in the UAV's heading frame at
    /// [`TargetEstimate::yaw`] (forward, left), m/s: what the extended
    /// prediction model takes (`TargetMotion::air_relative`).
    pub fn motion(&self) -> TargetMotion {
        TargetMotion::air_relative(self.velocity, self.wind.unwrap_or([0.0, 0.0]), self.yaw)
    }

    /// The estimated target position on the map, ENU metres, given the UAV's
    /// position (for display: the estimator itself never uses it).
    pub fn target_position(&self, uav: [f64; 2]) -> [f64; 2] {
        [uav[0] + self.relative[0], uav[1] + self.relative[1]]
    }
}

/// The geolocation of `pixel` relative to the UAV, ENU metres (camera at
/// the origin), and its 2x2 covariance (m^2) propagated from the pixel
/// noise `pixel_std` (px, per axis), the roll/pitch and gimbal noise
/// `angle_std` (rad), the heading noise `yaw_std` (rad) and the altitude
/// noise `altitude_std` (m), through the geolocation's Jacobian by central
/// differences. `None` when the ray (or a perturbed one) misses the ground.
pub fn relative_fix(
    pixel: Pixel,
    f: f64,
    attitude: Attitude,
    gimbal: GimbalAngles,
    altitude: f64,
    p: &EstimatorParams,
) -> Option<([f64; 2], Matrix2<f64>)> {
    // The inputs of the geolocation: u, v, roll, pitch, yaw, pan, tilt, H.
    let x0 = [
        pixel.u,
        pixel.v,
        attitude.roll,
        attitude.pitch,
        attitude.yaw,
        gimbal.pan,
        gimbal.tilt,
        altitude,
    ];
    let at = |x: &[f64; 8]| {
        let a = Attitude {
            roll: x[2],
            pitch: x[3],
            yaw: x[4],
        };
        let g = GimbalAngles { pan: x[5], tilt: x[6] };
        geolocate(Pixel::new(x[0], x[1]), f, a, g, [0.0, 0.0], x[7])
    };
    let z = at(&x0)?;
    let a = p.angle_std_rad;
    let stds = [
        p.pixel_std_px,
        p.pixel_std_px,
        a,
        a,
        p.yaw_std_rad,
        a,
        a,
        p.altitude_std_m,
    ];
    let mut r: Matrix2<f64> = Matrix2::zeros();
    for (i, std) in stds.iter().enumerate() {
        if *std <= 0.0 {
            continue;
        }
        // A step of a tenth of a sigma (central differences).
        let step = 0.1 * std;
        let (mut up, mut down) = (x0, x0);
        up[i] += step;
        down[i] -= step;
        let (a, b) = (at(&up)?, at(&down)?);
        let j = [(a[0] - b[0]) / (2.0 * step), (a[1] - b[1]) / (2.0 * step)];
        let v = std * std;
        r[(0, 0)] += v * j[0] * j[0];
        r[(0, 1)] += v * j[0] * j[1];
        r[(1, 1)] += v * j[1] * j[1];
    }
    r[(1, 0)] = r[(0, 1)];
    // A floor keeps the innovation invertible when every noise is zero.
    let floor = p.min_fix_std_m * p.min_fix_std_m;
    r[(0, 0)] += floor;
    r[(1, 1)] += floor;
    r.iter().all(|x: &f64| x.is_finite()).then_some((z, r))
}

/// The estimator of one vehicle.
#[derive(Debug, Clone)]
pub struct VelocityEstimator {
    params: EstimatorParams,
    focal_px: f64,
    filter: Option<TargetFilter>,
    /// Time of the last detection fused, seconds.
    last_fix: f64,
    /// The UAV's velocity at the filter's time, ENU m/s.
    uav_velocity: [f64; 2],
    yaw: f64,
    /// The wind of the last step, when known.
    wind: Option<[f64; 2]>,
}

impl VelocityEstimator {
    /// A new estimator with the `[estimator]` parameters and the camera's
    /// focal length `focal_px` (pixels).
    pub fn new(params: &EstimatorParams, focal_px: f64) -> Self {
        Self {
            params: params.clone(),
            focal_px,
            filter: None,
            last_fix: f64::NEG_INFINITY,
            uav_velocity: [0.0, 0.0],
            yaw: 0.0,
            wind: None,
        }
    }

    /// Replace the parameters, keeping the filter.
    pub fn set_params(&mut self, params: &EstimatorParams, focal_px: f64) {
        self.params = params.clone();
        self.focal_px = focal_px;
    }

    /// Forget the filter.
    pub fn reset(&mut self) {
        self.filter = None;
        self.last_fix = f64::NEG_INFINITY;
    }

    /// Take one (validated) observation in still air or unknown wind
    /// (case (c)): [`VelocityEstimator::observe_in_wind`] without a wind.
    pub fn observe(&mut self, obs: &Observation) -> Option<TargetEstimate> {
        self.observe_in_wind(obs, None)
    }

    /// Take one (validated) observation: predict to its capture time with
    /// the UAV's own motion (over the ground with `wind`, ENU m/s, through
    /// the air without), then fuse its detection if there is one. Returns
    /// the estimate at `obs.t`, or `None` before the first detection or
    /// after a restart. A wind appearing or vanishing restarts the filter,
    /// since its velocity changes frame.
    pub fn observe_in_wind(&mut self, obs: &Observation, wind: Option<[f64; 2]>) -> Option<TargetEstimate> {
        let p = &self.params;
        let (s, c) = obs.attitude.yaw.sin_cos();
        let air = [obs.airspeed * c, obs.airspeed * s];
        let v_uav = match wind {
            Some(w) => obs.ground_velocity.unwrap_or([air[0] + w[0], air[1] + w[1]]),
            None => air,
        };
        if let Some(f) = &self.filter {
            let dt = obs.t - f.t;
            if !(0.0..=p.max_gap_s).contains(&dt) || self.wind.is_some() != wind.is_some() {
                self.filter = None;
            }
        }
        if let Some(f) = &mut self.filter {
            let dt = obs.t - f.t;
            // The UAV's displacement over the step: the trapezoid of its
            // velocity at the two ends.
            let shift = [
                -0.5 * dt * (self.uav_velocity[0] + v_uav[0]),
                -0.5 * dt * (self.uav_velocity[1] + v_uav[1]),
            ];
            f.predict_shifted(obs.t, p.accel_std, shift);
        }
        self.uav_velocity = v_uav;
        self.yaw = obs.attitude.yaw;
        self.wind = wind;
        let fix = obs
            .pixel
            .and_then(|px| relative_fix(px, self.focal_px, obs.attitude, obs.gimbal, obs.altitude, p));
        if let Some((z, r)) = fix {
            match &mut self.filter {
                Some(f) => f.update_with_covariance(z, r),
                None => {
                    let std = r[(0, 0)].max(r[(1, 1)]).sqrt();
                    let mut f = TargetFilter::start(z, obs.t, std);
                    f.covariance[(0, 1)] = r[(0, 1)];
                    f.covariance[(1, 0)] = r[(1, 0)];
                    f.covariance[(0, 0)] = r[(0, 0)];
                    f.covariance[(1, 1)] = r[(1, 1)];
                    let vv = p.initial_speed_std_mps * p.initial_speed_std_mps;
                    f.covariance[(2, 2)] = vv;
                    f.covariance[(3, 3)] = vv;
                    self.filter = Some(f);
                }
            }
            self.last_fix = obs.t;
        }
        self.estimate()
    }

    /// The current estimate, without new data.
    pub fn estimate(&self) -> Option<TargetEstimate> {
        let f = self.filter.as_ref()?;
        let cov: Matrix4<f64> = f.covariance;
        let mut covariance = [[0.0; 4]; 4];
        for (i, row) in covariance.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = cov[(i, j)];
            }
        }
        Some(TargetEstimate {
            t: f.t,
            relative: f.position(),
            velocity: f.velocity(),
            wind: self.wind,
            covariance,
            yaw: self.yaw,
            since_fix_s: (f.t - self.last_fix).max(0.0),
        })
    }
}
