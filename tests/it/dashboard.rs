//! The dashboard: router tests through `tower::ServiceExt::oneshot`,
//! the live SSE stream and graceful shutdown on a real socket, the
//! recording's kill -9 property, metrics and export checked by independent
//! Python readers. The tests in a real headless Chromium are `browser`.

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use keepsight::control::event::{LinkChange, LinkEvent, VehicleEvent};
use keepsight::controller::Method;
use keepsight::dashboard::{self, AppState, DashboardConfig};
use keepsight::record::{self, Entry, Event, RecordConfig, Recorder};
use keepsight::telemetry::{Fleet, LinkState, OperatorRequest, Sample};
use keepsight::wire::Status;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc;
use tower::ServiceExt;

use crate::util::net::{free_tcp_port, http_get, serve_dashboard};
use crate::util::process::{Kid, spawn_demo, terminate};
use crate::util::skip;

pub(crate) const TOKEN: &str = "op-s3cret-token-42";

pub(crate) fn loopback(token: Option<&str>) -> DashboardConfig {
    DashboardConfig {
        bind: SocketAddr::from(([127, 0, 0, 1], 0)),
        token: token.map(str::to_owned),
        allowed_hosts: Vec::new(),
    }
}

pub(crate) fn sample(t: f64, mode: &str, range: Option<f64>) -> Sample {
    Sample {
        status: Status {
            t,
            mode: mode.parse().unwrap(),
            n1: Some(1),
            g1: Some(0.1),
            range_m: range,
            range_limit_m: 300.0,
            yaw_rate: -0.1,
            pan_rate: 0.01,
            tilt_rate: -0.02,
            solve_us: 120.0,
            solver: "converged".to_owned(),
            ..Status::default()
        },
        desired_radius_m: 200.0,
        pixel: Some([10.0, -5.0]),
        ideal_pixel: Some([0.0, 30.0]),
        ..Sample::default()
    }
}

pub(crate) fn small_fleet() -> Arc<Fleet> {
    let fleet = Fleet::new(256, 256);
    fleet.register("uav1", "proposed");
    fleet.register("uav2", "lsm");
    for i in 0..20 {
        let t = f64::from(i) * 0.1;
        fleet.record(
            "uav1",
            sample(t, if i < 10 { "J1" } else { "Jg" }, Some(200.0 + t)),
            true,
        );
        fleet.record("uav2", sample(t, "J1", Some(320.0)), true);
    }
    fleet.set_link("uav2", LinkState::Stale);
    fleet.reject("uav2", "pixel outside the image");
    fleet
}

/// A station stand-in that answers operator requests like the real one:
/// validates `R_d < R_M`, applies pause/resume to the fleet, and answers
/// with the new parameters.
pub(crate) fn spawn_station(
    fleet: Arc<Fleet>,
    ranges: Arc<Mutex<HashMap<String, (f64, f64)>>>,
) -> mpsc::Sender<OperatorRequest> {
    let (tx, mut rx) = mpsc::channel::<OperatorRequest>(8);
    tokio::spawn(async move {
        while let Some(req) = rx.recv().await {
            let answer = {
                let mut map = ranges.lock().unwrap();
                let cur = *map.get(&req.id).unwrap_or(&(200.0, 300.0));
                match (req.change.paused, &req.change.perception) {
                    (Some(paused), None) => {
                        fleet.set_paused(&req.id, paused);
                        Ok(json!({"paused": paused}))
                    }
                    (None, Some(p)) => {
                        let rd = p.desired_radius_m.unwrap_or(cur.0);
                        let rm = p.range_limit_m.unwrap_or(cur.1);
                        if rd >= rm {
                            Err(format!(
                                "perception.desired_radius_m ({rd}) must be below perception.range_limit_m ({rm})"
                            ))
                        } else {
                            map.insert(req.id.clone(), (rd, rm));
                            Ok(json!({"perception": {"desired_radius_m": rd, "range_limit_m": rm}}))
                        }
                    }
                    _ => Err(format!("this stand-in takes ranges or a pause, not {:?}", req.change)),
                }
            };
            let _ = req.reply.send(answer);
        }
    });
    tx
}

pub(crate) fn state_with(fleet: Arc<Fleet>, config: &DashboardConfig) -> AppState {
    let op = spawn_station(Arc::clone(&fleet), Arc::default());
    AppState::new(fleet, op, config)
}

