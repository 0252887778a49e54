//! keepsight on a real ArduPlane (issue 25): ArduPilot's ArduPlane 4.6.3
//! SITL (`../shared/sitl/`, its plane model, EKF3, TECS, GUIDED, the servo
//! mount as a gimbal manager), `keepsight serve` on
//! `config/arduplane-sitl.toml` and `keepsight onboard` on
//! `config/onboard-arduplane-sitl.toml` (the binaries), and the camera
//! stand-in `tests/py/sitl_camera.py`, which flies the pre-flight, projects a
//! simulated ground target through the simulator's true pose and the mount's
//! true servo angles, and taps the bridge's MAVLink link.
//!
//! What a double could not check: the autopilot's own answers (refused
//! message intervals, the mount's real report frames and flags, the rate
//! targets it keeps), its turn rate for a given bank, TECS holding height
//! and airspeed, and its GUIDED loiter. The figures of every flight are
//! printed (`--nocapture`) for `docs/REPRODUCTION.md`.
//!
//! Each flight is one SITL at speed-up 3 (`util::sitl::speedup`), about a
//! minute of wall time each, one at a time: the five fit CI's six minutes.
//! Each skips where no SITL is found (`util::sitl`). Run them alone with
//! `cargo test --features nlopt,onboard --test it arduplane:: -- --nocapture --test-threads=1`.

use crate::util::flight::{Airframe, Checks, fly, num};
use crate::util::sitl::Autopilot;

/// The SITL plane: config/arduplane-sitl.toml's R_d and R_M, the tracking
/// altitude, the target 350 m ahead of the takeoff.
const PLANE: Airframe = Airframe {
    autopilot: Autopilot::ArduPlane,
    station_params: "config/arduplane-sitl.toml",
    onboard: "config/onboard-arduplane-sitl.toml",
    altitude: 100.0,
    r_d: 105.0,
    r_m: 160.0,
    target_north_m: 350.0,
};
/// AIRSPEED_MIN of ../shared/sitl/plane.parm; GUIDED's mode number.
const AIRSPEED_MIN: f64 = 10.0;
const GUIDED: f64 = 15.0;

/// SITL parameters: `wind` m/s from the west (a target running east has it
/// behind), none when 0.
fn wind(speed: f64) -> Vec<(&'static str, f64)> {
    if speed > 0.0 {
        vec![("SIM_WIND_SPD", speed), ("SIM_WIND_DIR", 270.0)]
    } else {
        Vec::new()
    }
}

/// The goals of issue 25 on the tracking phase: within R_M 98 % of the time
/// after the turn-in, the target in 99 % of the frames, the height within
/// 10 m of the commanded one, the airspeed never under AIRSPEED_MIN.
fn goals(c: &mut Checks, s: &serde_json::Value) {
    c.in_range_and_image(s);
    let height = num(s, &["track", "max_height_error_m"]);
    c.check(
        height <= 10.0,
        format!("height {height:.1} m off the commanded {} m (goal 10)", PLANE.altitude),
    );
    let v = num(s, &["track", "min_airspeed"]);
    c.check(
        v >= AIRSPEED_MIN,
        format!("airspeed down to {v:.1} m/s (AIRSPEED_MIN {AIRSPEED_MIN})"),
    );
}

