//! The loss-of-command loiter around the target: the bridge keeps its own
//! estimate of where the target is (each tracked pixel geolocated on flat
//! ground through the attitude and gimbal chain of `docs/MODEL.md`, with
//! `controller::pbvs::geolocate`, Eqs. 2-4 inverted at the known altitude
//! `H`), and when commands stop it asks the autopilot to circle that point
//! at `R_d`:
//!
//! - PX4: MAV_CMD_DO_ORBIT (radius signed by direction; a fixed wing flies
//!   it in Hold, navigator_main.cpp). PX4's DO_REPOSITION ignores a radius
//!   (it loiters at NAV_LOITER_RAD), so it is not used;
//! - ArduPlane: MAV_CMD_DO_REPOSITION with CHANGE_MODE, param3 the radius,
//!   param4 the direction (0 clockwise; GCS_Mavlink.cpp,
//!   handle_command_int_do_reposition): GUIDED, loitering at the point;
//! - without a recent estimate, or when the autopilot refuses: on PX4 the
//!   mode loiter where the aircraft is (DO_SET_MODE,
//!   `autopilot::loiter_request`); on ArduPlane never a mode change (the
//!   bridge could not come back to GUIDED): a DO_REPOSITION loiter around
//!   the aircraft itself, or nothing at all (GUIDED then loiters at its last
//!   guided point by itself, `mode_guided.cpp`).
//!
//! [`Grace`] is the wait between a lapse of the station's commands and
//! that request (`loiter.grace_s`): the last steering setpoint bridges a
//! short lapse, a command within it cancels the loiter.
//!
//! Pure arithmetic: no I/O.

use super::autopilot::AutopilotKind;
use super::config::{Loiter, LoiterCentre};
use super::frames::offset_latlon;
use super::link::Orbit;
use crate::controller::pbvs::geolocate;
use crate::geometry::{Attitude, GimbalAngles, Pixel};

/// The grace between the vehicle core's loiter decision and the request
/// (`loiter.grace_s`), on the bridge clock, seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Grace {
    due: Option<f64>,
}

/// What the bridge does while the vehicle core holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraceStep {
    /// Within the grace: the last steering setpoint goes on.
    Steer,
    /// The grace ran out with no command: ask for the loiter now.
    Loiter,
    /// No grace running (none began, or a command or a mode change ended it).
    Idle,
}

impl Grace {
    /// The core decided the loiter at `now`: with `grace_s` > 0 the request
    /// waits that long; true when it is to go out at once.
    pub fn lapse(&mut self, now: f64, grace_s: f64) -> bool {
        if grace_s > 0.0 {
            self.due = Some(now + grace_s);
            false
        } else {
            true
        }
    }

    /// Commands flow: no loiter is pending.
    pub fn cancel(&mut self) {
        self.due = None;
    }

    /// The step at `now`: `in_control` (armed, in the command mode) and
    /// `commanded` (a command in force again) end the grace without a
    /// loiter.
    pub fn step(&mut self, now: f64, in_control: bool, commanded: bool) -> GraceStep {
        let Some(due) = self.due else {
            return GraceStep::Idle;
        };
        if !in_control || commanded {
            self.due = None;
            GraceStep::Idle
        } else if now >= due {
            self.due = None;
            GraceStep::Loiter
        } else {
            GraceStep::Steer
        }
    }
}

/// The last geolocated target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetFix {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// When, seconds on the bridge clock.
    pub at_s: f64,
}

/// The ground point seen at `pixel` (px from the image centre, focal `f`
/// px) from a UAV at `(lat, lon)` degrees, `altitude` m above the target's
/// ground, with keepsight's attitude and gimbal angles; `None` when the ray
/// does not meet the ground.
pub fn geolocate_fix(
    pixel: (f64, f64),
    f: f64,
    attitude: Attitude,
    gimbal: GimbalAngles,
    altitude: f64,
    uav_latlon: (f64, f64),
    at_s: f64,
) -> Option<TargetFix> {
    let [east, north] = geolocate(Pixel::new(pixel.0, pixel.1), f, attitude, gimbal, [0.0, 0.0], altitude)?;
    // Beyond 5 km the flat-ground ray is grazing: no estimate.
    if east.hypot(north) > 5000.0 {
        return None;
    }
    let (lat_deg, lon_deg) = offset_latlon(uav_latlon.0, uav_latlon.1, east, north);
    Some(TargetFix { lat_deg, lon_deg, at_s })
}

