//! The bridge against the rules of the real ArduPlane that its SITL showed
//! (`tests/py/fake_autopilot.py --strict`: I1 message intervals capped at
//! 40 Hz, A3 a refused GUIDED_CHANGE_SPEED, G4 gimbal rates that never
//! expire, a turn at 0.70 of the coordinated rate) with a second vehicle on
//! the same link. The double is pymavlink,
//! so what the bridge sends is parsed as the autopilot parses it; what a
//! double of the bridge's own code could not show is that the bridge reads
//! each refusal from the wire and answers it, and that it listens only to
//! the autopilot it locked onto; and, through `keepsight serve` and its
//! dashboard in Chromium, that each refusal reaches the ground as `state`
//! reports it (issue 25).

use crate::onboard::{
    ardupilot_setup, ardupilot_setup_with, bridge_config_to, command_for, drain_states, json_output, report,
    spawn_bridge, spawn_fake, spawn_station, state_sub,
};
use crate::util::browser::{wait_js, with_browser};
use crate::util::net::{free_tcp_addr, http_get, unique_prefix};
use crate::util::process::Children;
use crate::util::skip;
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::wire::{self, keys::Keys};
use std::time::{Duration, Instant};

/// The intervals the double was asked for message `id`: `(Hz, MAV_RESULT)`.
fn intervals(fake: &serde_json::Value, id: u64) -> Vec<(f64, u64)> {
    fake["intervals"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r[0].as_u64() == Some(id))
        .map(|r| (r[1].as_f64().unwrap(), r[2].as_u64().unwrap()))
        .collect()
}

/// The camera's direction in the body while the bridge moved the gimbal
/// (the double's truth, through the servo mount's clamped joints):
/// `(seconds, azimuth, elevation)`, FLU radians, from its first to its last
/// non-zero rate.
fn camera_while_moving(fake: &serde_json::Value) -> Vec<(f64, f64, f64)> {
    let moves = fake["gimbal_moves"].as_array().unwrap();
    let (t0, t1) = (moves[0].as_f64().unwrap(), moves[1].as_f64().unwrap());
    fake["camera"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c[0].as_f64().unwrap(), c[1].as_f64().unwrap(), c[2].as_f64().unwrap()))
        .filter(|c| c.0 >= t0 && c.0 <= t1)
        .collect()
}

