//! Station commands to autopilot setpoints, never beyond the config's
//! limits, counting every clip:
//!
//! - the yaw rate `u_psi` (ENU, positive left, Eq. 1) becomes the
//!   coordinated-turn roll `roll = atan(-V_t u_psi / g)` (MODEL.md; positive
//!   right wing down, MAVLink's sign too) at constant airspeed, with a
//!   proportional altitude hold on pitch;
//! - on PX4 the yaw rate becomes instead a path setpoint that PX4's own
//!   guidance and TECS fly ([`Shaper::path`]: the path through the aircraft
//!   along its velocity, curved by `u_psi / V`, with PX4's sign of the
//!   acceleration, [`Curvature`]);
//! - the pan and tilt rates become the gimbal's body yaw rate (positive
//!   right) and pitch rate (positive up), then the rates in the mount's
//!   frame ([`super::mount::mount_rates`], clipped by [`Shaper::mount_gimbal`]).
//!
//! Pure arithmetic: no MAVLink types, no I/O.

use super::config::{Curvature, Limits};
use super::frames::gimbal_rates_from_pan_tilt;
use serde::{Deserialize, Serialize};

pub use crate::geometry::coordinated_roll;

/// An attitude setpoint in MAVLink's conventions, radians: roll positive
/// right wing down, pitch positive nose up; thrust 0..1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AttitudeSetpoint {
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Thrust, 0..1.
    pub thrust: f64,
}

/// A gimbal rate setpoint in MAVLink's conventions, rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GimbalRates {
    /// Yaw rate, positive right, rad/s.
    pub yaw_rate: f64,
    /// Pitch rate, positive up, rad/s.
    pub pitch_rate: f64,
}

/// How many values were clipped to a limit, per kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Clips {
    /// Commanded yaw rates beyond `limits.yaw_rate_max` (or not finite).
    pub yaw_rate: u64,
    /// Roll setpoints beyond `limits.roll_max_rad`.
    pub roll: u64,
    /// Pan rates beyond `limits.pan_rate_max`.
    pub pan_rate: u64,
    /// Tilt rates beyond `limits.tilt_rate_max`.
    pub tilt_rate: u64,
    /// Altitude-hold pitch setpoints beyond `limits.pitch_max_rad`.
    pub pitch: u64,
    /// Gimbal rates in the mount's frame ([`Shaper::mount_gimbal`]) beyond
    /// `limits.pan_rate_max` (yaw) or `limits.tilt_rate_max` (pitch), or
    /// not finite: near the body's down axis and the tilt joint's +-90 deg.
    #[serde(default)]
    pub mount_rate: u64,
}

impl Clips {
    /// All clips together.
    pub fn total(&self) -> u64 {
        self.yaw_rate + self.roll + self.pan_rate + self.tilt_rate + self.pitch + self.mount_rate
    }
}

fn clip(x: f64, limit: f64, count: &mut u64) -> f64 {
    if !x.is_finite() {
        *count += 1;
        return 0.0;
    }
    if x.abs() > limit {
        *count += 1;
        return x.signum() * limit;
    }
    x
}

/// Turns commands into setpoints within the limits and counts the clips.
#[derive(Debug, Clone)]
pub struct Shaper {
    limits: Limits,
    thrust: f64,
    altitude_gain: f64,
    clips: Clips,
}

impl Shaper {
    /// A shaper with these limits, the cruise `thrust` (0..1) and the
    /// altitude-hold gain (rad of pitch per metre).
    pub fn new(limits: Limits, thrust: f64, altitude_gain: f64) -> Self {
        Self {
            limits,
            thrust: thrust.clamp(0.0, 1.0),
            altitude_gain,
            clips: Clips::default(),
        }
    }

    /// The roll for an ENU yaw rate (rad/s) at `airspeed` (m/s) on an
    /// airframe that turns at `efficiency` of the coordinated rate
    /// (`onboard::turn`; 1 coordinated): the yaw rate clipped to
    /// `yaw_rate_max`, the roll of `rate / efficiency`, clipped to
    /// `roll_max_rad`.
    pub fn roll(&mut self, yaw_rate: f64, airspeed: f64, efficiency: f64) -> f64 {
        let r = clip(yaw_rate, self.limits.yaw_rate_max, &mut self.clips.yaw_rate);
        let v = if airspeed.is_finite() { airspeed.max(0.0) } else { 0.0 };
        let eta = if efficiency.is_finite() && efficiency > 0.1 {
            efficiency
        } else {
            1.0
        };
        clip(
            coordinated_roll(r / eta, v),
            self.limits.roll_max_rad,
            &mut self.clips.roll,
        )
    }

