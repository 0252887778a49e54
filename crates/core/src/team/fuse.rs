//! The team's one estimate of its target, fused from every member's rays.
//!
//! A detection is a [`Ray`]: the camera's centre (the member's GPS position
//! and altitude, ENU metres, with their uncertainty), the unit direction of
//! the pixel `(u1, v1, f)` through the attitude and gimbal chain of
//! `docs/MODEL.md` (`geometry::world_from_camera`), an angular 1-sigma, and
//! the frame's capture time. The [`Fuser`] runs a Kalman filter on
//! `x = [p_x, p_y, p_z, v_x, v_y, b_1, ..., b_N]` (the target's ENU
//! position, metres, its height `p_z` on the members' altitude datum, its
//! ground velocity, m/s, and each member's horizontal GPS bias `b_i`, the
//! drift its GPS adds to its true position, metres): near-constant velocity
//! over the ground, the height a slow random walk, the biases first-order
//! Gauss-Markov. A common bias of all members is not observable, but it
//! moves the target and the members alike, so what a member's controller
//! takes, the target relative to the member (`p - gps_i + b_i`), does not
//! carry it. The biases are estimated only when `bias_std_m > 0`; the
//! default leaves them at zero (`docs/MODEL.md`, "Teams: the fused
//! estimate", says why). A ray says the target lies on its line: with `e1, e2` orthonormal
//! and perpendicular to the direction `d`, the measurement
//! `E^T (p - c) = 0` is linear in the position (the pseudo-linear bearing
//! form), with the noise `(sigma_theta rho)^2 I + E^T Sigma_c E` at the
//! predicted range `rho`. One ray leaves the position along its line to the
//! height prior (`FuseParams::height_std_m`, soft flat ground); two rays
//! that cross fix the point, its height included, so the fused estimate
//! needs no flat ground (`docs/MODEL.md`, "Teams: the fused estimate").
//!
//! Rays arrive out of order by a frame or so (members' links differ): the
//! filter commits only rays older than `lag_s` behind the newest, keeps the
//! younger ones pending, and an estimate at any time replays the pending
//! rays in capture order on a copy. A ray older than the committed state is
//! refused and counted; so is one the innovation gate rejects. A gap of
//! `max_gap_s` without a ray ends the estimate (`None`): every member then
//! falls back to its own estimator. This module is pure: no clock, no I/O;
//! it never touches a controller.

use nalgebra::{DMatrix, DVector, Matrix2, Vector2, Vector3};

use crate::config::EstimatorParams;
use crate::controller::estimator::TargetEstimate;
use crate::geometry::{self, Attitude, GimbalAngles, Pixel};

/// The fused filter's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct FuseParams {
    /// White-acceleration 1-sigma of the target over the ground, m/s^2.
    pub accel_std: f64,
    /// The height prior of the target on the members' datum, metres.
    pub height_prior_m: f64,
    /// Its 1-sigma, metres (the softness of the flat-ground start).
    pub height_std_m: f64,
    /// Random walk of the height, m/sqrt(s).
    pub height_walk: f64,
    /// Initial 1-sigma of each velocity component, m/s.
    pub initial_speed_std_mps: f64,
    /// A gap without rays longer than this ends the estimate, seconds.
    pub max_gap_s: f64,
    /// Rays younger than this behind the newest stay pending, seconds.
    pub lag_s: f64,
    /// Innovation gate: the squared Mahalanobis distance (2 degrees of
    /// freedom) above which a ray is refused.
    pub gate: f64,
    /// 1-sigma of each member's GPS bias per axis, metres; 0 (the default)
    /// leaves the biases out (fixed at zero), and the rays' origin 1-sigma
    /// must then carry the drift.
    pub bias_std_m: f64,
    /// Correlation time of the GPS bias, seconds.
    pub bias_time_s: f64,
}

impl FuseParams {
    /// Parameters from the members' `[estimator]` section (acceleration,
    /// initial speed, gap) and a camera frame period `frame_s` (seconds,
    /// the lag is one and a half frames).
    pub fn from_estimator(p: &EstimatorParams, frame_s: f64) -> Self {
        Self {
            accel_std: p.accel_std,
            height_prior_m: 0.0,
            height_std_m: 20.0,
            height_walk: 0.05,
            initial_speed_std_mps: p.initial_speed_std_mps,
            max_gap_s: p.max_gap_s,
            lag_s: 1.5 * frame_s,
            gate: 25.0,
            bias_std_m: 0.0,
            bias_time_s: 60.0,
        }
    }
}

