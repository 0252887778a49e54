//! The onboard bridge against a MAVLink peer keepsight did not
//! write: `tests/py/fake_autopilot.py` (pymavlink) simulates the autopilot,
//! the gimbal, a tracking camera and the detector; `keepsight onboard` runs
//! as a real process; the station is `keepsight serve` (the end-to-end
//! tests) or a Zenoh session of the test that plays it. With `--strict` the
//! double enforces what PX4's and ArduPilot's sources say (its docstring
//! names the rule and the source file of each: G1-G4 gimbal, L1-L2 loiter,
//! A1-A3 guidance, I1 message intervals, T1 TIMESYNC); what it checks that keepsight's own code
//! could not is that the bridge speaks the firmware's protocol as the
//! firmware reads it (pymavlink packs and parses every message). Loopback
//! only, free ports, multicast scouting off, a unique prefix per test, every
//! wait bounded.

use crate::util::net::{free_udp_port, unique_prefix};
use crate::util::process::Children;
use crate::util::skip;
use keepsight::onboard::OnboardReport;
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::wire::keys::Keys;
use keepsight::wire::{self, Cmd};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

fn unix_now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_secs_f64()
}

/// One bridge's ports and config file.
pub struct Bridge {
    id: String,
    mav_port: u16,
    det_port: u16,
    config: PathBuf,
}

pub fn bridge_config(dir: &Path, id: &str, prefix: &str, endpoint: &str, extra: &str) -> Bridge {
    bridge_config_to(dir, id, prefix, &[endpoint], extra)
}

/// A test's own corner of Zenoh: a fresh prefix and its keys, a free
/// loopback endpoint and a session listening on it (the station's side).
pub struct Loopback {
    pub prefix: String,
    pub keys: Keys,
    pub endpoint: String,
    pub session: zenoh::Session,
}

/// [`Loopback`] for prefix tag `tag`.
pub async fn loopback(tag: &str) -> Loopback {
    let prefix = unique_prefix(tag);
    let keys = Keys::new(&prefix).unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let session = SessionParams::listening_on(&endpoint).open().await.unwrap();
    Loopback {
        prefix,
        keys,
        endpoint,
        session,
    }
}

/// A fresh prefix and loopback session, and an ArduPilot (GUIDED) bridge
/// config `id` in `dir` connecting to it: the setup the ArduPlane-rule
/// tests share.
pub async fn ardupilot_setup(tag: &str, id: &str, dir: &Path) -> (Keys, zenoh::Session, Bridge) {
    ardupilot_setup_with(tag, id, dir, "").await
}

/// [`ardupilot_setup`] with `extra` lines at the end of the bridge's config.
pub async fn ardupilot_setup_with(tag: &str, id: &str, dir: &Path, extra: &str) -> (Keys, zenoh::Session, Bridge) {
    let Loopback {
        prefix,
        keys,
        endpoint,
        session,
    } = loopback(tag).await;
    let ardu = format!("autopilot = \"ardupilot\"\ncommand_mode = \"GUIDED\"\n{extra}");
    let b = bridge_config(dir, id, &prefix, &endpoint, &ardu);
    (keys, session, b)
}

