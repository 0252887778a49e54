//! MAVLink's frames to keepsight's (`docs/MODEL.md`): the NED world and FRD
//! body of MAVLink (and the FRD gimbal with yaw positive to the right) to
//! the ENU world and FLU body, and back for the setpoints.
//!
//! - heading: MAVLink yaw is measured from north, clockwise seen from
//!   above; keepsight's ENU yaw from east, counter-clockwise:
//!   `yaw_enu = pi/2 - yaw_ned`;
//! - roll (positive right wing down) and pitch (positive nose up) keep their
//!   signs: the FRD and FLU conventions agree on both;
//! - gimbal: MAVLink's gimbal yaw is positive to the right, keepsight's pan
//!   positive to the left wing: `pan = -gimbal_yaw`; gimbal pitch positive up
//!   is the tilt: `tilt = gimbal_pitch`;
//! - positions: NED `(n, e, d)` is ENU `(e, n, -d)`.
//!
//! Pure arithmetic: no I/O, no MAVLink types, no network.

use crate::geometry::wrap_pi;
use std::f64::consts::FRAC_PI_2;

/// ENU heading (from east, counter-clockwise), radians, from MAVLink's NED
/// yaw (from north, clockwise), radians; wrapped into `(-pi, pi]`.
pub fn enu_yaw_from_ned(yaw_ned: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw_ned)
}

/// MAVLink's NED yaw, radians, from an ENU heading, radians; `(-pi, pi]`.
pub fn ned_yaw_from_enu(yaw_enu: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw_enu)
}

/// A NED vector `(north, east, down)` as ENU `(east, north, up)`, any unit.
pub fn enu_from_ned(v: [f64; 3]) -> [f64; 3] {
    [v[1], v[0], -v[2]]
}

/// The air mass's NED velocity `[north, east]`, m/s, from a wind given as
/// the direction it comes FROM (degrees clockwise from north, ArduPilot's
/// WIND.direction) and its speed, m/s: it blows towards `direction + 180`.
pub fn wind_ned_from_direction(from_deg: f64, speed: f64) -> [f64; 2] {
    let (s, c) = from_deg.to_radians().sin_cos();
    [-speed * c, -speed * s]
}

/// Mean Earth radius for the local flat-Earth offsets, m.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The ENU offset `(east, north)`, m, of `(lat, lon)` from `(lat0, lon0)`,
/// degrees, on a flat Earth tangent at the origin (metres-scale accuracy
/// over a few kilometres).
pub fn enu_offset(lat0: f64, lon0: f64, lat: f64, lon: f64) -> (f64, f64) {
    let north = (lat - lat0).to_radians() * EARTH_RADIUS_M;
    let east = (lon - lon0).to_radians() * EARTH_RADIUS_M * lat0.to_radians().cos();
    (east, north)
}

/// The point `(lat, lon)`, degrees, `(east, north)` m from `(lat0, lon0)`:
/// the inverse of [`enu_offset`].
pub fn offset_latlon(lat0: f64, lon0: f64, east: f64, north: f64) -> (f64, f64) {
    let lat = lat0 + (north / EARTH_RADIUS_M).to_degrees();
    let lon = lon0 + (east / (EARTH_RADIUS_M * lat0.to_radians().cos())).to_degrees();
    (lat, lon)
}

/// Tait-Bryan angles of a unit quaternion `(w, x, y, z)` in the FRD (or NED)
/// convention, yaw-pitch-roll order (MAVLink's `ATTITUDE` and gimbal
/// quaternions): `(roll, pitch, yaw)`, radians. A non-unit quaternion is
/// normalised; a zero or non-finite one gives `None`.
pub fn euler_from_quaternion(q: [f64; 4]) -> Option<(f64, f64, f64)> {
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    if !(n.is_finite() && n > 1e-9) {
        return None;
    }
    let [w, x, y, z] = q.map(|c| c / n);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Some((roll, pitch, yaw))
}

