//! The benchmarks, run as the real binary. `keepsight bench solver` on a
//! handful of sampled problems: the JSON object's shape and both solvers'
//! applied answers inside Eqs. 12-13. `keepsight bench fleet --stations 2`:
//! station processes, a vehicles process and a takeover, the report's
//! structure and sanity. No timing is asserted.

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
        "--fleet-solves",
        "6",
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
    assert_eq!(v["alternatives"].as_array().map(Vec::len), Some(3), "{v}");
    // Both sets, every solver in each, every applied command admissible.
    let sets = v["sets"].as_array().expect("sets");
    assert_eq!(
        sets.iter().map(|s| s["name"].as_str()).collect::<Vec<_>>(),
        [Some("captured"), Some("fleet")]
    );
    assert_eq!(sets[1]["solves"].as_u64(), Some(6), "{v}");
    for set in sets {
        let solvers = set["solvers"].as_array().expect("solvers");
        let names: Vec<_> = solvers.iter().filter_map(|f| f["name"].as_str()).collect();
        for name in ["keepsight-increments", "keepsight-rates", "keepsight-sqp"] {
            assert!(names.contains(&name), "{name} missing from {names:?}");
        }
        for f in solvers {
            assert!(num(f, "max_applied_violation") <= 1e-12, "{f}");
            // Every ratio is to the best any solver found: at least 1.
            let best = num(&f["cost_ratio_best"], "median");
            assert!(best >= 1.0 - 1e-12, "{f}");
        }
    }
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

/// `keepsight bench fleet --stations 2`: two real `keepsight serve`
/// processes behind a `keepsight router`, six replayed vehicles in a
/// `keepsight bench vehicles` process, one kill -9 of the owner of the
/// most vehicles. Checks the report's structure and sanity, not speed.
/// What an in-process double could not show: that the stations' fleet
/// replies (one per process, on one key) are all read, that a real kill
/// -9 of a process is taken over through the vehicles' real command gates,
/// and that the owners the report names are the ownership rule's.
#[test]
fn bench_fleet_with_two_station_processes_reports_owners_and_a_takeover() {
    let child = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["bench", "fleet", "--stations", "2", "--vehicles", "6", "--json"])
        .args(["--duration", "4", "--warmup", "2", "--takeover-trials", "1"])
        .args(["--trial-gap", "1.5", "--settle", "2.5"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("ZENOH_CONFIG")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("run keepsight");
    let mut kid = crate::util::process::Kid::new(child);
    let out = crate::util::process::wait_output(kid.child(), std::time::Duration::from_secs(120));
    let v: serde_json::Value = serde_json::from_str(out.lines().last().expect("one line")).expect("JSON");
    assert_eq!(v["stations"].as_u64(), Some(2), "{v}");
    assert_eq!(v["vehicles"].as_u64(), Some(6), "{v}");
    let answered = num(&v, "answered_frac");
    assert!(answered > 0.5 && answered <= 1.0, "answered {answered}");
    for key in ["latency_ms", "age_ms"] {
        let p = &v[key];
        let (p50, p99, max) = (num(p, "p50"), num(p, "p99"), num(p, "max"));
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= max && max.is_finite(), "{key}: {p}");
    }
    // Every vehicle has one owner among the two stations, and it is the
    // ownership rule's (computed here independently of the report).
    assert_eq!(v["owners_agree"].as_bool(), Some(true), "{v}");
    assert_eq!(v["vehicles_without_owner"].as_u64(), Some(0), "{v}");
    let stations = v["per_station"].as_array().expect("per_station");
    assert_eq!(stations.len(), 2, "{v}");
    let mut owned = std::collections::BTreeMap::new();
    for s in stations {
        let name = s["name"].as_str().expect("name").to_owned();
        assert_eq!(s["vehicles_known"].as_u64(), Some(6), "{s}");
        let per = num(s, "cpu_us_per_received");
        assert!(per.is_finite() && per > 0.0, "{s}");
        assert!(s["summary"].is_object(), "{s}");
        owned.insert(name, s["owned"].as_u64().expect("owned"));
    }
    let mut expected = std::collections::BTreeMap::from([("st1".to_owned(), 0u64), ("st2".to_owned(), 0)]);
    for i in 0..6 {
        let o = keepsight::wire::ownership::owner(&format!("v{i}"), ["st1", "st2"]).unwrap();
        *expected.get_mut(o).unwrap() += 1;
    }
    assert_eq!(owned, expected, "owned vehicles per station");
    // One trial: the station owning the most was killed, its vehicles
    // were taken over in a finite time, and nothing else moved.
    let trials = v["trials"].as_array().expect("trials");
    assert_eq!(trials.len(), 1, "{v}");
    let t = &trials[0];
    let most = expected.values().copied().max().unwrap();
    assert_eq!(expected[t["killed"].as_str().unwrap()], most, "{t}");
    assert_eq!(t["affected"].as_u64(), Some(most), "{t}");
    assert_eq!(t["taken_over"].as_u64(), Some(most), "{t}");
    let take = &v["takeover_ms"];
    assert!(num(take, "max").is_finite() && num(take, "max") > 0.0, "{take}");
    assert_eq!(t["moved_at_kill_unexpected"].as_u64(), Some(0), "{t}");
    assert_eq!(t["moved_at_restart_unexpected"].as_u64(), Some(0), "{t}");
    // A takeover applies two stations' commands within a fraction of a
    // second by design; what must never happen is the vehicle going back
    // and forth between them.
    assert_eq!(
        v["two_stations"]["flaps"].as_u64(),
        Some(0),
        "a vehicle went back and forth between two stations within a second: {v}"
    );
}

/// `keepsight bench vehicles` stops on SIGTERM like every long-running
/// command: it reports what it flew (one JSON line, exit 0) within a few
/// seconds, although its stdin stays open and `--max-seconds` is an hour
/// away. A real process and a real signal: the runtime's signal handler
/// must hand the stop to the command, which a call of the library could
/// not show.
#[test]
fn bench_vehicles_stop_on_a_signal_and_report() {
    let endpoint = format!("tcp/{}", crate::util::net::free_tcp_addr());
    let _router = crate::util::process::spawn_router(None, &endpoint);
    let child = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["bench", "vehicles", "--connect", &endpoint, "--prefix", "ks-bench-sig"])
        .args([
            "--vehicles",
            "2",
            "--warmup",
            "0.5",
            "--steady",
            "1",
            "--max-seconds",
            "3600",
        ])
        .env_remove("ZENOH_CONFIG")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("run keepsight");
    let mut kid = crate::util::process::Kid::new(child);
    // Flying, its stdin open: only the signal can end it now.
    std::thread::sleep(std::time::Duration::from_secs(3));
    assert!(
        kid.child().try_wait().expect("try_wait").is_none(),
        "bench vehicles ended by itself"
    );
    crate::util::process::terminate(&mut kid, "bench vehicles", std::time::Duration::from_secs(15));
    let mut out = String::new();
    if let Some(s) = kid.child().stdout.as_mut() {
        std::io::Read::read_to_string(s, &mut out).expect("stdout");
    }
    let last = out.lines().last().unwrap_or_default();
    let v: serde_json::Value = serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert_eq!(v["vehicles"].as_u64(), Some(2), "{v}");
    assert_eq!(v["per_vehicle"].as_array().map(Vec::len), Some(2), "{v}");
}
