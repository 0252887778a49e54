//! What a mount's GIMBAL_DEVICE_ATTITUDE_STATUS means, per mount: the
//! camera's direction in the aircraft's body frame, from the reported
//! quaternion, its flags and the aircraft's attitude (`docs/MODEL.md`,
//! "The gimbal as the autopilots report it").
//!
//! The protocol (common.xml) says the quaternion is the camera's attitude
//! with roll and pitch relative to the horizon and the yaw relative to the
//! vehicle's heading (flag 32) or to north (flag 64; YAW_LOCK without
//! either: north). The mounts measured on the real autopilots do not report
//! that:
//!
//! - ArduPlane 4.6's servo mount reports its **servo joint angles in the
//!   body frame** as `from_euler(roll, pitch, yaw)`, whatever its flags say
//!   (`AP_Mount_Servo::get_attitude_quaternion`, `_angle_bf_output_rad`),
//!   and the mechanism chains the joints pan, then roll, then tilt: the
//!   camera's body attitude is `Rz(yaw) Rx(roll) Ry(pitch)`
//!   ([`MountReport::ServoJoints`]);
//! - PX4 1.15's AUX gimbal reports its outputs, body frame, as a plain
//!   body-frame attitude `Rz(yaw) Ry(pitch) Rx(roll)` ([`MountReport::Body`]);
//! - a MAVLink gimbal that follows the specification
//!   ([`MountReport::Horizon`]) is converted with the aircraft's attitude.
//!
//! This is the seam a per-autopilot adapter fills (`gimbal.report`, by
//! autopilot when `auto`). Pure arithmetic: no I/O, no MAVLink types.

use crate::geometry::{rot_x as rx, rot_y as ry, rot_z as rz, wrap_pi};
use nalgebra::{Matrix2, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

/// What the quaternion of a GIMBAL_DEVICE_ATTITUDE_STATUS means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MountReport {
    /// By autopilot: ArduPilot `servo_joints`, PX4 `body`.
    Auto,
    /// Joint angles in the body frame as Euler angles; the mechanism is
    /// pan on the airframe, roll on the pan, tilt carrying the camera
    /// (ArduPilot's servo mount).
    ServoJoints,
    /// The camera's attitude in the body frame (PX4's AUX gimbal).
    Body,
    /// The specification: roll and pitch relative to the horizon, yaw
    /// relative to the heading (flag 32) or to north (flag 64, or YAW_LOCK
    /// without a frame flag).
    Horizon,
}

/// A mount's joint limits, rad, `(min, max)` per joint, as
/// GIMBAL_MANAGER_INFORMATION gives them: ArduPilot sends its MNT1_ROLL,
/// _PITCH and _YAW_MIN/MAX (`AP_Mount_Backend::send_gimbal_manager_information`).
/// Its servo mount drives each servo only within them
/// (`SRV_Channels::move_servo` constrains the output) and holds its pitch
/// and yaw targets within them (`update_angle_target_from_rate`), but
/// reports its outputs before that clamp (`_angle_bf_output_rad`): a
/// levelled tilt of -95 deg is a servo at -90.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// The roll joint's, rad.
    pub roll: (f64, f64),
    /// The tilt (pitch) joint's, rad.
    pub pitch: (f64, f64),
    /// The pan (yaw) joint's, body frame, rad.
    pub yaw: (f64, f64),
}

impl JointLimits {
    /// The limits if every one is finite and no minimum exceeds its maximum.
    pub fn new(roll: (f64, f64), pitch: (f64, f64), yaw: (f64, f64)) -> Option<Self> {
        let ok = |(lo, hi): (f64, f64)| lo.is_finite() && hi.is_finite() && lo <= hi;
        (ok(roll) && ok(pitch) && ok(yaw)).then_some(Self { roll, pitch, yaw })
    }