/// The unit quaternion `(w, x, y, z)` of FRD Tait-Bryan angles (yaw, then
/// pitch, then roll), radians: the inverse of [`euler_from_quaternion`].
pub fn quaternion_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// The rates of change of the Tait-Bryan roll and pitch, rad/s, of an
/// aircraft at `roll` and `pitch` (rad) turning at the body rates `(p, q,
/// r)` about its FRD axes (ATTITUDE's `rollspeed`, `pitchspeed`,
/// `yawspeed`), rad/s: `roll' = p + tan(pitch) (q sin(roll) + r cos(roll))`,
/// `pitch' = q cos(roll) - r sin(roll)`. The pitch is held 1 deg short of
/// +-90 deg so that the roll rate stays finite.
pub fn euler_rates(roll: f64, pitch: f64, (p, q, r): (f64, f64, f64)) -> (f64, f64) {
    let (sr, cr) = roll.sin_cos();
    let limit = FRAC_PI_2 - 1f64.to_radians();
    let tan_pitch = pitch.clamp(-limit, limit).tan();
    (p + tan_pitch * (q * sr + r * cr), q * cr - r * sr)
}

/// keepsight's `(pan, tilt)`, radians, from a MAVLink gimbal's yaw (positive
/// right, relative to the vehicle's nose) and pitch (positive up), radians.
pub fn pan_tilt_from_gimbal(gimbal_yaw_body: f64, gimbal_pitch: f64) -> (f64, f64) {
    (wrap_pi(-gimbal_yaw_body), gimbal_pitch)
}

