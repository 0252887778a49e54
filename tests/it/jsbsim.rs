//! keepsight against a flight-dynamics model it did not write: JSBSim
//! (PyPI `jsbsim`, tests/requirements.txt) flying its J3Cub with an inner
//! loop of its own (`tests/py/jsbsim_flight.py`). The vehicle
//! (`tests/py/jsbsim_vehicle.py`) speaks only the documented Zenoh contract
//! to a real `keepsight serve` process running `proposed+est` on
//! `config/jsbsim-j3cub.toml`; the MAVLink test puts the same aircraft
//! behind `keepsight onboard` (`fake_autopilot.py --fdm jsbsim`).
//!
//! What a double could not check: roll dynamics, airspeed and altitude
//! that change in turns, sideslip, and JSBSim's own atmosphere, steady wind
//! and MIL-F-8785C turbulence, none of which keepsight's prediction model
//! or its simulator share. The vehicle runs its own simulated clock in
//! lockstep with the station (it waits, bounded, for each frame's answer),
//! so a 500 s scenario takes about 15 s. Loopback only, free ports,
//! multicast scouting off, a unique prefix per test, every wait bounded.

use crate::util::net::unique_prefix;
#[cfg(feature = "onboard")]
use crate::util::process::Children;
use crate::util::process::{Kid, spawn_station_process, wait_output};
use crate::util::skip;
use keepsight::session::free_loopback_endpoint;
use std::process::{Command, Stdio};
use std::time::Duration;

/// The steady wind of the turbulent runs, ENU m/s (5 m/s from 233 deg),
/// and JSBSim's MIL-F-8785C wind at 20 ft for moderate turbulence (30 kt).
const WIND: [&str; 2] = ["4", "3"];
const MODERATE_W20: &str = "15.4";

/// The vehicle's arguments for the steady wind, moderate turbulence and
/// the air data in `state`, then `extra`.
fn turbulent<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "--wind",
        WIND[0],
        WIND[1],
        "--turbulence-w20",
        MODERATE_W20,
        "--air-data",
    ];
    args.extend_from_slice(extra);
    args
}

/// Fly `scenario` (a file in config/scenarios/) with the JSBSim vehicle
/// against `keepsight serve` (`proposed+est`, the J3Cub's params); the
/// vehicle's JSON summary.
fn fly(tag: &str, scenario: &str, extra: &[&str]) -> serde_json::Value {
    let root = crate::util::root();
    let prefix = unique_prefix(tag);
    let endpoint = free_loopback_endpoint().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let params = root.join("config/jsbsim-j3cub.toml");
    let toml = format!(
        "name = \"ground\"\nprefix = \"{prefix}\"\nmethod = \"proposed+est\"\nparams_file = {:?}\n\
         [zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n",
        params.display().to_string()
    );
    let _station = spawn_station_process(dir.path(), "station", &toml, None);
    let vehicle = Command::new("python3")
        .arg(root.join("tests/py/jsbsim_vehicle.py"))
        .args(["--endpoint", &endpoint, "--prefix", &prefix, "--id", "cub1"])
        .arg("--scenario")
        .arg(root.join(format!("config/scenarios/{scenario}.toml")))
        .arg("--params")
        .arg(&params)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("python3 with jsbsim and eclipse-zenoh (tests/requirements.txt)");
    // Killed when dropped, should the test fail first.
    let mut vehicle = Kid(Some(vehicle));
    let out = wait_output(vehicle.0.as_mut().unwrap(), Duration::from_secs(300));
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
    eprintln!("{tag} {scenario}: {v}");
    v
}

fn f(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("no {key} in {v}"))
}

