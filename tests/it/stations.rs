//! Several stations on one Zenoh network: exactly one commands each vehicle
//! (`bus::ownership`), the others stand by, and a standby takes over when
//! the owner dies, faster than the vehicle's failsafe. Loopback only,
//! scouting off, free ports, every wait bounded.

use crate::util::net::{self, unique_prefix};
use crate::util::process::{Kid, exe, spawn_router, spawn_station_process, wait_output};
use keepsight::bus::ownership;
use keepsight::bus::session::{SessionMode, SessionParams, free_loopback_endpoint};
use keepsight::bus::station::{Station, StationConfig};
use keepsight::bus::vehicle::{self, VehicleConfig, VehicleReport};
use keepsight::telemetry::Fleet;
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn of_two_stations_exactly_one_commands_the_vehicle_and_both_agree_which() {
    let prefix = unique_prefix("twost");
    let endpoint = free_loopback_endpoint().unwrap();
    let router = SessionParams {
        mode: SessionMode::Router,
        ..SessionParams::listening_on(&endpoint)
    }
    .open()
    .await
    .unwrap();
    let mut stations = Vec::new();
    for name in ["alpha", "bravo"] {
        let fleet = Fleet::new(64, 64);
        let config = StationConfig {
            name: name.to_owned(),
            prefix: prefix.clone(),
            zenoh: client_of(&endpoint),
            ..StationConfig::default()
        };
        stations.push((name, Station::start(config, fleet.clone()).await.unwrap(), fleet));
    }
    let expected = ownership::owner("uav1", ["alpha", "bravo"]).unwrap();
    let mut c = VehicleConfig::new("uav1", "static", &endpoint);
    c.prefix = prefix.clone();
    c.zenoh = client_of(&endpoint);
    c.speed = 2.0;
    c.duration_s = Some(12.0);
    let (_stop_tx, stop) = watch::channel(false);
    let report = tokio::time::timeout(Duration::from_secs(40), vehicle::run(c, stop))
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
            assert!(
                s.frames as f64 >= 0.9 * report.frames as f64,
                "the standby {name} runs the frames too"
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

/// `keepsight serve` named `name`, a client of `router`.
fn serve_client(dir: &std::path::Path, name: &str, prefix: &str, router: &str) -> Kid {
    let toml = format!(
        "name = \"{name}\"\nprefix = \"{prefix}\"\n[zenoh]\nmode = \"client\"\nlisten = []\nconnect = [\"{router}\"]\nuse_env = false\n"
    );
    spawn_station_process(dir, name, &toml, None)
}

/// Two `keepsight serve` processes (`alpha`, `bravo`) as clients of a
/// router, both seen alive, and a `keepsight vehicle` process `uav1` flying
/// `static` for `seconds`.
struct TwoStations {
    _router: Kid,
    alpha: Kid,
    bravo: Kid,
    vehicle: std::process::Child,
    observer: zenoh::Session,
    _dir: tempfile::TempDir,
}

impl TwoStations {
    async fn start(tag: &str, seconds: u32) -> Self {
        let prefix = unique_prefix(tag);
        let dir = tempfile::tempdir().unwrap();
        let endpoint = free_loopback_endpoint().unwrap();
        let router = spawn_router(None, &endpoint);
        let alpha = serve_client(dir.path(), "alpha", &prefix, &endpoint);
        let bravo = serve_client(dir.path(), "bravo", &prefix, &endpoint);
        // Both stations up (their tokens seen) before the vehicle starts.
        let observer = client_of(&endpoint).open().await.unwrap();
        let keys = keepsight::bus::keys::Keys::new(&prefix).unwrap();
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
    let mut two = TwoStations::start("takeover", 10).await;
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
}

/// A frozen owner (a laptop suspended, a process stopped): its TCP link
/// and its liveliness token stay up for a whole Zenoh lease (10 s), far
/// beyond the vehicle's `valid_ms`. The standby sees the vehicle apply no
/// command for `valid_ms / 2` and takes over before the failsafe; when the
/// owner resumes it claims above and the standby hands back, without a
/// fight (the vehicle keeps being answered).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_owner_is_replaced_before_the_failsafe_and_takes_back_when_it_resumes() {
    let mut two = TwoStations::start("freeze", 12).await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (owner, kid) = two.owner();
    signal(kid, "-STOP");
    tokio::time::sleep(Duration::from_secs(4)).await;
    signal(kid, "-CONT");
    let r = two.report().await;
    println!(
        "stations: owner {owner} stopped for 4 s at 3 s: failsafe entries {} ({:.2} s), answered {}/{}, refused {}",
        r.failsafe_entries, r.failsafe_s, r.answered, r.frames, r.refused_cmds
    );
    assert_eq!(r.failsafe_entries, 0, "the vehicle flew its failsafe: {r:?}");
    assert!(r.answered as f64 >= 0.9 * r.frames as f64, "{r:?}");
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