/// One flight checks the bridge's mechanics on a 7 m/s target in calm air,
/// then the loss-of-command loiter after the station is killed:
/// - the bridge gets its streams (a refused 50 Hz interval asked again at
///   ArduPlane's 40 Hz): `state` at 30 Hz or more;
/// - before the hand-over, under the operator's ROI, the mount reports a
///   yaw lock (flags 60) and `state`'s pan/tilt give the true camera
///   direction within 2 degrees;
/// - after the handshake (GIMBAL_MANAGER_STATUS names the bridge) the
///   mount follows the station's pan rates (correlation 0.8 or more off the
///   body's down axis, where the pan is singular: `Checks::gimbal_follows`);
/// - while banked more than 10 degrees, `state` gives the true camera
///   direction within 2 degrees (95 % of the samples);
/// - no SET_ATTITUDE_TARGET ever forces the throttle (THROTTLE_IGNORE set
///   in every mask on the wire);
/// - the goals, for this target;
/// - after the station dies: a DO_REPOSITION centred within 25 m of the
///   target, a loiter flown around it (centre within 25 m, radius within
///   20 % of R_d), still GUIDED, and the camera's pan no longer slewing.
#[test]
fn arduplane_sitl_reads_and_drives_its_mount_never_forces_throttle_and_loiters_on_the_target() {
    let test = "arduplane::arduplane_sitl_reads_and_drives_its_mount_never_forces_throttle_and_loiters_on_the_target";
    let Some(sitl) = PLANE.ready(test) else {
        return;
    };
    let flown = fly(
        test,
        &sitl,
        &PLANE.flight("straight", 7.0, "track:75,loiter:40", wind(0.0)),
    );
    let s = &flown.summary;
    let mut c = Checks::default();
    let rate = num(s, &["track", "state_rate_hz"]);
    c.check(
        rate >= 30.0,
        format!(
            "state at {rate:.1} Hz (ArduPlane grants 40 Hz; denied intervals: {})",
            s["interval_denied"]
        ),
    );
    c.check(
        s["gimbal_flags_seen"]["60"].as_u64().unwrap_or(0) > 0,
        "the mount never reported a yaw lock (flags 60) under the ROI",
    );
    let n = num(s, &["pre", "yaw_locked_dir_err_deg_n"]);
    let p95 = s["pre"]["yaw_locked_dir_err_deg_p95"].as_f64().unwrap_or(f64::INFINITY);
    c.check(
        n >= 5.0 && p95 <= 2.0,
        format!("yaw-locked mount: camera direction off by {p95:.1} deg (95th percentile of {n} states; 2 allowed)"),
    );
    c.gimbal_follows(s);
    // The camera's direction in `state` against the truth while banked,
    // twice: its pan and tilt against the servos' true axis in the body
    // (what the bridge reads), and the whole direction with its attitude
    // (which adds the autopilot's own attitude estimate's error, about
    // 0.5 deg on this SITL, no bridge's to mend).
    for (key, what) in [
        ("mount_err_banked_deg", "pan and tilt against the servos"),
        ("dir_err_banked_deg", "camera direction"),
    ] {
        let nb = s["track"][format!("{key}_n")].as_f64().unwrap_or(0.0);
        let banked = s["track"][format!("{key}_p95")].as_f64().unwrap_or(f64::INFINITY);
        c.check(
            nb >= 100.0 && banked <= 2.0,
            format!("banked: {what} off by {banked:.1} deg (95th percentile of {nb} states; 2 allowed)"),
        );
    }
    let forced = num(s, &["track", "throttle_forced"]) + s["loiter"]["throttle_forced"].as_f64().unwrap_or(0.0);
    c.check(
        forced == 0.0,
        format!(
            "{forced} SET_ATTITUDE_TARGET forced the throttle (masks {})",
            s["track"]["attitude_masks"]
        ),
    );
    c.check(
        num(s, &["track", "attitude_setpoints"]) > 0.0,
        "no SET_ATTITUDE_TARGET reached ArduPlane",
    );
    goals(&mut c, s);
    c.loiter_on_target(s, 192, PLANE.r_d);
    // The loiter is asked when the last command's validity (the station's
    // 500 ms) lapses on the autopilot's clock, not the bridge's: at a
    // speed-up of 3 a wall-clock validity would last 1.5 autopilot seconds.
    let first = s["loiter"]["requests"][0]["after_s"].as_f64().unwrap_or(f64::INFINITY);
    c.check(
        first <= 1.0,
        format!("the loiter was asked {first:.2} autopilot seconds after the station died (1.0 allowed)"),
    );
    let reqs = &s["loiter"]["requests"];
    let asked_mode = reqs.as_array().is_some_and(|r| r.iter().any(|r| r["command"] == 176));
    c.check(
        !asked_mode,
        format!("the bridge asked for a mode change in the loiter: {reqs}"),
    );
    let modes = s["loiter"]["modes"].as_array().cloned().unwrap_or_default();
    c.check(
        modes.iter().all(|m| m[1].as_f64() == Some(GUIDED)),
        format!("ArduPlane left GUIDED in the loiter: {modes:?}"),
    );
    c.done(test, &flown);
}

/// A goal flight: 120 s of tracking, the goals checked and the figures
/// printed.
fn goal(test: &str, target: &'static str, speed: f64, wind_mps: f64) {
    let Some(sitl) = PLANE.ready(test) else {
        return;
    };
    let flown = fly(test, &sitl, &PLANE.flight(target, speed, "track:120", wind(wind_mps)));
    let mut c = Checks::default();
    goals(&mut c, &flown.summary);
    c.done(test, &flown);
}

#[test]
fn arduplane_sitl_goal_static_target_in_calm_air() {
    goal(
        "arduplane::arduplane_sitl_goal_static_target_in_calm_air",
        "static",
        0.0,
        0.0,
    );
}

#[test]
fn arduplane_sitl_goal_manoeuvring_target_in_calm_air() {
    goal(
        "arduplane::arduplane_sitl_goal_manoeuvring_target_in_calm_air",
        "manoeuvre",
        7.0,
        0.0,
    );
}

#[test]
fn arduplane_sitl_goal_static_target_in_6_mps_wind() {
    goal(
        "arduplane::arduplane_sitl_goal_static_target_in_6_mps_wind",
        "static",
        0.0,
        6.0,
    );
}

#[test]
fn arduplane_sitl_goal_7_mps_target_in_6_mps_wind() {
    goal(
        "arduplane::arduplane_sitl_goal_7_mps_target_in_6_mps_wind",
        "straight",
        7.0,
        6.0,
    );
}
