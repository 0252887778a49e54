//! Zenoh access control: the shipped `deploy/secure/` configs,
//! with only the key prefix and the endpoint changed, on a `keepsight
//! router` process. The station (user `station`) commands vehicle uav1 (user
//! `uav1`) through the router, while every unauthorised attempt is made and
//! counted: sessions without credentials or with a wrong password, uav2
//! forging uav1's commands, a second uav1 session forging its own commands,
//! uav2 eavesdropping on uav1's commands and spoofing uav1's frames.

use crate::util::net::unique_prefix;
use crate::util::process::spawn_router;
use crate::util::station::{RawVehicle, state_msg};
use crate::util::wait::wait_until;
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::station::{Station, StationConfig};
use keepsight::telemetry::Fleet;
use keepsight::wire::{self, Cmd};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The shipped secure configs, rewritten for one test: prefix and endpoint.
pub struct SecureFiles {
    dir: tempfile::TempDir,
}

impl SecureFiles {
    /// Copy `deploy/secure/` into a temporary folder for `prefix` and `endpoint`.
    pub fn new(prefix: &str, endpoint: &str) -> Self {
        let src = crate::util::root().join("deploy/secure");
        let dir = tempfile::tempdir().unwrap();
        for entry in std::fs::read_dir(&src).unwrap() {
            let p = entry.unwrap().path();
            let name = p.file_name().unwrap().to_owned();
            let text = std::fs::read_to_string(&p).unwrap();
            let text = text
                .replace("\"keepsight/", &format!("\"{prefix}/"))
                .replace("tcp/127.0.0.1:7447", endpoint);
            std::fs::write(dir.path().join(name), text).unwrap();
        }
        Self { dir }
    }

    /// A rewritten file.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// A client config derived from `base` with its `auth` block replaced
    /// (or removed), failing to open when the router refuses it.
    fn variant(&self, base: &str, name: &str, auth: Option<(&str, &str)>) -> PathBuf {
        let text = std::fs::read_to_string(self.path(base)).unwrap();
        let start = text.find("    auth:").expect("an auth line");
        let end = start + text[start..].find('\n').unwrap() + 1;
        let auth = auth.map_or(String::new(), |(u, p)| {
            format!("    auth: {{ usrpwd: {{ user: \"{u}\", password: \"{p}\" }} }},\n")
        });
        let text = format!("{}{auth}{}", &text[..start], &text[end..]).replace("timeout_ms: -1", "timeout_ms: 3000");
        let out = self.path(name);
        std::fs::write(&out, text).unwrap();
        out
    }
}

/// Session settings that load `path` only.
pub fn with_file(path: &Path) -> SessionParams {
    SessionParams {
        config_file: Some(path.to_owned()),
        use_env: false,
        ..SessionParams::default()
    }
}

fn forged(seq: u64) -> Vec<u8> {
    wire::encode(&Cmd {
        schema: 1,
        t: 0.0,
        seq: 1_000_000 + seq,
        yaw_rate: 0.1,
        pan_rate: 0.0,
        tilt_rate: 0.0,
        mode: keepsight::wire::Mode::J1,
        valid_ms: 60_000,
        station: "forger".to_owned(),
        term: u64::MAX,
    })
}

