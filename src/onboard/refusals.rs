//! The requests the autopilot refused, as the bridge reports them to the
//! station in every `state` (`state.autopilot_refused`,
//! `state.autopilot_refusal`, `docs/PROTOCOL.md`): a count, and the last
//! refusal with what was asked, the MAV_CMD and MAV_RESULT, and what the
//! bridge did instead. A message interval asked again slower and then
//! granted completes its record (`asked again at 40 Hz, granted`). Pure:
//! the bridge's handlers, which decide what to do about each refusal,
//! tell it what they did; it sends nothing and decides nothing.

use super::streams::Answer;
use crate::wire::{AutopilotRefusal, State};

/// The name of a MAV_CMD the bridge sends, or its number.
pub fn command_name(command: u32) -> String {
    let name = match command {
        34 => "DO_ORBIT",
        176 => "DO_SET_MODE",
        192 => "DO_REPOSITION",
        195 => "DO_SET_ROI_LOCATION",
        511 => "SET_MESSAGE_INTERVAL",
        1001 => "DO_GIMBAL_MANAGER_CONFIGURE",
        43000 => "GUIDED_CHANGE_SPEED",
        43001 => "GUIDED_CHANGE_ALTITUDE",
        _ => return format!("MAV_CMD {command}"),
    };
    name.to_owned()
}

/// What the bridge does after a refused message interval ([`super::streams`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum IntervalNext {
    /// Asked again at this rate, Hz (slower after DENIED or FAILED, the
    /// same after TEMPORARILY_REJECTED).
    AskedAgain(f64),
    /// Given up: refused down to the floor rate, or UNSUPPORTED.
    GivenUp,
}

/// The refusals so far (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct Refusals {
    count: u64,
    last: Option<AutopilotRefusal>,
    /// The message whose interval the last refusal asked again, and at
    /// what rate: its grant completes the record.
    retry: Option<(u16, f64)>,
}

impl Refusals {
    /// Request `request` (MAV_CMD `command`) refused with MAV_RESULT
    /// `result`; the bridge did `answer` instead.
    pub fn refused(&mut self, request: &str, command: u32, result: u8, answer: &str) {
        let command = u16::try_from(command).unwrap_or(u16::MAX);
        self.count += 1;
        self.last = Some(AutopilotRefusal::new(request, command, result, answer));
        self.retry = None;
    }

    /// The interval of message `message` at `hz` Hz refused with MAV_RESULT `result`;
    /// `next` says what the bridge does.
    pub fn interval_refused(&mut self, message: u16, hz: f64, result: u8, next: IntervalNext) {
        let request = format!("SET_MESSAGE_INTERVAL {message} at {hz} Hz");
        let answer = match (next, Answer::from_result(result)) {
            (IntervalNext::AskedAgain(hz), _) => format!("asked again at {hz} Hz"),
            (IntervalNext::GivenUp, Answer::Denied) => "given up: refused down to 1 Hz".to_owned(),
            (IntervalNext::GivenUp, _) => "given up: the autopilot does not stream it".to_owned(),
        };
        self.refused(&request, 511, result, &answer);
        if let IntervalNext::AskedAgain(again) = next {
            self.retry = Some((message, again));
        }
    }

    /// The interval of message `message` at `hz` granted: if the last
    /// refusal asked it again at that rate, its record says so.
    pub fn interval_granted(&mut self, message: u16, hz: f64) {
        if self.retry != Some((message, hz)) {
            return;
        }
        self.retry = None;
        if let Some(last) = self.last.take() {
            let answer = format!("{}, granted", last.answer);
            self.last = Some(last.answered(&answer));
        }
    }

    /// Refusals so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The last refusal.
    pub fn last(&self) -> Option<&AutopilotRefusal> {
        self.last.as_ref()
    }

    /// Fill `state`'s refusal fields; nothing before the first refusal
    /// (a `state` of today's contract).
    pub fn report(&self, state: &mut State) {
        if self.count > 0 {
            state.autopilot_refused = Some(self.count);
            state.autopilot_refusal = self.last.clone();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_interval_asked_again_and_granted_says_so() {
        let mut r = Refusals::default();
        let mut s = State::default();
        r.report(&mut s);
        assert_eq!((s.autopilot_refused, &s.autopilot_refusal), (None, &None));
        // ArduPlane: 50 Hz DENIED, asked again at 40 Hz.
        r.interval_refused(30, 50.0, 2, IntervalNext::AskedAgain(40.0));
        let last = r.last().unwrap();
        assert_eq!(
            (last.request.as_str(), last.command, last.result, last.answer.as_str()),
            ("SET_MESSAGE_INTERVAL 30 at 50 Hz", 511, 2, "asked again at 40 Hz")
        );
        // Another message's grant, or another rate's, completes nothing.
        r.interval_granted(285, 40.0);
        r.interval_granted(30, 20.0);
        assert_eq!(r.last().unwrap().answer, "asked again at 40 Hz");
        r.interval_granted(30, 40.0);
        assert_eq!(r.last().unwrap().answer, "asked again at 40 Hz, granted");
        r.interval_granted(30, 40.0);
        assert_eq!(r.last().unwrap().answer, "asked again at 40 Hz, granted");
        r.report(&mut s);
        assert_eq!(s.autopilot_refused, Some(1));
        assert!(s.validate().is_ok());
        // Given up, by why.
        r.interval_refused(231, 1.0, 2, IntervalNext::GivenUp);
        assert_eq!(r.last().unwrap().answer, "given up: refused down to 1 Hz");
        r.interval_refused(231, 10.0, 3, IntervalNext::GivenUp);
        assert_eq!(r.last().unwrap().answer, "given up: the autopilot does not stream it");
        r.interval_refused(74, 10.0, 1, IntervalNext::AskedAgain(10.0));
        assert_eq!(r.last().unwrap().answer, "asked again at 10 Hz");
        assert_eq!(r.count(), 4);
    }

    #[test]
    fn any_refusal_is_counted_and_becomes_the_last() {
        let mut r = Refusals::default();
        r.interval_refused(30, 50.0, 2, IntervalNext::AskedAgain(40.0));
        r.refused(
            "GUIDED_CHANGE_SPEED 16 m/s",
            43000,
            2,
            "TECS keeps its own targets; asked again in 1 s",
        );
        // The interval's grant after another refusal changes nothing.
        r.interval_granted(30, 40.0);
        let last = r.last().unwrap();
        assert_eq!(
            (last.command, last.answer.as_str()),
            (43000, "TECS keeps its own targets; asked again in 1 s")
        );
        r.refused(&command_name(70000), 70000, 3, "not asked again");
        assert_eq!(r.last().unwrap().request, "MAV_CMD 70000");
        assert_eq!(r.last().unwrap().command, u16::MAX);
        assert_eq!(r.count(), 3);
        assert_eq!(command_name(176), "DO_SET_MODE");
    }
}