/// One member's detection as a ray in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// The member (an index into the team).
    pub member: usize,
    /// The frame's capture time, seconds.
    pub t: f64,
    /// The camera's centre, ENU metres (`z` up, on the altitude datum).
    pub origin: [f64; 3],
    /// Unit direction towards the target, ENU.
    pub direction: [f64; 3],
    /// 1-sigma of the direction, radians (per axis, isotropic).
    pub angle_std_rad: f64,
    /// 1-sigma of the origin's horizontal position, metres (the GPS's white
    /// noise; its bias is the filter's state).
    pub origin_std_m: f64,
    /// 1-sigma of the origin's height, metres (baro).
    pub height_std_m: f64,
}

impl Ray {
    /// The ray of `pixel` (pixels from the image centre, focal length
    /// `focal_px`) seen with `attitude` and `gimbal` from `position` (ENU
    /// metres, GPS, white 1-sigma `gps_std_m`) at `altitude` metres, captured at
    /// `t` by `member`; its angular 1-sigma combines the pixel noise, the
    /// two tilt-like angles (roll or pitch with the gimbal's tilt) and the
    /// heading, from `[estimator]`. `None` for a non-finite ray.
    #[allow(clippy::too_many_arguments)]
    pub fn of_detection(
        member: usize,
        t: f64,
        pixel: Pixel,
        focal_px: f64,
        attitude: Attitude,
        gimbal: GimbalAngles,
        position: [f64; 2],
        altitude: f64,
        gps_std_m: f64,
        p: &EstimatorParams,
    ) -> Option<Ray> {
        let d = geometry::world_from_camera(attitude, gimbal) * Vector3::new(pixel.u, pixel.v, focal_px);
        let n = d.norm();
        if !(n.is_finite() && n > 0.0 && t.is_finite() && altitude.is_finite()) {
            return None;
        }
        let d = d / n;
        let px = p.pixel_std_px / focal_px.max(1.0);
        let a = p.angle_std_rad;
        let angle = (px * px + 2.0 * a * a + p.yaw_std_rad * p.yaw_std_rad).sqrt();
        Some(Ray {
            member,
            t,
            origin: [position[0], position[1], altitude],
            direction: [d.x, d.y, d.z],
            angle_std_rad: angle,
            origin_std_m: gps_std_m,
            height_std_m: p.altitude_std_m,
        })
    }

    fn c(&self) -> Vector3<f64> {
        Vector3::from(self.origin)
    }

    fn d(&self) -> Vector3<f64> {
        Vector3::from(self.direction)
    }

    /// Two unit vectors perpendicular to the direction and to each other.
    fn basis(&self) -> (Vector3<f64>, Vector3<f64>) {
        let d = self.d();
        let helper = if d.z.abs() < 0.9 { Vector3::z() } else { Vector3::x() };
        let e1 = d.cross(&helper).normalize();
        (e1, d.cross(&e1))
    }
}

/// The most members one fuser takes.
pub const MAX_MEMBERS: usize = 8;

/// The state's first bias index.
const B0: usize = 5;

/// The fused estimate at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fused {
    /// The time of the estimate, seconds.
    pub t: f64,
    /// The target's ENU position, metres (`z` its height on the datum).
    pub position: [f64; 3],
    /// Its ground velocity, ENU m/s.
    pub velocity: [f64; 2],
    /// The covariance of `[p_x, p_y, p_z, v_x, v_y]`, row-major.
    pub covariance: [[f64; 5]; 5],
    /// Seconds since the last ray fused.
    pub since_fix_s: f64,
    /// Each member's estimated GPS bias, ENU metres (zero past the team).
    pub bias: [[f64; 2]; MAX_MEMBERS],
    /// Each member's view: the covariance of
    /// `[p_x + b_x, p_y + b_y, v_x, v_y]`, row-major.
    pub view_covariance: [[[f64; 4]; 4]; MAX_MEMBERS],
}

