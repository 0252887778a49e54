//! The escort law of `proposed+est`: for a target too fast to orbit, fly a
//! weaving standoff behind it instead of circling it.
//!
//! A clockwise orbit of a target moving at `v` with airspeed `V_t` falls
//! behind it once per lap: half a turn at `u_max` takes `pi / u_max`
//! (6.3 s at the defaults) while the relative speed reaches `V_t + v`, and
//! at 11 m/s against 16 m/s that carries the range 10-20 m past `R_M` on
//! every lap (`docs/REPRODUCTION.md`, fast-11). The escort keeps station
//! instead: the UAV holds a station `d` = `escort.standoff_m` from the
//! target at `escort.station_bearing_deg` from its estimated course (by
//! default behind it, 20 deg to its left), and since it cannot fly slower
//! than its airspeed it matches the target's speed by weaving, flying at
//! `psi_d = theta + side * acos(|v_d| / V_t)` about the desired ground
//! track `theta`, where
//!
//! ```text
//! v_d = v + sat(k (r + o), dv_max)      r = target - UAV, o = station - target
//! ```
//!
//! (`k` = `escort.speed_gain`, `dv_max` = `escort.correction_max_mps`) is
//! the ground velocity that brings the UAV to its station, and `side` flips
//! when the UAV's offset across `theta` passes
//! `escort.weave_half_width_m`. The heading error times
//! `escort.heading_gain` is the yaw-rate command, which the caller limits
//! with Eqs. 12-13. Every input is the estimator's (the relative position
//! and the target velocity from the image, the UAV's heading and airspeed):
//! no GPS.
//!
//! Everything here lives in the AIR MASS: `v` is the target's velocity
//! relative to the air (`TargetEstimate::air_velocity`, `v_T - w`), since
//! the UAV's own velocity through the air is `V_t (cos psi, sin psi)`
//! whatever the wind; the weave then keeps station over the ground too,
//! because station and target drift together.
//!
//! The escort runs while the orbit is infeasible: the tightest orbit that
//! keeps up with the target through the air is
//! `R_min = (V_t + |v|)^2 / (V_t u_max)` (a circle of radius `R` about a
//! point moving at `|v|` through the air needs a turn rate up to
//! `(V_t + |v|)^2 / (R V_t)`, flying against the relative motion). It starts
//! when `R_min >= escort.enter_orbit_share R_M` with a settled estimate
//! (both velocity 1-sigmas below `escort.enter_std_mps`) and stops below
//! `escort.exit_orbit_share R_M` while the orbit sees the target (on the
//! UAV's right), when the estimate loses trust or when the filter
//! restarts. This module owns that hysteresis and the law; it knows
//! nothing of the costs or the solver.

use crate::config::{EscortGeometry, EscortParams, Params};
use crate::controller::estimator::TargetEstimate;
pub use crate::controller::feasible::tightest_orbit_m;
use crate::geometry::wrap_pi;

/// The escort's state: whether it runs and which way the weave heads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Escort {
    active: bool,
    /// `+1` weaving to the left of the desired track, `-1` to the right,
    /// `0` not chosen yet (the escort just started).
    side: f64,
}

impl Default for Escort {
    fn default() -> Self {
        Self::new()
    }
}

impl Escort {
    /// An inactive escort.
    pub fn new() -> Self {
        Self {
            active: false,
            side: 0.0,
        }
    }

