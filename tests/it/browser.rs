//! The dashboard in a real headless Chromium driven through WebDriver
//! (fantoccini): what a person sees, judged in the page a browser renders
//! (layout, charts, the operator controls, the fleet map), which no HTTP
//! client could check. Every test here skips with a message when Chromium
//! or ChromeDriver is missing (`util::skip`); `tests/run` installs both and
//! requires them.

use crate::dashboard::{TOKEN, json_of, loopback, recorded_session, sample, spawn_station};
use crate::util::browser::{artifacts, click, click_css, wait_js, with_browser};
use crate::util::net::{Served, free_tcp_port, http_get, serve_dashboard};
use crate::util::process::{Kid, spawn_demo, terminate};
use crate::util::skip;
use keepsight::dashboard::{self, AppState};
use keepsight::record::{RecordConfig, Recorder};
use keepsight::telemetry::{Fleet, LinkState, Sample};
use keepsight::wire::{AutopilotRefusal, Status};
use serde_json::json;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The fed fleet: ten vehicles, so the layout is judged at its intended size.
const FED: [(&str, &str); 10] = [
    ("uav1", "proposed"),
    ("uav2", "lsm"),
    ("uav3", "pbvs"),
    ("uav4", "proposed"),
    ("uav5", "proposed"),
    ("uav6", "proposed"),
    ("uav7", "lsm"),
    ("uav8", "pbvs"),
    ("uav9", "proposed"),
    ("uav10", "proposed"),
];

