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
//! - without a recent estimate, or when the autopilot refuses, the mode
//!   loiter where the aircraft is (DO_SET_MODE, `autopilot::loiter_request`).
//!
//! Pure arithmetic: no I/O.

use super::autopilot::AutopilotKind;
use super::config::{Loiter, LoiterCentre};
use super::frames::offset_latlon;
use super::link::Orbit;
use crate::controller::pbvs::geolocate;
use crate::geometry::{Attitude, GimbalAngles, Pixel};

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
    /// MAV_CMD_DO_SET_MODE to the loiter mode, where the aircraft is.
    Mode,
}

/// The request at `now_s` for this autopilot and `[loiter]`, from the last
/// fix and the aircraft's altitudes (`alt_msl` for DO_ORBIT, `alt_above_home`
/// for DO_REPOSITION; the loiter keeps the current altitude).
pub fn request(
    kind: AutopilotKind,
    cfg: &Loiter,
    fix: Option<TargetFix>,
    now_s: f64,
    alt_msl: Option<f64>,
    alt_above_home: Option<f64>,
) -> Request {
    let fix = fix.filter(|f| cfg.centre == LoiterCentre::Target && now_s - f.at_s <= cfg.max_estimate_age_s);
    let Some(f) = fix else {
        return Request::Mode;
    };
    let orbit = |alt_m| Orbit {
        lat_deg: f.lat_deg,
        lon_deg: f.lon_deg,
        alt_m,
        radius_m: cfg.radius_m,
        clockwise: cfg.clockwise,
    };
    match kind {
        AutopilotKind::Px4 => alt_msl.map_or(Request::Mode, |a| Request::Orbit(orbit(a))),
        AutopilotKind::Ardupilot => alt_above_home.map_or(Request::Mode, |a| Request::Reposition(orbit(a))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onboard::frames::enu_offset;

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

    #[test]
    fn each_autopilot_gets_its_own_loiter_and_stale_fixes_fall_back() {
        let cfg = Loiter::default();
        let fix = TargetFix {
            lat_deg: 47.001,
            lon_deg: 8.002,
            at_s: 10.0,
        };
        match request(AutopilotKind::Px4, &cfg, Some(fix), 12.0, Some(450.0), Some(50.0)) {
            Request::Orbit(o) => {
                assert_eq!((o.lat_deg, o.lon_deg, o.alt_m), (47.001, 8.002, 450.0));
                assert!(o.clockwise && (o.radius_m - 70.0).abs() < 1e-12);
            }
            r => panic!("{r:?}"),
        }
        match request(AutopilotKind::Ardupilot, &cfg, Some(fix), 12.0, Some(450.0), Some(50.0)) {
            Request::Reposition(o) => assert_eq!(o.alt_m, 50.0),
            r => panic!("{r:?}"),
        }
        // Older than max_estimate_age_s, none at all, or `centre = "here"`.
        assert_eq!(
            request(AutopilotKind::Px4, &cfg, Some(fix), 30.0, Some(1.0), Some(1.0)),
            Request::Mode
        );
        assert_eq!(
            request(AutopilotKind::Px4, &cfg, None, 12.0, Some(1.0), Some(1.0)),
            Request::Mode
        );
        let here = Loiter {
            centre: LoiterCentre::Here,
            ..Loiter::default()
        };
        assert_eq!(
            request(AutopilotKind::Ardupilot, &here, Some(fix), 12.0, Some(1.0), Some(1.0)),
            Request::Mode
        );
        // No altitude known: the mode loiter.
        assert_eq!(
            request(AutopilotKind::Px4, &cfg, Some(fix), 12.0, None, Some(1.0)),
            Request::Mode
        );
    }
}
