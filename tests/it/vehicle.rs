//! One vehicle core, three hosts: the simulated vehicle, the bench's
//! vehicles and the onboard bridge each drive `keepsight_core::vehicle`'s
//! `VehicleCore` (the gate, the failsafe timer and its loiter decision).
//! Each test plays the same failsafe sequence against one real host over a
//! real Zenoh session (the bridge with the pymavlink autopilot double as
//! its ArduPlane), and checks that the decisions the host reports are the
//! ones the core makes, driven directly, for the same sequence; and that
//! the host carried them out where a test can see it (the simulated
//! vehicle's `state.failsafe` and loiter turn, the autopilot's loiter
//! request). What a double of the host could not show: that the host
//! really feeds every input through the core and acts on its decision.

#[cfg(feature = "onboard")]
use crate::onboard::{ardupilot_setup, json_output, report, spawn_bridge, spawn_fake};
use crate::util::net::unique_prefix;
#[cfg(feature = "onboard")]
use crate::util::process::Children;
#[cfg(feature = "onboard")]
use crate::util::skip;
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::vehicle::gate::GateConfig;
use keepsight::vehicle::{CoreConfig, VehicleCore};
use keepsight::wire::keys::Keys;
use keepsight::wire::{self, Cmd};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The sequence: answer this many frames, send one forged command (it
/// echoes no frame), stay silent, answer as many again, stay silent.
const ANSWERS: u32 = 20;
/// Commands are valid this long, ms.
const VALID_MS: u32 = 300;
/// Each silence, s: well past `VALID_MS`.
const SILENCE_S: f64 = 1.2;

/// The decisions of the core itself for the sequence, frames at 16 Hz,
/// each answered 5 ms after it is sent, the core polled at every frame.
fn reference() -> Vec<String> {
    let mut core = VehicleCore::new(CoreConfig {
        gate: GateConfig::default(),
        grace_until: None,
    });
    let mut t = 0.0;
    let answer = |core: &mut VehicleCore, t: &mut f64| {
        for _ in 0..ANSWERS {
            let seq = core.frame_sent(*t, *t, *t);
            core.poll(*t, true);
            core.on_cmd(&wire::encode(&cmd(seq, *t)), *t + 0.005, *t + 0.005);
            *t += 0.0625;
        }
    };
    let silence = |core: &mut VehicleCore, t: &mut f64| {
        let end = *t + SILENCE_S;
        while *t < end {
            core.frame_sent(*t, *t, *t);
            core.poll(*t, true);
            *t += 0.0625;
        }
    };
    answer(&mut core, &mut t);
    core.on_cmd(&wire::encode(&cmd(u64::MAX, t)), t, t);
    silence(&mut core, &mut t);
    answer(&mut core, &mut t);
    silence(&mut core, &mut t);
    core.trace_labels()
}

fn cmd(seq: u64, t: f64) -> Cmd {
    Cmd {
        schema: 1,
        t,
        seq,
        yaw_rate: -0.2,
        pan_rate: 0.05,
        tilt_rate: 0.0,
        mode: wire::Mode::J1,
        valid_ms: VALID_MS,
        station: "ground".to_owned(),
        term: 1,
    }
}

/// Play the sequence as the station for vehicle `id` (its frames through
/// `session`), bounded by `limit` in all.
async fn play(session: &zenoh::Session, keys: &Keys, id: &str, limit: Duration) {
    let frames = session
        .declare_subscriber(keys.pixels(id))
        .with(zenoh::handlers::FifoChannel::new(4096))
        .await
        .unwrap();
    let deadline = Instant::now() + limit;
    let answer = |n: u32| {
        let frames = &frames;
        async move {
            let mut done = 0;
            while done < n && Instant::now() < deadline {
                match tokio::time::timeout(Duration::from_millis(200), frames.recv_async()).await {
                    Ok(Ok(sample)) => {
                        let Ok(px) = wire::decode_pixels(&sample.payload().to_bytes()) else {
                            continue;
                        };
                        session
                            .put(keys.cmd(id), wire::encode(&cmd(px.seq, px.t)))
                            .await
                            .unwrap();
                        done += 1;
                    }
                    Ok(Err(_)) => break,
                    Err(_) => {}
                }
            }
            assert_eq!(done, n, "{id}: only {done} frames to answer within {limit:?}");
        }
    };
    let silence = || async {
        tokio::time::sleep(Duration::from_secs_f64(SILENCE_S)).await;
        while let Ok(Some(_)) = frames.try_recv() {}
    };
    // Frames queued before the sequence starts are not answered.
    while let Ok(Some(_)) = frames.try_recv() {}
    answer(ANSWERS).await;
    session
        .put(keys.cmd(id), wire::encode(&cmd(u64::MAX, 1.0)))
        .await
        .unwrap();
    silence().await;
    answer(ANSWERS).await;
    silence().await;
}

fn expected() -> Vec<String> {
    let r = reference();
    assert_eq!(
        r,
        [
            "applied",
            "refused:not_an_answer",
            "failsafe",
            "loiter",
            "resumed",
            "applied",
            "failsafe",
            "loiter"
        ],
        "the core's own decisions"
    );
    r
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_simulated_vehicle_makes_the_cores_failsafe_decisions() {
    use keepsight::vehicle::simulated::{self, VehicleConfig};
    let prefix = unique_prefix("vcore-sim");
    let keys = Keys::new(&prefix).unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let session = SessionParams::listening_on(&endpoint).open().await.unwrap();
    let states = session
        .declare_subscriber(keys.state("vs1"))
        .with(zenoh::handlers::FifoChannel::new(16384))
        .await
        .unwrap();
    let mut v = VehicleConfig::new("vs1", "static", &endpoint);
    v.prefix = prefix.clone();
    v.duration_s = Some(30.0);
    v.wait_for_station_s = 0.0;
    // No failsafe before the sequence's first command.
    v.startup_grace_s = 30.0;
    let (stop_tx, stop) = tokio::sync::watch::channel(false);
    let task = tokio::spawn(simulated::run(v, stop));
    play(&session, &keys, "vs1", Duration::from_secs(20)).await;
    stop_tx.send(true).unwrap();
    let r = tokio::time::timeout(Duration::from_secs(20), task)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(r.decisions, expected(), "{r:?}");
    assert_eq!((r.failsafe_entries, r.refused_cmds), (2, 1), "{r:?}");
    // It flew them: `state.failsafe` rose twice, and the loiter is the
    // clockwise turn (positive roll) at its end.
    let mut flags = Vec::new();
    let mut last_roll = 0.0;
    while let Ok(Some(s)) = states.try_recv() {
        let s = wire::decode_state(&s.payload().to_bytes()).unwrap();
        if flags.last() != Some(&s.failsafe) {
            flags.push(s.failsafe);
        }
        last_roll = s.roll;
    }
    assert_eq!(
        flags.iter().filter(|f| **f == Some(true)).count(),
        2,
        "failsafe flags {flags:?}"
    );
    assert!(last_roll > 0.1, "the loiter is not a right turn: roll {last_roll}");
    session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bench_vehicles_make_the_cores_failsafe_decisions() {
    let prefix = unique_prefix("vcore-bench");
    let keys = Keys::new(&prefix).unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let session = SessionParams::listening_on(&endpoint).open().await.unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["bench", "vehicles", "--connect", &endpoint, "--prefix", &prefix])
        .args(["--vehicles", "1", "--warmup", "0", "--steady", "60", "--grace", "30"])
        .args(["--max-seconds", "40"])
        .env_remove("ZENOH_CONFIG")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    play(&session, &keys, "v0", Duration::from_secs(25)).await;
    if let Some(stdin) = child.stdin.as_mut() {
        std::io::Write::write_all(stdin, b"stop\n").unwrap();
    }
    // Its stdout: the phase lines, then the report as the last line.
    let end = Instant::now() + Duration::from_secs(20);
    while child.try_wait().unwrap().is_none() {
        assert!(Instant::now() < end, "bench vehicles still running");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut text = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut().unwrap(), &mut text).unwrap();
    let out: serde_json::Value = serde_json::from_str(text.lines().last().unwrap_or("")).unwrap();
    let v = &out["per_vehicle"][0];
    let decisions: Vec<String> = serde_json::from_value(v["decisions"].clone()).unwrap();
    assert_eq!(decisions, expected(), "{v}");
    assert_eq!(v["failsafe_at"].as_array().map(Vec::len), Some(2), "{v}");
    assert_eq!(v["refused"]["not_an_answer"], 1, "{v}");
    session.close().await.unwrap();
}

#[cfg(feature = "onboard")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_onboard_bridge_makes_the_cores_failsafe_decisions() {
    let test = "vehicle::the_onboard_bridge_makes_the_cores_failsafe_decisions";
    if skip::without_python(test, &["pymavlink"]) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (keys, session, b) = ardupilot_setup("vcore-onb", "vb1", dir.path()).await;
    let mut kids = Children(Vec::new());
    kids.0.push(spawn_bridge(&b, 14.0));
    tokio::time::sleep(Duration::from_millis(1000)).await;
    kids.0.push(spawn_fake(&b, 13.0, &["--autopilot", "ardupilot"]));
    play(&session, &keys, "vb1", Duration::from_secs(11)).await;
    let rep = report(json_output(&mut kids.0[0], Duration::from_secs(40)).await);
    let fake = json_output(&mut kids.0[1], Duration::from_secs(40)).await;
    assert_eq!(rep.decisions, expected(), "{rep:?}");
    assert_eq!((rep.loiter_requests, rep.refused_cmds), (2, 1), "{rep:?}");
    // The autopilot got both loiter requests (DO_REPOSITION keeps GUIDED,
    // so the bridge could take control back in between).
    let asked = fake["loiter_requests"].as_array().map_or(0, Vec::len);
    assert_eq!(asked, 2, "{fake}");
    session.close().await.unwrap();
}
