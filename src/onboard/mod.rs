//! The onboard bridge, `keepsight onboard --config FILE`: on the
//! UAV's companion computer it connects a real autopilot (MAVLink 2: PX4 or
//! ArduPilot Plane) and a target detector to the station, speaking
//! `docs/PROTOCOL.md` on Zenoh exactly as the simulated vehicle does:
//!
//! - it reads the autopilot and the gimbal and publishes `state` (one per
//!   ATTITUDE, stamped with the autopilot's boot time);
//! - it takes the detector's boxes and publishes `pixels`, the capture time
//!   mapped onto the autopilot's clock ([`clock`]);
//! - it turns each `cmd` into a coordinated-turn roll setpoint and gimbal
//!   rate setpoints ([`setpoints`]), streamed at `setpoint_rate_hz` only
//!   while [`safety`] allows, the gimbal's only while the gimbal manager
//!   names the bridge its primary controller ([`gimbal`]); altitude and
//!   airspeed stay with the autopilot's own controller where it offers one
//!   (ArduPlane: GUIDED_CHANGE_*);
//! - when commands stop it asks the autopilot to circle the last target
//!   estimate at `R_d` ([`loiter`]);
//! - pixels come from the JSON-lines detector, a tracking camera's
//!   CAMERA_TRACKING_IMAGE_STATUS, or both; TIMESYNC sets the clock offset
//!   where the autopilot answers it; the ground velocity and the
//!   autopilot's wind go into `state`.
//!
//! `docs/ONBOARD.md` is the wiring guide. This module owns the bridge's
//! loop; it reuses the bus's keys, wire types and session code and touches
//! neither the station nor the controller.

pub mod autopilot;
pub mod clock;
pub mod config;
pub mod detector;
pub mod frames;
pub mod gimbal;
pub mod link;
pub mod loiter;
pub mod safety;
pub mod setpoints;

use crate::shell::Report;
use crate::shutdown::Shutdown;
use crate::vehicle::gate::{CommandGate, GateConfig};
use crate::vehicle::simulated::VehicleLink;
use crate::wire::keys::Keys;
use crate::wire::{self, Pixels, State};
use autopilot::AutopilotKind;
use config::{DetectorClock, Longitudinal, OnboardConfig, PixelSource};
use link::{AttitudeUse, Link, Received, Target, Telemetry};
use serde::{Deserialize, Serialize};
use setpoints::{AttitudeSetpoint, Clips, GimbalRates, Shaper};
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::watch;

/// A problem starting the bridge (once running, link trouble never ends it).
#[derive(Debug, thiserror::Error)]
pub enum OnboardError {
    /// The config is invalid; the message names the field.
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    /// The MAVLink link cannot be opened.
    #[error(transparent)]
    Link(#[from] link::LinkError),
    /// The Zenoh session cannot be opened.
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    /// A Zenoh declaration failed.
    #[error(transparent)]
    Declare(#[from] crate::vehicle::simulated::VehicleError),
    /// The detector's UDP address cannot be bound.
    #[error("cannot bind the detector input `{address}`: {message}")]
    Detector {
        /// The address.
        address: String,
        /// The OS message.
        message: String,
    },
}

/// What the bridge did, printed as JSON by `keepsight onboard --json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OnboardReport {
    /// Vehicle id.
    pub id: String,
    /// `state` messages published.
    pub states: u64,
    /// `pixels` messages published.
    pub frames: u64,
    /// Frames with a detection.
    pub detections: u64,
    /// Detector lines refused (malformed, out of range, not in time order,
    /// or before the autopilot's clock was known).
    pub bad_detector_lines: u64,
    /// Valid station commands applied.
    pub commands: u64,
    /// Commands refused by the decoder.
    pub rejected_cmds: u64,
    /// Valid commands refused by the command gate (`vehicle::gate`): not an
    /// answer to a recent frame, repeated, or from a station not followed.
    #[serde(default)]
    pub refused_cmds: u64,
    /// SET_ATTITUDE_TARGET messages sent.
    pub attitude_setpoints: u64,
    /// GIMBAL_MANAGER_SET_PITCHYAW messages sent.
    pub gimbal_setpoints: u64,
    /// Loiter requests (one per timeout episode).
    pub loiter_requests: u64,
    /// Of those, loiters centred on the target estimate (DO_ORBIT or
    /// DO_REPOSITION).
    #[serde(default)]
    pub loiter_centred: u64,
    /// Centred loiters the autopilot refused (a DO_SET_MODE loiter followed).
    #[serde(default)]
    pub loiter_refused: u64,
    /// MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE requests sent.
    #[serde(default)]
    pub gimbal_requests: u64,
    /// Times another controller took the gimbal (the bridge yielded).
    #[serde(default)]
    pub gimbal_yields: u64,
    /// MAV_CMD_GUIDED_CHANGE_ALTITUDE and _SPEED commands sent.
    #[serde(default)]
    pub guided_changes: u64,
    /// GUIDED_CHANGE_* refused: the bridge's own altitude hold took over.
    #[serde(default)]
    pub guided_refused: u64,
    /// `pixels` published from CAMERA_TRACKING_IMAGE_STATUS.
    #[serde(default)]
    pub camera_frames: u64,
    /// TIMESYNC answers used for the clock offset.
    #[serde(default)]
    pub timesync_answers: u64,
    /// Values clipped to the config's limits.
    pub clips: Clips,
    /// Restarts of the autopilot's clock seen.
    pub clock_resets: u64,
}

/// `keepsight onboard` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct OnboardArgs {
    /// The bridge's config (as `config/onboard.toml`).
    #[arg(long)]
    pub config: PathBuf,
    /// Stop after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print the report as one JSON object at the end.
    #[arg(long)]
    pub json: bool,
}

