//! The controller's prediction model: the ideal-state image kinematics
//! (Eq. 8), its forward-Euler discretisation (Eq. 10) and the classic image
//! Jacobian it comes from (Eq. 6).
//!
//! Pure arithmetic on pixels (from the image centre, right and down), radians
//! and metres. The target is assumed still over the horizon, as in the paper;
//! [`TargetMotion`] carries the extension that feeds it a target velocity.

use crate::geometry::Pixel;

/// The constants of Eq. 8 for one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelParams {
    /// Focal length `f`, pixels.
    pub focal_px: f64,
    /// Ideal-state tilt `alpha`, radians (Eq. 7).
    pub alpha: f64,
    /// Altitude above the target's ground `H`, metres.
    pub altitude: f64,
    /// Airspeed `V_t`, m/s.
    pub airspeed: f64,
}

/// The target's ground velocity expressed in the UAV's heading frame, m/s:
/// `forward` along the heading, `left` to the left of it. Zero for the
/// paper's model (a still target).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetMotion {
    /// Velocity component along the UAV heading, m/s.
    pub forward: f64,
    /// Velocity component to the left of the UAV heading, m/s.
    pub left: f64,
}

impl TargetMotion {
    /// The target's ground velocity `v` (ENU, m/s) seen from a UAV heading
    /// `yaw` (radians, counter-clockwise from east): the world vector
    /// rotated by `-yaw`.
    pub fn from_world(v: [f64; 2], yaw: f64) -> Self {
        let (s, c) = yaw.sin_cos();
        Self {
            forward: c * v[0] + s * v[1],
            left: -s * v[0] + c * v[1],
        }
    }

    /// The target's velocity RELATIVE TO THE AIR MASS, `v - w` (ground
    /// velocity `v` and wind `w`, ENU m/s), seen from a UAV heading `yaw`:
    /// the motion term in wind. The UAV moves at `V_t (cos psi, sin psi) + w`
    /// over the ground, so the relative geometry of Eq. 8 moves at
    /// `v - w - V_t (cos psi, sin psi)`: Eq. 8 with this motion is exact in
    /// a steady wind (`docs/MODEL.md`, "Wind").
    pub fn air_relative(v: [f64; 2], wind: [f64; 2], yaw: f64) -> Self {
        Self::from_world([v[0] - wind[0], v[1] - wind[1]], yaw)
    }

    /// The same ground velocity seen after the UAV has turned by `dpsi`
    /// radians (counter-clockwise): the heading-frame components rotated by
    /// `-dpsi`. Its derivative in `dpsi` is `(left, -forward)`.
    pub fn rotated(self, dpsi: f64) -> Self {
        let (s, c) = dpsi.sin_cos();
        Self {
            forward: c * self.forward + s * self.left,
            left: -s * self.forward + c * self.left,
        }
    }

    /// Whether both components are exactly zero (the paper's still target).
    pub fn is_still(&self) -> bool {
        self.forward == 0.0 && self.left == 0.0
    }
}

/// Partial derivatives of `s2_dot` (Eq. 8).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RateJacobian {
    /// `d s2_dot / d s2` as `[[du/du, du/dv], [dv/du, dv/dv]]`, 1/s.
    pub ds: [[f64; 2]; 2],
    /// `d s2_dot / d u_psi`, pixels per radian.
    pub du: [f64; 2],
}

impl ModelParams {
    /// The model at the parameters' nominal flight condition: configured
    /// focal length, `alpha = atan(H / R_d)`, nominal altitude and airspeed.
    pub fn nominal(p: &crate::config::Params) -> Self {
        Self {
            focal_px: p.camera.focal_px,
            alpha: p.alpha(),
            altitude: p.uav.altitude_m,
            airspeed: p.uav.airspeed_mps,
        }
    }

    /// `f / z_c = (v2 cos(alpha) + f sin(alpha)) / H`, 1/m: finite everywhere,
    /// so the model stays finite where a line search wanders past the horizon.
    fn inverse_depth_scaled(&self, v2: f64) -> f64 {
        crate::geometry::below_horizon(v2, self.focal_px, self.alpha) / self.altitude
    }