/// Against the strict ArduPlane (I1, A3, G4, M1-M7 of the double) with a
/// second vehicle on the link: the refusals answered, nothing heard from or
/// sent to system 2, the turn flown at the rate asked, and the camera moved
/// as the station asked in the body frame while the aircraft rolled into
/// the turn: the servo mount levels its tilt in the earth frame and turns
/// its pitch rate into an earth-frame target, so the bridge's converted
/// rates (`onboard::mount::mount_rates`) hold the body elevation; the body
/// rates sent unconverted (`mount_gimbal_rates` bypassed) fail here, the
/// levelling taking the roll-in's bank off the camera's body elevation.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arduplane_refusals_are_answered_and_only_its_autopilot_is_heard() {
    if skip::without_python(
        "onboard_rules::arduplane_refusals_are_answered_and_only_its_autopilot_is_heard",
        &["pymavlink"],
    ) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (keys, session, b) = ardupilot_setup("onbr", "rules", dir.path()).await;
    let mut kids = Children(vec![spawn_bridge(&b, 16.0)]);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let args = [
        "--strict",
        "--autopilot",
        "ardupilot",
        "--deny-guided-speed",
        "--foreign-system",
        "--turn-efficiency",
        "0.7",
        "--lose-gimbal-information",
        "1",
    ];
    kids.0.push(spawn_fake(&b, 13.0, &args));
    tokio::time::sleep(Duration::from_millis(2000)).await;
    // Commands (a turn and a pan) for 6 s, then silence: the loiter.
    command_for(&session, &keys, &["rules"], 6.0, -0.15, 0.2).await;
    let fake = json_output(&mut kids.0[1], Duration::from_secs(30)).await;
    let rep = report(json_output(&mut kids.0[0], Duration::from_secs(30)).await);
    eprintln!("fake autopilot: {fake}\nbridge: {rep:?}");

    // I1: the shipped 50 Hz is refused; asked again at 40 Hz, accepted.
    for id in [30, 285] {
        let asked = intervals(&fake, id);
        assert_eq!(asked.first(), Some(&(50.0, 2)), "message {id}: {asked:?}");
        assert_eq!(asked.get(1), Some(&(40.0, 0)), "message {id}: {asked:?}");
        assert_eq!(rep.granted_hz.get(&id.to_string()), Some(&40.0), "{rep:?}");
    }
    assert_eq!(
        intervals(&fake, 74),
        [(10.0, 0)],
        "one request per message when accepted"
    );
    assert!(rep.interval_refused >= 2, "{rep:?}");

    // A3: GUIDED_CHANGE_SPEED refused: still roll only, TECS keeps pitch and
    // throttle (no forced fallback).
    assert!(rep.commands >= 30 && rep.attitude_setpoints >= 50, "{rep:?}");
    assert!(rep.guided_refused >= 1, "{rep:?}");
    assert_eq!(fake["forced_pitch_or_thrust"], 0, "{fake}");

    // M6: the mount's limits asked for until they came (the first request
    // lost), as the SITL's plane-mount.parm has them.
    let limits = rep.gimbal_limits.expect("the mount's limits");
    let deg = |(lo, hi): (f64, f64)| (lo.to_degrees().round(), hi.to_degrees().round());
    assert_eq!(
        (deg(limits.roll), deg(limits.pitch), deg(limits.yaw)),
        ((-30.0, 30.0), (-90.0, 20.0), (-180.0, 180.0))
    );
    assert_eq!(rep.gimbal_limits_requests, 2, "{rep:?}");
    assert_eq!(fake["gimbal_information_requests"], 2, "{fake}");

    // G4: the lapse stopped the camera: zero rates went out and the pan
    // stayed where it was during the loiter. The stop is in the mount's
    // frames (M2): its body-frame pan and its earth-frame pitch target held
    // through the loiter's rolls.
    assert_eq!(fake["loiter_requests"].as_array().map(Vec::len), Some(1), "{fake}");
    assert!(rep.gimbal_zeroed >= 1, "{rep:?}");
    assert!(fake["gimbal_zeroed_after_loiter"].as_u64().unwrap() >= 1, "{fake}");
    assert_eq!(fake["final_gimbal_rates"], serde_json::json!([0.0, 0.0]), "{fake}");
    let drift = (fake["pan_final"].as_f64().unwrap() - fake["pan_at_loiter"].as_f64().unwrap()).abs();
    assert!(drift < 0.05, "the camera slewed {drift} rad in the loiter: {fake}");
    let held =
        |i: usize| (fake["mount_final"][i].as_f64().unwrap() - fake["mount_at_loiter"][i].as_f64().unwrap()).abs();
    assert!(held(0) < 1e-3 && held(1) < 1e-3, "the mount's targets moved: {fake}");

    // M1-M5: asked a pan of 0.2 rad/s and no tilt through a roll-in to
    // about 19 deg, the camera's body elevation stayed put and its azimuth
    // turned at 0.2 rad/s (the double's truth, not the bridge's reading).
    let cam = camera_while_moving(&fake);
    let (first, last) = (cam[0], cam[cam.len() - 1]);
    let off = cam
        .iter()
        .map(|c| (c.2 - first.2).abs())
        .fold(0.0, f64::max)
        .to_degrees();
    let rate = (last.1 - first.1) / (last.0 - first.0);
    eprintln!("camera: elevation within {off:.2} deg, azimuth at {rate:.4} rad/s");
    assert!(
        cam.len() >= 40 && off < 3.0,
        "the body elevation moved {off:.1} deg: {cam:?}"
    );
    assert!((rate - 0.2).abs() < 0.02, "the azimuth turned at {rate} rad/s: {cam:?}");

    // The yaw rate asked is the one flown: the plane turns at 0.7 of the
    // coordinated rate, the bridge measures it and banks more (the last
    // 2 s of the 6 s of commands, asked -0.15 rad/s).
    assert!((rep.turn_efficiency - 0.7).abs() < 0.05, "{rep:?}");
    let turns = fake["turns"].as_array().unwrap();
    let end = turns.last().map_or(0.0, |t| t[0].as_f64().unwrap());
    let flown: Vec<f64> = turns
        .iter()
        .filter(|t| t[0].as_f64().unwrap() > end - 2.0)
        .map(|t| t[1].as_f64().unwrap())
        .collect();
    let mean = flown.iter().sum::<f64>() / flown.len().max(1) as f64;
    assert!(
        flown.len() >= 10 && (mean + 0.15).abs() < 0.015,
        "flew {mean} rad/s for -0.15: {flown:?}"
    );

    // The second vehicle (system 2: disarmed, FBWA, rolled 1 rad) was never
    // addressed and never heard.
    assert_eq!(fake["to_foreign_system"], 0, "{fake}");
    assert!(rep.foreign_messages >= 20, "{rep:?}");
    assert_eq!(fake["setpoints_when_not_allowed"], 0, "{fake}");
    session.close().await.unwrap();
}

