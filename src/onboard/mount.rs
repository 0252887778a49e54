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

use crate::geometry::wrap_pi;
use nalgebra::{Matrix3, Vector3};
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

fn rx(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

fn ry(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

fn rz(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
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

/// The FRD direction `(cos p cos y, cos p sin y, -sin p)` as `(yaw, pitch)`.
fn yaw_pitch_of(d: &Vector3<f64>) -> (f64, f64) {
    (d.y.atan2(d.x), (-d.z).clamp(-1.0, 1.0).asin())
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
