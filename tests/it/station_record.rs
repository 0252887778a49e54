//! The station records every accepted message, every published command and
//! every control step: a real `keepsight demo` process records a session,
//! and the recording reads back whole.

use crate::util::net::free_tcp_port;
use keepsight::record::{self, EntryKind, Event};
use std::collections::BTreeMap;
use std::process::Command;

#[test]
fn a_demo_session_is_recorded_and_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let listen = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let prefix = format!("rec{}", std::process::id());
    let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args([
            "demo",
            "--headless",
            "--vehicles",
            "2",
            "--duration",
            "8",
            "--speed",
            "4",
        ])
        .args(["--listen", &listen, "--prefix", &prefix, "--json", "--record"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "demo failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let entries = record::read_all(dir.path()).unwrap();
    let mut count: BTreeMap<(String, String), u64> = BTreeMap::new();
    for e in &entries {
        *count.entry((e.id.clone(), format!("{:?}", e.kind()))).or_default() += 1;
    }
    for id in ["uav1", "uav2"] {
        let n = |k: EntryKind| count.get(&(id.to_owned(), format!("{k:?}"))).copied().unwrap_or(0);
        let frames = report["vehicles"][id]["frames"].as_u64().unwrap();
        assert!(frames >= 100, "{id}: {frames} frames");
        // Every frame the station accepted is recorded, with its command and
        // its control step; a frame sent before the station knew the vehicle
        // may be missing. Four times real time on a loaded machine, the
        // station may drop a frame that a newer one overtook or that waited
        // too long for its turn: not accepted, and recorded as counted
        // rejections (`superseded`, `late`).
        let dropped: u64 = entries
            .iter()
            .filter(|e| e.id == id)
            .filter_map(|e| match &e.event {
                Event::Rejected(r) => Some(&r.counts),
                _ => None,
            })
            .flat_map(|c| c.iter())
            .filter(|(k, _)| k.ends_with("superseded") || k.ends_with("late"))
            .map(|(_, n)| *n)
            .sum();
        assert!(
            n(EntryKind::Pixels) + dropped + 5 >= frames,
            "{id}: {} pixels and {dropped} overload drops of {frames} frames",
            n(EntryKind::Pixels)
        );
        assert_eq!(
            n(EntryKind::Sample),
            n(EntryKind::Pixels),
            "{id}: a sample per accepted frame"
        );
        assert_eq!(
            n(EntryKind::Command),
            n(EntryKind::Pixels),
            "{id}: a command per accepted frame"
        );
        assert!(
            n(EntryKind::State) >= 2 * frames,
            "{id}: {} states",
            n(EntryKind::State)
        );
        assert_eq!(n(EntryKind::Vehicle), 1, "{id}");
    }
    let mut seqs: Vec<u64> = entries.iter().map(|e| e.seq).collect();
    seqs.sort_unstable();
    assert!(
        seqs.iter().enumerate().all(|(i, s)| *s == i as u64),
        "sequence numbers have gaps"
    );
}

/// The proof that the station and the simulator run one loop: a live
/// `keepsight serve` process on loopback records a session (two vehicles,
/// a parameter change mid-flight through the `config` queryable), and the
/// recording, fed entry by entry into `control::replay` (the
/// [`control::VehicleLoop`](keepsight::control::VehicleLoop) the simulator
/// drives), gives the recorded commands again. It also proves the
/// recording holds every input: a missing state, frame, pause or
/// parameter change would change the commands that follow it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_serve_session_replays_through_the_loop_to_the_same_commands() {
    use crate::util::net::unique_prefix;
    use crate::util::process::{exe, wait_output};
    use keepsight::session::{SessionParams, free_loopback_endpoint};
    use keepsight::vehicle::simulated::{self, VehicleConfig};
    use keepsight::wire::keys::Keys;
    use std::time::Duration;

    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let prefix = unique_prefix("replay");
    let endpoint = free_loopback_endpoint().unwrap();
    // The solver stops on its iteration limits only (as in the simulator):
    // a wall-clock deadline would make choices no recording can show.
    std::fs::write(dir.path().join("params.toml"), "[solver]\ndeadline_us = 1000000\n").unwrap();
    let toml = format!(
        "name = \"ground\"\nprefix = \"{prefix}\"\nmethod = \"proposed+est\"\nparams_file = \"params.toml\"\n\
         [zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n"
    );
    let cfg = dir.path().join("station.toml");
    std::fs::write(&cfg, &toml).unwrap();
    let mut station = std::process::Command::new(exe())
        .args(["serve", "--headless", "--config"])
        .arg(&cfg)
        .arg("--record")
        .arg(&rec)
        .env_remove("ZENOH_CONFIG")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();

    let client = SessionParams {
        connect: vec![endpoint.clone()],
        listen: Vec::new(),
        use_env: false,
        ..SessionParams::default()
    };
    let (_stop_tx, stop) = tokio::sync::watch::channel(false);
    let mut runs = Vec::new();
    for (id, scenario) in [("uav1", "paper-4.1"), ("uav2", "fast-11")] {
        let mut c = VehicleConfig::new(id, scenario, &endpoint);
        c.prefix = prefix.clone();
        c.zenoh = client.clone();
        c.speed = 2.0;
        c.duration_s = Some(14.0);
        runs.push(tokio::spawn(simulated::run(c, stop.clone())));
    }
    // Mid-flight, an operator changes uav1's desired radius.
    let session = client.open().await.unwrap();
    let keys = Keys::new(&prefix).unwrap();
    let mut patched = false;
    for _ in 0..40 {
        tokio::time::sleep(Duration::from_millis(250)).await;
        let Ok(replies) = session
            .get(keys.config("uav1"))
            .payload(r#"{"perception":{"desired_radius_m":75.0}}"#)
            .timeout(Duration::from_secs(2))
            .await
        else {
            continue;
        };
        if let Ok(Ok(r)) = tokio::time::timeout(Duration::from_secs(3), replies.recv_async()).await {
            if r.result().is_ok() {
                patched = true;
                break;
            }
        }
    }
    assert!(patched, "the config patch was never accepted");
    for r in runs {
        let report = tokio::time::timeout(Duration::from_secs(60), r)
            .await
            .expect("a vehicle run timed out")
            .unwrap()
            .unwrap();
        assert!(report.commands >= 100, "{report:?}");
    }
    session.close().await.unwrap();
    // A graceful stop flushes the recording.
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &station.id().to_string()])
        .status();
    let stderr = wait_output(&mut station, Duration::from_secs(20));

    let entries = record::read_all(&rec).unwrap();
    assert!(
        entries.iter().any(|e| e.kind() == EntryKind::Params),
        "the parameter change is not recorded:\n{stderr}"
    );
    let replayed = keepsight::control::replay::commands(entries.iter().map(record::Entry::timed)).unwrap();
    assert_eq!(replayed.len(), 2, "{stderr}");
    for v in &replayed {
        assert!(
            v.recorded.len() >= 100,
            "{}: {} commands recorded",
            v.id,
            v.recorded.len()
        );
        let worst = v.max_rate_difference().unwrap();
        // The same arithmetic in the same order: equal to the last bit in
        // practice; the tolerance only allows a different libm.
        assert!(worst <= 1e-9, "{}: rates differ by up to {worst} rad/s", v.id);
        eprintln!(
            "{}: {} commands replayed, max difference {worst:e} rad/s",
            v.id,
            v.recorded.len()
        );
    }
    // The replay can tell: a recording without the parameter change gives
    // other commands.
    let without: Vec<_> = entries
        .iter()
        .filter(|e| e.kind() != EntryKind::Params)
        .cloned()
        .collect();
    let other = keepsight::control::replay::commands(without.iter().map(record::Entry::timed)).unwrap();
    let uav1 = other.iter().find(|v| v.id == "uav1").unwrap();
    if let Ok(worst) = uav1.max_rate_difference() {
        assert!(worst > 1e-6, "dropping the parameter change changed nothing");
    }
}

