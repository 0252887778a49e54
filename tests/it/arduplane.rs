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
//! Each flight is one SITL; they are `#[ignore]`d until the bridge flies
//! ArduPlane (issue 25): run them with
//! `cargo test --features nlopt --test it arduplane:: -- --ignored --nocapture --test-threads=1`.

use crate::util::flight::{Checks, Flight, fly, num};
use crate::util::sitl::{Autopilot, CameraArgs, without_sitl};
use crate::util::skip;
use std::path::PathBuf;

/// R_d and R_M of config/arduplane-sitl.toml; the tracking altitude; the
/// plane's AIRSPEED_MIN (../shared/sitl/plane.parm).
const R_D: f64 = 105.0;
const R_M: f64 = 160.0;
const ALTITUDE: f64 = 100.0;
const AIRSPEED_MIN: f64 = 10.0;
const GUIDED: f64 = 15.0;

fn ready(test: &str) -> Option<PathBuf> {
    let path = without_sitl(test, Autopilot::ArduPlane)?;
    (!skip::without_python(test, &["pymavlink", "zenoh"])).then_some(path)
}

fn flight(target: &'static str, speed: f64, wind: f64, phases: &'static str) -> Flight {
    let mut params = Vec::new();
    if wind > 0.0 {
        // From the west, so a target running east has the wind behind it.
        params.extend([("SIM_WIND_SPD", wind), ("SIM_WIND_DIR", 270.0)]);
    }
    Flight {
        autopilot: Autopilot::ArduPlane,
        params,
        camera: CameraArgs {
            target,
            target_speed: speed,
            altitude: ALTITUDE,
            radius: R_D,
            range_limit: R_M,
            phases,
            target_north_m: 350.0,
        },
        station_params: "config/arduplane-sitl.toml",
        onboard: "config/onboard-arduplane-sitl.toml",
        kill_station_at: phases.contains("loiter").then_some("loiter"),
        restart_station_at: None,
    }
}