    /// The joints `(roll, tilt, pan)` the servos take for the outputs
    /// `(roll, tilt, pan)`: each held to its limits.
    pub fn joints(&self, (roll, tilt, pan): (f64, f64, f64)) -> (f64, f64, f64) {
        let within = |x: f64, (lo, hi): (f64, f64)| x.clamp(lo, hi);
        (within(roll, self.roll), within(tilt, self.pitch), within(pan, self.yaw))
    }
}

/// GIMBAL_DEVICE_FLAGS_YAW_LOCK.
pub const YAW_LOCK: u16 = 16;
/// GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME (common.xml `GIMBAL_DEVICE_FLAGS`;
/// 2048 is a capability, GIMBAL_DEVICE_CAP_FLAGS_SUPPORTS_INFINITE_YAW).
pub const YAW_IN_VEHICLE_FRAME: u16 = 32;
/// GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME (4096 is
/// GIMBAL_DEVICE_CAP_FLAGS_SUPPORTS_YAW_IN_EARTH_FRAME, a capability).
pub const YAW_IN_EARTH_FRAME: u16 = 64;

/// Whether the flags put the yaw relative to north (the specification's
/// reading; only [`MountReport::Horizon`] uses it).
pub fn yaw_in_earth_frame(flags: u16) -> bool {
    flags & YAW_IN_EARTH_FRAME != 0 || (flags & YAW_LOCK != 0 && flags & YAW_IN_VEHICLE_FRAME == 0)
}

/// The servo joints `(roll, tilt, pan)`, radians, that ArduPilot's servo
/// mount reported as `q = from_euler(roll, tilt, pan)`.
///
/// A quaternion holds two sets of Z-Y-X angles, `(r, p, y)` and
/// `(r + pi, pi - p, y + pi)`, one rotation; the extraction gives the one
/// with `|p| <= 90 deg`. The mechanism chains the joints in another order
/// (`Rz(pan) Rx(roll) Ry(tilt)`), where the two sets are two directions,
/// and the servo mount reports a tilt beyond -90 deg whenever its levelling
/// carries the earth-frame target past it (a target of -90, the aircraft's
/// lean subtracted). The roll joint is the mount's roll target (0 under
/// GIMBAL_MANAGER_SET_PITCHYAW) minus the lean, never near 180 deg: the set
/// whose roll is within +-90 deg is the servos'. `None` for a degenerate
/// quaternion.
pub fn servo_joints(q: [f64; 4]) -> Option<(f64, f64, f64)> {
    let (r, p, y) = super::frames::euler_from_quaternion(q)?;
    if r.abs() <= FRAC_PI_2 {
        return Some((r, p, y));
    }
    Some((wrap_pi(r + PI), wrap_pi(PI - p), wrap_pi(y + PI)))
}

/// The lean `(L_x, L_y)` ArduPilot's servo mount takes off its roll and
/// tilt servos with the pan at `pan`: the aircraft's `(roll, pitch)` turned
/// by `-pan` (`AP_Mount_Servo::update_angle_outputs`).
fn servo_lean(pan: f64, (roll, pitch): (f64, f64)) -> (f64, f64) {
    let (s, c) = pan.sin_cos();
    (roll * c + pitch * s, -roll * s + pitch * c)
}

/// One servo mount report: its quaternion, the aircraft's `(roll, pitch)`
/// it was levelled with, and its time (autopilot boot time, s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoReport {
    /// GIMBAL_DEVICE_ATTITUDE_STATUS's quaternion (w, x, y, z).
    pub q: [f64; 4],
    /// The aircraft's `(roll, pitch)` when it came, rad.
    pub lean: (f64, f64),
    /// Its `time_boot_ms`, s.
    pub t: f64,
}

/// The longest gap between two reports whose difference gives the mount's
/// motion, and the furthest a report is carried forward, s: a stream at
/// 10 Hz or faster (ArduPlane grants 40) stays within them.
const MOTION_GAP_S: f64 = 0.2;
const ADVANCE_MAX_S: f64 = 0.1;