    /// Stop escorting.
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// Decide whether the escort runs for `estimate` at airspeed `airspeed`
    /// (m/s), with the start and stop thresholds of `params.escort` and the
    /// trust threshold `params.estimator.trust_std_mps`. `orbit_sees` says
    /// whether the orbit could take the target now (its ideal-state pixel
    /// exists: the target is on the right of the UAV, `geometry::perception`):
    /// the escort hands back to the orbit only then, since the paper's MPC
    /// has no view of a target on the left and flies its lost-target circle,
    /// which keeps it there (`docs/REPRODUCTION.md`, "What limits it").
    pub fn update(
        &mut self,
        estimate: Option<&TargetEstimate>,
        airspeed: f64,
        orbit_sees: bool,
        params: &Params,
    ) -> bool {
        let p = &params.escort;
        let trusted = estimate.filter(|e| {
            e.velocity_std().iter().all(|s| *s < params.estimator.trust_std_mps)
                && e.velocity.iter().chain(e.relative.iter()).all(|x| x.is_finite())
        });
        let Some(e) = trusted.filter(|_| p.enabled && airspeed > 0.0) else {
            self.active = false;
            return false;
        };
        let [vx, vy] = e.air_velocity();
        let share = tightest_orbit_m(vx.hypot(vy), airspeed, params.uav.yaw_rate_max) / params.perception.range_limit_m;
        let settled = e.velocity_std().iter().all(|s| *s < p.enter_std_mps);
        if !self.active && settled && share >= p.enter_orbit_share {
            self.active = true;
            self.side = 0.0;
        } else if self.active && orbit_sees && share < p.exit_orbit_share {
            self.active = false;
        }
        self.active
    }

    /// Whether the escort runs (as last decided by [`Escort::update`]).
    pub fn active(&self) -> bool {
        self.active
    }

    /// The yaw-rate command (rad/s, before Eqs. 12-13) that keeps station
    /// by the target of `estimate`, for a UAV with heading `yaw`
    /// (radians, ENU) and airspeed `airspeed` (m/s).
    pub fn yaw_rate(&mut self, estimate: &TargetEstimate, yaw: f64, airspeed: f64, params: &Params) -> f64 {
        let (p, g) = (&params.escort, params.escort_geometry());
        let (theta, phi, offset) = self.track(estimate, airspeed, p, &g);
        if self.side == 0.0 {
            // Start on the side nearer the current heading.
            self.side = if wrap_pi(theta + phi - yaw).abs() <= wrap_pi(theta - phi - yaw).abs() {
                1.0
            } else {
                -1.0
            };
        }
        if offset > g.weave_half_width_m {
            self.side = -1.0;
        } else if offset < -g.weave_half_width_m {
            self.side = 1.0;
        }
        let psi_d = theta + self.side * phi;
        let u = p.heading_gain * wrap_pi(psi_d - yaw);
        if u.is_finite() { u } else { 0.0 }
    }

