//! Real autopilots for the onboard tests: ArduPilot's ArduPlane 4.6.3 SITL
//! and PX4 1.15's SIH airplane (`../shared/sitl/`, each with a README),
//! one per test on its own instance, in a temporary working directory,
//! killed with its whole process group when the test ends (panics
//! included), and the camera stand-in `tests/py/sitl_camera.py` that flies
//! the pre-flight, taps the bridge's link and plays camera and target.
//!
//! The binaries are found at `$KEEPSIGHT_ARDUPLANE` / `$KEEPSIGHT_PX4` (the
//! PX4 folder, with `bin/px4` and `etc/`) or `../shared/sitl/arduplane` /
//! `../shared/sitl/px4/` beside the repository. Without them a test skips
//! with a loud message saying how to get one, even under
//! `KEEPSIGHT_TEST_REQUIRE_ALL` ([`without_sitl`]): the autopilots are
//! large third-party builds that `tests/run` cannot install.
//!
//! Instances are picked so that parallel tests (and other users of the
//! machine) do not collide: every port the instance would bind is tried
//! first. `--speedup K` / `PX4_SIM_SPEED_FACTOR=K` is the fixture's
//! parameter ([`speedup`], `KEEPSIGHT_SITL_SPEEDUP`; by default 3 for
//! ArduPlane, 1 for PX4).

use std::collections::HashSet;
use std::io::BufRead;
use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

/// Which SITL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autopilot {
    /// ArduPlane 4.6.3, `--model plane`.
    ArduPlane,
    /// PX4 1.15, SIH airplane.
    Px4,
}

impl Autopilot {
    fn env(self) -> &'static str {
        match self {
            Self::ArduPlane => "KEEPSIGHT_ARDUPLANE",
            Self::Px4 => "KEEPSIGHT_PX4",
        }
    }

    fn shared(self) -> PathBuf {
        let sitl = crate::util::root().join("../shared/sitl");
        match self {
            Self::ArduPlane => sitl.join("arduplane"),
            Self::Px4 => sitl.join("px4"),
        }
    }

    fn how_to_get(self) -> &'static str {
        match self {
            Self::ArduPlane => {
                "ArduPilot's ArduPlane SITL (tag Plane-4.6.3: `./waf configure --board sitl && ./waf plane`, \
                 then KEEPSIGHT_ARDUPLANE=build/sitl/bin/arduplane; plane.parm and plane-mount.parm beside it)"
            }
            Self::Px4 => {
                "PX4's SITL (release/1.15 with the SIH airplane fixes: `make px4_sitl_default`, then \
                 KEEPSIGHT_PX4=a folder holding bin/px4 and etc/ from build/px4_sitl_default)"
            }
        }
    }

    /// The binary (ArduPlane) or the folder with `bin/px4` and `etc/` (PX4).
    pub fn locate(self) -> Option<PathBuf> {
        let from_env = std::env::var_os(self.env()).map(PathBuf::from);
        let path = from_env.unwrap_or_else(|| self.shared());
        let ok = match self {
            Self::ArduPlane => path.is_file(),
            Self::Px4 => path.join("bin/px4").is_file() && path.join("etc").is_dir(),
        };
        ok.then_some(path)
    }
}

/// The SITL of `autopilot`, or `None` after a loud skip message naming
/// where it was looked for and how to get one. Not subject to
/// `KEEPSIGHT_TEST_REQUIRE_ALL` (`tests/run` cannot install an autopilot).
pub fn without_sitl(test: &str, autopilot: Autopilot) -> Option<PathBuf> {
    if let Some(p) = autopilot.locate() {
        return Some(p);
    }
    let bar = "=".repeat(78);
    eprintln!(
        "{bar}\nSKIPPED {test}: no {autopilot:?} SITL at ${} or {}.\nGet {}.\n{bar}",
        autopilot.env(),
        autopilot.shared().display(),
        autopilot.how_to_get()
    );
    None
}

