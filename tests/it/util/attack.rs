//! The attacker's side of `tests/it/attacks.rs`: the independent Python
//! attacker (`tests/py/attacker.py`, eclipse-zenoh in peer mode), a station
//! process with its log and recording kept and its open-file limit set,
//! what that process uses (CPU, memory, descriptors, from `/proc`), and
//! pairs of simulated vehicles, one attacked and one not, flown together.

use super::process::{Kid, exe};
use keepsight::vehicle::simulated::{self, VehicleConfig, VehicleReport};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// The Python modules the attacker imports.
pub const ATTACKER_NEEDS: &[&str] = &["zenoh"];

/// `python3 tests/py/attacker.py --endpoint E --prefix P [--listen L] ARGS`.
fn attacker_command(endpoint: &str, prefix: &str, listen: Option<&str>, args: &[&str]) -> Command {
    let mut cmd = Command::new("python3");
    cmd.arg(super::root().join("tests/py/attacker.py")).args([
        "--endpoint",
        &endpoint_of(endpoint),
        "--prefix",
        prefix,
    ]);
    if let Some(l) = listen {
        cmd.args(["--listen", &endpoint_of(l)]);
    }
    cmd.args(args).stdout(Stdio::piped()).stderr(Stdio::inherit());
    cmd
}

/// A Zenoh endpoint with its protocol (`tcp/...`).
fn endpoint_of(e: &str) -> String {
    if e.contains('/') {
        e.to_owned()
    } else {
        format!("tcp/{e}")
    }
}

/// A running attacker and the JSON lines it printed so far.
pub struct Attacker {
    kid: Kid,
    lines: std::sync::mpsc::Receiver<String>,
}

impl Attacker {
    /// Start one attack (see `attacker.py`'s subcommands).
    pub fn spawn(endpoint: &str, prefix: &str, listen: Option<&str>, args: &[&str]) -> Self {
        let mut child = attacker_command(endpoint, prefix, listen, args)
            .spawn()
            .expect("cannot start python3 tests/py/attacker.py");
        let out = child.stdout.take().expect("attacker stdout");
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(out).lines().map_while(Result::ok).take(1000) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            kid: Kid::new(child),
            lines,
        }
    }

    /// The next line it prints, within `limit`, as JSON.
    pub fn line(&self, limit: Duration) -> serde_json::Value {
        let l = self
            .lines
            .recv_timeout(limit)
            .unwrap_or_else(|_| panic!("the attacker printed nothing within {limit:?}"));
        serde_json::from_str(&l).unwrap_or_else(|e| panic!("attacker line {l:?}: {e}"))
    }

    /// Its last line once it exits (within `limit`), as JSON.
    pub fn finish(mut self, limit: Duration) -> serde_json::Value {
        let end = Instant::now() + limit;
        let mut last = None;
        loop {
            match self.lines.recv_timeout(end.saturating_duration_since(Instant::now())) {
                Ok(l) => last = Some(l),
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                    self.kid.kill9();
                    panic!("the attacker did not finish within {limit:?}");
                }
            }
        }
        let status = self.kid.child().wait().expect("attacker exit");
        assert!(status.success(), "the attacker failed: {status}");
        let l = last.expect("the attacker printed no result");
        serde_json::from_str(&l).unwrap_or_else(|e| panic!("attacker line {l:?}: {e}"))
    }
}

/// A `keepsight serve` process: its guard, pid, stderr file and dashboard port.
pub struct StationProcess {
    pub kid: Kid,
    pub pid: u32,
    pub log: PathBuf,
}

