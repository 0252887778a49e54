//! The bridge's loop state and its handlers, one per input: a telemetry
//! item from the autopilot, a detector datagram, a station `cmd`, and a
//! wake-up (the setpoint tick or the vehicle core's deadline). What is
//! decided about commands (the gate, the failsafe timer and the loiter
//! decision, the frame numbering) is the shared vehicle core's
//! (`vehicle::side`); this file turns its decisions into MAVLink and
//! returns what to publish on Zenoh, which [`super::run`] does; on PX4 it
//! carries out [`super::offboard`]'s sequencing (the stream before the
//! switch, the switch, the way back after its loiter). It owns no socket of
//! its own: the MAVLink link is passed in, Zenoh stays outside.

use super::autopilot::{self, AutopilotKind};
use super::clock::{self, AutopilotClock, Pace};
use super::config::{DetectorClock, Longitudinal, OnboardConfig, PixelSource};
use super::detector::{FrameRefusal, capture_time};
use super::link::{self, AttitudeUse, Link, Target, Telemetry};
use super::mount::MountReport;
use super::offboard::Offboard;
use super::readings::{HEARTBEAT_TIMEOUT, Readings, SourceLock};
use super::refusals::Refusals;
use super::setpoints::{GimbalRates, PathSetpoint, Shaper};
use super::streams::Streams;
use super::turn::TurnEfficiency;
use super::{OnboardReport, detector, gimbal, loiter};
use crate::vehicle::gate::{GateConfig, RateLimits};
use crate::vehicle::{CoreConfig, Decision, Outcome, VehicleCore};
use crate::wire::{self, Pixels};
use px4::Px4Side;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

mod gimbal_setpoints;
mod px4;
mod refusals;

/// Zero-rate gimbal setpoints sent when streaming stops (one at once, the
/// rest at the next setpoint ticks: a lost datagram must not leave the
/// camera slewing).
const ZERO_GIMBAL_REPEATS: u8 = 3;

/// A message for the station, encoded.
#[derive(Debug)]
pub enum Publish {
    /// A `pixels` message.
    Pixels(Vec<u8>),
    /// A `state` message.
    State(Vec<u8>),
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// How the bridge steers (`docs/ONBOARD.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Guide {
    /// PX4: SET_POSITION_TARGET_GLOBAL_INT, TECS holds height and speed.
    Path,
    /// ArduPlane: a roll-only attitude target, TECS via GUIDED_CHANGE_*.
    RollTecs,
    /// ArduPlane: the whole attitude target, the bridge's pitch and thrust.
    Attitude,
}

/// The longitudinal hold while commanding: who holds it and what.
#[derive(Debug, Default)]
struct Holds {
    altitude: Option<f64>,
    airspeed: Option<f64>,
    last_guided: Option<Instant>,
}

/// The periodic chores: when each was last done.
#[derive(Debug, Default)]
struct Chores {
    heartbeat: Option<Instant>,
    timesync: Option<Instant>,
    streams: Option<Instant>,
}

/// The bridge between one autopilot and the station (see the module docs).
pub struct Bridge {
    config: OnboardConfig,
    wanted_mode: u32,
    link: Link,
    start: Instant,
    /// What the bridge did so far.
    pub report: OnboardReport,
    readings: Readings,
    source: SourceLock,
    streams: Streams,
    /// The autopilot's refusals, for `state`.
    refusals: Refusals,
    clock: AutopilotClock,
    /// The control clock: bridge seconds at the autopilot's pace.
    pace: Pace,
    tracker: detector::Tracker,
    shaper: Shaper,
    turn: TurnEfficiency,
    core: VehicleCore,
    roll_sp: f64,
    /// PX4: the command's ENU yaw rate, clipped, rad/s.
    turn_sp: f64,
    /// The command's gimbal rates in the body frame, clipped, rad/s (sent
    /// in the mount's frame, `mount_gimbal_rates`).
    gimbal_sp: GimbalRates,
    /// Rates went out since the last stop (they must be zeroed at the next).
    gimbal_streaming: bool,
    zero_gimbal_left: u8,
    holds: Holds,
    /// The loiter decided at a lapse, asked after `loiter.grace_s` unless a
    /// command comes first.
    grace: loiter::Grace,
    /// When the last command was applied, control clock, s.
    last_applied: Option<f64>,
    guide: Guide,
    px4: Option<Px4Side>,
    mount: MountReport,
    arbiter: gimbal::Arbiter,
    limits_requests: gimbal::LimitsRequests,
    target_fix: Option<loiter::TargetFix>,
    wind_id: u16,
    last_state_t: Option<f64>,
    last_frame_t: Option<f64>,
    chores: Chores,
    logged: (bool, bool),
    period: Duration,
    next_tick: Instant,
}

