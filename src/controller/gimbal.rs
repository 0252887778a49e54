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
}