/// MAVLink signing with the companion's clock a day behind the autopilot's
/// (an autopilot whose signing time came from GPS, a companion computer
/// without RTC or NTP). The double is pymavlink, whose signature check is
/// the MAVLink C library's (`mavlink_signature_check`): a new stream more
/// than a minute behind its own signing time is refused. The bridge signs
/// from the newest signed time it has heard (rust-mavlink's
/// `SigningData`, as the C library does), so once the autopilot's first
/// signed message arrives its own messages carry the autopilot's time
/// base and are taken: its setpoints fly. What a double of our own could
/// not show: the real library's rule, and the crate's answer to it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signing_bridge_a_day_behind_the_autopilots_clock_is_heard() {
    if skip::without_python(
        "onboard_rules::a_signing_bridge_a_day_behind_the_autopilots_clock_is_heard",
        &["pymavlink"],
    ) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let key = "5a".repeat(32);
    let signing = format!("[signing]\nkey_hex = \"{key}\"\nlink_id = 5\n");
    let (keys, session, b) = ardupilot_setup_with("onbs", "stale", dir.path(), &signing).await;
    let mut kids = Children(vec![spawn_bridge(&b, 10.0)]);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let day = (24 * 3600).to_string();
    let args = [
        "--autopilot",
        "ardupilot",
        "--signing-key",
        &key,
        "--signing-ahead-s",
        &day,
    ];
    kids.0.push(spawn_fake(&b, 7.0, &args));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    command_for(&session, &keys, &["stale"], 3.0, -0.15, 0.2).await;
    let fake = json_output(&mut kids.0[1], Duration::from_secs(30)).await;
    let rep = report(json_output(&mut kids.0[0], Duration::from_secs(30)).await);
    eprintln!("fake autopilot: {fake}\nbridge: {rep:?}");
    assert!(rep.states > 50, "the bridge took the signed telemetry: {rep:?}");
    assert!(rep.commands > 10 && rep.attitude_setpoints > 10, "{rep:?}");
    assert!(fake["signed_ok"].as_u64().unwrap_or(0) > 40, "{fake}");
    let ahead = fake["peer_stamp_ahead_s"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (ahead - 86400.0).abs() < 60.0,
        "the bridge's signed stamps were {ahead} s ahead of its own clock (a day expected): {fake}"
    );
    let flown = fake["attitude_setpoints"].as_u64().unwrap_or(0);
    assert!(flown > 10, "the autopilot took the bridge's setpoints: {fake}");
}

/// The refusal ACKs the double sent (every COMMAND_ACK whose MAV_RESULT is
/// neither ACCEPTED nor IN_PROGRESS), by MAV_CMD.
fn refusals_sent(fake: &serde_json::Value) -> Vec<(u64, u64)> {
    let mut out = Vec::new();
    for (command, results) in fake["acks"].as_object().unwrap() {
        for r in results.as_array().unwrap() {
            let r = r.as_u64().unwrap();
            if r != 0 && r != 5 {
                out.push((command.parse().unwrap(), r));
            }
        }
    }
    out
}

