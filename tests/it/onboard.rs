//! The onboard bridge against a MAVLink peer keepsight did not
//! write: `tests/py/fake_autopilot.py` (pymavlink) simulates the autopilot,
//! the gimbal and the detector; `keepsight onboard` runs as a real process;
//! the station is `keepsight serve` (the end-to-end test) or a Zenoh session
//! of the test that plays it (the safety tests). Loopback only, free ports,
//! multicast scouting off, a unique prefix per test, every wait bounded.

use crate::bus::unique_prefix;
use keepsight::bus::keys::Keys;
use keepsight::bus::session::{SessionParams, free_loopback_endpoint};
use keepsight::bus::wire::{self, Cmd};
use keepsight::onboard::OnboardReport;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Child processes killed when the guard drops, whatever happens.
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

fn unix_now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_secs_f64()
}

/// One bridge's ports and config file.
struct Bridge {
    id: String,
    mav_port: u16,
    det_port: u16,
    config: PathBuf,
}

fn bridge_config(dir: &Path, id: &str, prefix: &str, endpoint: &str, extra: &str) -> Bridge {
    let (mav_port, det_port) = (free_udp_port(), free_udp_port());
    let config = dir.join(format!("{id}.toml"));
    std::fs::write(
        &config,
        format!(
            "id = \"{id}\"\nprefix = \"{prefix}\"\nmavlink = \"udpin:127.0.0.1:{mav_port}\"\n{extra}\n\
             [detector]\nbind = \"127.0.0.1:{det_port}\"\n\
             [zenoh]\nlisten = []\nconnect = [\"{endpoint}\"]\nuse_env = false\n"
        ),
    )
    .unwrap();
    Bridge {
        id: id.to_owned(),
        mav_port,
        det_port,
        config,
    }
}

fn spawn_bridge(b: &Bridge, seconds: f64) -> Child {
    Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["onboard", "--json", "--duration", &seconds.to_string(), "--config"])
        .arg(&b.config)
        .env_remove("ZENOH_CONFIG")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn spawn_fake(b: &Bridge, seconds: f64, args: &[&str]) -> Child {
    Command::new("python3")
        .arg(crate::util::root().join("tests/py/fake_autopilot.py"))
        .args(["--bridge", &format!("127.0.0.1:{}", b.mav_port)])
        .args(["--detector", &format!("127.0.0.1:{}", b.det_port)])
        .args(["--duration", &seconds.to_string()])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("python3 with pymavlink (tests/requirements.txt)")
}