/// The goals of issue 25 on the tracking phase: within R_M 98 % of the time
/// after the turn-in, the target in 99 % of the frames, the height within
/// 10 m of the commanded one, the airspeed never under AIRSPEED_MIN.
fn goals(c: &mut Checks, s: &serde_json::Value) {
    let t = &s["track"];
    let outside = num(s, &["track", "share_outside_after"]);
    c.check(
        outside <= 0.02,
        format!(
            "outside R_M {:.1} % of the time after the turn-in (goal 2 %, max {:.0} m)",
            100.0 * outside,
            t["max_range_after_m"]
        ),
    );
    let image = num(s, &["track", "share_in_image_after"]);
    c.check(
        image >= 0.99,
        format!(
            "target in the image in {:.1} % of the frames (goal 99 %)",
            100.0 * image
        ),
    );
    let height = num(s, &["track", "max_height_error_m"]);
    c.check(
        height <= 10.0,
        format!("height {height:.1} m off the commanded {ALTITUDE} m (goal 10)"),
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
///   mount follows the station's pan rates (correlation 0.8 or more);
/// - while banked more than 10 degrees, `state` gives the true camera
///   direction within 2 degrees (95 % of the samples);
/// - no SET_ATTITUDE_TARGET ever forces the throttle (THROTTLE_IGNORE set
///   in every mask on the wire);
/// - the goals, for this target;
/// - after the station dies: a DO_REPOSITION centred within 25 m of the
///   target, a loiter flown around it (centre within 25 m, radius within
///   20 % of R_d), still GUIDED, and the camera's pan no longer slewing.
#[test]
#[ignore = "issue 25: fails until the bridge flies a real ArduPlane (run with --ignored)"]
fn arduplane_sitl_reads_and_drives_its_mount_never_forces_throttle_and_loiters_on_the_target() {
    let test = "arduplane::arduplane_sitl_reads_and_drives_its_mount_never_forces_throttle_and_loiters_on_the_target";
    let Some(sitl) = ready(test) else {
        return;
    };
    let flown = fly(test, &sitl, &flight("straight", 7.0, 0.0, "track:75,loiter:40"));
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
    c.check(
        !s["track"]["handshake_s"].is_null(),
        "the gimbal manager never named the bridge its primary controller",
    );
    let corr = s["track"]["pan_rate_corr"].as_f64().unwrap_or(f64::NAN);
    let samples = s["track"]["rate_samples"].as_f64().unwrap_or(0.0);
    c.check(
        samples >= 100.0 && corr >= 0.8,
        format!(
            "the mount's pan rate against the station's: correlation {corr:.2} over {samples} samples (0.8 needed)"
        ),
    );
    let nb = s["track"]["dir_err_banked_deg_n"].as_f64().unwrap_or(0.0);
    let banked = s["track"]["dir_err_banked_deg_p95"].as_f64().unwrap_or(f64::INFINITY);
    c.check(
        nb >= 100.0 && banked <= 2.0,
        format!("banked: camera direction off by {banked:.1} deg (95th percentile of {nb} states; 2 allowed)"),
    );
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
    loiter(&mut c, s);
    c.done(test, &flown);
}

/// The loss-of-command loiter's checks.
fn loiter(c: &mut Checks, s: &serde_json::Value) {
    let l = &s["loiter"];
    let reqs = l["requests"].as_array().cloned().unwrap_or_default();
    let centred: Vec<f64> = reqs
        .iter()
        .filter(|r| r["command"] == 192)
        .filter_map(|r| r["centre_error_m"].as_f64())
        .collect();
    c.check(
        centred.first().is_some_and(|e| *e <= 25.0),
        format!("DO_REPOSITION centres {centred:?} m from the target (25 allowed); requests {reqs:?}"),
    );
    c.check(
        reqs.iter().all(|r| r["command"] != 176),
        format!("the bridge asked for a mode change in the loiter: {reqs:?}"),
    );
    let centre = l["flown_centre_error_m"].as_f64().unwrap_or(f64::INFINITY);
    let radius = l["flown_radius_m"].as_f64().unwrap_or(f64::INFINITY);
    c.check(
        centre <= 25.0,
        format!("loiter flown {centre:.1} m off the target (25 allowed)"),
    );
    c.check(
        (radius - R_D).abs() <= 0.2 * R_D,
        format!("loiter flown at {radius:.0} m for R_d {R_D} (20 % allowed)"),
    );
    let modes = l["modes"].as_array().cloned().unwrap_or_default();
    c.check(
        modes.iter().all(|m| m[1].as_f64() == Some(GUIDED)),
        format!("ArduPlane left GUIDED in the loiter: {modes:?}"),
    );
    let drift = l["pan_drift_deg"].as_f64().unwrap_or(f64::INFINITY);
    c.check(
        drift <= 5.0,
        format!("the camera kept slewing after the station died: pan moved {drift:.0} deg (5 allowed)"),
    );
}

/// A goal flight: 120 s of tracking, the goals checked and the figures
/// printed.
fn goal(test: &str, target: &'static str, speed: f64, wind: f64) {
    let Some(sitl) = ready(test) else {
        return;
    };
    let flown = fly(test, &sitl, &flight(target, speed, wind, "track:120"));
    let mut c = Checks::default();
    goals(&mut c, &flown.summary);
    c.done(test, &flown);
}

#[test]
#[ignore = "issue 25: fails until the bridge flies a real ArduPlane (run with --ignored)"]
fn arduplane_sitl_goal_static_target_in_calm_air() {
    goal(
        "arduplane::arduplane_sitl_goal_static_target_in_calm_air",
        "static",
        0.0,
        0.0,
    );
}

#[test]
#[ignore = "issue 25: fails until the bridge flies a real ArduPlane (run with --ignored)"]
fn arduplane_sitl_goal_manoeuvring_target_in_calm_air() {
    goal(
        "arduplane::arduplane_sitl_goal_manoeuvring_target_in_calm_air",
        "manoeuvre",
        7.0,
        0.0,
    );
}

#[test]
#[ignore = "issue 25: fails until the bridge flies a real ArduPlane (run with --ignored)"]
fn arduplane_sitl_goal_static_target_in_6_mps_wind() {
    goal(
        "arduplane::arduplane_sitl_goal_static_target_in_6_mps_wind",
        "static",
        0.0,
        6.0,
    );
}

#[test]
#[ignore = "issue 25: fails until the bridge flies a real ArduPlane (run with --ignored)"]
fn arduplane_sitl_goal_7_mps_target_in_6_mps_wind() {
    goal(
        "arduplane::arduplane_sitl_goal_7_mps_target_in_6_mps_wind",
        "straight",
        7.0,
        6.0,
    );
}
