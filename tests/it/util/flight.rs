//! One closed-loop flight on a real autopilot: `keepsight serve` and
//! `keepsight onboard` (the binaries, on the shipped config files of the
//! airframe in `config/`), a SITL ([`super::sitl`]) and the camera stand-in,
//! with the station killed and started again at the phases the test names.
//! The stand-in's summary (`tests/py/sitl_metrics.py`) and the bridge's own
//! report are what the tests assert on.
//!
//! Loopback only: free ports, multicast scouting off, a unique key prefix,
//! every wait bounded by the flight's length at the SITL's speed-up (for a
//! lockstep simulator down to a quarter of it), one flight at a time.

use super::net::{free_udp_port, unique_prefix};
use super::process::{Kid, exe, logs_dir, spawn_station_process, test_log};
use super::sitl::{Autopilot, Camera, CameraArgs, Group, Sitl, speedup, without_sitl};
use super::skip;
use keepsight::session::free_loopback_endpoint;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// What to fly.
#[derive(Debug, Clone)]
pub struct Flight {
    /// The SITL.
    pub autopilot: Autopilot,
    /// SITL parameters for this flight (e.g. the wind).
    pub params: Vec<(&'static str, f64)>,
    /// The camera, the target and the phases.
    pub camera: CameraArgs,
    /// The station's controller parameters (`config/...`).
    pub station_params: &'static str,
    /// The bridge's config file (`config/...`).
    pub onboard: &'static str,
    /// The phase at whose start the station is killed (SIGKILL).
    pub kill_station_at: Option<&'static str>,
    /// The phase at whose start the station is started again.
    pub restart_station_at: Option<&'static str>,
}

/// An airframe's config files and figures.
#[derive(Debug, Clone, Copy)]
pub struct Airframe {
    /// The SITL.
    pub autopilot: Autopilot,
    /// The station's controller parameters (`config/...`).
    pub station_params: &'static str,
    /// The bridge's config file (`config/...`).
    pub onboard: &'static str,
    /// The tracking altitude above home, m.
    pub altitude: f64,
    /// R_d of the station's parameters, m.
    pub r_d: f64,
    /// R_M of the station's parameters, m.
    pub r_m: f64,
    /// The target's start, metres north of home (ahead of the takeoff).
    pub target_north_m: f64,
}

impl Airframe {
    /// The SITL, or `None` after a skip (no SITL, or no Python peers).
    pub fn ready(&self, test: &str) -> Option<PathBuf> {
        let path = without_sitl(test, self.autopilot)?;
        (!skip::without_python(test, &["pymavlink", "zenoh"])).then_some(path)
    }

