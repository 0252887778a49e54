//! keepsight on a real PX4 (issue 26): PX4 1.15's SITL with its SIH
//! airplane (`../shared/sitl/px4/`: commander and its offboard checks,
//! TECS, NPFG, the navigator, the gimbal manager with a virtual gimbal),
//! `keepsight serve` on `config/px4-sih.toml` and `keepsight onboard` on
//! `config/onboard-px4-sih.toml` (the binaries), and the camera stand-in
//! `tests/py/sitl_camera.py`, which takes off, leaves the aircraft orbiting
//! the target in AUTO.LOITER, projects the target through the SIH truth
//! (HIL_STATE_QUATERNION) and the gimbal's reported angles, and taps the
//! bridge's MAVLink link.
//!
//! What a double could not check: PX4's own rules for entering and leaving
//! OFFBOARD, whether its TECS holds height and airspeed under the bridge's
//! setpoints, its gimbal manager's frames and timeouts, and its orbit.
//!
//! `#[ignore]`d until the bridge flies PX4 (issue 26): run them with
//! `cargo test --features nlopt --test it px4:: -- --ignored --nocapture --test-threads=1`.

use crate::util::flight::{Checks, Flight, fly, num};
use crate::util::sitl::{Autopilot, CameraArgs, without_sitl};
use crate::util::skip;
use std::path::PathBuf;

/// R_d and R_M of config/px4-sih.toml, the tracking altitude, and PX4's
/// FW_AIRSPD_MIN / FW_AIRSPD_MAX defaults (the SIH airframe keeps them).
const R_D: f64 = 70.0;
const R_M: f64 = 100.0;
const ALTITUDE: f64 = 60.0;
const AIRSPEED_MIN: f64 = 10.0;
const AIRSPEED_MAX: f64 = 20.0;

fn ready(test: &str) -> Option<PathBuf> {
    let path = without_sitl(test, Autopilot::Px4)?;
    (!skip::without_python(test, &["pymavlink", "zenoh"])).then_some(path)
}

fn flight(target: &'static str, speed: f64, phases: &'static str) -> Flight {
    Flight {
        autopilot: Autopilot::Px4,
        params: Vec::new(),
        camera: CameraArgs {
            target,
            target_speed: speed,
            altitude: ALTITUDE,
            radius: R_D,
            range_limit: R_M,
            phases,
            target_north_m: 250.0,
        },
        station_params: "config/px4-sih.toml",
        onboard: "config/onboard-px4-sih.toml",
        kill_station_at: phases.contains("loiter").then_some("loiter"),
        restart_station_at: phases.contains("return").then_some("return"),
    }
}

fn offboard(mode: f64) -> bool {
    // custom_mode: main mode in bits 16-23 (OFFBOARD = 6).
    (mode as u64 >> 16) & 0xff == 6
}