/// The SITL speed-up the tests use: `KEEPSIGHT_SITL_SPEEDUP`, or by
/// default 3 for ArduPlane and 1 for PX4. The bridge follows the
/// autopilot's pace (its capture times and its control clock: commands'
/// validity, the loss-of-command grace, the setpoint rate), so the station
/// and bridge hold at any rate the machine can run; ArduPlane's flights
/// were measured at 1 and 3 alike (docs/REPRODUCTION.md). PX4's SIH runs
/// lockstep and has lagged real time on a loaded machine (0.37 of it); its
/// flight was not measured faster than real time and stays at 1.
pub fn speedup(autopilot: Autopilot) -> f64 {
    std::env::var("KEEPSIGHT_SITL_SPEEDUP")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|k| k.is_finite() && *k >= 1.0 && *k <= 20.0)
        .unwrap_or(match autopilot {
            Autopilot::ArduPlane => 3.0,
            Autopilot::Px4 => 1.0,
        })
}

static CLAIMED: Mutex<Option<HashSet<(bool, u32)>>> = Mutex::new(None);

fn tcp_free(port: u32) -> bool {
    u16::try_from(port).is_ok_and(|p| TcpListener::bind(("0.0.0.0", p)).is_ok())
}

fn udp_free(port: u32) -> bool {
    u16::try_from(port).is_ok_and(|p| UdpSocket::bind(("0.0.0.0", p)).is_ok())
}

/// An instance number whose ports are all free now, claimed for this
/// process (ArduPlane 20..60: TCP 5760-5763 + 10 I, UDP 9002-9003 + 10 I;
/// PX4 1..9: its seven UDP links).
fn pick_instance(autopilot: Autopilot) -> u32 {
    let px4 = autopilot == Autopilot::Px4;
    let range = if px4 { 1..=9 } else { 20..=60 };
    let mut claimed = CLAIMED.lock().unwrap();
    let set = claimed.get_or_insert_with(HashSet::new);
    for n in range {
        if set.contains(&(px4, n)) {
            continue;
        }
        let free = if px4 {
            [18570, 14580, 14540, 14280, 13030, 19450, 19410]
                .iter()
                .all(|base| udp_free(base + n))
        } else {
            (5760..=5763).all(|p| tcp_free(p + 10 * n)) && (9002..=9003).all(|p| udp_free(p + 10 * n))
        };
        if free {
            set.insert((px4, n));
            return n;
        }
    }
    panic!("no free {autopilot:?} SITL instance");
}

/// A process and its whole group, SIGKILLed and reaped when dropped.
pub struct Group(Option<Child>);

impl Group {
    /// Start `cmd` as the leader of a new process group.
    pub fn spawn(cmd: &mut Command, what: &str) -> Self {
        use std::os::unix::process::CommandExt;
        let child = cmd
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {what}: {e}"));
        Self(Some(child))
    }

