//! The bridge's PX4 side: [`super::super::offboard`]'s sequencing carried
//! out on the bridge's readings and link (what the heartbeat says, the
//! stream that keeps OFFBOARD available, the DO_SET_MODE and its answer)
//! and the path setpoint of the command in force. A child of `bridge`
//! (its loop state); it sends only through the bridge's link and decides
//! nothing about commands.

use super::Bridge;
use crate::onboard::autopilot::{self, AutopilotKind};
use crate::onboard::config::Curvature;
use crate::onboard::link::Target;
use crate::onboard::offboard::{Observed, Offboard, RETRY_BUSY_S, RETRY_REFUSED_S};
use crate::onboard::readings::HEARTBEAT_TIMEOUT;
use crate::onboard::setpoints::{PathFrom, PathSetpoint};
use crate::onboard::streams::Answer;
use std::time::Instant;

/// PX4's side of the bridge: the OFFBOARD sequencing and the path's sign.
#[derive(Debug)]
pub(super) struct Px4Side {
    pub(super) offboard: Offboard,
    /// `[px4] take_from` as HEARTBEAT custom modes.
    pub(super) take_from: Vec<u32>,
    pub(super) curvature: Curvature,
    /// What streams during the bridge's own loiter: its centre, no velocity.
    pub(super) loiter_point: Option<PathSetpoint>,
    /// The MSL altitude held from the first engagement on (path and orbit
    /// alike) until a pilot takes over: PX4 flies its altitude commands a
    /// few metres off GLOBAL_POSITION_INT's altitude (3-5 m below on the
    /// SIH), so taking the altitude of the moment at every hand-over would
    /// lose those metres each time.
    pub(super) hold_msl: Option<f64>,
}

impl Bridge {
    /// PX4: what the heartbeat and the core say for [`Offboard`].
    pub(super) fn px4_observed(&self, now: Instant) -> Option<Observed> {
        let p = self.px4.as_ref()?;
        let alive = (self.readings.last_heartbeat).is_some_and(|t| now.duration_since(t) < HEARTBEAT_TIMEOUT);
        let mode = self.readings.custom_mode.filter(|_| alive);
        let is = |m: u32| mode.is_some_and(|c| autopilot::mode_matches(AutopilotKind::Px4, c, m));
        Some(Observed {
            armed: alive && self.readings.armed,
            offboard: is(self.wanted_mode),
            may_take: p.take_from.iter().any(|m| is(*m)),
            commanded: self.engaged(self.control_secs(now)),
        })
    }

    /// A command is in force at `now` (s), or one came within
    /// `loiter.grace_s`: a station that answers late is still engaging.
    fn engaged(&self, now: f64) -> bool {
        let grace = self.config.loiter.grace_s;
        self.core.commanded(now) || self.last_applied.is_some_and(|t| now - t <= grace)
    }

    /// PX4: a heartbeat's mode, for the OFFBOARD entries and yields.
    pub(super) fn on_px4_mode(&mut self, custom_mode: u32, failsafe: bool) {
        let wanted = self.wanted_mode;
        let Some(p) = self.px4.as_mut() else { return };
        let before = p.offboard.counts();
        p.offboard.observe(
            autopilot::mode_matches(AutopilotKind::Px4, custom_mode, wanted),
            failsafe,
        );
        let after = p.offboard.counts();
        let id = &self.config.id;
        if after.entries > before.entries {
            tracing::info!(%id, "PX4 in OFFBOARD: the bridge steers");
        }
        if after.yields > before.yields {
            p.hold_msl = None;
            tracing::warn!(%id, "PX4 left OFFBOARD without the bridge asking (custom_mode {custom_mode:#x}): yielded until OFFBOARD is entered again");
        }
        if after.failsafes > before.failsafes {
            p.hold_msl = None;
            tracing::warn!(%id, "PX4's own failsafe took it out of OFFBOARD (custom_mode {custom_mode:#x}): yielded until OFFBOARD is entered again");
        }
        self.report.offboard = after;
    }

