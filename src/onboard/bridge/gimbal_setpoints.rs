//! The bridge's gimbal: the gimbal manager's handshake, the rate setpoints
//! of the command in force in the mount's frame, and the zero rates sent
//! when streaming stops.

use super::Bridge;
use crate::onboard::link::Target;
use crate::onboard::setpoints::GimbalRates;
use std::time::Instant;

impl Bridge {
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