/// A MAVLink gimbal's `(yaw_rate, pitch_rate)`, rad/s (yaw positive right),
/// from keepsight's pan rate (positive left) and tilt rate (positive up), rad/s.
pub fn gimbal_rates_from_pan_tilt(pan_rate: f64, tilt_rate: f64) -> (f64, f64) {
    (-pan_rate, tilt_rate)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Attitude, GimbalAngles, rot_x, rot_y, rot_z, world_from_camera};
    use nalgebra::{Matrix3, Vector3};
    use std::f64::consts::PI;

    const TOL: f64 = 1e-12;

    /// The NED-from-FRD rotation of MAVLink angles (yaw, pitch, roll order).
    fn ned_from_frd(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
        rot_z(yaw) * rot_y(pitch) * rot_x(roll)
    }

    fn enu_from_ned_m() -> Matrix3<f64> {
        Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
    }

    fn close(a: Vector3<f64>, b: Vector3<f64>, tol: f64) -> bool {
        (a - b).norm() < tol
    }

    #[test]
    fn headings_map_north_east_south_west() {
        // (yaw_ned, yaw_enu): north, east, south, west.
        for (ned, enu) in [(0.0, FRAC_PI_2), (FRAC_PI_2, 0.0), (PI, -FRAC_PI_2), (-FRAC_PI_2, PI)] {
            assert!((wrap_pi(enu_yaw_from_ned(ned) - enu)).abs() < TOL, "{ned} -> {enu}");
            assert!((wrap_pi(ned_yaw_from_enu(enu) - ned)).abs() < TOL, "{enu} -> {ned}");
        }
        assert_eq!(enu_from_ned([1.0, 2.0, -3.0]), [2.0, 1.0, 3.0]);
    }

    #[test]
    fn nose_and_wings_agree_in_both_frames() {
        // A right bank of 0.4 rad, 0.1 rad nose up, heading 30 deg east of north.
        let (roll, pitch, yaw_ned) = (0.4, 0.1, 30f64.to_radians());
        let ned = ned_from_frd(roll, pitch, yaw_ned);
        let att = Attitude {
            roll,
            pitch,
            yaw: enu_yaw_from_ned(yaw_ned),
        };
        let enu = crate::geometry::world_from_body(att);
        let m = enu_from_ned_m();
        // Nose: FRD x = FLU x.
        assert!(close(m * ned * Vector3::x(), enu * Vector3::x(), 1e-12));
        // Right wing: FRD y = -FLU y.
        assert!(close(m * ned * Vector3::y(), -(enu * Vector3::y()), 1e-12));
        // Belly: FRD z = -FLU z.
        assert!(close(m * ned * Vector3::z(), -(enu * Vector3::z()), 1e-12));
        // Right wing down: its ENU z is negative for a positive roll.
        assert!((m * ned * Vector3::y()).z < 0.0);
    }

    #[test]
    fn the_optical_axis_is_the_same_ray_in_both_conventions() {
        // Camera looking out of the right wing (gimbal yaw +90 deg), 35 deg
        // down, UAV banked right while heading north.
        let (roll, pitch, yaw_ned) = (0.3, -0.05, 0.0);
        let (gyaw, gpitch) = (FRAC_PI_2, -35f64.to_radians());
        let axis_ned = ned_from_frd(roll, pitch, yaw_ned) * rot_z(gyaw) * rot_y(gpitch) * Vector3::x();
        let axis_enu_from_mavlink = enu_from_ned_m() * axis_ned;
        let (pan, tilt) = pan_tilt_from_gimbal(gyaw, gpitch);
        assert!((pan + FRAC_PI_2).abs() < TOL, "right is negative pan: {pan}");
        let r = world_from_camera(
            Attitude {
                roll,
                pitch,
                yaw: enu_yaw_from_ned(yaw_ned),
            },
            GimbalAngles { pan, tilt },
        );
        // The camera's z axis is the optical axis.
        assert!(close(r * Vector3::z(), axis_enu_from_mavlink, 1e-12));
        // It points east (right of north) and down.
        assert!(axis_enu_from_mavlink.x > 0.5 && axis_enu_from_mavlink.z < -0.3);
    }

    #[test]
    fn wind_from_the_west_blows_east_and_offsets_round_trip() {
        // ArduPilot WIND.direction 270: from the west, so towards the east.
        let [n, e] = wind_ned_from_direction(270.0, 5.0);
        assert!(n.abs() < 1e-9 && (e - 5.0).abs() < 1e-9, "{n} {e}");
        // From the north-east: towards the south-west.
        let [n, e] = wind_ned_from_direction(45.0, 2.0_f64.sqrt());
        assert!((n + 1.0).abs() < 1e-9 && (e + 1.0).abs() < 1e-9);
        let (lat, lon) = offset_latlon(47.0, 8.0, 120.0, -80.0);
        let (e, n) = enu_offset(47.0, 8.0, lat, lon);
        assert!((e - 120.0).abs() < 1e-6 && (n + 80.0).abs() < 1e-6, "{e} {n}");
    }

    #[test]
    fn quaternions_round_trip_and_rates_flip_the_pan() {
        for (r, p, y) in [(0.0, 0.0, 0.0), (0.3, -0.6, 2.0), (-1.0, 0.2, -3.0), (0.1, 1.2, 0.5)] {
            let q = quaternion_from_euler(r, p, y);
            let (r2, p2, y2) = euler_from_quaternion(q).unwrap();
            assert!((r - r2).abs() < 1e-9 && (p - p2).abs() < 1e-9 && wrap_pi(y - y2).abs() < 1e-9);
        }
        assert!(euler_from_quaternion([0.0; 4]).is_none());
        assert!(euler_from_quaternion([f64::NAN, 0.0, 0.0, 1.0]).is_none());
        // Pan left (positive) is a gimbal yaw rate to the left (negative).
        assert_eq!(gimbal_rates_from_pan_tilt(0.2, -0.1), (-0.2, -0.1));
    }

    #[test]
    fn euler_rates_are_the_derivatives_of_the_attitudes_angles() {
        // Body rates turn the attitude; the Euler angles' finite difference
        // is what `euler_rates` says.
        let (roll, pitch, yaw) = (0.5, 0.2, 1.0);
        let (p, q, r) = (0.3, -0.2, 0.4);
        let dt = 1e-6;
        let now = ned_from_frd(roll, pitch, yaw);
        let omega = Matrix3::new(0.0, -r, q, r, 0.0, -p, -q, p, 0.0);
        let next = now * (Matrix3::identity() + omega * dt);
        let q_next = nalgebra::UnitQuaternion::from_matrix(&next);
        let (r2, p2, _) = q_next.euler_angles();
        let (roll_rate, pitch_rate) = euler_rates(roll, pitch, (p, q, r));
        assert!(((r2 - roll) / dt - roll_rate).abs() < 1e-4, "{roll_rate}");
        assert!(((p2 - pitch) / dt - pitch_rate).abs() < 1e-4, "{pitch_rate}");
        // Level: the body rates themselves; nose straight up: still finite.
        assert_eq!(euler_rates(0.0, 0.0, (p, q, r)), (p, q));
        let (a, b) = euler_rates(0.3, FRAC_PI_2, (p, q, r));
        assert!(a.is_finite() && b.is_finite());
    }
}
