//! Frames, rotations, the pinhole camera, the ideal-state reprojection and the
//! perception range (paper Eqs. 4, 7, 15-20, 27, 54).
//!
//! This module owns every convention of `docs/MODEL.md`:
//!
//! - world frame W is ENU (x east, y north, z up), heading `psi` from +x,
//!   counter-clockwise seen from above;
//! - the body frame is FLU (x forward, y left, z up); roll is positive right
//!   wing down, pitch positive nose up;
//! - pan turns the camera about the body's up axis, positive towards the left
//!   wing; tilt turns it about the gimbal's left axis, positive looking up;
//! - the camera frame has z along the optical axis, x to the image's right and
//!   y to the image's bottom; pixels `(u, v)` are measured from the image
//!   centre, right and down.
//!
//! It is pure arithmetic: no I/O, no allocation, no network.

use nalgebra::{Matrix3, Vector3};
use std::f64::consts::{PI, TAU};

/// `a` wrapped into `(-pi, pi]` radians, the range of `atan2`: `pi` stays
/// `pi`, `-pi` becomes `pi`, and every result differs from `a` by a whole
/// number of turns. A non-finite angle gives 0, so a bad reading can never
/// turn into a NaN heading error or rate. Every angle wrap in keepsight
/// (headings, pan, heading errors) goes through this one function.
pub fn wrap_pi(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    let x = (a + PI).rem_euclid(TAU) - PI;
    if x <= -PI { x + TAU } else { x }
}

/// Standard gravity, m/s^2.
pub const GRAVITY: f64 = 9.80665;

/// The roll of a coordinated turn at the ENU yaw rate `yaw_rate` (rad/s,
/// positive left) and airspeed `airspeed` (m/s): `atan(-V r / g)`, radians,
/// positive right wing down (`docs/MODEL.md`, "Frames").
pub fn coordinated_roll(yaw_rate: f64, airspeed: f64) -> f64 {
    (-airspeed * yaw_rate / GRAVITY).atan()
}

/// Right-handed rotation about the x axis by `a` radians.
pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Right-handed rotation about the y axis by `a` radians.
pub fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Right-handed rotation about the z axis by `a` radians.
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// `R_gc`: the camera axes expressed in the gimbal's FLU frame
/// (`x_c = -y_g`, `y_c = -z_g`, `z_c = x_g`), as columns.
pub fn gimbal_to_camera() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0)
}

/// UAV attitude, radians: roll positive right wing down, pitch positive nose
/// up, yaw the ENU heading (counter-clockwise from east).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Attitude {
    /// Roll `phi`, radians, positive right wing down.
    pub roll: f64,
    /// Pitch `theta`, radians, positive nose up.
    pub pitch: f64,
    /// Yaw (heading) `psi`, radians, ENU, counter-clockwise from east.
    pub yaw: f64,
}

/// Pan-tilt angles, radians (Eq. 2).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct GimbalAngles {
    /// Pan `theta_p`, radians, about the body up axis, positive to the left wing.
    pub pan: f64,
    /// Tilt `theta_t`, radians, about the gimbal's left axis, positive up.
    pub tilt: f64,
}

/// A pixel in the image plane, measured from the image centre: `u` to the
/// right, `v` down, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pixel {
    /// Horizontal coordinate, pixels, positive to the right.
    pub u: f64,
    /// Vertical coordinate, pixels, positive down.
    pub v: f64,
}

impl Pixel {
    /// A pixel at `(u, v)`, pixels from the image centre.
    pub const fn new(u: f64, v: f64) -> Self {
        Self { u, v }
    }

    /// Euclidean norm, pixels.
    pub fn norm(self) -> f64 {
        self.u.hypot(self.v)
    }
}

/// `R_world_body = Rz(yaw) Ry(-pitch) Rx(roll)`: body FLU vectors to world ENU.
pub fn world_from_body(att: Attitude) -> Matrix3<f64> {
    rot_z(att.yaw) * rot_y(-att.pitch) * rot_x(att.roll)
}

/// `R_body_camera = Rz(pan) Ry(-tilt) R_gc`: camera-frame vectors to body FLU.
pub fn body_from_camera(g: GimbalAngles) -> Matrix3<f64> {
    rot_z(g.pan) * rot_y(-g.tilt) * gimbal_to_camera()
}

/// The whole chain `R_world_camera` of `docs/MODEL.md`.
pub fn world_from_camera(att: Attitude, g: GimbalAngles) -> Matrix3<f64> {
    world_from_body(att) * body_from_camera(g)
}