/// Targets that moved faster than this between two reports, rad/s, did
/// not move: the quaternion's pan and roll trade places near the nadir,
/// where one report's Euler angles can differ from the last by tens of
/// degrees for a small turn of the camera.
const MOTION_MAX_RAD_S: f64 = 4.0;

/// The servo mount's earth-frame targets of a report: the roll and tilt
/// joints with the lean added back, and the body-frame pan.
fn servo_targets(r: &ServoReport) -> Option<[f64; 3]> {
    let (roll_s, tilt_s, pan) = servo_joints(r.q)?;
    let (x, y) = servo_lean(pan, r.lean);
    Some([roll_s + x, tilt_s + y, pan])
}

/// A servo mount's latest report `now_report` as the mount reports it at
/// `t`, levelled with the aircraft's `lean` there: the earth-frame targets
/// carried forward at the rate they moved since the report `before` (the
/// mount integrates rate setpoints into them, and its report reaches the
/// bridge a mount cycle after the attitude of the same instant), then the
/// lean taken off again. The joints follow the lean at the mount's own
/// rate (50 Hz), so a report read with a later attitude is levelled anew.
/// Without a usable `before` (none, out of order, more than 0.2 s apart,
/// or a motion faster than 4 rad/s) the targets are kept as reported. `None` for a degenerate
/// quaternion.
pub fn servo_at(now_report: ServoReport, before: Option<ServoReport>, lean: (f64, f64), t: f64) -> Option<[f64; 4]> {
    let mut e = servo_targets(&now_report)?;
    let age = (t - now_report.t).clamp(0.0, ADVANCE_MAX_S);
    let motion = before.and_then(|b| {
        let dt = now_report.t - b.t;
        let was = servo_targets(&b)?;
        let rate = [0, 1, 2].map(|i| wrap_pi(e[i] - was[i]) / dt);
        (dt > 0.0 && dt <= MOTION_GAP_S && rate.iter().all(|r| r.abs() <= MOTION_MAX_RAD_S)).then_some(rate)
    });
    if let Some(rate) = motion {
        for (target, rate) in e.iter_mut().zip(rate) {
            *target += rate * age;
        }
    }
    let (x, y) = servo_lean(e[2], lean);
    Some(super::frames::quaternion_from_euler(e[0] - x, e[1] - y, wrap_pi(e[2])))
}

/// The FRD direction `(cos p cos y, cos p sin y, -sin p)` as `(yaw, pitch)`.
fn yaw_pitch_of(d: &Vector3<f64>) -> (f64, f64) {
    (d.y.atan2(d.x), (-d.z).clamp(-1.0, 1.0).asin())
}

fn direction(yaw: f64, pitch: f64) -> Vector3<f64> {
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    Vector3::new(cp * cy, cp * sy, -sp)
}

/// The camera's optical axis in the body frame (FRD) as a MAVLink gimbal's
/// `(yaw, pitch)`, radians (yaw positive right of the nose, pitch positive
/// up), from the reported quaternion `q` (w, x, y, z), its `flags`, and the
/// aircraft's NED attitude `(roll, pitch, yaw)`, radians. A servo mount's
/// joints are held to its `limits` when known (it reports them unclamped,
/// [`JointLimits`]). `None` for a degenerate quaternion or a `report` of
/// `Auto` (resolve it first).
pub fn body_direction(
    report: MountReport,
    q: [f64; 4],
    flags: u16,
    attitude: (f64, f64, f64),
    limits: Option<&JointLimits>,
) -> Option<(f64, f64)> {
    let euler = || super::frames::euler_from_quaternion(q);
    let camera_in_body = match report {
        MountReport::Auto => return None,
        MountReport::ServoJoints => {
            let joints = servo_joints(q)?;
            let (r, p, y) = limits.map_or(joints, |l| l.joints(joints));
            rz(y) * rx(r) * ry(p)
        }
        MountReport::Body => {
            let (r, p, y) = euler()?;
            rz(y) * ry(p) * rx(r)
        }
        MountReport::Horizon => {
            let (r, p, y) = euler()?;
            let (roll, pitch, heading) = attitude;
            let world_from_body = rz(heading) * ry(pitch) * rx(roll);
            let frame = if yaw_in_earth_frame(flags) { 0.0 } else { heading };
            world_from_body.transpose() * rz(frame) * rz(y) * ry(p) * rx(r)
        }
    };
    Some(yaw_pitch_of(&(camera_in_body * Vector3::x())))
}