    /// The attitude setpoint for `roll` (from [`Shaper::roll`]) with the
    /// altitude hold: pitch = gain x (held altitude - altitude), clipped.
    pub fn attitude(&mut self, roll: f64, altitude_error_m: f64) -> AttitudeSetpoint {
        let roll = clip(roll, self.limits.roll_max_rad, &mut self.clips.roll);
        let pitch = clip(
            self.altitude_gain * altitude_error_m,
            self.limits.pitch_max_rad,
            &mut self.clips.pitch,
        );
        AttitudeSetpoint {
            roll,
            pitch,
            thrust: self.thrust,
        }
    }

    /// The gimbal rates for keepsight's pan and tilt rates (rad/s), each
    /// clipped to its limit.
    pub fn gimbal(&mut self, pan_rate: f64, tilt_rate: f64) -> GimbalRates {
        let p = clip(pan_rate, self.limits.pan_rate_max, &mut self.clips.pan_rate);
        let t = clip(tilt_rate, self.limits.tilt_rate_max, &mut self.clips.tilt_rate);
        let (yaw_rate, pitch_rate) = gimbal_rates_from_pan_tilt(p, t);
        GimbalRates { yaw_rate, pitch_rate }
    }

    /// The gimbal rates converted into the mount's frame
    /// ([`super::mount::mount_rates`]), clipped like the body rates they
    /// come from: the yaw rate to `pan_rate_max`, the pitch rate to
    /// `tilt_rate_max` (each value clipped counted in `mount_rate`).
    pub fn mount_gimbal(&mut self, (yaw_rate, pitch_rate): (f64, f64)) -> GimbalRates {
        GimbalRates {
            yaw_rate: clip(yaw_rate, self.limits.pan_rate_max, &mut self.clips.mount_rate),
            pitch_rate: clip(pitch_rate, self.limits.tilt_rate_max, &mut self.clips.mount_rate),
        }
    }

    /// The clips so far.
    pub fn clips(&self) -> Clips {
        self.clips
    }
}

/// A SET_POSITION_TARGET_GLOBAL_INT for PX4's fixed-wing offboard
/// guidance: the path through `lat, lon` tangent to `velocity` with the
/// curvature of `acceleration` (NED, m/s and m/s^2), its height held by
/// TECS at `alt_msl_m` (MAV_FRAME_GLOBAL_INT). Every number finite.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PathSetpoint {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Ground velocity (north, east), m/s; `None`: a point to fly to and
    /// circle (PX4 then loiters at NAV_LOITER_RAD).
    pub velocity: Option<[f64; 2]>,
    /// Acceleration normal to the velocity (north, east), m/s^2, in PX4's
    /// sign ([`Curvature`]); `None`: straight.
    pub acceleration: Option<[f64; 2]>,
    /// Vertical velocity, NED (positive down), m/s: towards the held
    /// altitude ([`climb_towards`]); PX4 needs a finite one for the path
    /// (a NaN component drops the velocity, and the curvature with it).
    pub vz: f64,
}

/// Below this ground speed the velocity's direction says nothing: the
/// heading is used instead, m/s.
pub const MIN_PATH_SPEED: f64 = 3.0;
/// The vertical velocity (NED, m/s) that closes `hold - now` (MSL, m) in
/// [`CLIMB_TIME_S`], at most [`CLIMB_MAX`]: a zero one, sent with the path,
/// held the SIH's climb rate at zero and let the height drift (30 m in a
/// minute on one flight), the altitude asked notwithstanding.
pub fn climb_towards(hold: f64, now: f64) -> f64 {
    (-(hold - now) / CLIMB_TIME_S).clamp(-CLIMB_MAX, CLIMB_MAX)
}