impl Fused {
    /// The estimate as member `member`'s controller takes it
    /// (`controller::estimator::TargetEstimate`): the target relative to the
    /// member, `p - gps + b` for its GPS `position` (its covariance grown by
    /// the GPS's white 1-sigma `gps_std_m`), the ground velocity, the
    /// member's `wind` and heading `yaw` (radians) at the same time.
    pub fn for_member(
        &self,
        member: usize,
        position: [f64; 2],
        gps_std_m: f64,
        wind: Option<[f64; 2]>,
        yaw: f64,
    ) -> TargetEstimate {
        let m = member.min(MAX_MEMBERS - 1);
        let mut covariance = self.view_covariance[m];
        covariance[0][0] += gps_std_m * gps_std_m;
        covariance[1][1] += gps_std_m * gps_std_m;
        let b = self.bias[m];
        TargetEstimate {
            t: self.t,
            relative: [
                self.position[0] - position[0] + b[0],
                self.position[1] - position[1] + b[1],
            ],
            velocity: self.velocity,
            wind,
            covariance,
            yaw,
            since_fix_s: self.since_fix_s,
        }
    }

    /// The 1-sigma of the horizontal position's east and north, metres.
    pub fn position_std(&self) -> [f64; 2] {
        [
            self.covariance[0][0].max(0.0).sqrt(),
            self.covariance[1][1].max(0.0).sqrt(),
        ]
    }
}

/// The filter's state at one time.
#[derive(Debug, Clone, PartialEq)]
struct State {
    t: f64,
    x: DVector<f64>,
    p: DMatrix<f64>,
    last_fix: f64,
}

/// What the fuser refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refused {
    /// Rays older than the committed state, not finite, or of a member
    /// past the team.
    pub late: u64,
    /// Rays the innovation gate rejected.
    pub gated: u64,
    /// Rays with a direction that never reaches the height prior's ground
    /// while no estimate exists yet.
    pub no_start: u64,
}

/// The team's fused filter (see the module docs).
#[derive(Debug, Clone)]
pub struct Fuser {
    params: FuseParams,
    members: usize,
    committed: Option<State>,
    pending: Vec<Ray>,
    refused: Refused,
}

impl Fuser {
    /// An empty fuser for `members` members (at most [`MAX_MEMBERS`]).
    pub fn new(params: FuseParams, members: usize) -> Self {
        Self {
            params,
            members: members.clamp(1, MAX_MEMBERS),
            committed: None,
            pending: Vec::new(),
            refused: Refused::default(),
        }
    }

    /// What was refused so far.
    pub fn refused(&self) -> Refused {
        self.refused
    }

    /// Take one ray. Returns `false` (and counts it) when it is older than
    /// the committed state, not finite, or of a member past the team.
    pub fn push(&mut self, ray: Ray) -> bool {
        let finite = ray.t.is_finite()
            && ray.origin.iter().chain(&ray.direction).all(|x| x.is_finite())
            && ray.angle_std_rad.is_finite();
        let late = self.committed.as_ref().is_some_and(|s| ray.t < s.t - 1e-9);
        if !finite || late || ray.member >= self.members {
            self.refused.late += 1;
            return false;
        }
        let at = self.pending.partition_point(|r| r.t <= ray.t);
        self.pending.insert(at, ray);
        let newest = self.pending.last().map_or(ray.t, |r| r.t);
        let due = self.pending.partition_point(|r| r.t <= newest - self.params.lag_s);
        let ready: Vec<Ray> = self.pending.drain(..due).collect();
        let mut state = self.committed.take();
        for r in &ready {
            let (s, refused) = apply(state, r, &self.params, self.members);
            state = s;
            self.count(refused);
        }
        self.committed = state;
        true
    }

    fn count(&mut self, refused: Option<Refusal>) {
        match refused {
            Some(Refusal::Gated) => self.refused.gated += 1,
            Some(Refusal::NoStart) => self.refused.no_start += 1,
            None => {}
        }
    }