/// The aircraft's lean for [`mount_rates`]: its roll and pitch (NED/FRD),
/// rad, and their rates of change (Euler rates, [`super::frames::euler_rates`]),
/// rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Lean {
    /// Roll, positive right wing down, rad.
    pub roll: f64,
    /// Pitch, positive nose up, rad.
    pub pitch: f64,
    /// The roll's rate of change, rad/s.
    pub roll_rate: f64,
    /// The pitch's rate of change, rad/s.
    pub pitch_rate: f64,
}

/// How far the 2x2 solve of [`mount_rates`] is damped (damped least
/// squares, `x = J^T (J J^T + DAMPING^2 I)^-1 b`): off the singular
/// directions it changes a rate by `DAMPING^2 / s^2` of itself for a
/// singular value `s` (0.1 % at `s = 1`), and at a singular value of zero
/// it bounds each rate by `|b| / (2 DAMPING)`.
pub const DAMPING: f64 = 0.03;

/// The step of the finite differences of [`mount_rates`], rad.
const STEP: f64 = 1e-6;

/// The rates `(yaw_rate, pitch_rate)`, rad/s, to send a mount so that the
/// camera's direction in the body frame turns at `body_rates` (its body
/// yaw rate, positive right, and body pitch rate, positive up, rad/s: the
/// station's `-pan_rate`, `tilt_rate`), given its report `q`/`flags` and
/// the aircraft's NED `attitude` and [`Lean`].
///
/// The mounts take the rates of GIMBAL_MANAGER_SET_PITCHYAW (and
/// SET_ATTITUDE) in their own frames (`docs/MODEL.md`, "The gimbal as the
/// autopilots report it"):
///
/// - ArduPilot's servo mount integrates the pitch rate into an
///   **earth-frame** pitch target `P` and the yaw rate into a body-frame
///   yaw `Y` (no yaw lock), and levels: pan servo `Y`, roll servo `R0 -
///   (roll cos Y + pitch sin Y)`, tilt servo `P - (-roll sin Y + pitch cos
///   Y)` (`AP_Mount_Servo::update_angle_outputs`), the camera
///   `Rz(pan) Rx(roll_s) Ry(tilt_s)` ([`MountReport::ServoJoints`]);
/// - a mount of the specification ([`MountReport::Horizon`]) keeps its yaw
///   `Y` from the heading and its pitch `P` from the horizon: the camera
///   axis is `(Ry(pitch) Rx(roll))^T dir(Y, P)` in the body;
/// - PX4's AUX gimbal takes body-frame rates ([`MountReport::Body`]):
///   `body_rates` unchanged.
///
/// In both levelled cases the body direction is `f(Y, P, roll, pitch)`;
/// with `J = df/d(Y, P)` and `J_att = df/d(roll, pitch)` (central finite
/// differences at the reported state) the rates solve
/// `J (Y', P') = body_rates - J_att (roll', pitch')`, damped
/// ([`DAMPING`]) where `J` is singular: the camera on the body's down or up
/// axis (where its body yaw is undefined), or the tilt joint at +-90 deg
/// (pan and tilt then move it alike). With the servo mount's `limits`
/// known, its joints are held to them and no rate drives a joint further
/// into its stop (`servo::rates`). The result is finite; the caller clips
/// it to its limits. `None` for a degenerate quaternion, a `report` of
/// `Auto`, or anything not finite.
pub fn mount_rates(
    report: MountReport,
    q: [f64; 4],
    flags: u16,
    attitude: (f64, f64, f64),
    lean: Lean,
    body_rates: (f64, f64),
    limits: Option<&JointLimits>,
) -> Option<(f64, f64)> {
    let all = [
        lean.roll,
        lean.pitch,
        lean.roll_rate,
        lean.pitch_rate,
        body_rates.0,
        body_rates.1,
    ];
    if !all.iter().all(|x| x.is_finite()) {
        return None;
    }
    // The mount's state (Y, P) now, and f(Y, P, roll, pitch).
    match report {
        MountReport::Auto => None,
        MountReport::Body => Some(body_rates),
        MountReport::ServoJoints => servo::rates(q, lean, body_rates, limits),
        MountReport::Horizon => {
            let (yaw_b, pitch_b) = body_direction(report, q, flags, attitude, None)?;
            let level = |roll: f64, pitch: f64| ry(pitch) * rx(roll);
            let (y, p) = yaw_pitch_of(&(level(lean.roll, lean.pitch) * direction(yaw_b, pitch_b)));
            let f = |[y, p, roll, pitch]: [f64; 4]| yaw_pitch_of(&(level(roll, pitch).transpose() * direction(y, p)));
            solve(f, [y, p, lean.roll, lean.pitch], lean, body_rates)
        }
    }
}