/// A bridge config connecting to every one of `endpoints`.
pub fn bridge_config_to(dir: &Path, id: &str, prefix: &str, endpoints: &[&str], extra: &str) -> Bridge {
    let connect = endpoints
        .iter()
        .map(|e| format!("\"{e}\""))
        .collect::<Vec<_>>()
        .join(", ");
    let (mav_port, det_port) = (free_udp_port(), free_udp_port());
    let config = dir.join(format!("{id}.toml"));
    std::fs::write(
        &config,
        format!(
            "id = \"{id}\"\nprefix = \"{prefix}\"\nmavlink = \"udpin:127.0.0.1:{mav_port}\"\n{extra}\n\
             [detector]\nbind = \"127.0.0.1:{det_port}\"\n\
             [zenoh]\nlisten = []\nconnect = [{connect}]\nuse_env = false\n"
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

pub fn spawn_bridge(b: &Bridge, seconds: f64) -> Child {
    Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["onboard", "--json", "--duration", &seconds.to_string(), "--config"])
        .arg(&b.config)
        .env_remove("ZENOH_CONFIG")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

pub fn spawn_fake(b: &Bridge, seconds: f64, args: &[&str]) -> Child {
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

/// A `keepsight serve` station on `endpoint` with its dashboard on `http`
/// (headless when `None`).
pub fn spawn_station(dir: &Path, prefix: &str, endpoint: &str, http: Option<&str>) -> Child {
    let station = dir.join("station.toml");
    let dashboard = http.map_or(String::new(), |h| format!("[dashboard]\nbind = \"{h}\"\n"));
    std::fs::write(
        &station,
        format!(
            "name = \"onb\"\nprefix = \"{prefix}\"\n{dashboard}[zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n"
        ),
    )
    .unwrap();
    let mut c = Command::new(env!("CARGO_BIN_EXE_keepsight"));
    c.args(["serve", "--no-record"]);
    if http.is_none() {
        c.arg("--headless");
    }
    c.arg("--config")
        .arg(&station)
        .env_remove("ZENOH_CONFIG")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Play the station for `seconds`: answer every frame each bridge sends
/// (the bridge applies only answers to its own frames, `vehicle::gate`) with a
/// turn at `yaw_rate` and a pan at `pan_rate`, valid 500 ms.
pub async fn command_for(
    session: &zenoh::Session,
    keys: &Keys,
    ids: &[&str],
    seconds: f64,
    yaw_rate: f64,
    pan_rate: f64,
) {
    let mut frames = Vec::new();
    for id in ids {
        frames.push(
            session
                .declare_subscriber(keys.pixels(id))
                .with(zenoh::handlers::FifoChannel::new(4096))
                .await
                .unwrap(),
        );
    }
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < until {
        for (id, f) in ids.iter().zip(&frames) {
            while let Ok(Some(sample)) = f.try_recv() {
                let Ok(px) = wire::decode_pixels(&sample.payload().to_bytes()) else {
                    continue;
                };
                let cmd = Cmd {
                    schema: 1,
                    t: px.t,
                    seq: px.seq,
                    yaw_rate,
                    pan_rate,
                    tilt_rate: 0.0,
                    mode: keepsight::wire::Mode::J1,
                    valid_ms: 500,
                    station: "ground".to_owned(),
                    term: 1,
                };
                session.put(keys.cmd(id), wire::encode(&cmd)).await.unwrap();
            }
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Wait, at most `limit`, for a child; its stdout parsed as one JSON object.
pub async fn json_output(child: &mut Child, limit: Duration) -> serde_json::Value {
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

pub fn report(v: serde_json::Value) -> OnboardReport {
    serde_json::from_value(v.clone()).unwrap_or_else(|e| panic!("{e}: {v}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_loop_closes_through_a_pymavlink_autopilot_the_bridge_and_keepsight_serve() {
    if skip::without_python(
        "onboard::the_loop_closes_through_a_pymavlink_autopilot_the_bridge_and_keepsight_serve",
        &["pymavlink"],
    ) {
        return;
    }
    let prefix = unique_prefix("onb");
    let endpoint = free_loopback_endpoint().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let b = bridge_config(dir.path(), "real1", &prefix, &endpoint, "");
    let mut kids = Children(vec![spawn_station(dir.path(), &prefix, &endpoint, None)]);
    kids.0.push(spawn_bridge(&b, 48.0));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    // The strict PX4: the gimbal moves only for its primary controller.
    kids.0
        .push(spawn_fake(&b, 42.0, &["--strict", "--target-velocity", "1.0", "0.5"]));
    let fake = json_output(&mut kids.0[2], Duration::from_secs(60)).await;
    let bridge = report(json_output(&mut kids.0[1], Duration::from_secs(20)).await);
    eprintln!("fake autopilot: {fake}\nbridge: {bridge:?}");

    // The loop closed: the station answered the bridge's frames, and the
    // bridge streamed setpoints that the autopilot applied.
    assert!(bridge.frames >= 500, "{bridge:?}");
    assert!(bridge.states >= 1500, "{bridge:?}");
    assert!(bridge.commands as f64 >= 0.8 * bridge.frames as f64, "{bridge:?}");
    assert_eq!(bridge.rejected_cmds, 0);
    assert!(steering(&fake) >= 500, "{fake}");
    assert_eq!(fake["attitude_setpoints"], 0, "PX4: no attitude offboard: {fake}");
    assert!(fake["gimbal_setpoints"].as_u64().unwrap() >= 500, "{fake}");
    assert_eq!(fake["gimbal_ignored"], 0, "{fake}");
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

/// The steering setpoints the double flew: attitude targets (ArduPlane) and
/// path targets PX4 used (in OFFBOARD; the rest only kept it available).
pub fn steering(fake: &serde_json::Value) -> u64 {
    let n = |k: &str| fake[k].as_u64().unwrap_or(0);
    n("attitude_setpoints") + n("position_setpoints") - n("keepalive_setpoints")
}

/// Setpoints reached the autopilot within the limits while commands came
/// (half of them beyond the limits: clipped and counted), then exactly one
/// loiter request, `valid_ms` after the last command and within one
/// setpoint period more, and no setpoint after it.
#[track_caller]
fn commanded_then_loitering(fake: &serde_json::Value, rep: &OnboardReport, last_sent: f64, loiter_mode: &str) {
    // 3 s of commands at 10 Hz: about 30 setpoints of each kind.
    assert!(steering(fake) >= 20, "{fake}");
    assert!(fake["gimbal_setpoints"].as_u64().unwrap() >= 20, "{fake}");
    assert!(fake["max_abs_roll_sp"].as_f64().unwrap() <= 0.7 + 1e-6, "{fake}");
    assert!(fake["max_abs_gimbal_rate"].as_f64().unwrap() <= 1.5 + 1e-6, "{fake}");
    // Every other answer was beyond the limits the bridge announces: its
    // gate refused each whole (`beyond_limits`), so none reached a setpoint
    // to be clipped.
    assert!(rep.refused_cmds >= 20, "{rep:?}");
    assert_eq!((rep.clips.yaw_rate, rep.clips.pan_rate), (0, 0), "{rep:?}");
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
    if skip::without_python(
        "onboard::setpoints_flow_only_armed_in_mode_and_a_loiter_follows_lost_commands",
        &["pymavlink"],
    ) {
        return;
    }
    let Loopback {
        prefix,
        keys,
        endpoint,
        session,
    } = loopback("onbs").await;
    let dir = tempfile::tempdir().unwrap();
    let key = "5a".repeat(32);
    // 10 Hz setpoints: one period (100 ms) is the slack the loiter rule allows.
    let rate = "setpoint_rate_hz = 10.0\n";
    // Rates unlike the defaults, which its states must announce.
    let disarmed = bridge_config(
        dir.path(),
        "disarmed",
        &prefix,
        &endpoint,
        &format!("{rate}[limits]\nyaw_rate_max = 0.42\npan_rate_max = 1.1\ntilt_rate_max = 0.9\n"),
    );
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
    // (the bridge applies only answers to its own frames, `vehicle::gate`),
    // every other answer beyond the bridge's limits (which its gate
    // refuses); then silence.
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
    // When each bridge got its last admissible command (its loiter is
    // timed from it).
    let mut last_sent = [0.0; 5];
    // Until each bridge with frames has 45 answers (3 s at 16 Hz on an idle
    // machine): a count, not a wall-clock window, since a loaded machine
    // slows the autopilots' frames. At most 4.5 s, so the autopilots (8 s)
    // still see the loiter after the last command.
    let mut answered = [0u32; 5];
    let until = Instant::now() + Duration::from_millis(4500);
    let enough = |a: &[u32; 5]| [0, 1, 2, 4].iter().all(|&i| a[i] >= 45);
    while Instant::now() < until && !enough(&answered) {
        for (i, (b, f)) in bridges.iter().zip(&frames).enumerate() {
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
                    mode: keepsight::wire::Mode::J1,
                    valid_ms: 500,
                    station: "ground".to_owned(),
                    term: 1,
                };
                session.put(keys.cmd(&b.id), wire::encode(&cmd)).await.unwrap();
                if !wild {
                    last_sent[i] = unix_now();
                }
                answered[i] += 1;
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
            mode: keepsight::wire::Mode::J1,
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
    // (About half the commands are applied: the others, beyond the
    // bridge's limits, its gate refuses.)
    for (fake, rep) in out.iter().zip(&reports).take(2) {
        assert!(
            rep.states > 100 && rep.commands >= 20 && rep.commands + rep.refused_cmds >= 40,
            "{rep:?}"
        );
        assert_eq!(
            rep.attitude_setpoints + rep.position_setpoints + rep.gimbal_setpoints + rep.loiter_requests,
            0,
            "{rep:?}"
        );
        assert_eq!(fake["attitude_setpoints"], 0, "{fake}");
        assert_eq!(fake["position_setpoints"], 0, "{fake}");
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
    commanded_then_loitering(fake, rep, last_sent[2], "AUTO.LOITER");
    // The same for ArduPlane in GUIDED, whose loiter around the target
    // (DO_REPOSITION) keeps it in GUIDED.
    commanded_then_loitering(&out[4], &reports[4], last_sent[4], "GUIDED");

    // A signing bridge ignores an autopilot that does not sign: no state,
    // no setpoint, whatever the station says.
    let (fake, rep) = (&out[3], &reports[3]);
    assert!(rep.commands + rep.refused_cmds >= 40, "{rep:?}");
    assert_eq!(
        rep.states + rep.attitude_setpoints + rep.position_setpoints + rep.loiter_requests,
        0,
        "{rep:?}"
    );
    assert!(
        fake["bad_messages"].as_u64().unwrap() == 0 && steering(fake) == 0,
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
    // The rates its gate admits, announced as the simulated vehicle does,
    // so a station can see what would be refused.
    assert_eq!(first.rate_limits, Some([0.42, 1.1, 0.9]), "{first:?}");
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

/// A bridge's `state` messages as they arrive: subscribe before the bridge starts.
pub async fn state_sub(
    session: &zenoh::Session,
    keys: &Keys,
    id: &str,
) -> zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>> {
    session
        .declare_subscriber(keys.state(id))
        .with(zenoh::handlers::FifoChannel::new(16384))
        .await
        .unwrap()
}

pub fn drain_states(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> Vec<wire::State> {
    let mut out = Vec::new();
    while let Ok(Some(s)) = sub.try_recv() {
        out.push(wire::decode_state(&s.payload().to_bytes()).unwrap());
    }
    out
}

/// L1/L2 (PX4 navigator_main.cpp DO_ORBIT; ArduPlane GCS_Mavlink.cpp
/// DO_REPOSITION): when commands stop, each autopilot is told to circle the
/// bridge's own estimate of the (still) target at R_d = 70 m, clockwise.
/// Tolerance: the centre within 6 m of the truth (the pixel is exact; the
/// error is the capture-to-attitude skew of up to one 20 ms ATTITUDE period
/// at 16 m/s and 0.4 rad/s of gimbal and turn, a few metres at 90 m range),
/// the radius exactly 70 m; 12 s later the aircraft flies within 15 m of
/// that circle on average.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_lost_command_loiter_circles_the_target_estimate_at_r_d() {
    if skip::without_python(
        "onboard::the_lost_command_loiter_circles_the_target_estimate_at_r_d",
        &["pymavlink"],
    ) {
        return;
    }
    let Loopback {
        prefix,
        keys,
        endpoint,
        session,
    } = loopback("onbl").await;
    let dir = tempfile::tempdir().unwrap();
    let px4 = bridge_config(dir.path(), "lpx4", &prefix, &endpoint, "");
    let ardu = bridge_config(
        dir.path(),
        "lardu",
        &prefix,
        &endpoint,
        "autopilot = \"ardupilot\"\ncommand_mode = \"GUIDED\"\n",
    );
    let mut kids = Children(vec![spawn_bridge(&px4, 30.0), spawn_bridge(&ardu, 30.0)]);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    kids.0.push(spawn_fake(&px4, 26.0, &["--strict", "--no-distractor"]));
    kids.0.push(spawn_fake(
        &ardu,
        26.0,
        &["--strict", "--autopilot", "ardupilot", "--no-distractor"],
    ));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    // Fly the equilibrium turn for 4 s, the gimbal still: the target stays in view.
    command_for(&session, &keys, &["lpx4", "lardu"], 4.0, -16.0 / 85.0, 0.0).await;
    let fakes = [
        json_output(&mut kids.0[2], Duration::from_secs(40)).await,
        json_output(&mut kids.0[3], Duration::from_secs(40)).await,
    ];
    let reps = [
        report(json_output(&mut kids.0[0], Duration::from_secs(30)).await),
        report(json_output(&mut kids.0[1], Duration::from_secs(30)).await),
    ];
    eprintln!("fakes: {fakes:?}\nbridges: {reps:?}");
    for ((fake, rep), (command, mode)) in fakes
        .iter()
        .zip(&reps)
        .zip([("DO_ORBIT", "AUTO.LOITER"), ("DO_REPOSITION", "GUIDED")])
    {
        assert!(rep.detections >= 40, "{rep:?}");
        assert_eq!(
            (rep.loiter_requests, rep.loiter_centred, rep.loiter_refused),
            (1, 1, 0),
            "{rep:?}"
        );
        let loiters = fake["loiters"].as_array().unwrap();
        assert_eq!(loiters.len(), 1, "{fake}");
        let l = &loiters[0];
        let err = l["centre_error_m"].as_f64().unwrap();
        eprintln!("{}: {command} centred {err:.2} m from the target", rep.id);
        assert_eq!(l["command"], command, "{fake}");
        assert!(err < 6.0, "centre {err} m from the target: {fake}");
        assert!(
            (l["radius"].as_f64().unwrap() - 70.0).abs() < 1e-3 && l["clockwise"] == true,
            "{l}"
        );
        assert_eq!(fake["final_mode"], mode, "{fake}");
        assert_eq!(fake["setpoints_after_loiter"], 0, "{fake}");
        // The aircraft circles the target at R_d.
        let r = fake["loiter_range_mean"].as_f64().unwrap();
        assert!(
            fake["loiter_range_n"].as_u64().unwrap() > 100 && (r - 70.0).abs() < 15.0,
            "{fake}"
        );
    }
    session.close().await.unwrap();
}

/// A2/A3 (ArduPlane GCS_Mavlink.cpp, mode_guided.cpp): in GUIDED the bridge
/// forces only the roll and gives TECS the altitude and airspeed
/// (GUIDED_CHANGE_ALTITUDE, GUIDED_CHANGE_SPEED). A 1 m/s downdraft and a
/// heavier airframe (0.5 m/s^2 more drag at the trim throttle) do not move
/// the aircraft off 50 m and 16 m/s: within 1.5 m and 0.5 m/s while the
/// bridge steers. A bridge forcing pitch and a fixed throttle (as keepsight
/// did) sinks and slows.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arduplane_holds_altitude_and_airspeed_through_its_own_controller() {
    if skip::without_python(
        "onboard::arduplane_holds_altitude_and_airspeed_through_its_own_controller",
        &["pymavlink"],
    ) {
        return;
    }
    let Loopback {
        prefix,
        keys,
        endpoint,
        session,
    } = loopback("onbt").await;
    let dir = tempfile::tempdir().unwrap();
    let ardu = "autopilot = \"ardupilot\"\ncommand_mode = \"GUIDED\"\n";
    let tecs = bridge_config(dir.path(), "tecs", &prefix, &endpoint, ardu);
    let own = bridge_config(
        dir.path(),
        "own",
        &prefix,
        &endpoint,
        &format!("{ardu}[guidance]\nlongitudinal = \"bridge\"\n"),
    );
    let mut kids = Children(vec![spawn_bridge(&tecs, 16.0), spawn_bridge(&own, 16.0)]);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let args = [
        "--strict",
        "--autopilot",
        "ardupilot",
        "--downdraft",
        "1.0",
        "--drag-deficit",
        "0.5",
    ];
    kids.0.push(spawn_fake(&tecs, 12.0, &args));
    kids.0.push(spawn_fake(&own, 12.0, &args));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    command_for(&session, &keys, &["tecs", "own"], 8.0, -0.15, 0.0).await;
    let fakes = [
        json_output(&mut kids.0[2], Duration::from_secs(30)).await,
        json_output(&mut kids.0[3], Duration::from_secs(30)).await,
    ];
    let reps = [
        report(json_output(&mut kids.0[0], Duration::from_secs(30)).await),
        report(json_output(&mut kids.0[1], Duration::from_secs(30)).await),
    ];
    eprintln!("fakes: {fakes:?}\nbridges: {reps:?}");
    let (fake, rep) = (&fakes[0], &reps[0]);
    assert!(
        rep.attitude_setpoints >= 100 && rep.guided_changes >= 10 && rep.guided_refused == 0,
        "{rep:?}"
    );
    assert_eq!(fake["forced_pitch_or_thrust"], 0, "{fake}");
    let changes = fake["guided_changes"].as_array().unwrap();
    let alt = changes.iter().find(|c| c[1] == "altitude").unwrap()[2]
        .as_f64()
        .unwrap();
    let speed = changes.iter().find(|c| c[1] == "speed").unwrap()[2].as_f64().unwrap();
    // The targets are the altitude and airspeed at engagement: the double
    // starts at 50 m and 16 m/s, and its TECS holds them within the bounds
    // below while the downdraft sets in.
    assert!((alt - 50.0).abs() < 1.5 && (speed - 16.0).abs() < 0.5, "{fake}");
    assert!(fake["hold_samples"].as_u64().unwrap() > 200, "{fake}");
    let (h_err, v_err) = (
        fake["alt_err_max"].as_f64().unwrap(),
        fake["airspeed_err_max"].as_f64().unwrap(),
    );
    eprintln!("TECS: altitude within {h_err:.2} m, airspeed within {v_err:.2} m/s");
    assert!(h_err < 1.5 && v_err < 0.5, "{fake}");
    // The bridge's own pitch loop and fixed throttle: off by more.
    let fake = &fakes[1];
    assert!(fake["forced_pitch_or_thrust"].as_u64().unwrap() >= 100, "{fake}");
    let (h_err, v_err) = (
        fake["alt_err_max"].as_f64().unwrap(),
        fake["airspeed_err_max"].as_f64().unwrap(),
    );
    eprintln!("bridge pitch hold: altitude within {h_err:.2} m, airspeed within {v_err:.2} m/s");
    assert!(h_err > 1.5 || v_err > 0.5, "{fake}");
    session.close().await.unwrap();
}

/// The tracking input of the MAVLink camera protocol: a camera component
/// (100) reports CAMERA_TRACKING_IMAGE_STATUS (normalised point, ACTIVE or
/// IDLE), no detector runs, and the loop closes through `keepsight serve`:
/// the UAV circles the moving target within R_M.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pixels_from_camera_tracking_close_the_loop_with_keepsight_serve() {
    if skip::without_python(
        "onboard::pixels_from_camera_tracking_close_the_loop_with_keepsight_serve",
        &["pymavlink"],
    ) {
        return;
    }
    let prefix = unique_prefix("onbc");
    let endpoint = free_loopback_endpoint().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let b = bridge_config(
        dir.path(),
        "cam1",
        &prefix,
        &endpoint,
        // The double's camera reports at capture: no pipeline latency.
        "[tracking]\nsource = \"camera\"\nlatency_ms = 0.0\n",
    );
    let mut kids = Children(vec![spawn_station(dir.path(), &prefix, &endpoint, None)]);
    kids.0.push(spawn_bridge(&b, 44.0));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    kids.0.push(spawn_fake(
        &b,
        40.0,
        &["--strict", "--camera", "--target-velocity", "1.0", "0.5"],
    ));
    let fake = json_output(&mut kids.0[2], Duration::from_secs(60)).await;
    let bridge = report(json_output(&mut kids.0[1], Duration::from_secs(20)).await);
    eprintln!("fake autopilot: {fake}\nbridge: {bridge:?}");
    assert!(
        bridge.camera_frames >= 500 && bridge.frames == bridge.camera_frames,
        "{bridge:?}"
    );
    assert_eq!(bridge.bad_detector_lines, 0);
    assert!(bridge.detections as f64 >= 0.9 * bridge.frames as f64, "{bridge:?}");
    assert!(bridge.commands as f64 >= 0.8 * bridge.frames as f64, "{bridge:?}");
    let swept = fake["swept_rad"].as_f64().unwrap();
    assert!(swept >= 2.0 * std::f64::consts::PI, "swept {swept} rad");
    let max_r = fake["range_max"].as_f64().unwrap();
    assert!(max_r < 100.0, "max range {max_r} m");
}