/// The goals of issue 26 on the tracking phase: within R_M 98 % of the time
/// after the turn-in, the target in 99 % of the frames.
fn goals(c: &mut Checks, s: &serde_json::Value) {
    let outside = num(s, &["track", "share_outside_after"]);
    c.check(
        outside <= 0.02,
        format!(
            "outside R_M {:.1} % of the time after the turn-in (goal 2 %, max {} m)",
            100.0 * outside,
            s["track"]["max_range_after_m"]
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
}

/// One flight with a 5 m/s target: the bridge takes control from
/// AUTO.LOITER by itself (OFFBOARD within 10 s of the hand-over; the
/// stand-in never switches modes after its pre-flight); through the tracking run, banked, the
/// height stays within 10 m of the commanded one and the airspeed within
/// FW_AIRSPD_MIN..MAX; after the handshake the gimbal follows the station's
/// pan rates (correlation 0.8 or more) and, once the station is killed,
/// stops (pan within 5 degrees); the aircraft then orbits the target
/// estimate (DO_ORBIT centred within 25 m, the flown circle's centre within
/// 25 m and its radius within 20 % of R_d); when the station is back the
/// bridge is in OFFBOARD again within 2 s of its first command. Then the
/// goals, for this target.
#[test]
#[ignore = "issue 26: fails until the bridge flies a real PX4 (run with --ignored)"]
fn px4_sih_taken_over_from_loiter_held_in_height_and_speed_gimbal_driven_and_orbiting_on_loss() {
    let test = "px4::px4_sih_taken_over_from_loiter_held_in_height_and_speed_gimbal_driven_and_orbiting_on_loss";
    let Some(sitl) = ready(test) else {
        return;
    };
    let flown = fly(test, &sitl, &flight("straight", 5.0, "track:60,loiter:30,return:20"));
    let s = &flown.summary;
    let mut c = Checks::default();
    let modes = s["track"]["modes"].as_array().cloned().unwrap_or_default();
    let taken = modes
        .iter()
        .find(|m| m[1].as_f64().is_some_and(offboard))
        .and_then(|m| m[0].as_f64());
    c.check(
        taken.is_some_and(|t| t <= 10.0),
        format!("OFFBOARD entered at {taken:?} s after the hand-over (10 allowed); modes {modes:?}"),
    );
    let height = num(s, &["track", "max_height_error_m"]);
    c.check(
        height <= 10.0,
        format!("height {height:.1} m off the commanded {ALTITUDE} m (10 allowed)"),
    );
    let (vmin, vmax) = (num(s, &["track", "min_airspeed"]), num(s, &["track", "max_airspeed"]));
    c.check(
        (AIRSPEED_MIN..=AIRSPEED_MAX).contains(&vmin) && vmax <= AIRSPEED_MAX,
        format!("airspeed {vmin:.1}..{vmax:.1} m/s (FW_AIRSPD_MIN..MAX {AIRSPEED_MIN}..{AIRSPEED_MAX})"),
    );
    let roll = num(s, &["track", "max_abs_roll_deg"]);
    c.check(
        roll >= 10.0,
        format!("never banked more than {roll:.0} deg: no turns were flown"),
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
            "the gimbal's pan rate against the station's: correlation {corr:.2} over {samples} samples (0.8 needed)"
        ),
    );
    let l = &s["loiter"];
    let drift = l["pan_drift_deg"].as_f64().unwrap_or(f64::INFINITY);
    c.check(
        drift <= 5.0,
        format!("the gimbal kept slewing after the station died: pan moved {drift:.0} deg (5 allowed)"),
    );
    let reqs = l["requests"].as_array().cloned().unwrap_or_default();
    let orbit: Vec<f64> = reqs
        .iter()
        .filter(|r| r["command"] == 34)
        .filter_map(|r| r["centre_error_m"].as_f64())
        .collect();
    c.check(
        orbit.first().is_some_and(|e| *e <= 25.0),
        format!("DO_ORBIT centres {orbit:?} m from the target (25 allowed); requests {reqs:?}"),
    );
    let centre = l["flown_centre_error_m"].as_f64().unwrap_or(f64::INFINITY);
    let radius = l["flown_radius_m"].as_f64().unwrap_or(f64::INFINITY);
    c.check(
        centre <= 25.0,
        format!("orbit flown {centre:.1} m off the target (25 allowed)"),
    );
    c.check(
        (radius - R_D).abs() <= 0.2 * R_D,
        format!("orbit flown at {radius:.0} m for R_d {R_D} (20 % allowed)"),
    );
    let back = s["return"]["in_command_mode_after_cmd_s"].as_f64();
    c.check(
        back.is_some_and(|t| t <= 2.0),
        format!(
            "back in OFFBOARD {back:?} s after the station's first command (2 allowed); modes {}",
            s["return"]["modes"]
        ),
    );
    goals(&mut c, s);
    c.done(test, &flown);
}

/// A static target, 100 s of tracking: the goals, and the figures printed.
#[test]
#[ignore = "issue 26: fails until the bridge flies a real PX4 (run with --ignored)"]
fn px4_sih_goal_static_target() {
    let test = "px4::px4_sih_goal_static_target";
    let Some(sitl) = ready(test) else {
        return;
    };
    let flown = fly(test, &sitl, &flight("static", 0.0, "track:100"));
    let mut c = Checks::default();
    goals(&mut c, &flown.summary);
    c.done(test, &flown);
}