/// The contract held for the whole run: a station was found, every frame
/// answered, every command valid and within the limits (Eqs. 12-13 and the
/// gimbal's), never a failsafe loiter, and the target in the image.
#[track_caller]
fn commanded_within_limits(v: &serde_json::Value, min_in_image: f64) {
    assert_eq!(v["stations"].as_array().map(Vec::len), Some(1), "{v}");
    let frames = f(v, "frames");
    assert!(f(v, "commands") >= 0.99 * frames, "{v}");
    assert!(f(v, "unanswered") <= 0.01 * frames, "{v}");
    assert_eq!(v["bad_commands"], 0, "{v}");
    assert_eq!(v["schema_errors"], 0, "{v}");
    assert_eq!(v["refused"], serde_json::json!({}), "{v}");
    assert_eq!(v["limit_violations"], 0, "{v}");
    // The J3Cub params: u_max 0.36 rad/s, a_max 0.015 per step, 1.5 rad/s gimbal.
    assert!(f(v, "max_abs_yaw_rate") <= 0.36 + 1e-9, "{v}");
    assert!(f(v, "max_yaw_rate_step") <= 0.015 + 1e-9, "{v}");
    assert!(
        f(v, "max_abs_pan_rate") <= 1.5 + 1e-9 && f(v, "max_abs_tilt_rate") <= 1.5 + 1e-9,
        "{v}"
    );
    assert_eq!(v["failsafe_entries"], 0, "{v}");
    assert_eq!(f(v, "failsafe_s"), 0.0, "{v}");
    assert!(f(v, "share_in_image_after") >= min_in_image, "{v}");
}

/// Paper-4.1's motion (straight east at 7 m/s) in calm air: the range
/// stays within R_M for at least 98 % of the time after the 30 s turn-in.
#[test]
fn the_jsbsim_cub_keeps_a_7_mps_target_in_range_in_calm_air() {
    if skip::without_python(
        "jsbsim::the_jsbsim_cub_keeps_a_7_mps_target_in_range_in_calm_air",
        &["jsbsim", "numpy", "zenoh", "jsonschema"],
    ) {
        return;
    }
    let v = fly("jsb41", "paper-4.1", &[]);
    commanded_within_limits(&v, 0.99);
    assert!(f(&v, "share_outside_after") <= 0.02, "{v}");
    // The inner loop held its height and speed within a few units.
    assert!(
        f(&v, "max_altitude_error_m") < 10.0 && f(&v, "max_airspeed_error_mps") < 3.0,
        "{v}"
    );
}

/// Paper-4.3's four phases (straight, turning, speeding up to 9 m/s, both)
/// over 500 s in calm air.
#[test]
fn the_jsbsim_cub_keeps_a_manoeuvring_target_in_range_in_calm_air() {
    if skip::without_python(
        "jsbsim::the_jsbsim_cub_keeps_a_manoeuvring_target_in_range_in_calm_air",
        &["jsbsim", "numpy", "zenoh", "jsonschema"],
    ) {
        return;
    }
    let v = fly("jsb43", "paper-4.3", &[]);
    commanded_within_limits(&v, 0.99);
    assert!(f(&v, "share_outside_after") <= 0.02, "{v}");
}

/// Paper-4.1's motion in a steady 5 m/s wind and JSBSim's moderate
/// turbulence, the autopilot's wind and the ground velocity in `state`.
/// The goal (98 % in range after the turn-in) is met in some runs and
/// missed narrowly in others: 0.0-2.8 % outside over seven runs of seeds 1
/// and 2 (docs/REPRODUCTION.md, "Sim against FDM"; the closed loop is not
/// bit-reproducible, as the station's solver runs against a wall-clock
/// deadline). The test holds what is achieved: at most 5 %.
#[test]
fn the_jsbsim_cub_keeps_a_7_mps_target_mostly_in_range_in_wind_and_moderate_turbulence() {
    if skip::without_python(
        "jsbsim::the_jsbsim_cub_keeps_a_7_mps_target_mostly_in_range_in_wind_and_moderate_turbulence",
        &["jsbsim", "numpy", "zenoh", "jsonschema"],
    ) {
        return;
    }
    let v = fly("jsb41t", "paper-4.1", &turbulent(&["--seed", "2"]));
    commanded_within_limits(&v, 0.99);
    assert!(f(&v, "share_outside_after") <= 0.05, "{v}");
    assert!(f(&v, "max_range_m") <= 1.25 * 160.0, "{v}");
}

/// Paper-4.3's motion in the same wind and turbulence. The goal (98 % in
/// range) is missed: 1.5-4.3 % outside over seven runs of seeds 1 and 2;
/// keepsight's own simulator with the same wind, turbulence and params
/// does worse (4.7-6.6 %). The test holds what is achieved, with a margin:
/// at most 8 % outside, the target in the image in 98 % of frames.
#[test]
fn the_jsbsim_cub_keeps_a_manoeuvring_target_mostly_in_range_in_wind_and_moderate_turbulence() {
    if skip::without_python(
        "jsbsim::the_jsbsim_cub_keeps_a_manoeuvring_target_mostly_in_range_in_wind_and_moderate_turbulence",
        &["jsbsim", "numpy", "zenoh", "jsonschema"],
    ) {
        return;
    }
    let v = fly("jsb43t", "paper-4.3", &turbulent(&[]));
    commanded_within_limits(&v, 0.98);
    assert!(f(&v, "share_outside_after") <= 0.08, "{v}");
    assert!(f(&v, "max_range_m") <= 1.5 * 160.0, "{v}");
}

