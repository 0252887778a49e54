//! The bridge's answers to the autopilot's COMMAND_ACKs that refuse: a
//! message interval asked again slower or given up ([`Streams`]), a
//! refused loiter answered with the mode loiter (PX4) or GUIDED's own
//! (ArduPlane), a refused GUIDED_CHANGE_* left to TECS and asked again,
//! and any other refused command of the bridge's. Each is counted in the
//! report and recorded for `state` ([`Refusals`]) with what the bridge
//! did. A child of `bridge` (its loop state); PX4's OFFBOARD answers are
//! `px4`'s.
//!
//! [`Streams`]: crate::onboard::streams::Streams
//! [`Refusals`]: crate::onboard::refusals::Refusals

use super::{Bridge, Guide};
use crate::onboard::autopilot::{self, AutopilotKind};
use crate::onboard::refusals::{IntervalNext, command_name};
use crate::onboard::streams::Answer;
use std::time::Instant;

impl Bridge {
    /// A refused command of the bridge's (COMMAND_ACK with a failure)
    /// other than the interval and OFFBOARD requests in flight.
    pub(super) fn on_refusal(&mut self, command: u32, result: u8) {
        let Some(target) = self.readings.target else { return };
        let id = &self.config.id;
        let radius = self.config.loiter.radius_m;
        let (request, answer) = match command {
            192 if self.config.autopilot == AutopilotKind::Ardupilot => {
                // DO_REPOSITION refused: no mode change (the bridge could not
                // come back to GUIDED); GUIDED loiters at its last point.
                self.report.loiter_refused += 1;
                tracing::warn!(%id, "centred loiter refused (MAV_RESULT {result}): GUIDED's own loiter continues");
                (
                    format!("DO_REPOSITION loiter {radius} m"),
                    "GUIDED's own loiter continues".to_owned(),
                )
            }
            34 | 192 => {
                // DO_ORBIT (PX4) refused: loiter where it is.
                self.link
                    .set_mode(target, autopilot::loiter_request(self.config.autopilot));
                self.report.loiter_refused += 1;
                tracing::warn!(%id, "centred loiter refused (MAV_RESULT {result}): mode loiter requested");
                (
                    format!("{} {radius} m", command_name(command)),
                    "mode loiter asked where it is".to_owned(),
                )
            }
            43000 | 43001 if self.guide == Guide::RollTecs => {
                // Never a fallback that forces pitch and throttle (on
                // ArduPlane a full attitude target forces both, with an
                // untuned hold): TECS keeps the height and speed it has,
                // and the change is asked again at the next resend.
                self.report.guided_refused += 1;
                let resend = self.config.guidance.resend_s;
                tracing::warn!(%id, "GUIDED_CHANGE_* refused (MAV_RESULT {result}): TECS keeps its own targets; asked again in {resend} s");
                let asked = if command == 43000 {
                    self.holds.airspeed.map(|v| format!(" {v:.1} m/s"))
                } else {
                    let home = self.config.ground_above_home_m;
                    self.holds.altitude.map(|h| format!(" {:.1} m above home", h + home))
                };
                (
                    format!("{}{}", command_name(command), asked.unwrap_or_default()),
                    format!("TECS keeps its own targets; asked again in {resend} s"),
                )
            }
            176 => {
                // The mode loiter after a refused orbit: not asked again.
                tracing::warn!(%id, "mode loiter refused (MAV_RESULT {result}): the autopilot keeps its mode");
                ("DO_SET_MODE loiter".to_owned(), "not asked again".to_owned())
            }
            1001 => {
                tracing::debug!(%id, "gimbal primary control refused (MAV_RESULT {result}): asked again");
                (
                    command_name(command),
                    "no gimbal setpoint; asked again while commanding".to_owned(),
                )
            }
            _ => {
                tracing::warn!(%id, "{} refused (MAV_RESULT {result}): not asked again", command_name(command));
                (command_name(command), "not asked again".to_owned())
            }
        };
        self.refusals.refused(&request, command, result, &answer);
    }

    /// The answer to the message interval request in flight.
    pub(super) fn on_interval_ack(&mut self, result: u8, at: Instant) {
        let asked = self.streams.in_flight();
        let msg = asked.map(|(id, _)| id);
        if let Some(slower) = self.streams.on_ack(result) {
            self.report.interval_refused += 1;
            if let Some((id, hz)) = asked {
                self.refusals
                    .interval_refused(id, hz, result, IntervalNext::AskedAgain(slower));
            }
            tracing::warn!(id = %self.config.id, "message {msg:?} interval refused (MAV_RESULT {result}): asked again at {slower} Hz");
        } else if Answer::from_result(result) != Answer::Accepted {
            self.report.interval_refused += 1;
            let busy = Answer::from_result(result) == Answer::Busy;
            match asked {
                Some((id, hz)) => {
                    let next = if busy {
                        IntervalNext::AskedAgain(hz)
                    } else {
                        IntervalNext::GivenUp
                    };
                    self.refusals.interval_refused(id, hz, result, next);
                }
                // No request of the bridge's streams in flight (a camera's
                // answer to the tracking stream's request).
                None => self
                    .refusals
                    .refused("SET_MESSAGE_INTERVAL", 511, result, "not asked again"),
            }
            let next = if busy { "asked again" } else { "given up" };
            tracing::warn!(id = %self.config.id, "message {msg:?} interval refused (MAV_RESULT {result}): {next}");
        } else if let Some((id, hz)) = asked {
            self.refusals.interval_granted(id, hz);
        }
        self.report.granted_hz = self
            .streams
            .grants()
            .iter()
            .filter_map(|g| g.granted_hz.map(|hz| (g.id.to_string(), hz)))
            .collect();
        if let Some(target) = self.readings.target {
            self.next_interval_request(target, at);
        }
    }
}
