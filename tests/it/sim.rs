//! The closed-loop simulator: shipped scenarios load, bad ones name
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
        "fast-mixed",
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

#[test]
fn sim_command_writes_series_summary_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let args = keepsight::cli::sim::SimArgs {
        scenario: "static".to_owned(),
        method: Method::Lsm,
        seed: 3,
        out: Some(dir.path().to_path_buf()),
        json: true,
        switching: None,
        solver: None,
        no_figures: false,
    };
    let _report = keepsight::cli::sim::sim(&args).unwrap();
    let csv = std::fs::read_to_string(dir.path().join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap(), keepsight::sim::report::CSV_HEADER);
    let rows: Vec<&str> = lines.collect();
    // 120 s at 16 Hz.
    assert!((1915..=1921).contains(&rows.len()), "{} rows", rows.len());
    let cols = keepsight::sim::report::CSV_HEADER.split(',').count();
    assert!(rows.iter().all(|r| r.split(',').count() == cols));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
    for key in [
        "scenario",
        "method",
        "duration_s",
        "rmse_s2_px",
        "max_range_m",
        "range_limit_m",
        "frac_outside",
        "excursions",
        "longest_excursion_s",
        "mean_excursion_s",
        "frac_target_in_image",
        "solve_us_p50",
        "solve_us_p99",
        "solve_us_max",
    ] {
        assert!(summary.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(summary["scenario"], "static");
    assert_eq!(summary["method"], "lsm");
    for fig in ["trajectory", "range", "yaw_rate", "pixels", "gimbal", "mode"] {
        let len = std::fs::metadata(dir.path().join(format!("{fig}.png"))).unwrap().len();
        assert!(len > 5_000, "{fig}.png is {len} bytes");
    }
}

#[test]
fn static_target_settles_near_the_desired_radius() {
    let s = Scenario::load("static").unwrap();
    let run = sim::run(&s, Method::Lsm, 1);
    let rd = s.params().perception.desired_radius_m;
    let late: Vec<f64> = run
        .records
        .iter()
        .filter(|r| r.t > 80.0)
        .map(|r| r.truth.range_m)
        .collect();
    let mean = late.iter().sum::<f64>() / late.len() as f64;
    // Sensor and calibration errors bias the circle a little: within 15%.
    assert!((mean - rd).abs() < 0.15 * rd, "mean range {mean} vs R_d {rd}");
    let summary = sim::metrics::summarize(&run);
    assert!(summary.frac_target_in_image > 0.99, "{summary:?}");
}

/// Run a claim at the defaults and seed 1, print its figures, assert it.
#[track_caller]
fn assert_claim(claim: keepsight::sim::claims::Claim) {
    let o = keepsight::sim::claims::evaluate(claim, &keepsight::sim::claims::Variant::default(), 1).unwrap();
    eprintln!("{}: {}", claim.label(), o.detail);
    assert_eq!(o.summaries.len(), claim.methods().len());
    assert!(o.holds, "{}: {}", claim.label(), o.detail);
}

/// Issue 3, 4.1: proposed max R <= R_M while LSM's > R_M; RMSE(s2) lower.
#[test]
fn claim_4_1_proposed_stays_in_range_where_lsm_does_not() {
    assert_claim(keepsight::sim::claims::Claim::S41);
}

/// Issue 3, 4.2: the proposed longest excursion is shorter than P_1,soft's.
#[test]
fn claim_4_2_switching_returns_sooner_than_p1soft() {
    assert_claim(keepsight::sim::claims::Claim::S42);
}

/// Issue 3, 4.3: proposed max R below LSM's and at most 105 m; PBVS's max R
/// is reported beside it (printed).
#[test]
fn claim_4_3_complex_motion_max_range() {
    assert_claim(keepsight::sim::claims::Claim::S43);
}

/// Issue 3, 5.4: the circle never exceeds R_M.
#[test]
fn claim_5_4_circle_stays_in_range() {
    assert_claim(keepsight::sim::claims::Claim::S54Circle);
}

/// Issue 3, 5.4: after the sharp turn the target is back inside within 6 s.
#[test]
fn claim_5_4_sharp_turn_recovers_within_6_s() {
    assert_claim(keepsight::sim::claims::Claim::S54Sharp);
}

/// The excursion metric and the claim checks can fail: a target far faster
/// than the UAV can follow leaves the range for good.
#[test]
fn claims_fail_when_the_target_outruns_the_uav() {
    let v = keepsight::sim::claims::Variant {
        speed_factor: Some(2.5),
        ..Default::default()
    };
    let o = keepsight::sim::claims::evaluate(keepsight::sim::claims::Claim::S54Circle, &v, 1).unwrap();
    assert!(!o.holds, "{}", o.detail);
    assert!(o.summaries[0].max_range_m > 100.0);
}

/// `compare` runs methods in parallel threads: the same results as one at a
/// time, and the paper's pairing of methods per experiment.
#[test]
fn parallel_runs_equal_sequential_ones() {
    use keepsight::sim::batch::{paper_methods, run_many};
    assert_eq!(paper_methods("paper-4.1"), vec![Method::Proposed, Method::Lsm]);
    assert_eq!(paper_methods("paper-4.2"), vec![Method::Proposed, Method::P1soft]);
    assert_eq!(
        paper_methods("paper-4.3"),
        vec![Method::Proposed, Method::Lsm, Method::Pbvs]
    );
    assert_eq!(paper_methods("paper-5.4-circle"), vec![Method::Proposed]);
    let mut spec = Scenario::load("static").unwrap().spec().clone();
    spec.duration_s = 30.0;
    let s = Scenario::from_spec(spec).unwrap();
    let methods = vec![Method::Proposed, Method::Pbvs];
    let seen = std::sync::atomic::AtomicU64::new(0);
    let runs = run_many(&[(s.clone(), methods.clone())], 4, &|dt| {
        seen.fetch_add((dt * 1000.0) as u64, std::sync::atomic::Ordering::Relaxed);
    });
    assert_eq!(runs.len(), 2);
    for ((_, par), m) in runs.iter().zip(&methods) {
        let seq = sim::run(&s, *m, 4);
        assert_eq!(par.method, *m);
        assert_eq!(par.records.len(), seq.records.len());
        let (a, b) = (par.records.last().unwrap(), seq.records.last().unwrap());
        assert_eq!(a.truth, b.truth);
        assert_eq!(a.step.map(|x| x.command), b.step.map(|x| x.command));
    }
    // Progress covered both runs' simulated time (ms, within rounding).
    let ms = seen.load(std::sync::atomic::Ordering::Relaxed);
    assert!((59_000..=60_100).contains(&ms), "{ms} ms of progress");
}

/// Never a runaway: on a reduced sweep (paper-4.1 for 120 s and paper-4.3
/// for 250 s, where the target never outruns the UAV's 8 m/s upwind ground
/// speed; 8 m/s of wind from four bearings; moderate Dryden turbulence;
/// seed 1) every method stays within `1.5 R_M + 2 V_t / u_max + |w| pi /
/// u_max` = 264 m: the guard takes over at 1.5 R_M, and its half-turn back
/// (6.3 s at u_max) adds at most the turn's diameter and the wind's drift
/// over it. Without the guard, proposed+est ran to 5.3 km on paper-4.3 in
/// this wind.
#[test]
fn no_method_runs_away_on_a_reduced_wind_sweep() {
    use keepsight::sim::sweep;
    use keepsight::sim::wind::Turbulence;
    let scenarios: Vec<Scenario> = ["paper-4.1", "paper-4.3"]
        .iter()
        .map(|n| Scenario::load(n).unwrap())
        .collect();
    let mut cells = Vec::new();
    for (s, cap) in scenarios.iter().zip([120.0, 250.0]) {
        cells.extend(
            sweep::cells(
                std::slice::from_ref(s),
                &[8.0],
                4,
                &[Turbulence::Moderate],
                &[1],
                &Method::ALL,
                Some(cap),
            )
            .unwrap(),
        );
    }
    assert_eq!(cells.len(), 2 * 4 * Method::ALL.len());
    let rows = sweep::run_cells(&cells, 2, &|_, _| {});
    assert_eq!(rows.len(), cells.len());
    let p = keepsight::config::Params::default();
    let bound = 1.5 * p.perception.range_limit_m
        + 2.0 * p.uav.airspeed_mps / p.uav.yaw_rate_max
        + 8.0 * std::f64::consts::PI / p.uav.yaw_rate_max;
    for r in &rows {
        let s = &r.summary;
        assert!(
            s.max_range_m < bound,
            "{} {} wind from {}: max R {:.1} m, bound {bound:.1} m",
            s.scenario,
            s.method,
            r.wind_from_deg,
            s.max_range_m
        );
    }
}

/// `keepsight compare --wind-sweep` from the command line, as a user runs
/// it: `--scenario` takes several scenarios, comma-separated; every cell of
/// every scenario gives one row (in `--json`, `rows.json` and the streamed
/// `rows.jsonl`), labelled with its wind and air data, and the heat maps
/// are written as PNG files.
#[test]
fn the_wind_sweep_command_runs_several_scenarios() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args([
            "compare",
            "--wind-sweep",
            "--scenario",
            "paper-4.1,paper-5.4-circle",
            "--methods",
            "proposed+est,pbvs+wind",
            "--wind-speeds",
            "4",
            "--wind-directions",
            "2",
            "--sweep-seeds",
            "1",
            "--max-duration",
            "15",
            "--air-data",
            "ground",
            "--threads",
            "2",
            "--json",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    // 2 scenarios x 2 bearings x (calm, moderate) x 2 methods.
    assert_eq!(rows.len(), 16);
    for scenario in ["paper-4.1", "paper-5.4-circle"] {
        let mine: Vec<_> = rows.iter().filter(|r| r["scenario"] == scenario).collect();
        assert_eq!(mine.len(), 8, "{scenario}");
        let mut bearings: Vec<f64> = mine.iter().map(|r| r["wind_from_deg"].as_f64().unwrap()).collect();
        bearings.sort_by(f64::total_cmp);
        bearings.dedup();
        assert_eq!(bearings, [0.0, 180.0]);
        assert!(
            mine.iter()
                .all(|r| r["wind_speed_mps"] == 4.0 && r["air_data"] == "ground")
        );
    }
    let on_disk: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(dir.path().join("rows.json")).unwrap()).unwrap();
    assert_eq!(on_disk.len(), 16);
    let streamed = std::fs::read_to_string(dir.path().join("rows.jsonl")).unwrap();
    assert_eq!(streamed.lines().count(), 16);
    for t in ["none", "moderate"] {
        let png = std::fs::read(dir.path().join(format!("heatmap-{t}.png"))).unwrap();
        assert!(png.starts_with(b"\x89PNG"), "heatmap-{t}.png");
    }
}