impl Bridge {
    /// The bridge for `config` (validated) over `link`, commanding in the
    /// autopilot's mode `wanted_mode`.
    pub fn new(config: OnboardConfig, wanted_mode: u32, link: Link) -> Self {
        let start = Instant::now();
        let tracker = detector::Tracker::new(
            config.camera.width,
            config.camera.height,
            config.detector.min_confidence,
        );
        let shaper = Shaper::new(config.limits.clone(), config.cruise_thrust, config.altitude_gain);
        let arbiter = gimbal::Arbiter::new(
            config.gimbal.handshake,
            config.gimbal.reclaim,
            (config.system_id, config.component_id),
        );
        let wind_id = match config.autopilot {
            AutopilotKind::Px4 => 231,       // WIND_COV
            AutopilotKind::Ardupilot => 168, // WIND
        };
        Self {
            report: OnboardReport {
                id: config.id.clone(),
                ..OnboardReport::default()
            },
            guide: match (config.autopilot, config.longitudinal()) {
                (AutopilotKind::Px4, _) => Guide::Path,
                (_, Longitudinal::Autopilot) => Guide::RollTecs,
                _ => Guide::Attitude,
            },
            px4: (config.autopilot == AutopilotKind::Px4).then(|| Px4Side {
                offboard: Offboard::new(config.px4.switch),
                take_from: (config.px4.take_from.iter())
                    .filter_map(|n| autopilot::custom_mode(AutopilotKind::Px4, n))
                    .collect(),
                curvature: config.px4.curvature,
                loiter_point: None,
                hold_msl: None,
            }),
            mount: config.mount_report(),
            period: Duration::from_secs_f64(1.0 / config.setpoint_rate_hz),
            // Who may command this vehicle, and its failsafe, on the
            // control clock; no failsafe before a first command.
            core: VehicleCore::new(CoreConfig {
                // A command beyond the `[limits]` it announces is refused whole.
                gate: GateConfig {
                    limits: RateLimits {
                        yaw_rate: config.limits.yaw_rate_max,
                        pan_rate: config.limits.pan_rate_max,
                        tilt_rate: config.limits.tilt_rate_max,
                    },
                    ..GateConfig::default()
                },
                grace_until: None,
            }),
            config,
            wanted_mode,
            link,
            start,
            readings: Readings::default(),
            source: SourceLock::default(),
            streams: Streams::default(),
            refusals: Refusals::default(),
            clock: AutopilotClock::default(),
            pace: Pace::default(),
            tracker,
            shaper,
            turn: TurnEfficiency::default(),
            roll_sp: 0.0,
            turn_sp: 0.0,
            gimbal_sp: GimbalRates::default(),
            gimbal_streaming: false,
            zero_gimbal_left: 0,
            holds: Holds::default(),
            grace: loiter::Grace::default(),
            last_applied: None,
            arbiter,
            limits_requests: gimbal::LimitsRequests::default(),
            target_fix: None,
            wind_id,
            last_state_t: None,
            last_frame_t: None,
            chores: Chores::default(),
            logged: (false, false),
            next_tick: start,
        }
    }

