//! The pan-tilt law (Eq. 9): the gimbal re-centres the target.
//!
//! The angular offsets `atan(u1/f)` and `atan(v1/f)` of the measured pixel
//! drive pan and tilt, signed so that the offset shrinks (a target right of
//! centre needs a negative pan rate, one below centre a negative tilt rate),
//! rate-limited, and kept inside the tilt range `[gamma_1, gamma_2]` (Eq. 2).
//! The UAV's own yaw rate is fed forward into pan, since turning the airframe
//! turns the camera with it.

use nalgebra::Vector3;

use crate::config::GimbalParams;
use crate::geometry::{self, Attitude, GimbalAngles, Pixel, wrap_pi};

/// Pan and tilt rates, rad/s, for a target seen at `pixel` (from the image
/// centre, pixels), focal length `f` pixels, current gimbal angles, the yaw
/// rate being commanded (rad/s) and the control period `dt` (seconds), which
/// keeps the tilt inside its range at the end of the period.
pub fn pan_tilt_rates(
    pixel: Pixel,
    f: f64,
    gimbal: GimbalAngles,
    yaw_rate: f64,
    dt: f64,
    p: &GimbalParams,
) -> (f64, f64) {
    let pan = -p.gain * (pixel.u / f).atan() - yaw_rate;
    let tilt = -p.gain * (pixel.v / f).atan();
    let pan = pan.clamp(-p.pan_rate_max, p.pan_rate_max);
    let tilt = clamp_tilt_rate(tilt, gimbal.tilt, dt, p);
    (finite_or_zero(pan), finite_or_zero(tilt))
}

/// Hold the gimbal still, except to bring the tilt back inside its range.
pub fn hold(gimbal: GimbalAngles, dt: f64, p: &GimbalParams) -> (f64, f64) {
    (0.0, clamp_tilt_rate(0.0, gimbal.tilt, dt, p))
}

/// Through a short detection dropout: counter-rotate the pan against the
/// commanded yaw rate (rad/s) so the camera keeps its bearing, and hold tilt.
pub fn coast(gimbal: GimbalAngles, yaw_rate: f64, dt: f64, p: &GimbalParams) -> (f64, f64) {
    let pan = finite_or_zero((-yaw_rate).clamp(-p.pan_rate_max, p.pan_rate_max));
    (pan, clamp_tilt_rate(0.0, gimbal.tilt, dt, p))
}

/// The pan and tilt (radians) that put the optical axis along `los`, a
/// line of sight in world ENU (e.g. to a predicted target position), for a
/// UAV at attitude `att`; the tilt is not clamped to its range.
pub fn angles_towards(los: [f64; 3], att: Attitude) -> GimbalAngles {
    let b = geometry::world_from_body(att).transpose() * Vector3::new(los[0], los[1], los[2]);
    GimbalAngles {
        pan: b.y.atan2(b.x),
        tilt: b.z.atan2(b.x.hypot(b.y)),
    }
}

/// Without a detection, steer the gimbal towards a predicted line of sight
/// `los` (world ENU, e.g. the estimator's relative position and `-H`): the
/// angle errors times `gain`, the commanded yaw rate (rad/s) fed forward
/// into pan, rate-limited and inside the tilt range, as [`pan_tilt_rates`].
pub fn point(
    los: [f64; 3],
    att: Attitude,
    gimbal: GimbalAngles,
    yaw_rate: f64,
    dt: f64,
    p: &GimbalParams,
) -> (f64, f64) {
    let want = angles_towards(los, att);
    let pan = (p.gain * wrap_pi(want.pan - gimbal.pan) - yaw_rate).clamp(-p.pan_rate_max, p.pan_rate_max);
    let tilt = clamp_tilt_rate(p.gain * (want.tilt - gimbal.tilt), gimbal.tilt, dt, p);
    (finite_or_zero(pan), finite_or_zero(tilt))
}

