//! The scenario files' tests: parsing, validation and the shipped scenarios.

use super::*;

const MINIMAL: &str = "duration_s = 10.0\n[target]\n";

#[test]
fn minimal_file_takes_the_defaults() {
    let s = Scenario::from_toml(MINIMAL, "input", "mini").unwrap();
    assert_eq!(s.name(), "mini");
    assert_eq!(s.params(), &Params::default());
    assert_eq!(s.spec().target.motion_at(3.0), (0.0, 0.0));
}

#[test]
fn segments_ramp_and_hold() {
    let text = "duration_s = 10.0\n[target]\n[[target.segments]]\nduration_s = 10.0\nspeed_mps = 2.0\nspeed_end_mps = 4.0\nturn_rate_radps = 0.1\n";
    let s = Scenario::from_toml(text, "input", "x").unwrap();
    let (v, w) = s.spec().target.motion_at(5.0);
    assert!((v - 3.0).abs() < 1e-12 && (w - 0.1).abs() < 1e-12);
    assert_eq!(s.spec().target.motion_at(50.0), (4.0, 0.1));
}

#[test]
fn errors_name_the_field() {
    let e = Scenario::from_toml("duration_s = 10.0\n[target]\nspeeed = 3\n", "input", "x").unwrap_err();
    assert!(e.to_string().contains("speeed"), "{e}");
    let e = Scenario::from_toml(
        "duration_s = 10.0\n[target]\n[[target.segments]]\nduration_s = -1.0\nspeed_mps = 2.0\n",
        "input",
        "x",
    )
    .unwrap_err();
    assert!(e.to_string().contains("target.segments[0].duration_s"), "{e}");
    let e = Scenario::from_toml("duration_s = 10.0\n[params.mpc]\ndelta = 2.0\n[target]\n", "input", "x").unwrap_err();
    assert!(e.to_string().contains("params.mpc.delta"), "{e}");
    let e = Scenario::from_toml("duration_s = 10.0\n[camera]\nrate_hz = 0.0\n[target]\n", "input", "x").unwrap_err();
    assert!(e.to_string().contains("camera.rate_hz"), "{e}");
}

#[test]
fn wind_errors_name_the_field() {
    let bad = [
        ("[wind]\nspeed_mps = -1.0\n", "wind.speed_mps"),
        ("[wind]\nspeed_mps = 16.0\n", "wind.speed_mps"),
        (
            "[wind]\nspeed_mps = 4.0\nstrengthen_mps = -5.0\n",
            "wind.strengthen_mps",
        ),
        ("[wind]\nfrom_deg = 400.0\n", "wind.from_deg"),
        ("[wind]\nturbulence = \"gale\"\n", "turbulence"),
        ("[wind]\ngusts = 1\n", "gusts"),
        (
            "[wind]\nspeed_mps = 4.0\n[uav]\nwind_mps = [0.0, 4.0]\n",
            "uav.wind_mps",
        ),
        ("[sensors]\nwind_estimate_lag_s = -1.0\n", "sensors.wind_estimate_lag_s"),
    ];
    for (extra, field) in bad {
        let text = format!("duration_s = 10.0\n{extra}[target]\n");
        let e = Scenario::from_toml(&text, "input", "x").unwrap_err();
        assert!(e.to_string().contains(field), "{extra}: {e}");
    }
    let ok = "duration_s = 10.0\n[wind]\nspeed_mps = 6.0\nfrom_deg = 180.0\nveer_deg = 30.0\nstrengthen_mps = 2.0\nturbulence = \"moderate\"\n[target]\n";
    assert!(Scenario::from_toml(ok, "input", "x").is_ok());
}