/// What the bridge asks for when commands stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// MAV_CMD_DO_ORBIT around the point (PX4).
    Orbit(Orbit),
    /// MAV_CMD_DO_REPOSITION with a radius around the point (ArduPlane).
    Reposition(Orbit),
    /// MAV_CMD_DO_REPOSITION around the aircraft itself (ArduPlane without
    /// a recent target estimate: GUIDED kept).
    RepositionHere(Orbit),
    /// MAV_CMD_DO_SET_MODE to the loiter mode, where the aircraft is (PX4).
    Mode,
    /// Nothing: the autopilot's command mode loiters by itself (ArduPlane
    /// GUIDED without a position or an altitude known).
    Stay,
}

impl Request {
    /// Whether it circles the target estimate.
    pub fn on_target(&self) -> bool {
        matches!(self, Self::Orbit(_) | Self::Reposition(_))
    }
}

/// Where the aircraft is and how high: its `(lat, lon)` degrees, its MSL
/// altitude (for DO_ORBIT) and its altitude above home (for DO_REPOSITION),
/// m; the loiter keeps the current altitude.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Aircraft {
    /// Latitude and longitude, degrees.
    pub latlon: Option<(f64, f64)>,
    /// MSL altitude, m.
    pub alt_msl: Option<f64>,
    /// Altitude above home, m.
    pub alt_above_home: Option<f64>,
}