/// `keepsight onboard`: run the bridge until `shutdown` (SIGINT/SIGTERM)
/// or `--duration`.
///
/// # Errors
/// A bad config, or a link, detector port or session that cannot be opened.
pub async fn command(args: OnboardArgs, shutdown: Shutdown) -> anyhow::Result<Report> {
    let config = OnboardConfig::from_file(&args.config)?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0 && d <= 1e7) {
            anyhow::bail!("--duration must be in (0, 1e7] s, got {d}");
        }
    }
    let duration = args.duration.map(Duration::from_secs_f64);
    let report = run(config, shutdown.receiver(), duration).await?;
    if args.json {
        Report::json(&report)
    } else {
        Ok(Report::none().and_note(format_args!(
            "{}: {} states, {} frames ({} detections), {} commands, {} attitude and {} gimbal setpoints, {} loiter requests, {} clips",
            report.id,
            report.states,
            report.frames,
            report.detections,
            report.commands,
            report.attitude_setpoints,
            report.gimbal_setpoints,
            report.loiter_requests,
            report.clips.total()
        )))
    }
}

/// The latest readings of the autopilot and gimbal, MAVLink conventions.
#[derive(Debug, Default)]
struct Vehicle {
    target: Option<Target>,
    armed: bool,
    custom_mode: Option<u32>,
    last_heartbeat: Option<Instant>,
    last_attitude: Option<Instant>,
    attitude: Option<(f64, f64, f64, f64)>, // t, roll, pitch, yaw (NED)
    airspeed: Option<f64>,
    relative_alt: Option<f64>,
    alt_msl: Option<f64>,
    latlon: Option<(f64, f64)>,
    ground_velocity: Option<(f64, f64)>, // north, east
    wind: Option<(f64, f64)>,            // north, east
    local: Option<(f64, f64, f64)>,
    global_origin: Option<(f64, f64)>,
    global_xy: Option<(f64, f64)>,
    gimbal: Option<(f64, f64, bool)>, // pitch, yaw, yaw in earth frame
}

/// Heartbeats older than this mean the autopilot is gone: no setpoints.
const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(3);

