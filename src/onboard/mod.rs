//! The onboard bridge, `keepsight onboard --config FILE`: on the
//! UAV's companion computer it connects a real autopilot (MAVLink 2: PX4 or
//! ArduPilot Plane) and a target detector to the station, speaking
//! `docs/PROTOCOL.md` on Zenoh exactly as the simulated vehicle does:
//!
//! - it reads the autopilot and the gimbal and publishes `state` (one per
//!   ATTITUDE, stamped with the autopilot's boot time);
//! - it takes the detector's boxes and publishes `pixels`, the capture time
//!   mapped onto the autopilot's clock ([`clock`]);
//! - it turns each `cmd` into a coordinated-turn roll setpoint (ArduPlane)
//!   or a path setpoint (PX4) and gimbal rate setpoints ([`setpoints`]),
//!   streamed at `setpoint_rate_hz` only while the shared vehicle core
//!   allows (`vehicle::side`: the gate, the failsafe timer, the loiter
//!   decision), the gimbal's only while the gimbal manager names the bridge
//!   its primary controller ([`gimbal`]); altitude and airspeed stay with
//!   the autopilot's own controller (ArduPlane: GUIDED_CHANGE_*; PX4: TECS
//!   under the path);
//! - on PX4 it enters OFFBOARD by PX4's rules, the setpoint streaming
//!   first, and takes it back after its own loiter ([`offboard`]);
//! - when commands stop it asks the autopilot to circle the last target
//!   estimate at `R_d` ([`loiter`]);
//! - every request the autopilot refuses is answered (asked again slower,
//!   another way, or given up, by its handler) and reported in every
//!   `state`: the count and the last refusal ([`refusals`]);
//! - pixels come from the JSON-lines detector, a tracking camera's
//!   CAMERA_TRACKING_IMAGE_STATUS, or both; TIMESYNC sets the clock offset
//!   where the autopilot answers it; the ground velocity and the
//!   autopilot's wind go into `state`.
//!
//! The bridge is the `onboard` feature (`cargo build --release --features
//! onboard`): the station's build leaves the MAVLink crate out, and
//! `keepsight onboard` there says how to get it (`onboard/absent.rs`).
//!
//! `docs/ONBOARD.md` is the wiring guide. This module owns the bridge's
//! I/O loop ([`run`]: MAVLink, the detector's socket, Zenoh) around
//! [`bridge::Bridge`], its handlers; it reuses the wire types, the vehicle
//! core and the session code and touches neither the station nor the
//! controller.

mod args;
pub mod autopilot;
pub mod bridge;
pub mod clock;
pub mod config;
pub mod detector;
pub mod frames;
pub mod gimbal;
pub mod link;
pub mod loiter;
pub mod mount;
pub mod offboard;
pub mod readings;
pub mod refusals;
pub mod setpoints;
pub mod streams;
pub mod telemetry;
pub mod turn;

pub use args::OnboardArgs;