/// The request at `now_s` for this autopilot and `[loiter]`, from the last
/// fix and where the aircraft is.
pub fn request(kind: AutopilotKind, cfg: &Loiter, fix: Option<TargetFix>, now_s: f64, at: Aircraft) -> Request {
    let fix = fix.filter(|f| cfg.centre == LoiterCentre::Target && now_s - f.at_s <= cfg.max_estimate_age_s);
    let orbit = |(lat_deg, lon_deg): (f64, f64), alt_m| Orbit {
        lat_deg,
        lon_deg,
        alt_m,
        radius_m: cfg.radius_m,
        clockwise: cfg.clockwise,
    };
    let centre = fix.map(|f| (f.lat_deg, f.lon_deg));
    match kind {
        AutopilotKind::Px4 => match (centre, at.alt_msl) {
            (Some(c), Some(a)) => Request::Orbit(orbit(c, a)),
            _ => Request::Mode,
        },
        AutopilotKind::Ardupilot => match (centre, at.latlon, at.alt_above_home) {
            (Some(c), _, Some(a)) => Request::Reposition(orbit(c, a)),
            (None, Some(here), Some(a)) => Request::RepositionHere(orbit(here, a)),
            _ => Request::Stay,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onboard::frames::enu_offset;

    #[test]
    fn the_grace_bridges_a_short_lapse_and_loiters_after_a_long_one() {
        let mut g = Grace::default();
        assert_eq!(g.step(0.0, true, false), GraceStep::Idle);
        // No grace configured: the loiter at once.
        assert!(g.lapse(1.0, 0.0));
        assert_eq!(g.step(1.0, true, false), GraceStep::Idle);
        // A 2.5 s grace from 10 s: steering until 12.5, then the loiter, once.
        assert!(!g.lapse(10.0, 2.5));
        assert_eq!(g.step(10.0, true, false), GraceStep::Steer);
        assert_eq!(g.step(12.49, true, false), GraceStep::Steer);
        assert_eq!(g.step(12.5, true, false), GraceStep::Loiter);
        assert_eq!(g.step(12.6, true, false), GraceStep::Idle);
        // A command within the grace: no loiter, and none later.
        assert!(!g.lapse(20.0, 2.5));
        assert_eq!(g.step(21.0, true, true), GraceStep::Idle);
        assert_eq!(g.step(30.0, true, false), GraceStep::Idle);
        // Out of control (a pilot took over) within the grace: none either.
        assert!(!g.lapse(40.0, 2.5));
        assert_eq!(g.step(41.0, false, false), GraceStep::Idle);
        assert_eq!(g.step(43.0, true, false), GraceStep::Idle);
        // Streaming again cancels it.
        assert!(!g.lapse(50.0, 2.5));
        g.cancel();
        assert_eq!(g.step(60.0, true, false), GraceStep::Idle);
    }

    #[test]
    fn the_fix_is_where_the_camera_looks() {
        // Level, heading north (ENU yaw pi/2), camera out of the right wing
        // (pan -pi/2) tilted down 45 deg at 50 m: the target is 50 m east.
        let att = Attitude {
            roll: 0.0,
            pitch: 0.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let g = GimbalAngles {
            pan: -std::f64::consts::FRAC_PI_2,
            tilt: -std::f64::consts::FRAC_PI_4,
        };
        let fix = geolocate_fix((0.0, 0.0), 700.0, att, g, 50.0, (47.0, 8.0), 3.0).unwrap();
        let (e, n) = enu_offset(47.0, 8.0, fix.lat_deg, fix.lon_deg);
        assert!((e - 50.0).abs() < 1e-6 && n.abs() < 1e-6, "{e} {n}");
        // Looking at the horizon: no fix.
        let up = GimbalAngles { pan: 0.0, tilt: 0.1 };
        assert!(geolocate_fix((0.0, 0.0), 700.0, att, up, 50.0, (47.0, 8.0), 3.0).is_none());
    }

    /// A target fix 10 s into the flight, and the aircraft beside it.
    fn fixture() -> (TargetFix, Aircraft) {
        let fix = TargetFix {
            lat_deg: 47.001,
            lon_deg: 8.002,
            at_s: 10.0,
        };
        let at = Aircraft {
            latlon: Some((47.0, 8.0)),
            alt_msl: Some(450.0),
            alt_above_home: Some(50.0),
        };
        (fix, at)
    }

    #[test]
    fn each_autopilot_gets_its_own_loiter_and_stale_fixes_fall_back() {
        let cfg = Loiter::default();
        let (fix, at) = fixture();
        match request(AutopilotKind::Px4, &cfg, Some(fix), 12.0, at) {
            Request::Orbit(o) => {
                assert_eq!((o.lat_deg, o.lon_deg, o.alt_m), (47.001, 8.002, 450.0));
                assert!(o.clockwise && (o.radius_m - 70.0).abs() < 1e-12);
            }
            r => panic!("{r:?}"),
        }
        match request(AutopilotKind::Ardupilot, &cfg, Some(fix), 12.0, at) {
            Request::Reposition(o) => assert_eq!((o.lat_deg, o.alt_m), (47.001, 50.0)),
            r => panic!("{r:?}"),
        }
        // PX4: older than max_estimate_age_s, none at all, or no altitude:
        // the mode loiter.
        assert_eq!(request(AutopilotKind::Px4, &cfg, Some(fix), 30.0, at), Request::Mode);
        assert_eq!(request(AutopilotKind::Px4, &cfg, None, 12.0, at), Request::Mode);
        let no_msl = Aircraft { alt_msl: None, ..at };
        assert_eq!(
            request(AutopilotKind::Px4, &cfg, Some(fix), 12.0, no_msl),
            Request::Mode
        );
        assert!(!Request::Mode.on_target() && !Request::Stay.on_target());
    }

    #[test]
    fn arduplane_never_leaves_guided_for_a_mode_it_cannot_come_back_from() {
        let (fix, at) = fixture();
        let here = Loiter {
            centre: LoiterCentre::Here,
            ..Loiter::default()
        };
        // A stale estimate, none, or `centre = "here"`: a GUIDED loiter
        // around the aircraft itself, never DO_SET_MODE LOITER.
        for (cfg, fix) in [
            (Loiter::default(), Some(fix)),
            (Loiter::default(), None),
            (here, Some(fix)),
        ] {
            match request(AutopilotKind::Ardupilot, &cfg, fix, 30.0, at) {
                Request::RepositionHere(o) => {
                    assert_eq!((o.lat_deg, o.lon_deg, o.alt_m), (47.0, 8.0, 50.0));
                }
                r => panic!("{r:?}"),
            }
        }
        // Not even a position: nothing (GUIDED loiters by itself).
        let lost = Aircraft { latlon: None, ..at };
        assert_eq!(
            request(AutopilotKind::Ardupilot, &Loiter::default(), None, 12.0, lost),
            Request::Stay
        );
    }
}
