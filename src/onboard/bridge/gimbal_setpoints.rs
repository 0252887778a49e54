//! The bridge's gimbal: the gimbal manager's handshake, the mount's joint
//! limits, the rate setpoints of the command in force in the mount's
//! frame, and the zero rates sent when streaming stops.

use super::Bridge;
use crate::onboard::link::Target;
use crate::onboard::mount::{JointLimits, MountReport};
use crate::onboard::setpoints::GimbalRates;
use std::time::Instant;

/// GIMBAL_MANAGER_INFORMATION's message id.
const GIMBAL_MANAGER_INFORMATION: u16 = 280;

impl Bridge {
    /// A servo mount's GIMBAL_MANAGER_INFORMATION asked for when due
    /// ([`crate::onboard::gimbal::LimitsRequests`]): ArduPilot sends it only
    /// on request, and reports its joints before its servos stop at the
    /// limits.
    pub(super) fn request_gimbal_limits(&mut self, target: Target, now: Instant) {
        if self.mount == MountReport::ServoJoints && self.limits_requests.due(self.secs(now)) {
            self.link.request_message(target, GIMBAL_MANAGER_INFORMATION);
            self.report.gimbal_limits_requests = self.limits_requests.requests();
        }
    }

    /// GIMBAL_MANAGER_INFORMATION of gimbal `device`: the limits, if it is
    /// the bridge's (`gimbal.device_id`; 0, the primary mount: ArduPilot's
    /// first, device 1).
    pub(super) fn on_gimbal_limits(&mut self, device: u8, limits: JointLimits) {
        let ours = match self.config.gimbal.device_id {
            0 => device <= 1,
            id => device == id,
        };
        if ours {
            if self.readings.mount_limits != Some(limits) {
                tracing::info!(id = %self.config.id, "mount limits: {limits:?} rad");
            }
            self.readings.mount_limits = Some(limits);
            self.report.gimbal_limits = Some(limits);
            self.limits_requests.received();
        }
    }

    /// The handshake when due, and the rates of the command in force while
    /// the manager lets the bridge stream.
    pub(super) fn stream_gimbal(&mut self, target: Target, now: Instant) {
        if self.arbiter.request_due(self.secs(now)) {
            let us = (self.config.system_id, self.config.component_id);
            self.link.gimbal_configure(target, us, self.config.gimbal.device_id);
            self.report.gimbal_requests = self.arbiter.requests();
        }
        if self.arbiter.may_stream() {
            let kind = self.config.gimbal_setpoint();
            let rates = self.mount_gimbal_rates();
            self.link
                .gimbal_rates(target, rates, kind, self.config.gimbal.device_id);
            self.report.gimbal_setpoints += 1;
            self.gimbal_streaming = true;
            self.zero_gimbal_left = 0;
        }
    }

    /// The gimbal rates of the command in force in the mount's frame, from
    /// the latest attitude and gimbal report (`mount::mount_rates`: the
    /// servo mount's pitch rate is earth-frame, its levelling moves the
    /// camera as the aircraft banks), clipped to the pan and tilt limits;
    /// the body rates as they are before a report and an attitude.
    fn mount_gimbal_rates(&mut self) -> GimbalRates {
        let body = (self.gimbal_sp.yaw_rate, self.gimbal_sp.pitch_rate);
        match self.readings.mount_rates(self.mount, body) {
            Some(rates) => self.shaper.mount_gimbal(rates),
            None => self.gimbal_sp,
        }
    }

    /// One zero-rate gimbal setpoint of the few sent when streaming stops
    /// (not while another controller holds the gimbal: it is theirs).
    ///
    /// Zero in the mount's own frame, not the body rates' conversion: the
    /// mount integrates what it is sent into its own targets and keeps the
    /// last rate until the next (Plane 4.6 for good, master for 3 s), so the
    /// stop must be exactly zero. ArduPilot's servo mount then holds its
    /// body-frame pan and its earth-frame pitch target, and goes on
    /// levelling; no one message can hold a body-frame tilt there (angle
    /// targets are earth-frame too, `set_angle_target`), and
    /// [`crate::onboard::mount::mount_rates`] of zero body rates is the
    /// lean's rate, which kept after the last message would wind the
    /// camera off (`docs/ONBOARD.md`, "The stop").
    pub(super) fn zero_gimbal(&mut self, target: Target) {
        self.zero_gimbal_left = self.zero_gimbal_left.saturating_sub(1);
        if self.arbiter.may_stream() {
            let kind = self.config.gimbal_setpoint();
            self.link
                .gimbal_rates(target, GimbalRates::default(), kind, self.config.gimbal.device_id);
            self.report.gimbal_zeroed += 1;
        }
    }
}