/// keepsight's pan-tilt law for the escort's weave, which passes the
/// target under a banked wing. `now` is the line of sight in the body frame
/// (FLU) now, `ahead` where it will be a moment later. The pan turns
/// towards the bearing of `ahead`, the tilt towards the depression of `now`
/// in the plane the camera pans in, with Eq. 9's gain, rate limits and tilt
/// range. Near the body's nadir the bearing turns half a circle in a
/// fraction of a second, which a pan at 1.5 rad/s cannot follow; looking
/// ahead starts the pan's turn before the crossing, and with the target
/// behind the pan plane the tilt rests on its stop, which keeps a target
/// near the nadir in view while the pan swings.
pub fn follow(
    now: Vector3<f64>,
    ahead: Vector3<f64>,
    gimbal: GimbalAngles,
    yaw_rate: f64,
    dt: f64,
    p: &GimbalParams,
) -> (f64, f64) {
    let bearing = ahead.y.atan2(ahead.x);
    let (s, c) = gimbal.pan.sin_cos();
    let depression = now.z.atan2(now.x * c + now.y * s);
    let pan = (p.gain * wrap_pi(bearing - gimbal.pan) - yaw_rate).clamp(-p.pan_rate_max, p.pan_rate_max);
    let tilt = clamp_tilt_rate(p.gain * (depression - gimbal.tilt), gimbal.tilt, dt, p);
    (finite_or_zero(pan), finite_or_zero(tilt))
}