/// The time constant of [`climb_towards`], s.
pub const CLIMB_TIME_S: f64 = 4.0;
/// The largest climb or sink rate asked, m/s (within FW_T_CLMB_MAX and
/// FW_T_SINK_MIN's defaults).
pub const CLIMB_MAX: f64 = 1.5;

/// Where the aircraft is, for [`Shaper::path`]: MAVLink's conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathFrom {
    /// Latitude and longitude, degrees.
    pub latlon: (f64, f64),
    /// MSL altitude now, m.
    pub alt_msl_m: f64,
    /// MSL altitude to hold, m: asked as it is, not relative to the
    /// current one (PX4's offboard altitude sits a few metres off
    /// GLOBAL_POSITION_INT's on the SIH, so a setpoint that followed the
    /// aircraft would hold nothing), once within `alt_window_m` of it.
    pub hold_msl_m: f64,
    /// The farthest above or below the current altitude a setpoint is
    /// asked, m (`[px4] altitude_window_m`): PX4 flies a position setpoint
    /// that is laterally close and more than NAV_FW_ALT_RAD above or below
    /// as a loiter around that point until the height is reached, the path
    /// and its curvature dropped ([`Shaper::path`]).
    pub alt_window_m: f64,
    /// Ground velocity (north, east), m/s.
    pub ground_velocity: (f64, f64),
    /// Heading (NED yaw), rad.
    pub heading: f64,
    /// Airspeed, m/s.
    pub airspeed: f64,
}

impl Shaper {
    /// A station's ENU yaw rate (rad/s) clipped to `yaw_rate_max` (a NaN to
    /// 0), the clip counted: what [`Shaper::path`] flies.
    pub fn turn_rate(&mut self, yaw_rate: f64) -> f64 {
        clip(yaw_rate, self.limits.yaw_rate_max, &mut self.clips.yaw_rate)
    }

    /// The PX4 path setpoint that flies the ENU yaw rate `r` (rad/s,
    /// positive left; from [`Shaper::turn_rate`]) with TECS holding height
    /// and airspeed: the path through the aircraft along its ground
    /// velocity `v` (the heading at the airspeed below [`MIN_PATH_SPEED`])
    /// with curvature `r / |v|`, so the normal acceleration is `|v| r`,
    /// turned by `sign`. The acceleration is clipped to the coordinated
    /// turn at `roll_max_rad` (`g tan(roll_max)`, counted as a roll clip);
    /// `None` when no finite setpoint can be made (nothing is sent).
    ///
    /// The altitude asked is the one held, brought within `alt_window_m`
    /// of the current one. The path's point is the aircraft's own, so PX4
    /// 1.15 (`FixedwingPositionControl::handle_setpoint_type`) would fly a
    /// setpoint more than NAV_FW_ALT_RAD (10 m) above or below it as
    /// SETPOINT_TYPE_LOITER around that point, and keep doing so until the
    /// height is reached: on the SIH, after a sink in a hard turn, the
    /// aircraft then circled its own position at 3-10 degrees of bank and
    /// drifted 40-60 m in height while the station asked for its hardest
    /// turn. The vertical velocity still closes on the held altitude.
    pub fn path(&mut self, r: f64, at: PathFrom, sign: Curvature) -> Option<PathSetpoint> {
        let max = self.limits.yaw_rate_max;
        let r = if r.is_finite() { r.clamp(-max, max) } else { 0.0 };
        let (vn, ve) = at.ground_velocity;
        let speed = vn.hypot(ve);
        let v = if speed.is_finite() && speed >= MIN_PATH_SPEED {
            [vn, ve]
        } else if at.airspeed.is_finite() && at.airspeed >= MIN_PATH_SPEED && at.heading.is_finite() {
            [at.airspeed * at.heading.cos(), at.airspeed * at.heading.sin()]
        } else {
            return None;
        };
        let speed = v[0].hypot(v[1]);
        let a_max = crate::geometry::GRAVITY * self.limits.roll_max_rad.tan();
        let a = clip(r * speed, a_max, &mut self.clips.roll);
        // Left of v in NED is (v_e, -v_n) / |v|: a left turn (r > 0)
        // accelerates that way.
        let left = [v[1] / speed, -v[0] / speed];
        let s = match sign {
            Curvature::Ned => 1.0,
            Curvature::Reversed => -1.0,
        };
        let acc = [s * a * left[0], s * a * left[1]];
        let sp = PathSetpoint {
            lat_deg: at.latlon.0,
            lon_deg: at.latlon.1,
            alt_msl_m: at.alt_msl_m + (at.hold_msl_m - at.alt_msl_m).clamp(-at.alt_window_m, at.alt_window_m),
            velocity: Some(v),
            acceleration: (a.abs() >= 1e-3).then_some(acc),
            vz: climb_towards(at.hold_msl_m, at.alt_msl_m),
        };
        sp.is_finite().then_some(sp)
    }
}

