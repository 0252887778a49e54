//! The bridge and the gimbal protocol v2 against the pymavlink double
//! (`tests/py/fake_autopilot.py`, `--strict`: the rules G1-G4 of its
//! docstring, each with the firmware source it comes from): the gimbal
//! manager handshake before any gimbal setpoint, TIMESYNC, and a ground
//! operator taking the gimbal and giving it back. What a double of the
//! bridge's own code could not show is that the firmware's own parsing of
//! each message (pymavlink's) takes what the bridge sends. Loopback only,
//! free ports, multicast scouting off, a unique prefix per test, every wait
//! bounded.

use crate::onboard::{
    Loopback, bridge_config, bridge_config_to, command_for, drain_states, json_output, loopback, report, spawn_bridge,
    spawn_fake, spawn_station, state_sub,
};
use crate::util::browser::{wait_js, with_browser};
use crate::util::net::{free_tcp_addr, http_get, unique_prefix};
use crate::util::process::Children;
use crate::util::skip;
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::wire::keys::Keys;
use std::time::{Duration, Instant};

/// G1/G2 (PX4 src/modules/gimbal/input_mavlink.cpp, mavlink_receiver.cpp):
/// the strict PX4 applies gimbal rates only from its primary controller and
/// only as GIMBAL_MANAGER_SET_ATTITUDE. The bridge takes primary control
/// first and the gimbal moves; a bridge that streams without the handshake
/// (as keepsight did) is ignored, every setpoint of it. The same run checks
/// TIMESYNC (T1) and the wind and ground velocity in `state`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_gimbal_moves_only_after_the_gimbal_manager_handshake() {
    if skip::without_python(
        "onboard_gimbal::the_gimbal_moves_only_after_the_gimbal_manager_handshake",
        &["pymavlink"],
    ) {
        return;
    }
    let Loopback {
        prefix,
        keys,
        endpoint,
        session,
    } = loopback("onbg").await;
    let dir = tempfile::tempdir().unwrap();
    let rate = "setpoint_rate_hz = 10.0\n";
    let shaking = bridge_config(dir.path(), "shake", &prefix, &endpoint, rate);
    let blind = bridge_config(
        dir.path(),
        "blind",
        &prefix,
        &endpoint,
        &format!("{rate}[gimbal]\nhandshake = false\nsetpoint = \"set_pitchyaw\"\n"),
    );
    let states = state_sub(&session, &keys, "shake").await;
    let mut kids = Children(vec![spawn_bridge(&shaking, 11.0), spawn_bridge(&blind, 11.0)]);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    // Wind 3 m/s towards the east, 1 m/s towards the south (ENU (3, -1)).
    let wind = ["--strict", "--wind", "3.0", "-1.0"];
    kids.0.push(spawn_fake(&shaking, 8.0, &wind));
    kids.0.push(spawn_fake(&blind, 8.0, &wind));
    // Command once the autopilot streams (the bridge's first `state`), not
    // after a fixed wait: on a loaded machine the autopilot's start takes a
    // second or two longer, and a fixed wait left the gimbal fewer
    // commanded seconds than the counts below (25 setpoints applied of the
    // 30 asked, at load average 3.6).
    let mut seen = drain_states(&states);
    let until = Instant::now() + Duration::from_secs(15);
    while seen.is_empty() && Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(50)).await;
        seen.extend(drain_states(&states));
    }
    command_for(&session, &keys, &["shake", "blind"], 4.0, -0.2, 0.3).await;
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
    // The handshake: configure from the bridge (1/191), then the manager
    // named it primary, then the gimbal moved; nothing was ignored.
    let configure = fake["configure_requests"].as_array().unwrap();
    assert!(
        !configure.is_empty() && configure[0][1] == serde_json::json!([1, 191]),
        "{fake}"
    );
    assert_eq!(fake["primary_history"][0][1], serde_json::json!([1, 191]), "{fake}");
    assert!(fake["gimbal_applied"].as_u64().unwrap() >= 30, "{fake}");
    assert_eq!(fake["gimbal_ignored"], 0, "{fake}");
    assert!(rep.gimbal_requests >= 1 && rep.gimbal_setpoints >= 30, "{rep:?}");
    // Without the handshake every setpoint was ignored: the gimbal never moved.
    let (fake, rep) = (&fakes[1], &reps[1]);
    assert!(rep.gimbal_setpoints >= 30, "{rep:?}");
    assert_eq!(fake["gimbal_applied"], 0, "{fake}");
    assert_eq!(fake["gimbal_ignored"], fake["gimbal_setpoints"], "{fake}");
    assert!(fake["first_gimbal_move_unix"].is_null(), "{fake}");
    // T1: the strict autopilot answered TIMESYNC and the bridge used it.
    assert!(
        reps[0].timesync_answers >= 3 && fakes[0]["timesync_answers"].as_u64().unwrap() >= 3,
        "{reps:?}"
    );
    // `state`: held once the manager said so; the wind ENU (3, -1) within the
    // pymavlink float round trip; the ground velocity is the air velocity
    // (16 m/s along the heading) plus the wind, within the 1 cm/s of
    // GLOBAL_POSITION_INT's integers.
    let mut all = seen;
    all.extend(drain_states(&states));
    assert!(all.len() > 200, "{} states", all.len());
    assert!(all.iter().any(|s| s.gimbal_control.as_deref() == Some("requested")));
    let last = all.last().unwrap();
    assert_eq!(last.gimbal_control.as_deref(), Some("held"), "{last:?}");
    let (wx, wy) = (last.wind_x.unwrap(), last.wind_y.unwrap());
    assert!((wx - 3.0).abs() < 1e-3 && (wy + 1.0).abs() < 1e-3, "{last:?}");
    let (gx, gy) = (last.ground_vx.unwrap(), last.ground_vy.unwrap());
    let air = ((gx - wx).powi(2) + (gy - wy).powi(2)).sqrt();
    assert!(
        (air - 16.0).abs() < 0.1,
        "air speed from ground - wind: {air} ({last:?})"
    );
    session.close().await.unwrap();
}

