//! Several stations on one Zenoh network: exactly one commands each vehicle
//! (`wire::ownership`), the others stand by, and a standby takes over when
//! the owner dies, faster than the vehicle's failsafe. Loopback only,
//! scouting off, free ports, every wait bounded.

use crate::util::net::{self, unique_prefix};
use crate::util::process::{Kid, exe, spawn_router, spawn_station_process, wait_output};
use keepsight::session::{SessionMode, SessionParams, free_loopback_endpoint};
use keepsight::station::{Station, StationConfig};
use keepsight::telemetry::Fleet;
use keepsight::vehicle::simulated::{self, VehicleConfig, VehicleReport};
use keepsight::wire::ownership;
use std::process::{Command, Stdio};
use std::time::Duration;
use tokio::sync::watch;

/// A client of `router` with Zenoh's default lease.
fn client_of(router: &str) -> SessionParams {
    SessionParams {
        lease_ms: None,
        ..net::client_of(router)
    }
}

/// A router session on a free loopback port and, as its clients, one
/// station in this process per `(name, max_vehicles)`: the router, its
/// endpoint, and each station with its fleet store.
async fn in_process_stations(
    prefix: &str,
    stations: &[(&'static str, usize)],
) -> (
    zenoh::Session,
    String,
    Vec<(&'static str, keepsight::station::StationHandle, std::sync::Arc<Fleet>)>,
) {
    let endpoint = free_loopback_endpoint().unwrap();
    let router = SessionParams {
        mode: SessionMode::Router,
        ..SessionParams::listening_on(&endpoint)
    }
    .open()
    .await
    .unwrap();
    let mut out = Vec::new();
    for &(name, max) in stations {
        let fleet = Fleet::new(64, 64);
        let config = StationConfig {
            name: name.to_owned(),
            prefix: prefix.to_owned(),
            zenoh: client_of(&endpoint),
            max_vehicles: max,
            ..StationConfig::default()
        };
        out.push((name, Station::start(config, fleet.clone()).await.unwrap(), fleet));
    }
    (router, endpoint, out)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn of_two_stations_exactly_one_commands_the_vehicle_and_both_agree_which() {
    let prefix = unique_prefix("twost");
    let (router, endpoint, stations) = in_process_stations(&prefix, &[("alpha", 1000), ("bravo", 1000)]).await;
    let expected = ownership::owner("uav1", ["alpha", "bravo"]).unwrap();
    let mut c = VehicleConfig::new("uav1", "static", &endpoint);
    c.prefix = prefix.clone();
    c.zenoh = client_of(&endpoint);
    c.speed = 2.0;
    c.duration_s = Some(12.0);
    let (_stop_tx, stop) = watch::channel(false);
    let report = tokio::time::timeout(Duration::from_secs(40), simulated::run(c, stop))
        .await
        .expect("the vehicle run timed out")
        .unwrap();
    for (name, _, fleet) in &stations {
        let s = fleet.summary("uav1").expect("every station sees the vehicle");
        assert_eq!(s.owner.as_deref(), Some(expected), "{name}'s view of the owner");
        if *name == expected {
            assert!(s.commands as f64 >= 0.9 * report.frames as f64, "{name}: {s:?}");
        } else {
            assert_eq!(s.commands, 0, "the standby {name} published commands");
            // It steps on one frame in four while the owner answers in
            // rhythm (`control::StandbyRule::CURRENT`).
            let every = f64::from(keepsight::control::StandbyRule::CURRENT.step_every);
            let share = s.frames as f64 / report.frames as f64;
            assert!(
                share >= 0.9 / every && share <= 2.0 / every,
                "the standby {name} stepped on {} of {} frames",
                s.frames,
                report.frames
            );
            assert!(!s.uncommanded, "the standby flags a commanded vehicle: {s:?}");
        }
    }
    assert_eq!(report.failsafe_entries, 0, "{report:?}");
    assert_eq!(
        report.refused_cmds, 0,
        "a second station's commands reached the vehicle: {report:?}"
    );
    for (_, h, _) in stations {
        h.shutdown().await;
    }
    router.close().await.unwrap();
}

/// How a test's `keepsight serve` processes run.
#[derive(Clone, Copy, Default)]
struct Serve {
    /// The Zenoh link lease, ms (`None`: Zenoh's 10 s).
    lease_ms: Option<u64>,
    /// Serve the dashboard on a free port.
    http: bool,
}

/// `keepsight serve` named `name`, a client of `router`; its dashboard's
/// port when it serves one.
fn serve_client(dir: &std::path::Path, name: &str, prefix: &str, router: &str, how: Serve) -> (Kid, Option<u16>) {
    let lease = how.lease_ms.map_or(String::new(), |ms| format!("lease_ms = {ms}\n"));
    let toml = format!(
        "name = \"{name}\"\nprefix = \"{prefix}\"\n[zenoh]\nmode = \"client\"\nlisten = []\nconnect = [\"{router}\"]\nuse_env = false\n{lease}"
    );
    let port = how.http.then(net::free_tcp_port);
    (spawn_station_process(dir, name, &toml, port), port)
}

/// Two `keepsight serve` processes (`alpha`, `bravo`) as clients of a
/// router, both seen alive, and a `keepsight vehicle` process `uav1` flying
/// `static` for `seconds`.
struct TwoStations {
    _router: Kid,
    alpha: Kid,
    bravo: Kid,
    /// The dashboards' ports (alpha, bravo), when served.
    http: (Option<u16>, Option<u16>),
    vehicle: std::process::Child,
    observer: zenoh::Session,
    _dir: tempfile::TempDir,
}

impl TwoStations {
    async fn start(tag: &str, seconds: u32, how: Serve) -> Self {
        let prefix = unique_prefix(tag);
        let dir = tempfile::tempdir().unwrap();
        let endpoint = free_loopback_endpoint().unwrap();
        let router = spawn_router(None, &endpoint);
        let (alpha, alpha_http) = serve_client(dir.path(), "alpha", &prefix, &endpoint, how);
        let (bravo, bravo_http) = serve_client(dir.path(), "bravo", &prefix, &endpoint, how);
        // Both stations up (their tokens seen) before the vehicle starts.
        let observer = client_of(&endpoint).open().await.unwrap();
        let keys = keepsight::wire::keys::Keys::new(&prefix).unwrap();
        let mut seen = false;
        for _ in 0..100 {
            if tokens(&observer, &keys.all_stations()).await >= 2 {
                seen = true;
                break;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        assert!(seen, "the two stations never came up");
        let vcfg = dir.path().join("vehicle.toml");
        std::fs::write(
            &vcfg,
            format!("prefix = \"{prefix}\"\n[zenoh]\nmode = \"client\"\nlisten = []\nconnect = [\"{endpoint}\"]\nuse_env = false\n"),
        )
        .unwrap();
        let vehicle = Command::new(exe())
            .args([
                "vehicle",
                "--id",
                "uav1",
                "--scenario",
                "static",
                "--json",
                "--duration",
            ])
            .arg(seconds.to_string())
            .arg("--config")
            .arg(&vcfg)
            .env_remove("ZENOH_CONFIG")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        Self {
            _router: router,
            alpha,
            bravo,
            http: (alpha_http, bravo_http),
            vehicle,
            observer,
            _dir: dir,
        }
    }

    /// The station process that owns `uav1` by the ownership rule.
    fn owner(&mut self) -> (&'static str, &mut Kid) {
        match ownership::owner("uav1", ["alpha", "bravo"]).unwrap() {
            "alpha" => ("alpha", &mut self.alpha),
            _ => ("bravo", &mut self.bravo),
        }
    }

    /// The vehicle's report at the end of its flight.
    async fn report(self) -> VehicleReport {
        let mut vehicle = self.vehicle;
        let out = tokio::task::spawn_blocking(move || wait_output(&mut vehicle, Duration::from_secs(40)))
            .await
            .unwrap();
        self.observer.close().await.unwrap();
        serde_json::from_str(out.trim()).unwrap()
    }
}

/// Send `signal` (`-STOP`, `-CONT`) to a child process.
fn signal(kid: &mut Kid, signal: &str) {
    let pid = kid.child().id().to_string();
    let ok = Command::new("kill").args([signal, &pid]).status().unwrap().success();
    assert!(ok, "kill {signal} {pid} failed");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_of_the_owner_hands_the_vehicle_to_the_standby_before_its_failsafe() {
    let mut two = TwoStations::start("takeover", 10, Serve::default()).await;
    tokio::time::sleep(Duration::from_secs(4)).await;
    let (owner, kid) = two.owner();
    kid.kill9();
    let r = two.report().await;
    println!(
        "stations: owner {owner} killed at 4 s: failsafe entries {}, answered {}/{}, refused {}",
        r.failsafe_entries, r.answered, r.frames, r.refused_cmds
    );
    assert_eq!(r.failsafe_entries, 0, "the vehicle flew its failsafe: {r:?}");
    assert!(r.answered as f64 >= 0.95 * r.frames as f64, "{r:?}");
    assert_eq!(
        (r.station_switches, r.flaps),
        (1, 0),
        "one handover, no back and forth: {r:?}"
    );
}

/// Two stations and a 12 s flight: the owner is stopped (SIGSTOP) at 3 s
/// for 4 s, then resumed; the owner's name and the vehicle's report.
async fn freeze_the_owner(tag: &str, how: Serve) -> (&'static str, VehicleReport) {
    let mut two = TwoStations::start(tag, 12, how).await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (owner, kid) = two.owner();
    signal(kid, "-STOP");
    tokio::time::sleep(Duration::from_secs(4)).await;
    signal(kid, "-CONT");
    (owner, two.report().await)
}

/// A frozen owner (a laptop suspended, a process stopped): its TCP link
/// and its liveliness token stay up for a whole Zenoh lease (10 s), far
/// beyond the vehicle's `valid_ms`. The standby sees the vehicle apply no
/// command for `valid_ms / 2` and takes over before the failsafe; when the
/// owner resumes it claims above and the standby hands back, without a
/// fight (the vehicle keeps being answered).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_owner_is_replaced_before_the_failsafe_and_takes_back_when_it_resumes() {
    let (owner, r) = freeze_the_owner("freeze", Serve::default()).await;
    println!(
        "stations: owner {owner} stopped for 4 s at 3 s: failsafe entries {} ({:.2} s), answered {}/{}, refused {}",
        r.failsafe_entries, r.failsafe_s, r.answered, r.frames, r.refused_cmds
    );
    assert_eq!(r.failsafe_entries, 0, "the vehicle flew its failsafe: {r:?}");
    assert!(r.answered as f64 >= 0.9 * r.frames as f64, "{r:?}");
}

/// A frozen owner past its lease: with a 1 s lease the router drops the
/// stopped station, its tokens vanish and the standby owns the vehicle by
/// the rule. When the station resumes (4 s later) it finds its session
/// gone, reconnects and claims again; the frames it held from before the
/// freeze are older than `max_frame_age_ms` and dropped, so nothing it
/// answers is stale, and the vehicle switches at most twice, never back
/// and forth within a second.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_owner_frozen_past_its_lease_comes_back_without_stale_commands_or_a_tug_of_war() {
    let how = Serve {
        lease_ms: Some(1000),
        ..Serve::default()
    };
    let (owner, r) = freeze_the_owner("lease", how).await;
    let worst = r.latency_us.iter().copied().fold(0.0, f64::max);
    println!(
        "stations: owner {owner} stopped 4 s past a 1 s lease: failsafe {} ({:.2} s), answered {}/{}, switches {}, flaps {}, refusals {:?}, stations {:?}, worst answer {worst:.0} us",
        r.failsafe_entries, r.failsafe_s, r.answered, r.frames, r.station_switches, r.flaps, r.refusals, r.stations
    );
    assert_eq!(r.failsafe_entries, 0, "the vehicle flew its failsafe: {r:?}");
    assert!(r.answered as f64 >= 0.9 * r.frames as f64, "{r:?}");
    assert!(r.station_switches <= 2 && r.flaps == 0, "{r:?}");
    // The vehicle applies only answers to frames it sent in the last
    // second (the gate), so an answer to a frame held through the freeze
    // shows as a `too_old` refusal, never as a latency (which the gate
    // keeps below 1 s whatever happens): there must be none, and what was
    // applied must have answered frames of the last STALE_ANSWER_US.
    assert_eq!(
        r.refusals.get("too_old").copied().unwrap_or(0),
        0,
        "stale answers sent: {r:?}"
    );
    assert!(
        !r.latency_us.is_empty() && worst <= STALE_ANSWER_US,
        "a command answered a frame {worst:.0} us old (bound {STALE_ANSWER_US} us): {:?}",
        (r.answered, r.frames, &r.refusals)
    );
}

/// The oldest frame an applied command may answer in the lease test, us.
/// Measured: a worst latency of 10.5 ms over the flight; the bound leaves
/// room for a loaded 2-core machine and stays below the gate's 1 s, which
/// alone bounded it before.
const STALE_ANSWER_US: f64 = 400_000.0;

/// An operator's change made on the dashboard of the station that does
/// not own the vehicle reaches the owner, which commands with it: the
/// owner's own dashboard shows the new `R_d` in its samples, and the pause
/// in its commanded mode.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_change_on_the_standbys_dashboard_reaches_the_owner() {
    let how = Serve {
        http: true,
        ..Serve::default()
    };
    let two = TwoStations::start("opfwd", 14, how).await;
    let owner = ownership::owner("uav1", ["alpha", "bravo"]).unwrap();
    let (owner_port, standby_port) = match owner {
        "alpha" => (two.http.0.unwrap(), two.http.1.unwrap()),
        _ => (two.http.1.unwrap(), two.http.0.unwrap()),
    };
    let at = |port: u16| std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let last = |body: &str| -> Option<serde_json::Value> {
        let v: serde_json::Value = serde_json::from_str(body).ok()?;
        v["vehicles"]
            .as_array()?
            .iter()
            .find(|x| x["id"] == "uav1")
            .map(|x| x["last"].clone())
    };
    // Both dashboards see the vehicle.
    let mut seen = false;
    for _ in 0..60 {
        let a = net::http_get(at(owner_port), "/api/fleet").await;
        let b = net::http_get(at(standby_port), "/api/fleet").await;
        if let (Some((200, a)), Some((200, b))) = (a, b)
            && last(&a).is_some_and(|l| !l.is_null())
            && last(&b).is_some_and(|l| !l.is_null())
        {
            seen = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(seen, "the dashboards never showed uav1");
    let token = Some("integrity-test-token");
    let post = |path: &'static str, body: &'static str| async move {
        net::http_request(at(standby_port), "POST", path, token, body).await
    };
    let r = post("/api/uav/uav1/ranges", r#"{"desired_radius_m": 77.0}"#).await;
    assert!(matches!(&r, Some((200, _))), "the standby refused the change: {r:?}");
    let mut radius = None;
    for _ in 0..50 {
        if let Some((200, body)) = net::http_get(at(owner_port), "/api/fleet").await {
            radius = last(&body).and_then(|l| l["desired_radius_m"].as_f64());
            if radius.is_some_and(|r| (r - 77.0).abs() < 1e-9) {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(radius, Some(77.0), "the owner never took the standby's change");
    let r = post("/api/uav/uav1/pause", "").await;
    assert!(matches!(&r, Some((200, _))), "the standby refused the pause: {r:?}");
    let mut mode = None;
    for _ in 0..50 {
        if let Some((200, body)) = net::http_get(at(owner_port), "/api/fleet").await {
            mode = last(&body).and_then(|l| l["mode"].as_str().map(str::to_owned));
            if mode.as_deref() == Some("paused") {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(mode.as_deref(), Some("paused"), "the owner never paused");
    let r = two.report().await;
    assert_eq!(r.flaps, 0, "{r:?}");
}

/// Every station's `fleet` reply: station name -> its vehicle rows.
async fn fleet_replies(
    session: &zenoh::Session,
    key: &str,
) -> std::collections::BTreeMap<String, Vec<keepsight::wire::VehicleSummary>> {
    let mut out = std::collections::BTreeMap::new();
    let Ok(replies) = session
        .get(key)
        .target(zenoh::query::QueryTarget::All)
        // Every station replies on the same key: keep every reply.
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(2))
        .await
    else {
        return out;
    };
    while let Ok(Ok(r)) = tokio::time::timeout(Duration::from_millis(2500), replies.recv_async()).await {
        let Ok(sample) = r.result() else { continue };
        let Ok(reply) = serde_json::from_slice::<keepsight::wire::FleetReply>(&sample.payload().to_bytes()) else {
            continue;
        };
        out.insert(reply.station, reply.vehicles);
    }
    out
}

/// Every station's `fleet` reply: station name -> (vehicle -> owner).
async fn owners(
    session: &zenoh::Session,
    key: &str,
) -> std::collections::BTreeMap<String, std::collections::BTreeMap<String, Option<String>>> {
    fleet_replies(session, key)
        .await
        .into_iter()
        .map(|(station, rows)| (station, rows.into_iter().map(|v| (v.id, v.owner)).collect()))
        .collect()
}

/// How many of the `n` vehicles their owner commands now, by the owners'
/// own rows (commands sent, not flagged uncommanded).
async fn commanded_by_owner(session: &zenoh::Session, key: &str) -> usize {
    fleet_replies(session, key)
        .await
        .into_iter()
        .map(|(station, rows)| {
            rows.iter()
                .filter(|v| v.owner.as_deref() == Some(station.as_str()) && v.commands > 0 && !v.uncommanded)
                .count()
        })
        .sum()
}

/// Four `keepsight serve` processes share forty vehicles: every station
/// computes the same owner for each, the shares are within the stated
/// balance, and when one station is killed only its vehicles move, each to
/// its next station by the rule, without a failsafe.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn four_stations_share_forty_vehicles_and_only_a_killed_stations_share_moves() {
    const N: usize = 40;
    let names = ["alpha", "bravo", "charlie", "delta"];
    let prefix = unique_prefix("four");
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let _router = spawn_router(None, &endpoint);
    let mut kids: Vec<Kid> = names
        .iter()
        .map(|n| serve_client(dir.path(), n, &prefix, &endpoint, Serve::default()).0)
        .collect();
    let observer = client_of(&endpoint).open().await.unwrap();
    let keys = keepsight::wire::keys::Keys::new(&prefix).unwrap();
    let mut up = false;
    for _ in 0..100 {
        if tokens(&observer, &keys.all_stations()).await >= names.len() {
            up = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(up, "the four stations never came up");
    let (_stop_tx, stop) = watch::channel(false);
    let ids: Vec<String> = (0..N).map(|i| format!("v{i:02}")).collect();
    let mut flights = Vec::new();
    for (i, id) in ids.iter().enumerate() {
        let mut c = VehicleConfig::new(id, "static", &endpoint);
        c.prefix = prefix.clone();
        c.zenoh = client_of(&endpoint);
        // Real time: `valid_ms` is the product's 500 ms of wall time, as
        // in the field (at 2x, 250 ms of wall time left no room for a
        // machine busy with other work).
        c.speed = 1.0;
        // Each vehicle flies straight for up to 3 s until its first command
        // (an autopilot holds its own course until a station takes over):
        // forty vehicles found at once by four stations on a busy machine
        // may wait more than the default 1 s for it, and that start is not
        // what this test is about.
        c.startup_grace_s = 3.0;
        c.seed = i as u64 + 1;
        c.duration_s = Some(16.0);
        c.start_delay_s = 0.0625 * i as f64 / N as f64;
        flights.push(tokio::spawn(simulated::run(c, stop.clone())));
    }
    // Each station's view, once every one sees every vehicle with an owner.
    let settled = |views: &std::collections::BTreeMap<String, std::collections::BTreeMap<String, Option<String>>>,
                   n: usize| {
        views.len() == n && views.values().all(|v| v.len() == N && v.values().all(Option::is_some))
    };
    let mut views = Default::default();
    for _ in 0..40 {
        tokio::time::sleep(Duration::from_millis(250)).await;
        views = owners(&observer, &keys.fleet()).await;
        if settled(&views, 4) {
            break;
        }
    }
    assert!(settled(&views, 4), "not every station saw every vehicle: {views:?}");
    let expected = |id: &str, alive: &[&str]| ownership::owner(id, alive.iter().copied()).unwrap().to_owned();
    let mut share = std::collections::BTreeMap::<String, usize>::new();
    for id in &ids {
        let want = expected(id, &names);
        for (station, view) in &views {
            assert_eq!(view[id].as_deref(), Some(want.as_str()), "{station}'s owner of {id}");
        }
        *share.entry(want).or_default() += 1;
    }
    println!("stations: forty vehicles over four stations: {share:?}");
    // 10 each expected; the rule is deterministic for these names, and a
    // binomial spread would put 99 % of draws within 10 +- 7.
    for name in names {
        let n = share.get(name).copied().unwrap_or(0);
        assert!((3..=17).contains(&n), "{name} owns {n} of {N}: {share:?}");
    }
    // A station dies in the middle of a flight, not in its first second:
    // wait until every owner commands its vehicles (the start, 40 vehicles
    // found at once by four stations, is not what this test is about).
    let mut commanded = 0;
    for _ in 0..40 {
        commanded = commanded_by_owner(&observer, &keys.fleet()).await;
        if commanded == N {
            break;
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    assert_eq!(commanded, N, "not every vehicle is commanded by its owner");
    tokio::time::sleep(Duration::from_secs(1)).await;
    // Kill the station owning the most.
    let (victim, _) = share
        .iter()
        .max_by_key(|(_, n)| **n)
        .map(|(s, n)| (s.clone(), *n))
        .unwrap();
    let k = names.iter().position(|n| *n == victim).unwrap();
    kids[k].kill9();
    let rest: Vec<&str> = names.iter().copied().filter(|n| *n != victim).collect();
    let mut after = Default::default();
    for _ in 0..40 {
        tokio::time::sleep(Duration::from_millis(250)).await;
        after = owners(&observer, &keys.fleet()).await;
        let moved = after
            .values()
            .all(|v| v.values().all(|o| o.as_deref() != Some(victim.as_str())));
        if settled(&after, 3) && moved {
            break;
        }
    }
    assert!(settled(&after, 3), "the three survivors' views: {after:?}");
    let mut moved = 0;
    for id in &ids {
        let before = expected(id, &names);
        let now = expected(id, &rest);
        if before != victim {
            assert_eq!(before, now, "the rule moved {id} though its owner stayed");
        } else {
            moved += 1;
        }
        for (station, view) in &after {
            assert_eq!(
                view[id].as_deref(),
                Some(now.as_str()),
                "{station}'s owner of {id} after the kill"
            );
        }
    }
    let mut failsafe = 0;
    let mut flaps = 0;
    let mut switched = 0;
    let mut others_switched = 0;
    for f in flights {
        let r = tokio::time::timeout(Duration::from_secs(40), f)
            .await
            .expect("a vehicle run timed out")
            .unwrap()
            .unwrap();
        failsafe += r.failsafe_entries;
        flaps += r.flaps;
        switched += usize::from(r.station_switches > 0);
        if expected(&r.id, &names) == victim {
            // Every vehicle of the killed station went to another.
            assert!(
                r.station_switches >= 1,
                "{} stayed with the killed {victim}: {r:?}",
                r.id
            );
        } else if r.station_switches > 0 {
            // The rule did not move it (the views above); on a loaded
            // machine its heir may have stood in for a late owner.
            others_switched += 1;
        }
    }
    println!(
        "stations: killed {victim}: {moved} vehicles moved, {switched} switched station ({others_switched} of the others' stood in for), failsafe entries {failsafe}, flaps {flaps}"
    );
    assert_eq!(failsafe, 0, "vehicles flew their failsafe");
    assert_eq!(flaps, 0);
    observer.close().await.unwrap();
}

/// Two stations with room for three and four vehicles, and ten vehicles:
/// each commands as many as it may and announces itself full; a vehicle
/// the rule gives to a full station goes to the other while it has room;
/// the three left over are commanded by nobody, and both stations say why.
/// The vehicles that have an owner fly without a failsafe.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_stations_claim_no_more_and_say_which_vehicles_no_station_takes() {
    const N: usize = 10;
    let prefix = unique_prefix("full");
    let (router, endpoint, stations) = in_process_stations(&prefix, &[("alpha", 3), ("bravo", 4)]).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (_stop_tx, stop) = watch::channel(false);
    let mut flights = Vec::new();
    for i in 0..N {
        let mut c = VehicleConfig::new(&format!("v{i}"), "static", &endpoint);
        c.prefix = prefix.clone();
        c.zenoh = client_of(&endpoint);
        c.speed = 2.0;
        c.duration_s = Some(10.0);
        c.start_delay_s = 0.0625 * i as f64 / N as f64;
        flights.push(tokio::spawn(simulated::run(c, stop.clone())));
    }
    // The views while every vehicle flies (5 s of wall time at 2x): once
    // they land, each gives its slot back at once, and a vehicle still
    // sending its last frames may take one.
    tokio::time::sleep(Duration::from_millis(3500)).await;
    let (a, b) = (&stations[0].2, &stations[1].2);
    let (sa, sb) = (a.station(), b.station());
    let view = |fleet: &Fleet| -> std::collections::BTreeMap<String, Option<String>> {
        fleet.snapshot().into_iter().map(|v| (v.id, v.owner)).collect()
    };
    let (va, vb) = (view(a), view(b));
    let mut reports = Vec::new();
    for f in flights {
        reports.push(
            tokio::time::timeout(Duration::from_secs(40), f)
                .await
                .expect("a vehicle run timed out")
                .unwrap()
                .unwrap(),
        );
    }
    println!(
        "stations: alpha (max 3) commands {} (full {}), bravo (max 4) {} (full {}); owners {va:?}",
        sa.commanding, sa.full, sb.commanding, sb.full
    );
    assert_eq!((sa.commanding, sa.full), (3, true), "{sa:?}");
    assert_eq!((sb.commanding, sb.full), (4, true), "{sb:?}");
    assert_eq!(va, vb, "the two stations disagree on the owners");
    let count = |who: Option<&str>| va.values().filter(|o| o.as_deref() == who).count();
    assert_eq!((count(Some("alpha")), count(Some("bravo")), count(None)), (3, 4, 3));
    for fleet in [a, b] {
        for v in fleet.snapshot().iter().filter(|v| v.owner.is_none()) {
            let why = v.uncommanded_reason.as_deref().unwrap_or("");
            assert!(
                v.uncommanded && (why.contains("every station is full") || why.contains("failsafe")),
                "{v:?}"
            );
        }
    }
    for r in &reports {
        if va[&r.id].is_some() {
            assert_eq!(r.failsafe_entries, 0, "{r:?}");
            assert_eq!(r.flaps, 0, "{r:?}");
        }
    }
    for (_, h, _) in stations {
        h.shutdown().await;
    }
    router.close().await.unwrap();
}

/// How many liveliness tokens match `key` now (a get bounded to 1 s).
async fn tokens(session: &zenoh::Session, key: &str) -> usize {
    let Ok(replies) = session.liveliness().get(key).timeout(Duration::from_secs(1)).await else {
        return 0;
    };
    let mut n = 0;
    while let Ok(Ok(r)) = tokio::time::timeout(Duration::from_millis(1500), replies.recv_async()).await {
        n += usize::from(r.result().is_ok());
    }
    n
}