async fn call(
    app: axum::Router,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> (StatusCode, String) {
    let mut req = Request::builder().method(method).uri(uri);
    if let Some(t) = token {
        req = req.header(header::AUTHORIZATION, format!("Bearer {t}"));
    }
    let req = match body {
        Some(b) => req
            .header(header::CONTENT_TYPE, "application/json")
            .body(Body::from(b.to_owned())),
        None => req.body(Body::empty()),
    }
    .unwrap();
    let resp = app.oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = axum::body::to_bytes(resp.into_body(), 1 << 22).await.unwrap();
    (status, String::from_utf8_lossy(&bytes).into_owned())
}

pub(crate) fn json_of(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// A log sink for one test (the handlers run on the test's thread).
#[derive(Clone, Default)]
struct LogSink(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for LogSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl LogSink {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap()).into_owned()
    }
}

#[tokio::test]
async fn fleet_and_history_have_their_shapes() {
    let fleet = small_fleet();
    let app = dashboard::app(state_with(fleet, &loopback(Some(TOKEN))));

    let (status, body) = call(app.clone(), "GET", "/api/fleet", None, None).await;
    assert_eq!(status, StatusCode::OK);
    assert!(!body.contains(TOKEN), "the token leaked into /api/fleet");
    let v = json_of(&body);
    assert_eq!(v["mode"], "live");
    assert_eq!(v["operator_enabled"], true);
    let vehicles = v["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.len(), 2);
    assert_eq!(vehicles[0]["id"], "uav1");
    assert_eq!(vehicles[0]["link"], "alive");
    assert_eq!(vehicles[0]["method"], "proposed");
    assert_eq!(vehicles[0]["frames"], 20);
    assert_eq!(vehicles[0]["mode_switches"], 1);
    assert_eq!(vehicles[0]["last"]["mode"], "Jg");
    assert_eq!(vehicles[1]["link"], "stale");
    assert_eq!(vehicles[1]["rejected"], 1);
    assert_eq!(vehicles[1]["last_rejection"], "pixel outside the image");

    let (status, body) = call(app.clone(), "GET", "/api/uav/uav1/history?seconds=0.55", None, None).await;
    assert_eq!(status, StatusCode::OK);
    let h = json_of(&body);
    assert_eq!(h["id"], "uav1");
    let samples = h["samples"].as_array().unwrap();
    // Newest t = 1.9: the window [1.35, 1.9] holds t = 1.4 .. 1.9.
    assert_eq!(samples.len(), 6, "{body}");
    let t0 = samples[0]["t"].as_f64().unwrap();
    assert!((t0 - 1.4).abs() < 1e-9, "first sample at {t0}");
    assert_eq!(
        samples[5]["range_m"].as_f64().map(|r| (r - 201.9).abs() < 1e-9),
        Some(true)
    );

    let (status, body) = call(app.clone(), "GET", "/api/uav/uav1/history", None, None).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(json_of(&body)["samples"].as_array().unwrap().len(), 20);
}

#[tokio::test]
async fn bad_requests_get_json_errors() {
    let app = dashboard::app(state_with(small_fleet(), &loopback(Some(TOKEN))));
    let (status, body) = call(app.clone(), "GET", "/api/uav/ghost/history?seconds=5", None, None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert!(json_of(&body)["error"].as_str().unwrap().contains("ghost"));
    for bad in ["-1", "0", "NaN", "inf", "abc", "1e9", ""] {
        let (status, body) = call(
            app.clone(),
            "GET",
            &format!("/api/uav/uav1/history?seconds={bad}"),
            None,
            None,
        )
        .await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "seconds={bad}: {body}");
        assert!(json_of(&body)["error"].as_str().unwrap().contains("seconds"));
    }
    let (status, body) = call(app.clone(), "GET", "/api/uav/a%24b/history", None, None).await;
    assert_eq!(status, StatusCode::BAD_REQUEST, "{body}");
    let (status, body) = call(app.clone(), "GET", "/api/nothing/here", None, None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert!(json_of(&body)["error"].is_string());
    let (status, _) = call(app.clone(), "GET", "/api/replay", None, None).await;
    assert_eq!(
        status,
        StatusCode::NOT_FOUND,
        "replay endpoints exist only in replay mode"
    );
    let big = format!("{{\"desired_radius_m\": 100{}}}", " ".repeat(10_000));
    let (status, _) = call(app, "POST", "/api/uav/uav1/ranges", Some(TOKEN), Some(&big)).await;
    assert_eq!(status, StatusCode::PAYLOAD_TOO_LARGE);
}

#[tokio::test]
async fn operator_actions_need_the_token_and_are_logged_without_it() {
    let sink = LogSink::default();
    let writer = sink.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_writer(move || writer.clone())
        .with_ansi(false)
        .finish();
    let _guard = tracing::subscriber::set_default(subscriber);

    let fleet = small_fleet();
    let app = dashboard::app(state_with(Arc::clone(&fleet), &loopback(Some(TOKEN))));
    let body = r#"{"desired_radius_m": 150}"#;

    let (status, text) = call(app.clone(), "POST", "/api/uav/uav1/ranges", None, Some(body)).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED, "{text}");
    assert!(json_of(&text)["error"].as_str().unwrap().contains("missing"));
    let (status, text) = call(
        app.clone(),
        "POST",
        "/api/uav/uav1/ranges",
        Some("not-the-token"),
        Some(body),
    )
    .await;
    assert_eq!(status, StatusCode::UNAUTHORIZED, "{text}");
    let (status, _) = call(app.clone(), "POST", "/api/uav/uav1/pause", Some("not-the-token"), None).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    assert!(
        !fleet.summary("uav1").unwrap().paused,
        "a refused pause changed the vehicle"
    );

    let (status, text) = call(app.clone(), "POST", "/api/uav/uav1/ranges", Some(TOKEN), Some(body)).await;
    assert_eq!(status, StatusCode::OK, "{text}");
    let v = json_of(&text);
    assert_eq!(v["id"], "uav1");
    assert_eq!(v["params"]["perception"]["desired_radius_m"].as_f64(), Some(150.0));

    // The station's refusal names the field.
    let (status, text) = call(
        app.clone(),
        "POST",
        "/api/uav/uav1/ranges",
        Some(TOKEN),
        Some(r#"{"desired_radius_m": 500}"#),
    )
    .await;
    assert_eq!(status, StatusCode::BAD_REQUEST, "{text}");
    assert!(json_of(&text)["error"].as_str().unwrap().contains("desired_radius_m"));
    // Edge checks: unknown fields, NaN-like values, nothing given, bad JSON.
    for (bad, what) in [
        (r#"{"desired_radius": 100}"#, "desired_radius"),
        (r#"{"desired_radius_m": -5}"#, "desired_radius_m"),
        (r#"{"range_limit_m": 1e300}"#, "range_limit_m"),
        (r#"{}"#, "desired_radius_m"),
        ("{not json", "JSON"),
    ] {
        let (status, text) = call(app.clone(), "POST", "/api/uav/uav1/ranges", Some(TOKEN), Some(bad)).await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{bad}: {text}");
        assert!(
            json_of(&text)["error"].as_str().unwrap().contains(what),
            "{bad}: {text}"
        );
    }
    let (status, _) = call(app.clone(), "POST", "/api/uav/ghost/pause", Some(TOKEN), None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);

    let (status, _) = call(app.clone(), "POST", "/api/uav/uav1/pause", Some(TOKEN), None).await;
    assert_eq!(status, StatusCode::OK);
    assert!(fleet.summary("uav1").unwrap().paused);
    let (status, _) = call(app.clone(), "POST", "/api/uav/uav1/resume", Some(TOKEN), None).await;
    assert_eq!(status, StatusCode::OK);
    assert!(!fleet.summary("uav1").unwrap().paused);

    let logs = sink.text();
    assert!(logs.contains("request refused"), "refusals were not logged: {logs}");
    assert!(logs.contains("operator token wrong"), "{logs}");
    assert!(!logs.contains(TOKEN), "the configured token appeared in the logs");
    assert!(
        !logs.contains("not-the-token"),
        "a presented token appeared in the logs"
    );
}

#[tokio::test]
async fn without_a_configured_token_operator_actions_are_disabled() {
    let app = dashboard::app(state_with(small_fleet(), &loopback(None)));
    let (status, text) = call(app.clone(), "POST", "/api/uav/uav1/pause", Some("anything"), None).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    assert!(json_of(&text)["error"].as_str().unwrap().contains("disabled"));
    let (status, text) = call(app, "GET", "/api/fleet", None, None).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(json_of(&text)["operator_enabled"], false);
}

#[tokio::test]
async fn off_loopback_every_endpoint_needs_the_token() {
    let config = DashboardConfig {
        bind: SocketAddr::from(([0, 0, 0, 0], 8080)),
        token: Some(TOKEN.to_owned()),
        allowed_hosts: Vec::new(),
    };
    let app = dashboard::app(state_with(small_fleet(), &config));
    for uri in ["/api/fleet", "/api/uav/uav1/history", "/api/live"] {
        let (status, text) = call(app.clone(), "GET", uri, None, None).await;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{uri}: {text}");
        assert!(!text.contains(TOKEN));
        let (status, _) = call(app.clone(), "GET", uri, Some("wrong"), None).await;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{uri}");
    }
    let (status, page) = call(app.clone(), "GET", "/", None, None).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    assert!(page.contains("operator token") && !page.contains(TOKEN));
    let (status, _) = call(app.clone(), "GET", "/api/fleet", Some(TOKEN), None).await;
    assert_eq!(status, StatusCode::OK);
    // The UI's cookie works for reading, never for acting.
    let cookie = |method: &str, uri: &str| {
        Request::builder()
            .method(method)
            .uri(uri)
            .header(header::COOKIE, format!("keepsight_token={TOKEN}"))
            .body(Body::empty())
            .unwrap()
    };
    let resp = app.clone().oneshot(cookie("GET", "/")).await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    let resp = app.oneshot(cookie("POST", "/api/uav/uav1/pause")).await.unwrap();
    assert_eq!(resp.status(), StatusCode::UNAUTHORIZED);
    assert!(format!("{config:?}").contains("<set>") && !format!("{config:?}").contains(TOKEN));
}

#[tokio::test]
async fn the_ui_and_upl_ot_are_embedded() {
    let app = dashboard::app(state_with(small_fleet(), &loopback(None)));
    for (uri, mime, needle) in [
        ("/", "text/html", "keepsight"),
        ("/app.js", "javascript", "EventSource"),
        ("/style.css", "text/css", "st-out"),
        ("/vendor/uplot/uPlot.iife.min.js", "javascript", "uPlot"),
        ("/vendor/uplot/uPlot.min.css", "text/css", "uplot"),
    ] {
        let req = Request::builder().uri(uri).body(Body::empty()).unwrap();
        let resp = app.clone().oneshot(req).await.unwrap();
        assert_eq!(resp.status(), StatusCode::OK, "{uri}");
        let ct = resp.headers()[header::CONTENT_TYPE].to_str().unwrap().to_owned();
        assert!(ct.contains(mime), "{uri}: {ct}");
        let bytes = axum::body::to_bytes(resp.into_body(), 1 << 22).await.unwrap();
        assert!(String::from_utf8_lossy(&bytes).contains(needle), "{uri} lacks {needle}");
    }
    let (status, _) = call(app.clone(), "GET", "/../Cargo.toml", None, None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    let (status, _) = call(app, "GET", "/vendor/uplot/../../package.json", None, None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
}

/// A command of `seq`, as the station publishes it.
fn command(seq: u64) -> Event {
    let c = json!({"schema": 1, "t": seq as f64 * 0.05, "seq": seq, "yaw_rate": -0.1, "pan_rate": 0.0,
                   "tilt_rate": 0.0, "mode": "J1", "valid_ms": 500});
    Event::Command(serde_json::from_value(c).unwrap())
}

pub(crate) fn recorded_session() -> Vec<Entry> {
    let vehicle = |method| {
        Event::Vehicle(Box::new(VehicleEvent {
            method,
            params: None,
            loop_config: None,
        }))
    };
    let mut entries = vec![
        Entry::new("uav1", 1000.0, vehicle(Method::Proposed)),
        Entry::new("uav2", 1000.0, vehicle(Method::Lsm)),
    ];
    for i in 0..200u32 {
        let t = f64::from(i) * 0.05;
        let mode = if (i / 50) % 2 == 0 { "J1" } else { "Jg" };
        let step = |s: Sample| Event::Sample(Box::new(s));
        entries.push(Entry::new("uav1", 1000.0 + t, step(sample(t, mode, Some(200.0 + t)))));
        entries.push(Entry::new("uav2", 1000.0 + t, step(sample(t, "J1", Some(250.0)))));
        entries.push(Entry::new("uav1", 1000.0 + t, command(u64::from(i))));
    }
    let stale = Event::Link(LinkEvent {
        link: LinkChange::Stale,
    });
    entries.push(Entry::new("uav2", 1010.0, stale));
    entries
}

#[tokio::test]
async fn replay_endpoints_play_pause_and_seek() {
    let (state, handle) = dashboard::replay::replay_state(recorded_session(), 1.0, true, &loopback(Some(TOKEN)));
    let app = dashboard::app(state);
    let (status, text) = call(app.clone(), "GET", "/api/replay", None, None).await;
    assert_eq!(status, StatusCode::OK);
    let st = json_of(&text);
    assert_eq!(st["playing"], false);
    assert!((st["duration_s"].as_f64().unwrap() - 10.0).abs() < 1e-9, "{text}");
    assert_eq!(st["entries"], 2 + 600 + 1);

    let (status, text) = call(app.clone(), "POST", "/api/replay/seek", None, Some(r#"{"t": 5.0}"#)).await;
    assert_eq!(status, StatusCode::OK, "{text}");
    assert!((json_of(&text)["position_s"].as_f64().unwrap() - 5.0).abs() < 1e-9);
    let (_, text) = call(app.clone(), "GET", "/api/fleet", None, None).await;
    let v = json_of(&text);
    assert_eq!(v["mode"], "replay");
    assert_eq!(v["operator_enabled"], false);
    assert_eq!(v["vehicles"][0]["frames"], 101, "{text}");
    assert_eq!(v["vehicles"][0]["mode_switches"], 2);

    let (status, _) = call(app.clone(), "POST", "/api/replay/play", None, Some(r#"{"speed": 4}"#)).await;
    assert_eq!(status, StatusCode::OK);
    handle.advance(Duration::from_secs(2));
    let (_, text) = call(app.clone(), "GET", "/api/replay", None, None).await;
    let st = json_of(&text);
    assert_eq!(st["playing"], false, "the end of the recording stops the clock: {text}");
    assert!((st["position_s"].as_f64().unwrap() - 10.0).abs() < 1e-9);
    let (_, text) = call(app.clone(), "GET", "/api/fleet", None, None).await;
    assert_eq!(json_of(&text)["vehicles"][1]["link"], "stale");

    let (status, _) = call(app.clone(), "POST", "/api/replay/pause", None, None).await;
    assert_eq!(status, StatusCode::OK);
    for bad in [r#"{"t": "x"}"#, r#"{"when": 1}"#, "nope"] {
        let (status, _) = call(app.clone(), "POST", "/api/replay/seek", None, Some(bad)).await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{bad}");
    }
    let (status, _) = call(app.clone(), "POST", "/api/replay/play", None, Some(r#"{"speed": -1}"#)).await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    let (status, _) = call(app, "POST", "/api/uav/uav1/pause", Some(TOKEN), None).await;
    assert_eq!(status, StatusCode::CONFLICT, "a replay must not steer anything");
}

/// Read from `stream` until `done(text)` or the deadline; returns the text.
async fn read_until(stream: &mut tokio::net::TcpStream, deadline: Duration, done: impl Fn(&str) -> bool) -> String {
    let end = Instant::now() + deadline;
    let mut text = String::new();
    let mut buf = vec![0u8; 1 << 16];
    while Instant::now() < end && !done(&text) {
        match tokio::time::timeout(Duration::from_millis(200), stream.read(&mut buf)).await {
            Ok(Ok(0)) => break,
            Ok(Ok(n)) => text.push_str(&String::from_utf8_lossy(&buf[..n])),
            Ok(Err(_)) => break,
            Err(_) => {}
        }
    }
    text
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_stream_batches_every_vehicle_and_stops_on_shutdown() {
    let fleet = small_fleet();
    let state = state_with(Arc::clone(&fleet), &loopback(None));
    let served = serve_dashboard(state).await;
    let addr = served.addr;

    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    stream
        .write_all(b"GET /api/live HTTP/1.1\r\nHost: localhost\r\nAccept: text/event-stream\r\n\r\n")
        .await
        .unwrap();
    let head = read_until(&mut stream, Duration::from_secs(5), |t| t.contains("event: snapshot")).await;
    assert!(head.contains("text/event-stream"), "{head}");
    assert!(head.contains("\"uav2\""), "the snapshot lists every vehicle: {head}");

    let writer = {
        let fleet = Arc::clone(&fleet);
        tokio::spawn(async move {
            for i in 0..40 {
                let t = 2.0 + f64::from(i) * 0.025;
                fleet.record("uav1", sample(t, "J2", Some(210.0)), true);
                fleet.record("uav2", sample(t, "J1", Some(330.0)), true);
                tokio::time::sleep(Duration::from_millis(25)).await;
            }
        })
    };
    let text = read_until(&mut stream, Duration::from_secs(10), |t| {
        t.matches("\"kind\":\"sample\"").count() >= 80
    })
    .await;
    writer.await.unwrap();
    let batches: Vec<Value> = text
        .split("event: batch")
        .skip(1)
        .filter_map(|chunk| {
            let line = chunk.lines().find(|l| l.starts_with("data:"))?;
            serde_json::from_str(line.trim_start_matches("data:").trim()).ok()
        })
        .collect();
    assert!(batches.len() >= 5, "expected several batches in 1 s of data: {text}");
    let mut ids = std::collections::BTreeSet::new();
    let mut samples = 0;
    for b in &batches {
        for e in b["events"].as_array().unwrap() {
            if e["kind"] == "sample" {
                ids.insert(e["id"].as_str().unwrap().to_owned());
                samples += 1;
            }
        }
    }
    assert_eq!(ids.into_iter().collect::<Vec<_>>(), ["uav1", "uav2"]);
    assert_eq!(samples, 80, "every sample of both vehicles arrives");
    // Several samples per batch: batched, not one event per sample.
    assert!(
        batches.len() < samples,
        "{} batches for {samples} samples",
        batches.len()
    );

    // Graceful shutdown ends the open stream and the server.
    let finished = served.shut_down(Duration::from_secs(10)).await;
    assert!(
        matches!(finished, Ok(Ok(Ok(())))),
        "the server did not stop: {finished:?}"
    );
}

/// The environment variable that makes [`recording_survives_kill_9`] the
/// child it starts (the same test, in a process of its own).
const RECORD_CHILD_DIR: &str = "KEEPSIGHT_RECORD_CHILD_DIR";

/// The child side of the kill -9 test: writes numbered entries at about
/// 200 per second for 3 s (progress on stdout), then stops writing and waits
/// to be killed (at most 30 s). At that rate the 64 KiB write buffer alone
/// would hold seconds of data: only the timed flush puts it on disk.
fn record_child_writer(dir: &Path) {
    let rec = Recorder::open(dir, RecordConfig::default()).unwrap();
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < Duration::from_secs(3) {
        rec.write(&Entry::new("uav1", record::now_unix_s(), command(n)))
            .unwrap();
        n += 1;
        if n % 50 == 0 {
            println!("wrote {n}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    println!("idle {n}");
    std::thread::sleep(Duration::from_secs(30));
}

/// Runs itself as the writing child (the test binary again, this test
/// alone, with [`RECORD_CHILD_DIR`] set), so no helper test exists that
/// fails when run on its own (`--include-ignored`).
#[test]
fn recording_survives_kill_9() {
    if let Some(dir) = std::env::var_os(RECORD_CHILD_DIR) {
        record_child_writer(Path::new(&dir));
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut child = Kid::new(
        Command::new(exe)
            .args([
                "--exact",
                "dashboard::recording_survives_kill_9",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(RECORD_CHILD_DIR, dir.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let stdout = child.child().stdout.take().unwrap();
    let mut progress: Vec<(Instant, u64)> = Vec::new();
    let mut idle = None;
    let deadline = Instant::now() + Duration::from_secs(25);
    for line in BufReader::new(stdout).lines() {
        let Ok(line) = line else { break };
        if let Some(n) = line.strip_prefix("wrote ").and_then(|n| n.trim().parse::<u64>().ok()) {
            progress.push((Instant::now(), n));
        }
        if let Some(n) = line.strip_prefix("idle ").and_then(|n| n.trim().parse::<u64>().ok()) {
            idle = Some(n);
            break;
        }
        if Instant::now() > deadline {
            break;
        }
    }
    let written = idle.expect("the child never finished writing");
    assert!(progress.len() >= 5, "the child wrote too little: {progress:?}");
    // Kill -9 a little more than a second after the last write.
    std::thread::sleep(Duration::from_millis(1200));
    child.child().kill().unwrap(); // SIGKILL on Unix
    child.child().wait().unwrap();

    let entries = record::read_all(dir.path()).unwrap();
    for (i, e) in entries.iter().enumerate() {
        assert_eq!(e.seq, i as u64, "a gap or a reorder at {i}");
        assert!(
            matches!(&e.event, Event::Command(c) if c.seq == i as u64),
            "entry {i}: {e:?}"
        );
    }
    assert_eq!(
        entries.len() as u64,
        written,
        "every entry written more than 1 s before kill -9 must read back"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replay_seek_tells_live_clients_to_reload() {
    let (state, handle) = dashboard::replay::replay_state(recorded_session(), 1.0, true, &loopback(None));
    let served = serve_dashboard(state).await;
    let addr = served.addr;
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    stream
        .write_all(b"GET /api/live HTTP/1.1\r\nHost: localhost\r\n\r\n")
        .await
        .unwrap();
    let first = read_until(&mut stream, Duration::from_secs(5), |t| t.contains("\"generation\":0")).await;
    assert!(first.contains("event: snapshot"), "{first}");
    handle.seek(5.0);
    let next = read_until(&mut stream, Duration::from_secs(5), |t| t.contains("\"generation\":1")).await;
    assert!(
        next.contains("\"generation\":1"),
        "no new snapshot after a seek: {next}"
    );
    // The new snapshot carries the fleet as of t = 5 s.
    assert!(next.contains("\"frames\":101"), "{next}");
    // Playing on from there streams batches from the new fleet.
    handle.play(Some(8.0));
    let driver = tokio::spawn(handle.clone().run(tokio::time::sleep(Duration::from_secs(1))));
    let more = read_until(&mut stream, Duration::from_secs(5), |t| t.contains("event: batch")).await;
    assert!(more.contains("\"kind\":\"sample\""), "{more}");
    driver.await.unwrap();
    assert!(served.shut_down(Duration::from_secs(10)).await.is_ok());
}

#[test]
fn replay_command_refuses_bad_input_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing.jsonl");
    let torn = dir.path().join("torn.jsonl");
    std::fs::write(
        &torn,
        "{\"schema\":\"keepsight.record/1\",\"session\":\"s\",\"part\":1,\"opened\":0}\nnot json\n{}\n",
    )
    .unwrap();
    let cases: [(Vec<String>, &str); 3] = [
        (vec![missing.display().to_string()], "nothing.jsonl"),
        (vec![torn.display().to_string()], "line 2"),
        (
            vec![torn.display().to_string(), "--speed".into(), "0".into()],
            "--speed",
        ),
    ];
    for (args, needle) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
            .arg("replay")
            .args(&args)
            .args(["--http", "127.0.0.1:0"])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// Fuzzed requests through the router.
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..Default::default() })]

        /// Any id, query and body: a JSON 4xx or a 200, never a 5xx, a hang or a panic.
        #[test]
        fn arbitrary_api_input_is_answered_with_a_reason(
            id in prop_oneof!["uav1", "uav2", "[ -~]{0,80}"],
            query in "[ -~]{0,40}",
            body in prop_oneof![
                "[ -~]{0,200}",
                any::<f64>().prop_map(|x| format!("{{\"desired_radius_m\": {x}}}")),
                (any::<f64>(), any::<f64>())
                    .prop_map(|(a, b)| format!("{{\"desired_radius_m\": {a}, \"range_limit_m\": {b}}}")),
            ],
            action in prop_oneof!["ranges", "pause", "resume", "history"],
        ) {
            let _ = &action;
            let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
            rt.block_on(async {
                let app = dashboard::app(state_with(small_fleet(), &loopback(Some(TOKEN))));
                let enc: String = id
                    .bytes()
                    .map(|b| if b.is_ascii_alphanumeric() { (b as char).to_string() } else { format!("%{b:02X}") })
                    .collect();
                let (method, uri, body) = if action == "history" {
                    ("GET", format!(
                            "/api/uav/{enc}/history?{}",
                            query
                                .bytes()
                                .map(|b| if b.is_ascii_alphanumeric() || b == b'=' || b == b'&' || b == b'.' || b == b'-' {
                                    (b as char).to_string()
                                } else {
                                    format!("%{b:02X}")
                                })
                                .collect::<String>()
                        ), None)
                } else {
                    ("POST", format!("/api/uav/{enc}/{action}"), Some(body.as_str()))
                };
                let Ok(req) = Request::builder().method(method).uri(&uri).header(header::AUTHORIZATION, format!("Bearer {TOKEN}")).body(Body::from(body.unwrap_or("").to_owned())) else {
                    panic!("the test built an invalid request for {uri}");
                };
                let resp = tokio::time::timeout(Duration::from_secs(10), app.oneshot(req)).await.expect("a request hung").unwrap();
                let status = resp.status();
                let bytes = axum::body::to_bytes(resp.into_body(), 1 << 22).await.unwrap();
                assert!(!status.is_server_error(), "{method} {uri} {body:?}: {status}");
                let v: Value = serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{uri}: not JSON ({e})"));
                if status.is_success() {
                    assert!(v.get("error").is_none());
                } else {
                    assert!(v["error"].as_str().is_some_and(|m| !m.is_empty()), "{uri}: {v}");
                }
            });
        }
    }
}

/// The value of the one sample `series` (name and labels exactly as
/// rendered) in a Prometheus text exposition.
fn series(text: &str, series: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(series)?.strip_prefix(' ')?.trim().parse().ok())
}

/// `/metrics` is derived from the fleet store: the counters the fleet
/// table shows, the time outside `R_M`, rejections by kind, histograms
/// with buckets and the vehicles by state. Before `/metrics` existed the
/// path fell through to the UI's 404.
#[tokio::test]
async fn metrics_are_derived_from_the_fleet() {
    let fleet = small_fleet();
    fleet.reject_kind("uav1", "pixels:order", "pixels: frame out of order");
    fleet.reject_kind("uav1", "pixels:order", "pixels: frame out of order");
    for failsafe in [true, true, false, true] {
        fleet.set_failsafe("uav1", failsafe);
    }
    // The count the vehicle reports of its autopilot's refusals (issue 25).
    let refused = keepsight::wire::AutopilotRefusal::new("DO_SET_MODE OFFBOARD", 176, 1, "asked again in 0.5 s");
    fleet.set_autopilot_refused("uav1", 4, Some(refused));
    // Three frames taken after 2 ms, 30 ms and 400 ms (the last beyond
    // every bucket: a late frame).
    for waited in [0.002, 0.03, 0.4] {
        fleet.frame_waited("uav2", waited);
    }
    let app = dashboard::app(state_with(fleet, &loopback(None)));
    let (status, text) = call(app.clone(), "GET", "/metrics", None, None).await;
    assert_eq!(status, StatusCode::OK, "{text}");
    let v = |s: &str| series(&text, s).unwrap_or_else(|| panic!("no series `{s}` in:\n{text}"));
    assert_eq!(v(r#"keepsight_frames_total{vehicle="uav1"}"#), 20.0);
    assert_eq!(v(r#"keepsight_commands_total{vehicle="uav2"}"#), 20.0);
    assert_eq!(v(r#"keepsight_mode_switches_total{vehicle="uav1"}"#), 1.0);
    assert_eq!(
        v(r#"keepsight_rejections_total{vehicle="uav1",kind="pixels:order"}"#),
        2.0
    );
    assert_eq!(v(r#"keepsight_rejections_total{vehicle="uav2",kind="other"}"#), 1.0);
    // uav2 is beyond R_M (320 m > 300 m) from its first step: 19 intervals of 0.1 s.
    let outside = v(r#"keepsight_outside_range_seconds_total{vehicle="uav2"}"#);
    assert!((outside - 1.9).abs() < 1e-9, "{outside}");
    assert_eq!(v(r#"keepsight_outside_range_seconds_total{vehicle="uav1"}"#), 0.0);
    assert_eq!(v(r#"keepsight_failsafes_total{vehicle="uav1"}"#), 2.0);
    assert_eq!(v(r#"keepsight_failsafes_total{vehicle="uav2"}"#), 0.0);
    assert_eq!(v(r#"keepsight_autopilot_refusals_total{vehicle="uav1"}"#), 4.0);
    assert_eq!(v(r#"keepsight_autopilot_refusals_total{vehicle="uav2"}"#), 0.0);
    // Solve time 120 us every step: all in the 250 us bucket, none in 100 us.
    assert_eq!(v(r#"keepsight_solve_time_seconds_count{vehicle="uav1"}"#), 20.0);
    assert_eq!(
        v(r#"keepsight_solve_time_seconds_bucket{vehicle="uav1",le="0.0001"}"#),
        0.0
    );
    assert_eq!(
        v(r#"keepsight_solve_time_seconds_bucket{vehicle="uav1",le="0.00025"}"#),
        20.0
    );
    let sum = v(r#"keepsight_solve_time_seconds_sum{vehicle="uav1"}"#);
    assert!((sum - 20.0 * 120e-6).abs() < 1e-12, "{sum}");
    assert_eq!(v(r#"keepsight_vehicles{state="stale"}"#), 1.0);
    assert_eq!(v(r#"keepsight_vehicles{state="ok"}"#), 1.0);
    assert_eq!(v(r#"keepsight_vehicles{state="out_of_range"}"#), 0.0);
    assert!(
        text.contains("# TYPE keepsight_frame_latency_seconds histogram"),
        "{text}"
    );
    let wait = |le: &str| {
        v(&format!(
            r#"keepsight_frame_wait_seconds_bucket{{vehicle="uav2",le="{le}"}}"#
        ))
    };
    assert_eq!(
        (wait("0.0025"), wait("0.05"), wait("0.25"), wait("+Inf")),
        (1.0, 2.0, 2.0, 3.0)
    );
    assert_eq!(v(r#"keepsight_frame_wait_seconds_count{vehicle="uav1"}"#), 0.0);
    // No station attached: alive, not ready.
    let (status, body) = call(app.clone(), "GET", "/healthz", None, None).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let (status, body) = call(app, "GET", "/readyz", None, None).await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert!(
        json_of(&body)["error"].as_str().unwrap().contains("no station"),
        "{body}"
    );
}

/// Off loopback, `/metrics` needs the token like every other endpoint.
#[tokio::test]
async fn off_loopback_metrics_need_the_token() {
    let config = DashboardConfig {
        bind: SocketAddr::from(([0, 0, 0, 0], 0)),
        token: Some(TOKEN.to_owned()),
        allowed_hosts: Vec::new(),
    };
    let app = dashboard::app(state_with(small_fleet(), &config));
    let (status, _) = call(app.clone(), "GET", "/metrics", None, None).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    let (status, text) = call(app, "GET", "/metrics", Some(TOKEN), None).await;
    assert_eq!(status, StatusCode::OK);
    assert!(text.contains("keepsight_frames_total"), "{text}");
}

/// Issue 18: a live `keepsight demo --record` scraped by the Prometheus
/// project's own text parser (`tests/py/metrics_check.py`) agrees with the
/// `fleet` queryable, asked over Zenoh by an independent client, which no
/// in-process double could show (the real station, its real counters, a
/// parser we did not write). Then `/readyz` turns 503, naming the
/// recording, once the recording folder is deleted under the station.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_demo_serves_metrics_that_match_the_fleet_queryable() {
    if skip::without_python(
        "dashboard::a_live_demo_serves_metrics_that_match_the_fleet_queryable",
        &["zenoh", "jsonschema", "prometheus_client"],
    ) {
        return;
    }
    let http = SocketAddr::from(([127, 0, 0, 1], free_tcp_port()));
    let zenoh = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let prefix = format!("keepsight-test-metrics-{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let mut demo = spawn_demo(http, &zenoh, &prefix, TOKEN, &["--record", rec.to_str().unwrap()]);
    let end = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some((200, body)) = http_get(http, "/readyz").await
            && json_of(&body)["ready"] == true
            && let Some((200, body)) = http_get(http, "/api/fleet").await
            && json_of(&body)["vehicles"]
                .as_array()
                .is_some_and(|a| a.len() == 3 && a.iter().all(|v| v["frames"].as_u64() > Some(20)))
        {
            break;
        }
        assert!(Instant::now() < end, "the demo never got ready with 3 flying vehicles");
        assert!(demo.child().try_wait().unwrap().is_none(), "the demo exited early");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let out = Command::new("python3")
        .arg(crate::util::root().join("tests/py/metrics_check.py"))
        .args(["--metrics", &format!("http://{http}/metrics")])
        .args(["--endpoint", &zenoh, "--prefix", &prefix])
        .stderr(Stdio::inherit())
        .output()
        .expect("python3 not found");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "metrics_check.py: {stdout}");
    let report = json_of(stdout.trim());
    assert_eq!(report["vehicles"], json!(["uav1", "uav2", "uav3"]), "{report}");
    assert!(report["recording_bytes"].as_f64().unwrap() > 0.0, "{report}");

    // Every series the shipped Grafana dashboard queries is served.
    let (_, text) = http_get(http, "/metrics").await.unwrap();
    let grafana = std::fs::read_to_string(crate::util::root().join("deploy/grafana/keepsight-station.json")).unwrap();
    let grafana: Value = serde_json::from_str(&grafana).unwrap();
    let mut queried = Vec::new();
    for panel in grafana["panels"].as_array().unwrap() {
        for target in panel["targets"].as_array().unwrap() {
            let expr = target["expr"].as_str().unwrap();
            for (i, _) in expr.match_indices("keepsight_") {
                let name: String = expr[i..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                queried.push(name);
            }
        }
    }
    assert!(queried.len() >= 15, "{queried:?}");
    for name in &queried {
        assert!(
            text.lines()
                .any(|l| l.starts_with(&format!("{name}{{")) || l.starts_with(&format!("{name} "))),
            "the Grafana dashboard queries `{name}`, which /metrics does not serve:\n{text}"
        );
    }

    std::fs::remove_dir_all(&rec).unwrap();
    let (status, body) = http_get(http, "/readyz").await.unwrap();
    assert_eq!(status, 503, "{body}");
    let v = json_of(&body);
    assert_eq!(v["ready"], false, "{body}");
    assert!(v["error"].as_str().unwrap().contains("recording"), "{body}");
    let (status, _) = http_get(http, "/healthz").await.unwrap();
    assert_eq!(status, 200);
    let (_, text) = http_get(http, "/metrics").await.unwrap();
    assert_eq!(series(&text, "keepsight_recording_writable"), Some(0.0), "{text}");
    terminate(&mut demo, "keepsight demo", Duration::from_secs(20));
}

/// Issue 18: a real `keepsight demo --record` session exported with
/// `keepsight export --mcap` and read back by the `mcap` package from PyPI
/// (`tests/py/mcap_check.py`), which also reads the recording itself: an
/// independent reader of the format, so a file our own reader would accept
/// but Foxglove's would not fails here.
#[test]
fn a_demo_recording_exports_to_mcap() {
    if skip::without_python("dashboard::a_demo_recording_exports_to_mcap", &["mcap", "jsonschema"]) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args([
            "demo",
            "--vehicles",
            "2",
            "--headless",
            "--speed",
            "8",
            "--duration",
            "20",
        ])
        .args(["--listen", &format!("tcp/127.0.0.1:{}", free_tcp_port())])
        .args(["--prefix", &format!("keepsight-test-mcap-{}", std::process::id())])
        .args(["--record", rec.to_str().unwrap()])
        .args(["--log-format", "json"])
        .stdout(Stdio::null())
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "keepsight demo failed: {log}");
    // `--log-format json`: every log line is one JSON object with a level
    // and a message (the demo's own banner goes to stdout).
    let lines: Vec<&str> = log.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(lines.len() >= 2, "{log}");
    for line in &lines {
        let v: Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("not a JSON log line ({e}): {line}"));
        assert!(v["level"].is_string() && v["fields"]["message"].is_string(), "{line}");
    }
    assert!(lines.iter().any(|l| l.contains("station up")), "{log}");
    let mcap = dir.path().join("out.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["export", "--mcap", mcap.to_str().unwrap(), rec.to_str().unwrap()])
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    assert!(out.status.success(), "keepsight export failed");
    let report = json_of(String::from_utf8_lossy(&out.stdout).trim());
    let channels = report["channels"].as_object().unwrap();
    for id in ["uav1", "uav2"] {
        for kind in ["pixels", "state", "cmd", "sample", "vehicle", "tf"] {
            let topic = format!("/{id}/{kind}");
            assert!(
                channels.get(&topic).and_then(Value::as_u64) > Some(0),
                "no {topic}: {report}"
            );
        }
    }
    let check = Command::new("python3")
        .arg(crate::util::root().join("tests/py/mcap_check.py"))
        .args(["--mcap", mcap.to_str().unwrap(), "--recording", rec.to_str().unwrap()])
        .stderr(Stdio::inherit())
        .output()
        .expect("python3 not found");
    let stdout = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "mcap_check.py: {stdout}");
    let v = json_of(stdout.trim());
    assert_eq!(v["messages"], report["messages"], "{v} vs {report}");
    assert_eq!(v["entries"], report["entries"], "{v} vs {report}");
}

/// Bad input to `keepsight export` gets an error naming the problem.
#[test]
fn export_refuses_a_missing_or_empty_recording() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("out.mcap");
    let missing = dir.path().join("nope");
    let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["export", "--mcap", mcap.to_str().unwrap(), missing.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nope"), "{err}");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["export", "--mcap", mcap.to_str().unwrap(), empty.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no entries"), "{err}");
}

/// The shipped systemd unit passes `systemd-analyze verify` (which also
/// checks that the binaries it runs exist: the test installs the built
/// binary's path in a copy) with no warning, and keeps its state
/// directory, hardening and readiness check. Skips, naming what is
/// missing, where systemd-analyze or curl is not installed.
#[test]
fn the_systemd_unit_verifies() {
    let unit = std::fs::read_to_string(crate::util::root().join("deploy/keepsight-station.service")).unwrap();
    for needed in [
        "StateDirectory=keepsight",
        "--record /var/lib/keepsight/recordings",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
        "CapabilityBoundingSet=\n",
        "LimitNOFILE=",
        "http://127.0.0.1:8080/readyz",
        "KEEPSIGHT_LOG_FORMAT=json",
    ] {
        assert!(unit.contains(needed), "the unit lacks `{needed}`");
    }
    for tool in ["/usr/bin/systemd-analyze", "/usr/bin/curl"] {
        if !Path::new(tool).exists() {
            eprintln!("skipped: {tool} is not installed (apt-get install systemd curl)");
            return;
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("keepsight-station.service");
    std::fs::write(
        &copy,
        unit.replace("/usr/local/bin/keepsight", env!("CARGO_BIN_EXE_keepsight")),
    )
    .unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&copy)
        .output()
        .unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "systemd-analyze verify failed:\n{said}");
    // Unknown keys and bad values are only warnings: none may appear.
    let unit_lines: Vec<&str> = said
        .lines()
        .filter(|l| l.contains("keepsight-station.service"))
        .collect();
    assert!(unit_lines.is_empty(), "systemd-analyze verify warned:\n{said}");
}
