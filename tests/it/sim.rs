//! The closed-loop simulator (issue 3): shipped scenarios load, bad ones name
//! the field, runs are deterministic, and the paper's claims.

use crate::util::root;
use keepsight::controller::Method;
use keepsight::sim::{self, Scenario, scenario};

#[test]
fn every_shipped_scenario_loads() {
    let names = scenario::shipped_names();
    for want in [
        "paper-4.1",
        "paper-4.2",
        "paper-4.3",
        "paper-5.4-circle",
        "paper-5.4-sharp-turn",
        "static",
        "fast-11",
    ] {
        assert!(names.iter().any(|n| n == want), "missing scenario {want}: {names:?}");
    }
    for name in &names {
        let s = Scenario::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.name(), name);
        assert!(s.duration_s() > 0.0);
        assert_eq!(s.spec().uav.position_m, [-85.0, 0.0], "{name}");
        assert_eq!(s.spec().target.position_m, [0.0, 0.0], "{name}");
    }
}

#[test]
fn bad_scenario_fixture_names_the_field() {
    let path = root().join("tests/data/bad-scenario.toml");
    let e = Scenario::load(path.to_str().unwrap()).unwrap_err();
    assert!(e.to_string().contains("target.segments[1].duration_s"), "{e}");
    let e = Scenario::load("no-such-scenario").unwrap_err();
    assert!(e.to_string().contains("no-such-scenario"), "{e}");
}

#[test]
fn runs_are_deterministic_per_seed() {
    let s = Scenario::load("paper-5.4-sharp-turn").unwrap();
    let a = sim::metrics::summarize(&sim::run(&s, Method::Lsm, 11));
    let b = sim::metrics::summarize(&sim::run(&s, Method::Lsm, 11));
    assert_eq!(a.max_range_m, b.max_range_m);
    assert_eq!(a.rmse_s2_px, b.rmse_s2_px);
    assert_eq!(a.excursion_list, b.excursion_list);
    let c = sim::metrics::summarize(&sim::run(&s, Method::Lsm, 12));
    assert_ne!(a.rmse_s2_measured_px, c.rmse_s2_measured_px);
}
