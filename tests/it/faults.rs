//! Faults on loopback: a vehicle process killed and restarted,
//! the station killed (SIGKILL) and restarted as a process, the router
//! between them killed and restarted, the state stream stopping while frames
//! go on, and detection dropping out in bursts. Each test prints its
//! recovery figures (`--nocapture`): from the end of the fault to the first
//! command accepted again, and fails when one is beyond its bound (below).
//!
//! Every session binds 127.0.0.1 on a free port with scouting off and a
//! unique prefix; every wait is bounded in count and time; child processes
//! are killed when their guard drops. The fixtures here (`Kid`, `RawVehicle`,
//! `spawn_router`) are shared with `security`.

use crate::util::net::{client_of, unique_prefix};
use crate::util::process::{Kid, exe, peer_station_toml, spawn_router, spawn_station_process, terminate};
use crate::util::station::{RawVehicle, start_station};
use crate::util::wait::wait_until;
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::station::{Station, StationConfig};
use keepsight::telemetry::{Fleet, LinkState};
use keepsight::vehicle::simulated::{self, VehicleConfig};
use keepsight::wire::Mode;
use keepsight::wire::keys::Keys;
use keepsight::wire::{self, State};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};

// The bounds of the figures these tests measure, ms. Measured in the dev
// profile on the shared 2-core machine (docs/RELIABILITY.md, "Faults
// survived", the range over three runs); each bound leaves several times
// the worst measurement for a loaded machine, and stays below what the
// regression it guards gives.

/// A vanished session (its process killed, or the router between) to its
/// vehicle marked stale: measured 21-22 ms, by the liveliness token going
/// with the session. Without the token only the data timeout
/// (`data_timeout_ms`, 1000 ms) would catch it.
const STALE_WITHIN_MS: f64 = 600.0;
/// A restarted vehicle process (its start included) to its first command:
/// measured 62-152 ms.
const VEHICLE_BACK_WITHIN_MS: f64 = 3000.0;
/// The station killed to the vehicle flying its failsafe: measured 250-323
/// ms (the vehicle runs at 2x, so `valid_ms`, 500 ms of its time, lapses
/// after 250 ms).
const FAILSAFE_WITHIN_MS: f64 = 1000.0;
/// A restarted station process (its start included) to the first command
/// the vehicle accepts: measured 529-587 ms (1799 ms with Zenoh's default
/// reconnection back-off, which rises to 4 s: a longer outage than these
/// tests' would be beyond the bound).
const STATION_BACK_WITHIN_MS: f64 = 3000.0;
/// A restarted router process to the first command accepted through it:
/// measured 274-346 ms (1530 ms with Zenoh's default back-off, as above).
const ROUTER_BACK_WITHIN_MS: f64 = 3000.0;
/// The router started last to the first command through it: measured
/// 519-523 ms.
const ROUTER_LAST_WITHIN_MS: f64 = 3000.0;
/// The state stream back to the first command: measured 43-51 ms.
const STATE_BACK_WITHIN_MS: f64 = 500.0;

/// Fail naming `what` when `d` is beyond `bound_ms`.
#[track_caller]
fn within(what: &str, d: Duration, bound_ms: f64) {
    let ms = d.as_secs_f64() * 1e3;
    assert!(ms <= bound_ms, "{what}: {ms:.0} ms, bound {bound_ms} ms");
}

fn commands(fleet: &Fleet, id: &str) -> u64 {
    fleet.summary(id).map_or(0, |s| s.commands)
}

fn link(fleet: &Fleet, id: &str) -> Option<LinkState> {
    fleet.summary(id).map(|s| s.link)
}

