//! keepsight's integration tests: one binary, so the heavy dependencies are
//! linked once. Shared fixtures live in `util/`; the heavy tests (browser,
//! Python peers) skip with a message naming what is missing (`util::skip`).
//! The onboard bridge's tests need the `onboard` feature (`tests/run`
//! passes it); without it one test says so, and fails under
//! `KEEPSIGHT_TEST_REQUIRE_ALL`.

#[cfg(feature = "onboard")]
mod arduplane;
mod attacks;
mod attacks_http;
mod bench;
mod browser;
mod bus;
mod conformance;
mod controller;
mod dashboard;
mod estimator;
mod events;
mod faults;
mod feasible;
mod integrity;
mod jsbsim;
mod layering;
#[cfg(feature = "onboard")]
mod onboard;
mod onboard_gimbal;
#[cfg(feature = "onboard")]
mod onboard_rules;
#[cfg(feature = "onboard")]
mod px4;
mod reliability;
mod security;
mod sim;
mod station_record;
mod stations;
mod util;
mod vehicle;

/// Without the `onboard` feature the bridge's tests (onboard, onboard_rules,
/// the ArduPlane and PX4 SITL flights, the bridge's part of vehicle and
/// jsbsim) are not built: said aloud, and a failure where every test must
/// run.
#[cfg(not(feature = "onboard"))]
#[test]
fn the_onboard_bridges_tests_need_the_onboard_feature() {
    util::skip::skip(
        "the onboard bridge's test suite",
        Some("the `onboard` feature (cargo test --features nlopt,onboard)".to_owned()),
    );
}

/// Without the feature, `keepsight onboard` parses as in a full build and
/// exits 1 with an error that names the feature to build with.
#[cfg(not(feature = "onboard"))]
#[test]
fn keepsight_onboard_without_the_bridge_says_how_to_build_it() {
    let out = std::process::Command::new(util::process::exe())
        .args(["onboard", "--config", "config/onboard.toml", "--json"])
        .current_dir(util::root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--features onboard") && err.contains("config/onboard.toml"),
        "{err}"
    );
}