    /// The estimate at `t` (seconds): the committed state with the pending
    /// rays captured by `t` replayed in order, predicted to `t`. `None`
    /// before the first ray and once the last ray fused is more than
    /// `max_gap_s` before `t`.
    pub fn estimate(&self, t: f64) -> Option<Fused> {
        let mut state = self.committed.clone();
        for r in self.pending.iter().filter(|r| r.t <= t) {
            state = apply(state, r, &self.params, self.members).0;
        }
        let mut s = state?;
        let gap = t - s.last_fix;
        if gap.is_nan() || gap > self.params.max_gap_s {
            return None;
        }
        predict(&mut s, t, &self.params);
        let ok = s.x.iter().all(|x| x.is_finite()) && s.p.iter().all(|x| x.is_finite());
        ok.then(|| fused_of(&s, self.members, t))
    }
}

/// The output of state `s` at `t`.
fn fused_of(s: &State, members: usize, t: f64) -> Fused {
    let mut covariance = [[0.0; 5]; 5];
    for (i, row) in covariance.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = s.p[(i, j)];
        }
    }
    let mut bias = [[0.0; 2]; MAX_MEMBERS];
    let mut view_covariance = [[[0.0; 4]; 4]; MAX_MEMBERS];
    for m in 0..members {
        let b = B0 + 2 * m;
        bias[m] = [s.x[b], s.x[b + 1]];
        // The view [p_x + b_x, p_y + b_y, v_x, v_y] = A x.
        let mut a = DMatrix::zeros(4, s.x.len());
        a[(0, 0)] = 1.0;
        a[(0, b)] = 1.0;
        a[(1, 1)] = 1.0;
        a[(1, b + 1)] = 1.0;
        a[(2, 3)] = 1.0;
        a[(3, 4)] = 1.0;
        let c = &a * &s.p * a.transpose();
        for (i, row) in view_covariance[m].iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = c[(i, j)];
            }
        }
    }
    Fused {
        t,
        position: [s.x[0], s.x[1], s.x[2]],
        velocity: [s.x[3], s.x[4]],
        covariance,
        since_fix_s: (t - s.last_fix).max(0.0),
        bias,
        view_covariance,
    }
}

/// Why a ray did not change the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Refusal {
    Gated,
    NoStart,
}

/// The state after `ray`: a start from it, a restart after a long gap, or
/// a prediction to its time and its update.
fn apply(state: Option<State>, ray: &Ray, p: &FuseParams, members: usize) -> (Option<State>, Option<Refusal>) {
    let state = state.filter(|s| ray.t - s.last_fix <= p.max_gap_s);
    let Some(mut s) = state else {
        let started = start(ray, p, members);
        let refusal = started.is_none().then_some(Refusal::NoStart);
        return (started, refusal);
    };
    predict(&mut s, ray.t, p);
    let refusal = update(&mut s, ray, p);
    (Some(s), refusal)
}

/// A new state from one ray: its crossing with the height prior's plane,
/// uncertain along the ray by the prior's 1-sigma over the ray's slope and
/// across it by the ray's angle at that range; the biases at zero with
/// their prior.
fn start(ray: &Ray, p: &FuseParams, members: usize) -> Option<State> {
    let (c, d) = (ray.c(), ray.d());
    if d.z > -1e-3 {
        return None;
    }
    let s = (p.height_prior_m - c.z) / d.z;
    if !(s > 0.0 && s.is_finite()) {
        return None;
    }
    let pos = c + s * d;
    let along = p.height_std_m / -d.z;
    let across = ray.angle_std_rad * s + ray.origin_std_m + p.bias_std_m;
    let dd = d * d.transpose();
    let pp = (nalgebra::Matrix3::identity() - dd) * across * across + dd * along * along;
    let n = B0 + 2 * members;
    let mut cov = DMatrix::zeros(n, n);
    for i in 0..3 {
        for j in 0..3 {
            cov[(i, j)] = pp[(i, j)];
        }
    }
    let vv = p.initial_speed_std_mps * p.initial_speed_std_mps;
    cov[(3, 3)] = vv;
    cov[(4, 4)] = vv;
    for k in B0..n {
        cov[(k, k)] = p.bias_std_m * p.bias_std_m;
    }
    let mut x = DVector::zeros(n);
    x[0] = pos.x;
    x[1] = pos.y;
    x[2] = pos.z;
    Some(State {
        t: ray.t,
        x,
        p: cov,
        last_fix: ray.t,
    })
}

