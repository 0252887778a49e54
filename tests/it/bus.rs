//! The Zenoh edge on loopback: the station against hand-written
//! publishers, simulated vehicles in one process and as separate processes,
//! and an independent Python client. Every session binds 127.0.0.1 on a
//! free port with scouting off and a unique prefix; every wait is bounded.

use crate::util::net::unique_prefix;
use crate::util::process::{Children, wait_output};
use crate::util::skip;
use crate::util::station::{RawVehicle, assert_nothing_refused, pixels_msg, start_station, state_msg};
use crate::util::wait::wait_until;
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::station::{Station, StationConfig};
use keepsight::telemetry::{Fleet, LinkState, OperatorRequest};
use keepsight::wire::keys::Keys;
use keepsight::wire::{self, Mode, State};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn station_commands_then_marks_a_silent_vehicle_stale_and_resumes() {
    let prefix = unique_prefix("link");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    v.fly(1.5, true).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let cmds = v.drain_cmds();
    assert!(cmds.len() >= 10, "only {} commands for ~24 frames", cmds.len());
    let params = keepsight::config::Params::default();
    for c in &cmds {
        assert!(c.yaw_rate.abs() <= params.uav.yaw_rate_max + 1e-12, "{c:?}");
        assert!(c.seq >= 1 && c.seq <= v.seq, "seq {} not a frame's", c.seq);
        assert_eq!(c.valid_ms, 500);
    }
    let seqs: Vec<u64> = cmds.iter().map(|c| c.seq).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "commands out of order: {seqs:?}");
    assert_eq!(fleet.summary("uav1").unwrap().link, LinkState::Alive);

    // Silence: stale within 2 s, and nothing more is sent.
    let took = wait_until(Duration::from_secs(4), || {
        fleet.summary("uav1").is_some_and(|s| s.link == LinkState::Stale)
    })
    .await
    .expect("never marked stale");
    assert!(took < Duration::from_secs(2), "stale after {took:?}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    v.drain_cmds();
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(v.drain_cmds().is_empty(), "commands sent to a stale vehicle");

    // It comes back with a restarted clock: control resumes.
    v.t = 0.0;
    v.seq = 0;
    v.fly(1.0, true).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(v.drain_cmds().len() >= 5, "control did not resume");
    assert_eq!(fleet.summary("uav1").unwrap().link, LinkState::Alive);

    // The token vanishes while data still flows: stale, and no commands.
    drop(v.token.take());
    let session_token_gone = Instant::now();
    let mut sent_after = 0;
    for _ in 0..3 {
        v.fly(0.5, true).await;
        if fleet.summary("uav1").is_some_and(|s| s.link == LinkState::Stale) {
            v.drain_cmds();
            v.fly(0.5, true).await;
            tokio::time::sleep(Duration::from_millis(100)).await;
            sent_after = v.drain_cmds().len();
            break;
        }
    }
    assert_eq!(fleet.summary("uav1").unwrap().link, LinkState::Stale);
    assert!(session_token_gone.elapsed() < Duration::from_secs(3));
    assert_eq!(sent_after, 0, "commands sent after the token vanished");
    // The token returns: control resumes.
    v.token = Some(
        v.session
            .liveliness()
            .declare_token(v.keys.alive("uav1"))
            .await
            .unwrap(),
    );
    v.fly(0.8, true).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(
        !v.drain_cmds().is_empty(),
        "control did not resume after the token returned"
    );
    station.shutdown().await;
    v.session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_counted_per_vehicle_and_harms_no_other() {
    let prefix = unique_prefix("bad");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut good = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "good").await;
    let mut bad = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "bad").await;
    let nan_state = r#"{"schema":1,"t":0.5,"roll":NaN,"pitch":0,"yaw":0,"pan":0,"tilt":0,"airspeed":16,"altitude":50}"#;
    let bad_payloads: Vec<(bool, Vec<u8>)> = vec![
        (false, b"{not json".to_vec()),
        (
            false,
            br#"{"schema":2,"t":0.1,"roll":0,"pitch":0,"yaw":0,"pan":0,"tilt":0,"airspeed":16,"altitude":50}"#.to_vec(),
        ),
        (
            false,
            br#"{"schema":1,"t":0.1,"roll":0,"pitch":0,"yaw":0,"pan":0,"tilt":0,"airspeed":16,"altitude":-5}"#.to_vec(),
        ),
        (
            false,
            br#"{"schema":1,"t":0.1,"roll":0,"pitch":0,"yaw":0,"pan":0,"tilt":0,"airspeed":16,"altitude":50,"evil":1}"#
                .to_vec(),
        ),
        (false, nan_state.as_bytes().to_vec()),
        (
            true,
            br#"{"schema":1,"t":0.1,"seq":1,"detected":true,"u":5000,"v":0,"f":700,"width":1280,"height":720}"#
                .to_vec(),
        ),
        (
            true,
            br#"{"schema":1,"t":0.1,"seq":1,"detected":true,"f":700,"width":1280,"height":720}"#.to_vec(),
        ),
        (true, vec![b'{'; wire::MAX_PAYLOAD_BYTES + 10]),
        (
            true,
            br#"{"schema":1,"t":0.1,"seq":1,"detected":false,"f":700,"width":1280,"height":720}"#.to_vec(),
        ),
    ];
    let n_bad = bad_payloads.len();
    let fly_good = async {
        good.fly(1.5, true).await;
    };
    let spam = async {
        for (pix, b) in &bad_payloads {
            let key = if *pix {
                bad.keys.pixels("bad")
            } else {
                bad.keys.state("bad")
            };
            bad.put_raw(key, b.clone()).await;
            tokio::time::sleep(Duration::from_millis(30)).await;
        }
    };
    tokio::join!(fly_good, spam);
    tokio::time::sleep(Duration::from_millis(200)).await;
    // The last "bad" frame was well-formed but had no state to pair with.
    let s = fleet.summary("bad").expect("bad vehicle unknown");
    assert_eq!(s.rejected as usize, n_bad, "{s:?}");
    assert!(s.last_rejection.is_some());
    assert!(bad.drain_cmds().is_empty(), "a command answered bad input");
    assert_nothing_refused(&fleet, "good");
    let cmds = good.drain_cmds();
    assert!(cmds.len() >= 15, "the good vehicle got only {} commands", cmds.len());
    assert!(
        cmds.iter()
            .all(|c| c.yaw_rate.is_finite() && c.pan_rate.is_finite() && c.tilt_rate.is_finite())
    );
    // Out-of-order and repeated frames are refused too.
    let before = fleet.summary("good").unwrap().rejected;
    let old = pixels_msg(good.t - 0.5, good.seq, true);
    good.put_raw(good.keys.pixels("good"), wire::encode(&old)).await;
    let future = state_msg(good.t + 1000.0);
    good.put_raw(good.keys.state("good"), wire::encode(&future)).await;
    assert!(
        wait_until(Duration::from_secs(2), || fleet.summary("good").unwrap().rejected
            == before + 2)
        .await
        .is_some(),
        "out-of-order / far-future data not rejected"
    );
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn config_queryable_and_operator_channel_share_validation() {
    let prefix = unique_prefix("cfg");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav9").await;
    v.fly(0.5, true).await;
    let client = v.session.clone();
    let client = &client;
    let keys = Keys::new(&prefix).unwrap();
    async fn get(s: &zenoh::Session, key: String, payload: Option<&str>) -> Result<serde_json::Value, String> {
        let mut b = s.get(key).timeout(Duration::from_secs(3));
        if let Some(p) = payload {
            b = b.payload(p.to_owned());
        }
        let replies = b.await.map_err(|e| e.to_string())?;
        let r = tokio::time::timeout(Duration::from_secs(4), replies.recv_async())
            .await
            .map_err(|_| "no reply".to_owned())?
            .map_err(|e| e.to_string())?;
        match r.result() {
            Ok(s) => serde_json::from_slice(&s.payload().to_bytes()).map_err(|e| e.to_string()),
            Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
        }
    }
    let cfg = get(client, keys.config("uav9"), None).await.unwrap();
    assert_eq!(cfg["params"]["perception"]["desired_radius_m"], 70.0);
    assert_eq!(cfg["schema"], 1);
    let cfg = get(
        client,
        keys.config("uav9"),
        Some(r#"{"perception":{"desired_radius_m":60.0}}"#),
    )
    .await
    .unwrap();
    assert_eq!(cfg["params"]["perception"]["desired_radius_m"], 60.0);
    let e = get(
        client,
        keys.config("uav9"),
        Some(r#"{"perception":{"desired_radius_m":5.0}}"#),
    )
    .await
    .unwrap_err();
    assert!(e.contains("perception.desired_radius_m"), "{e}");
    let e = get(client, keys.config("uav9"), Some(r#"{"mpc":{"horizn":3}}"#))
        .await
        .unwrap_err();
    assert!(e.contains("horizn"), "{e}");
    let e = get(client, keys.config("nobody"), None).await.unwrap_err();
    assert!(e.contains("unknown vehicle"), "{e}");

    // The operator channel: the same validation, and pause -> "paused".
    let op = station.operator();
    let ask = |change| {
        let op = op.clone();
        async move {
            let (reply, rx) = oneshot::channel();
            op.send(OperatorRequest {
                id: "uav9".into(),
                change,
                reply,
            })
            .await
            .unwrap();
            tokio::time::timeout(Duration::from_secs(3), rx).await.unwrap().unwrap()
        }
    };
    let e = ask(wire::Change::ranges(Some(500.0), None)).await.unwrap_err();
    assert!(e.contains("perception.desired_radius_m"), "{e}");
    let ok = ask(wire::Change::ranges(None, Some(120.0))).await.unwrap();
    assert_eq!(ok["params"]["perception"]["range_limit_m"], 120.0);
    ask(wire::Change::pause(true)).await.unwrap();
    v.drain_cmds();
    v.fly(0.5, true).await;
    tokio::time::sleep(Duration::from_millis(150)).await;
    let cmds = v.drain_cmds();
    assert!(
        !cmds.is_empty() && cmds.iter().all(|c| c.mode == Mode::Paused),
        "{cmds:?}"
    );
    assert!(fleet.summary("uav9").unwrap().paused);
    assert_eq!(fleet.summary("uav9").unwrap().last.unwrap().range_limit_m, 120.0);
    ask(wire::Change::pause(false)).await.unwrap();
    v.fly(0.3, true).await;
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert!(v.drain_cmds().iter().any(|c| c.mode != Mode::Paused));

    // A lost target: mode `lost`, turning towards the safe clockwise orbit.
    v.fly(1.0, false).await;
    tokio::time::sleep(Duration::from_millis(150)).await;
    let cmds = v.drain_cmds();
    assert!(cmds.len() >= 5 && cmds.iter().all(|c| c.mode == Mode::Lost), "{cmds:?}");
    let last = cmds.last().unwrap();
    assert!(last.yaw_rate < 0.0, "lost orbit must turn right (clockwise): {last:?}");
    assert_eq!(fleet.summary("uav9").unwrap().last.unwrap().mode, Mode::Lost);

    // The camera that the frames name becomes the controller's camera.
    assert_eq!(cfg["params"]["camera"]["focal_px"], 700.0);
    v.t += 0.02;
    v.put_raw(v.keys.state(&v.id), wire::encode(&state_msg(v.t))).await;
    v.seq += 1;
    let mut frame = pixels_msg(v.t, v.seq, true);
    frame.f = 650.0;
    v.put_raw(v.keys.pixels(&v.id), wire::encode(&frame)).await;
    let mut focal = serde_json::Value::Null;
    for _ in 0..20 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        focal = get(client, keys.config("uav9"), None).await.unwrap()["params"]["camera"]["focal_px"].clone();
        if focal == 650.0 {
            break;
        }
    }
    assert_eq!(focal, 650.0, "the frame's focal length was not taken");

    // The fleet queryable lists the vehicle.
    let f = get(client, keys.fleet(), None).await.unwrap();
    assert_eq!(f["vehicles"][0]["id"], "uav9");
    assert_eq!(f["vehicles"][0]["link"], "alive");
    station.shutdown().await;
}

// ---------------------------------------------------------------------------
// Simulated vehicles closing the loop.

use keepsight::controller::Method;
use keepsight::sim::Scenario;
use keepsight::vehicle::simulated::{self, VehicleConfig, VehicleReport};
use tokio::sync::watch;

/// The scenarios and seeds of the closed-loop tests, and their simulated span.
const LOOP_SCENARIOS: [(&str, u64); 3] = [("paper-4.1", 11), ("paper-5.4-circle", 12), ("static", 13)];
const LOOP_SECONDS: f64 = 60.0;
const LOOP_SPEED: f64 = 4.0;
/// Commands stay valid 2 s of simulated time (0.5 s of wall time at 4x),
/// so a loaded test machine does not trip the failsafe.
const LOOP_VALID_MS: u32 = 2000;

/// The in-process simulation of the same scenario, seed and span.
fn in_process(name: &str, seed: u64, seconds: f64) -> keepsight::sim::Summary {
    let s = Scenario::load(name).unwrap();
    let mut spec = s.spec().clone();
    spec.duration_s = seconds;
    let s = Scenario::from_spec(spec).unwrap();
    keepsight::sim::metrics::summarize(&keepsight::sim::run(&s, Method::Proposed, seed))
}

/// Metrics over Zenoh match the in-process run within a loose tolerance:
/// commands arrive a few milliseconds (tens of simulated milliseconds at
/// 6x) later than in process and the state stream has its own sensor noise,
/// so the paths are not bit-exact. Max range within 15 % + 5 m, RMSE(s2)
/// within 25 % + 15 px, share outside R_M within 0.1.
fn assert_matches_in_process(r: &VehicleReport, seed: u64) {
    let reference = in_process(&r.scenario, seed, LOOP_SECONDS);
    let what = format!("{} ({})", r.id, r.scenario);
    eprintln!(
        "{what}: max range {:.1} vs {:.1} m, RMSE(s2) {:.1} vs {:.1} px, outside {:.3} vs {:.3}, answered {}/{}",
        r.max_range_m,
        reference.max_range_m,
        r.rmse_s2_px,
        reference.rmse_s2_px,
        r.frac_outside,
        reference.frac_outside,
        r.answered,
        r.frames
    );
    assert!(
        r.duration_s >= LOOP_SECONDS - 1e-6,
        "{what}: flew only {} s",
        r.duration_s
    );
    assert!(r.frames >= 950, "{what}: {} frames", r.frames);
    assert!(
        r.answered as f64 >= 0.97 * r.frames as f64,
        "{what}: {} of {} frames answered",
        r.answered,
        r.frames
    );
    assert_eq!(r.failsafe_entries, 0, "{what}: failsafe entered");
    crate::util::assert_close(
        r.max_range_m,
        reference.max_range_m,
        0.15,
        5.0,
        &format!("{what} max range"),
    );
    crate::util::assert_close(
        r.rmse_s2_px,
        reference.rmse_s2_px,
        0.25,
        15.0,
        &format!("{what} RMSE(s2)"),
    );
    assert!(
        (r.frac_outside - reference.frac_outside).abs() <= 0.1,
        "{what}: outside {} vs {}",
        r.frac_outside,
        reference.frac_outside
    );
}

fn vehicle_config(id: &str, scenario: &str, seed: u64, endpoint: &str, prefix: &str) -> VehicleConfig {
    let mut v = VehicleConfig::new(id, scenario, endpoint);
    v.prefix = prefix.to_owned();
    v.seed = seed;
    v.speed = LOOP_SPEED;
    v.duration_s = Some(LOOP_SECONDS);
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_vehicles_close_the_loop_over_zenoh_in_one_process() {
    let prefix = unique_prefix("loop");
    let (station, fleet, endpoint) = start_station(&prefix, |c| c.valid_ms = LOOP_VALID_MS).await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut tasks = Vec::new();
    for (i, (name, seed)) in LOOP_SCENARIOS.iter().enumerate() {
        let v = vehicle_config(&format!("uav{}", i + 1), name, *seed, &endpoint, &prefix);
        tasks.push(tokio::spawn(simulated::run(v, stop.clone())));
    }
    let reports = tokio::time::timeout(Duration::from_secs(90), futures::future::join_all(tasks))
        .await
        .expect("vehicles did not finish in 60 s");
    for (r, (_, seed)) in reports.into_iter().zip(LOOP_SCENARIOS) {
        let r = r.unwrap().unwrap();
        let s = fleet.summary(&r.id).unwrap();
        assert!(
            s.commands + 5 >= r.commands,
            "{}: station sent {} vs {}",
            r.id,
            s.commands,
            r.commands
        );
        assert_nothing_refused(&fleet, &r.id);
        assert_matches_in_process(&r, seed);
    }
    station.shutdown().await;
}

#[test]
fn three_vehicle_processes_close_the_loop_against_keepsight_serve() {
    use std::process::{Command, Stdio};
    let exe = env!("CARGO_BIN_EXE_keepsight");
    let prefix = unique_prefix("proc");
    let endpoint = free_loopback_endpoint().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("station.toml");
    std::fs::write(
        &cfg,
        format!("name = \"proc\"\nprefix = \"{prefix}\"\n[zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n"),
    )
    .unwrap();
    let mut kids = Children(Vec::new());
    kids.0.push(
        Command::new(exe)
            .args(["serve", "--headless", "--config"])
            .arg(&cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    for (i, (name, seed)) in LOOP_SCENARIOS.iter().enumerate() {
        kids.0.push(
            Command::new(exe)
                .args(["vehicle", "--id", &format!("p{}", i + 1), "--scenario", name, "--json"])
                .args(["--seed", &seed.to_string(), "--speed", &LOOP_SPEED.to_string()])
                .args([
                    "--duration",
                    &LOOP_SECONDS.to_string(),
                    "--connect",
                    &endpoint,
                    "--prefix",
                    &prefix,
                ])
                .env_remove("ZENOH_CONFIG")
                .stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        );
    }
    for (i, (_, seed)) in LOOP_SCENARIOS.iter().enumerate() {
        let out = wait_output(&mut kids.0[i + 1], Duration::from_secs(90));
        let r: VehicleReport = serde_json::from_str(out.trim()).unwrap();
        assert_matches_in_process(&r, *seed);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_vehicle_whose_commands_stop_flies_its_failsafe_then_resumes() {
    let prefix = unique_prefix("failsafe");
    let (station, _fleet, endpoint) = start_station(&prefix, |_| {}).await;
    // An observer the vehicle connects to directly, so it still hears the
    // vehicle when the station is gone.
    let observer = free_loopback_endpoint().unwrap();
    let client = SessionParams::listening_on(&observer).open().await.unwrap();
    let keys = Keys::new(&prefix).unwrap();
    let (tx, mut states) = mpsc::channel::<State>(4096);
    client
        .declare_subscriber(keys.state("fs1"))
        .callback(move |s| {
            if let Ok(m) = wire::decode_state(&s.payload().to_bytes()) {
                let _ = tx.try_send(m);
            }
        })
        .background()
        .await
        .unwrap();
    let (_stop_tx, stop) = watch::channel(false);
    let mut v = VehicleConfig::new("fs1", "static", &endpoint);
    v.zenoh.connect.push(observer.clone());
    v.prefix = prefix.clone();
    v.speed = 4.0;
    v.duration_s = Some(40.0);
    let task = tokio::spawn(simulated::run(v, stop));
    tokio::time::sleep(Duration::from_secs(2)).await;
    // The station dies: commands stop.
    station.shutdown().await;
    let mut saw_failsafe = None;
    let deadline = Instant::now() + Duration::from_secs(4);
    while Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_millis(500), states.recv()).await {
            Ok(Some(s)) if s.failsafe == Some(true) => {
                saw_failsafe = Some(s);
                break;
            }
            Ok(Some(_)) | Err(_) => {}
            Ok(None) => break,
        }
    }
    let s = saw_failsafe.expect("the vehicle never reported its failsafe");
    // The loiter is a right turn (clockwise, -V/R_d): positive roll once established.
    tokio::time::sleep(Duration::from_millis(800)).await;
    let mut last = s;
    while let Ok(m) = states.try_recv() {
        last = m;
    }
    assert_eq!(last.failsafe, Some(true));
    assert!(
        last.roll > 0.1,
        "failsafe loiter not a clockwise turn: roll {}",
        last.roll
    );
    // A station comes back on the same endpoint: control resumes.
    let mut back = None;
    for _ in 0..20 {
        let c = StationConfig {
            prefix: prefix.clone(),
            zenoh: SessionParams::listening_on(&endpoint),
            ..StationConfig::default()
        };
        match Station::start(c, Fleet::new(16, 16)).await {
            Ok(h) => {
                back = Some(h);
                break;
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(250)).await,
        }
    }
    let back = back.expect("cannot restart the station on its endpoint");
    let resumed = wait_until(Duration::from_secs(8), || {
        while let Ok(m) = states.try_recv() {
            last = m;
        }
        last.failsafe == Some(false)
    })
    .await;
    assert!(resumed.is_some(), "control did not resume after the station returned");
    let r = tokio::time::timeout(Duration::from_secs(20), task)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert!(r.failsafe_entries >= 1 && r.failsafe_s > 0.5, "{r:?}");
    back.shutdown().await;
    client.close().await.unwrap();
}

#[test]
fn an_independent_python_client_is_commanded_over_the_documented_contract() {
    if skip::without_python(
        "bus::an_independent_python_client_is_commanded_over_the_documented_contract",
        &["zenoh", "jsonschema"],
    ) {
        return;
    }
    use std::process::{Command, Stdio};
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let prefix = unique_prefix("py");
    let (station, fleet, endpoint) = rt.block_on(start_station(&prefix, |_| {}));
    let script = crate::util::root().join("tests/py/vehicle_client.py");
    let child = Command::new("python3")
        .arg(&script)
        .args(["--endpoint", &endpoint, "--prefix", &prefix, "--id", "py1"])
        .args(["--duration", "40", "--speed", "4"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("python3 not found");
    let mut kids = Children(vec![child]);
    let out = wait_output(&mut kids.0[0], Duration::from_secs(60));
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
    let frames = v["frames"].as_u64().unwrap();
    let commands = v["commands"].as_u64().unwrap();
    assert!(frames >= 600, "{v}");
    assert!(
        commands as f64 >= 0.95 * frames as f64,
        "{commands} commands for {frames} frames"
    );
    assert_eq!(v["bad_commands"], 0);
    // Kept the still target in perception range after the approach.
    assert!(v["max_range_m"].as_f64().unwrap() < 150.0, "{v}");
    assert_eq!(v["config_radius_m"], 70.0);
    assert!(v["fleet_ids"].as_array().unwrap().iter().any(|i| i == "py1"), "{v}");
    assert_nothing_refused(&fleet, "py1");
    let s = fleet.summary("py1").unwrap();
    assert!(s.commands >= commands);
    rt.block_on(station.shutdown());
}

#[test]
fn deploy_configs_load() {
    let dir = crate::util::root().join("deploy");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        match p.extension().and_then(|e| e.to_str()) {
            Some("json5") => {
                zenoh::Config::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                n += 1;
            }
            Some("toml")
                if p.file_name()
                    .is_some_and(|f| f.to_string_lossy().starts_with("station")) =>
            {
                let c = StationConfig::from_file(&p).unwrap();
                keepsight::dashboard::DashboardConfig::from_table(c.dashboard.as_ref()).unwrap();
                assert!(c.zenoh.config_file.as_ref().unwrap().is_file(), "{}", p.display());
                c.zenoh.to_config().unwrap();
                n += 1;
            }
            Some("toml") => {
                let text = std::fs::read_to_string(&p).unwrap();
                let v: toml::Value = toml::from_str(&text).unwrap();
                let z: SessionParams = v["zenoh"].clone().try_into().unwrap();
                assert!(dir.join(z.config_file.unwrap()).is_file());
                n += 1;
            }
            _ => {}
        }
    }
    assert_eq!(n, 6, "expected 4 JSON5 and 2 TOML files in deploy/");
    // The two-station layout: both station files load and name different
    // stations.
    let two = dir.join("two-stations");
    zenoh::Config::from_file(two.join("station-bravo.json5")).unwrap();
    let names: Vec<String> = ["station-alpha.toml", "station-bravo.toml"]
        .iter()
        .map(|f| {
            let c = StationConfig::from_file(&two.join(f)).unwrap();
            assert!(c.zenoh.config_file.as_ref().unwrap().is_file(), "{f}");
            c.zenoh.to_config().unwrap();
            c.name
        })
        .collect();
    assert_eq!(names, ["alpha", "bravo"]);
    let four = dir.join("four-stations");
    for f in ["station-client.json5", "zenohd-hub.json5"] {
        zenoh::Config::from_file(four.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    }
    let caps: Vec<(String, usize)> = ["alpha", "bravo", "charlie", "delta"]
        .iter()
        .map(|n| {
            let c = StationConfig::from_file(&four.join(format!("station-{n}.toml"))).unwrap();
            c.validate().unwrap();
            c.zenoh.to_config().unwrap();
            (c.name, c.max_vehicles)
        })
        .collect();
    assert_eq!(caps.iter().map(|c| c.1).sum::<usize>(), 700, "{caps:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_schema_queryable_returns_the_committed_schemas() {
    let prefix = unique_prefix("schemaq");
    let (station, _fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let client = SessionParams::connecting_to(&endpoint).open().await.unwrap();
    let keys = Keys::new(&prefix).unwrap();
    for name in [
        "pixels", "state", "cmd", "status", "fleet", "config", "change", "sample",
    ] {
        let replies = client
            .get(keys.schema(name))
            .timeout(Duration::from_secs(3))
            .await
            .unwrap();
        let reply = tokio::time::timeout(Duration::from_secs(4), replies.recv_async())
            .await
            .expect("no schema reply")
            .unwrap();
        let body = reply.result().expect("an error reply").payload().to_bytes();
        let got: serde_json::Value = serde_json::from_slice(&body).unwrap();
        // The same text as the committed file, which a test keeps current.
        let file = crate::util::root().join(format!("docs/schemas/{name}.schema.json"));
        let committed: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        assert_eq!(got, committed, "{name}");
    }
    let replies = client
        .get(keys.schema("nothing"))
        .timeout(Duration::from_secs(3))
        .await
        .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(4), replies.recv_async())
        .await
        .expect("no reply for an unknown schema")
        .unwrap();
    let err = reply
        .result()
        .expect_err("an unknown schema is an error")
        .payload()
        .to_bytes();
    let text = String::from_utf8_lossy(&err);
    assert!(text.contains("known: ") && text.contains("cmd"), "{text}");
    client.close().await.unwrap();
    station.shutdown().await;
}