    /// SIGKILL the group and reap the leader.
    ///
    /// killpg(2) itself, never the `kill` command: procps-ng 4.0's `kill
    /// -KILL -12345` (Debian's, no `--`) reads the group as the option
    /// `-1` and sends kill(-1, SIGKILL), which as root ends every process
    /// on the machine whenever the group id starts with a 1.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.0.take() {
            let group = i32::try_from(c.id())
                .ok()
                .filter(|p| *p > 1)
                .and_then(rustix::process::Pid::from_raw);
            if let Some(group) = group {
                let _ = rustix::process::kill_process_group(group, rustix::process::Signal::KILL);
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Whether it still runs.
    pub fn running(&mut self) -> bool {
        self.0.as_mut().is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    /// The leader, unless killed.
    pub fn child(&mut self) -> Option<&mut Child> {
        self.0.as_mut()
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Start a SITL in `dir`, its output in `dir/sitl.out` and `dir/sitl.err`.
fn spawn_sitl(cmd: &mut Command, dir: &Path, what: &str) -> Group {
    let file = |name: &str| std::fs::File::create(dir.join(name)).unwrap();
    Group::spawn(
        cmd.current_dir(dir)
            .stdin(Stdio::null())
            .stdout(file("sitl.out"))
            .stderr(file("sitl.err")),
        what,
    )
}

/// A running SITL.
pub struct Sitl {
    /// The autopilot.
    pub autopilot: Autopilot,
    /// `-I` / `-i`.
    pub instance: u32,
    /// The autopilot's MAVLink system id (ArduPlane 1, PX4 instance + 1).
    pub sysid: u32,
    /// Autopilot seconds per wall second.
    pub speedup: f64,
    /// The UDP port the autopilot's companion link sends to (the tap).
    pub companion_port: u16,
    /// The working directory (its logs are `sitl.out`, `sitl.err`).
    pub dir: tempfile::TempDir,
    process: Group,
}

impl Sitl {
    /// Start ArduPlane at `speedup` with `plane.parm`, `plane-mount.parm`
    /// and `params` layered on them (a `test.parm`, e.g. `SIM_WIND_SPD`),
    /// its SERIAL1 a UDP client of a free port (the tap's). SERIAL0 (TCP
    /// 5760 + 10 I) holds the simulation until the camera connects.
    pub fn arduplane(binary: &Path, speedup: f64, params: &[(&str, f64)]) -> Self {
        let instance = pick_instance(Autopilot::ArduPlane);
        let dir = tempfile::tempdir().unwrap();
        let parms = binary.parent().unwrap_or(Path::new("."));
        let mut test_parm = String::from("# layered by tests/it/util/sitl.rs\n");
        for (k, v) in params {
            test_parm.push_str(&format!("{k} {v}\n"));
        }
        std::fs::write(dir.path().join("test.parm"), test_parm).unwrap();
        let companion_port = crate::util::net::free_udp_port();
        let defaults = format!(
            "{},{},{}",
            parms.join("plane.parm").display(),
            parms.join("plane-mount.parm").display(),
            dir.path().join("test.parm").display()
        );
        let process = spawn_sitl(
            Command::new(binary)
                .args([
                    "--model",
                    "plane",
                    "--speedup",
                    &speedup.to_string(),
                    "--defaults",
                    &defaults,
                ])
                .args(["--home", "-35.363261,149.165230,584,353", "-I", &instance.to_string()])
                .args([
                    "--sysid",
                    "1",
                    "-w",
                    "--serial1",
                    &format!("udpclient:127.0.0.1:{companion_port}"),
                ]),
            dir.path(),
            "the ArduPlane SITL",
        );
        Self {
            autopilot: Autopilot::ArduPlane,
            instance,
            sysid: 1,
            speedup,
            companion_port,
            dir,
            process,
        }
    }

    /// Start PX4's SIH airplane at `speedup` (lockstep), its virtual gimbal
    /// on (MNT_MODE_IN 4, MNT_MODE_OUT 0; MNT_DO_STAB 2 and MNT_RANGE_* 360
    /// for the ROI) and `params` set at boot (`rc/px4-rc.params`).
    pub fn px4(folder: &Path, speedup: f64, params: &[(&str, f64)]) -> Self {
        let instance = pick_instance(Autopilot::Px4);
        let dir = tempfile::tempdir().unwrap();
        let rc = dir.path().join("rc");
        let bin = dir.path().join("bin");
        std::fs::create_dir_all(&rc).unwrap();
        std::fs::create_dir_all(&bin).unwrap();
        let mut script = String::from("#!/bin/sh\n");
        let gimbal = [
            ("MNT_MODE_IN", 4.0),
            ("MNT_MODE_OUT", 0.0),
            ("MNT_DO_STAB", 2.0),
            ("MNT_RANGE_PITCH", 360.0),
            ("MNT_RANGE_ROLL", 360.0),
            ("MNT_RANGE_YAW", 360.0),
        ];
        for (k, v) in gimbal.iter().chain(params) {
            script.push_str(&format!("param set {k} {v}\n"));
        }
        let file = rc.join("px4-rc.params");
        std::fs::write(&file, script).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o755)).unwrap();
        // The start-up scripts call the module aliases (px4-param, ...): links
        // to the one binary, made here (a copied tree may hold them as files).
        let px4 = folder.join("bin/px4");
        for entry in std::fs::read_dir(folder.join("bin")).unwrap().flatten() {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with("px4-") && !name.ends_with(".sh") {
                std::os::unix::fs::symlink(&px4, bin.join(&*name)).unwrap();
            }
        }
        let path = format!(
            "{}:{}:{}:{}",
            rc.display(),
            bin.display(),
            folder.join("bin").display(),
            std::env::var("PATH").unwrap_or_default()
        );
        let process = spawn_sitl(
            Command::new(&px4)
                .args(["-i", &instance.to_string(), "-d"])
                .arg(folder.join("etc"))
                .env("PATH", path)
                .env("PX4_SIM_MODEL", "sihsim_airplane")
                .env("PX4_SIM_SPEED_FACTOR", speedup.to_string()),
            dir.path(),
            "the PX4 SITL",
        );
        Self {
            autopilot: Autopilot::Px4,
            instance,
            sysid: instance + 1,
            speedup,
            companion_port: u16::try_from(14540 + instance).unwrap(),
            dir,
            process,
        }
    }

    /// Whether the SITL still runs.
    pub fn running(&mut self) -> bool {
        self.process.running()
    }

    /// The last `lines` lines of the SITL's output, for a failure message.
    pub fn tail(&self, lines: usize) -> String {
        let text = std::fs::read_to_string(self.dir.path().join("sitl.out")).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }
}

/// The camera stand-in's settings (`tests/py/sitl_camera.py --help`).
#[derive(Debug, Clone)]
pub struct CameraArgs {
    /// static, straight or manoeuvre.
    pub target: &'static str,
    /// m/s.
    pub target_speed: f64,
    /// Tracking altitude above home, m.
    pub altitude: f64,
    /// The pre-flight loiter's radius (the station's R_d), m.
    pub radius: f64,
    /// R_M, m.
    pub range_limit: f64,
    /// Phases after the hand-over, `name:seconds[:turn_in]` (autopilot
    /// time; a tracking phase's first `turn_in` seconds are not scored:
    /// `--turn-in-s` for the first phase, none for the others by default).
    pub phases: &'static str,
    /// The target's start, metres north of home.
    pub target_north_m: f64,
    /// Autopilot seconds after the hand-over the target stands still
    /// before it moves.
    pub target_start_s: f64,
    /// The pre-flight loiter's centre, metres east of the target: the
    /// bridge has to fly the aircraft to the target.
    pub loiter_away_m: f64,
}

/// The camera stand-in, its stdout read line by line on a thread.
pub struct Camera {
    process: Group,
    lines: Receiver<String>,
    /// Its stderr (the pre-flight's log).
    pub log: PathBuf,
}

impl Camera {
    /// Start the stand-in for `sitl`: the tap between the autopilot's
    /// companion link and the bridge's `bridge_port`, detections to
    /// `detector`, Zenoh from `zenoh` (the bridge's listen endpoint).
    pub fn start(
        sitl: &Sitl,
        bridge_port: u16,
        detector: u16,
        zenoh: &str,
        prefix: &str,
        id: &str,
        a: &CameraArgs,
    ) -> Self {
        let log = sitl.dir.path().join("camera.err");
        let autopilot = match sitl.autopilot {
            Autopilot::ArduPlane => "ardupilot",
            Autopilot::Px4 => "px4",
        };
        let pairs = [
            ("--autopilot", autopilot.to_owned()),
            ("--instance", sitl.instance.to_string()),
            ("--sysid", sitl.sysid.to_string()),
            ("--speedup", sitl.speedup.to_string()),
            ("--tap-listen", sitl.companion_port.to_string()),
            ("--bridge-port", bridge_port.to_string()),
            ("--detector", format!("127.0.0.1:{detector}")),
            ("--zenoh", zenoh.to_owned()),
            ("--prefix", prefix.to_owned()),
            ("--id", id.to_owned()),
            ("--target", a.target.to_owned()),
            ("--target-speed", a.target_speed.to_string()),
            ("--altitude", a.altitude.to_string()),
            ("--radius", a.radius.to_string()),
            ("--range-limit", a.range_limit.to_string()),
            ("--target-north-m", a.target_north_m.to_string()),
            ("--target-start-s", a.target_start_s.to_string()),
            ("--loiter-away-m", a.loiter_away_m.to_string()),
            ("--phases", a.phases.to_owned()),
        ];
        let mut cmd = Command::new("python3");
        cmd.arg(crate::util::root().join("tests/py/sitl_camera.py"));
        for (flag, value) in &pairs {
            cmd.arg(flag).arg(value);
        }
        cmd.arg("--truth")
            .arg(sitl.dir.path().join("truth.jsonl"))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap());
        if sitl.autopilot == Autopilot::Px4 {
            cmd.args(["--gcs-port", &crate::util::net::free_udp_port().to_string()]);
        }
        let mut process = Group::spawn(&mut cmd, "python3 tests/py/sitl_camera.py");
        let stdout = process.0.as_mut().and_then(|c| c.stdout.take()).unwrap();
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self { process, lines, log }
    }

    /// The next JSON line within `limit` (wall time).
    pub fn next(&mut self, limit: Duration) -> Option<serde_json::Value> {
        let end = Instant::now() + limit;
        loop {
            let left = end.checked_duration_since(Instant::now())?;
            let line = self.lines.recv_timeout(left).ok()?;
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) {
                return Some(v);
            }
        }
    }

