//! Nothing silently stops or steals control: each test reproduces one way
//! in which a single message, a reboot or a local process used to take a
//! vehicle out of control while the fleet view still said "alive", and
//! asserts that the victim is commanded again within a stated bound (or that
//! the attempt is refused and counted). All on loopback, scouting off, free
//! ports, unique prefixes, every wait bounded.

use crate::util::net::unique_prefix;
use crate::util::process::{peer_station_toml, spawn_station_process};
use crate::util::station::{RawVehicle, pixels_msg, start_station, state_msg};
use crate::util::wait::wait_until;
use keepsight::record::{Event, read_all};
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::telemetry::LinkState;
use keepsight::vehicle::gate::Refusal;
use keepsight::vehicle::simulated::{self, VehicleConfig};
use keepsight::wire::keys::Keys;
use keepsight::wire::{self, Cmd};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Commands received for frames after `after_seq`.
fn commands_after(v: &mut RawVehicle, after_seq: u64) -> usize {
    v.drain().iter().filter(|(c, _)| c.seq > after_seq).count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_frame_with_the_largest_seq_does_not_lock_out_the_vehicle() {
    let prefix = unique_prefix("seqlock");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    v.fly(1.0, true).await;
    // One frame with seq 2^64 - 1 and a fresh t.
    let forged = pixels_msg(v.t, u64::MAX, true);
    v.session
        .put(v.keys.pixels("uav1"), wire::encode(&forged))
        .await
        .unwrap();
    let before = v.seq;
    v.drain();
    v.fly(1.5, true).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let n = commands_after(&mut v, before);
    println!("integrity: forged seq 2^64-1: {n} commands for the next 1.5 s of frames");
    // About 25 frames in 1.5 s: all but the first few are answered.
    assert!(n >= 20, "only {n} commands for ~25 frames after the forged frame");
    let s = fleet.summary("uav1").unwrap();
    assert_eq!(s.link, LinkState::Alive);
    assert!(
        s.last_rejection.as_deref().unwrap_or("").contains("leaps"),
        "the forged frame is counted as a leap: {:?}",
        s.last_rejection
    );
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clock_and_seq_restart_with_the_session_up_resets_the_ordering() {
    let prefix = unique_prefix("restart");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    v.t = 100.0;
    v.fly(1.5, true).await;
    // The autopilot behind the bridge reboots: t and seq start again at 0.
    v.t = 0.0;
    v.seq = 0;
    v.drain();
    let restarted = Instant::now();
    let mut first = None;
    for i in 0..75 {
        v.pass(i, true, |_| true).await;
        if first.is_none() && !v.drain().is_empty() {
            first = Some(restarted.elapsed());
        }
    }
    let first = first.expect("no command after the restart in 1.5 s");
    println!(
        "integrity: clock restart: first command {} ms after the restart",
        first.as_millis()
    );
    // Three refused frames (about 190 ms at 16 Hz), then control.
    assert!(
        first < Duration::from_millis(600),
        "first command {first:?} after the restart"
    );
    assert_eq!(fleet.summary("uav1").unwrap().link, LinkState::Alive);
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refused_messages_do_not_keep_a_vehicle_alive() {
    let prefix = unique_prefix("refusedalive");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    v.fly(0.6, true).await;
    // Then only states repeating an old time: each is refused. (The first
    // message after the vehicle goes stale is taken as a restart and brings
    // it back, so the stale event is watched on the live stream.)
    let mut live = fleet.subscribe();
    let old = state_msg(v.t - 0.3);
    let start = Instant::now();
    let mut stale = None;
    while stale.is_none() && start.elapsed() < Duration::from_secs(4) {
        let _ = v.session.put(v.keys.state("uav1"), wire::encode(&old)).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
        while let Ok(e) = live.try_recv() {
            if let keepsight::telemetry::LiveEvent::Vehicle { summary } = e {
                if summary.link == LinkState::Stale && stale.is_none() {
                    stale = Some(start.elapsed());
                }
            }
        }
    }
    let stale = stale.expect("a vehicle sending only refused messages stayed alive");
    println!("integrity: only refused states: stale after {} ms", stale.as_millis());
    assert!(stale < Duration::from_millis(1500), "stale after {stale:?}");
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_vehicle_alive_without_commands_is_flagged_uncommanded_with_the_reason() {
    let prefix = unique_prefix("uncmd");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    // States only: alive, but no frame, so no command.
    for _ in 0..50 {
        v.pass(0, true, |_| true).await;
    }
    let s = fleet.summary("uav1").unwrap();
    assert_eq!(s.link, LinkState::Alive);
    assert!(s.uncommanded, "alive for 1 s without a command, not flagged");
    let reason = s.uncommanded_reason.unwrap_or_default();
    assert!(reason.contains("no command sent within valid_ms"), "{reason}");
    // Frames again: commanded, the flag clears.
    v.fly(0.6, true).await;
    let cleared = wait_until(Duration::from_secs(2), || {
        fleet.summary("uav1").is_some_and(|s| !s.uncommanded)
    })
    .await;
    assert!(cleared.is_some(), "the flag did not clear once commanded");
    // The vehicle says it follows another station: flagged again.
    for i in 0..30 {
        let mut st = state_msg(v.t + 0.02);
        v.t += 0.02;
        st.cmd_station = Some("other".into());
        st.cmds_refused = Some(3);
        st.cmd_refusal = Some(Refusal::Superseded.as_str().into());
        let _ = v.session.put(v.keys.state("uav1"), wire::encode(&st)).await;
        if i % 3 == 2 {
            v.seq += 1;
            let p = pixels_msg(v.t - 0.005, v.seq, true);
            let _ = v.session.put(v.keys.pixels("uav1"), wire::encode(&p)).await;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let s = fleet.summary("uav1").unwrap();
    assert!(s.uncommanded);
    assert!(
        s.uncommanded_reason
            .as_deref()
            .unwrap_or("")
            .contains("follows station `other`"),
        "{:?}",
        s.uncommanded_reason
    );
    assert_eq!(s.vehicle_refused_cmds, 3);
    station.shutdown().await;
}

/// A simulated vehicle on `static`, 2x, for `seconds` of simulated time.
fn sim_vehicle(id: &str, endpoint: &str, prefix: &str, seconds: f64) -> VehicleConfig {
    let mut c = VehicleConfig::new(id, "static", endpoint);
    c.prefix = prefix.to_owned();
    c.speed = 2.0;
    c.duration_s = Some(seconds);
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_forged_command_neither_locks_out_the_station_nor_goes_unnoticed() {
    let prefix = unique_prefix("cmdlock");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    // The forger: a peer on the same network that the vehicle reaches, as
    // in the default deployment.
    let forger_at = free_loopback_endpoint().unwrap();
    let forger = SessionParams::listening_on(&forger_at).open().await.unwrap();
    let (_stop_tx, stop) = watch::channel(false);
    let mut config = sim_vehicle("uav1", &endpoint, &prefix, 16.0);
    config.zenoh.connect.push(forger_at);
    let task = tokio::spawn(simulated::run(config, stop));
    let keys = Keys::new(&prefix).unwrap();
    let started = wait_until(Duration::from_secs(10), || {
        fleet.summary("uav1").is_some_and(|s| s.commands > 20)
    })
    .await;
    assert!(started.is_some(), "the vehicle was never commanded");
    let forged = Cmd {
        schema: 1,
        t: 1.0,
        seq: u64::MAX,
        yaw_rate: 0.3,
        pan_rate: 0.0,
        tilt_rate: 0.0,
        mode: keepsight::wire::Mode::J1,
        valid_ms: 60_000,
        station: "ground".into(),
        term: u64::MAX,
    };
    forger.put(keys.cmd("uav1"), wire::encode(&forged)).await.unwrap();
    let report = tokio::time::timeout(Duration::from_secs(30), task)
        .await
        .expect("vehicle run timed out")
        .unwrap()
        .unwrap();
    assert!(
        report.refused_cmds >= 1,
        "the forged command was not refused: {report:?}"
    );
    assert_eq!(report.failsafe_entries, 0, "the vehicle lost control: {report:?}");
    let answered = report.answered as f64 / report.frames as f64;
    println!(
        "integrity: forged cmd: refused {}, failsafe entries {}, answered {:.3}",
        report.refused_cmds, report.failsafe_entries, answered
    );
    assert!(answered > 0.9, "only {answered:.3} of frames answered");
    // The station heard of the refusal through the vehicle's state.
    let noticed = wait_until(Duration::from_secs(2), || {
        fleet.summary("uav1").is_some_and(|s| s.vehicle_refused_cmds >= 1)
    })
    .await;
    assert!(noticed.is_some(), "the refusal never reached the fleet view");
    forger.close().await.unwrap();
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_on_a_thousand_ids_creates_no_vehicle_and_stale_vehicles_are_forgotten() {
    let prefix = unique_prefix("ghosts");
    let (station, fleet, endpoint) = start_station(&prefix, |c| c.forget_stale_s = 1.0).await;
    let spammer = SessionParams::connecting_to(&endpoint).open().await.unwrap();
    let keys = Keys::new(&prefix).unwrap();
    for i in 0..1000 {
        spammer.put(keys.pixels(&format!("g{i}")), vec![b'x']).await.unwrap();
    }
    let counted = wait_until(Duration::from_secs(5), || fleet.station().refused_unknown >= 1000).await;
    assert!(counted.is_some(), "refused {} of 1000", fleet.station().refused_unknown);
    assert!(fleet.snapshot().is_empty(), "{} ghost vehicles", fleet.snapshot().len());
    // A real vehicle next is commanded at once.
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "real").await;
    v.fly(1.0, true).await;
    tokio::time::sleep(Duration::from_millis(150)).await;
    let n = v.drain().len();
    assert!(n >= 12, "only {n} commands for ~16 frames");
    // Silent for the data timeout plus forget_stale_s: forgotten.
    let gone = wait_until(Duration::from_secs(5), || fleet.summary("real").is_none()).await;
    assert!(gone.is_some(), "a stale vehicle was never forgotten");
    assert_eq!(fleet.station().forgotten, 1);
    spammer.close().await.unwrap();
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_rejections_is_aggregated_in_the_recording() {
    let prefix = unique_prefix("flood");
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let (station, fleet, endpoint) = start_station(&prefix, |c| c.record_dir = Some(rec.clone())).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    v.fly(0.5, true).await;
    let sent = 5000u64;
    for i in 0..sent {
        let _ = v.session.put(v.keys.pixels("uav1"), format!("garbage {i}")).await;
    }
    v.fly(1.5, true).await;
    let counted = wait_until(Duration::from_secs(3), || {
        fleet.summary("uav1").is_some_and(|s| s.rejected >= sent)
    })
    .await;
    let rejected = fleet.summary("uav1").unwrap().rejected;
    assert!(counted.is_some(), "rejected {rejected} of {sent}");
    let flood_at = Instant::now();
    station.shutdown().await;
    let entries = read_all(&rec).unwrap();
    let rejections: Vec<_> = entries
        .iter()
        .filter_map(|e| match &e.event {
            Event::Rejected(r) => Some(r),
            _ => None,
        })
        .collect();
    let total: u64 = rejections.iter().map(|r| r.n).sum();
    assert_eq!(total, rejected, "every rejection is counted in the recording");
    assert!(
        rejections.len() <= 4,
        "{} rejection lines for {sent} rejections in about 2 s",
        rejections.len()
    );
    let bytes: u64 = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    println!(
        "integrity: flood: {rejected} rejections in {} lines, recording {bytes} bytes ({} ms after the flood)",
        rejections.len(),
        flood_at.elapsed().as_millis()
    );
    assert!(bytes < 400_000, "the recording grew to {bytes} bytes");
}

/// Fly until the station process answers (it needs a moment to start),
/// at most 10 s.
async fn fly_until_commanded(v: &mut RawVehicle) {
    for _ in 0..20 {
        v.fly(0.5, true).await;
        if !v.drain().is_empty() {
            return;
        }
    }
    panic!("the station process never commanded");
}

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    keepsight::bench::fleet::parse_vm_rss(&status).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hundred_megabyte_put_is_not_reassembled_by_the_station() {
    let prefix = unique_prefix("bigput");
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let station = spawn_station_process(dir.path(), "station", &peer_station_toml(&prefix, &endpoint), None);
    let pid = station.0.as_ref().unwrap().id();
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    fly_until_commanded(&mut v).await;
    v.fly(0.5, true).await;
    let before = rss_kib(pid);
    let big = vec![b'{'; 100 << 20];
    let put = tokio::time::timeout(
        Duration::from_secs(20),
        v.session
            .put(v.keys.pixels("uav1"), big)
            .congestion_control(zenoh::qos::CongestionControl::Block),
    )
    .await;
    assert!(put.is_ok(), "the 100 MB put blocked for 20 s");
    v.drain();
    let seq0 = v.seq;
    v.fly(1.0, true).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let after = rss_kib(pid);
    let n = commands_after(&mut v, seq0);
    println!("integrity: 100 MB put: station RSS {before} KiB -> {after} KiB; {n} commands after");
    assert!(
        after < before + 20 * 1024,
        "station RSS grew from {before} to {after} KiB"
    );
    assert!(n >= 12, "only {n} commands after the big put");
    drop(station);
}

/// The open file descriptors of process `pid`.
fn fds(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, Iterator::count)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_dashboard_connections_are_capped_and_timed_out_and_vehicles_stay_commanded() {
    let prefix = unique_prefix("fdflood");
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let station = spawn_station_process(
        dir.path(),
        "station",
        &peer_station_toml(&prefix, &endpoint),
        Some(port),
    );
    let pid = station.0.as_ref().unwrap().id();
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    fly_until_commanded(&mut v).await;
    let base_fds = fds(pid);
    // 400 half-open connections that never send a byte.
    let mut idle = Vec::new();
    for _ in 0..400 {
        if let Ok(s) = tokio::net::TcpStream::connect(("127.0.0.1", port)).await {
            idle.push(s);
        }
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let held = fds(pid);
    println!(
        "integrity: dashboard flood: station fds {base_fds} -> {held} with {} idle connections",
        idle.len()
    );
    assert!(
        held <= base_fds + keepsight::dashboard::MAX_CONNECTIONS + 8,
        "the station holds {held} descriptors (from {base_fds})"
    );
    // The vehicle is still commanded while the connections are held.
    let seq0 = v.seq;
    v.fly(1.0, true).await;
    tokio::time::sleep(Duration::from_millis(150)).await;
    let n = commands_after(&mut v, seq0);
    assert!(n >= 12, "only {n} commands during the flood");
    // Within the header-read timeout (plus slack) the idle ones are closed.
    let limit = keepsight::dashboard::HEADER_READ_TIMEOUT + Duration::from_secs(4);
    let closed = wait_until(limit, || fds(pid) <= base_fds + 4).await;
    println!(
        "integrity: idle connections closed after {closed:?}; station fds {}",
        fds(pid)
    );
    assert!(closed.is_some(), "idle connections still open: {} fds", fds(pid));
    drop(idle);
    drop(station);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_is_reported_in_the_fleet_view_and_control_goes_on() {
    // A real full disk: a 96 KiB tmpfs (root only; skipped otherwise).
    let dir = tempfile::tempdir().unwrap();
    let mnt = dir.path().join("small");
    std::fs::create_dir(&mnt).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=96k", "tmpfs"])
        .arg(&mnt)
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipped: cannot mount a tmpfs here (needs root and mount(8))");
        return;
    }
    struct Unmount(std::path::PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).status();
        }
    }
    let _unmount = Unmount(mnt.clone());
    let prefix = unique_prefix("diskfull");
    let rec = mnt.join("rec");
    let (station, fleet, endpoint) = start_station(&prefix, |c| c.record_dir = Some(rec.clone())).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    let mut noticed = false;
    for _ in 0..24 {
        v.fly(0.5, true).await;
        if fleet.station().recording_error.is_some() {
            noticed = true;
            break;
        }
    }
    assert!(noticed, "96 KiB filled, but no recording error in the fleet view");
    let seq0 = v.seq;
    v.drain();
    v.fly(1.0, true).await;
    tokio::time::sleep(Duration::from_millis(150)).await;
    let n = commands_after(&mut v, seq0);
    assert!(n >= 12, "only {n} commands with the disk full");
    station.shutdown().await;
}

#[tokio::test]
async fn the_dashboard_refuses_other_host_names_and_sends_its_security_headers() {
    use axum::body::Body;
    use axum::http::{Request, StatusCode, header};
    use keepsight::dashboard::{self, AppState, DashboardConfig};
    use tower::ServiceExt;
    let fleet = keepsight::telemetry::Fleet::new(16, 16);
    let (op, _rx) = tokio::sync::mpsc::channel(4);
    let config = DashboardConfig {
        allowed_hosts: vec!["station.field".to_owned()],
        ..DashboardConfig::default()
    };
    let app = dashboard::app(AppState::new(fleet, op, &config));
    let get = |host: &str, uri: &str| {
        Request::builder()
            .uri(uri)
            .header(header::HOST, host)
            .body(Body::empty())
            .unwrap()
    };
    // A DNS-rebinding page reaches the dashboard under its own name.
    for host in [
        "attacker.example",
        "attacker.example:8080",
        "127.0.0.1.attacker.example",
    ] {
        let r = app.clone().oneshot(get(host, "/api/fleet")).await.unwrap();
        assert_eq!(r.status(), StatusCode::MISDIRECTED_REQUEST, "{host}");
    }
    for (host, uri) in [
        ("127.0.0.1:8080", "/api/fleet"),
        ("localhost:8080", "/api/fleet"),
        ("station.field:8080", "/"),
        ("[::1]:8080", "/api/nothing"),
    ] {
        let r = app.clone().oneshot(get(host, uri)).await.unwrap();
        assert_ne!(r.status(), StatusCode::MISDIRECTED_REQUEST, "{host}");
        let h = r.headers();
        assert_eq!(h.get(header::X_CONTENT_TYPE_OPTIONS).unwrap(), "nosniff", "{uri}");
        assert_eq!(h.get(header::X_FRAME_OPTIONS).unwrap(), "DENY", "{uri}");
        let csp = h.get(header::CONTENT_SECURITY_POLICY).unwrap().to_str().unwrap();
        assert!(csp.contains("frame-ancestors 'none'"), "{uri}: {csp}");
    }
}