/// Wait, at most `limit`, for a child; its stdout parsed as one JSON object.
async fn json_output(child: &mut Child, limit: Duration) -> serde_json::Value {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut out = String::new();
            if let Some(s) = child.stdout.as_mut() {
                std::io::Read::read_to_string(s, &mut out).unwrap();
            }
            assert!(status.success(), "child failed: {status}; stdout {out}");
            return serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
        }
        assert!(start.elapsed() < limit, "child still running after {limit:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn report(v: serde_json::Value) -> OnboardReport {
    serde_json::from_value(v.clone()).unwrap_or_else(|e| panic!("{e}: {v}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_loop_closes_through_a_pymavlink_autopilot_the_bridge_and_keepsight_serve() {
    let prefix = unique_prefix("onb");
    let endpoint = free_loopback_endpoint().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let station = dir.path().join("station.toml");
    std::fs::write(
        &station,
        format!("name = \"onb\"\nprefix = \"{prefix}\"\n[zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n"),
    )
    .unwrap();
    let b = bridge_config(dir.path(), "real1", &prefix, &endpoint, "");
    let mut kids = Children(vec![
        Command::new(env!("CARGO_BIN_EXE_keepsight"))
            .args(["serve", "--headless", "--no-record", "--config"])
            .arg(&station)
            .env_remove("ZENOH_CONFIG")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    ]);
    kids.0.push(spawn_bridge(&b, 48.0));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    kids.0.push(spawn_fake(&b, 42.0, &["--target-velocity", "1.0", "0.5"]));
    let fake = json_output(&mut kids.0[2], Duration::from_secs(60)).await;
    let bridge = report(json_output(&mut kids.0[1], Duration::from_secs(20)).await);
    eprintln!("fake autopilot: {fake}\nbridge: {bridge:?}");

    // The loop closed: the station answered the bridge's frames, and the
    // bridge streamed setpoints that the autopilot applied.
    assert!(bridge.frames >= 500, "{bridge:?}");
    assert!(bridge.states >= 1500, "{bridge:?}");
    assert!(bridge.commands as f64 >= 0.8 * bridge.frames as f64, "{bridge:?}");
    assert_eq!(bridge.rejected_cmds, 0);
    assert!(fake["attitude_setpoints"].as_u64().unwrap() >= 500, "{fake}");
    assert!(fake["gimbal_setpoints"].as_u64().unwrap() >= 500, "{fake}");
    assert!(fake["interval_requests"].as_u64().unwrap() >= 5, "{fake}");
    // Detections kept coming though a second, more distant box was in view.
    assert!(bridge.detections as f64 >= 0.9 * bridge.frames as f64, "{bridge:?}");
    // The UAV circled the target (clockwise), within R_M = 100 m throughout.
    let swept = fake["swept_rad"].as_f64().unwrap();
    assert!(swept >= 2.0 * std::f64::consts::PI, "swept {swept} rad");
    let max_r = fake["range_max"].as_f64().unwrap();
    assert!(max_r < 100.0, "max range {max_r} m");
    assert!(fake["max_abs_roll_sp"].as_f64().unwrap() <= 0.7 + 1e-6, "{fake}");
    assert_eq!(fake["loiter_requests"].as_array().unwrap().len(), 0, "{fake}");
}

/// Setpoints reached the autopilot within the limits while commands came
/// (half of them beyond the limits: clipped and counted), then exactly one
/// loiter request, `valid_ms` after the last command and within one
/// setpoint period more, and no setpoint after it.
#[track_caller]
fn commanded_then_loitering(fake: &serde_json::Value, rep: &OnboardReport, last_sent: f64, loiter_mode: &str) {
    // 3 s of commands at 10 Hz: about 30 setpoints of each kind.
    assert!(fake["attitude_setpoints"].as_u64().unwrap() >= 20, "{fake}");
    assert!(fake["gimbal_setpoints"].as_u64().unwrap() >= 20, "{fake}");
    assert!(fake["max_abs_roll_sp"].as_f64().unwrap() <= 0.7 + 1e-6, "{fake}");
    assert!(fake["max_abs_gimbal_rate"].as_f64().unwrap() <= 1.5 + 1e-6, "{fake}");
    assert!(rep.clips.yaw_rate >= 20 && rep.clips.pan_rate >= 20, "{rep:?}");
    let loiters = fake["loiter_requests"].as_array().unwrap();
    assert_eq!(loiters.len(), 1, "{fake}");
    assert_eq!(rep.loiter_requests, 1);
    assert_eq!(fake["final_mode"], loiter_mode, "{fake}");
    let after = loiters[0].as_f64().unwrap() - last_sent;
    eprintln!("{}: loiter request {after:.3} s after the last command", rep.id);
    // valid_ms (0.5 s) plus one setpoint period (100 ms), plus 30 ms for the
    // loopback hops and the fake autopilot's 10 ms loop.
    assert!(
        (0.5 - 0.02..=0.5 + 0.1 + 0.03).contains(&after),
        "loiter {after} s after the last command"
    );
    assert_eq!(fake["setpoints_after_loiter"], 0, "{fake}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn setpoints_flow_only_armed_in_mode_and_a_loiter_follows_lost_commands() {
    let prefix = unique_prefix("onbs");
    let keys = Keys::new(&prefix).unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let session = SessionParams::listening_on(&endpoint).open().await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let key = "5a".repeat(32);
    // 10 Hz setpoints: one period (100 ms) is the slack the loiter rule allows.
    let rate = "setpoint_rate_hz = 10.0\n";
    let disarmed = bridge_config(dir.path(), "disarmed", &prefix, &endpoint, rate);
    let wrong_mode = bridge_config(dir.path(), "wrongmode", &prefix, &endpoint, rate);
    let signed = bridge_config(
        dir.path(),
        "signed",
        &prefix,
        &endpoint,
        &format!("{rate}[signing]\nkey_hex = \"{key}\"\nlink_id = 3\n"),
    );
    // A signing bridge and an autopilot that does not sign.
    let unsigned_peer = bridge_config(
        dir.path(),
        "unsignedpeer",
        &prefix,
        &endpoint,
        &format!("{rate}[signing]\nkey_hex = \"{key}\"\nlink_id = 4\n"),
    );
    let ardu = bridge_config(
        dir.path(),
        "ardu",
        &prefix,
        &endpoint,
        &format!("{rate}autopilot = \"ardupilot\"\ncommand_mode = \"GUIDED\"\n"),
    );
    let states = session
        .declare_subscriber(keys.state("disarmed"))
        .with(zenoh::handlers::FifoChannel::new(4096))
        .await
        .unwrap();
    let pixels = session
        .declare_subscriber(keys.pixels("disarmed"))
        .with(zenoh::handlers::FifoChannel::new(4096))
        .await
        .unwrap();
    let mut kids = Children(Vec::new());
    for b in [&disarmed, &wrong_mode, &signed, &unsigned_peer, &ardu] {
        kids.0.push(spawn_bridge(b, 12.0));
    }
    tokio::time::sleep(Duration::from_millis(1500)).await;
    kids.0.push(spawn_fake(&disarmed, 8.0, &["--disarmed"]));
    kids.0.push(spawn_fake(&wrong_mode, 8.0, &["--mode", "POSCTL"]));
    kids.0.push(spawn_fake(&signed, 8.0, &["--signing-key", &key]));
    kids.0.push(spawn_fake(&unsigned_peer, 8.0, &[]));
    kids.0.push(spawn_fake(&ardu, 8.0, &["--autopilot", "ardupilot"]));

    // Play the station: for 3 s, answer every frame each bridge sends
    // (the bridge applies only answers to its own frames, `bus::gate`),
    // every other answer beyond the bridge's limits; then silence.
    let bridges = [&disarmed, &wrong_mode, &signed, &unsigned_peer, &ardu];
    let mut frames = Vec::new();
    for b in bridges {
        frames.push(
            session
                .declare_subscriber(keys.pixels(&b.id))
                .with(zenoh::handlers::FifoChannel::new(4096))
                .await
                .unwrap(),
        );
    }
    tokio::time::sleep(Duration::from_millis(1500)).await;
    for f in &frames {
        while let Ok(Some(_)) = f.try_recv() {}
    }
    let mut last_sent = 0.0;
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        for (b, f) in bridges.iter().zip(&frames) {
            while let Ok(Some(sample)) = f.try_recv() {
                let Ok(px) = wire::decode_pixels(&sample.payload().to_bytes()) else {
                    continue;
                };
                let wild = px.seq % 2 == 0;
                let cmd = Cmd {
                    schema: 1,
                    t: px.t,
                    seq: px.seq,
                    yaw_rate: if wild { -3.0 } else { -0.2 },
                    pan_rate: if wild { 2.5 } else { 0.1 },
                    tilt_rate: 0.0,
                    mode: "J1".to_owned(),
                    valid_ms: 500,
                    station: "ground".to_owned(),
                    term: 1,
                };
                session.put(keys.cmd(&b.id), wire::encode(&cmd)).await.unwrap();
                last_sent = unix_now();
            }
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // The bridge that ignores its unsigned autopilot sends no frame, so
    // nothing answers it: it still hears commands, which it refuses.
    for _ in 0..48 {
        let cmd = Cmd {
            schema: 1,
            t: 1.0,
            seq: 1,
            yaw_rate: -0.2,
            pan_rate: 0.1,
            tilt_rate: 0.0,
            mode: "J1".to_owned(),
            valid_ms: 500,
            station: "ground".to_owned(),
            term: 1,
        };
        session
            .put(keys.cmd(&unsigned_peer.id), wire::encode(&cmd))
            .await
            .unwrap();
    }

    let mut out = Vec::new();
    for i in 5..10 {
        out.push(json_output(&mut kids.0[i], Duration::from_secs(30)).await);
    }
    let mut reports = Vec::new();
    for i in 0..5 {
        reports.push(report(json_output(&mut kids.0[i], Duration::from_secs(30)).await));
    }
    eprintln!("fakes: {out:?}\nbridges: {reports:?}");

    // Disarmed, or armed in another mode: the bridge heard the autopilot and
    // the commands, and sent no setpoint and no loiter request.
    for (fake, rep) in out.iter().zip(&reports).take(2) {
        assert!(rep.states > 100 && rep.commands >= 40, "{rep:?}");
        assert_eq!(
            rep.attitude_setpoints + rep.gimbal_setpoints + rep.loiter_requests,
            0,
            "{rep:?}"
        );
        assert_eq!(fake["attitude_setpoints"], 0, "{fake}");
        assert_eq!(fake["gimbal_setpoints"], 0, "{fake}");
        assert!(fake["loiter_requests"].as_array().unwrap().is_empty(), "{fake}");
    }

    // Armed in OFFBOARD, signed both ways: setpoints flowed, within limits,
    // the clips counted; one loiter request after valid_ms, none before, and
    // no setpoint after it.
    let (fake, rep) = (&out[2], &reports[2]);
    assert!(fake["signed_ok"].as_u64().unwrap() > 40, "{fake}");
    assert_eq!(fake["signature_rejects"], 0, "{fake}");
    assert!(rep.states > 100, "the bridge accepted the signed telemetry: {rep:?}");
    commanded_then_loitering(fake, rep, last_sent, "AUTO.LOITER");
    // The same for ArduPlane in GUIDED, which is asked for LOITER.
    commanded_then_loitering(&out[4], &reports[4], last_sent, "LOITER");

    // A signing bridge ignores an autopilot that does not sign: no state,
    // no setpoint, whatever the station says.
    let (fake, rep) = (&out[3], &reports[3]);
    assert!(rep.commands + rep.refused_cmds >= 40, "{rep:?}");
    assert_eq!(rep.states + rep.attitude_setpoints + rep.loiter_requests, 0, "{rep:?}");
    assert!(
        fake["bad_messages"].as_u64().unwrap() == 0 && fake["attitude_setpoints"] == 0,
        "{fake}"
    );

    // The telemetry of the uncommanded (disarmed) aircraft, in keepsight's
    // frames: heading north is ENU yaw pi/2,
    // the camera out of the right wing is pan -pi/2, at (-85, 0) m, 50 m up.
    let first = wire::decode_state(&states.recv_async().await.unwrap().payload().to_bytes()).unwrap();
    let near = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol;
    assert!(near(first.yaw, std::f64::consts::FRAC_PI_2, 0.05), "{first:?}");
    assert!(near(first.pan, -std::f64::consts::FRAC_PI_2, 0.05), "{first:?}");
    assert!(near(first.tilt, -(50f64 / 85.0).atan(), 0.02), "{first:?}");
    assert!(near(first.altitude, 50.0, 0.01), "{first:?}");
    assert!(
        near(first.x.unwrap(), -85.0, 8.0) && near(first.y.unwrap(), 0.0, 25.0),
        "{first:?}"
    );
    // Frames are stamped on the autopilot's clock (its boot time, 1000 s and
    // more), within a state period or two of the states around them.
    let px = wire::decode_pixels(&pixels.recv_async().await.unwrap().payload().to_bytes()).unwrap();
    // Its first frame, 0.5 s (8 m north) after the start, with the gimbal
    // still aimed at the target's start: seen 8 m towards the tail, which is
    // the image's right (u = 700 x 8 / 99 = 57 px), on the centre line.
    let (u, v) = (px.u.unwrap(), px.v.unwrap());
    assert!(px.detected && (40.0..75.0).contains(&u) && v.abs() < 5.0, "{px:?}");
    let mut state_ts = vec![first.t];
    while let Ok(Some(s)) = states.try_recv() {
        state_ts.push(wire::decode_state(&s.payload().to_bytes()).unwrap().t);
    }
    assert!(px.t > 1000.0, "{px:?}");
    let gap = state_ts.iter().map(|t| (t - px.t).abs()).fold(f64::INFINITY, f64::min);
    assert!(gap < 0.05, "frame at {} s, nearest state {gap} s away", px.t);
    session.close().await.unwrap();
}