    /// PX4: the answer to a DO_SET_MODE; false when it is not one of the
    /// bridge's OFFBOARD requests.
    pub(super) fn on_mode_ack(&mut self, result: u8, at: Instant) -> bool {
        let now = self.control_secs(at);
        let Some(p) = self.px4.as_mut() else { return false };
        if !p.offboard.on_ack(now, result) {
            return false;
        }
        self.report.offboard = p.offboard.counts();
        let again = match Answer::from_result(result) {
            Answer::Accepted => return true,
            Answer::Busy => RETRY_BUSY_S,
            _ => RETRY_REFUSED_S,
        };
        tracing::warn!(id = %self.config.id, "OFFBOARD refused (MAV_RESULT {result}): asked again in {again} s");
        let answer = format!("asked again in {again} s while commanded");
        self.refusals.refused("DO_SET_MODE OFFBOARD", 176, result, &answer);
        true
    }

    /// PX4, while the core holds: the stream that keeps OFFBOARD available
    /// (the path of the command in force before the switch, the loiter's
    /// centre during the bridge's own loiter), at the setpoint ticks. False
    /// when nothing is to stream.
    pub(super) fn px4_keep_alive(&mut self, target: Target, now: Instant, periodic: bool) -> bool {
        let Some(seen) = self.px4_observed(now) else {
            return false;
        };
        let Some(p) = self.px4.as_ref() else { return false };
        if !p.offboard.keep_streaming(seen) {
            return false;
        }
        let point = p.loiter_point;
        if periodic {
            let sp = if seen.commanded { self.path_setpoint() } else { point };
            if let Some(sp) = sp {
                self.send_path(target, &sp, now);
            }
        }
        true
    }

    /// PX4: DO_SET_MODE OFFBOARD when [`Offboard`] says it is due.
    pub(super) fn px4_mode_request(&mut self, target: Target, now: Instant) {
        let Some(seen) = self.px4_observed(now) else { return };
        let now_s = self.control_secs(now);
        let Some(p) = self.px4.as_mut() else { return };
        if p.offboard.request_due(now_s, seen) {
            let flowed = p.offboard.flowed(now_s);
            self.link
                .set_mode(target, autopilot::mode_request(AutopilotKind::Px4, self.wanted_mode));
            self.report.offboard = p.offboard.counts();
            tracing::info!(id = %self.config.id, "OFFBOARD asked after {flowed:.1} s of setpoints");
        }
    }

    /// PX4: the path setpoint of the command in force from the latest
    /// position, velocity and heading, the altitude held since commanding
    /// began; `None` before they are known.
    pub(super) fn path_setpoint(&mut self) -> Option<PathSetpoint> {
        let (latlon, alt, att) = (self.readings.latlon?, self.readings.alt_msl?, self.readings.attitude?);
        let hold = *self.px4.as_mut()?.hold_msl.get_or_insert(alt);
        let at = PathFrom {
            latlon,
            alt_msl_m: alt,
            hold_msl_m: hold,
            alt_window_m: self.config.px4.altitude_window_m,
            ground_velocity: self.readings.ground_velocity.unwrap_or((f64::NAN, f64::NAN)),
            heading: att.3,
            airspeed: self.readings.airspeed.unwrap_or(f64::NAN),
        };
        let curvature = self.px4.as_ref()?.curvature;
        self.shaper.path(self.turn_sp, at, curvature)
    }

    /// PX4: one SET_POSITION_TARGET_GLOBAL_INT, counted and timed.
    pub(super) fn send_path(&mut self, target: Target, sp: &PathSetpoint, now: Instant) {
        self.link.position_target(target, sp);
        self.report.position_setpoints += 1;
        let now_s = self.control_secs(now);
        if let Some(p) = self.px4.as_mut() {
            p.offboard.streamed(now_s);
        }
    }
}