impl Vehicle {
    fn apply(&mut self, t: Telemetry, at: Instant) {
        match t {
            Telemetry::Heartbeat {
                system,
                component,
                armed,
                custom_mode,
            } => {
                self.target = Some(Target { system, component });
                self.armed = armed;
                self.custom_mode = Some(custom_mode);
                self.last_heartbeat = Some(at);
            }
            Telemetry::Attitude {
                time_boot_s,
                roll,
                pitch,
                yaw,
            } => {
                self.attitude = Some((time_boot_s, roll, pitch, yaw));
                self.last_attitude = Some(at);
            }
            Telemetry::Airspeed(v) => self.airspeed = Some(v),
            Telemetry::GlobalPosition {
                lat_deg,
                lon_deg,
                alt_msl_m,
                relative_alt_m,
                v_north,
                v_east,
            } => {
                self.relative_alt = Some(relative_alt_m);
                self.alt_msl = Some(alt_msl_m);
                self.latlon = Some((lat_deg, lon_deg));
                self.ground_velocity = Some((v_north, v_east));
                let (lat0, lon0) = *self.global_origin.get_or_insert((lat_deg, lon_deg));
                self.global_xy = Some(frames::enu_offset(lat0, lon0, lat_deg, lon_deg));
            }
            Telemetry::Wind { north, east } => self.wind = Some((north, east)),
            Telemetry::LocalPosition { north, east, down } => self.local = Some((north, east, down)),
            Telemetry::Gimbal {
                pitch,
                yaw,
                yaw_in_earth_frame,
            } => self.gimbal = Some((pitch, yaw, yaw_in_earth_frame)),
            Telemetry::GimbalManager { .. }
            | Telemetry::Ack { .. }
            | Telemetry::Timesync { .. }
            | Telemetry::TimesyncRequest { .. }
            | Telemetry::CameraTracking { .. } => {}
        }
    }

    /// Altitude above the target's ground, m.
    fn altitude(&self, ground_above_home: f64) -> Option<f64> {
        self.relative_alt
            .or_else(|| self.local.map(|(_, _, d)| -d))
            .map(|h| h - ground_above_home)
    }

    /// The `state` message, if every field is known and valid; the ground
    /// velocity and the wind (NED) become ENU, and a wind or velocity beyond
    /// the contract is left out rather than the whole state.
    fn state(&self, ground_above_home: f64, failsafe: bool, gimbal_control: Option<&str>) -> Option<State> {
        let (t, roll, pitch, yaw_ned) = self.attitude?;
        let (gpitch, gyaw, earth) = self.gimbal?;
        let gyaw_body = if earth { gyaw - yaw_ned } else { gyaw };
        let (pan, tilt) = frames::pan_tilt_from_gimbal(gyaw_body, gpitch);
        let xy = self
            .local
            .map(|(n, e, d)| {
                let enu = frames::enu_from_ned([n, e, d]);
                (enu[0], enu[1])
            })
            .or(self.global_xy);
        let enu = |v: Option<(f64, f64)>, max: f64| {
            v.map(|(n, e)| frames::enu_from_ned([n, e, 0.0]))
                .filter(|v| v[0].abs() <= max && v[1].abs() <= max)
        };
        let ground = enu(self.ground_velocity, 150.0);
        let wind = enu(self.wind, 60.0);
        let s = State {
            schema: wire::SCHEMA,
            t,
            roll,
            pitch,
            yaw: frames::enu_yaw_from_ned(yaw_ned),
            pan,
            tilt,
            airspeed: self.airspeed?,
            altitude: self.altitude(ground_above_home)?,
            x: xy.map(|p| p.0),
            y: xy.map(|p| p.1),
            target_x: None,
            target_y: None,
            failsafe: Some(failsafe),
            ground_vx: ground.map(|v| v[0]),
            ground_vy: ground.map(|v| v[1]),
            wind_x: wind.map(|v| v[0]),
            wind_y: wind.map(|v| v[1]),
            gimbal_control: gimbal_control.map(str::to_owned),
            ..State::default()
        };
        s.validate().ok().map(|()| s)
    }
}

/// Turns picks into `pixels` messages, numbered and in time order, whichever
/// source they come from.
#[derive(Debug, Default)]
struct Frames {
    seq: u64,
    last_t: Option<f64>,
}

impl Frames {
    /// The frame captured at `t` (autopilot clock) with the pick `pick`, or
    /// `None` when it is not newer than the last one or breaks the contract.
    fn frame(&mut self, t: f64, pick: Option<(f64, f64)>, camera: &config::Camera) -> Option<Pixels> {
        if self.last_t.is_some_and(|l| t <= l) {
            return None;
        }
        let msg = Pixels {
            schema: wire::SCHEMA,
            t,
            seq: self.seq + 1,
            detected: pick.is_some(),
            u: pick.map(|p| p.0),
            v: pick.map(|p| p.1),
            f: camera.focal_px,
            width: camera.width,
            height: camera.height,
        };
        msg.validate().ok()?;
        self.seq += 1;
        self.last_t = Some(t);
        Some(msg)
    }
}

