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
/// aircraft's NED attitude `(roll, pitch, yaw)`, radians. `None` for a
/// degenerate quaternion or a `report` of `Auto` (resolve it first).
pub fn body_direction(report: MountReport, q: [f64; 4], flags: u16, attitude: (f64, f64, f64)) -> Option<(f64, f64)> {
    let euler = || super::frames::euler_from_quaternion(q);
    let camera_in_body = match report {
        MountReport::Auto => return None,
        MountReport::ServoJoints => {
            let (r, p, y) = servo_joints(q)?;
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
/// (pan and tilt then move it alike). The result is finite; the caller
/// clips it to its limits. `None` for a degenerate quaternion, a `report`
/// of `Auto`, or anything not finite.
pub fn mount_rates(
    report: MountReport,
    q: [f64; 4],
    flags: u16,
    attitude: (f64, f64, f64),
    lean: Lean,
    body_rates: (f64, f64),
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
        MountReport::ServoJoints => {
            let (roll_s, tilt_s, pan) = servo_joints(q)?;
            // The roll target and the earth-frame pitch target.
            let (x, y) = servo_lean(pan, (lean.roll, lean.pitch));
            let (roll_target, pitch_target) = (roll_s + x, tilt_s + y);
            let f = |[y, p, roll, pitch]: [f64; 4]| {
                let (lean_x, lean_y) = servo_lean(y, (roll, pitch));
                let (r, t) = (roll_target - lean_x, p - lean_y);
                yaw_pitch_of(&(rz(y) * rx(r) * ry(t) * Vector3::x()))
            };
            solve(f, [pan, pitch_target, lean.roll, lean.pitch], lean, body_rates)
        }
        MountReport::Horizon => {
            let (yaw_b, pitch_b) = body_direction(report, q, flags, attitude)?;
            let level = |roll: f64, pitch: f64| ry(pitch) * rx(roll);
            let (y, p) = yaw_pitch_of(&(level(lean.roll, lean.pitch) * direction(yaw_b, pitch_b)));
            let f = |[y, p, roll, pitch]: [f64; 4]| yaw_pitch_of(&(level(roll, pitch).transpose() * direction(y, p)));
            solve(f, [y, p, lean.roll, lean.pitch], lean, body_rates)
        }
    }
}

/// The damped solve of [`mount_rates`] for the map `f` at `at` (Y, P,
/// roll, pitch).
fn solve(f: impl Fn([f64; 4]) -> (f64, f64), at: [f64; 4], lean: Lean, body_rates: (f64, f64)) -> Option<(f64, f64)> {
    // Column k of df/dx at `at`, the yaw's difference wrapped.
    let column = |k: usize| {
        let (mut plus, mut minus) = (at, at);
        plus[k] += STEP;
        minus[k] -= STEP;
        let (a, b) = (f(plus), f(minus));
        Vector2::new(wrap_pi(a.0 - b.0), a.1 - b.1) / (2.0 * STEP)
    };
    let j = Matrix2::from_columns(&[column(0), column(1)]);
    let j_att = Matrix2::from_columns(&[column(2), column(3)]);
    let b = Vector2::new(body_rates.0, body_rates.1) - j_att * Vector2::new(lean.roll_rate, lean.pitch_rate);
    let x = j.transpose() * (j * j.transpose() + Matrix2::identity() * DAMPING.powi(2)).try_inverse()? * b;
    (x.x.is_finite() && x.y.is_finite()).then_some((x.x, x.y))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onboard::frames::quaternion_from_euler;

    fn deg(d: f64) -> f64 {
        d.to_radians()
    }

    /// The optical axis of a camera on a pan-roll-tilt servo chain, built
    /// from the mechanism itself: each joint rotates the camera's forward
    /// axis about the axis it turns on, in the order the servos carry one
    /// another (tilt innermost).
    fn servo_axis(roll: f64, tilt: f64, pan: f64) -> Vector3<f64> {
        let forward = Vector3::x();
        let after_tilt = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), tilt) * forward;
        let after_roll = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), roll) * after_tilt;
        nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), pan) * after_roll
    }

    fn axis_of(yaw: f64, pitch: f64) -> Vector3<f64> {
        Vector3::new(pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), -pitch.sin())
    }

    #[test]
    fn arduplanes_servo_joints_are_composed_in_the_mounts_order() {
        // SITL-FINDINGS 1 (ap_facts): banked under an ROI, servos roll 4.4,
        // pitch -2.8... and the right-wing case: roll servo -4 deg (minus
        // the body pitch), tilt -30, pan 97.
        for (r, p, y) in [
            (4.4, -2.8, 97.2),
            (-4.0, -30.0, 97.0),
            (-30.0, -27.8, 0.0),
            (2.0, -60.0, -120.0),
        ] {
            let (r, p, y) = (deg(r), deg(p), deg(y));
            let q = quaternion_from_euler(r, p, y);
            let truth = servo_axis(r, p, y);
            // Flags 44 and 60 alike: the report is the joints whatever they say.
            for flags in [44, 60] {
                let (gy, gp) = body_direction(MountReport::ServoJoints, q, flags, (0.5, 0.1, 1.0)).unwrap();
                let err = axis_of(gy, gp).angle(&truth);
                assert!(err < 1e-6, "joints ({r}, {p}, {y}) flags {flags}: off by {err} rad");
            }
        }
        // Reading the joints as a body yaw and pitch (the old bridge) is
        // off by over a degree when the roll servo carries the body pitch.
        let (r, p, y) = (deg(-4.0), deg(-30.0), deg(97.0));
        let naive = axis_of(y, p);
        assert!(naive.angle(&servo_axis(r, p, y)).to_degrees() > 1.0);
    }

    #[test]
    fn a_servo_tilt_beyond_minus_90_is_read_on_its_own_branch() {
        // Levelling carries the tilt servo past -90 deg when the earth-frame
        // target is -90 and the aircraft leans; the quaternion's Z-Y-X
        // extraction then gives roll + 180, 180 - tilt, pan + 180, which the
        // mechanism's order turns into another direction.
        for (r, p, y) in [
            (3.0, -110.0, 80.0),
            (-5.0, -95.0, -100.0),
            (20.0, -90.5, 45.0),
            (-25.0, -170.0, 170.0),
            (10.0, -89.5, -30.0),
        ] {
            let (r, p, y) = (deg(r), deg(p), deg(y));
            let q = quaternion_from_euler(r, p, y);
            let (r2, p2, y2) = servo_joints(q).unwrap();
            assert!((r2 - r).abs() < 1e-9 && (p2 - p).abs() < 1e-9 && wrap_pi(y2 - y).abs() < 1e-9);
            let (gy, gp) = body_direction(MountReport::ServoJoints, q, 44, (0.0, 0.0, 0.0)).unwrap();
            let err = axis_of(gy, gp).angle(&servo_axis(r, p, y)).to_degrees();
            assert!(err < 1e-6, "joints ({r}, {p}, {y}): off by {err} deg");
        }
        // The extraction's own branch, composed in the mechanism's order,
        // is far off (the bridge before this reading).
        let (r, p, y) = (deg(3.0), deg(-110.0), deg(80.0));
        let (er, ep, ey) = crate::onboard::frames::euler_from_quaternion(quaternion_from_euler(r, p, y)).unwrap();
        let wrong = rz(ey) * rx(er) * ry(ep) * Vector3::x();
        assert!(wrong.angle(&servo_axis(r, p, y)).to_degrees() > 90.0);
    }

    fn report(q: [f64; 4], lean: (f64, f64)) -> ServoReport {
        ServoReport { q, lean, t: 0.0 }
    }

    #[test]
    fn a_servo_report_is_carried_forward_at_the_rate_its_targets_move() {
        // The mount's earth-frame targets: pan slewing at 0.5 rad/s, the
        // pitch target at -0.2 rad/s, the roll target 0; the aircraft
        // rolling at 45 deg/s. Reports at 1.00 and 1.02 s, read at 1.04.
        let targets = |t: f64| (0.6 + 0.5 * t, -0.7 - 0.2 * t);
        let lean = |t: f64| (deg(20.0) + deg(45.0) * t, deg(2.0));
        let at = |t: f64| {
            let (pan, pitch) = targets(t);
            let (x, y) = servo_lean(pan, lean(t));
            ServoReport {
                q: quaternion_from_euler(-x, pitch - y, pan),
                lean: lean(t),
                t,
            }
        };
        let truth = servo_joints(at(1.04).q).unwrap();
        let axis = |j: (f64, f64, f64)| servo_axis(j.0, j.1, j.2);
        let read = servo_joints(servo_at(at(1.02), Some(at(1.00)), lean(1.04), 1.04).unwrap()).unwrap();
        let err = axis(read).angle(&axis(truth)).to_degrees();
        assert!(err < 1e-3, "carried forward: off by {err} deg");
        // Levelled anew only, the pan's 20 ms of slew is left: about 0.6 deg.
        let kept = servo_joints(servo_at(at(1.02), None, lean(1.04), 1.04).unwrap()).unwrap();
        let off = axis(kept).angle(&axis(truth)).to_degrees();
        assert!(off > 0.4, "levelled only: {off} deg");
        // Reports out of order or far apart give no motion; an old report
        // is carried at most 0.1 s.
        for before in [at(1.03), at(0.5)] {
            let j = servo_joints(servo_at(at(1.02), Some(before), lean(1.04), 1.04).unwrap()).unwrap();
            assert!((axis(j).angle(&axis(kept))).to_degrees() < 1e-9);
        }
        // Near the nadir a small turn of the camera moves the extracted pan
        // by tens of degrees: such a jump is no motion.
        let mut jumped = at(1.00);
        jumped.q = quaternion_from_euler(0.0, deg(-89.0), deg(-40.0));
        let j = servo_joints(servo_at(at(1.02), Some(jumped), lean(1.04), 1.04).unwrap()).unwrap();
        assert!((axis(j).angle(&axis(kept))).to_degrees() < 1e-9);
        let far = servo_joints(servo_at(at(1.02), Some(at(1.00)), lean(1.5), 1.5).unwrap()).unwrap();
        let capped = servo_joints(servo_at(at(1.02), Some(at(1.00)), lean(1.5), 1.12).unwrap()).unwrap();
        assert!((axis(far).angle(&axis(capped))).to_degrees() < 1e-9);
    }

    #[test]
    fn a_servo_report_is_relevelled_with_the_attitude_it_is_read_with() {
        // Pan 80 deg right, the earth-frame pitch target -40, roll target 0;
        // the report levelled for a 20 deg bank, read with a 26 deg one
        // and 2 deg more nose-up (a 240 deg/s roll rate's 25 ms, say).
        let (pan, target) = (deg(80.0), deg(-40.0));
        let joints = |roll: f64, pitch: f64| {
            let (x, y) = servo_lean(pan, (roll, pitch));
            (-x, target - y, pan)
        };
        let (then, now) = ((deg(20.0), deg(1.0)), (deg(26.0), deg(3.0)));
        let (r, p, y) = joints(then.0, then.1);
        let q = quaternion_from_euler(r, p, y);
        let moved = servo_at(report(q, then), None, now, 0.0).unwrap();
        let (r2, p2, y2) = servo_joints(moved).unwrap();
        let (r1, p1, y1) = joints(now.0, now.1);
        assert!((r2 - r1).abs() < 1e-9 && (p2 - p1).abs() < 1e-9 && wrap_pi(y2 - y1).abs() < 1e-9);
        // Unread, the old report is off by most of the change in lean.
        let stale = servo_axis(r, p, y).angle(&servo_axis(r1, p1, y1)).to_degrees();
        assert!(stale > 5.0, "{stale}");
        // The same lean: the same report; a target past -90: still the servos'.
        let same = servo_joints(servo_at(report(q, then), None, then, 0.0).unwrap()).unwrap();
        assert!((same.0 - r).abs() < 1e-9 && (same.1 - p).abs() < 1e-9);
        let q = quaternion_from_euler(0.0, deg(-85.0), deg(90.0));
        let (_, p3, _) = servo_joints(servo_at(report(q, (0.0, 0.0)), None, (deg(-10.0), 0.0), 0.0).unwrap()).unwrap();
        assert!((p3 - deg(-95.0)).abs() < 1e-9, "{}", p3.to_degrees());
        assert!(servo_at(report([0.0; 4], then), None, now, 0.0).is_none());
    }

    /// A mount under GIMBAL_MANAGER_SET_PITCHYAW rates, stepped at
    /// ArduPilot's 50 Hz (`AP_MOUNT_UPDATE_DT`).
    #[derive(Clone, Copy)]
    enum Sim {
        /// `AP_Mount_Servo`: body yaw `y`, earth-frame pitch target `p`
        /// (limits -90..20 deg), roll target 0, levelled by the lean.
        Servo { y: f64, p: f64 },
        /// The specification: yaw `y` from the heading, pitch `p` from the
        /// horizon.
        Horizon { y: f64, p: f64 },
    }

    impl Sim {
        fn step(&mut self, (yaw_rate, pitch_rate): (f64, f64), dt: f64) {
            match self {
                Sim::Servo { y, p } => {
                    *p = (*p + pitch_rate * dt).clamp(deg(-90.0), deg(20.0));
                    *y += yaw_rate * dt;
                }
                Sim::Horizon { y, p } => {
                    *p += pitch_rate * dt;
                    *y += yaw_rate * dt;
                }
            }
        }

        /// The report (quaternion, flags) and the camera's true axis in the
        /// body, the aircraft at `roll`, `pitch`.
        fn report(&self, roll: f64, pitch: f64) -> ([f64; 4], u16, Vector3<f64>) {
            // GIMBAL_DEVICE_ATTITUDE_STATUS carries f32s.
            let f32s = |q: [f64; 4]| q.map(|c| f64::from(c as f32));
            match *self {
                Sim::Servo { y, p } => {
                    let (s, c) = y.sin_cos();
                    let roll_s = -(roll * c + pitch * s);
                    let tilt_s = p - (-roll * s + pitch * c);
                    (
                        f32s(quaternion_from_euler(roll_s, tilt_s, y)),
                        44,
                        servo_axis(roll_s, tilt_s, y),
                    )
                }
                Sim::Horizon { y, p } => (
                    f32s(quaternion_from_euler(0.0, p, y)),
                    32,
                    (ry(pitch) * rx(roll)).transpose() * axis_of(y, p),
                ),
            }
        }

        fn report_kind(&self) -> MountReport {
            match self {
                Sim::Servo { .. } => MountReport::ServoJoints,
                Sim::Horizon { .. } => MountReport::Horizon,
            }
        }
    }

    /// The aircraft banks from level to 35 deg right in 3 s (a roll rate up
    /// to 18 deg/s), holds it, its nose swinging 4 deg up and down: roll,
    /// pitch and their rates at `t`.
    fn swing(t: f64) -> Lean {
        let w = std::f64::consts::PI / 3.0;
        let (roll, roll_rate) = if t < 3.0 {
            (
                deg(35.0) * (1.0 - (w * t).cos()) / 2.0,
                deg(35.0) * w * (w * t).sin() / 2.0,
            )
        } else {
            (deg(35.0), 0.0)
        };
        let v = 2.0 * std::f64::consts::PI / 4.0;
        Lean {
            roll,
            pitch: deg(4.0) * (v * t).sin(),
            roll_rate,
            pitch_rate: deg(4.0) * v * (v * t).cos(),
        }
    }

    /// Flies `sim` for 5 s under the station's constant body rates
    /// (`pan_rate`, `tilt_rate` from pan -90 deg, tilt -30 deg: out of the
    /// right wing, below the horizon), the bridge sending at 20 Hz what
    /// `convert` makes of the body rates: the largest angle between the
    /// camera's true axis and the station's integrated pan/tilt, degrees.
    fn fly(sim: Sim, convert: bool) -> f64 {
        fly_every(sim, convert, 5)
    }

    fn fly_every(mut sim: Sim, convert: bool, every: i32) -> f64 {
        let (pan0, tilt0, pan_rate, tilt_rate) = (deg(-90.0), deg(-30.0), 0.1, -0.05);
        let body = crate::onboard::frames::gimbal_rates_from_pan_tilt(pan_rate, tilt_rate);
        let (dt, mut sent, mut worst) = (0.02, body, 0.0f64);
        for k in 0..250 {
            let t = f64::from(k) * dt;
            let lean = swing(t);
            let (q, flags, truth) = sim.report(lean.roll, lean.pitch);
            let want = axis_of(-(pan0 + pan_rate * t), tilt0 + tilt_rate * t);
            worst = worst.max(truth.angle(&want).to_degrees());
            if k % every == 0 && convert {
                let att = (lean.roll, lean.pitch, 0.3);
                sent = mount_rates(sim.report_kind(), q, flags, att, lean, body).unwrap();
            }
            sim.step(sent, dt);
        }
        worst
    }

    #[test]
    fn the_converted_rates_turn_a_levelling_mount_as_the_station_asked() {
        // Both mounts start with the camera out of the right wing, 30 deg
        // below the (level) horizon.
        let servo = Sim::Servo {
            y: deg(90.0),
            p: deg(-30.0),
        };
        let horizon = Sim::Horizon {
            y: deg(90.0),
            p: deg(-30.0),
        };
        for sim in [servo, horizon] {
            // At the mount's own 50 Hz the conversion is exact to first
            // order; the bridge's 20 Hz holds each rate 50 ms while the
            // bank accelerates (up to 19 deg/s^2 here), a lag that builds
            // up to a degree over the 3 s roll-in.
            let every_tick = fly_every(sim, true, 1);
            let converted = fly(sim, true);
            eprintln!(
                "{:?}: {every_tick:.3} deg at 50 Hz, {converted:.3} at 20 Hz",
                sim.report_kind()
            );
            assert!(every_tick < 0.3, "converted at 50 Hz: off by {every_tick:.2} deg");
            assert!(converted < 1.5, "converted at 20 Hz: off by {converted:.2} deg");
            // The body rates sent as they are: the bank's 35 deg levelled
            // away (the camera stays on the horizon's -30 deg, not the
            // body's) is the miss.
            let raw = fly(sim, false);
            assert!(raw > 20.0, "unconverted: off by only {raw:.2} deg");
        }
    }

    #[test]
    fn a_body_report_takes_the_body_rates_and_nothing_is_nan() {
        let lean = swing(1.0);
        let q = quaternion_from_euler(0.1, -0.5, 1.0);
        let att = (lean.roll, lean.pitch, 0.0);
        assert_eq!(
            mount_rates(MountReport::Body, q, 0, att, lean, (0.2, -0.1)),
            Some((0.2, -0.1))
        );
        assert_eq!(mount_rates(MountReport::Auto, q, 0, att, lean, (0.2, -0.1)), None);
        assert_eq!(
            mount_rates(MountReport::ServoJoints, [0.0; 4], 0, att, lean, (0.2, 0.1)),
            None
        );
        let nan = Lean {
            roll_rate: f64::NAN,
            ..lean
        };
        assert_eq!(mount_rates(MountReport::ServoJoints, q, 0, att, nan, (0.2, 0.1)), None);
        assert_eq!(
            mount_rates(MountReport::ServoJoints, q, 0, att, lean, (f64::INFINITY, 0.1)),
            None
        );
    }

    #[test]
    fn a_horizon_report_is_turned_into_the_body_frame_with_the_attitude() {
        // The camera 30 deg below the horizon, 90 deg right of the heading;
        // the aircraft banked 30 deg right, heading 60 deg, nose 5 deg up.
        let att = (deg(30.0), deg(5.0), deg(60.0));
        let world_axis = axis_of(deg(150.0), deg(-30.0)); // NED: heading + 90
        let body_truth = (rz(att.2) * ry(att.1) * rx(att.0)).transpose() * world_axis;
        let vehicle = quaternion_from_euler(0.0, deg(-30.0), deg(90.0));
        let earth = quaternion_from_euler(0.0, deg(-30.0), deg(150.0));
        for (q, flags) in [(vehicle, 32 | 16), (vehicle, 0), (earth, 64), (earth, 16)] {
            let (gy, gp) = body_direction(MountReport::Horizon, q, flags, att).unwrap();
            let err = axis_of(gy, gp).angle(&body_truth);
            assert!(err < 1e-6, "flags {flags}: off by {err} rad");
        }
        // A body report ignores the attitude.
        let (gy, gp) = body_direction(MountReport::Body, vehicle, 0, att).unwrap();
        assert!((gy - deg(90.0)).abs() < 1e-9 && (gp - deg(-30.0)).abs() < 1e-9);
        assert!(body_direction(MountReport::Body, [0.0; 4], 0, att).is_none());
        assert!(body_direction(MountReport::Auto, vehicle, 0, att).is_none());
    }

    #[test]
    fn gimbal_yaw_frames_follow_the_device_flags_of_common_xml() {
        // ArduPlane's servo mount: 44 (ROLL_LOCK | PITCH_LOCK |
        // YAW_IN_VEHICLE_FRAME), 60 under an ROI (+ YAW_LOCK): the yaw is
        // the vehicle's (measured on its SITL, SITL-FINDINGS section 1).
        assert!(!yaw_in_earth_frame(44));
        assert!(!yaw_in_earth_frame(60), "a yaw lock in the vehicle frame is not earth");
        // YAW_IN_EARTH_FRAME (64), or YAW_LOCK without a frame flag (PX4's
        // AUX gimbal says 30): the specification's earth frame.
        assert!(yaw_in_earth_frame(64) && yaw_in_earth_frame(64 | 16) && yaw_in_earth_frame(30));
        assert!(!yaw_in_earth_frame(0) && !yaw_in_earth_frame(2048 | 16 | 32));
    }
}
