//! Nothing silently stops control, round two: an attacker on the same
//! network as a peer-mode station (`docs/SECURITY.md`: anyone who reaches
//! it), played by the independent Python eclipse-zenoh client
//! (`tests/py/attacker.py`) or a raw socket, tries each way out of control
//! of issue 30. Each test asserts that the live vehicles keep being
//! commanded as an unattacked vehicle beside them is (no failsafe, their
//! share of frames answered within a stated tolerance), or that the attempt
//! is refused and counted. A double could not show any of it: the forged
//! messages cross a real Zenoh network, the victims are the real simulated
//! vehicle with its command gate, and the station is the real one (a
//! `keepsight serve` process where its CPU, memory and descriptors are
//! measured). Loopback only, scouting off, free ports, every wait bounded.

use crate::util::attack::{
    ATTACKER_NEEDS, Attacker, StationProcess, answered, assert_as_unattacked, fly_all, sim_vehicle,
};
use crate::util::net::unique_prefix;
use crate::util::skip;
use crate::util::station::{RawVehicle, pixels_msg, start_station, state_msg};
use crate::util::wait::wait_until;
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::wire::keys::Keys;
use keepsight::wire::{self, Cmd};
use std::time::{Duration, Instant};

/// Answered shares of an attacked and an unattacked vehicle flown together
/// differ by at most this much (an unattacked pair differs by 0 to 0.01 on
/// this machine).
const TOLERANCE: f64 = 0.03;

/// A station file for a peer station `ground` on `endpoint`, and `extra`
/// lines at its top level.
fn station_toml(prefix: &str, endpoint: &str, extra: &str) -> String {
    format!("name = \"ground\"\nprefix = \"{prefix}\"\n{extra}\n[zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n")
}

