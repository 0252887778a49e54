//! Child processes: the `keepsight` binary, guards that kill what a test
//! started whatever happens, bounded waits for a child's output or exit,
//! and the router and station processes several test files start.

use std::io::BufRead;
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A child process, killed (SIGKILL) and reaped when dropped.
pub struct Kid(pub Option<Child>);

impl Kid {
    /// Guard `child`.
    pub fn new(child: Child) -> Self {
        Self(Some(child))
    }

    /// The running child.
    pub fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("the child was already killed")
    }

    /// SIGKILL the process and reap it.
    pub fn kill9(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Kid {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// The keepsight binary.
pub fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_keepsight")
}

/// Start `keepsight router [--config FILE] --listen ENDPOINT` and wait (at
/// most 20 s) for its `listening on` line.
pub fn spawn_router(config: Option<&Path>, endpoint: &str) -> Kid {
    let mut cmd = Command::new(exe());
    cmd.arg("router");
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    let mut child = cmd
        .args(["--listen", endpoint])
        .env_remove("ZENOH_CONFIG")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("cannot start keepsight router");
    let stdout = child.stdout.take().expect("router stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines().take(100) {
            match line {
                Ok(l) => {
                    if tx.send(l).is_err() {
                        break;
                    }
                }
                Err(_) => break,
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut kid = Kid(Some(child));
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(l) if l.starts_with("listening on ") => {
                assert!(l.contains(endpoint), "router listens elsewhere: {l}");
                return kid;
            }
            Ok(_) => {}
            Err(_) => {
                kid.kill9();
                panic!("the router did not report its endpoint within 20 s");
            }
        }
    }
}

/// Child processes killed (SIGKILL) and reaped when the guard drops,
/// whatever happens.
pub struct Children(pub Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Wait for a child with a bound; its stdout if it exited successfully.
pub fn wait_output(child: &mut std::process::Child, limit: Duration) -> String {
    let start = Instant::now();
    loop {
        match child.try_wait().unwrap() {
            Some(status) => {
                let mut out = String::new();
                if let Some(s) = child.stdout.as_mut() {
                    std::io::Read::read_to_string(s, &mut out).unwrap();
                }
                assert!(status.success(), "child failed: {status}; stdout {out}");
                return out;
            }
            None if start.elapsed() > limit => panic!("child still running after {limit:?}"),
            None => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

/// `keepsight serve --no-record` on the station file `dir/NAME.toml` written
/// from `toml`, headless or with its dashboard on `http` (token
/// `integrity-test-token`); stdout and stderr discarded.
pub fn spawn_station_process(dir: &Path, name: &str, toml: &str, http: Option<u16>) -> Kid {
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(&cfg, toml).unwrap();
    let mut cmd = Command::new(exe());
    cmd.args(["serve", "--no-record", "--config"]).arg(&cfg);
    match http {
        Some(port) => cmd.arg("--http").arg(format!("127.0.0.1:{port}")),
        None => cmd.arg("--headless"),
    };
    let child = cmd
        .env_remove("ZENOH_CONFIG")
        .env("KEEPSIGHT_TOKEN", "integrity-test-token")
        .stdout(Stdio::null())
        .stderr(test_log(name))
        .spawn()
        .expect("cannot start keepsight serve");
    Kid(Some(child))
}

/// Where a test process's log goes: `$KEEPSIGHT_TEST_LOGS/<name>.log`
/// when that folder is set (to read what a failed run's processes did),
/// nowhere otherwise.
pub fn test_log(name: &str) -> Stdio {
    logs_dir()
        .and_then(|dir| std::fs::File::create(dir.join(format!("{name}.log"))).ok())
        .map_or_else(Stdio::null, Stdio::from)
}

/// `$KEEPSIGHT_TEST_LOGS`, where set.
pub fn logs_dir() -> Option<std::path::PathBuf> {
    std::env::var_os("KEEPSIGHT_TEST_LOGS").map(std::path::PathBuf::from)
}

/// The station file of a peer station `ground` listening on `endpoint`.
pub fn peer_station_toml(prefix: &str, endpoint: &str) -> String {
    format!("name = \"ground\"\nprefix = \"{prefix}\"\n[zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n")
}

/// Send SIGTERM to `child` and wait at most `limit` for it to exit
/// successfully (exit code 0).
pub fn terminate(child: &mut Kid, what: &str, limit: Duration) {
    let c = child.child();
    let pid = c.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let end = Instant::now() + limit;
    let status = loop {
        if let Some(s) = c.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "{what} did not stop on SIGTERM within {limit:?}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success(), "{what} exited with {status}");
}

/// `keepsight demo --vehicles 3 --speed 4 --duration 600` with its
/// dashboard on `http`, its Zenoh peer listening on `zenoh`, key prefix
/// `prefix`, the operator token `token`, and `extra` arguments; output
/// discarded.
pub fn spawn_demo(http: SocketAddr, zenoh: &str, prefix: &str, token: &str, extra: &[&str]) -> Kid {
    Kid::new(
        Command::new(exe())
            .args([
                "demo",
                "--vehicles",
                "3",
                "--http",
                &http.to_string(),
                "--listen",
                zenoh,
            ])
            .args(["--speed", "4", "--duration", "600", "--prefix", prefix])
            .args(extra)
            .env(keepsight::dashboard::TOKEN_ENV, token)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("cannot start keepsight demo"),
    )
}