    /// Seconds since the bridge started: the bridge's clock.
    fn secs(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.start).as_secs_f64()
    }

    /// The control clock at `at`, s: the bridge's clock at the autopilot's
    /// pace ([`Pace`]). Commands' validity, the loss-of-command grace and
    /// PX4's OFFBOARD timing run on it.
    fn control_secs(&self, at: Instant) -> f64 {
        self.pace.at(self.secs(at))
    }

    /// When the bridge must wake next: the setpoint tick, or the vehicle
    /// core's deadline (a command lapses: streaming stops and the loiter
    /// request leaves at once, not at the next tick) if sooner.
    pub fn wake_at(&self) -> Instant {
        let due = self
            .core
            .next_deadline()
            .map(|d| self.start + Duration::from_secs_f64(self.pace.local_of(d).clamp(0.0, 1e9) + 1e-6));
        due.filter(|d| *d < self.next_tick).unwrap_or(self.next_tick)
    }

    /// The report, with the counts kept elsewhere filled in.
    pub fn finish(mut self) -> OnboardReport {
        self.report.clips = self.shaper.clips();
        self.report.refused_cmds = self.core.gate().refused();
        self.report.decisions = self.core.trace_labels();
        self.report.autopilot_refused = self.refusals.count();
        if let Some(p) = &self.px4 {
            self.report.offboard = p.offboard.counts();
        }
        self.report
    }

    /// The telemetry item `t` from `from` (system, component), arrived at
    /// `at`; dropped (and counted) unless from the autopilot locked onto
    /// ([`SourceLock`]).
    pub fn on_telemetry(&mut self, t: Telemetry, from: (u8, u8), at: Instant, out: &mut Vec<Publish>) {
        if !self.source.admit(from, &t) {
            self.report.foreign_messages += 1;
            return;
        }
        self.readings.apply(t, at);
        if let Telemetry::Heartbeat {
            custom_mode, critical, ..
        } = t
        {
            self.on_px4_mode(custom_mode, critical);
        }
        match t {
            Telemetry::GimbalManager {
                primary_system,
                primary_component,
            } => {
                if let Some(c) = self.arbiter.on_status((primary_system, primary_component)) {
                    tracing::info!(id = %self.config.id, "gimbal control: {} ({primary_system}/{primary_component})", c.label());
                }
                self.report.gimbal_yields = self.arbiter.yields();
            }
            Telemetry::GimbalLimits { device, limits } => self.on_gimbal_limits(device, limits),
            Telemetry::Timesync { autopilot_s, request_s } => {
                self.clock.observe_timesync(request_s, autopilot_s, self.secs(at));
                self.report.timesync_answers += 1;
            }
            Telemetry::TimesyncRequest { ts1 } => {
                let to = Target {
                    system: from.0,
                    component: from.1,
                };
                self.link.timesync_answer(to, (self.secs(at) * 1e9) as i64, ts1);
            }
            // Another sender's acknowledgement (a GCS's, through a router).
            Telemetry::Ack { to, .. } if !self.link.ack_is_ours(to) => self.report.foreign_messages += 1,
            Telemetry::Ack {
                command: 511, result, ..
            } => self.on_interval_ack(result, at),
            Telemetry::Ack {
                command: 176, result, ..
            } if self.on_mode_ack(result, at) => {}
            Telemetry::Ack {
                command,
                accepted: false,
                result,
                ..
            } => self.on_refusal(command, result),
            Telemetry::CameraTracking {
                component,
                active,
                point,
            } if self.config.tracking.source != PixelSource::Detector
                && component == self.config.tracking.camera_component =>
            {
                let now_local = self.secs(Instant::now());
                let capture = self.secs(at) - self.config.tracking.latency_ms / 1000.0;
                let (w, h) = (self.config.camera.width, self.config.camera.height);
                let pick = point
                    .filter(|_| active)
                    .and_then(|(x, y)| detector::pixel_from_normalised(x, y, w, h));
                match capture_time(&self.clock, capture, now_local)
                    .and_then(|t| self.publish_frame(t, pick, now_local, out))
                {
                    Ok(()) => self.report.camera_frames += 1,
                    Err(why) => why.count(&mut self.report.refused_frames),
                }
            }
            Telemetry::Attitude {
                time_boot_s, roll, yaw, ..
            } => {
                let v = self.readings.airspeed.unwrap_or(0.0);
                self.turn.observe(time_boot_s, roll, yaw, v);
                self.report.turn_efficiency = self.turn.eta();
                self.on_attitude(time_boot_s, at, out);
            }
            _ => {}
        }
    }

    /// An ATTITUDE: the clock learns from it, and a `state` goes out.
    fn on_attitude(&mut self, time_boot_s: f64, at: Instant, out: &mut Vec<Publish>) {
        let resets = self.clock.resets();
        self.clock.observe(time_boot_s, self.secs(at));
        self.pace.follow(self.secs(at), self.clock.rate());
        if self.clock.resets() != resets {
            self.last_state_t = None;
            self.last_frame_t = None;
        }
        self.report.clock_resets = self.clock.resets();
        self.report.clock_jumps = self.clock.jumps();
        self.report.clock_rate = self.clock.rate();
        let now = self.control_secs(Instant::now());
        let control = self.arbiter.control().label();
        if let Some(mut s) = self
            .readings
            .state(self.config.ground_above_home_m, false, Some(control), self.mount)
        {
            self.core.report(&mut s, now);
            self.refusals.report(&mut s);
            if self.last_state_t.is_none_or(|l| s.t > l) {
                self.last_state_t = Some(s.t);
                self.report.states += 1;
                out.push(Publish::State(wire::encode(&s)));
            }
        }
    }

    /// The frame captured at `t` (autopilot clock) with the pick `pick`:
    /// numbered by the core and published, if newer than the last one and
    /// within the contract.
    fn publish_frame(
        &mut self,
        t: f64,
        pick: Option<(f64, f64)>,
        now_local: f64,
        out: &mut Vec<Publish>,
    ) -> Result<(), FrameRefusal> {
        if self.last_frame_t.is_some_and(|l| t <= l) {
            return Err(FrameRefusal::OutOfOrder);
        }
        let camera = &self.config.camera;
        let mut msg = Pixels {
            schema: wire::SCHEMA,
            t,
            seq: self.core.next_seq(),
            detected: pick.is_some(),
            u: pick.map(|p| p.0),
            v: pick.map(|p| p.1),
            f: camera.focal_px,
            width: camera.width,
            height: camera.height,
        };
        if msg.validate().is_err() {
            return Err(FrameRefusal::Malformed);
        }
        self.last_frame_t = Some(t);
        msg.seq = self.core.frame_sent(t, self.pace.at(now_local), now_local);
        self.report.frames += 1;
        self.report.detections += u64::from(msg.detected);
        if let Some(p) = pick {
            self.target_fix = self.fix_of(p, now_local).or(self.target_fix);
        }
        out.push(Publish::Pixels(wire::encode(&msg)));
        Ok(())
    }

    /// The target's ground point for the frame just published: the pick
    /// geolocated from the latest attitude, gimbal, altitude and position.
    fn fix_of(&self, pick: (f64, f64), at_s: f64) -> Option<loiter::TargetFix> {
        let s = self
            .readings
            .state(self.config.ground_above_home_m, false, None, self.mount)?;
        loiter::geolocate_fix(
            pick,
            self.config.camera.focal_px,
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
            self.readings.latlon?,
            at_s,
        )
    }

    /// A detector datagram (JSON lines).
    pub fn on_detector(&mut self, datagram: &[u8], out: &mut Vec<Publish>) {
        if self.config.tracking.source == PixelSource::Camera {
            return;
        }
        let now_local = self.secs(Instant::now());
        let now_unix = unix_now();
        for line in datagram.split(|b| *b == b'\n') {
            if line.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            if let Err(why) = self.on_detector_line(line, now_local, now_unix, out) {
                self.report.bad_detector_lines += 1;
                why.count(&mut self.report.refused_frames);
            }
        }
    }

    /// One detector line, published or refused.
    fn on_detector_line(
        &mut self,
        line: &[u8],
        now_local: f64,
        now_unix: f64,
        out: &mut Vec<Publish>,
    ) -> Result<(), FrameRefusal> {
        let det = match detector::parse_line(line) {
            Ok(d) => d,
            Err(e) => {
                if !self.logged.0 {
                    self.logged.0 = true;
                    tracing::warn!(id = %self.config.id, "refused a detector line: {e}");
                }
                return Err(FrameRefusal::Malformed);
            }
        };
        let capture_local = match (self.config.detector.clock, det.t) {
            (DetectorClock::Unix, Some(t)) => clock::local_from_unix(t, now_unix, now_local),
            (DetectorClock::Arrival, _) => now_local - self.config.detector.latency_ms / 1000.0,
            (DetectorClock::Unix, None) => return Err(FrameRefusal::Malformed),
        };
        // A capture from the future or older than 5 s is refused.
        let t = capture_time(&self.clock, capture_local, now_local)?;
        let pick = self.tracker.pick(&det.boxes);
        self.publish_frame(t, pick, now_local, out)
    }

    /// A station `cmd` payload, arrived at `at`.
    pub fn on_cmd(&mut self, bytes: &[u8], at: Instant) {
        let now = self.control_secs(at);
        let id = &self.config.id;
        match self.core.on_cmd(bytes, now, self.secs(at)) {
            Outcome::Rejected(e) => {
                self.report.rejected_cmds += 1;
                if !self.logged.1 {
                    self.logged.1 = true;
                    tracing::warn!(%id, "refused a command: {e}");
                }
            }
            Outcome::Refused { cmd, why, .. } => {
                tracing::debug!(%id, seq = cmd.seq, "refused a command: {why}");
            }
            Outcome::Applied { cmd, resumed, .. } => {
                if self.guide == Guide::Path {
                    self.turn_sp = self.shaper.turn_rate(cmd.yaw_rate);
                } else {
                    let airspeed = self.readings.airspeed.unwrap_or(0.0);
                    self.roll_sp = self.shaper.roll(cmd.yaw_rate, airspeed, self.turn.eta());
                }
                self.gimbal_sp = self.shaper.gimbal(cmd.pan_rate, cmd.tilt_rate);
                self.last_applied = Some(now);
                if resumed {
                    tracing::info!(%id, "fresh command: the timeout episode ends");
                }
                self.report.commands += 1;
            }
        }
    }

    /// A wake-up at `now`: the periodic chores, then the vehicle core's
    /// decision carried out.
    pub fn on_wake(&mut self, now: Instant) {
        let periodic = now >= self.next_tick;
        if periodic {
            // The configured rate of the autopilot's seconds.
            let period = self.period.div_f64(self.pace.rate());
            self.next_tick += period;
            if self.next_tick < now {
                self.next_tick = now + period; // late: skip, never burst
            }
        }
        self.chores(now);
        let alive = self
            .readings
            .last_heartbeat
            .is_some_and(|t| now.duration_since(t) < HEARTBEAT_TIMEOUT);
        let in_mode = alive
            && self
                .readings
                .custom_mode
                .is_some_and(|m| autopilot::mode_matches(self.config.autopilot, m, self.wanted_mode));
        let in_control = alive && self.readings.armed && in_mode;
        let (Some(target), Some(att)) = (self.readings.target, self.readings.attitude) else {
            return;
        };
        let decision = self.core.poll(self.control_secs(now), in_control);
        if decision != Decision::Stream && self.gimbal_streaming {
            // Neither autopilot expires a gimbal rate (SITL-FINDINGS 2):
            // stop the camera before anything else.
            self.gimbal_streaming = false;
            self.zero_gimbal_left = ZERO_GIMBAL_REPEATS;
            self.zero_gimbal(target);
        } else if periodic && self.zero_gimbal_left > 0 {
            self.zero_gimbal(target);
        }
        let now_s = self.control_secs(now);
        match decision {
            Decision::Stream => {
                self.grace.cancel();
                // Setpoints at the configured rate only.
                if periodic {
                    self.stream(target, att.3, now);
                }
            }
            Decision::RequestLoiter => {
                if self.grace.lapse(now_s, self.config.loiter.grace_s) {
                    self.request_loiter(target, now);
                }
            }
            Decision::Hold => self.hold(target, (att.3, in_control), now, periodic),
        }
        self.px4_mode_request(target, now);
    }

    /// The core holds: within a lapse's grace the last steering setpoint
    /// goes on (the gimbal stopped) and the loiter follows at its end if no
    /// command came and the bridge is still in control; otherwise PX4's
    /// keep-alive stream, or nothing.
    fn hold(&mut self, target: Target, (yaw_ned, in_control): (f64, bool), now: Instant, periodic: bool) {
        let now_s = self.control_secs(now);
        match self.grace.step(now_s, in_control, self.core.commanded(now_s)) {
            loiter::GraceStep::Steer => {
                if periodic {
                    self.steer(target, yaw_ned, now);
                }
                return;
            }
            loiter::GraceStep::Loiter => self.request_loiter(target, now),
            loiter::GraceStep::Idle => {}
        }
        if !self.px4_keep_alive(target, now, periodic) {
            self.holds = Holds::default();
        }
    }

    /// HEARTBEAT at 1 Hz, TIMESYNC at its rate, and the stream requests.
    fn chores(&mut self, now: Instant) {
        let since = |t: Option<Instant>, d: Duration| t.is_none_or(|t| now.duration_since(t) >= d);
        if since(self.chores.heartbeat, Duration::from_secs(1)) {
            self.chores.heartbeat = Some(now);
            self.link.heartbeat();
        }
        let ts = &self.config.timesync;
        if ts.enabled
            && self.readings.target.is_some()
            && since(self.chores.timesync, Duration::from_secs_f64(1.0 / ts.rate_hz))
        {
            self.chores.timesync = Some(now);
            if let Some(target) = self.readings.target {
                self.link.timesync_request(target, (self.secs(now) * 1e9) as i64);
            }
        }
        let Some(target) = self.readings.target else { return };
        let stale = self
            .readings
            .last_attitude
            .is_none_or(|t| now.duration_since(t) > Duration::from_secs(2));
        // Once on the first heartbeat, then every 5 s while ATTITUDE is missing.
        let again = self
            .chores
            .streams
            .is_none_or(|t| stale && now.duration_since(t) > Duration::from_secs(5));
        if again {
            self.chores.streams = Some(now);
            let c = &self.config;
            self.streams.restart(&link::stream_requests(
                c.attitude_rate_hz,
                c.position_rate_hz,
                self.wind_id,
            ));
            if c.tracking.source != PixelSource::Detector {
                let camera = Target {
                    system: target.system,
                    component: c.tracking.camera_component,
                };
                self.link.request_tracking(camera, c.tracking.rate_hz);
            }
        }
        self.next_interval_request(target, now);
        self.request_gimbal_limits(target, now);
    }

    /// The next message interval request, if one is due ([`Streams`]).
    fn next_interval_request(&mut self, target: Target, now: Instant) {
        if let Some((id, hz)) = self.streams.poll(self.secs(now)) {
            self.link.request_interval(target, id, hz);
            self.report.interval_requests += 1;
        }
    }

    /// The steering setpoint of the command in force (PX4's path,
    /// ArduPlane's attitude target).
    fn steer(&mut self, target: Target, yaw_ned: f64, now: Instant) {
        if self.guide == Guide::Path {
            if let Some(sp) = self.path_setpoint() {
                self.send_path(target, &sp, now);
            }
        } else {
            self.stream_attitude(target, yaw_ned, now);
        }
    }

    /// The setpoints of the command in force, and the gimbal handshake.
    fn stream(&mut self, target: Target, yaw_ned: f64, now: Instant) {
        self.steer(target, yaw_ned, now);
        self.stream_gimbal(target, now);
    }

    /// ArduPlane's attitude target of the command in force, with TECS's
    /// GUIDED_CHANGE_* or the bridge's own pitch and thrust.
    fn stream_attitude(&mut self, target: Target, yaw_ned: f64, now: Instant) {
        let alt = self.readings.altitude(self.config.ground_above_home_m);
        let hold = *self.holds.altitude.get_or_insert(alt.unwrap_or(0.0));
        if self.guide == Guide::RollTecs {
            // Roll only; TECS holds the altitude and the airspeed given by
            // GUIDED_CHANGE_* (repeated: idempotent).
            let g = &self.config.guidance;
            let speed = *self
                .holds
                .airspeed
                .get_or_insert(g.airspeed_m_s.or(self.readings.airspeed).unwrap_or(0.0));
            let resend = Duration::from_secs_f64(g.resend_s);
            if alt.is_some() && self.holds.last_guided.is_none_or(|t| now.duration_since(t) >= resend) {
                self.holds.last_guided = Some(now);
                self.link
                    .guided_change_altitude(target, hold + self.config.ground_above_home_m);
                self.report.guided_changes += 1;
                if speed > 0.0 {
                    self.link.guided_change_speed(target, speed);
                    self.report.guided_changes += 1;
                }
            }
            let sp = self.shaper.attitude(self.roll_sp, 0.0);
            self.link.attitude_setpoint(target, sp, yaw_ned, AttitudeUse::RollOnly);
        } else {
            let sp = self.shaper.attitude(self.roll_sp, alt.map_or(0.0, |a| hold - a));
            self.link.attitude_setpoint(target, sp, yaw_ned, AttitudeUse::Full);
        }
        self.report.attitude_setpoints += 1;
    }

    /// The command lapsed: the loiter around the target estimate.
    fn request_loiter(&mut self, target: Target, now: Instant) {
        self.holds = Holds::default();
        // PX4: the flight's altitude, not the one of the moment (px4.rs).
        let px4_hold = self.px4.as_ref().and_then(|p| p.hold_msl);
        let at = loiter::Aircraft {
            latlon: self.readings.latlon,
            alt_msl: px4_hold.or(self.readings.alt_msl),
            alt_above_home: self.readings.relative_alt,
        };
        let request = loiter::request(
            self.config.autopilot,
            &self.config.loiter,
            self.target_fix,
            self.secs(now),
            at,
        );
        match request {
            loiter::Request::Orbit(o) => self.link.orbit(target, o),
            loiter::Request::Reposition(o) | loiter::Request::RepositionHere(o) => self.link.reposition(target, o),
            loiter::Request::Mode => self
                .link
                .set_mode(target, autopilot::loiter_request(self.config.autopilot)),
            loiter::Request::Stay => {}
        }
        if let (loiter::Request::Orbit(o), true) = (request, self.config.loiter.roi) {
            // PX4: the camera on the orbit's centre, so that a station that
            // comes back sees the target (the ROI replaces the zeroed rates).
            if let (Some(msl), Some(rel)) = (self.readings.alt_msl, self.readings.relative_alt) {
                let ground = msl - rel + self.config.ground_above_home_m;
                self.link.roi(target, (o.lat_deg, o.lon_deg), ground);
                self.zero_gimbal_left = 0;
            }
        }
        if let Some(p) = self.px4.as_mut() {
            p.offboard.loiter_requested();
            let centre = match request {
                loiter::Request::Orbit(o) => Some((o.lat_deg, o.lon_deg)),
                _ => self.readings.latlon,
            };
            p.loiter_point = centre
                .zip(px4_hold.or(self.readings.alt_msl))
                .map(|((lat_deg, lon_deg), alt_msl_m)| PathSetpoint {
                    lat_deg,
                    lon_deg,
                    alt_msl_m,
                    velocity: None,
                    acceleration: None,
                    vz: 0.0,
                });
        }
        self.report.loiter_requests += 1;
        self.report.loiter_centred += u64::from(request.on_target());
        tracing::warn!(id = %self.config.id, "no valid command: setpoints stop, loiter requested ({request:?})");
    }
}