/// Predict `s` to `t` (seconds; backwards too, for a query before the
/// state's time): near-constant velocity over the ground, the height a
/// random walk, the biases Gauss-Markov.
fn predict(s: &mut State, t: f64, p: &FuseParams) {
    let dt = t - s.t;
    if dt == 0.0 {
        return;
    }
    let n = s.x.len();
    let mut f = DMatrix::identity(n, n);
    f[(0, 3)] = dt;
    f[(1, 4)] = dt;
    let h = dt.abs();
    let q = p.accel_std * p.accel_std;
    let mut qm = DMatrix::zeros(n, n);
    for (pi, vi) in [(0, 3), (1, 4)] {
        qm[(pi, pi)] = q * h.powi(3) / 3.0;
        qm[(pi, vi)] = q * h * h / 2.0 * dt.signum();
        qm[(vi, pi)] = qm[(pi, vi)];
        qm[(vi, vi)] = q * h;
    }
    qm[(2, 2)] = p.height_walk * p.height_walk * h;
    let phi = (-h / p.bias_time_s.max(1e-3)).exp();
    let bq = p.bias_std_m * p.bias_std_m * (1.0 - phi * phi);
    for k in B0..n {
        f[(k, k)] = if dt > 0.0 { phi } else { 1.0 / phi };
        qm[(k, k)] = bq;
    }
    s.x = &f * &s.x;
    s.p = &f * &s.p * f.transpose() + qm;
    s.t = t;
}

/// The ray's update of `s` (at the ray's time), or the reason it was
/// refused. The ray's true origin is its GPS origin less the member's bias,
/// so the measurement `E^T (p - c + b) = 0` is linear in the position and
/// the bias.
fn update(s: &mut State, ray: &Ray, p: &FuseParams) -> Option<Refusal> {
    let (e1, e2) = ray.basis();
    let n = s.x.len();
    let b = B0 + 2 * ray.member;
    if b + 1 >= n {
        return Some(Refusal::Gated);
    }
    let mut h = DMatrix::zeros(2, n);
    for k in 0..3 {
        h[(0, k)] = e1[k];
        h[(1, k)] = e2[k];
    }
    for k in 0..2 {
        h[(0, b + k)] = e1[k];
        h[(1, b + k)] = e2[k];
    }
    let pos = Vector3::new(s.x[0], s.x[1], s.x[2]);
    let bias = Vector3::new(s.x[b], s.x[b + 1], 0.0);
    let rel = pos - ray.c() + bias;
    let rho = rel.norm().max(1.0);
    let y = -Vector2::new(e1.dot(&rel), e2.dot(&rel));
    let sc = nalgebra::Matrix3::from_diagonal(&Vector3::new(
        ray.origin_std_m * ray.origin_std_m,
        ray.origin_std_m * ray.origin_std_m,
        ray.height_std_m * ray.height_std_m,
    ));
    let e = nalgebra::Matrix3x2::from_columns(&[e1, e2]);
    let a = ray.angle_std_rad * rho;
    let r = Matrix2::identity() * a * a + e.transpose() * sc * e;
    let ph = &s.p * h.transpose();
    let hph = &h * &ph;
    let sm = Matrix2::new(hph[(0, 0)], hph[(0, 1)], hph[(1, 0)], hph[(1, 1)]) + r;
    let Some(si) = sm.try_inverse() else {
        return Some(Refusal::Gated);
    };
    if (y.transpose() * si * y)[0] > p.gate {
        return Some(Refusal::Gated);
    }
    let si = DMatrix::from_column_slice(2, 2, si.as_slice());
    let k = &ph * si;
    let yd = DVector::from_column_slice(y.as_slice());
    s.x += &k * yd;
    // Joseph form: the covariance stays symmetric and positive.
    let ikh = DMatrix::identity(n, n) - &k * &h;
    let rd = DMatrix::from_column_slice(2, 2, r.as_slice());
    s.p = &ikh * &s.p * ikh.transpose() + &k * rd * k.transpose();
    s.last_fix = ray.t;
    None
}

#[cfg(test)]
mod tests;