    /// The desired ground track `theta` (radians, ENU), the weave angle
    /// `phi` about it (radians, 0 when the UAV must fly at least as fast as
    /// its airspeed along it) and the UAV's offset to the left of its
    /// station across `theta` (metres).
    fn track(&self, e: &TargetEstimate, airspeed: f64, p: &EscortParams, g: &EscortGeometry) -> (f64, f64, f64) {
        let [vx, vy] = e.air_velocity();
        let speed = vx.hypot(vy);
        let c = if speed > 1e-6 {
            [vx / speed, vy / speed]
        } else {
            [1.0, 0.0]
        };
        // o = station - target = d (cos b c + sin b n), n = c's left normal;
        // err = r + o = station - UAV is positive along c when the UAV lags
        // its station.
        let (sb, cb) = p.station_bearing_deg.to_radians().sin_cos();
        let n = [-c[1], c[0]];
        let station = [
            g.standoff_m * (cb * c[0] + sb * n[0]),
            g.standoff_m * (cb * c[1] + sb * n[1]),
        ];
        let err = [e.relative[0] + station[0], e.relative[1] + station[1]];
        let mut corr = [p.speed_gain * err[0], p.speed_gain * err[1]];
        let size = corr[0].hypot(corr[1]);
        if size > g.correction_max_mps {
            corr = [
                corr[0] * g.correction_max_mps / size,
                corr[1] * g.correction_max_mps / size,
            ];
        }
        let vd = [vx + corr[0], vy + corr[1]];
        let theta = vd[1].atan2(vd[0]);
        let ratio = (vd[0].hypot(vd[1]) / airspeed).clamp(0.0, 1.0);
        let phi = ratio.acos();
        // The UAV's offset from its station, left of theta: minus err's
        // component along theta's left normal.
        let left = [-theta.sin(), theta.cos()];
        let offset = -(err[0] * left[0] + err[1] * left[1]);
        (theta, phi, offset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(relative: [f64; 2], velocity: [f64; 2]) -> TargetEstimate {
        TargetEstimate::settled(relative, velocity)
    }

    #[test]
    fn starts_and_stops_on_the_orbit_share_with_hysteresis() {
        let params = Params::default();
        let v = 16.0;
        // The air-relative speed whose tightest orbit needs `share` R_M.
        let speed_for =
            |share: f64| ((share * params.perception.range_limit_m * v * params.uav.yaw_rate_max).sqrt() - v) / v;
        let (enter, exit) = (
            speed_for(params.escort.enter_orbit_share),
            speed_for(params.escort.exit_orbit_share),
        );
        assert!(exit < enter);
        // The defaults are the earlier 65 % / 60 % speed ratios in still air.
        assert!(
            (enter - 0.65).abs() < 0.005 && (exit - 0.6).abs() < 0.005,
            "{enter} {exit}"
        );
        let mut escort = Escort::new();
        let at = |ratio: f64| estimate([60.0, 0.0], [ratio * v, 0.0]);
        assert!(!escort.update(Some(&at(enter - 0.01)), v, true, &params));
        assert!(escort.update(Some(&at(enter + 0.01)), v, true, &params));
        // Between the thresholds it keeps what it was doing.
        assert!(escort.update(Some(&at(0.5 * (enter + exit))), v, true, &params));
        assert!(!escort.update(Some(&at(exit - 0.01)), v, true, &params));
        assert!(!escort.update(Some(&at(0.5 * (enter + exit))), v, true, &params));
        // It hands back to the orbit only once the orbit sees the target
        // (on the UAV's right); it keeps escorting meanwhile.
        assert!(escort.update(Some(&at(enter + 0.01)), v, true, &params));
        assert!(escort.update(Some(&at(exit - 0.01)), v, false, &params));
        assert!(escort.update(Some(&at(exit - 0.1)), v, false, &params));
        assert!(!escort.update(Some(&at(exit - 0.01)), v, true, &params));
        // No estimate, or an untrusted one, stops it.
        assert!(escort.update(Some(&at(enter + 0.1)), v, true, &params));
        assert!(!escort.update(None, v, true, &params));
        assert!(escort.update(Some(&at(enter + 0.1)), v, true, &params));
        let mut vague = at(enter + 0.1);
        vague.covariance[2][2] = 100.0;
        assert!(!escort.update(Some(&vague), v, true, &params));
        // In wind it is the speed through the air that counts: 7 m/s over
        // the ground into an 8 m/s headwind is 15 m/s through the air.
        let mut headwind = estimate([60.0, 0.0], [7.0, 0.0]);
        assert!(!escort.update(Some(&headwind), v, true, &params));
        headwind.wind = Some([-8.0, 0.0]);
        assert!(escort.update(Some(&headwind), v, true, &params));
    }

    /// The station straight behind the target, so the geometry below is
    /// along one axis.
    fn behind() -> Params {
        let mut params = Params::default();
        params.escort.station_bearing_deg = 180.0;
        params
    }

    #[test]
    fn at_its_station_the_uav_weaves_about_the_targets_course() {
        let params = Params::default();
        let (p, g) = (&params.escort, params.escort_geometry());
        let escort = Escort::new();
        // Target driving north-east at 11 m/s; the UAV sits exactly at the
        // station, standoff_m from the target at station_bearing_deg from
        // its course: r = target - UAV = -station.
        let course = std::f64::consts::FRAC_PI_4;
        let bearing = course + p.station_bearing_deg.to_radians();
        let r = [-g.standoff_m * bearing.cos(), -g.standoff_m * bearing.sin()];
        let e = estimate(r, [11.0 * course.cos(), 11.0 * course.sin()]);
        let (theta, phi, offset) = escort.track(&e, 16.0, p, &g);
        assert!((theta - course).abs() < 1e-9, "theta {theta}");
        assert!((phi - (11.0_f64 / 16.0).acos()).abs() < 1e-9, "phi {phi}");
        assert!(offset.abs() < 1e-9, "offset {offset}");
    }

    #[test]
    fn a_lagging_uav_flies_straight_at_its_station_and_a_leading_one_weaves() {
        let params = behind();
        let (p, g) = (&params.escort, params.escort_geometry());
        let mut escort = Escort::new();
        // Target 150 m east of the UAV, driving east at 11 m/s: the UAV is
        // 150 - d behind its station and must fly flat out, due east.
        let far = estimate([150.0, 0.0], [11.0, 0.0]);
        let (theta, phi, offset) = escort.track(&far, 16.0, p, &g);
        assert!(theta.abs() < 1e-12, "theta {theta}");
        assert!(phi.abs() < 1e-12, "phi {phi}");
        assert!(offset.abs() < 1e-9, "offset {offset}");
        // Heading north, it is told to turn right (negative yaw rate).
        assert!(escort.yaw_rate(&far, std::f64::consts::FRAC_PI_2, 16.0, &params) < 0.0);
        // At its station: the mean ground speed must be the target's, so
        // the UAV weaves at acos(11 / 16) about east.
        let home = estimate([g.standoff_m, 0.0], [11.0, 0.0]);
        let (theta, phi, _) = escort.track(&home, 16.0, p, &g);
        assert!(theta.abs() < 1e-12);
        assert!((phi - (11.0_f64 / 16.0).acos()).abs() < 1e-12, "phi {phi}");
        // Ahead of its station (too close behind the target) it slows, so
        // weaves wider, never reversing.
        let close = estimate([g.standoff_m - 40.0, 0.0], [11.0, 0.0]);
        let (theta, phi_close, _) = escort.track(&close, 16.0, p, &g);
        assert!(theta.abs() < 1e-12);
        assert!(phi_close > phi && phi_close < std::f64::consts::FRAC_PI_2);
    }

    #[test]
    fn the_weave_flips_side_past_its_half_width() {
        let params = behind();
        let (p, g) = (&params.escort, params.escort_geometry());
        let mut escort = Escort::new();
        let w = g.weave_half_width_m;
        // The UAV is w + 1 m left (north) of its station: head right of the
        // track, i.e. the desired heading is theta - phi.
        let left = estimate([g.standoff_m, -(w + 1.0)], [11.0, 0.0]);
        let (theta, phi, offset) = escort.track(&left, 16.0, p, &g);
        assert!(offset > w, "offset {offset}");
        let u = escort.yaw_rate(&left, theta, 16.0, &params);
        assert!((u - p.heading_gain * -phi).abs() < 1e-9, "u {u}, phi {phi}");
        // Inside the band it keeps the side.
        let inside = estimate([g.standoff_m, 0.0], [11.0, 0.0]);
        let (theta, phi, _) = escort.track(&inside, 16.0, p, &g);
        let u = escort.yaw_rate(&inside, theta, 16.0, &params);
        assert!((u + p.heading_gain * phi).abs() < 1e-9);
        // Past the band on the right it flips back to the left.
        let right = estimate([g.standoff_m, w + 1.0], [11.0, 0.0]);
        let (theta, phi, _) = escort.track(&right, 16.0, p, &g);
        let u = escort.yaw_rate(&right, theta, 16.0, &params);
        assert!((u - p.heading_gain * phi).abs() < 1e-9);
    }

    proptest::proptest! {
        /// Any finite estimate, heading and airspeed gives a finite yaw
        /// rate, whatever the escort's state.
        #[test]
        fn any_finite_input_gives_a_finite_command(
            rx in -1e4..1e4f64, ry in -1e4..1e4f64, vx in -60.0..60.0f64, vy in -60.0..60.0f64,
            yaw in -10.0..10.0f64, airspeed in 1.0..100.0f64, side in 0..3u8,
        ) {
            let mut escort = Escort::new();
            escort.side = f64::from(side) - 1.0;
            let u = escort.yaw_rate(&estimate([rx, ry], [vx, vy]), yaw, airspeed, &Params::default());
            proptest::prop_assert!(u.is_finite());
            proptest::prop_assert!(escort.side == 1.0 || escort.side == -1.0);
        }
    }

    #[test]
    fn non_finite_input_gives_a_finite_command() {
        let mut escort = Escort::new();
        let bad = estimate([f64::NAN, 0.0], [11.0, f64::INFINITY]);
        assert!(escort.yaw_rate(&bad, 0.0, 16.0, &Params::default()).is_finite());
        assert!(!escort.update(Some(&bad), 16.0, true, &Params::default()));
    }
}