/// `J = df/d(Y, P)` and `J_att = df/d(roll, pitch)` of the map `f` at
/// `at` (Y, P, roll, pitch), central differences, the yaw's wrapped.
fn jacobians(f: impl Fn([f64; 4]) -> (f64, f64), at: [f64; 4]) -> (Matrix2<f64>, Matrix2<f64>) {
    let column = |k: usize| {
        let (mut plus, mut minus) = (at, at);
        plus[k] += STEP;
        minus[k] -= STEP;
        let (a, b) = (f(plus), f(minus));
        Vector2::new(wrap_pi(a.0 - b.0), a.1 - b.1) / (2.0 * STEP)
    };
    (
        Matrix2::from_columns(&[column(0), column(1)]),
        Matrix2::from_columns(&[column(2), column(3)]),
    )
}

/// What the mount's own rates must do: `body_rates` less the lean's share.
fn wanted(j_att: &Matrix2<f64>, lean: Lean, body_rates: (f64, f64)) -> Vector2<f64> {
    Vector2::new(body_rates.0, body_rates.1) - j_att * Vector2::new(lean.roll_rate, lean.pitch_rate)
}

/// The damped solve of [`mount_rates`] for the map `f` at `at` (Y, P,
/// roll, pitch).
fn solve(f: impl Fn([f64; 4]) -> (f64, f64), at: [f64; 4], lean: Lean, body_rates: (f64, f64)) -> Option<(f64, f64)> {
    let (j, j_att) = jacobians(f, at);
    let b = wanted(&j_att, lean, body_rates);
    let x = j.transpose() * (j * j.transpose() + Matrix2::identity() * DAMPING.powi(2)).try_inverse()? * b;
    (x.x.is_finite() && x.y.is_finite()).then_some((x.x, x.y))
}

/// The damped solve for the mount rate `k` (0: Y', 1: P') alone, the other
/// fixed at `other`: `x_k = J_k . b' / (|J_k|^2 + DAMPING^2)`.
fn solve_one(
    f: impl Fn([f64; 4]) -> (f64, f64),
    at: [f64; 4],
    (k, other): (usize, f64),
    lean: Lean,
    body_rates: (f64, f64),
) -> Option<f64> {
    let (j, j_att) = jacobians(f, at);
    let b = wanted(&j_att, lean, body_rates) - j.column(1 - k) * other;
    let col = j.column(k);
    let x = col.dot(&b) / (col.norm_squared() + DAMPING.powi(2));
    x.is_finite().then_some(x)
}

mod servo;
#[cfg(test)]
mod tests;
