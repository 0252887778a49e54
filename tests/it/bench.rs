//! `keepsight bench solver`: the real binary on a handful of sampled
//! problems. Checks the JSON object's shape and that both solvers' applied
//! answers satisfy Eqs. 12-13; no timing is asserted.

use std::process::Command;

fn bench_json(extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "bench",
        "solver",
        "--json",
        "--solves",
        "12",
        "--horizon",
        "10",
        "--sim-seconds",
        "6",
        "--scenarios",
        "paper-4.1,paper-5.4-sharp-turn",
    ];
    args.extend_from_slice(extra);
    let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(&args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run keepsight");
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).expect("utf-8");
    let line = text.lines().last().expect("one line of JSON");
    serde_json::from_str(line).expect("valid JSON")
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("`{key}` is not a number in {v}"))
}

#[test]
fn bench_solver_reports_both_solvers_and_admissible_commands() {
    let v = bench_json(&[]);
    assert_eq!(v["horizon"].as_u64(), Some(10), "{v}");
    assert_eq!(v["solves"].as_u64(), Some(12), "{v}");
    for key in ["ours_us_p50", "ours_us_p99", "ours_us_max"] {
        let x = num(&v, key);
        assert!(x.is_finite() && x > 0.0, "{key} = {x}");
    }
    assert!(num(&v, "ours_us_p50") <= num(&v, "ours_us_p99"));
    assert!(num(&v, "ours_us_p99") <= num(&v, "ours_us_max"));
    let conv = num(&v, "ours_converged_frac");
    assert!((0.0..=1.0).contains(&conv), "converged fraction {conv}");
    // Every applied command of both solvers inside Eqs. 12-13 (to rounding
    // of the differences, 1e-12 rad/s).
    assert_eq!(v["constraints_ok"].as_bool(), Some(true), "{v}");
    let ours_viol = num(&v["ours"], "max_applied_violation");
    assert!(ours_viol <= 1e-12, "ours violates Eqs. 12-13 by {ours_viol}");
    assert_eq!(v["alternatives"].as_array().map(Vec::len), Some(2), "{v}");
    if cfg!(feature = "nlopt") {
        for key in ["nlopt_us_p50", "nlopt_us_p99", "speedup_p50", "cost_ratio_median"] {
            let x = num(&v, key);
            assert!(x.is_finite() && x > 0.0, "{key} = {x}");
        }
        let nl = &v["nlopt"];
        let raw = num(nl, "max_violation");
        assert!(raw <= 1e-6, "NLopt's own answer violates Eqs. 12-13 by {raw}");
        assert!(num(nl, "max_applied_violation") <= 1e-12, "{nl}");
        // Same problems, same smoothed cost: the exact costs agree closely
        // at the median (a loose band, not a result).
        let ratio = num(&v, "cost_ratio_median");
        assert!((0.5..=2.0).contains(&ratio), "cost ratio {ratio}");
    } else {
        assert!(v["nlopt_us_p50"].is_null(), "{v}");
        assert!(v["note"].as_str().is_some_and(|n| n.contains("nlopt")), "{v}");
    }
}

#[test]
fn a_tight_deadline_still_yields_admissible_commands() {
    let v = bench_json(&["--deadline-us", "300"]);
    assert_eq!(v["deadline_us"].as_u64(), Some(300), "{v}");
    assert_eq!(v["constraints_ok"].as_bool(), Some(true), "{v}");
    let overrun = num(&v, "deadline_overrun");
    assert!(overrun.is_finite() && overrun > 0.0, "overrun {overrun}");
}

#[test]
fn bench_solver_refuses_a_zero_horizon() {
    let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["bench", "solver", "--horizon", "0", "--json"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run keepsight");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--horizon"));
}