    /// The `u_psi` column of Eq. 8, pixels per radian: the Jacobian `J` used
    /// by the LSM law and by the prediction.
    pub fn yaw_column(&self, s2: Pixel) -> [f64; 2] {
        let f = self.focal_px;
        let (sa, ca) = self.alpha.sin_cos();
        [
            (f * f + s2.u * s2.u) / f * ca - s2.v * sa,
            s2.u * s2.v / f * ca + s2.u * sa,
        ]
    }

    /// The drift term `b = (f V_t / z_c, 0)` of Eq. 8, pixels per second.
    pub fn drift(&self, s2: Pixel) -> [f64; 2] {
        [self.inverse_depth_scaled(s2.v) * self.airspeed, 0.0]
    }

    /// `s2_dot` of Eq. 8, pixels per second, for yaw rate `u_psi` (rad/s).
    pub fn rate(&self, s2: Pixel, u_psi: f64) -> [f64; 2] {
        let j = self.yaw_column(s2);
        let b = self.drift(s2);
        [j[0] * u_psi + b[0], j[1] * u_psi + b[1]]
    }

    /// The partial derivatives of [`ModelParams::rate`].
    pub fn rate_jacobian(&self, s2: Pixel, u_psi: f64) -> RateJacobian {
        let f = self.focal_px;
        let (sa, ca) = self.alpha.sin_cos();
        let (u, v) = (s2.u, s2.v);
        RateJacobian {
            ds: [
                [
                    2.0 * u / f * ca * u_psi,
                    -sa * u_psi + self.airspeed * ca / self.altitude,
                ],
                [(v / f * ca + sa) * u_psi, u / f * ca * u_psi],
            ],
            du: self.yaw_column(s2),
        }
    }

    /// The target-motion term that extends Eq. 8 (`docs/MODEL.md`, "Target
    /// motion"), pixels per second: the pixel rate the target's ground
    /// velocity `m` (heading frame, m/s) causes in the ideal-state camera,
    /// with `D = v2 cos(alpha) + f sin(alpha)`:
    ///
    /// `du2 = -(D/H) m.forward + u2 cos(alpha) D/(H f) m.left`,
    /// `dv2 = D^2/(H f) m.left`.
    pub fn motion_rate(&self, s2: Pixel, m: TargetMotion) -> [f64; 2] {
        let f = self.focal_px;
        let d = crate::geometry::below_horizon(s2.v, f, self.alpha);
        let ca = self.alpha.cos();
        let h = self.altitude;
        [
            -d / h * m.forward + s2.u * ca * d / (h * f) * m.left,
            d * d / (h * f) * m.left,
        ]
    }

    /// `s2_dot` of Eq. 8 plus [`ModelParams::motion_rate`], pixels per
    /// second, for yaw rate `u_psi` (rad/s) and target motion `m` (m/s,
    /// heading frame at this instant).
    pub fn rate_moving(&self, s2: Pixel, u_psi: f64, m: TargetMotion) -> [f64; 2] {
        let a = self.rate(s2, u_psi);
        let b = self.motion_rate(s2, m);
        [a[0] + b[0], a[1] + b[1]]
    }

    /// The partial derivatives of [`ModelParams::rate_moving`] with respect
    /// to `s2` and `u_psi` (the motion held in the heading frame).
    pub fn rate_jacobian_moving(&self, s2: Pixel, u_psi: f64, m: TargetMotion) -> RateJacobian {
        let mut j = self.rate_jacobian(s2, u_psi);
        let f = self.focal_px;
        let (sa, ca) = self.alpha.sin_cos();
        let h = self.altitude;
        let d = s2.v * ca + f * sa;
        j.ds[0][0] += ca * d / (h * f) * m.left;
        j.ds[0][1] += -ca / h * m.forward + s2.u * ca * ca / (h * f) * m.left;
        j.ds[1][1] += 2.0 * d * ca / (h * f) * m.left;
        j
    }