/// Pinhole projection (Eq. 4) of a point `p_c` given in the camera frame,
/// metres, with focal length `f` in pixels. `None` when the point is not in
/// front of the camera (`z_c <= 0`).
pub fn project(p_c: Vector3<f64>, f: f64) -> Option<Pixel> {
    if p_c.z <= 1e-9 {
        return None;
    }
    Some(Pixel::new(f * p_c.x / p_c.z, f * p_c.y / p_c.z))
}

/// The ideal-state tilt angle `alpha = atan(H / R_d)`, radians (Eq. 7), for
/// altitude `H` and desired circling radius `R_d`, both metres.
pub fn ideal_tilt(altitude: f64, desired_radius: f64) -> f64 {
    altitude.atan2(desired_radius)
}

/// The admissible interval of `alpha` from Eqs. 17-18, radians:
/// `[pi/2 - eta_1, pi/2 - eta_2]` with `eta_1 = atan(R_M / H)` and
/// `eta_2 = atan(V_t / (u_max H))`. Inputs in metres, m/s and rad/s.
pub fn alpha_bounds(altitude: f64, range_limit: f64, airspeed: f64, yaw_rate_max: f64) -> (f64, f64) {
    let eta1 = (range_limit / altitude).atan();
    let eta2 = (airspeed / (yaw_rate_max * altitude)).atan();
    (std::f64::consts::FRAC_PI_2 - eta1, std::f64::consts::FRAC_PI_2 - eta2)
}

/// Reprojection from the actual camera to the ideal-state camera (Eq. 7):
/// a pure rotation from the frame's attitude (roll, pitch, pan, tilt) to the
/// ideal one (same heading, wings level, pan `-pi/2`, tilt `-alpha`).
///
/// Returns `(u2, v2)` in pixels, or `None` when the ray points behind the
/// ideal-state camera. `f` is the focal length in pixels and `alpha` the
/// ideal tilt in radians. Heading cancels and is not needed.
pub fn ideal_state_pixel(measured: Pixel, att: Attitude, gimbal: GimbalAngles, f: f64, alpha: f64) -> Option<Pixel> {
    let ray_c = Vector3::new(measured.u, measured.v, f);
    let level = Attitude { yaw: 0.0, ..att };
    let ray_w = world_from_camera(level, gimbal) * ray_c;
    let ideal = world_from_camera(Attitude::default(), ideal_gimbal(alpha));
    project(ideal.transpose() * ray_w, f)
}

/// The ideal-state gimbal angles (Eq. 7): pan `-pi/2`, tilt `-alpha`.
pub fn ideal_gimbal(alpha: f64) -> GimbalAngles {
    GimbalAngles {
        pan: -std::f64::consts::FRAC_PI_2,
        tilt: -alpha,
    }
}

/// The perception quantities of a target seen at `s2 = (u2, v2)` in the ideal
/// state (Eqs. 15, 16, 20, 27, 54).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perception {
    /// `(u3, v3)`: the feature point in the horizontal image plane, pixels (Eq. 54).
    pub horizontal: Pixel,
    /// `R`: horizontal distance from the UAV to the target, metres.
    pub range: f64,
    /// `g1` (Eq. 20): dimensionless, `<= 0` inside the perception cone.
    pub g1: f64,
    /// `g2` (Eq. 27): `g1` with the range shrunk by the margin `dR`.
    pub g2: f64,
}

/// Denominator `v2 cos(alpha) + f sin(alpha)` of Eqs. 8 and 54, pixels.
/// Positive for rays below the horizon (Eq. 59).
pub fn below_horizon(v2: f64, f: f64, alpha: f64) -> f64 {
    v2 * alpha.cos() + f * alpha.sin()
}

/// Perception quantities from the ideal-state pixel `s2` (Eq. 54, 16, 20, 27).
///
/// `f` in pixels, `alpha` in radians, `altitude`, `range_limit` (`R_M`) and
/// `margin` (`dR`) in metres. `None` when the ray does not meet the ground
/// (at or above the horizon).
pub fn perception(s2: Pixel, f: f64, alpha: f64, altitude: f64, range_limit: f64, margin: f64) -> Option<Perception> {
    let den = below_horizon(s2.v, f, alpha);
    if den <= 1e-9 {
        return None;
    }
    let (sa, ca) = alpha.sin_cos();
    let u3 = f * s2.u / den;
    let v3 = f * (s2.v * sa - f * ca) / den;
    let rho2 = (u3 * u3 + v3 * v3) / (f * f);
    let h2 = altitude * altitude;
    Some(Perception {
        horizontal: Pixel::new(u3, v3),
        range: altitude * rho2.sqrt(),
        g1: rho2 - range_limit * range_limit / h2,
        g2: rho2 - (range_limit - margin).powi(2) / h2,
    })
}

