//! The smaller ways of issue 30 around the station's own edges: idle live
//! streams and reconnecting idle sockets against the dashboard, terminal
//! colour codes in a log that is not a terminal, and a local path in an
//! unauthenticated reply. Real sockets against the real dashboard server
//! (hyper, axum) and a real `keepsight serve` process; loopback only, every
//! wait bounded.

use crate::util::attack::StationProcess;
use crate::util::net::{http_get, serve_dashboard, unique_prefix};
use crate::util::station::start_station;
use crate::util::wait::wait_until;
use keepsight::dashboard::{AppState, DashboardConfig};
use keepsight::session::free_loopback_endpoint;
use keepsight::telemetry::Fleet;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

const TOKEN: &str = "attack-http-token";

fn dashboard_state(fleet: Arc<Fleet>) -> AppState {
    let (op, _rx) = tokio::sync::mpsc::channel(4);
    let config = DashboardConfig {
        token: Some(TOKEN.to_owned()),
        ..DashboardConfig::default()
    };
    AppState::new(fleet, op, &config)
}

/// Open `GET /api/live` on `addr` (with the operator token when `token`)
/// and read until its first `snapshot` event, at most 3 s: whether it came.
async fn live_snapshot(addr: SocketAddr, token: bool) -> bool {
    let Ok(Ok(mut s)) = tokio::time::timeout(Duration::from_secs(2), tokio::net::TcpStream::connect(addr)).await else {
        return false;
    };
    let auth = if token {
        format!("Authorization: Bearer {TOKEN}\r\n")
    } else {
        String::new()
    };
    let req = format!("GET /api/live HTTP/1.1\r\nHost: localhost\r\n{auth}\r\n");
    if s.write_all(req.as_bytes()).await.is_err() {
        return false;
    }
    let mut seen = Vec::new();
    let end = Instant::now() + Duration::from_secs(3);
    let mut buf = [0u8; 4096];
    while Instant::now() < end {
        match tokio::time::timeout(end.saturating_duration_since(Instant::now()), s.read(&mut buf)).await {
            Ok(Ok(n)) if n > 0 => {
                seen.extend_from_slice(&buf[..n]);
                if String::from_utf8_lossy(&seen).contains("event: snapshot") {
                    return true;
                }
            }
            _ => break,
        }
    }
    false
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_live_streams_never_keep_the_operators_view_out() {
    let served = serve_dashboard(dashboard_state(Fleet::new(16, 16))).await;
    // As many live streams as the dashboard takes, opened and never read.
    let mut idle = Vec::new();
    for _ in 0..keepsight::dashboard::MAX_LIVE_CLIENTS {
        let mut s = tokio::net::TcpStream::connect(served.addr).await.unwrap();
        s.write_all(b"GET /api/live HTTP/1.1\r\nHost: localhost\r\n\r\n")
            .await
            .unwrap();
        idle.push(s);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    // The operator's view (with the token) and a second one get in.
    let operator = live_snapshot(served.addr, true).await;
    let second = live_snapshot(served.addr, true).await;
    let anonymous = live_snapshot(served.addr, false).await;
    println!(
        "attacks: {} idle live streams: operator's view {operator}, a second operator view {second}, an anonymous one {anonymous}",
        idle.len()
    );
    assert!(operator && second, "the operator's live view was kept out");
    assert!(anonymous, "a new client was kept out by streams nobody reads");
    drop(idle);
    let _ = served.shut_down(Duration::from_secs(5)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reconnecting_idle_dashboard_sockets_do_not_lock_the_operator_out() {
    let served = serve_dashboard(dashboard_state(Fleet::new(16, 16))).await;
    let addr = served.addr;
    // More idle sockets than the dashboard's cap, each reconnected as soon
    // as the dashboard closes it, for as long as the probes run.
    let stop = Arc::new(AtomicBool::new(false));
    let opened = Arc::new(AtomicU64::new(0));
    let mut attackers = Vec::new();
    for _ in 0..keepsight::dashboard::MAX_CONNECTIONS + 64 {
        let (stop, opened) = (stop.clone(), opened.clone());
        attackers.push(tokio::spawn(async move {
            let mut buf = [0u8; 64];
            while !stop.load(Ordering::Relaxed) {
                let Ok(mut s) = tokio::net::TcpStream::connect(addr).await else {
                    tokio::time::sleep(Duration::from_millis(10)).await;
                    continue;
                };
                opened.fetch_add(1, Ordering::Relaxed);
                // Idle until the dashboard closes it (or a second passes).
                let _ = tokio::time::timeout(Duration::from_secs(1), s.read(&mut buf)).await;
            }
        }));
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut answered = 0;
    let probes = 14;
    for _ in 0..probes {
        if matches!(http_get(addr, "/api/fleet").await, Some((200, _))) {
            answered += 1;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    stop.store(true, Ordering::Relaxed);
    for a in attackers {
        let _ = tokio::time::timeout(Duration::from_secs(3), a).await;
    }
    println!(
        "attacks: {} reconnecting idle sockets ({} connections opened): {answered} of {probes} operator probes answered",
        keepsight::dashboard::MAX_CONNECTIONS + 64,
        opened.load(Ordering::Relaxed)
    );
    assert_eq!(answered, probes, "the operator was locked out");
    let _ = served.shut_down(Duration::from_secs(5)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_log_that_is_not_a_terminal_carries_no_colour_codes() {
    let prefix = unique_prefix("plainlog");
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let toml =
        format!("name = \"ground\"\nprefix = \"{prefix}\"\n[zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n");
    let st = StationProcess::spawn(dir.path(), "station", &toml, None, None, None);
    let up = wait_until(Duration::from_secs(20), || st.log_text().contains("station up")).await;
    let log = st.log_text();
    assert!(up.is_some(), "the station never said it was up:\n{log}");
    let escapes = log.bytes().filter(|b| *b == 0x1b).count();
    println!(
        "attacks: log to a file: {} lines, {escapes} escape bytes",
        log.lines().count()
    );
    assert_eq!(escapes, 0, "colour codes in a log file:\n{log:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readyz_names_no_local_path() {
    let prefix = unique_prefix("readyzpath");
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("secret-mission-folder");
    let (station, fleet, _endpoint) = start_station(&prefix, |c| c.record_dir = Some(rec.clone())).await;
    let served = serve_dashboard(AppState::new(fleet, station.operator(), &DashboardConfig::default())).await;
    let (status, body) = http_get(served.addr, "/readyz").await.expect("no /readyz answer");
    println!("attacks: /readyz {status}: {body}");
    assert_eq!(status, 200, "{body}");
    assert!(
        !body.contains("secret-mission-folder"),
        "/readyz shows the recording folder: {body}"
    );
    assert!(
        !body.contains(&*dir.path().to_string_lossy()),
        "/readyz shows a local path: {body}"
    );
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["recording"]["writable"], true, "{body}");
    let _ = served.shut_down(Duration::from_secs(5)).await;
    station.shutdown().await;
}