    /// The first JSON line within `limit` for which `pick` gives a value;
    /// panics with the stand-in's log, saying `what` was awaited, if it
    /// ends or stalls first.
    fn wait_for<T>(&mut self, limit: Duration, what: &str, mut pick: impl FnMut(&serde_json::Value) -> Option<T>) -> T {
        let end = Instant::now() + limit;
        while let Some(v) = self.next(end.saturating_duration_since(Instant::now())) {
            if let Some(found) = pick(&v) {
                return found;
            }
        }
        panic!("the camera stand-in gave no {what}: {}", self.tail());
    }

    /// Wait (at most `limit`) for the phase `name` to begin.
    pub fn phase(&mut self, name: &str, limit: Duration) {
        self.wait_for(limit, &format!("phase {name}"), |v| {
            (v["event"] == "phase" && v["name"] == name).then_some(())
        });
    }

    /// The summary line, within `limit`.
    pub fn summary(&mut self, limit: Duration) -> serde_json::Value {
        self.wait_for(limit, "summary", |v| v.get("summary").cloned())
    }

    /// The end of its log.
    pub fn tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(15)..].join("\n")
    }

    /// Stop it.
    pub fn kill(&mut self) {
        self.process.kill();
    }
}

/// Whether process `pid` is gone or a zombie (`/proc/PID/stat`'s state).
fn ended(pid: &str) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |s| {
        s.rsplit(')').next().is_some_and(|r| r.trim_start().starts_with('Z'))
    })
}

/// [`Group::kill`] ends the whole group, a grandchild of its leader too,
/// and nothing outside it (a bystander in its own group lives on). The
/// `kill -KILL -PGID` it replaced reached no group at all on procps-ng 4.0
/// (the grandchild lived) unless the id started with a 1, and then every
/// process on the machine: this test must not be run against that code.
#[test]
fn a_group_kill_ends_its_group_and_spares_a_bystander() {
    let mut bystander = Group::spawn(Command::new("sleep").arg("30"), "a bystander");
    let mut group = Group::spawn(
        Command::new("sh")
            .args(["-c", "sleep 30 & echo $!; wait"])
            .stdout(Stdio::piped()),
        "a group",
    );
    let stdout = group.child().and_then(|c| c.stdout.take()).unwrap();
    let mut line = String::new();
    std::io::BufReader::new(stdout).read_line(&mut line).unwrap();
    let grandchild = line.trim().to_owned();
    assert!(!ended(&grandchild), "the grandchild {grandchild} never ran");
    group.kill();
    let end = Instant::now() + Duration::from_secs(5);
    while !ended(&grandchild) && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        ended(&grandchild),
        "the grandchild {grandchild} outlived its group's kill"
    );
    assert!(bystander.running(), "the bystander was killed too");
}