/// Depth `z_c` (metres) of the ground point seen at `s2` in the ideal-state
/// camera: `z_c = H f / (v2 cos(alpha) + f sin(alpha))` (used in Eq. 8).
/// `None` at or above the horizon.
pub fn ideal_depth(s2: Pixel, f: f64, alpha: f64, altitude: f64) -> Option<f64> {
    let den = below_horizon(s2.v, f, alpha);
    (den > 1e-9).then(|| altitude * f / den)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ends of [`wrap_pi`]: `(-pi, pi]`, odd multiples of pi land on
    /// `+pi`, non-finite angles on 0.
    #[test]
    fn wrap_pi_keeps_pi_and_moves_minus_pi_to_pi() {
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(-PI), PI);
        assert_eq!(wrap_pi(3.0 * PI), PI);
        assert_eq!(wrap_pi(-3.0 * PI), PI);
        assert_eq!(wrap_pi(0.0), 0.0);
        assert_eq!(wrap_pi(TAU), 0.0);
        assert!((wrap_pi(-PI + 1e-9) - (-PI + 1e-9)).abs() < 1e-12);
        assert!((wrap_pi(PI + 1e-9) - (-PI + 1e-9)).abs() < 1e-12);
        assert!((wrap_pi(1.5 * PI) + 0.5 * PI).abs() < 1e-12);
        assert!((wrap_pi(-1.5 * PI) - 0.5 * PI).abs() < 1e-12);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(wrap_pi(bad), 0.0);
        }
        // Tiny negative angles stay negative; tiny positive ones positive.
        assert!(wrap_pi(-1e-300) <= 0.0 && wrap_pi(1e-300) >= 0.0);
    }

    proptest::proptest! {
        /// Every finite angle lands in `(-pi, pi]` a whole number of turns
        /// away (within rounding of the turn count times `TAU`).
        #[test]
        fn wrap_pi_is_in_range_and_congruent(a in -1e4f64..1e4) {
            let w = wrap_pi(a);
            proptest::prop_assert!(w > -PI && w <= PI, "{a} -> {w}");
            let turns = (a - w) / TAU;
            proptest::prop_assert!((turns - turns.round()).abs() < 1e-9, "{a} -> {w}");
        }
    }

    #[test]
    fn ideal_state_looks_out_of_the_right_wing_below_the_horizon() {
        let alpha = 0.6;
        let r = world_from_camera(Attitude::default(), ideal_gimbal(alpha));
        let axis = r * Vector3::z();
        // Heading east (yaw 0): the right wing points south (-y).
        assert!((axis - Vector3::new(0.0, -alpha.cos(), -alpha.sin())).norm() < 1e-12);
        // Image x points to the tail (-x).
        assert!((r * Vector3::x() - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn image_centre_of_the_ideal_state_is_at_the_desired_radius() {
        let (h, rd) = (50.0, 70.0);
        let alpha = ideal_tilt(h, rd);
        let p = perception(Pixel::default(), 700.0, alpha, h, 100.0, 10.0).unwrap();
        assert!((p.range - rd).abs() < 1e-9);
        assert!(p.g1 < 0.0);
    }

    #[test]
    fn ideal_state_pixel_is_identity_in_the_ideal_state() {
        let alpha = 0.62;
        let px = Pixel::new(123.0, -45.0);
        let out = ideal_state_pixel(px, Attitude::default(), ideal_gimbal(alpha), 700.0, alpha).unwrap();
        assert!((out.u - px.u).abs() < 1e-9 && (out.v - px.v).abs() < 1e-9);
    }

    #[test]
    fn range_matches_the_truth_geometry() {
        // UAV at the origin heading east, 50 m up; target 30 m south, 40 m east.
        let (h, f, alpha) = (50.0, 700.0, ideal_tilt(50.0, 70.0));
        let target = Vector3::new(40.0, -30.0, -h);
        let r = world_from_camera(Attitude::default(), ideal_gimbal(alpha));
        let s2 = project(r.transpose() * target, f).unwrap();
        let p = perception(s2, f, alpha, h, 100.0, 10.0).unwrap();
        assert!((p.range - 50.0).abs() < 1e-9, "range {}", p.range);
    }
}