/// Issue 25: every refused request seen, reported in `state` and on the
/// dashboard. The strict ArduPlane double refuses the shipped 50 Hz
/// intervals of ATTITUDE and GIMBAL_DEVICE_ATTITUDE_STATUS (I1) and every
/// GUIDED_CHANGE_SPEED (A3, `--deny-guided-speed`) while `keepsight serve`
/// commands the bridge. The test hears the bridge's `state` on its own
/// Zenoh session: the count grows with each refusal and ends at exactly the
/// number of refusals the double sent, and the last refusal names the
/// interval asked (`SET_MESSAGE_INTERVAL 285 at 50 Hz`, DENIED) and its
/// grant at 40 Hz, then the refused speed and what the bridge did instead.
/// Through the station, `/api/fleet` carries the very record the bridge
/// published, `/metrics` its count, and in Chromium the vehicle's panel
/// shows the text and the alarm list a REFUSED notice. What a double of
/// the bridge could not show: the refusals are read from COMMAND_ACKs that
/// pymavlink packed, and the record crosses a real Zenoh session, the
/// station's strict decoder and the page's own script unchanged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arduplane_refusals_reach_state_the_station_and_the_dashboard() {
    let name = "onboard_rules::arduplane_refusals_reach_state_the_station_and_the_dashboard";
    if skip::without_python(name, &["pymavlink"]) || skip::without_browser(name) {
        return;
    }
    let prefix = unique_prefix("onrf");
    let keys = Keys::new(&prefix).unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let http = free_tcp_addr();
    let addr: std::net::SocketAddr = http.parse().unwrap();
    let dir = tempfile::tempdir().unwrap();
    // The test hears `state` on its own endpoint, which the bridge also
    // connects to (peers do not forward for each other).
    let watch = free_loopback_endpoint().unwrap();
    let watcher = SessionParams::listening_on(&watch).open().await.unwrap();
    let states = state_sub(&watcher, &keys, "refuse1").await;
    let ardu = "autopilot = \"ardupilot\"\ncommand_mode = \"GUIDED\"\n";
    let b = bridge_config_to(dir.path(), "refuse1", &prefix, &[&endpoint, &watch], ardu);
    let mut kids = Children(vec![spawn_station(dir.path(), &prefix, &endpoint, Some(&http))]);
    tokio::time::sleep(Duration::from_millis(1000)).await;
    kids.0.push(spawn_bridge(&b, 20.0));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let fake_args = ["--strict", "--autopilot", "ardupilot", "--deny-guided-speed"];
    kids.0.push(spawn_fake(&b, 14.0, &fake_args));
    // Chromium on the station's dashboard: the panel names the refused
    // speed, and the alarm list has the vehicle's REFUSED notice.
    let page = format!("http://{http}/#refuse1");
    let panel_text = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let read = std::sync::Arc::clone(&panel_text);
    let browser = with_browser(|client| async move {
        client.goto(&page).await.unwrap();
        let panel = "document.getElementById('autopilot-refusals')";
        let speed = format!(
            "!{panel}.hidden && {panel}.textContent.includes('GUIDED_CHANGE_SPEED') && \
             {panel}.textContent.includes('DENIED (MAV_CMD 43000, MAV_RESULT 2)') && \
             {panel}.textContent.includes('TECS keeps its own targets')"
        );
        wait_js(&client, &speed, Duration::from_secs(25)).await;
        let notice = "document.querySelector('#alarms li[data-id=\"refuse1\"][data-kind=\"autopilot_refused\"]')";
        wait_js(
            &client,
            &format!("{notice} !== null && {notice}.textContent.includes('refused by the autopilot')"),
            Duration::from_secs(5),
        )
        .await;
        let text = client
            .execute(&format!("return {panel}.textContent"), vec![])
            .await
            .unwrap();
        *read.lock().unwrap() = text.as_str().unwrap_or_default().to_owned();
    });
    let fleet_row = || async {
        let (_, body) = http_get(addr, "/api/fleet").await?;
        let v: serde_json::Value = serde_json::from_str(&body).ok()?;
        v["vehicles"].as_array()?.iter().find(|r| r["id"] == "refuse1").cloned()
    };
    // Meanwhile the fleet API: each record it shows, in order.
    let api = async {
        let mut seen: Vec<(u64, wire::AutopilotRefusal)> = Vec::new();
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(20) && kids.0[2].try_wait().unwrap().is_none() {
            if let Some(row) = fleet_row().await {
                let last = serde_json::from_value::<Option<wire::AutopilotRefusal>>(row["autopilot_refusal"].clone());
                if let (Some(n), Ok(Some(last))) = (row["autopilot_refused"].as_u64(), last) {
                    if seen.last() != Some(&(n, last.clone())) {
                        seen.push((n, last));
                    }
                }
            }
            tokio::time::sleep(Duration::from_millis(150)).await;
        }
        seen
    };
    let ((), seen) = tokio::join!(browser, api);
    let shown = panel_text.lock().unwrap().clone();
    let fake = json_output(&mut kids.0[2], Duration::from_secs(30)).await;
    let rep = report(json_output(&mut kids.0[1], Duration::from_secs(30)).await);
    eprintln!("fake: {fake}\nbridge: {rep:?}\nthe API showed: {seen:?}\nthe panel read: {shown}");
    let sent = refusals_sent(&fake);
    assert!(rep.commands >= 50, "the station commanded the bridge: {rep:?}");

    // What `state` said, in order: the count only grows, and each record
    // comes with it.
    let published: Vec<wire::State> = drain_states(&states);
    let records: Vec<(u64, wire::AutopilotRefusal)> = published
        .iter()
        .filter_map(|s| Some((s.autopilot_refused?, s.autopilot_refusal.clone()?)))
        .collect();
    assert!(records.windows(2).all(|w| w[0].0 <= w[1].0), "{records:?}");
    assert!(
        published
            .iter()
            .all(|s| s.autopilot_refused.is_some() == s.autopilot_refusal.is_some())
    );
    let has = |request: &str, command: u16, answer: &str| {
        records
            .iter()
            .any(|(_, r)| r.request.starts_with(request) && (r.command, r.result) == (command, 2) && r.answer == answer)
    };
    // I1: both 50 Hz intervals refused, each asked again at 40 Hz and
    // granted. The grant completes the record; the second (285, asked after
    // 30) stays the last refusal until the first GUIDED_CHANGE_SPEED, so a
    // `state` carries it with the count at 2 (30's may be replaced before
    // the next ATTITUDE).
    assert!(sent.iter().filter(|r| **r == (511, 2)).count() == 2, "{sent:?}");
    let granted = "SET_MESSAGE_INTERVAL 285 at 50 Hz";
    assert!(
        records
            .iter()
            .any(|(n, r)| *n == 2 && r.request == granted && r.answer == "asked again at 40 Hz, granted"),
        "{granted}: {records:?}"
    );
    let thirty = "SET_MESSAGE_INTERVAL 30 at 50 Hz";
    assert!(
        records
            .iter()
            .filter(|(_, r)| r.request == thirty)
            .all(|(n, r)| *n == 1 && r.answer.starts_with("asked again at 40 Hz")),
        "{records:?}"
    );
    // A3: the refused speed, and what the bridge did instead.
    let resend = "TECS keeps its own targets; asked again in 1 s";
    assert!(has("GUIDED_CHANGE_SPEED ", 43000, resend), "{records:?}");
    assert!(sent.iter().filter(|r| **r == (43000, 2)).count() >= 5, "{sent:?}");
    // Every refusal the double sent is counted, none more: in the report,
    // and in `state` up to the last ACK (the double may stop right after one).
    assert_eq!(rep.autopilot_refused, sent.len() as u64, "{rep:?} {sent:?}");
    assert_eq!(
        rep.autopilot_refused,
        rep.interval_refused + rep.guided_refused,
        "{rep:?}"
    );
    let last = records.last().cloned().unwrap();
    assert!(
        sent.len() as u64 - last.0 <= 1,
        "state ended at {last:?} of {}",
        sent.len()
    );

    // The station: every record its fleet API showed is one the bridge
    // published, unchanged; at the end it shows the last one, and
    // `/metrics` the same count.
    assert!(seen.len() >= 3, "{seen:?}");
    for r in &seen {
        assert!(records.contains(r), "the API showed {r:?}, never published");
    }
    let row = fleet_row().await.unwrap();
    let end: wire::AutopilotRefusal = serde_json::from_value(row["autopilot_refusal"].clone()).unwrap();
    assert_eq!(
        (row["autopilot_refused"].as_u64(), &end),
        (Some(last.0), &last.1),
        "{row}"
    );
    let (_, metrics) = http_get(addr, "/metrics").await.unwrap();
    let series = format!("keepsight_autopilot_refusals_total{{vehicle=\"refuse1\"}} {}", last.0);
    assert!(metrics.lines().any(|l| l == series), "no `{series}` in:\n{metrics}");
    // The page rendered a record the bridge published.
    assert!(
        records
            .iter()
            .any(|(_, r)| shown.contains(&r.request) && shown.contains(&r.answer)),
        "{shown}"
    );
    if let Err(e) = watcher.close().await {
        eprintln!("closing the test's session: {e}");
    }
}
