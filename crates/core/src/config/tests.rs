//! The parameters' tests: defaults, bounds and the errors that name them.

use super::validate::first_non_finite;
use super::*;

#[test]
fn default_toml_equals_the_built_in_defaults() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/default.toml");
    assert_eq!(Params::from_file(&path).unwrap(), Params::default());
}

#[test]
fn defaults_are_valid() {
    Params::default().validate().unwrap();
}

#[test]
fn alpha_outside_eqs_17_18_is_rejected_by_name() {
    let mut p = Params::default();
    p.perception.desired_radius_m = 20.0; // below V_t / u_max = 32 m
    let e = p.validate().unwrap_err();
    assert!(e.to_string().contains("perception.desired_radius_m"), "{e}");
    p.perception.desired_radius_m = 120.0; // beyond R_M
    assert!(
        p.validate()
            .unwrap_err()
            .to_string()
            .contains("perception.desired_radius_m")
    );
}

#[test]
fn values_no_airframe_or_camera_has_are_refused_by_name() {
    // The config queryable's patches of issue 30, and their neighbours.
    for (toml, field) in [
        ("[uav]\nyaw_rate_max = 1e9\n", "uav.yaw_rate_max"),
        ("[uav]\nyaw_rate_max = 2.01\n", "uav.yaw_rate_max"),
        ("[perception]\nrange_limit_m = 1e308\n", "perception.range_limit_m"),
        ("[perception]\ndesired_radius_m = 1e6\n", "perception.desired_radius_m"),
        ("[gimbal]\npan_rate_max = 11.0\n", "gimbal.pan_rate_max"),
        ("[mpc]\nq_u = 1e300\n", "mpc.q_u"),
        ("[solver]\nmax_iterations = 100000000\n", "solver.max_iterations"),
        ("[wind]\ntime_s = 1e9\n", "wind.time_s"),
    ] {
        let e = Params::from_toml(toml, "input").unwrap_err().to_string();
        assert!(e.contains(field), "{toml}: {e}");
    }
    // The bounds themselves are admitted (R_d and R_M kept in Eqs. 17-18).
    let edge = "[uav]\nyaw_rate_max = 2.0\n[gimbal]\npan_rate_max = 10.0\ntilt_rate_max = 10.0\n";
    Params::from_toml(edge, "input").unwrap();
}

#[test]
fn the_escort_is_in_the_airframes_units_and_its_defaults_are_the_metres_they_replace() {
    // Exactly the 60 m, 6 m/s and 10 m the defaults had in metres, so
    // every default flight is unchanged to the bit.
    let p = Params::default();
    let g = p.escort_geometry();
    assert_eq!(
        (g.standoff_m, g.correction_max_mps, g.weave_half_width_m),
        (60.0, 6.0, 10.0)
    );
    // Another airframe's file needs only its own numbers ...
    let cub = Params::from_toml(
        "[uav]\nairspeed_mps = 25.7\nyaw_rate_max = 0.3\naltitude_m = 80.0\n\
         [perception]\nrange_limit_m = 160.0\ndesired_radius_m = 115.0\n",
        "input",
    )
    .unwrap();
    let g = cub.escort_geometry();
    assert!((g.standoff_m - 96.0).abs() < 1e-9, "{g:?}");
    assert!((g.correction_max_mps - 9.6375).abs() < 1e-9, "{g:?}");
    assert!((g.weave_half_width_m - 0.3125 * 25.7 / 0.3).abs() < 1e-9, "{g:?}");
    // ... a metre setting (as older files and recordings carry) wins,
    // and one beyond R_M is refused by its name.
    let fixed = Params::from_toml("[escort]\nstandoff_m = 60.0\n", "input").unwrap();
    assert_eq!(fixed.escort_geometry().standoff_m, 60.0);
    let e = Params::from_toml("[escort]\nstandoff_m = 150.0\n", "input").unwrap_err();
    assert!(e.to_string().contains("escort.standoff_m"), "{e}");
    let e = Params::from_toml("[escort]\nstandoff_share = 1.5\n", "input").unwrap_err();
    assert!(e.to_string().contains("escort.standoff_share"), "{e}");
}

#[test]
fn a_nan_in_any_field_is_refused_by_name() {
    // guard.range_share = nan once slipped past its relational check
    // (every comparison with NaN is false).
    let e = Params::from_toml("[guard]\nrange_share = nan\n", "input").unwrap_err();
    assert!(e.to_string().contains("guard.range_share"), "{e}");
    // The net under the bounds names the path of any non-finite number.
    let mut p = Params::default();
    p.mpc.q_s[1] = f64::INFINITY;
    assert_eq!(
        first_non_finite(&serde_json::to_value(&p).unwrap(), &mut String::new()).as_deref(),
        Some("mpc.q_s[1]")
    );
    assert!(p.validate_all_finite().unwrap_err().to_string().contains("mpc.q_s[1]"));
    Params::default().validate_all_finite().unwrap();
}

#[test]
fn unknown_keys_and_bad_values_name_the_field() {
    let e = Params::from_toml("[mpc]\nhorizn = 3\n", "input").unwrap_err();
    assert!(e.to_string().contains("horizn"), "{e}");
    let e = Params::from_toml("[mpc]\ndelta = 1.5\n", "input").unwrap_err();
    assert!(e.to_string().contains("mpc.delta"), "{e}");
    let e = Params::from_toml("[uav]\naltitude_m = -3.0\n", "input").unwrap_err();
    assert!(e.to_string().contains("uav.altitude_m"), "{e}");
}