    /// A flight of a `target` (static, straight, manoeuvre) at `speed` m/s
    /// through `phases`, with SITL `params`: the station is killed when a
    /// `loiter` phase begins and started again when a `return` phase does.
    pub fn flight(
        &self,
        target: &'static str,
        speed: f64,
        phases: &'static str,
        params: Vec<(&'static str, f64)>,
    ) -> Flight {
        Flight {
            autopilot: self.autopilot,
            params,
            camera: CameraArgs {
                target,
                target_speed: speed,
                altitude: self.altitude,
                radius: self.r_d,
                range_limit: self.r_m,
                phases,
                target_north_m: self.target_north_m,
                target_start_s: 0.0,
                loiter_away_m: 1.5 * self.r_d,
            },
            station_params: self.station_params,
            onboard: self.onboard,
            kill_station_at: phases.contains("loiter").then_some("loiter"),
            restart_station_at: phases.contains("return").then_some("return"),
        }
    }
}

/// What was flown.
pub struct Flown {
    /// The stand-in's summary.
    pub summary: serde_json::Value,
    /// The bridge's `--json` report (Null if it gave none).
    pub bridge: serde_json::Value,
    /// Wall seconds the flight took, from the SITL's start.
    pub wall_s: f64,
}

const ID: &str = "uav1";

/// The station's file: `proposed+est` on `params`.
fn station_toml(prefix: &str, endpoint: &str, params: &Path) -> String {
    format!(
        "name = \"ground\"\nprefix = \"{prefix}\"\nmethod = \"proposed+est\"\nparams_file = {:?}\n\
         [zenoh]\nlisten = [\"{endpoint}\"]\nuse_env = false\n",
        params.display().to_string()
    )
}

/// The shipped `onboard` file with this flight's connection: id, prefix,
/// the MAVLink port, the detector port, the Zenoh endpoints and (PX4) the
/// autopilot's system id. Nothing else is changed.
fn bridge_toml(
    file: &Path,
    prefix: &str,
    mav_port: u16,
    det_port: u16,
    station: &str,
    listen: &str,
    sysid: u32,
) -> String {
    let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let mut t: toml::Table = toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let s = |v: &str| toml::Value::String(v.to_owned());
    t.insert("id".into(), s(ID));
    t.insert("prefix".into(), s(prefix));
    t.insert("mavlink".into(), s(&format!("udpin:127.0.0.1:{mav_port}")));
    t.insert("system_id".into(), toml::Value::Integer(i64::from(sysid)));
    let mut det = toml::Table::new();
    det.insert("bind".into(), s(&format!("127.0.0.1:{det_port}")));
    t.insert("detector".into(), toml::Value::Table(det));
    let mut z = toml::Table::new();
    z.insert("listen".into(), toml::Value::Array(vec![s(listen)]));
    z.insert("connect".into(), toml::Value::Array(vec![s(station)]));
    z.insert("use_env".into(), toml::Value::Boolean(false));
    t.insert("zenoh".into(), toml::Value::Table(z));
    toml::to_string(&t).unwrap()
}

/// Stop the bridge with SIGTERM and read its report (bounded).
fn bridge_report(bridge: &mut Group, limit: Duration) -> serde_json::Value {
    let Some(child) = bridge.child() else {
        return serde_json::Value::Null;
    };
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if let Ok(Some(_)) = child.try_wait() {
            let mut out = String::new();
            if let Some(s) = child.stdout.as_mut() {
                let _ = std::io::Read::read_to_string(s, &mut out);
            }
            return serde_json::from_str(out.trim()).unwrap_or(serde_json::Value::Null);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    serde_json::Value::Null
}

/// The test's name without its module path.
fn short(test: &str) -> &str {
    test.rsplit("::").next().unwrap_or(test)
}

/// With `$KEEPSIGHT_TEST_LOGS` set, the flight's text files (the
/// stand-in's truth and log, the autopilot's output) copied there as
/// `<test>-<file>`, to read a failed flight back; the bridge's log is
/// `<test>-bridge.log` beside them.
fn keep_files(test: &str, from: &Path) {
    let Some(dir) = logs_dir() else { return };
    for entry in std::fs::read_dir(from).into_iter().flatten().flatten() {
        let path = entry.path();
        let text = path
            .extension()
            .is_some_and(|e| ["err", "out", "jsonl", "log"].iter().any(|k| e == *k));
        if text && entry.file_type().is_ok_and(|t| t.is_file()) {
            let name = format!("{}-{}", short(test), entry.file_name().to_string_lossy());
            let _ = std::fs::copy(&path, dir.join(name));
        }
    }
}

/// One SITL flight at a time in this process: the suite runs tests on
/// parallel threads, and two lockstep simulators beside each other (and
/// beside the rest of the suite on two cores) would only slow both.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Fly `flight` on the SITL at `sitl_path` (found by [`super::sitl::without_sitl`]),
/// after any other flight of this process has landed.
pub fn fly(test: &str, sitl_path: &Path, flight: &Flight) -> Flown {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let root = super::root();
    let k = speedup(flight.autopilot);
    let prefix = unique_prefix("sitl");
    let station_ep = free_loopback_endpoint().unwrap();
    let bridge_ep = free_loopback_endpoint().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let station_cfg = station_toml(&prefix, &station_ep, &root.join(flight.station_params));
    let station_log = format!("{}-station", short(test));
    let mut station: Kid = spawn_station_process(dir.path(), &station_log, &station_cfg, None);
    let start = Instant::now();
    let mut sitl = match flight.autopilot {
        Autopilot::ArduPlane => Sitl::arduplane(sitl_path, k, &flight.params),
        Autopilot::Px4 => Sitl::px4(sitl_path, k, &flight.params),
    };
    let (mav_port, det_port) = (free_udp_port(), free_udp_port());
    let bridge_cfg = dir.path().join("onboard.toml");
    let toml = bridge_toml(
        &root.join(flight.onboard),
        &prefix,
        mav_port,
        det_port,
        &station_ep,
        &bridge_ep,
        sitl.sysid,
    );
    std::fs::write(&bridge_cfg, toml).unwrap();
    let mut bridge = Group::spawn(
        Command::new(exe())
            .args(["onboard", "--json", "--config"])
            .arg(&bridge_cfg)
            .env_remove("ZENOH_CONFIG")
            .env("RUST_LOG", "info,zenoh=warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(test_log(&format!("{}-bridge", short(test)))),
        "keepsight onboard",
    );
    let mut camera = Camera::start(&sitl, mav_port, det_port, &bridge_ep, &prefix, ID, &flight.camera);
    // The pre-flight takes about 80 s of autopilot time; each phase its own.
    let total: f64 = flight
        .camera
        .phases
        .split(',')
        .filter_map(|p| p.split(':').nth(1)?.parse::<f64>().ok())
        .sum();
    // A lockstep SIH on a loaded machine runs as slowly as 0.37 of real
    // time: wait for down to a quarter (the stand-in's own waits, bounded
    // alike, end it sooner when the autopilot's clock has run out).
    let limit = |sim_s: f64| Duration::from_secs_f64(sim_s / (k * 0.25) + 60.0);
    let first = flight.camera.phases.split(':').next().unwrap_or("track");
    camera.phase(first, limit(200.0));
    eprintln!("{test}: handed over after {:.1} s", start.elapsed().as_secs_f64());
    if let Some(kill) = flight.kill_station_at {
        camera.phase(kill, limit(total));
        station.kill9();
        eprintln!("{test}: station killed at {:.1} s", start.elapsed().as_secs_f64());
    }
    if let Some(again) = flight.restart_station_at {
        camera.phase(again, limit(total));
        station = spawn_station_process(dir.path(), &format!("{station_log}-again"), &station_cfg, None);
        eprintln!(
            "{test}: station started again at {:.1} s",
            start.elapsed().as_secs_f64()
        );
    }
    let summary = camera.summary(limit(total));
    let wall_s = start.elapsed().as_secs_f64();
    let report = bridge_report(&mut bridge, Duration::from_secs(10));
    assert!(sitl.running(), "{test}: the SITL died: {}", sitl.tail(20));
    drop(station);
    keep_files(test, sitl.dir.path());
    eprintln!("{test} ({wall_s:.1} s wall at speed-up {k}):\nsummary {summary}\nbridge {report}");
    Flown {
        summary,
        bridge: report,
        wall_s,
    }
}

/// Failed checks, collected so that one flight reports all of them.
#[derive(Default)]
pub struct Checks(Vec<String>);

impl Checks {
    /// Record `what` unless `ok`.
    pub fn check(&mut self, ok: bool, what: impl Into<String>) {
        if !ok {
            self.0.push(what.into());
        }
    }

    /// Panic with every failed check.
    #[track_caller]
    pub fn done(self, test: &str, flown: &Flown) {
        assert!(
            self.0.is_empty(),
            "{test}: {} failed:\n- {}\nsummary {}\nbridge {}",
            self.0.len(),
            self.0.join("\n- "),
            flown.summary,
            flown.bridge
        );
    }
}

impl Checks {
    /// The goals both issues share, on the `track` phase
    /// ([`Checks::in_range_and_image_in`]).
    pub fn in_range_and_image(&mut self, s: &serde_json::Value) {
        self.in_range_and_image_in(s, "track");
    }

    /// The goals on tracking phase `phase`: flown by the bridge (the
    /// autopilot in its command mode 95 % of the time after the turn-in),
    /// within R_M at least 98 % of the time after the turn-in, the target
    /// in the image in 99 % of the frames.
    pub fn in_range_and_image_in(&mut self, s: &serde_json::Value, phase: &str) {
        let mode = s[phase]["share_in_command_mode_after"].as_f64().unwrap_or(0.0);
        self.check(
            mode >= 0.95,
            format!(
                "{phase}: in the command mode {:.0} % of the time after the turn-in (95 % needed): the bridge was not flying",
                100.0 * mode
            ),
        );
        let outside = num(s, &[phase, "share_outside_after"]);
        let max = &s[phase]["max_range_after_m"];
        self.check(
            outside <= 0.02,
            format!(
                "{phase}: outside R_M {:.1} % of the time after the turn-in (goal 2 %, max {max} m)",
                100.0 * outside
            ),
        );
        let image = num(s, &[phase, "share_in_image_after"]);
        self.check(
            image >= 0.99,
            format!(
                "{phase}: target in the image in {:.1} % of the frames (goal 99 %)",
                100.0 * image
            ),
        );
    }

    /// [`Checks::gimbal_follows_in`] the `track` phase.
    pub fn gimbal_follows(&mut self, s: &serde_json::Value) {
        self.gimbal_follows_in(s, "track");
    }

    /// After the handshake (GIMBAL_MANAGER_STATUS names the bridge) the
    /// camera's true pan rate follows the station's: correlation 0.8 or
    /// more over at least 100 samples of tracking phase `phase` with the
    /// camera within 60 degrees of the body's horizontal plane. Nearer the
    /// body's down axis the pan is singular: its rate grows without bound
    /// as the ray nears the axis while the direction hardly moves (on
    /// ArduPlane a roll-out from a 54 degree bank swung the true pan 190
    /// degrees in half a second, 2-18 rad/s against a 1.5 rad/s limit,
    /// and 5 such samples of 739 set the correlation over all of them).
    /// The figure over all samples is printed beside it
    /// (`tests/py/sitl_metrics.py`, `gimbal_follow`).
    pub fn gimbal_follows_in(&mut self, s: &serde_json::Value, phase: &str) {
        let t = &s[phase];
        self.check(
            !t["handshake_s"].is_null(),
            "the gimbal manager never named the bridge its primary controller",
        );
        let corr = t["pan_rate_corr_off_nadir"].as_f64().unwrap_or(f64::NAN);
        let samples = t["rate_samples_off_nadir"].as_f64().unwrap_or(0.0);
        let all = t["pan_rate_corr"].as_f64().unwrap_or(f64::NAN);
        let n = t["rate_samples"].as_f64().unwrap_or(0.0);
        self.check(
            samples >= 100.0 && corr >= 0.8,
            format!(
                "the camera's pan rate against the station's, off the body's down axis: correlation {corr:.2} over {samples} samples (0.8 needed; {all:.2} over all {n})"
            ),
        );
    }

    /// The loss-of-command loiter: the first `command` (192 DO_REPOSITION,
    /// 34 DO_ORBIT) centred within 25 m of the target, the circle flown
    /// after 15 s centred within 25 m of it at `r_d` within 20 %, and the
    /// camera's pan still (within 5 degrees: the rates zeroed).
    pub fn loiter_on_target(&mut self, s: &serde_json::Value, command: u64, r_d: f64) {
        let l = &s["loiter"];
        let reqs = l["requests"].as_array().cloned().unwrap_or_default();
        let centred: Vec<f64> = reqs
            .iter()
            .filter(|r| r["command"] == command)
            .filter_map(|r| r["centre_error_m"].as_f64())
            .collect();
        self.check(
            centred.first().is_some_and(|e| *e <= 25.0),
            format!("command {command} centred {centred:?} m from the target (25 allowed); requests {reqs:?}"),
        );
        let centre = l["flown_centre_error_m"].as_f64().unwrap_or(f64::INFINITY);
        let radius = l["flown_radius_m"].as_f64().unwrap_or(f64::INFINITY);
        self.check(
            centre <= 25.0,
            format!("circle flown {centre:.1} m off the target (25 allowed)"),
        );
        self.check(
            (radius - r_d).abs() <= 0.2 * r_d,
            format!("circle flown at {radius:.0} m for R_d {r_d} (20 % allowed)"),
        );
        let drift = l["pan_drift_deg"].as_f64().unwrap_or(f64::INFINITY);
        self.check(
            drift <= 5.0,
            format!("the camera kept slewing after the station died: pan moved {drift:.0} deg (5 allowed)"),
        );
    }
}

/// `v[path...]` as f64, panicking with the summary when absent.
#[track_caller]
pub fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64().unwrap_or_else(|| panic!("no number at {path:?} in {v}"))
}