/// G1/G3: a ground operator takes primary control mid-flight (as
/// QGroundControl does with DO_GIMBAL_MANAGER_CONFIGURE). The bridge stops
/// every gimbal setpoint, says `yielded` in `state`, and the station's
/// dashboard shows it (its fleet API, and its status line in Chromium); once
/// the operator releases, the bridge asks again and holds it. Against the strict ArduPlane, whose rate handlers do not
/// arbitrate (AP_Mount.cpp): a bridge that kept streaming would fight.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_yields_when_a_gcs_takes_the_gimbal_and_says_so() {
    if skip::without_python(
        "onboard_gimbal::the_bridge_yields_when_a_gcs_takes_the_gimbal_and_says_so",
        &["pymavlink"],
    ) || skip::without_browser("onboard_gimbal::the_bridge_yields_when_a_gcs_takes_the_gimbal_and_says_so")
    {
        return;
    }
    let prefix = unique_prefix("onby");
    let keys = Keys::new(&prefix).unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let http = free_tcp_addr();
    let dir = tempfile::tempdir().unwrap();
    // The test watches `state` on its own endpoint, which the bridge also
    // connects to (peers do not forward for each other).
    let watch = free_loopback_endpoint().unwrap();
    let watcher = SessionParams::listening_on(&watch).open().await.unwrap();
    let states = state_sub(&watcher, &keys, "yield1").await;
    let b = bridge_config_to(
        dir.path(),
        "yield1",
        &prefix,
        &[&endpoint, &watch],
        "autopilot = \"ardupilot\"\ncommand_mode = \"GUIDED\"\n",
    );
    let mut kids = Children(vec![spawn_station(dir.path(), &prefix, &endpoint, Some(&http))]);
    tokio::time::sleep(Duration::from_millis(1000)).await;
    kids.0.push(spawn_bridge(&b, 24.0));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let fake_args = [
        "--strict",
        "--autopilot",
        "ardupilot",
        "--gcs-takes-gimbal",
        "8",
        "--gcs-releases-gimbal",
        "14",
    ];
    kids.0.push(spawn_fake(&b, 19.0, &fake_args));
    // Chromium on the station's dashboard: the vehicle's status line says
    // the gimbal is yielded, then held again. Meanwhile the fleet API is
    // polled for the same field.
    let page = format!("http://{http}/#yield1");
    let browser = with_browser(|client| async move {
        client.goto(&page).await.unwrap();
        let status = "document.getElementById('detail-status').textContent";
        let yielded = format!("{status}.includes('gimbal yielded')");
        wait_js(&client, &yielded, Duration::from_secs(25)).await;
        let held = format!("{status}.includes('gimbal held')");
        wait_js(&client, &held, Duration::from_secs(15)).await;
    });
    let api = async {
        let mut seen = Vec::new();
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(20) {
            if let Some((_, body)) = http_get(http.parse().unwrap(), "/api/fleet").await {
                if let Ok(v) = serde_json::from_str::<serde_json::Value>(&body) {
                    let g = v["vehicles"][0]["last"]["gimbal_control"].as_str().map(str::to_owned);
                    if let Some(g) = g {
                        if seen.last() != Some(&g) {
                            seen.push(g);
                        }
                    }
                }
            }
            if kids.0[2].try_wait().unwrap().is_some() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        seen
    };
    let ((), seen) = tokio::join!(browser, api);
    let fake = json_output(&mut kids.0[2], Duration::from_secs(30)).await;
    let rep = report(json_output(&mut kids.0[1], Duration::from_secs(30)).await);
    eprintln!("fake: {fake}\nbridge: {rep:?}\ndashboard saw: {seen:?}");
    // The loop ran and the gimbal was the bridge's before and after.
    assert!(
        rep.commands >= 100 && fake["gimbal_applied"].as_u64().unwrap() >= 50,
        "{rep:?} {fake}"
    );
    // While the GCS held it (after a 0.3 s grace), not one bridge setpoint.
    assert_eq!(fake["gimbal_setpoints_after_gcs"], 0, "{fake}");
    assert_eq!(rep.gimbal_yields, 1, "{rep:?}");
    // The GCS took it, released it, and the bridge asked again and got it.
    let history: Vec<_> = fake["primary_history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h[1].clone())
        .collect();
    let expect = [[1, 191], [255, 190], [0, 0], [1, 191]].map(|p| serde_json::json!(p));
    assert_eq!(history, expect, "{fake}");
    // `state` said so, in order.
    let mut labels: Vec<String> = Vec::new();
    for s in drain_states(&states) {
        let g = s.gimbal_control.unwrap();
        if labels.last() != Some(&g) {
            labels.push(g);
        }
    }
    assert_eq!(
        labels,
        ["requested", "held", "yielded", "requested", "held"],
        "{labels:?}"
    );
    // And the station's dashboard showed the yield.
    assert!(
        seen.contains(&"yielded".to_owned()) && seen.contains(&"held".to_owned()),
        "{seen:?}"
    );
    watcher.close().await.unwrap();
}