/// Realistic samples at 20 Hz: `uav1` switches modes and leaves `R_M` now
/// and then, `uav2` flies outside `R_M`, `uav3` goes stale after 10 s,
/// `uav4` is paused, `uav5` has lost the target, `uav6` runs out of solver
/// time, `uav10`'s autopilot refuses two requests; the rest circle normally. `R_d`/`R_M` follow what the station
/// stand-in accepted.
fn spawn_feeder(fleet: Arc<Fleet>, ranges: Arc<Mutex<HashMap<String, (f64, f64)>>>) -> tokio::task::JoinHandle<()> {
    for (id, method) in FED {
        fleet.register(id, method);
    }
    fleet.set_paused("uav4", true);
    tokio::spawn(async move {
        let mut t = 0.0f64;
        // Bounded: at most 3 minutes of data.
        for step in 0..3600u32 {
            for (k, (id, _)) in FED.iter().enumerate() {
                let (rd, rm) = *ranges.lock().unwrap().get(*id).unwrap_or(&(200.0, 300.0));
                let kf = k as f64;
                let range = match k {
                    0 => rd + 110.0 * (0.25 * t).sin(),
                    1 => rm + 20.0 + 15.0 * (0.3 * t).sin(),
                    _ => rd + 30.0 * (0.25 * t + kf).sin(),
                };
                let phase = -18.0 / rd * t + kf;
                let target = [3.0 * t, 1.5 * t * (kf % 3.0)];
                let mode = match k {
                    0 => ["J1", "J1", "Jg", "J2"][((t / 2.0) as usize) % 4],
                    1 => "J2",
                    2 | 7 => "pbvs",
                    3 => "paused",
                    4 => "lost",
                    6 => "lsm",
                    _ => "J1",
                };
                let seen = k != 4;
                let s = Sample {
                    status: Status {
                        t,
                        mode: mode.parse().unwrap(),
                        n1: Some(((t * 2.0) as u32) % 5),
                        g1: seen.then_some(0.2),
                        range_m: seen.then_some(range),
                        range_limit_m: rm,
                        yaw_rate: -18.0 / range + 0.02 * (t + kf).sin(),
                        pan_rate: 0.05 * (0.7 * t).cos(),
                        tilt_rate: 0.03 * (0.9 * t).sin(),
                        solve_us: if k == 5 {
                            5000.0
                        } else {
                            110.0 + 40.0 * (t * 3.0 + kf).sin().abs()
                        },
                        solver: if k == 5 { "out_of_time" } else { "converged" }.to_owned(),
                        rejected: if k == 6 { u64::from(step / 40) } else { 0 },
                        ..Status::default()
                    },
                    desired_radius_m: rd,
                    pixel: seen.then_some([220.0 * (0.4 * t + kf).sin(), 120.0 * (0.3 * t).cos()]),
                    ideal_pixel: seen.then_some([60.0 * (0.4 * t).sin(), 40.0]),
                    uav_xy: Some([target[0] + range * phase.cos(), target[1] + range * phase.sin()]),
                    uav_yaw: Some(phase - std::f64::consts::FRAC_PI_2),
                    target_xy: Some(target),
                    target_velocity: (k == 0).then_some([3.0, 0.0]),
                    target_velocity_std: (k == 0).then_some(0.4),
                    target_xy_estimate: (k == 0).then_some([target[0] + 1.5, target[1] - 1.0]),
                    wind: (k == 0).then_some([0.0, 6.0]),
                    crab_rad: (k == 0).then_some(-0.36),
                    gimbal_control: None,
                    // uav1's target can be orbited; uav8's is too fast for
                    // any orbit inside R_M - dR.
                    orbit_band_m: match k {
                        0 => Some([60.0, rm - 12.0]),
                        7 => Some([rm + 5.0, rm - 12.0]),
                        _ => None,
                    },
                };
                if !(k == 2 && step > 200) {
                    fleet.record(id, s, true);
                }
            }
            if step == 201 {
                fleet.set_link("uav3", LinkState::Stale);
            }
            // uav10's autopilot refuses an interval at 3 s and OFFBOARD at 5 s.
            if step == 60 {
                let r = AutopilotRefusal::new(
                    "SET_MESSAGE_INTERVAL 30 at 50 Hz",
                    511,
                    2,
                    "asked again at 40 Hz, granted",
                );
                fleet.set_autopilot_refused("uav10", 1, Some(r));
            }
            if step == 100 {
                let r = AutopilotRefusal::new("DO_SET_MODE OFFBOARD", 176, 1, "asked again in 0.5 s while commanded");
                fleet.set_autopilot_refused("uav10", 2, Some(r));
            }
            if step % 40 == 0 && step > 0 {
                fleet.reject("uav7", "pixel u1 = 9000 is outside the 1280 px image");
            }
            t += 0.05;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
}

/// The operator's ranges per vehicle, `(R_d, R_M)`, as the stand-in station applied them.
type Ranges = Arc<Mutex<HashMap<String, (f64, f64)>>>;

/// The fed fleet ([`FED`], fed by [`spawn_feeder`]) behind a stand-in
/// station, served on a free loopback port with the operator token; the
/// server, the feeder task and the ranges the stand-in station applied.
async fn serve_fed() -> (Served, tokio::task::JoinHandle<()>, Ranges) {
    let fleet = Fleet::new(2048, 1024);
    let ranges: Arc<Mutex<HashMap<String, (f64, f64)>>> = Arc::default();
    let feeder = spawn_feeder(Arc::clone(&fleet), Arc::clone(&ranges));
    let op = spawn_station(Arc::clone(&fleet), Arc::clone(&ranges));
    let state = AppState::new(Arc::clone(&fleet), op, &loopback(Some(TOKEN)));
    (serve_dashboard(state).await, feeder, ranges)
}

/// The dashboard checks on an open dashboard at `url`; saves a screenshot
/// to `shot`.
async fn check_dashboard(client: &fantoccini::Client, url: &str, ids: &[&str], switching: &str, shot: &Path) {
    client.goto(url).await.unwrap();
    // Live data: every vehicle listed, with a mode.
    let all = ids.iter().map(|id| format!("document.querySelector('tr[data-id=\"{id}\"] td.mode') && document.querySelector('tr[data-id=\"{id}\"] td.mode').textContent !== '—'")).collect::<Vec<_>>().join(" && ");
    wait_js(client, &all, Duration::from_secs(30)).await;
    let rows = client
        .find_all(fantoccini::Locator::Css("#fleet tbody tr"))
        .await
        .unwrap();
    assert!(rows.len() >= ids.len(), "{} rows for {ids:?}", rows.len());
    // Select the switching vehicle, wait for R points and a mode switch.
    click_css(client, &format!("tr[data-id=\"{switching}\"]")).await;
    wait_js(
        client,
        &format!("document.getElementById('detail-title').textContent === '{switching}'"),
        Duration::from_secs(5),
    )
    .await;
    let points = wait_js(
        client,
        "Number(document.getElementById('plot-range').dataset.points) > 10",
        Duration::from_secs(30),
    )
    .await;
    assert_eq!(points, json!(true));
    wait_js(
        client,
        "Number(document.getElementById('timeline').dataset.switches) >= 1",
        Duration::from_secs(60),
    )
    .await;
    // Change R_d through the UI and see it in the status.
    let current: f64 = client
        .execute(
            &format!("return Number(document.querySelector('tr[data-id=\"{switching}\"] td.rd').textContent)"),
            vec![],
        )
        .await
        .unwrap()
        .as_f64()
        .unwrap_or(0.0);
    let new_rd = if (current - 70.0).abs() < 1.0 { 80 } else { 70 };
    let token = client.find(fantoccini::Locator::Id("token")).await.unwrap();
    token.clear().await.unwrap();
    token.send_keys(TOKEN).await.unwrap();
    let rd = client.find(fantoccini::Locator::Id("rd-input")).await.unwrap();
    rd.clear().await.unwrap();
    rd.send_keys(&new_rd.to_string()).await.unwrap();
    click(client, "apply-ranges").await;
    wait_js(
        client,
        "document.getElementById('op-result').textContent !== ''",
        Duration::from_secs(10),
    )
    .await;
    let answer = client
        .execute(
            "const e = document.getElementById('op-result'); return [e.className, e.textContent];",
            vec![],
        )
        .await
        .unwrap();
    assert!(
        answer[0].as_str().is_some_and(|c| c.contains("ok")),
        "the R_d change was refused: {answer}"
    );
    wait_js(
        client,
        &format!("document.getElementById('detail-status').textContent.includes('R_d {new_rd} m') && document.querySelector('tr[data-id=\"{switching}\"] td.rd').textContent === '{new_rd}'"),
        Duration::from_secs(15),
    )
    .await;
    // Let the plots fill a little more, then take the picture, while the
    // operator panel still shows the accepted change.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let png = client.screenshot().await.unwrap();
    assert!(
        png.len() > 10_000 && png.starts_with(b"\x89PNG"),
        "not a real screenshot"
    );
    std::fs::write(shot, png).unwrap();
    // A wrong token is refused in the UI too.
    token.clear().await.unwrap();
    token.send_keys("wrong").await.unwrap();
    click(client, "pause-btn").await;
    wait_js(
        client,
        "document.getElementById('op-result').textContent.includes('wrong')",
        Duration::from_secs(10),
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn browser_shows_a_fed_fleet() {
    if skip::without_browser("browser::browser_shows_a_fed_fleet") {
        return;
    }
    let (served, feeder, ranges) = serve_fed().await;
    let addr = served.addr;
    let shot = artifacts().join("dashboard-fed.png");
    with_browser(|client| async move {
        let ids: Vec<&str> = FED.iter().map(|(id, _)| *id).collect();
        check_dashboard(&client, &format!("http://{addr}/#uav1"), &ids, "uav1", &shot).await;
        // Vehicles in trouble carry a text label and a row colour of their own.
        for (id, label) in [("uav2", "OUT OF RANGE"), ("uav4", "PAUSED"), ("uav5", "LOST"), ("uav6", "FALLBACK"), ("uav3", "STALE")] {
            wait_js(&client, &format!("document.querySelector('tr[data-id=\"{id}\"] td.state').textContent === '{label}'"), Duration::from_secs(20)).await;
        }
        let ok_colour = client.execute("return getComputedStyle(document.querySelector('tr[data-id=\"uav9\"]')).backgroundColor", vec![]).await.unwrap();
        for id in ["uav2", "uav3", "uav4", "uav5", "uav6"] {
            let colour = client.execute(&format!("return getComputedStyle(document.querySelector('tr[data-id=\"{id}\"]')).backgroundColor"), vec![]).await.unwrap();
            assert_ne!(colour, ok_colour, "{id}'s row is not coloured");
        }
        let rejected = client.execute("return Number(document.querySelector('tr[data-id=\"uav7\"] td.rej').textContent)", vec![]).await.unwrap();
        assert!(rejected.as_f64().is_some_and(|n| n >= 1.0), "uav7's rejections are not shown: {rejected}");
        wait_js(&client, "!document.getElementById('target-velocity').hidden && document.getElementById('target-velocity').textContent.includes('east 3.00')", Duration::from_secs(5)).await;
        let shot = artifacts().join("dashboard-fed-stale.png");
        std::fs::write(shot, client.screenshot().await.unwrap()).unwrap();
        // A laptop screen: all ten rows visible without scrolling, no column cut off.
        client.set_window_size(1366, 768).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        std::fs::write(artifacts().join("dashboard-laptop.png"), client.screenshot().await.unwrap()).unwrap();
        let layout = client
            .execute(
                "const rows = Array.from(document.querySelectorAll('#fleet tbody tr')); \
                 const panel = document.getElementById('fleet-panel'); \
                 return {rows: rows.length, bottom: Math.max(...rows.map(r => r.getBoundingClientRect().bottom)), \
                   height: window.innerHeight, scroll: panel.scrollWidth, width: panel.clientWidth};",
                vec![],
            )
            .await
            .unwrap();
        let n = |k: &str| layout[k].as_f64().unwrap();
        assert_eq!(n("rows"), 10.0, "{layout}");
        assert!(n("bottom") <= n("height"), "rows below the fold on a laptop: {layout}");
        assert!(n("scroll") <= n("width") + 1.0, "the fleet table is cut off on a laptop: {layout}");
    })
    .await;
    assert_eq!(
        ranges.lock().unwrap().get("uav1").map(|r| r.0 < 200.0),
        Some(true),
        "the UI's R_d never reached the station"
    );
    feeder.abort();
    assert!(
        served.shut_down(Duration::from_secs(10)).await.is_ok(),
        "the server did not stop"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_command_serves_a_recording_and_stops_on_sigterm() {
    if skip::without_browser("browser::replay_command_serves_a_recording_and_stops_on_sigterm") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    {
        let rec = Recorder::open(dir.path(), RecordConfig::default()).unwrap();
        for e in recorded_session() {
            rec.write(&e).unwrap();
        }
    }
    let port = free_tcp_port();
    let addr = SocketAddr::from(([127, 0, 0, 1], port));
    let child = Kid::new(
        Command::new(env!("CARGO_BIN_EXE_keepsight"))
            .args([
                "replay",
                dir.path().to_str().unwrap(),
                "--http",
                &addr.to_string(),
                "--speed",
                "2",
            ])
            .env_remove(dashboard::TOKEN_ENV)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let end = Instant::now() + Duration::from_secs(15);
    let fleet = loop {
        if let Some((200, body)) = http_get(addr, "/api/fleet").await {
            let v = json_of(&body);
            if v["vehicles"].as_array().is_some_and(|a| a.len() == 2) {
                break v;
            }
        }
        assert!(Instant::now() < end, "keepsight replay never served both vehicles");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(fleet["mode"], "replay");
    let (status, body) = http_get(addr, "/api/replay").await.unwrap();
    assert_eq!(status, 200);
    let st = json_of(&body);
    assert_eq!(st["playing"], true, "{body}");
    assert!((st["speed"].as_f64().unwrap() - 2.0).abs() < 1e-9);

    with_browser(|client| async move {
        client.goto(&format!("http://{addr}/")).await.unwrap();
        wait_js(&client, "document.getElementById('mode-badge').textContent === 'REPLAY' && !document.getElementById('replay-controls').hidden && getComputedStyle(document.getElementById('operator')).display === 'none'", Duration::from_secs(10)).await;
        wait_js(&client, "document.querySelectorAll('#fleet tbody tr').length === 2", Duration::from_secs(10)).await;
        click(&client, "replay-pause").await;
        wait_js(&client, "document.getElementById('replay-pos').textContent.includes('❚❚')", Duration::from_secs(5)).await;
        std::fs::write(artifacts().join("dashboard-replay.png"), client.screenshot().await.unwrap()).unwrap();
    })
    .await;
    let (_, body) = http_get(addr, "/api/replay").await.unwrap();
    assert_eq!(
        json_of(&body)["playing"],
        false,
        "the UI's pause did not reach the replay"
    );

    let mut child = child;
    terminate(&mut child, "keepsight replay", Duration::from_secs(20));
}

/// Issue 5's end-to-end test: `keepsight demo` with three vehicles (`uav1`
/// flies `paper-4.2`), the dashboard in a real headless Chromium.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn browser_shows_the_demo() {
    if skip::without_browser("browser::browser_shows_the_demo") {
        return;
    }
    let http = SocketAddr::from(([127, 0, 0, 1], free_tcp_port()));
    let zenoh = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let prefix = format!("keepsight-test-dash-{}", std::process::id());
    let mut demo = spawn_demo(http, &zenoh, &prefix, TOKEN, &[]);
    let end = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some((200, body)) = http_get(http, "/api/fleet").await
            && json_of(&body)["vehicles"].as_array().is_some_and(|a| a.len() == 3)
        {
            break;
        }
        assert!(Instant::now() < end, "the demo's dashboard never listed 3 vehicles");
        assert!(demo.child().try_wait().unwrap().is_none(), "the demo exited early");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let shot = artifacts().join("dashboard.png");
    with_browser(|client| async move {
        check_dashboard(
            &client,
            &format!("http://{http}/"),
            &["uav1", "uav2", "uav3"],
            "uav1",
            &shot,
        )
        .await;
    })
    .await;
    terminate(&mut demo, "keepsight demo", Duration::from_secs(20));
}

/// Click the element at `css`, then wait (5 s at most) until `js` holds.
async fn click_then(client: &fantoccini::Client, css: &str, js: &str) {
    click_css(client, css).await;
    wait_js(client, js, Duration::from_secs(5)).await;
}

/// The alarm list as `id:kind`, top first.
async fn alarm_order(client: &fantoccini::Client) -> Vec<String> {
    let order = client
        .execute(
            "return Array.from(document.querySelectorAll('#alarms li')).map(li => li.dataset.id + ':' + li.dataset.kind);",
            vec![],
        )
        .await
        .unwrap();
    serde_json::from_value(order).unwrap()
}

/// The fleet view (`web/app/fleet.js`) on the fed ten-vehicle fleet at
/// 1366x768: the map draws every vehicle with its target and `R_M`, the
/// alarm list shows `uav3` stale (it stops after 10 s) before `uav2` out of
/// range before `uav6`'s fallback before `uav10`'s REFUSED notice (its
/// autopilot's refusals: the panel shows the count and the last one), and
/// a click on an alarm or on a UAV on the map selects that vehicle's
/// detail. Real Chromium: the canvas, the
/// layout and the click handlers are the page's own.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn browser_shows_the_fleet_map_and_alarms() {
    if skip::without_browser("browser::browser_shows_the_fleet_map_and_alarms") {
        return;
    }
    let (served, feeder, _ranges) = serve_fed().await;
    let addr = served.addr;
    with_browser(|client| async move {
        client.set_window_size(1366, 768).await.unwrap();
        client.goto(&format!("http://{addr}/")).await.unwrap();
        wait_js(&client, "document.getElementById('fleet-map').dataset.vehicles === '10'", Duration::from_secs(20)).await;
        let alarm = |id: &str, kind: &str| format!("document.querySelector('#alarms li[data-id=\"{id}\"][data-kind=\"{kind}\"]')");
        wait_js(&client, &format!("{} !== null && {} !== null", alarm("uav3", "stale"), alarm("uav2", "out_of_range")), Duration::from_secs(30)).await;
        let order = alarm_order(&client).await;
        let at = |x: &str| order.iter().position(|o| o == x).unwrap_or_else(|| panic!("no alarm {x} in {order:?}"));
        assert!(at("uav3:stale") < at("uav2:out_of_range"), "{order:?}");
        assert!(at("uav2:out_of_range") < at("uav6:fallback"), "{order:?}");
        assert!(!order.iter().any(|o| o.starts_with("uav9:")), "uav9 flies normally: {order:?}");
        // A target no orbit can hold is said, and one that can is not.
        assert!(at("uav2:out_of_range") < at("uav8:too_fast"), "{order:?}");
        assert!(!order.iter().any(|o| o == "uav1:too_fast"), "uav1's orbit holds: {order:?}");
        // Readable on a laptop: the map and the alarm list are on screen.
        let layout = client
            .execute(
                "const m = document.getElementById('fleet-map').getBoundingClientRect(); \
                 const a = document.getElementById('alarms').getBoundingClientRect(); \
                 return {map_bottom: m.bottom, map_width: m.width, alarms_top: a.top, height: window.innerHeight};",
                vec![],
            )
            .await
            .unwrap();
        let n = |k: &str| layout[k].as_f64().unwrap();
        assert!(n("map_bottom") <= n("height") && n("alarms_top") < n("height"), "{layout}");
        assert!(n("map_width") >= 300.0, "{layout}");
        std::fs::write(artifacts().join("dashboard-fleet-10.png"), client.screenshot().await.unwrap()).unwrap();
        // An alarm selects its vehicle; the detail says why.
        click_then(
            &client,
            "#alarms li[data-id=\"uav8\"][data-kind=\"too_fast\"]",
            "document.getElementById('detail-status').textContent.includes('no orbit holds the target')",
        )
        .await;
        // uav10's autopilot refused twice: a notice (after uav6's
        // fallback, the same severity) names the last refusal, and the
        // vehicle's panel shows it with the autopilot's answer.
        let refused = alarm("uav10", "autopilot_refused");
        wait_js(&client, &format!("{refused} !== null && {refused}.textContent.includes('2 refused by the autopilot; last: DO_SET_MODE OFFBOARD')"), Duration::from_secs(20)).await;
        let order = alarm_order(&client).await;
        let at = |x: &str| order.iter().position(|o| o == x).unwrap_or_else(|| panic!("no alarm {x} in {order:?}"));
        assert!(at("uav6:fallback") < at("uav10:autopilot_refused"), "{order:?}");
        assert_eq!(order.iter().filter(|o| o.ends_with(":autopilot_refused")).count(), 1, "{order:?}");
        click_then(
            &client,
            "#alarms li[data-id=\"uav10\"][data-kind=\"autopilot_refused\"]",
            "document.getElementById('autopilot-refusals').textContent === 'Autopilot refused 2 requests · last: DO_SET_MODE OFFBOARD → TEMPORARILY_REJECTED (MAV_CMD 176, MAV_RESULT 1) · asked again in 0.5 s while commanded'",
        )
        .await;
        // A vehicle whose autopilot refused nothing shows no such line.
        click_then(
            &client,
            "#alarms li[data-id=\"uav2\"]",
            "document.getElementById('detail-title').textContent === 'uav2' && document.getElementById('autopilot-refusals').hidden",
        )
        .await;
        // A click on uav9's arrow on the map selects uav9.
        let clicked = client
            .execute(
                "const c = document.getElementById('fleet-map'); const r = c.getBoundingClientRect(); \
                 const p = JSON.parse(c.dataset.positions).find(q => q[0] === 'uav9'); \
                 c.dispatchEvent(new MouseEvent('click', {clientX: r.left + p[1], clientY: r.top + p[2], bubbles: true})); \
                 return p[0];",
                vec![],
            )
            .await
            .unwrap();
        assert_eq!(clicked, json!("uav9"));
        wait_js(&client, "document.getElementById('detail-title').textContent === 'uav9'", Duration::from_secs(5)).await;
    })
    .await;
    feeder.abort();
    assert!(served.shut_down(Duration::from_secs(10)).await.is_ok());
}

/// Fifty vehicles on 1366x768: the map draws all fifty, the alarm list
/// stays within its box (it scrolls) and names every vehicle beyond `R_M`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn browser_fleet_view_holds_fifty_vehicles() {
    if skip::without_browser("browser::browser_fleet_view_holds_fifty_vehicles") {
        return;
    }
    let fleet = Fleet::new(64, 1024);
    let mut outside = Vec::new();
    for i in 0..50u32 {
        let id = format!("uav{}", i + 1);
        fleet.register(&id, "proposed");
        let target = [f64::from(i % 10) * 900.0, f64::from(i / 10) * 900.0];
        let range = if i % 7 == 3 { 330.0 } else { 200.0 };
        if range > 300.0 {
            outside.push(id.clone());
        }
        for step in 0..5u32 {
            let t = f64::from(step) * 0.1;
            let phase = f64::from(i) + t;
            let s = Sample {
                uav_xy: Some([target[0] + range * phase.cos(), target[1] + range * phase.sin()]),
                uav_yaw: Some(phase + std::f64::consts::FRAC_PI_2),
                target_xy: Some(target),
                ..sample(t, "J1", Some(range))
            };
            fleet.record(&id, s, true);
        }
    }
    let op = spawn_station(Arc::clone(&fleet), Arc::default());
    let state = AppState::new(Arc::clone(&fleet), op, &loopback(None));
    let served = serve_dashboard(state).await;
    let addr = served.addr;
    with_browser(|client| async move {
        client.set_window_size(1366, 768).await.unwrap();
        client.goto(&format!("http://{addr}/")).await.unwrap();
        wait_js(&client, "document.getElementById('fleet-map').dataset.vehicles === '50'", Duration::from_secs(20)).await;
        let got = client
            .execute(
                "document.getElementById('fleet-map').scrollIntoView(); \
                 const a = document.getElementById('alarms'); \
                 return {ids: Array.from(a.querySelectorAll('li[data-kind=\"out_of_range\"]')).map(li => li.dataset.id), \
                   box: a.clientHeight, max: parseFloat(getComputedStyle(a).maxHeight), \
                   font: parseFloat(getComputedStyle(a).fontSize), \
                   map: document.getElementById('fleet-map').getBoundingClientRect().width, \
                   panel: document.getElementById('fleet-panel').clientWidth};",
                vec![],
            )
            .await
            .unwrap();
        let mut ids: Vec<String> = serde_json::from_value(got["ids"].clone()).unwrap();
        ids.sort();
        let mut want = outside.clone();
        want.sort();
        assert_eq!(ids, want, "{got}");
        assert!(got["box"].as_f64().unwrap() <= got["max"].as_f64().unwrap() + 1.0, "{got}");
        assert!(got["font"].as_f64().unwrap() >= 11.0, "{got}");
        // Fifty vehicles get the panel's full width for the map.
        assert!(got["map"].as_f64().unwrap() >= 0.9 * (got["panel"].as_f64().unwrap() - 16.0), "{got}");
        tokio::time::sleep(Duration::from_millis(300)).await;
        std::fs::write(artifacts().join("dashboard-fleet-50.png"), client.screenshot().await.unwrap()).unwrap();
    })
    .await;
    assert!(served.shut_down(Duration::from_secs(10)).await.is_ok());
}

/// A station sharing a fleet: the table names each vehicle's owner (or
/// none), and the alarm list shows the station saturated, full and its
/// recording failing, from `/api/fleet`'s `station` summary. Real
/// Chromium: the page's own fetch, parsing and DOM.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn browser_shows_each_vehicles_owner_and_the_stations_load() {
    if skip::without_browser("browser::browser_shows_each_vehicles_owner_and_the_stations_load") {
        return;
    }
    let fleet = Fleet::new(64, 1024);
    for (id, owner) in [("uav1", Some("alpha")), ("uav2", Some("bravo")), ("uav3", None)] {
        fleet.register(id, "proposed");
        fleet.record(id, sample(0.1, "J1", Some(100.0)), owner == Some("alpha"));
        fleet.set_owner(id, owner.map(str::to_owned));
    }
    fleet.station_update(|s| {
        s.stations = vec!["alpha".into(), "bravo".into()];
        s.commanding = 1;
        s.max_vehicles = 1;
        s.slots = 1;
        s.full = true;
        s.saturated = true;
        s.frames_received = 1000;
        s.frames_superseded = 70;
        s.frames_late = 30;
        s.shed = 2;
        s.recording_error = Some("disk full".into());
    });
    let op = spawn_station(Arc::clone(&fleet), Arc::default());
    let state = AppState::new(Arc::clone(&fleet), op, &loopback(None));
    let served = serve_dashboard(state).await;
    let addr = served.addr;
    with_browser(|client| async move {
        client.goto(&format!("http://{addr}/")).await.unwrap();
        wait_js(&client, "document.querySelectorAll('#alarms li[data-kind=\"saturated\"]').length === 1", Duration::from_secs(20)).await;
        wait_js(&client, "document.querySelectorAll('#fleet tbody td.owner').length === 3", Duration::from_secs(20)).await;
        let got = client
            .execute(
                "const cell = (id) => document.querySelector('#fleet tbody tr[data-id=\"' + id + '\"] td.owner').textContent; \
                 const text = (k) => document.querySelector('#alarms li[data-kind=\"' + k + '\"] .alarm-text').textContent; \
                 return {owners: [cell('uav1'), cell('uav2'), cell('uav3')], saturated: text('saturated'), \
                   full: text('full'), recording: text('recording_failed'), \
                   order: Array.from(document.querySelectorAll('#alarms li')).map(li => li.dataset.kind)};",
                vec![],
            )
            .await
            .unwrap();
        assert_eq!(got["owners"], serde_json::json!(["alpha", "bravo", "—"]), "{got}");
        let s = got["saturated"].as_str().unwrap();
        assert!(s.contains("70 superseded") && s.contains("30 late") && s.contains("2 vehicles shed"), "{got}");
        assert!(got["full"].as_str().unwrap().contains("commands 1 of 1"), "{got}");
        assert_eq!(got["recording"], "disk full", "{got}");
        let order: Vec<String> = serde_json::from_value(got["order"].clone()).unwrap();
        let at = |k: &str| order.iter().position(|o| o == k).unwrap();
        assert!(at("recording_failed") < at("saturated") && at("saturated") < at("full"), "{order:?}");
    })
    .await;
    assert!(served.shut_down(Duration::from_secs(10)).await.is_ok());
}