use crate::shell::Report;
use crate::shutdown::Shutdown;
use crate::vehicle::simulated::VehicleLink;
use crate::wire::keys::Keys;
use bridge::{Bridge, Publish};
use config::OnboardConfig;
use link::{Link, Received};
use serde::{Deserialize, Serialize};
use setpoints::Clips;
use std::time::{Duration, Instant};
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
    /// Of those, by why ([`FrameRefusals`]).
    #[serde(default)]
    pub refused_frames: FrameRefusals,
    /// Valid station commands applied.
    pub commands: u64,
    /// Commands refused by the decoder.
    pub rejected_cmds: u64,
    /// Valid commands refused by the command gate (`vehicle::gate`): not an
    /// answer to a recent frame, repeated, from a station not followed, or
    /// beyond the rates the bridge announces (`[limits]`).
    #[serde(default)]
    pub refused_cmds: u64,
    /// SET_ATTITUDE_TARGET messages sent.
    pub attitude_setpoints: u64,
    /// SET_POSITION_TARGET_GLOBAL_INT messages sent (PX4: the path while in
    /// OFFBOARD, and the stream that keeps OFFBOARD available before it).
    #[serde(default)]
    pub position_setpoints: u64,
    /// PX4's OFFBOARD requests and their answers (`onboard::offboard`).
    #[serde(default)]
    pub offboard: offboard::OffboardCounts,
    /// GIMBAL_MANAGER_SET_PITCHYAW messages sent.
    pub gimbal_setpoints: u64,
    /// Zero-rate gimbal setpoints sent when streaming stopped.
    #[serde(default)]
    pub gimbal_zeroed: u64,
    /// Loiter requests (one per timeout episode).
    pub loiter_requests: u64,
    /// Of those, loiters centred on the target estimate (DO_ORBIT or
    /// DO_REPOSITION).
    #[serde(default)]
    pub loiter_centred: u64,
    /// Centred loiters the autopilot refused (PX4: a DO_SET_MODE loiter
    /// followed; ArduPlane: none, GUIDED loiters by itself).
    #[serde(default)]
    pub loiter_refused: u64,
    /// MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE requests sent.
    #[serde(default)]
    pub gimbal_requests: u64,
    /// Times another controller took the gimbal (the bridge yielded).
    #[serde(default)]
    pub gimbal_yields: u64,
    /// MAV_CMD_REQUEST_MESSAGE requests for GIMBAL_MANAGER_INFORMATION
    /// sent (a servo mount's joint limits, `gimbal::LimitsRequests`).
    #[serde(default)]
    pub gimbal_limits_requests: u64,
    /// The mount's joint limits as GIMBAL_MANAGER_INFORMATION gave them,
    /// rad, if it did.
    #[serde(default)]
    pub gimbal_limits: Option<mount::JointLimits>,
    /// MAV_CMD_GUIDED_CHANGE_ALTITUDE and _SPEED commands sent.
    #[serde(default)]
    pub guided_changes: u64,
    /// GUIDED_CHANGE_* refused (the autopilot's TECS keeps its own
    /// targets; the bridge never falls back to forcing pitch and throttle).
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
    /// Jumps of the autopilot's clock against the bridge's (a simulator
    /// paused, a leap; `onboard::clock`).
    #[serde(default)]
    pub clock_jumps: u64,
    /// The autopilot's clock rate at the end, autopilot seconds per bridge
    /// second (1 for a real autopilot; a lockstep simulator's real-time
    /// factor).
    #[serde(default)]
    pub clock_rate: f64,
    /// MAVLink messages dropped because they came from another system or
    /// component than the autopilot locked onto (and its gimbal and camera).
    #[serde(default)]
    pub foreign_messages: u64,
    /// The measured turn efficiency (`onboard::turn`): yaw rate flown per
    /// coordinated yaw rate of the roll, 1 until measured.
    #[serde(default)]
    pub turn_efficiency: f64,
    /// MAV_CMD_SET_MESSAGE_INTERVAL requests sent (one at a time, answered).
    #[serde(default)]
    pub interval_requests: u64,
    /// Of them refused (each asked again slower, or given up).
    #[serde(default)]
    pub interval_refused: u64,
    /// Every request the autopilot refused (the intervals, OFFBOARD and
    /// guidance refusals above, the loiters, and any other refused command
    /// of the bridge's): the count every `state` reports
    /// (`state.autopilot_refused`, `onboard::refusals`).
    #[serde(default)]
    pub autopilot_refused: u64,
    /// The rate each message id was granted, Hz.
    #[serde(default)]
    pub granted_hz: std::collections::BTreeMap<String, f64>,
    /// The vehicle core's decisions in order, repeats folded
    /// (`vehicle::Event::label`: `applied`, `refused:KIND`, `failsafe`,
    /// `loiter`, `resumed`).
    #[serde(default)]
    pub decisions: Vec<String>,
}

/// Frames the bridge did not publish, by why: detector lines and
/// CAMERA_TRACKING_IMAGE_STATUS alike.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameRefusals {
    /// Not a detector line (bad JSON, fields out of range), or no `t` with
    /// `clock = "unix"`.
    pub malformed: u64,
    /// Before the autopilot's clock was known.
    pub no_clock: u64,
    /// Captured after it arrived (more than 50 ms ahead of the bridge's clock).
    pub future: u64,
    /// Captured more than 5 s before it arrived.
    pub too_old: u64,
    /// Not newer, on the autopilot's clock, than the frame published last.
    pub out_of_order: u64,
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
    tracing::info!(%id, mavlink = %config.mavlink, detector = %config.detector.bind, "onboard bridge running");

    let end = duration.map(|d| Instant::now() + d);
    let mut bridge = Bridge::new(config, wanted_mode, link);
    let mut buf = vec![0u8; 65_536];
    let mut out = Vec::new();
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
                let Some(Received { telemetry: t, at, from }) = item else { break };
                bridge.on_telemetry(t, from, at, &mut out);
            }
            got = detector_sock.recv_from(&mut buf) => {
                let Ok((n, _from)) = got else { continue };
                bridge.on_detector(buf.get(..n).unwrap_or_default(), &mut out);
            }
            got = to_station.cmds.recv() => {
                let Some((bytes, at)) = got else { break };
                bridge.on_cmd(&bytes, at);
            }
            () = tokio::time::sleep_until(bridge.wake_at().into()) => bridge.on_wake(Instant::now()),
        }
        for p in out.drain(..) {
            let (publisher, bytes, what) = match p {
                Publish::Pixels(b) => (&to_station.pixels, b, "pixels"),
                Publish::State(b) => (&to_station.state, b, "state"),
            };
            if let Err(e) = publisher.put(bytes).await {
                tracing::debug!(%id, "cannot publish {what}: {e}");
            }
        }
    }
    let r = bridge.finish();
    to_station.undeclare().await;
    let _ = session.close().await;
    Ok(r)
}