impl PathSetpoint {
    /// Every number finite (a NaN is never sent).
    pub fn is_finite(&self) -> bool {
        [self.lat_deg, self.lon_deg, self.alt_msl_m, self.vz]
            .into_iter()
            .chain(self.velocity.into_iter().flatten())
            .chain(self.acceleration.into_iter().flatten())
            .all(f64::is_finite)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onboard::frames::quaternion_from_euler;
    use crate::onboard::mount::{Lean, MountReport, mount_rates};

    #[test]
    fn a_right_turn_banks_right() {
        // The equilibrium of MODEL.md: -V/R_d = -16/70 rad/s.
        let r = coordinated_roll(-16.0 / 70.0, 16.0);
        assert!((r - (16.0 * 16.0 / 70.0 / crate::geometry::GRAVITY).atan()).abs() < 1e-12);
        assert!(r > 0.0);
        assert!(coordinated_roll(0.2, 16.0) < 0.0);
        assert_eq!(coordinated_roll(0.0, 16.0), 0.0);
    }

    #[test]
    fn out_of_limit_commands_are_clipped_and_counted() {
        let limits = Limits::default();
        let mut s = Shaper::new(limits.clone(), 0.5, 0.02);
        // Within limits: nothing clipped.
        let r = s.roll(-0.2, 16.0, 1.0);
        assert!((r - coordinated_roll(-0.2, 16.0)).abs() < 1e-12);
        assert_eq!(s.clips().total(), 0);
        // An airframe turning at 0.7 of the coordinated rate is asked the
        // roll of 0.2 / 0.7 rad/s.
        let r = s.roll(-0.2, 16.0, 0.7);
        assert!((r - coordinated_roll(-0.2 / 0.7, 16.0)).abs() < 1e-12);
        assert_eq!(s.clips().total(), 0);
        // 3 rad/s is beyond yaw_rate_max = 0.5; the roll of 0.5 rad/s at
        // 16 m/s (39 deg) is within 0.7 rad.
        let r = s.roll(-3.0, 16.0, 1.0);
        assert!((r - coordinated_roll(-0.5, 16.0)).abs() < 1e-12);
        assert_eq!(s.clips().yaw_rate, 1);
        // At 30 m/s the same yaw rate needs 57 deg: the roll is clipped too.
        let r = s.roll(0.5, 30.0, 1.0);
        assert!((r + limits.roll_max_rad).abs() < 1e-12);
        assert_eq!(s.clips().roll, 1);
        let g = s.gimbal(2.0, -9.0);
        assert_eq!((g.yaw_rate, g.pitch_rate), (-1.5, -1.5));
        assert_eq!((s.clips().pan_rate, s.clips().tilt_rate), (1, 1));
        let a = s.attitude(0.1, 100.0);
        assert!((a.pitch - limits.pitch_max_rad).abs() < 1e-12 && a.thrust == 0.5);
        assert_eq!(s.clips().pitch, 1);
        // Garbage never passes.
        let r = s.roll(f64::NAN, 16.0, 1.0);
        assert_eq!(r, 0.0);
        let g = s.gimbal(f64::INFINITY, 0.0);
        assert!(g.yaw_rate == 0.0 && g.pitch_rate == 0.0);
        assert_eq!(s.clips().total(), 7);
    }

    /// PX4 1.15's reading of a setpoint's velocity and acceleration
    /// (`FixedwingPositionControl.cpp`, the offboard branch of `Run()`, as
    /// read, not copied): the signed loiter radius `-(v^ x a_n^) |v|^2 /
    /// |a_n|`, positive clockwise seen from above (NPFG, NED).
    fn px4_115_radius(v: [f64; 2], a: [f64; 2]) -> f64 {
        let speed = v[0].hypot(v[1]);
        let u = [v[0] / speed, v[1] / speed];
        let along = a[0] * u[0] + a[1] * u[1];
        let n = [a[0] - along * u[0], a[1] - along * u[1]];
        let norm = n[0].hypot(n[1]);
        let direction = -(u[0] * n[1] - u[1] * n[0]) / norm;
        direction * speed * speed / norm
    }

    fn north_at_13() -> PathFrom {
        PathFrom {
            latlon: (47.0, 8.0),
            alt_msl_m: 500.0,
            hold_msl_m: 500.0,
            alt_window_m: 8.0,
            ground_velocity: (13.0, 0.0),
            heading: 0.0,
            airspeed: 13.0,
        }
    }

    #[test]
    fn px4_turns_the_way_the_station_asks_at_the_radius_asked() {
        let mut s = Shaper::new(Limits::default(), 0.5, 0.02);
        // keepsight's clockwise orbit at R_d = 70 m: ENU yaw rate -V/R_d.
        let r = s.turn_rate(-13.0 / 70.0);
        let sp = s.path(r, north_at_13(), Curvature::Reversed).unwrap();
        let (v, a) = (sp.velocity.unwrap(), sp.acceleration.unwrap());
        assert_eq!(v, [13.0, 0.0]);
        // PX4 1.15 reads it as a clockwise loiter of 70 m: a right turn.
        assert!((px4_115_radius(v, a) - 70.0).abs() < 1e-9, "{}", px4_115_radius(v, a));
        // On the wire the acceleration points left (west): the reversal.
        assert!(a[1] < 0.0 && a[0].abs() < 1e-12, "{a:?}");
        // With the NED convention it points into the turn (east), |v| r.
        let ned = s.path(r, north_at_13(), Curvature::Ned).unwrap();
        let an = ned.acceleration.unwrap();
        assert!(
            (an[1] - 13.0 * 13.0 / 70.0).abs() < 1e-9 && an[0].abs() < 1e-12,
            "{an:?}"
        );
        // A left turn is counter-clockwise (negative), flying east too.
        let east = PathFrom {
            ground_velocity: (0.0, 13.0),
            ..north_at_13()
        };
        let left = s.path(0.2, east, Curvature::Reversed).unwrap();
        let radius = px4_115_radius(left.velocity.unwrap(), left.acceleration.unwrap());
        assert!((radius + 13.0 / 0.2).abs() < 1e-9, "{radius}");
        // Straight: no acceleration at all (PX4 then flies the tangent).
        assert!(
            s.path(0.0, north_at_13(), Curvature::Reversed)
                .unwrap()
                .acceleration
                .is_none()
        );
        assert_eq!(s.clips().total(), 0);
    }

    #[test]
    fn the_path_stays_within_the_limits_and_never_carries_a_nan() {
        let limits = Limits::default();
        let mut s = Shaper::new(limits.clone(), 0.5, 0.02);
        // 3 rad/s is clipped to yaw_rate_max (counted once, per command).
        let r = s.turn_rate(3.0);
        assert!((r - limits.yaw_rate_max).abs() < 1e-12 && s.clips().yaw_rate == 1);
        // At 25 m/s, 0.5 rad/s needs 12.5 m/s^2: beyond g tan(0.7) = 8.24.
        let fast = PathFrom {
            ground_velocity: (25.0, 0.0),
            ..north_at_13()
        };
        let a = s.path(r, fast, Curvature::Ned).unwrap().acceleration.unwrap();
        let a_max = crate::geometry::GRAVITY * limits.roll_max_rad.tan();
        assert!((a[0].hypot(a[1]) - a_max).abs() < 1e-9, "{a:?}");
        assert_eq!(s.clips().roll, 1);
        // A garbage rate flies straight; no velocity and no heading: nothing.
        assert!(
            s.path(f64::NAN, north_at_13(), Curvature::Ned)
                .unwrap()
                .acceleration
                .is_none()
        );
        let lost = PathFrom {
            ground_velocity: (f64::NAN, 0.0),
            airspeed: f64::NAN,
            ..north_at_13()
        };
        assert!(s.path(0.1, lost, Curvature::Ned).is_none());
        // Standing still: the heading at the airspeed gives the direction.
        let slow = PathFrom {
            ground_velocity: (0.5, 0.0),
            heading: std::f64::consts::FRAC_PI_2,
            ..north_at_13()
        };
        let v = s.path(0.0, slow, Curvature::Ned).unwrap().velocity.unwrap();
        assert!(v[0].abs() < 1e-9 && (v[1] - 13.0).abs() < 1e-9, "{v:?}");
        let garbage = PathFrom {
            latlon: (f64::NAN, 8.0),
            ..north_at_13()
        };
        assert!(s.path(0.1, garbage, Curvature::Ned).is_none());
        // The altitude asked is the one held within the window, beyond it
        // the window's edge towards it (never a PX4 loiter to altitude).
        let near = PathFrom {
            hold_msl_m: 506.0,
            ..north_at_13()
        };
        assert_eq!(s.path(0.0, near, Curvature::Ned).unwrap().alt_msl_m, 506.0);
        let climb = PathFrom {
            hold_msl_m: 530.0,
            ..north_at_13()
        };
        let up = s.path(0.0, climb, Curvature::Ned).unwrap();
        assert_eq!((up.alt_msl_m, up.vz), (508.0, -CLIMB_MAX));
        let sink = PathFrom {
            hold_msl_m: 470.0,
            ..north_at_13()
        };
        let down = s.path(0.0, sink, Curvature::Ned).unwrap();
        assert_eq!((down.alt_msl_m, down.vz), (492.0, CLIMB_MAX));
        assert!(
            (climb_towards(500.0, 502.0) - 0.5).abs() < 1e-12,
            "2 m high: sink at 0.5 m/s"
        );
        assert_eq!(s.path(0.0, north_at_13(), Curvature::Ned).unwrap().vz, 0.0);
    }

    #[test]
    fn at_the_singular_joints_the_rates_stay_finite_and_within_the_limits() {
        // The camera on the body's down axis (tilt joint -90, roll 0), the
        // tilt joint at +-90 with a rolled joint, beyond -90, the aircraft
        // swinging at 0.5 rad/s: every answer finite, and within the limits
        // once the shaper has clipped it (each clip counted).
        let limits = Limits::default();
        let mut shaper = Shaper::new(limits.clone(), 0.5, 0.02);
        let (mut n, mut clipped) = (0, 0);
        for roll_s in [0.0, 1e-9, 0.2, -0.5] {
            for tilt_s in [-90.0, -89.999, -90.001, 90.0, -135.0, -45.0] {
                for pan in [0.0, 90.0, -90.0, 180.0] {
                    for (roll, pitch) in [(0.0, 0.0), (0.6, 0.1), (-0.6, -0.2)] {
                        let q = quaternion_from_euler(roll_s, f64::to_radians(tilt_s), f64::to_radians(pan));
                        let lean = Lean {
                            roll,
                            pitch,
                            roll_rate: 0.5,
                            pitch_rate: -0.5,
                        };
                        for report in [MountReport::ServoJoints, MountReport::Horizon] {
                            let att = (roll, pitch, 0.0);
                            let (y, p) = mount_rates(report, q, 32, att, lean, (1.5, -1.5), None).unwrap();
                            assert!(y.is_finite() && p.is_finite(), "{report:?} {y} {p}");
                            let before = shaper.clips().mount_rate;
                            let g = shaper.mount_gimbal((y, p));
                            assert!(
                                g.yaw_rate.abs() <= limits.pan_rate_max && g.pitch_rate.abs() <= limits.tilt_rate_max
                            );
                            let over =
                                u64::from(y.abs() > limits.pan_rate_max) + u64::from(p.abs() > limits.tilt_rate_max);
                            assert_eq!(shaper.clips().mount_rate - before, over);
                            clipped += over;
                            n += 1;
                        }
                    }
                }
            }
        }
        assert_eq!(n, 4 * 6 * 4 * 3 * 2);
        assert!(clipped > 0, "the singular cases ask more than the limits");
        // Not finite is clipped to zero and counted.
        let g = shaper.mount_gimbal((f64::NAN, 0.1));
        assert_eq!((g.yaw_rate, g.pitch_rate), (0.0, 0.1));
    }
}