    /// `d s2_dot / d psi` (pixels per second per radian): how the motion
    /// term changes as the UAV turns by `psi` with the target's ground
    /// velocity fixed (the heading-frame components rotate by `-psi`).
    pub fn motion_heading_derivative(&self, s2: Pixel, m: TargetMotion) -> [f64; 2] {
        self.motion_rate(
            s2,
            TargetMotion {
                forward: m.left,
                left: -m.forward,
            },
        )
    }

    /// One forward-Euler step of the extended model: `s2 + dt s2_dot` with
    /// [`ModelParams::rate_moving`]. `dt` in seconds.
    pub fn step_moving(&self, s2: Pixel, u_psi: f64, m: TargetMotion, dt: f64) -> Pixel {
        let r = self.rate_moving(s2, u_psi, m);
        Pixel::new(s2.u + dt * r[0], s2.v + dt * r[1])
    }

    /// One forward-Euler step (Eq. 10): `s2(k+1) = s2(k) + dt s2_dot(k)`.
    /// `dt` in seconds.
    pub fn step(&self, s2: Pixel, u_psi: f64, dt: f64) -> Pixel {
        let r = self.rate(s2, u_psi);
        Pixel::new(s2.u + dt * r[0], s2.v + dt * r[1])
    }

    /// The yaw rate that holds the ideal state at the image centre,
    /// `u_psi = -V_t / R_d` (rad/s), where `R_d = H / tan(alpha)`.
    pub fn equilibrium_yaw_rate(&self) -> f64 {
        -self.airspeed * self.alpha.tan() / self.altitude
    }
}

