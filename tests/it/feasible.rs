//! The feasibility bound (`controller::feasible`) against the closed-loop
//! simulator, and `keepsight params --check` on the shipped files.
//!
//! What the simulator checks that the bound's own unit tests cannot: that
//! the paper's MPC, flying the simulator's aircraft with its sensor errors,
//! keeps a target inside `R_M` when the bound says an orbit can keep up
//! with it, and loses it on every lap when the bound says no orbit inside
//! the margin can.

use crate::util::root;
use keepsight::config::Params;
use keepsight::controller::Method;
use keepsight::controller::feasible::{self, fastest_target_mps, tightest_orbit_m};
use keepsight::sim::{self, Scenario};
use std::process::Command;

/// An airframe of the grid: airspeed (m/s), altitude (m), `u_max` (rad/s),
/// `a_max` (rad/s per step) and `R_M` (m); the margin `dR` stays the
/// default 12 m.
struct Airframe {
    name: &'static str,
    airspeed: f64,
    altitude: f64,
    u_max: f64,
    step: f64,
    range_limit: f64,
}

const AIRFRAMES: [Airframe; 2] = [
    // keepsight's own aircraft (config/default.toml).
    Airframe {
        name: "default",
        airspeed: 16.0,
        altitude: 50.0,
        u_max: 0.5,
        step: 0.05,
        range_limit: 100.0,
    },
    // A J3Cub with the settings a user would pick for it.
    Airframe {
        name: "j3cub",
        airspeed: 25.7,
        altitude: 80.0,
        u_max: 0.3,
        step: 0.01,
        range_limit: 160.0,
    },
];

/// The simulated time before the share outside `R_M` counts: the turn-in
/// from the paper's start, seconds.
const TURN_IN_S: f64 = 30.0;

/// The share of frames after the turn-in with the true range beyond `R_M`
/// for `proposed` (the paper's MPC, no escort) orbiting at `radius` a
/// target running straight at `speed`.
fn share_outside(a: &Airframe, speed: f64, radius: f64) -> f64 {
    let text = format!(
        "name = \"feasible-{name}\"\nduration_s = 150.0\n\
         [uav]\nposition_m = [-85.0, 0.0]\nyaw_rad = 1.5707963267948966\n\
         [target]\nposition_m = [0.0, 0.0]\nheading_rad = 0.0\n\
         [[target.segments]]\nduration_s = 150.0\nspeed_mps = {speed}\n\
         [params.uav]\nairspeed_mps = {v}\naltitude_m = {h}\nyaw_rate_max = {u}\nyaw_rate_step_max = {s}\n\
         [params.perception]\nrange_limit_m = {rm}\ndesired_radius_m = {radius}\n",
        name = a.name,
        v = a.airspeed,
        h = a.altitude,
        u = a.u_max,
        s = a.step,
        rm = a.range_limit,
    );
    let scenario = Scenario::from_toml(&text, "feasible grid", "feasible").unwrap_or_else(|e| panic!("{e}"));
    let run = sim::runner::run(&scenario, Method::Proposed, 1);
    let counted: Vec<_> = run.records.iter().filter(|r| r.t >= TURN_IN_S).collect();
    assert!(
        counted.len() > 1000,
        "{}: only {} frames after the turn-in",
        a.name,
        counted.len()
    );
    let outside = counted
        .iter()
        .filter(|r| {
            let d = [
                r.truth.target_xy[0] - r.truth.uav_xy[0],
                r.truth.target_xy[1] - r.truth.uav_xy[1],
            ];
            d[0].hypot(d[1]) > a.range_limit
        })
        .count();
    outside as f64 / counted.len() as f64
}

/// Over the grid of airframes, a target at 0.75 of what the widest usable
/// orbit (`R_M - dR`) holds is kept inside `R_M` (at most 2 % of frames
/// outside) by an orbit at the bound's tightest radius for it, and one at
/// 1.2 of it is not (more than 10 % outside, an excursion every lap) even
/// at `R_M - dR`. The tolerance band 0.75-1.2 is the MPC's: its orbit is not
/// a perfect circle about the target and sweeps 25-30 m past `R_d`
/// (measured: at 0.75 the range peaked at 101 m of 100 and 160 m of 160,
/// 0-1.5 % outside; at 1.2, 20-39 % outside).
#[test]
fn the_simulator_holds_what_the_bound_says_and_loses_what_it_does_not() {
    let margin = Params::default().perception.range_margin_m;
    for a in &AIRFRAMES {
        let usable = a.range_limit - margin;
        let v_star = fastest_target_mps(usable, a.airspeed, a.u_max);
        let slow = 0.75 * v_star;
        let radius = tightest_orbit_m(slow, a.airspeed, a.u_max);
        let held = share_outside(a, slow, radius);
        assert!(
            held <= 0.02,
            "{}: a {slow:.2} m/s target orbited at {radius:.1} m was outside R_M {:.1} % of the time",
            a.name,
            100.0 * held
        );
        let fast = 1.2 * v_star;
        let lost = share_outside(a, fast, usable);
        assert!(
            lost > 0.10,
            "{}: a {fast:.2} m/s target the bound says no orbit holds was outside R_M only {:.1} % of the time",
            a.name,
            100.0 * lost
        );
    }
}

/// `params --check` on the shipped files: the defaults pass; the J3Cub file
/// passes with its figures; a file with no orbit inside its range fails
/// with a non-zero exit naming the parameter.
#[test]
fn params_check_reports_the_orbits_and_refuses_what_cannot_work() {
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_keepsight"))
            .args(args)
            .current_dir(root())
            .output()
            .unwrap_or_else(|e| panic!("keepsight {args:?}: {e}"))
    };
    let out = run(&["params", "--check", "config/default.toml"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("R_M - dR") && text.contains("ok: no finding"), "{text}");

    let out = run(&["params", "--check", "config/jsbsim-j3cub.toml", "--json", "--wind", "5"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let f: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}"));
    let params = Params::from_file(&root().join("config/jsbsim-j3cub.toml")).unwrap_or_else(|e| panic!("{e}"));
    let want = feasible::check(&params, 5.0);
    let at_rd = f["orbits"][0]["still_air_mps"].as_f64().unwrap_or(f64::NAN);
    assert!((at_rd - want.orbits[0].still_air_mps).abs() < 1e-9, "{f}");
    assert!((f["wind_mps"].as_f64().unwrap_or(f64::NAN) - 5.0).abs() < 1e-12, "{f}");

    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let bad = dir.path().join("tight.toml");
    std::fs::write(
        &bad,
        "[perception]\nrange_limit_m = 40.0\nrange_margin_m = 12.0\ndesired_radius_m = 35.0\n[escort]\nstandoff_m = 30.0\n",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let out = run(&["params", "--check", bad.to_str().unwrap_or_default()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("perception.range_limit_m") && err.contains("cannot fly"),
        "{err}"
    );

    let out = run(&["params", "--check", "config/default.toml", "--wind", "nan"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("outside [0, 100)"));
}