/// An operator's change through the real dashboard (HTTP) to a real
/// station on loopback that records: a change with an unknown field and
/// one the parameters' validation refuses are each answered 400 naming the
/// field, counted (`config_refused`), and change nothing; a good one is
/// applied, and the recording holds it as the very value posted (decoded
/// back into `wire::Change`), with the refusal the station judged beside it.
///
/// What a double could not show: the value goes through the dashboard's
/// handler, the operator channel, the vehicle's task, the loop and the
/// recorder's file, and is read back from the file.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operators_change_travels_typed_into_the_recording_and_a_bad_one_is_refused_by_name() {
    use crate::util::net::{http_get, http_request, serve_dashboard, unique_prefix};
    use crate::util::station::{RawVehicle, start_station};
    use keepsight::dashboard::{AppState, DashboardConfig};
    use keepsight::session::SessionParams;
    use keepsight::wire;
    use std::time::Duration;

    const TOKEN: &str = "change-token";
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let prefix = unique_prefix("change");
    let (station, fleet, endpoint) = start_station(&prefix, |c| c.record_dir = Some(rec.clone())).await;
    let config = DashboardConfig {
        token: Some(TOKEN.to_owned()),
        ..DashboardConfig::default()
    };
    let served = serve_dashboard(AppState::new(fleet.clone(), station.operator(), &config)).await;
    let client = SessionParams::connecting_to(&endpoint);
    let mut v = RawVehicle::new(&client, &prefix, "uav3").await;
    v.fly(0.5, true).await;
    let refused = || fleet.station().config_refused;
    let post = |body: &'static str| http_request(served.addr, "POST", "/api/uav/uav3/config", Some(TOKEN), body);

    let cases = [
        // The edge refuses it, by path.
        (
            r#"{"perception":{"radius":60.0}}"#,
            "perception.radius: unknown field `radius`",
        ),
        // The station's validation refuses it, by the field's TOML path.
        (
            r#"{"perception":{"desired_radius_m":500.0}}"#,
            "perception.desired_radius_m",
        ),
    ];
    for (k, (body, named)) in cases.iter().enumerate() {
        let (status, text) = post(body).await.unwrap();
        assert_eq!(status, 400, "{body}: {text}");
        let error: serde_json::Value = serde_json::from_str(&text).unwrap();
        let error = error["error"].as_str().unwrap();
        assert!(error.contains(named), "{body}: {error}");
        assert_eq!(refused(), k as u64 + 1, "{body}: not counted");
    }
    let good = r#"{"perception":{"desired_radius_m":64.5},"mpc":{"q_u":2.5},"paused":true}"#;
    let (status, text) = post(good).await.unwrap();
    assert_eq!(status, 200, "{text}");
    let answer: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        answer["params"]["params"]["perception"]["desired_radius_m"], 64.5,
        "{answer}"
    );
    assert_eq!(refused(), 2);
    let (_, fleet_text) = http_get(served.addr, "/api/fleet").await.unwrap();
    let fleet_json: serde_json::Value = serde_json::from_str(&fleet_text).unwrap();
    assert_eq!(fleet_json["station"]["config_refused"], 2, "{fleet_json}");

    drop(v);
    let _ = served.shut_down(Duration::from_secs(5)).await;
    station.shutdown().await;
    let changes: Vec<_> = record::read_all(&rec)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e.event {
            Event::Change(c) => Some((e.id, *c)),
            _ => None,
        })
        .collect();
    // The edge's refusal never reached the loop; the station's did, and
    // the good change did, as posted.
    assert_eq!(changes.len(), 2, "{changes:?}");
    let posted = wire::decode_change(good.as_bytes()).unwrap();
    assert_eq!(
        changes[1],
        (
            "uav3".to_owned(),
            keepsight::control::event::ChangeEvent {
                change: posted,
                refused: None,
            }
        )
    );
    let why = changes[0].1.refused.as_deref().unwrap_or_default();
    assert!(why.contains("perception.desired_radius_m"), "{why}");
    assert_eq!(
        changes[0].1.change.perception.as_ref().and_then(|p| p.desired_radius_m),
        Some(500.0)
    );
}