fn spawn_vehicle(id: &str, endpoint: &str, prefix: &str) -> Kid {
    let child = Command::new(exe())
        .args(["vehicle", "--id", id, "--scenario", "static", "--speed", "2"])
        .args(["--duration", "600", "--connect", endpoint, "--prefix", prefix])
        .env_remove("ZENOH_CONFIG")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("cannot start keepsight vehicle");
    Kid(Some(child))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_vehicle_process_goes_stale_and_its_restart_is_commanded_again() {
    let prefix = unique_prefix("vkill");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut kid = spawn_vehicle("vk1", &endpoint, &prefix);
    // A second vehicle that must not notice.
    let _other = spawn_vehicle("vk2", &endpoint, &prefix);
    let first = wait_until(Duration::from_secs(30), || {
        commands(&fleet, "vk1") >= 20 && commands(&fleet, "vk2") >= 20
    })
    .await;
    assert!(first.is_some(), "the vehicle processes were never commanded");
    assert_eq!(link(&fleet, "vk1"), Some(LinkState::Alive));

    // SIGKILL: its liveliness token vanishes with its session.
    let killed = Instant::now();
    kid.kill9();
    let stale = wait_until(Duration::from_secs(5), || link(&fleet, "vk1") == Some(LinkState::Stale))
        .await
        .expect("a killed vehicle was never marked stale");
    let at_kill = commands(&fleet, "vk1");
    let other_at_kill = commands(&fleet, "vk2");
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(commands(&fleet, "vk1"), at_kill, "commands sent to a dead vehicle");
    let other = fleet.summary("vk2").unwrap();
    assert!(
        other.commands > other_at_kill,
        "the other vehicle stopped being commanded"
    );
    assert_eq!((other.link, other.rejected), (LinkState::Alive, 0), "{other:?}");
    let silent = killed.elapsed();

    // The same id restarts with a fresh clock and sequence numbers.
    let _kid2 = spawn_vehicle("vk1", &endpoint, &prefix);
    let recovery = wait_until(Duration::from_secs(30), || commands(&fleet, "vk1") > at_kill)
        .await
        .expect("the restarted vehicle was never commanded");
    let more = wait_until(Duration::from_secs(10), || commands(&fleet, "vk1") > at_kill + 20).await;
    assert!(more.is_some(), "control of the restarted vehicle did not go on");
    let s = fleet.summary("vk1").unwrap();
    assert_eq!(s.link, LinkState::Alive);
    within("killed vehicle to stale", stale, STALE_WITHIN_MS);
    within("vehicle restart to its first command", recovery, VEHICLE_BACK_WITHIN_MS);
    eprintln!(
        "FAULT vehicle kill -9: stale after {:.0} ms; restart (process start included) to the first command: {:.0} ms; \
         no command in {:.0} ms while dead; rejected during restart {}",
        stale.as_secs_f64() * 1e3,
        recovery.as_secs_f64() * 1e3,
        silent.as_secs_f64() * 1e3,
        s.rejected
    );
    station.shutdown().await;
}

/// Latest state heard by the observer, and how many were heard.
fn drain_states(rx: &mut mpsc::Receiver<State>, last: &mut Option<State>) {
    while let Ok(s) = rx.try_recv() {
        *last = Some(s);
    }
}

fn spawn_serve(dir: &Path, prefix: &str, endpoint: &str) -> Kid {
    spawn_station_process(dir, "station", &peer_station_toml(prefix, endpoint), None)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_station_process_killed_with_sigkill_and_restarted_resumes_control() {
    let prefix = unique_prefix("skill");
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let mut station = spawn_serve(dir.path(), &prefix, &endpoint);
    // An observer the vehicle also connects to, so it hears the vehicle
    // while the station is dead.
    let observer = free_loopback_endpoint().unwrap();
    let client = SessionParams::listening_on(&observer).open().await.unwrap();
    let keys = Keys::new(&prefix).unwrap();
    let (tx, mut states) = mpsc::channel::<State>(8192);
    client
        .declare_subscriber(keys.state("sk1"))
        .callback(move |s| {
            if let Ok(m) = wire::decode_state(&s.payload().to_bytes()) {
                let _ = tx.try_send(m);
            }
        })
        .background()
        .await
        .unwrap();
    let (stop_tx, stop) = watch::channel(false);
    let mut v = VehicleConfig::new("sk1", "static", &endpoint);
    v.zenoh.connect.push(observer.clone());
    v.prefix = prefix.clone();
    v.speed = 2.0;
    v.duration_s = Some(600.0);
    v.wait_for_station_s = 20.0;
    let task = tokio::spawn(simulated::run(v, stop));
    let mut last = None;
    let controlled = wait_until(Duration::from_secs(30), || {
        drain_states(&mut states, &mut last);
        last.as_ref().is_some_and(|s| s.failsafe == Some(false) && s.t > 2.0)
    })
    .await;
    assert!(controlled.is_some(), "the vehicle was never under control");

    let killed = Instant::now();
    station.kill9();
    let to_failsafe = wait_until(Duration::from_secs(5), || {
        drain_states(&mut states, &mut last);
        last.as_ref().is_some_and(|s| s.failsafe == Some(true))
    })
    .await
    .expect("the vehicle never flew its failsafe after the station died");
    tokio::time::sleep(Duration::from_millis(1000)).await;
    drain_states(&mut states, &mut last);
    assert_eq!(
        last.as_ref().and_then(|s| s.failsafe),
        Some(true),
        "failsafe left without a station"
    );
    let down = killed.elapsed();

    let _station2 = spawn_serve(dir.path(), &prefix, &endpoint);
    let recovery = wait_until(Duration::from_secs(30), || {
        drain_states(&mut states, &mut last);
        last.as_ref().is_some_and(|s| s.failsafe == Some(false))
    })
    .await
    .expect("control did not resume after the station process restarted");
    within(
        "station kill to the vehicle's failsafe",
        to_failsafe,
        FAILSAFE_WITHIN_MS,
    );
    within(
        "station restart to the first command accepted",
        recovery,
        STATION_BACK_WITHIN_MS,
    );
    eprintln!(
        "FAULT station kill -9: failsafe {:.0} ms after the kill; down {:.0} ms; \
         restart (process start included) to the first command accepted: {:.0} ms",
        to_failsafe.as_secs_f64() * 1e3,
        down.as_secs_f64() * 1e3,
        recovery.as_secs_f64() * 1e3
    );
    let _ = stop_tx.send(true);
    let r = tokio::time::timeout(Duration::from_secs(20), task)
        .await
        .expect("the vehicle did not stop")
        .unwrap()
        .unwrap();
    assert!(r.failsafe_entries >= 1, "{r:?}");
    assert!(r.commands > 0 && r.rejected_cmds == 0, "{r:?}");
    client.close().await.unwrap();
}

/// The router between a client station and a client vehicle is killed
/// (SIGKILL) and restarted on the same endpoint. `secure`: the shipped
/// `deploy/secure/` router (auth + ACL) and credentials, else a plain
/// loopback router. Returns (stale, down, recovery) in ms.
async fn router_restart(secure: bool) -> (f64, f64, f64) {
    let prefix = unique_prefix(if secure { "rsec" } else { "rkill" });
    let endpoint = free_loopback_endpoint().unwrap();
    let files = secure.then(|| crate::security::SecureFiles::new(&prefix, &endpoint));
    let router_cfg = files.as_ref().map(|f| f.path("router.json5"));
    let (station_zenoh, vehicle_zenoh, id) = match &files {
        Some(f) => (
            crate::security::with_file(&f.path("station.json5")),
            crate::security::with_file(&f.path("vehicle-uav1.json5")),
            "uav1",
        ),
        None => (client_of(&endpoint), client_of(&endpoint), "rk1"),
    };
    let mut router = spawn_router(router_cfg.as_deref(), &endpoint);
    let fleet = Fleet::new(256, 256);
    let config = StationConfig {
        prefix: prefix.clone(),
        zenoh: station_zenoh,
        ..StationConfig::default()
    };
    let station = Station::start(config, fleet.clone())
        .await
        .expect("station as a client");
    let (stop_tx, stop) = watch::channel(false);
    let mut v = VehicleConfig::new(id, "static", &endpoint);
    v.zenoh = vehicle_zenoh;
    v.prefix = prefix.clone();
    v.speed = 2.0;
    v.duration_s = Some(600.0);
    let task = tokio::spawn(simulated::run(v, stop));
    let start = Instant::now();
    let first = wait_until(Duration::from_secs(30), || commands(&fleet, id) >= 1).await;
    assert!(first.is_some(), "never commanded through the router");
    // Well under the vehicle's 10 s wait for a station token: it found the
    // token through the router (the ACL lets the query and its answer pass).
    eprintln!(
        "through the router: first command {:.0} ms after the vehicle started",
        start.elapsed().as_secs_f64() * 1e3
    );
    let more = wait_until(Duration::from_secs(30), || commands(&fleet, id) >= 20).await;
    assert!(more.is_some(), "control through the router did not go on");

    let killed = Instant::now();
    router.kill9();
    let stale = wait_until(Duration::from_secs(6), || link(&fleet, id) == Some(LinkState::Stale))
        .await
        .expect("the station never noticed the vehicle was unreachable");
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let at_restart = commands(&fleet, id);
    let down = killed.elapsed();

    let _router2 = spawn_router(router_cfg.as_deref(), &endpoint);
    let recovery = wait_until(Duration::from_secs(40), || commands(&fleet, id) > at_restart)
        .await
        .expect("no command got through after the router restarted");
    let more = wait_until(Duration::from_secs(10), || commands(&fleet, id) > at_restart + 20).await;
    assert!(more.is_some(), "control did not go on after the router restarted");
    assert_eq!(link(&fleet, id), Some(LinkState::Alive));
    let _ = stop_tx.send(true);
    let r = tokio::time::timeout(Duration::from_secs(20), task)
        .await
        .expect("the vehicle did not stop")
        .unwrap()
        .unwrap();
    assert!(r.failsafe_entries >= 1, "no failsafe while the router was down: {r:?}");
    assert_eq!(r.rejected_cmds, 0, "{r:?}");
    station.shutdown().await;
    within("router kill to stale", stale, STALE_WITHIN_MS);
    within(
        "router restart to the first command accepted",
        recovery,
        ROUTER_BACK_WITHIN_MS,
    );
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    (ms(stale), ms(down), ms(recovery))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_router_killed_and_restarted_between_clients_is_routed_through_again() {
    let (stale, down, recovery) = router_restart(false).await;
    eprintln!(
        "FAULT router kill -9: stale {stale:.0} ms after the kill; down {down:.0} ms; \
         router restart (process start included) to the first command accepted: {recovery:.0} ms"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_secure_router_killed_and_restarted_readmits_its_authenticated_clients() {
    let (stale, down, recovery) = router_restart(true).await;
    eprintln!(
        "FAULT secure router (auth + ACL) kill -9: stale {stale:.0} ms after the kill; down {down:.0} ms; \
         router restart (process start included) to the first command accepted: {recovery:.0} ms"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_without_a_fresh_state_get_no_command_until_the_state_returns() {
    let prefix = unique_prefix("nostate");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let lead_ms = StationConfig::default().max_state_lead_ms as f64;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "ns1").await;
    v.fly(1.5, true).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(v.drain().len() >= 10, "no control before the fault");
    let before = fleet.summary("ns1").unwrap().rejected;

    // The state stream stops; frames go on for 1.5 s.
    let last_state_t = v.t;
    let mut frames = Vec::new();
    for i in 0..75 {
        if let Some(seq) = v.pass(i, false, |_| true).await {
            frames.push((seq, v.t - 0.005));
        }
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let cmds = v.drain();
    let frame_t = |seq: u64| frames.iter().find(|(s, _)| *s == seq).map(|(_, t)| *t);
    for (c, _) in &cmds {
        let t = frame_t(c.seq).expect("a command for a frame never sent");
        assert!(
            (t - last_state_t) * 1e3 <= lead_ms + 1e-6,
            "a command on a state {:.0} ms old (limit {lead_ms} ms): {c:?}",
            (t - last_state_t) * 1e3
        );
    }
    let s = fleet.summary("ns1").unwrap();
    let refused = s.rejected - before;
    assert!(
        // Frames lost on a loaded machine's loopback are neither answered
        // nor refused: allow two.
        refused as usize + cmds.len() + 3 >= frames.len() && refused >= 15,
        "{} frames: {} commands, {refused} refused",
        frames.len(),
        cmds.len()
    );
    assert!(
        s.last_rejection
            .as_deref()
            .is_some_and(|r| r.contains("max_state_lead_ms")),
        "{s:?}"
    );
    assert_eq!(s.link, LinkState::Alive, "frames alone keep the link alive");

    // The state returns: the next frame is answered.
    let back = Instant::now();
    let mut first_cmd = None;
    for i in 0..50 {
        v.pass(i, true, |_| true).await;
        if let Some((_, at)) = v.drain().first() {
            first_cmd = Some(at.saturating_duration_since(back));
            break;
        }
    }
    let recovery = first_cmd.expect("no command after the state stream returned");
    within("state stream back to the first command", recovery, STATE_BACK_WITHIN_MS);
    eprintln!(
        "FAULT state stream stopped 1.5 s: {} of {} frames answered (within the {lead_ms} ms lead), {refused} refused; \
         first command {:.0} ms after the state returned",
        cmds.len(),
        frames.len(),
        recovery.as_secs_f64() * 1e3
    );
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn detection_bursts_give_lost_mode_finite_bounded_commands_and_recovery() {
    let prefix = unique_prefix("burst");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let p = keepsight::config::Params::default();
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "db1").await;
    v.fly(1.0, true).await;
    // Bursts of 1, 3, 8 and 20 missed frames, 16 detected frames between.
    let bursts = [1u64, 3, 8, 20];
    let mut plan: Vec<(u64, u64)> = Vec::new(); // (first missed seq, length)
    let mut seq = v.seq + 16;
    for b in bursts {
        plan.push((seq + 1, b));
        seq += b + 16;
    }
    let missed = move |s: u64| plan.iter().any(|(a, n)| s >= *a && s < a + n);
    let last_seq = seq;
    let mut all = Vec::new();
    let mut i = 0usize;
    while v.seq < last_seq && i < 5000 {
        v.pass(i, true, |s| !missed(s)).await;
        i += 1;
        all.extend(v.drain());
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    all.extend(v.drain());
    let mut prev_yaw: Option<f64> = None;
    for (c, _) in &all {
        assert!(
            c.yaw_rate.is_finite() && c.pan_rate.is_finite() && c.tilt_rate.is_finite(),
            "{c:?}"
        );
        assert!(c.yaw_rate.abs() <= p.uav.yaw_rate_max + 1e-9, "{c:?}");
        assert!(c.pan_rate.abs() <= p.gimbal.pan_rate_max + 1e-9, "{c:?}");
        assert!(c.tilt_rate.abs() <= p.gimbal.tilt_rate_max + 1e-9, "{c:?}");
        if let Some(y) = prev_yaw {
            assert!(
                (c.yaw_rate - y).abs() <= p.uav.yaw_rate_step_max + 1e-9,
                "yaw step: {y} -> {c:?}"
            );
        }
        prev_yaw = Some(c.yaw_rate);
    }
    let mode_of = |s: u64| all.iter().find(|(c, _)| c.seq == s).map(|(c, _)| c.mode);
    let mut seq = last_seq - bursts.iter().map(|b| b + 16).sum::<u64>();
    let mut report = Vec::new();
    let mut answered_in_bursts = 0u64;
    for b in bursts {
        let (first, end) = (seq + 1, seq + 1 + b);
        let lost = (first..end)
            .filter(|s| mode_of(*s).is_some_and(|m| m == Mode::Lost))
            .count();
        let answered = (first..end).filter(|s| mode_of(*s).is_some()).count();
        // Frames after the burst until a command leaves `lost`.
        let back = (end..end + 16).find(|s| mode_of(*s).is_some_and(|m| m != Mode::Lost));
        let back = back.unwrap_or_else(|| panic!("control never left `lost` after a {b}-frame burst"));
        assert_eq!(lost, answered, "a {b}-frame burst was answered in a tracking mode");
        answered_in_bursts += answered as u64;
        report.push(format!(
            "{b} missed -> lost {lost}/{b}, back after {} frame(s)",
            back - end + 1
        ));
        seq += b + 16;
    }
    let missed_total: u64 = bursts.iter().sum();
    // Every missed frame is answered (in `lost`), bar two lost on loopback.
    assert!(
        answered_in_bursts + 2 >= missed_total,
        "{answered_in_bursts} of {missed_total} missed frames answered"
    );
    crate::util::station::assert_nothing_refused(&fleet, "db1");
    eprintln!(
        "FAULT detection bursts: {} commands, all finite and within limits; {}",
        all.len(),
        report.join("; ")
    );
    station.shutdown().await;
}

#[test]
fn keepsight_router_prints_its_endpoint_routes_and_exits_0_on_sigterm() {
    let endpoint = free_loopback_endpoint().unwrap();
    let mut router = spawn_router(None, &endpoint);
    // It routes: a client publishes, another client hears it.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let prefix = unique_prefix("rtr");
    let heard = rt.block_on(async {
        let a = client_of(&endpoint).open().await.unwrap();
        let b = client_of(&endpoint).open().await.unwrap();
        let key = format!("{prefix}/ping");
        let sub = b.declare_subscriber(&key).await.unwrap();
        let mut heard = None;
        for i in 0..50u32 {
            a.put(&key, i.to_string()).await.unwrap();
            if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(100), sub.recv_async()).await {
                heard = Some(s.payload().try_to_string().map(|s| s.into_owned()).unwrap_or_default());
                break;
            }
        }
        a.close().await.unwrap();
        b.close().await.unwrap();
        heard
    });
    assert!(heard.is_some(), "nothing routed between two clients");
    terminate(&mut router, "keepsight router", Duration::from_secs(10));
    router.0 = None;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_station_and_a_vehicle_started_before_the_secure_router_join_when_it_comes_up() {
    let prefix = unique_prefix("late");
    let endpoint = free_loopback_endpoint().unwrap();
    let files = crate::security::SecureFiles::new(&prefix, &endpoint);
    let fleet = Fleet::new(64, 64);
    let config = StationConfig {
        prefix: prefix.clone(),
        zenoh: crate::security::with_file(&files.path("station.json5")),
        ..StationConfig::default()
    };
    // The shipped client configs (`timeout_ms: -1`) wait for the router.
    let starting = tokio::spawn(Station::start(config, fleet.clone()));
    let (stop_tx, stop) = watch::channel(false);
    let mut v = VehicleConfig::new("uav1", "static", &endpoint);
    v.zenoh = crate::security::with_file(&files.path("vehicle-uav1.json5"));
    v.prefix = prefix.clone();
    v.speed = 2.0;
    v.duration_s = Some(600.0);
    v.wait_for_station_s = 30.0;
    let task = tokio::spawn(simulated::run(v, stop));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(commands(&fleet, "uav1"), 0, "commanded with no router");

    assert!(!starting.is_finished(), "the station started without its router");
    let router_up = Instant::now();
    let _router = spawn_router(Some(&files.path("router.json5")), &endpoint);
    let station = tokio::time::timeout(Duration::from_secs(20), starting)
        .await
        .expect("the station still waits after the router came up")
        .unwrap()
        .expect("the station did not start once the router was up");
    wait_until(Duration::from_secs(30), || commands(&fleet, "uav1") > 0)
        .await
        .expect("no command after the router came up");
    let up = router_up.elapsed();
    let more = wait_until(Duration::from_secs(10), || commands(&fleet, "uav1") > 20).await;
    assert!(more.is_some(), "control did not go on");
    within("router started last to the first command", up, ROUTER_LAST_WITHIN_MS);
    eprintln!(
        "FAULT router started last (secure configs): first command {:.0} ms after the router process was spawned",
        up.as_secs_f64() * 1e3
    );
    let _ = stop_tx.send(true);
    let r = tokio::time::timeout(Duration::from_secs(20), task)
        .await
        .expect("the vehicle did not stop")
        .unwrap()
        .unwrap();
    assert!(r.commands > 0, "{r:?}");
    station.shutdown().await;
}