impl StationProcess {
    /// `keepsight serve --config DIR/NAME.toml` from `toml`, headless or with
    /// its dashboard on `http` (token `attack-test-token`), recording into
    /// `record` (or not), its open-file limits set to `nofile` (soft, hard;
    /// with `prlimit`) when given, stderr kept in `DIR/NAME.log`.
    pub fn spawn(
        dir: &Path,
        name: &str,
        toml: &str,
        http: Option<u16>,
        record: Option<&Path>,
        nofile: Option<(u64, u64)>,
    ) -> Self {
        let cfg = dir.join(format!("{name}.toml"));
        std::fs::write(&cfg, toml).unwrap();
        let log = dir.join(format!("{name}.log"));
        let mut cmd = match nofile {
            Some((soft, hard)) => {
                let mut c = Command::new("prlimit");
                c.arg(format!("--nofile={soft}:{hard}")).arg("--").arg(exe());
                c
            }
            None => Command::new(exe()),
        };
        cmd.args(["serve", "--config"]).arg(&cfg);
        match record {
            Some(r) => cmd.arg("--record").arg(r),
            None => cmd.arg("--no-record"),
        };
        match http {
            Some(port) => cmd.arg("--http").arg(format!("127.0.0.1:{port}")),
            None => cmd.arg("--headless"),
        };
        let child = cmd
            .env_remove("ZENOH_CONFIG")
            .env("KEEPSIGHT_TOKEN", "attack-test-token")
            // Zenoh's TCP listener says when it runs out of descriptors.
            .env("RUST_LOG", "info,zenoh=error,zenoh_link_tcp=warn")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("cannot start keepsight serve");
        let pid = child.id();
        Self {
            kid: Kid::new(child),
            pid,
            log,
        }
    }

    /// What it uses now.
    pub fn usage(&self) -> Usage {
        Usage::of(self.pid)
    }

    /// Its log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

/// What a process uses: CPU seconds so far, resident memory, descriptors.
#[derive(Debug, Clone, Copy)]
pub struct Usage {
    pub cpu_s: f64,
    pub rss_kib: u64,
    pub fds: usize,
}

impl Usage {
    /// Read `/proc/PID` (zeros for a process that is gone).
    pub fn of(pid: u32) -> Self {
        let cpu_s = keepsight::shell::cpu_seconds_of(pid).unwrap_or(0.0);
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        let rss_kib = keepsight::bench::fleet::parse_vm_rss(&status).unwrap_or(0);
        let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, Iterator::count);
        Self { cpu_s, rss_kib, fds }
    }
}

/// A simulated vehicle on `static` at 2x for `seconds` of simulated time.
pub fn sim_vehicle(id: &str, endpoint: &str, prefix: &str, seconds: f64) -> VehicleConfig {
    let mut c = VehicleConfig::new(id, "static", endpoint);
    c.prefix = prefix.to_owned();
    c.speed = 2.0;
    c.duration_s = Some(seconds);
    c
}

/// Fly `configs` together; their reports, in order (each run bounded).
pub async fn fly_all(configs: Vec<VehicleConfig>) -> Vec<VehicleReport> {
    let (_stop_tx, stop) = watch::channel(false);
    let tasks: Vec<_> = configs
        .into_iter()
        .map(|c| tokio::spawn(simulated::run(c, stop.clone())))
        .collect();
    let mut out = Vec::new();
    for t in tasks {
        let r = tokio::time::timeout(Duration::from_secs(90), t)
            .await
            .expect("a vehicle run timed out")
            .unwrap()
            .unwrap();
        out.push(r);
    }
    out
}

/// The share of its frames a vehicle saw answered.
pub fn answered(r: &VehicleReport) -> f64 {
    r.answered as f64 / r.frames.max(1) as f64
}

/// The attacked vehicle flew as the unattacked one beside it did: no
/// failsafe, and its share of frames answered within `tol` of the other's.
#[track_caller]
pub fn assert_as_unattacked(attacked: &VehicleReport, control: &VehicleReport, tol: f64, what: &str) {
    let (a, c) = (answered(attacked), answered(control));
    println!(
        "attacks: {what}: attacked answered {a:.3} ({} of {}), failsafe entries {}; unattacked {c:.3}, failsafe entries {}",
        attacked.answered, attacked.frames, attacked.failsafe_entries, control.failsafe_entries
    );
    assert_eq!(
        attacked.failsafe_entries, 0,
        "{what}: the attacked vehicle flew its failsafe: {attacked:?}"
    );
    assert!(
        a >= c - tol,
        "{what}: answered {a:.3} against {c:.3} unattacked (tolerance {tol})"
    );
}