/// Clamp a tilt rate to the rate limit and so that `tilt + dt * rate` stays
/// in `[tilt_min, tilt_max]`.
fn clamp_tilt_rate(rate: f64, tilt: f64, dt: f64, p: &GimbalParams) -> f64 {
    let dt = dt.max(1e-3);
    let lo = ((p.tilt_min - tilt) / dt).max(-p.tilt_rate_max);
    let hi = ((p.tilt_max - tilt) / dt).min(p.tilt_rate_max);
    if lo > hi {
        // Outside the range already: move back at the rate limit.
        return if tilt > p.tilt_max {
            -p.tilt_rate_max
        } else {
            p.tilt_rate_max
        };
    }
    rate.clamp(lo, hi)
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_shrink_the_offset_and_respect_limits() {
        let p = GimbalParams::default();
        let g = GimbalAngles { pan: -1.5, tilt: -0.6 };
        let (pan, tilt) = pan_tilt_rates(Pixel::new(200.0, 100.0), 700.0, g, 0.0, 0.0625, &p);
        assert!(pan < 0.0 && tilt < 0.0);
        let (pan, tilt) = pan_tilt_rates(Pixel::new(-200.0, -100.0), 700.0, g, 0.0, 0.0625, &p);
        assert!(pan > 0.0 && tilt > 0.0);
        let (pan, _) = pan_tilt_rates(Pixel::new(600.0, 0.0), 1.0, g, 0.0, 0.0625, &p);
        assert!(pan.abs() <= p.pan_rate_max);
        // At the lower tilt stop, it cannot tilt further down.
        let low = GimbalAngles {
            pan: 0.0,
            tilt: p.tilt_min,
        };
        let (_, tilt) = pan_tilt_rates(Pixel::new(0.0, 300.0), 700.0, low, 0.0, 0.0625, &p);
        assert!(tilt >= 0.0);
    }

    #[test]
    fn angles_towards_put_the_optical_axis_on_the_line_of_sight() {
        let atts = [
            Attitude {
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.0,
            },
            Attitude {
                roll: -0.4,
                pitch: 0.05,
                yaw: 2.0,
            },
            Attitude {
                roll: 0.3,
                pitch: -0.1,
                yaw: -1.2,
            },
        ];
        for att in atts {
            for los in [[40.0, -30.0, -50.0], [-60.0, 10.0, -50.0], [5.0, 80.0, -50.0]] {
                let g = angles_towards(los, att);
                let axis = geometry::world_from_camera(att, g) * Vector3::new(0.0, 0.0, 1.0);
                let want = Vector3::new(los[0], los[1], los[2]).normalize();
                assert!((axis - want).norm() < 1e-9, "{att:?} {los:?}: {axis:?} vs {want:?}");
            }
        }
    }

    #[test]
    fn pointing_turns_towards_the_line_of_sight_within_limits() {
        let p = GimbalParams::default();
        let att = Attitude {
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        };
        // Looking at the right wing; the target is ahead and below.
        let g = GimbalAngles { pan: -1.2, tilt: -0.2 };
        let (pan, tilt) = point([60.0, 0.0, -50.0], att, g, 0.0, 0.0625, &p);
        assert!(pan > 0.0 && tilt < 0.0, "{pan} {tilt}");
        assert!(pan <= p.pan_rate_max && tilt >= -p.tilt_rate_max);
        // On target, only the turn is fed forward.
        let on = angles_towards([60.0, 0.0, -50.0], att);
        let (pan, tilt) = point([60.0, 0.0, -50.0], att, on, 0.3, 0.0625, &p);
        assert!((pan + 0.3).abs() < 1e-9 && tilt.abs() < 1e-9, "{pan} {tilt}");
    }

    #[test]
    fn follow_is_eq_9_at_zero_tilt_and_swings_the_pan_ahead_near_the_nadir() {
        let p = GimbalParams::default();
        let f = 700.0;
        // At zero tilt, on the measured ray alone, it is Eq. 9 (to rounding).
        for (pixel, pan) in [(Pixel::new(40.0, 25.0), 0.3), (Pixel::new(-90.0, -60.0), -1.4)] {
            let g = GimbalAngles { pan, tilt: 0.0 };
            let ray = geometry::body_from_camera(g) * Vector3::new(pixel.u, pixel.v, f);
            let ours = follow(ray, ray, g, 0.2, 0.0625, &p);
            let eq9 = pan_tilt_rates(pixel, f, g, 0.2, 0.0625, &p);
            assert!(
                (ours.0 - eq9.0).abs() < 1e-9 && (ours.1 - eq9.1).abs() < 1e-9,
                "{ours:?} {eq9:?}"
            );
        }
        // Steep, 5 deg off the pan direction: Eq. 9 reads the small pixel
        // offset; the bearing error is ten times larger, and follow pans
        // accordingly.
        let g = GimbalAngles { pan: 0.0, tilt: -1.45 };
        let ray = Vector3::new(0.12, 0.12 * 0.0875, -1.0);
        let pixel = geometry::project(geometry::body_from_camera(g).transpose() * ray, f).unwrap();
        let (ours, _) = follow(ray, ray, g, 0.0, 0.0625, &p);
        let (eq9, _) = pan_tilt_rates(pixel, f, g, 0.0, 0.0625, &p);
        assert!(ours > 5.0 * eq9 && eq9 > 0.0, "{ours} {eq9}");
        // Behind the pan plane, below: the tilt goes to its stop (never past
        // it) and the pan turns at its limit.
        let g = GimbalAngles { pan: 0.0, tilt: -1.4 };
        let behind = Vector3::new(-0.3, 0.05, -1.0);
        let (pan, tilt) = follow(behind, behind, g, 0.0, 0.0625, &p);
        assert!(tilt < 0.0 && g.tilt + tilt * 0.0625 >= p.tilt_min - 1e-12, "{tilt}");
        assert_eq!(pan.abs(), p.pan_rate_max);
        // The pan follows where the target will be, not where it is: seen on
        // the right now, on the left a moment later, it turns left.
        let g = GimbalAngles { pan: -0.5, tilt: -1.3 };
        let now = Vector3::new(0.2, -0.3, -1.0);
        let ahead = Vector3::new(-0.1, 0.3, -1.0);
        assert!(follow(now, ahead, g, 0.0, 0.0625, &p).0 > 0.0);
        assert!(follow(now, now, g, 0.0, 0.0625, &p).0 < 0.0);
        // Finite and inside the limits whatever the rays.
        for ray in [
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(f64::NAN, 1.0, -1.0),
        ] {
            let (pan, tilt) = follow(ray, ray, g, 0.4, 0.0625, &p);
            assert!(pan.is_finite() && tilt.is_finite());
            assert!(pan.abs() <= p.pan_rate_max && tilt.abs() <= p.tilt_rate_max);
        }
    }
}