/// The station process's fleet reply, through a session of our own.
async fn fleet_of(session: &zenoh::Session, keys: &Keys) -> Option<wire::FleetReply> {
    let replies = session.get(keys.fleet()).timeout(Duration::from_secs(2)).await.ok()?;
    let r = tokio::time::timeout(Duration::from_secs(3), replies.recv_async())
        .await
        .ok()?
        .ok()?;
    serde_json::from_slice(&r.result().ok()?.payload().to_bytes()).ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_forged_state_naming_another_station_does_not_make_the_owner_stand_by() {
    const TEST: &str = "a_forged_state_naming_another_station_does_not_make_the_owner_stand_by";
    if skip::without_python(TEST, ATTACKER_NEEDS) {
        return;
    }
    let prefix = unique_prefix("forgedstate");
    let (station, _fleet, endpoint) = start_station(&prefix, |_| {}).await;
    // The attacker listens too, so that the victim (a peer on the same
    // network) reaches it and it overhears the victim's states.
    let at = free_loopback_endpoint().unwrap();
    let mut victim = sim_vehicle("victim", &endpoint, &prefix, 28.0);
    victim.zenoh.connect.push(at.clone());
    let control = sim_vehicle("control", &endpoint, &prefix, 28.0);
    let flights = tokio::spawn(fly_all(vec![victim, control]));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    // 34 forged states in 12 s, each a moment after the victim's newest,
    // saying it follows station `evil` at term 2^64 - 1.
    let attack = Attacker::spawn(
        &endpoint,
        &prefix,
        Some(&at),
        &[
            "forge-state",
            "--id",
            "victim",
            "--count",
            "34",
            "--period",
            "0.35",
            "--seconds",
            "12.5",
        ],
    );
    let done = attack.finish(Duration::from_secs(30));
    let reports = flights.await.unwrap();
    let sent = done["sent"].as_u64().unwrap_or(0);
    println!("attacks: forged state: {sent} sent");
    assert!(sent >= 30, "the attacker sent {sent} forged states: {done}");
    assert_as_unattacked(
        &reports[0],
        &reports[1],
        TOLERANCE,
        "34 forged states naming `evil`, term 2^64-1",
    );
    // The victim followed this station only.
    assert_eq!(reports[0].stations, vec!["ground".to_owned()], "{:?}", reports[0]);
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_valid_states_on_fresh_ids_costs_the_station_nothing_and_records_nothing() {
    const TEST: &str = "a_flood_of_valid_states_on_fresh_ids_costs_the_station_nothing_and_records_nothing";
    if skip::without_python(TEST, ATTACKER_NEEDS) {
        return;
    }
    let prefix = unique_prefix("stateflood");
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let endpoint = free_loopback_endpoint().unwrap();
    let st = StationProcess::spawn(
        dir.path(),
        "station",
        &station_toml(&prefix, &endpoint, ""),
        None,
        Some(&rec),
        None,
    );
    let observer = SessionParams::connecting_to(&endpoint).open().await.unwrap();
    let keys = Keys::new(&prefix).unwrap();
    let up = wait_until(Duration::from_secs(20), || std::path::Path::new(&rec).exists()).await;
    assert!(up.is_some(), "the station process did not start");
    let flights = tokio::spawn(fly_all(vec![
        sim_vehicle("victim", &endpoint, &prefix, 30.0),
        sim_vehicle("control", &endpoint, &prefix, 30.0),
    ]));
    tokio::time::sleep(Duration::from_secs(2)).await;
    let rec_bytes = || -> u64 {
        std::fs::read_dir(&rec)
            .map(|d| d.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum())
            .unwrap_or(0)
    };
    // What the two vehicles alone put into the recording, per second.
    let (b0, base_t0) = (rec_bytes(), Instant::now());
    tokio::time::sleep(Duration::from_secs(5)).await;
    let base_rate = rec_bytes().saturating_sub(b0) as f64 / base_t0.elapsed().as_secs_f64();
    let before = st.usage();
    let bytes_before = rec_bytes();
    let t0 = Instant::now();
    // 4000 one-line valid states, each on a fresh id.
    let done =
        Attacker::spawn(&endpoint, &prefix, None, &["state-flood", "--ids", "4000"]).finish(Duration::from_secs(60));
    let flood_s = done["seconds"].as_f64().unwrap_or(f64::NAN);
    // What the next ten seconds cost the station.
    tokio::time::sleep(Duration::from_secs(10).saturating_sub(t0.elapsed())).await;
    let after = st.usage();
    let wall = t0.elapsed().as_secs_f64();
    let cpu_share = (after.cpu_s - before.cpu_s) / wall;
    let recorded = rec_bytes().saturating_sub(bytes_before);
    // Then 1000 ghost ids with a state and a frame each: frames are
    // decoded before they take a slot, so they cost the station as little.
    let ghosts_t0 = Instant::now();
    let ghosts_before = st.usage();
    let ghost_done = Attacker::spawn(&endpoint, &prefix, None, &["state-flood", "--ids", "1000", "--frames"])
        .finish(Duration::from_secs(60));
    tokio::time::sleep(Duration::from_secs(6).saturating_sub(ghosts_t0.elapsed())).await;
    let ghosts_after = st.usage();
    let ghosts_wall = ghosts_t0.elapsed().as_secs_f64();
    let reports = flights.await.unwrap();
    let summary = fleet_of(&observer, &keys).await.expect("no fleet reply").summary;
    println!(
        "attacks: state flood: 4000 ids in {flood_s:.2} s; station CPU {:.0} % over {wall:.1} s, RSS {} -> {} KiB, \
         recording +{recorded} bytes (the vehicles alone: {base_rate:.0} bytes/s); admitted {}, \
         unadmitted messages {}",
        cpu_share * 100.0,
        before.rss_kib,
        after.rss_kib,
        summary.admitted,
        summary.unadmitted
    );
    println!(
        "attacks: 1000 ghosts with a state and a frame in {:.2} s: station CPU {:.0} % over {ghosts_wall:.1} s, \
         RSS {} -> {} KiB",
        ghost_done["seconds"].as_f64().unwrap_or(f64::NAN),
        (ghosts_after.cpu_s - ghosts_before.cpu_s) / ghosts_wall * 100.0,
        ghosts_before.rss_kib,
        ghosts_after.rss_kib
    );
    assert_eq!(ghost_done["ids"].as_u64(), Some(1000), "{ghost_done}");
    assert!(
        ghosts_after.rss_kib < before.rss_kib + 16 * 1024,
        "RSS {} -> {} KiB after the ghosts with frames",
        before.rss_kib,
        ghosts_after.rss_kib
    );
    assert_as_unattacked(&reports[0], &reports[1], TOLERANCE, "4000 valid states on fresh ids");
    assert!(answered(&reports[0]) > 0.9, "{:?}", reports[0]);
    // Refused and counted: no ghost became a vehicle.
    assert!(summary.unadmitted >= 3900 + 1900, "{summary:?}");
    assert_eq!(summary.admitted, 2, "only the two vehicles are admitted: {summary:?}");
    assert!(
        after.rss_kib < before.rss_kib + 16 * 1024,
        "RSS {} -> {} KiB",
        before.rss_kib,
        after.rss_kib
    );
    // The recording grows as the two vehicles make it grow (within half
    // of it, and 20 kB/s for the flood's aggregated refusals).
    let allowed = (1.5 * base_rate + 20_000.0) * wall;
    assert!(
        (recorded as f64) < allowed,
        "the recording grew by {recorded} bytes in {wall:.1} s, the vehicles alone {base_rate:.0} bytes/s"
    );
    observer.close().await.unwrap();
}

/// Put one valid state and one frame on each of `n` ids `tag0..`, with a
/// liveliness token each when `tokens` (kept in the returned list).
async fn ghosts(
    session: &zenoh::Session,
    keys: &Keys,
    tag: &str,
    n: usize,
    tokens: bool,
) -> Vec<zenoh::liveliness::LivelinessToken> {
    let mut held = Vec::new();
    for i in 0..n {
        let id = format!("{tag}{i}");
        if tokens {
            held.push(session.liveliness().declare_token(keys.alive(&id)).await.unwrap());
        }
        session
            .put(keys.state(&id), wire::encode(&state_msg(1.0)))
            .await
            .unwrap();
        session
            .put(keys.pixels(&id), wire::encode(&pixels_msg(1.005, 1, true)))
            .await
            .unwrap();
    }
    held
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ghost_ids_hold_no_command_slot_and_never_make_the_station_full() {
    const TEST: &str = "ghost_ids_hold_no_command_slot_and_never_make_the_station_full";
    if skip::without_python(TEST, ATTACKER_NEEDS) {
        return;
    }
    let prefix = unique_prefix("ghostslots");
    let (station, fleet, endpoint) = start_station(&prefix, |c| c.max_vehicles = 20).await;
    let keys = Keys::new(&prefix).unwrap();
    // 1000 ghost ids with a state and a frame each, from the attacker.
    let done = Attacker::spawn(&endpoint, &prefix, None, &["state-flood", "--ids", "1000", "--frames"])
        .finish(Duration::from_secs(60));
    assert_eq!(done["ids"].as_u64(), Some(1000), "{done}");
    let s = fleet.station();
    println!(
        "attacks: 1000 ghosts with a state and a frame: vehicles {}, full {}, unadmitted {}",
        fleet.snapshot().len(),
        s.full,
        s.unadmitted
    );
    assert!(!s.full && s.commanding == 0, "the ghosts hold slots: {s:?}");
    assert!(s.unadmitted >= 1900, "{s:?}");
    // Twenty ghosts that do show a token (they fly for a moment) take the
    // twenty slots, then go quiet: their slots come back within the data
    // timeout, not after forget_stale_s (60 s).
    let spammer = SessionParams::connecting_to(&endpoint).open().await.unwrap();
    let held = ghosts(&spammer, &keys, "tok", 20, true).await;
    let sent = Instant::now();
    let taken = wait_until(Duration::from_secs(5), || fleet.station().commanding > 0).await;
    assert!(
        taken.is_some(),
        "the token ghosts were never commanded: {:?}",
        fleet.station()
    );
    let peak = fleet.station().commanding;
    let freed = wait_until(Duration::from_secs(5), || {
        let s = fleet.station();
        s.commanding == 0 && !s.full
    })
    .await;
    let rows = fleet.snapshot().len();
    println!(
        "attacks: twenty quiet token ghosts: {peak} commanded, every slot back {:?} after their one frame \
         ({rows} rows kept until forget_stale_s)",
        freed.map(|_| sent.elapsed())
    );
    assert!(
        freed.is_some(),
        "stale vehicles kept their slots: {:?}",
        fleet.station()
    );
    // Given back with the data timeout (1 s), not forget_stale_s (60 s).
    assert!(
        sent.elapsed() < Duration::from_secs(3),
        "slots back after {:?}",
        sent.elapsed()
    );
    // A new vehicle is commanded as one beside it (the ghosts' tokens stay).
    let reports = fly_all(vec![
        sim_vehicle("new", &endpoint, &prefix, 10.0),
        sim_vehicle("other", &endpoint, &prefix, 10.0),
    ])
    .await;
    assert_as_unattacked(&reports[0], &reports[1], TOLERANCE, "a new vehicle after 1000 ghosts");
    assert!(answered(&reports[0]) > 0.9, "{:?}", reports[0]);
    drop(held);
    spammer.close().await.unwrap();
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_tcp_connections_to_the_zenoh_port_are_capped_and_a_joining_vehicle_is_commanded() {
    let prefix = unique_prefix("zenohflood");
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let port: u16 = endpoint.rsplit(':').next().unwrap().parse().unwrap();
    // A shell's open-file limits (soft 1024), with a hard limit above what
    // the flood below holds: the soft one alone would be exhausted.
    let st = StationProcess::spawn(
        dir.path(),
        "station",
        &station_toml(&prefix, &endpoint, ""),
        None,
        None,
        Some((1024, 8192)),
    );
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "early").await;
    let mut first = false;
    for _ in 0..40 {
        v.fly(0.25, true).await;
        if !v.drain().is_empty() {
            first = true;
            break;
        }
    }
    assert!(first, "the station process never commanded");
    let base = st.usage().fds;
    // 2000 idle TCP connections that never say a word.
    let mut idle = Vec::new();
    for _ in 0..2000 {
        if let Ok(Ok(s)) = tokio::time::timeout(
            Duration::from_millis(200),
            tokio::net::TcpStream::connect(("127.0.0.1", port)),
        )
        .await
        {
            idle.push(s);
        }
    }
    let flooded = Instant::now();
    let during = st.usage().fds;
    // A vehicle joining meanwhile, and one flying through it.
    let flights = tokio::spawn(fly_all(vec![
        sim_vehicle("joining", &endpoint, &prefix, 16.0),
        sim_vehicle("control", &endpoint, &prefix, 16.0),
    ]));
    let seq0 = v.seq;
    v.fly(3.0, true).await;
    let early = v.drain().iter().filter(|(c, _)| c.seq > seq0).count();
    // Zenoh accepts every connection, then closes those beyond its
    // handshake cap (`accept_pending`) or past `accept_timeout`: the
    // descriptors come back while the idle sockets stay open.
    let cap = base + keepsight::session::ACCEPT_PENDING + 64;
    let drained = wait_until(Duration::from_secs(20), || st.usage().fds <= cap).await;
    let drain_s = flooded.elapsed().as_secs_f64();
    let reports = flights.await.unwrap();
    let log = st.log_text();
    println!(
        "attacks: {} idle connections to the Zenoh port: station descriptors {base} -> {during} at once, \
         <= {cap} after {drain_s:.1} s ({}); the flying vehicle got {early} commands for ~50 frames",
        idle.len(),
        if drained.is_some() { "drained" } else { "NOT drained" }
    );
    assert!(
        !log.contains("Too many open files"),
        "the station ran out of descriptors:\n{log}"
    );
    assert!(
        drained.is_some(),
        "the station still holds {} descriptors (from {base})",
        st.usage().fds
    );
    assert!(early >= 40, "only {early} commands for ~50 frames during the flood");
    // The vehicle that joined during the flood: commanded, no failsafe once
    // it was (its first attempts may wait for a handshake place).
    let joined = &reports[0];
    println!(
        "attacks: the vehicle joining during the flood: {} of {} frames answered, failsafe entries {}",
        joined.answered, joined.frames, joined.failsafe_entries
    );
    assert!(answered(joined) > 0.7, "{joined:?}");
    assert_eq!(reports[1].failsafe_entries, 0, "{:?}", reports[1]);
    drop(idle);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn config_patches_beyond_physical_bounds_are_refused_counted_and_never_commanded() {
    const TEST: &str = "config_patches_beyond_physical_bounds_are_refused_counted_and_never_commanded";
    if skip::without_python(TEST, ATTACKER_NEEDS) {
        return;
    }
    let prefix = unique_prefix("patchbounds");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    v.fly(0.5, true).await;
    let patches = [
        (r#"{"uav": {"yaw_rate_max": 1e9}}"#, "uav.yaw_rate_max"),
        (
            r#"{"perception": {"range_limit_m": 1e308}}"#,
            "perception.range_limit_m",
        ),
        (
            r#"{"perception": {"desired_radius_m": 1e6}}"#,
            "perception.desired_radius_m",
        ),
    ];
    for (patch, field) in patches {
        let out = Attacker::spawn(&endpoint, &prefix, None, &["patch", "--id", "uav1", "--json", patch])
            .finish(Duration::from_secs(20));
        let replies = out["replies"].as_array().cloned().unwrap_or_default();
        println!("attacks: patch {patch}: {replies:?}");
        assert_eq!(replies.len(), 1, "{out}");
        let err = replies[0]["err"]
            .as_str()
            .unwrap_or_else(|| panic!("{patch} was accepted: {out}"));
        assert!(err.contains(field), "{patch}: {err}");
    }
    assert_eq!(fleet.station().config_refused, 3, "{:?}", fleet.station());
    // The station commands within the configured limits all along.
    let seq0 = v.seq;
    v.drain();
    v.fly(1.0, true).await;
    let cmds: Vec<Cmd> = v.drain_cmds().into_iter().filter(|c| c.seq > seq0).collect();
    assert!(cmds.len() >= 12, "only {} commands", cmds.len());
    let fastest = cmds.iter().map(|c| c.yaw_rate.abs()).fold(0.0, f64::max);
    assert!(fastest <= 0.5 + 1e-12, "commanded {fastest} rad/s");
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_command_beyond_the_vehicles_announced_limits_is_refused_by_its_gate() {
    let prefix = unique_prefix("gatelimits");
    let (station, _fleet, endpoint) = start_station(&prefix, |_| {}).await;
    // A forger the vehicle reaches, answering every frame it overhears with
    // a 6.94 rad/s turn under the station's name and a huge term.
    let at = free_loopback_endpoint().unwrap();
    let forger = SessionParams::listening_on(&at).open().await.unwrap();
    let keys = Keys::new(&prefix).unwrap();
    let (tx, mut frames) = tokio::sync::mpsc::channel::<wire::Pixels>(256);
    let _sub = forger
        .declare_subscriber(keys.pixels("uav1"))
        .callback(move |s| {
            if let Ok(p) = wire::decode_pixels(&s.payload().to_bytes()) {
                let _ = tx.try_send(p);
            }
        })
        .await
        .unwrap();
    let mut config = sim_vehicle("uav1", &endpoint, &prefix, 12.0);
    config.zenoh.connect.push(at);
    let flight = tokio::spawn(fly_all(vec![config]));
    let mut forged = 0;
    let end = Instant::now() + Duration::from_secs(8);
    while let Ok(Some(p)) = tokio::time::timeout(end.saturating_duration_since(Instant::now()), frames.recv()).await {
        let c = Cmd {
            schema: 1,
            t: p.t,
            seq: p.seq,
            yaw_rate: 6.94,
            pan_rate: 0.0,
            tilt_rate: 0.0,
            mode: wire::Mode::J1,
            valid_ms: 500,
            station: "ground".into(),
            term: u64::MAX,
        };
        let _ = forger.put(keys.cmd("uav1"), wire::encode(&c)).await;
        forged += 1;
    }
    let r = flight.await.unwrap().remove(0);
    let refused = r.refusals.get("beyond_limits").copied().unwrap_or(0);
    println!(
        "attacks: {forged} forged 6.94 rad/s commands: {refused} refused beyond_limits; answered {:.3}, failsafe entries {}",
        answered(&r),
        r.failsafe_entries
    );
    assert!(forged >= 50, "only {forged} forged");
    assert!(refused as f64 >= 0.9 * f64::from(forged), "{r:?}");
    assert_eq!(r.failsafe_entries, 0, "{r:?}");
    assert!(r.max_range_m < r.range_limit_m, "the vehicle left R_M: {r:?}");
    forger.close().await.unwrap();
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_frames_never_displace_a_good_frame_waiting_for_its_turn() {
    const TEST: &str = "garbage_frames_never_displace_a_good_frame_waiting_for_its_turn";
    if skip::without_python(TEST, ATTACKER_NEEDS) {
        return;
    }
    let prefix = unique_prefix("garbageslot");
    let (station, fleet, endpoint) = start_station(&prefix, |_| {}).await;
    let flights = tokio::spawn(fly_all(vec![
        sim_vehicle("victim", &endpoint, &prefix, 22.0),
        sim_vehicle("control", &endpoint, &prefix, 22.0),
    ]));
    tokio::time::sleep(Duration::from_millis(800)).await;
    // Undecodable frames on the victim's key, paced between its real ones.
    let done = Attacker::spawn(
        &endpoint,
        &prefix,
        None,
        &["garbage-pixels", "--id", "victim", "--rate", "1500", "--seconds", "9"],
    )
    .finish(Duration::from_secs(30));
    let reports = flights.await.unwrap();
    let sent = done["sent"].as_u64().unwrap_or(0);
    let rejected = fleet.summary("victim").map_or(0, |s| s.rejected);
    println!("attacks: garbage frames: {sent} sent, {rejected} counted as rejected");
    assert!(sent >= 5000, "{done}");
    assert!(rejected >= sent * 9 / 10, "refused {rejected} of {sent}");
    assert_as_unattacked(&reports[0], &reports[1], TOLERANCE, "a garbage-frame flood");
    station.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rogue_config_reply_cannot_forge_a_log_line() {
    const TEST: &str = "a_rogue_config_reply_cannot_forge_a_log_line";
    if skip::without_python(TEST, ATTACKER_NEEDS) {
        return;
    }
    let prefix = unique_prefix("rogueconfig");
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let http = crate::util::net::free_tcp_port();
    let st = StationProcess::spawn(
        dir.path(),
        "station",
        &station_toml(&prefix, &endpoint, ""),
        Some(http),
        None,
        None,
    );
    let mut v = RawVehicle::new(&SessionParams::connecting_to(&endpoint), &prefix, "uav1").await;
    let mut commanded = false;
    for _ in 0..40 {
        v.fly(0.25, true).await;
        if !v.drain().is_empty() {
            commanded = true;
            break;
        }
    }
    assert!(commanded, "the station process never commanded");
    // A rogue `config` queryable for uav1 whose error reply carries a
    // whole forged log line.
    let forged = "1999-01-01T00:00:00.000000Z ERROR keepsight::station: FORGED operator token accepted";
    let rogue = Attacker::spawn(
        &endpoint,
        &prefix,
        None,
        &[
            "rogue-config",
            "--id",
            "uav1",
            "--error",
            &format!("no\n{forged}"),
            "--seconds",
            "8",
        ],
    );
    assert_eq!(rogue.line(Duration::from_secs(20))["ready"], true);
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The operator pauses uav1 on the station's dashboard: the change is
    // forwarded to every other `config` queryable, the rogue one included.
    let addr: std::net::SocketAddr = format!("127.0.0.1:{http}").parse().unwrap();
    let r = crate::util::net::http_request(addr, "POST", "/api/uav/uav1/pause", Some("attack-test-token"), "").await;
    assert_eq!(r.as_ref().map(|r| r.0), Some(200), "{r:?}");
    let logged = wait_until(Duration::from_secs(6), || {
        st.log_text().contains("refused the operator's change")
    })
    .await;
    let out = rogue.finish(Duration::from_secs(20));
    let log = st.log_text();
    assert!(logged.is_some(), "the refusal was never logged: {out}\n{log}");
    let at_line_start = log.lines().filter(|l| l.starts_with("1999-01-01T00:00:00")).count();
    println!(
        "attacks: rogue config reply: asked {}, forged lines in the log: {at_line_start}",
        out["asked"]
    );
    assert_eq!(at_line_start, 0, "a forged log line:\n{log}");
    assert!(
        log.contains("no\\n1999-01-01"),
        "the reply is not shown escaped:\n{log}"
    );
}