/// The image Jacobian `L_s` of Eq. 6 (Chaumette and Hutchinson), mapping the
/// camera's twist `(V_x, V_y, V_z, w_x, w_y, w_z)` in the camera frame (m/s,
/// rad/s) to the pixel rate, for a point at `(u, v)` pixels and depth `z_c`
/// metres, focal length `f` pixels.
pub fn image_jacobian(s: Pixel, depth: f64, f: f64) -> [[f64; 6]; 2] {
    let (u, v) = (s.u, s.v);
    [
        [-f / depth, 0.0, u / depth, u * v / f, -(f * f + u * u) / f, v],
        [0.0, -f / depth, v / depth, (f * f + v * v) / f, -u * v / f, -u],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ModelParams {
        ModelParams {
            focal_px: 700.0,
            alpha: crate::geometry::ideal_tilt(50.0, 70.0),
            altitude: 50.0,
            airspeed: 16.0,
        }
    }

    #[test]
    fn equilibrium_is_a_fixed_point() {
        let p = params();
        let u = p.equilibrium_yaw_rate();
        assert!((u + 16.0 / 70.0).abs() < 1e-12);
        let r = p.rate(Pixel::default(), u);
        assert!(r[0].abs() < 1e-9 && r[1].abs() < 1e-12);
    }

    #[test]
    fn rate_jacobian_matches_finite_differences() {
        let p = params();
        let (s, w, h) = (Pixel::new(120.0, -80.0), -0.3, 1e-5);
        let j = p.rate_jacobian(s, w);
        let fd = |ds: Pixel, dw: f64| {
            let a = p.rate(Pixel::new(s.u + ds.u, s.v + ds.v), w + dw);
            let b = p.rate(Pixel::new(s.u - ds.u, s.v - ds.v), w - dw);
            [(a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h)]
        };
        let du = fd(Pixel::new(h, 0.0), 0.0);
        let dv = fd(Pixel::new(0.0, h), 0.0);
        let dw = fd(Pixel::default(), h);
        for i in 0..2 {
            assert!((j.ds[i][0] - du[i]).abs() < 1e-5);
            assert!((j.ds[i][1] - dv[i]).abs() < 1e-5);
            assert!((j.du[i] - dw[i]).abs() < 1e-4);
        }
    }

    /// Eq. 8 is Eq. 6 applied to the ideal-state camera: yaw about the world
    /// up axis and forward flight, both expressed in the camera frame.
    #[test]
    fn eq8_is_eq6_in_the_ideal_state() {
        let p = params();
        let s = Pixel::new(60.0, 40.0);
        let z = crate::geometry::ideal_depth(s, p.focal_px, p.alpha, p.altitude).unwrap();
        let r = crate::geometry::world_from_camera(
            crate::geometry::Attitude::default(),
            crate::geometry::ideal_gimbal(p.alpha),
        );
        let w = 0.2;
        // Camera twist in the camera frame: velocity V_t along the heading (+x
        // world when yaw = 0), angular velocity w about world z.
        let v_c = r.transpose() * nalgebra::Vector3::new(p.airspeed, 0.0, 0.0);
        let w_c = r.transpose() * nalgebra::Vector3::new(0.0, 0.0, w);
        let l = image_jacobian(s, z, p.focal_px);
        let twist = [v_c.x, v_c.y, v_c.z, w_c.x, w_c.y, w_c.z];
        let mut expect = [0.0; 2];
        for (row, e) in l.iter().zip(expect.iter_mut()) {
            *e = row.iter().zip(twist).map(|(a, b)| a * b).sum();
        }
        let got = p.rate(s, w);
        assert!(
            (got[0] - expect[0]).abs() < 1e-9 * expect[0].abs().max(1.0),
            "{got:?} {expect:?}"
        );
        assert!(
            (got[1] - expect[1]).abs() < 1e-9 * expect[1].abs().max(1.0),
            "{got:?} {expect:?}"
        );
    }
    /// The motion term is Eq. 6 with the camera moving at minus the
    /// target's velocity (the relative motion), in the ideal-state camera.
    #[test]
    fn motion_term_is_eq6_with_the_relative_velocity() {
        let p = params();
        let s = Pixel::new(-150.0, 90.0);
        let m = TargetMotion {
            forward: 6.0,
            left: -4.0,
        };
        let z = crate::geometry::ideal_depth(s, p.focal_px, p.alpha, p.altitude).unwrap();
        let r = crate::geometry::world_from_camera(
            crate::geometry::Attitude::default(),
            crate::geometry::ideal_gimbal(p.alpha),
        );
        let v_c = r.transpose() * nalgebra::Vector3::new(-m.forward, -m.left, 0.0);
        let l = image_jacobian(s, z, p.focal_px);
        let got = p.motion_rate(s, m);
        for (row, g) in l.iter().zip(got) {
            let e = row[0] * v_c.x + row[1] * v_c.y + row[2] * v_c.z;
            assert!((g - e).abs() < 1e-9 * e.abs().max(1.0), "{g} vs {e}");
        }
    }

    #[test]
    fn moving_jacobian_matches_finite_differences() {
        let p = params();
        let m = TargetMotion {
            forward: 7.0,
            left: 3.0,
        };
        let (s, w, h) = (Pixel::new(-220.0, 130.0), 0.2, 1e-5);
        let j = p.rate_jacobian_moving(s, w, m);
        let at = |ds: Pixel| p.rate_moving(Pixel::new(s.u + ds.u, s.v + ds.v), w, m);
        for (axis, d) in [(0, Pixel::new(h, 0.0)), (1, Pixel::new(0.0, h))] {
            let (a, b) = (at(d), at(Pixel::new(-d.u, -d.v)));
            for i in 0..2 {
                let fd = (a[i] - b[i]) / (2.0 * h);
                assert!(
                    (j.ds[i][axis] - fd).abs() < 1e-6,
                    "{i} {axis}: {} vs {fd}",
                    j.ds[i][axis]
                );
            }
        }
        let dpsi = p.motion_heading_derivative(s, m);
        let (a, b) = (p.motion_rate(s, m.rotated(h)), p.motion_rate(s, m.rotated(-h)));
        for i in 0..2 {
            let fd = (a[i] - b[i]) / (2.0 * h);
            assert!((dpsi[i] - fd).abs() < 1e-6, "{} vs {fd}", dpsi[i]);
        }
    }
}