/// The same J3Cub behind the MAVLink autopilot: `fake_autopilot.py --fdm
/// jsbsim` (pymavlink, PX4's rules with `--strict`) flies JSBSim from the
/// path setpoints of a real `keepsight onboard` (the bank of PX4 1.15's
/// curvature, rule O2), which a real `keepsight
/// serve` commands (`proposed+est`, the J3Cub's params). A 7 m/s target
/// (paper-4.1's motion) for 75 s of real time: the autopilot's clock is the
/// wall clock here, so this is the one JSBSim test that does not run faster.
#[cfg(feature = "onboard")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_jsbsim_cub_behind_the_mavlink_bridge_keeps_a_7_mps_target_in_range() {
    if skip::without_python(
        "jsbsim::the_jsbsim_cub_behind_the_mavlink_bridge_keeps_a_7_mps_target_in_range",
        &["jsbsim", "numpy", "pymavlink"],
    ) {
        return;
    }
    use crate::onboard::{bridge_config, json_output, report, spawn_bridge, spawn_fake};
    let root = crate::util::root();
    let prefix = unique_prefix("jsbonb");
    let endpoint = free_loopback_endpoint().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let params = root.join("config/jsbsim-j3cub.toml");
    // Commands valid 1 s (the bridge's cap), not 500 ms: this loop runs in
    // real time, and a station stalled for half a second on a loaded
    // machine would otherwise trip the bridge's loiter, which (PX4 orbit)
    // leaves OFFBOARD for good.
    let toml = format!(
        "name = \"ground\"\nprefix = \"{prefix}\"\nmethod = \"proposed+est\"\nparams_file = {:?}\n\
         valid_ms = 1000\n[zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n",
        params.display().to_string()
    );
    let _station = spawn_station_process(dir.path(), "station", &toml, None);
    // The bridge's limits and loiter for the Cub: 49 deg of bank (the inner
    // loop's), u_max and R_d of config/jsbsim-j3cub.toml.
    let extra = "[limits]\nroll_max_rad = 0.85\nyaw_rate_max = 0.36\n[loiter]\nradius_m = 105.0\n";
    let b = bridge_config(dir.path(), "cub1", &prefix, &endpoint, extra);
    let seconds = 75.0;
    let mut kids = Children(vec![spawn_bridge(&b, seconds + 6.0)]);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let args = [
        "--strict",
        "--fdm",
        "jsbsim",
        "--airspeed",
        "25.7",
        "--altitude",
        "80",
        "--target-velocity",
        "7",
        "0",
        "--range-limit",
        "160",
        "--settle-s",
        "30",
    ];
    kids.0.push(spawn_fake(&b, seconds, &args));
    let fake = json_output(&mut kids.0[1], Duration::from_secs_f64(seconds + 30.0)).await;
    let bridge = report(json_output(&mut kids.0[0], Duration::from_secs(20)).await);
    eprintln!("fake autopilot (JSBSim): {fake}\nbridge: {bridge:?}");
    assert_eq!(fake["fdm"], "jsbsim");
    // The loop closed through MAVLink: frames answered, setpoints applied.
    assert!(bridge.frames >= 1000, "{bridge:?}");
    assert!(bridge.commands as f64 >= 0.9 * bridge.frames as f64, "{bridge:?}");
    assert_eq!(bridge.rejected_cmds, 0);
    assert!(crate::onboard::steering(&fake) >= 1000, "{fake}");
    assert_eq!(fake["gimbal_ignored"], 0, "{fake}");
    // No loiter (no lost commands), every roll setpoint within the bridge's limit.
    assert_eq!(fake["loiter_requests"].as_array().unwrap().len(), 0, "{fake}");
    assert!(fake["max_abs_roll_sp"].as_f64().unwrap() <= 0.85 + 1e-6, "{fake}");
    // In range and in the image after the turn-in.
    assert!(f(&fake, "share_outside_after") <= 0.02, "{fake}");
    assert!(f(&fake, "share_in_image_after") >= 0.99, "{fake}");
}