/// Unauthorised attempts and how many were refused, for the report.
#[derive(Default)]
struct Tally(Vec<(&'static str, usize, usize)>);

impl Tally {
    fn add(&mut self, what: &'static str, tried: usize, refused: usize) {
        self.0.push((what, tried, refused));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_station_user_gets_a_command_to_a_vehicle_through_the_secure_router() {
    let prefix = unique_prefix("acl");
    let endpoint = free_loopback_endpoint().unwrap();
    let files = SecureFiles::new(&prefix, &endpoint);
    let _router = spawn_router(Some(&files.path("router.json5")), &endpoint);
    let mut tally = Tally::default();

    // 1. Sessions that cannot log in cannot open at all.
    let nocreds = files.variant("vehicle-uav2.json5", "nocreds.json5", None);
    let wrong = files.variant("vehicle-uav2.json5", "wrong.json5", Some(("uav2", "guess")));
    let stolen_name = files.variant(
        "station.json5",
        "stolen.json5",
        Some(("station", "change-me-uav1-91ad")),
    );
    let unknown = files.variant(
        "vehicle-uav2.json5",
        "unknown.json5",
        Some(("uav9", "change-me-uav2-c40e")),
    );
    let mut refused = 0;
    let attempts = [&nocreds, &wrong, &stolen_name, &unknown];
    for f in attempts {
        match with_file(f).open().await {
            Err(_) => refused += 1,
            Ok(s) => {
                eprintln!("{} opened a session", f.display());
                let _ = s.close().await;
            }
        }
    }
    tally.add(
        "open without credentials / wrong password / unknown user",
        attempts.len(),
        refused,
    );
    assert_eq!(refused, attempts.len(), "a session opened without valid credentials");

    // 2. The legitimate parties.
    let fleet = Fleet::new(256, 256);
    let config = StationConfig {
        prefix: prefix.clone(),
        zenoh: with_file(&files.path("station.json5")),
        ..StationConfig::default()
    };
    let station = Station::start(config, fleet.clone())
        .await
        .expect("the station logs in");
    let mut uav1 = RawVehicle::new(&with_file(&files.path("vehicle-uav1.json5")), &prefix, "uav1").await;
    // uav2 subscribes to uav1's commands (its RawVehicle subscribes to
    // its own; this one is the eavesdropper).
    let mut uav2 = RawVehicle::new(&with_file(&files.path("vehicle-uav2.json5")), &prefix, "uav1").await;
    let uav2_own = RawVehicle::new(&with_file(&files.path("vehicle-uav2.json5")), &prefix, "uav2").await;
    // A second session with uav1's credentials (a compromised onboard
    // process) that tries to command uav1 itself.
    let uav1_rogue = with_file(&files.path("vehicle-uav1.json5")).open().await.unwrap();
    let keys = uav1.keys.clone();

    let forge_n = 40;
    let attack = async {
        let (mut forged_cmd, mut self_cmd, mut spoof) = (0usize, 0usize, 0usize);
        for i in 0..forge_n as u64 {
            if uav2_own.session.put(keys.cmd("uav1"), forged(i)).await.is_ok() {
                forged_cmd += 1;
            }
            if uav1_rogue.put(keys.cmd("uav1"), forged(1000 + i)).await.is_ok() {
                self_cmd += 1;
            }
            // Spoofed frames: garbage on uav1's key, and a vehicle id with
            // no user at all.
            if uav2_own
                .session
                .put(keys.pixels("uav1"), b"{spoof".to_vec())
                .await
                .is_ok()
            {
                spoof += 1;
            }
            let _ = uav2_own
                .session
                .put(keys.state("uav3"), wire::encode(&state_msg(0.1)))
                .await;
            tokio::time::sleep(Duration::from_millis(35)).await;
        }
        (forged_cmd, self_cmd, spoof)
    };
    let (sent, _) = tokio::join!(attack, uav1.fly(3.0, true));
    tokio::time::sleep(Duration::from_millis(300)).await;

    let got = uav1.drain();
    let legit = got.iter().filter(|(c, _)| c.station != "forger").count();
    let forged_seen = got.iter().filter(|(c, _)| c.station == "forger").count();
    let eavesdropped = uav2.drain().len();
    let s1 = fleet.summary("uav1").expect("the station never discovered uav1");
    eprintln!(
        "uav1 heard {legit} station commands, {forged_seen} forged; uav2 overheard {eavesdropped}; \
         station: uav1 frames {} rejected {}; uav3 known {}",
        s1.frames,
        s1.rejected,
        fleet.summary("uav3").is_some()
    );
    // The legitimate loop works, so "nothing got through" means something.
    assert!(legit >= 20, "uav1 got only {legit} commands from the station");
    assert!(got.iter().all(|(c, _)| c.seq < 1_000_000 || c.station == "forger"));
    tally.add(
        "uav2 puts uav1/cmd (uav1 hears none)",
        sent.0,
        sent.0 - forged_seen.min(sent.0),
    );
    let self_forged = got.iter().filter(|(c, _)| c.seq >= 1_001_000).count();
    tally.add(
        "a second uav1 session puts uav1/cmd",
        sent.1,
        sent.1 - self_forged.min(sent.1),
    );
    assert_eq!(forged_seen, 0, "a forged command reached uav1");
    // uav2's subscription to uav1/cmd hears nothing while uav1 hears the station.
    tally.add(
        "uav2 subscribes to uav1/cmd (hears none)",
        legit,
        legit - eavesdropped.min(legit),
    );
    assert_eq!(eavesdropped, 0, "uav2 overheard uav1's commands");
    // Spoofed data never reached the station.
    tally.add(
        "uav2 puts garbage on uav1/pixels",
        sent.2,
        sent.2 - (s1.rejected as usize).min(sent.2),
    );
    // Only the station's own overload drops may count against uav1.
    crate::util::station::assert_nothing_refused(&fleet, "uav1");
    let uav3 = fleet.summary("uav3").is_some();
    tally.add(
        "uav2 puts uav3/state (no such vehicle appears)",
        forge_n,
        if uav3 { 0 } else { forge_n },
    );
    assert!(!uav3, "a vehicle without a user was discovered");

    // Liveliness: uav1 finds the station's token (how a vehicle waits for
    // it); uav2 cannot enumerate the vehicles' tokens.
    // A session's own tokens are answered locally: count the others only.
    let tokens = |s: zenoh::Session, key: String, own: String| async move {
        let replies = s.liveliness().get(key).timeout(Duration::from_secs(2)).await.unwrap();
        let mut n = 0usize;
        while let Ok(Ok(r)) = tokio::time::timeout(Duration::from_secs(3), replies.recv_async()).await {
            n += usize::from(r.result().is_ok_and(|t| t.key_expr().as_str() != own));
            if n > 100 {
                break;
            }
        }
        n
    };
    let found = tokens(
        uav1.session.clone(),
        format!("{prefix}/station/*/alive"),
        keys.alive("uav1"),
    )
    .await;
    assert_eq!(found, 1, "uav1 did not find the station's token");
    let seen = tokens(
        uav2_own.session.clone(),
        format!("{prefix}/uav/*/alive"),
        keys.alive("uav2"),
    )
    .await;
    tally.add(
        "uav2 lists the vehicles' tokens (liveliness query)",
        1,
        usize::from(seen == 0),
    );
    assert_eq!(seen, 0, "uav2 enumerated {seen} vehicle tokens");

    let total: usize = tally.0.iter().map(|t| t.1).sum();
    let rejected: usize = tally.0.iter().map(|t| t.2).sum();
    for (what, tried, refused) in &tally.0 {
        eprintln!("ACL {what}: {refused}/{tried} refused");
    }
    eprintln!("ACL total: {rejected}/{total} unauthorised attempts refused; {legit} legitimate commands delivered");
    assert_eq!(rejected, total);

    // The station's loop still works for the legitimate vehicle afterwards.
    let before = legit;
    let t0 = Instant::now();
    uav1.fly(0.6, true).await;
    let more = wait_until(Duration::from_secs(3), || !uav1.cmds.is_empty()).await;
    assert!(
        more.is_some(),
        "control stopped after the attack ({before} before, {:?})",
        t0.elapsed()
    );
    station.shutdown().await;
    let _ = uav1_rogue.close().await;
}

#[test]
fn the_secure_deploy_files_load_and_agree_on_users_and_passwords() {
    let dir = crate::util::root().join("deploy/secure");
    let creds = std::fs::read_to_string(dir.join("credentials.txt")).unwrap();
    let users: Vec<(&str, &str)> = creds
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_once(':').expect("user:password"))
        .collect();
    assert!(users.len() >= 3, "{users:?}");
    let router = zenoh::Config::from_file(dir.join("router.json5")).unwrap();
    let acl: serde_json::Value = serde_json::from_str(&router.get_json("access_control").unwrap()).unwrap();
    assert_eq!(acl["enabled"], true);
    assert_eq!(acl["default_permission"], "deny");
    let subjects: Vec<String> = acl["subjects"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|s| s["usernames"].as_array().cloned().unwrap_or_default())
        .filter_map(|u| u.as_str().map(str::to_owned))
        .collect();
    for (u, _) in &users {
        assert!(subjects.iter().any(|s| s == u), "user {u} has no ACL subject");
    }
    // Every rule is used by a policy, and every policy names known rules.
    let rules: Vec<&str> = acl["rules"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|r| r["id"].as_str())
        .collect();
    let used: Vec<&str> = acl["policies"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|p| p["rules"].as_array().unwrap().iter().filter_map(|r| r.as_str()))
        .collect();
    for r in &rules {
        assert!(used.contains(r), "rule {r} is in no policy");
    }
    for r in &used {
        assert!(rules.contains(r), "policy names unknown rule {r}");
    }
    let mut clients = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        match p.extension().and_then(|e| e.to_str()) {
            Some("json5") if name != "router.json5" => {
                let c = zenoh::Config::from_file(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!(c.get_json("mode").unwrap(), "\"client\"", "{name}");
                let user: String = serde_json::from_str(&c.get_json("transport/auth/usrpwd/user").unwrap()).unwrap();
                let pass: String =
                    serde_json::from_str(&c.get_json("transport/auth/usrpwd/password").unwrap()).unwrap();
                assert!(
                    users.contains(&(user.as_str(), pass.as_str())),
                    "{name}: {user} not in credentials.txt"
                );
                clients += 1;
            }
            Some("toml") if name.starts_with("station") => {
                let c = StationConfig::from_file(&p).unwrap();
                assert!(c.zenoh.config_file.as_ref().unwrap().is_file(), "{name}");
                c.zenoh.to_config().unwrap();
            }
            Some("toml") => {
                let v: toml::Value = toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
                let z: SessionParams = v["zenoh"].clone().try_into().unwrap();
                assert!(dir.join(z.config_file.unwrap()).is_file(), "{name}");
            }
            _ => {}
        }
    }
    assert_eq!(clients, 3, "station, uav1 and uav2 client configs");
}

/// `openssl` with `args` in `dir`; panics with its stderr on failure.
#[cfg(feature = "tls")]
fn openssl(dir: &Path, args: &[&str]) {
    let out = std::process::Command::new("openssl")
        .current_dir(dir)
        .args(args)
        .output()
        .expect("openssl not found");
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A CA (`NAME-ca.pem`) and certificates it signs: `router` for
/// 127.0.0.1, and one client certificate per common name in `clients`.
#[cfg(feature = "tls")]
fn make_pki(dir: &Path, name: &str, clients: &[&str]) {
    let ca_key = format!("{name}-ca.key");
    let ca = format!("{name}-ca.pem");
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            &ca_key,
            "-out",
            &ca,
            "-days",
            "2",
            "-subj",
            &format!("/CN={name}-ca"),
            "-addext",
            "basicConstraints=critical,CA:TRUE",
            "-addext",
            "keyUsage=critical,keyCertSign,cRLSign",
        ],
    );
    let ext = dir.join("ext.cnf");
    std::fs::write(
        &ext,
        "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n\
         extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=IP:127.0.0.1,DNS:localhost\n",
    )
    .unwrap();
    for cn in std::iter::once("router").chain(clients.iter().copied()) {
        let (key, csr, pem) = (
            format!("{name}-{cn}.key"),
            format!("{name}-{cn}.csr"),
            format!("{name}-{cn}.pem"),
        );
        openssl(
            dir,
            &[
                "req",
                "-newkey",
                "rsa:2048",
                "-nodes",
                "-keyout",
                &key,
                "-out",
                &csr,
                "-subj",
                &format!("/CN={cn}"),
            ],
        );
        openssl(
            dir,
            &[
                "x509",
                "-req",
                "-in",
                &csr,
                "-CA",
                &ca,
                "-CAkey",
                &ca_key,
                "-CAcreateserial",
                "-out",
                &pem,
                "-days",
                "2",
                "-extfile",
                "ext.cnf",
            ],
        );
    }
}

/// Add a `transport/link/tls` block to a rewritten secure config.
#[cfg(feature = "tls")]
fn add_tls(files: &SecureFiles, name: &str, out: &str, tls: &str) -> PathBuf {
    let text = std::fs::read_to_string(files.path(name)).unwrap();
    let from = "    link: { tx: { lease: 2000 }, rx: { max_message_size: 2097152 } },";
    assert!(text.contains(from), "{name} has no link line");
    let text = text
        .replace(
            from,
            &format!("    link: {{ tx: {{ lease: 2000 }}, rx: {{ max_message_size: 2097152 }}, tls: {{ {tls} }} }},"),
        )
        .replace("timeout_ms: -1", "timeout_ms: 3000");
    let p = files.path(out);
    std::fs::write(&p, text).unwrap();
    p
}

/// Without the `tls` feature Zenoh's TLS link is not built, and the mTLS
/// test below with it: said aloud, and a failure where every test must run.
#[cfg(not(feature = "tls"))]
#[test]
fn the_mutual_tls_test_needs_the_tls_feature() {
    crate::util::skip::skip(
        "the mutual TLS test",
        Some("the `tls` feature (cargo test --features nlopt,onboard,tls)".to_owned()),
    );
}

#[cfg(feature = "tls")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_mutual_tls_only_clients_with_a_certificate_reach_the_router_and_only_the_true_router_is_trusted() {
    let prefix = unique_prefix("mtls");
    let port = free_loopback_endpoint().unwrap();
    let endpoint = port.replace("tcp/", "tls/");
    let files = SecureFiles::new(&prefix, &endpoint);
    let d = files.dir.path();
    make_pki(d, "good", &["station", "uav1"]);
    make_pki(d, "rogue", &[]);
    let p = |f: &str| d.join(f).display().to_string();
    let router = add_tls(
        &files,
        "router.json5",
        "router-tls.json5",
        &format!(
            "listen_private_key: \"{}\", listen_certificate: \"{}\", root_ca_certificate: \"{}\", enable_mtls: true",
            p("good-router.key"),
            p("good-router.pem"),
            p("good-ca.pem")
        ),
    );
    let client_tls = |ca: &str, cn: Option<&str>| {
        let mut s = format!("root_ca_certificate: \"{}\", enable_mtls: true", p(ca));
        if let Some(cn) = cn {
            s += &format!(
                ", connect_private_key: \"{}\", connect_certificate: \"{}\"",
                p(&format!("good-{cn}.key")),
                p(&format!("good-{cn}.pem"))
            );
        }
        s
    };
    let station_cfg = add_tls(
        &files,
        "station.json5",
        "station-tls.json5",
        &client_tls("good-ca.pem", Some("station")),
    );
    let uav1_cfg = add_tls(
        &files,
        "vehicle-uav1.json5",
        "uav1-tls.json5",
        &client_tls("good-ca.pem", Some("uav1")),
    );
    // The right password, but: no client certificate; or a CA that did not
    // sign the router's certificate (as a vehicle facing a rogue router).
    let no_cert = add_tls(
        &files,
        "vehicle-uav1.json5",
        "nocert-tls.json5",
        &client_tls("good-ca.pem", None),
    );
    let wrong_ca = add_tls(
        &files,
        "vehicle-uav1.json5",
        "rogueca-tls.json5",
        &client_tls("rogue-ca.pem", Some("uav1")),
    );
    let _router = spawn_router(Some(&router), &endpoint);

    let mut refused = 0;
    for f in [&no_cert, &wrong_ca] {
        match with_file(f).open().await {
            Err(_) => refused += 1,
            Ok(s) => {
                eprintln!("{} opened a session", f.display());
                let _ = s.close().await;
            }
        }
    }
    assert_eq!(
        refused, 2,
        "a session opened without a client certificate or trusting another CA"
    );

    let fleet = Fleet::new(64, 64);
    let config = StationConfig {
        prefix: prefix.clone(),
        zenoh: with_file(&station_cfg),
        ..StationConfig::default()
    };
    let station = Station::start(config, fleet.clone())
        .await
        .expect("the station over mTLS");
    let mut uav1 = RawVehicle::new(&with_file(&uav1_cfg), &prefix, "uav1").await;
    uav1.fly(2.0, true).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let n = uav1.drain().len();
    eprintln!("mTLS: {refused}/2 sessions refused (no client certificate, untrusted router); uav1 heard {n} commands");
    assert!(n >= 10, "uav1 got only {n} commands over mTLS");
    station.shutdown().await;
}

/// Zenoh's session logs its whole configuration at debug level, and the
/// station's holds its password: `keepsight serve` under `RUST_LOG=debug`
/// logs Zenoh at debug, but never that line.
#[test]
fn a_debug_log_never_shows_the_station_password() {
    use std::io::Read;
    let endpoint = free_loopback_endpoint().unwrap();
    let files = SecureFiles::new(&unique_prefix("seclog"), &endpoint);
    let zenoh_cfg = std::fs::read_to_string(files.path("station.json5")).unwrap();
    let password = "change-me-station-7f3c";
    assert!(
        zenoh_cfg.contains(password),
        "the shipped station config changed its password"
    );
    let station = files.path("station-log.toml");
    std::fs::write(
        &station,
        format!(
            "name = \"ground\"\nprefix = \"seclog\"\n[zenoh]\nconfig_file = {:?}\n",
            files.path("station.json5")
        ),
    )
    .unwrap();
    // No router listens: the station keeps trying to connect, logging as it goes.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args(["serve", "--headless", "--no-record", "--config"])
        .arg(&station)
        .env("RUST_LOG", "debug")
        .env_remove("ZENOH_CONFIG")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let _ = child.kill();
    let _ = child.wait();
    let mut log = String::new();
    child.stderr.take().unwrap().read_to_string(&mut log).unwrap();
    assert!(
        log.lines().any(|l| l.contains("DEBUG") && l.contains("zenoh")),
        "Zenoh did not log at debug level, so the test shows nothing:\n{log}"
    );
    assert!(!log.contains(password), "the station's password is in its log");
}