/// A capture at `capture_local` (bridge clock, s) on the autopilot's clock,
/// if the offset is known and the capture is neither from the future nor
/// older than 5 s (`now_local`).
fn capture_time(clock: &clock::AutopilotClock, capture_local: f64, now_local: f64) -> Option<f64> {
    clock
        .to_autopilot(capture_local)
        .filter(|_| capture_local <= now_local + 0.05 && capture_local >= now_local - 5.0)
}

/// The target's ground point for the frame just published: the pick
/// geolocated from the latest attitude, gimbal, altitude and position.
fn fix_of(vehicle: &Vehicle, config: &OnboardConfig, pick: (f64, f64), at_s: f64) -> Option<loiter::TargetFix> {
    let s = vehicle.state(config.ground_above_home_m, false, None)?;
    loiter::geolocate_fix(
        pick,
        config.camera.focal_px,
        crate::geometry::Attitude {
            roll: s.roll,
            pitch: s.pitch,
            yaw: s.yaw,
        },
        crate::geometry::GimbalAngles {
            pan: s.pan,
            tilt: s.tilt,
        },
        s.altitude,
        vehicle.latlon?,
        at_s,
    )
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Run the bridge until `stop` turns true or `duration` passes.
///
/// # Errors
/// See [`OnboardError`]: only at start.
pub async fn run(
    config: OnboardConfig,
    mut stop: watch::Receiver<bool>,
    duration: Option<Duration>,
) -> Result<OnboardReport, OnboardError> {
    config.validate()?;
    let keys = Keys::new(&config.prefix).map_err(|e| config::ConfigError::Invalid {
        field: "prefix",
        reason: e.to_string(),
    })?;
    let id = config.id.clone();
    let wanted_mode =
        autopilot::custom_mode(config.autopilot, &config.command_mode).ok_or_else(|| config::ConfigError::Invalid {
            field: "command_mode",
            reason: "unknown mode".to_owned(),
        })?;
    let signing = match &config.signing {
        Some(s) => Some(link::SigningSettings {
            key: config.signing_key(s)?,
            link_id: s.link_id,
            allow_unsigned: s.allow_unsigned,
        }),
        None => None,
    };
    let detector_sock =
        tokio::net::UdpSocket::bind(&config.detector.bind)
            .await
            .map_err(|e| OnboardError::Detector {
                address: config.detector.bind.clone(),
                message: e.to_string(),
            })?;
    let (link, mut telemetry) = Link::open(&config.mavlink, config.system_id, config.component_id, signing)?;

    let session = config.zenoh.open().await?;
    let mut to_station = VehicleLink::declare(&session, &keys, &id).await?;
    let (pix_pub, state_pub) = (&to_station.pixels, &to_station.state);
    tracing::info!(%id, mavlink = %config.mavlink, detector = %config.detector.bind, "onboard bridge running");

    let start = Instant::now();
    let secs = |at: Instant| at.saturating_duration_since(start).as_secs_f64();
    let end = duration.map(|d| start + d);
    let mut r = OnboardReport {
        id: id.clone(),
        ..OnboardReport::default()
    };
    let mut vehicle = Vehicle::default();
    let mut clock = clock::AutopilotClock::default();
    let mut tracker = detector::Tracker::new(
        config.camera.width,
        config.camera.height,
        config.detector.min_confidence,
    );
    let mut shaper = Shaper::new(config.limits.clone(), config.cruise_thrust, config.altitude_gain);
    let mut guard = safety::Safety::default();
    let mut roll_sp = 0.0;
    let mut gimbal_sp = GimbalRates::default();
    let mut altitude_hold: Option<f64> = None;
    let mut airspeed_hold: Option<f64> = None;
    let mut last_guided: Option<Instant> = None;
    let mut native_longitudinal = config.longitudinal() == Longitudinal::Autopilot;
    let gimbal_kind = config.gimbal_setpoint();
    let mut arbiter = gimbal::Arbiter::new(
        config.gimbal.handshake,
        config.gimbal.reclaim,
        (config.system_id, config.component_id),
    );
    let mut target_fix: Option<loiter::TargetFix> = None;
    let detector_on = config.tracking.source != PixelSource::Camera;
    let camera_on = config.tracking.source != PixelSource::Detector;
    let wind_id = match config.autopilot {
        AutopilotKind::Px4 => 231,       // WIND_COV
        AutopilotKind::Ardupilot => 168, // WIND
    };
    let mut last_timesync: Option<Instant> = None;
    let timesync_period = Duration::from_secs_f64(1.0 / config.timesync.rate_hz);
    // Who may command this vehicle (`vehicle::gate`), on the bridge's clock.
    let mut gate = CommandGate::new(GateConfig::default());
    let mut last_state_t: Option<f64> = None;
    let mut frames_out = Frames::default();
    let mut streams_requested: Option<Instant> = None;
    let mut last_heartbeat_sent: Option<Instant> = None;
    let mut logged = (false, false);
    let mut buf = vec![0u8; 65_536];
    let period = Duration::from_secs_f64(1.0 / config.setpoint_rate_hz);
    let mut next_tick = Instant::now();
    // The instant the last command expires: the loop wakes then, so streaming
    // stops and the loiter request leaves at once, not at the next tick.
    let mut expiry: Option<Instant> = None;

    loop {
        let deadline = async {
            match end {
                Some(e) => tokio::time::sleep_until(e.into()).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            _ = stop.changed() => break,
            () = deadline => break,
            item = telemetry.recv() => {
                let Some(Received { telemetry: t, at }) = item else { break };
                vehicle.apply(t, at);
                match t {
                    Telemetry::GimbalManager { primary_system, primary_component } => {
                        if let Some(c) = arbiter.on_status((primary_system, primary_component)) {
                            tracing::info!(%id, "gimbal control: {} ({primary_system}/{primary_component})", c.label());
                        }
                        r.gimbal_yields = arbiter.yields();
                    }
                    Telemetry::Timesync { autopilot_s, request_s } => {
                        clock.observe_timesync(request_s, autopilot_s, secs(at));
                        r.timesync_answers += 1;
                    }
                    Telemetry::TimesyncRequest { ts1 } => link.timesync_answer((secs(at) * 1e9) as i64, ts1),
                    Telemetry::Ack { command, accepted: false, result } => {
                        if let Some(target) = vehicle.target {
                            match command {
                                34 | 192 => {
                                    // DO_ORBIT or DO_REPOSITION refused: loiter where it is.
                                    link.set_mode(target, autopilot::loiter_request(config.autopilot));
                                    r.loiter_refused += 1;
                                    tracing::warn!(%id, "centred loiter refused (MAV_RESULT {result}): mode loiter requested");
                                }
                                43000 | 43001 if native_longitudinal => {
                                    native_longitudinal = false;
                                    r.guided_refused += 1;
                                    tracing::warn!(%id, "GUIDED_CHANGE_* refused (MAV_RESULT {result}): the bridge holds altitude itself");
                                }
                                _ => {}
                            }
                        }
                    }
                    Telemetry::CameraTracking { component, active, point } if camera_on && component == config.tracking.camera_component => {
                        let now_local = secs(Instant::now());
                        let capture = secs(at) - config.tracking.latency_ms / 1000.0;
                        let Some(t) = capture_time(&clock, capture, now_local) else { continue };
                        let pick = point
                            .filter(|_| active)
                            .and_then(|(x, y)| detector::pixel_from_normalised(x, y, config.camera.width, config.camera.height));
                        if let Some(msg) = frames_out.frame(t, pick, &config.camera) {
                            gate.sent(msg.seq, t, now_local);
                            r.frames += 1;
                            r.camera_frames += 1;
                            r.detections += u64::from(msg.detected);
                            if let Some(p) = pick {
                                target_fix = fix_of(&vehicle, &config, p, now_local).or(target_fix);
                            }
                            if let Err(e) = pix_pub.put(wire::encode(&msg)).await {
                                tracing::debug!(%id, "cannot publish pixels: {e}");
                            }
                        }
                    }
                    _ => {}
                }
                if let Telemetry::Attitude { time_boot_s, .. } = t {
                    let resets = clock.resets();
                    clock.observe(time_boot_s, secs(at));
                    if clock.resets() != resets {
                        last_state_t = None;
                        frames_out.last_t = None;
                    }
                    r.clock_resets = clock.resets();
                    let failsafe = guard.failsafe(secs(Instant::now()));
                    if let Some(mut s) = vehicle.state(config.ground_above_home_m, failsafe, Some(arbiter.control().label())) {
                        gate.report(&mut s);
                        if last_state_t.is_none_or(|l| s.t > l) {
                            last_state_t = Some(s.t);
                            r.states += 1;
                            if let Err(e) = state_pub.put(wire::encode(&s)).await {
                                tracing::debug!(%id, "cannot publish state: {e}");
                            }
                        }
                    }
                }
            }
            got = detector_sock.recv_from(&mut buf) => {
                let Ok((n, _from)) = got else { continue };
                if !detector_on {
                    continue;
                }
                let now_local = secs(Instant::now());
                let now_unix = unix_now();
                for line in buf.get(..n).unwrap_or_default().split(|b| *b == b'\n') {
                    if line.iter().all(u8::is_ascii_whitespace) {
                        continue;
                    }
                    let det = match detector::parse_line(line) {
                        Ok(d) => d,
                        Err(e) => {
                            r.bad_detector_lines += 1;
                            if !logged.0 {
                                logged.0 = true;
                                tracing::warn!(%id, "refused a detector line: {e}");
                            }
                            continue;
                        }
                    };
                    let capture_local = match (config.detector.clock, det.t) {
                        (DetectorClock::Unix, Some(t)) => clock::local_from_unix(t, now_unix, now_local),
                        (DetectorClock::Arrival, _) => now_local - config.detector.latency_ms / 1000.0,
                        (DetectorClock::Unix, None) => {
                            r.bad_detector_lines += 1;
                            continue;
                        }
                    };
                    // A capture from the future or older than 5 s is refused.
                    let Some(t) = capture_time(&clock, capture_local, now_local) else {
                        r.bad_detector_lines += 1;
                        continue;
                    };
                    if frames_out.last_t.is_some_and(|l| t <= l) {
                        r.bad_detector_lines += 1;
                        continue;
                    }
                    let pick = tracker.pick(&det.boxes);
                    let Some(msg) = frames_out.frame(t, pick, &config.camera) else {
                        r.bad_detector_lines += 1;
                        continue;
                    };
                    gate.sent(msg.seq, t, secs(Instant::now()));
                    r.frames += 1;
                    r.detections += u64::from(msg.detected);
                    if let Some(p) = pick {
                        target_fix = fix_of(&vehicle, &config, p, now_local).or(target_fix);
                    }
                    if let Err(e) = pix_pub.put(wire::encode(&msg)).await {
                        tracing::debug!(%id, "cannot publish pixels: {e}");
                    }
                }
            }
            got = to_station.cmds.recv() => {
                let Some((bytes, at)) = got else { break };
                let cmd = match wire::decode_cmd(&bytes) {
                    Ok(c) => c,
                    Err(e) => {
                        r.rejected_cmds += 1;
                        if !logged.1 {
                            logged.1 = true;
                            tracing::warn!(%id, "refused a command: {e}");
                        }
                        continue;
                    }
                };
                let accepted = match gate.check(&cmd, secs(at)) {
                    Ok(a) => a,
                    Err(why) => {
                        r.refused_cmds += 1;
                        tracing::debug!(%id, seq = cmd.seq, "refused a command: {why}");
                        continue;
                    }
                };
                let airspeed = vehicle.airspeed.unwrap_or(0.0);
                roll_sp = shaper.roll(cmd.yaw_rate, airspeed);
                gimbal_sp = shaper.gimbal(cmd.pan_rate, cmd.tilt_rate);
                if guard.failsafe(secs(at)) {
                    tracing::info!(%id, "fresh command: the timeout episode ends");
                }
                guard.on_command(secs(at), accepted.valid_ms);
                // 1 ms after the end of validity, so the guard sees it expired.
                expiry = Some(at + Duration::from_millis(u64::from(accepted.valid_ms) + 1));
                r.commands += 1;
            }
            () = tokio::time::sleep_until(expiry.filter(|e| *e < next_tick).unwrap_or(next_tick).into()) => {
                let now = Instant::now();
                let periodic = now >= next_tick;
                if periodic {
                    next_tick += period;
                    if next_tick < now {
                        next_tick = now + period; // late: skip, never burst
                    }
                }
                if expiry.is_some_and(|e| now >= e) {
                    expiry = None;
                }
                if last_heartbeat_sent.is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1)) {
                    last_heartbeat_sent = Some(now);
                    link.heartbeat();
                }
                if config.timesync.enabled && vehicle.target.is_some() && last_timesync.is_none_or(|t| now.duration_since(t) >= timesync_period) {
                    last_timesync = Some(now);
                    link.timesync_request((secs(now) * 1e9) as i64);
                }
                if let Some(target) = vehicle.target {
                    let stale = vehicle.last_attitude.is_none_or(|t| now.duration_since(t) > Duration::from_secs(2));
                    // Once on the first heartbeat, then every 5 s while ATTITUDE is missing.
                    let again = streams_requested.is_none_or(|t| stale && now.duration_since(t) > Duration::from_secs(5));
                    if again {
                        streams_requested = Some(now);
                        link.request_streams(target, config.attitude_rate_hz, config.position_rate_hz, wind_id);
                        if camera_on {
                            let camera = Target { system: target.system, component: config.tracking.camera_component };
                            link.request_tracking(camera, config.tracking.rate_hz);
                        }
                    }
                }
                let alive = vehicle.last_heartbeat.is_some_and(|t| now.duration_since(t) < HEARTBEAT_TIMEOUT);
                let armed = alive && vehicle.armed;
                let in_mode = alive
                    && vehicle
                        .custom_mode
                        .is_some_and(|m| autopilot::mode_matches(config.autopilot, m, wanted_mode));
                let (Some(target), Some(att)) = (vehicle.target, vehicle.attitude) else {
                    continue;
                };
                match guard.decide(secs(now), armed, in_mode) {
                    // Setpoints at the configured rate only.
                    safety::Decision::Stream if !periodic => {}
                    safety::Decision::Stream => {
                        let alt = vehicle.altitude(config.ground_above_home_m);
                        let hold = *altitude_hold.get_or_insert(alt.unwrap_or(0.0));
                        if native_longitudinal {
                            // Roll only; TECS holds the altitude and the airspeed
                            // given by GUIDED_CHANGE_* (repeated: idempotent).
                            let speed = *airspeed_hold.get_or_insert(
                                config.guidance.airspeed_m_s.or(vehicle.airspeed).unwrap_or(0.0),
                            );
                            let resend = Duration::from_secs_f64(config.guidance.resend_s);
                            if alt.is_some() && last_guided.is_none_or(|t| now.duration_since(t) >= resend) {
                                last_guided = Some(now);
                                link.guided_change_altitude(target, hold + config.ground_above_home_m);
                                r.guided_changes += 1;
                                if speed > 0.0 {
                                    link.guided_change_speed(target, speed);
                                    r.guided_changes += 1;
                                }
                            }
                            let sp: AttitudeSetpoint = shaper.attitude(roll_sp, 0.0);
                            link.attitude_setpoint(target, sp, att.3, AttitudeUse::RollOnly);
                        } else {
                            let sp: AttitudeSetpoint = shaper.attitude(roll_sp, alt.map_or(0.0, |a| hold - a));
                            link.attitude_setpoint(target, sp, att.3, AttitudeUse::Full);
                        }
                        r.attitude_setpoints += 1;
                        if arbiter.request_due(secs(now)) {
                            link.gimbal_configure(target, (config.system_id, config.component_id), config.gimbal.device_id);
                            r.gimbal_requests = arbiter.requests();
                        }
                        if arbiter.may_stream() {
                            link.gimbal_rates(target, gimbal_sp, gimbal_kind, config.gimbal.device_id);
                            r.gimbal_setpoints += 1;
                        }
                    }
                    safety::Decision::RequestLoiter => {
                        (altitude_hold, airspeed_hold, last_guided) = (None, None, None);
                        let request = loiter::request(
                            config.autopilot,
                            &config.loiter,
                            target_fix,
                            secs(now),
                            vehicle.alt_msl,
                            vehicle.relative_alt,
                        );
                        match request {
                            loiter::Request::Orbit(o) => link.orbit(target, o),
                            loiter::Request::Reposition(o) => link.reposition(target, o),
                            loiter::Request::Mode => link.set_mode(target, autopilot::loiter_request(config.autopilot)),
                        }
                        r.loiter_requests += 1;
                        r.loiter_centred += u64::from(request != loiter::Request::Mode);
                        tracing::warn!(%id, "no valid command: setpoints stop, loiter requested ({request:?})");
                    }
                    safety::Decision::Hold => (altitude_hold, airspeed_hold, last_guided) = (None, None, None),
                }
            }
        }
    }
    r.clips = shaper.clips();
    to_station.undeclare().await;
    let _ = session.close().await;
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn vehicle(gimbal_yaw: f64, earth: bool, airspeed: f64) -> Vehicle {
        let at = Instant::now();
        let mut v = Vehicle::default();
        for t in [
            Telemetry::Attitude {
                time_boot_s: 12.5,
                roll: 0.2,
                pitch: 0.05,
                yaw: 0.3,
            },
            Telemetry::Airspeed(airspeed),
            Telemetry::GlobalPosition {
                lat_deg: 47.0,
                lon_deg: 8.0,
                alt_msl_m: 460.0,
                relative_alt_m: 60.0,
                v_north: 3.0,
                v_east: 4.0,
            },
            Telemetry::Wind { north: -2.0, east: 0.0 },
            Telemetry::LocalPosition {
                north: 10.0,
                east: -20.0,
                down: -60.0,
            },
            Telemetry::Gimbal {
                pitch: -0.6,
                yaw: gimbal_yaw,
                yaw_in_earth_frame: earth,
            },
        ] {
            v.apply(t, at);
        }
        v
    }

    #[test]
    fn state_is_in_keepsights_frames_whatever_the_gimbal_yaw_frame() {
        // Gimbal 90 deg right of the nose, reported relative to the vehicle
        // or to north (heading 0.3 rad east of north): both are pan -pi/2.
        for v in [vehicle(FRAC_PI_2, false, 16.0), vehicle(0.3 + FRAC_PI_2, true, 16.0)] {
            let s = v.state(10.0, false, Some("held")).unwrap();
            assert!((s.pan + FRAC_PI_2).abs() < 1e-12, "{s:?}");
            assert!((s.tilt + 0.6).abs() < 1e-12);
            assert!((s.yaw - (FRAC_PI_2 - 0.3)).abs() < 1e-12);
            assert!((s.roll - 0.2).abs() < 1e-12 && (s.pitch - 0.05).abs() < 1e-12);
            assert!((s.altitude - 50.0).abs() < 1e-12, "60 m above home, ground 10 m up");
            assert_eq!((s.x, s.y), (Some(-20.0), Some(10.0)));
            assert_eq!(s.t, 12.5);
            // Ground velocity 3 m/s north, 4 m/s east; the air mass moving
            // 2 m/s south (a wind from the north): ENU (4, 3) and (0, -2).
            assert_eq!((s.ground_vx, s.ground_vy), (Some(4.0), Some(3.0)));
            assert_eq!((s.wind_x, s.wind_y), (Some(0.0), Some(-2.0)));
            assert_eq!(s.gimbal_control.as_deref(), Some("held"));
        }
        // On the ground (airspeed 0) the state would break the contract: none.
        assert!(vehicle(0.0, false, 0.0).state(0.0, false, None).is_none());
        // Without a gimbal reading, no state either.
        let mut v = vehicle(0.0, false, 16.0);
        v.gimbal = None;
        assert!(v.state(0.0, false, None).is_none());
        // A wind beyond the contract is left out, not the state.
        let mut v = vehicle(0.0, false, 16.0);
        v.wind = Some((90.0, 0.0));
        let s = v.state(0.0, false, None).unwrap();
        assert_eq!((s.wind_x, s.wind_y), (None, None));
    }
}
