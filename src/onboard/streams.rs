//! The message intervals the bridge asks of the autopilot
//! (MAV_CMD_SET_MESSAGE_INTERVAL), one at a time and answered: a request
//! goes out, its COMMAND_ACK (511) decides the next one, so each answer
//! belongs to one message. Refusals are handled, not ignored:
//!
//! - DENIED or FAILED: asked again slower, first at [`KNOWN_CAP_HZ`]
//!   (ArduPlane refuses above 0.8 x SCHED_LOOP_RATE, 40 Hz at its default
//!   50 Hz loop, "Requested rate for message ID N too fast"), then at half
//!   the rate each time, down to [`FLOOR_HZ`]; below it, given up;
//! - UNSUPPORTED: given up (the autopilot does not send that message);
//! - TEMPORARILY_REJECTED, or no answer within [`ACK_TIMEOUT_S`]: asked
//!   again at the same rate, at most [`RETRIES`] times (a lossy link).
//!
//! What each message was granted is kept for the report and `state`
//! consumers. Pure: the caller passes its clock (seconds) and the ACKs; no
//! I/O.

use std::collections::VecDeque;

/// The largest rate a known autopilot grants by default, Hz (ArduPlane).
pub const KNOWN_CAP_HZ: f64 = 40.0;
/// Below this a refused rate is given up, Hz.
pub const FLOOR_HZ: f64 = 1.0;
/// An unanswered request is sent again after this long, s.
pub const ACK_TIMEOUT_S: f64 = 0.5;
/// Repeats of one request at the same rate before giving it up.
pub const RETRIES: u32 = 3;

/// MAV_RESULT as the autopilot answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// ACCEPTED (or IN_PROGRESS).
    Accepted,
    /// TEMPORARILY_REJECTED.
    Busy,
    /// DENIED or FAILED: not at this rate.
    Denied,
    /// UNSUPPORTED (or any other refusal).
    Unsupported,
}

impl Answer {
    /// From a MAV_RESULT number.
    pub fn from_result(result: u8) -> Self {
        match result {
            0 | 5 => Self::Accepted,
            1 => Self::Busy,
            2 | 4 => Self::Denied,
            _ => Self::Unsupported,
        }
    }
}

/// One message's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grant {
    /// The MAVLink message id.
    pub id: u16,
    /// The rate first asked, Hz.
    pub asked_hz: f64,
    /// The rate accepted, Hz; `None` while pending or given up.
    pub granted_hz: Option<f64>,
    /// Refusals seen for it.
    pub refusals: u32,
}

#[derive(Debug, Clone, Copy)]
struct InFlight {
    index: usize,
    hz: f64,
    sent_s: f64,
    tries: u32,
}

/// The request queue (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct Streams {
    grants: Vec<Grant>,
    queue: VecDeque<(usize, f64)>,
    in_flight: Option<InFlight>,
}

impl Streams {
    /// Ask for `wanted` (message id, Hz) from the start, forgetting what
    /// was granted (a fresh autopilot, or streams gone stale).
    pub fn restart(&mut self, wanted: &[(u16, f64)]) {
        self.grants = wanted
            .iter()
            .map(|&(id, hz)| Grant {
                id,
                asked_hz: hz,
                granted_hz: None,
                refusals: 0,
            })
            .collect();
        self.queue = wanted.iter().enumerate().map(|(i, &(_, hz))| (i, hz)).collect();
        self.in_flight = None;
    }

    /// The request to send at `now_s`, if one is due: the next in the
    /// queue once the one in flight is answered, or the one in flight again
    /// when unanswered for [`ACK_TIMEOUT_S`].
    pub fn poll(&mut self, now_s: f64) -> Option<(u16, f64)> {
        if let Some(f) = &mut self.in_flight {
            if now_s - f.sent_s < ACK_TIMEOUT_S {
                return None;
            }
            if f.tries < RETRIES {
                f.tries += 1;
                f.sent_s = now_s;
                let (index, hz) = (f.index, f.hz);
                return Some((self.grants.get(index)?.id, hz));
            }
            self.in_flight = None; // given up: never answered
        }
        let (index, hz) = self.queue.pop_front()?;
        self.in_flight = Some(InFlight {
            index,
            hz,
            sent_s: now_s,
            tries: 0,
        });
        Some((self.grants.get(index)?.id, hz))
    }

    /// The COMMAND_ACK of MAV_CMD_SET_MESSAGE_INTERVAL with MAV_RESULT
    /// `result`, for the request in flight; returns the rate it will be
    /// asked at next when it was refused and is asked again slower.
    pub fn on_ack(&mut self, result: u8) -> Option<f64> {
        let f = self.in_flight.take()?;
        let grant = self.grants.get_mut(f.index)?;
        match Answer::from_result(result) {
            Answer::Accepted => {
                grant.granted_hz = Some(f.hz);
                None
            }
            Answer::Busy => {
                grant.refusals += 1;
                self.queue.push_back((f.index, f.hz));
                None
            }
            Answer::Denied => {
                grant.refusals += 1;
                let slower = if f.hz > KNOWN_CAP_HZ { KNOWN_CAP_HZ } else { f.hz / 2.0 };
                (slower >= FLOOR_HZ).then(|| {
                    self.queue.push_front((f.index, slower));
                    slower
                })
            }
            Answer::Unsupported => {
                grant.refusals += 1;
                None
            }
        }
    }

    /// The request in flight: message id and the rate asked, Hz.
    pub fn in_flight(&self) -> Option<(u16, f64)> {
        let f = self.in_flight?;
        Some((self.grants.get(f.index)?.id, f.hz))
    }

    /// Each message's outcome so far.
    pub fn grants(&self) -> &[Grant] {
        &self.grants
    }

    /// The rate granted to message `id`, Hz.
    pub fn granted(&self, id: u16) -> Option<f64> {
        self.grants.iter().find(|g| g.id == id).and_then(|g| g.granted_hz)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arduplanes_refusal_of_50_hz_is_answered_with_40_and_each_answer_is_its_messages() {
        let mut s = Streams::default();
        s.restart(&[(30, 50.0), (285, 50.0), (74, 10.0), (231, 10.0)]);
        // One request at a time: nothing more until the first is answered.
        assert_eq!(s.poll(0.0), Some((30, 50.0)));
        assert_eq!(s.in_flight(), Some((30, 50.0)), "what the answer will be about");
        assert_eq!(s.poll(0.1), None);
        // ArduPlane: DENIED above 40 Hz (SITL-FINDINGS 4).
        assert_eq!(s.on_ack(2), Some(40.0));
        assert_eq!(s.poll(0.1), Some((30, 40.0)), "asked again at the cap first");
        assert_eq!(s.on_ack(0), None);
        assert_eq!(s.granted(30), Some(40.0));
        assert_eq!(s.poll(0.2), Some((285, 50.0)));
        s.on_ack(2);
        assert_eq!(s.poll(0.2), Some((285, 40.0)));
        // 40 refused too (a slower loop rate): halved until accepted.
        assert_eq!(s.on_ack(2), Some(20.0));
        assert_eq!(s.poll(0.3), Some((285, 20.0)));
        s.on_ack(0);
        assert_eq!(s.granted(285), Some(20.0));
        // A lost request is sent again after the timeout.
        assert_eq!(s.poll(0.3), Some((74, 10.0)));
        assert_eq!(s.poll(0.7), None);
        assert_eq!(s.poll(0.81), Some((74, 10.0)));
        s.on_ack(0);
        // A message the autopilot does not have is given up.
        assert_eq!(s.poll(0.9), Some((231, 10.0)));
        assert_eq!(s.on_ack(3), None);
        assert_eq!(s.poll(1.0), None, "all answered");
        assert_eq!(s.granted(231), None);
        let refused: Vec<u32> = s.grants().iter().map(|g| g.refusals).collect();
        assert_eq!(refused, [1, 2, 0, 1]);
        // An ACK with nothing in flight is not ours.
        assert_eq!(s.on_ack(2), None);
    }

    #[test]
    fn a_rate_refused_down_to_the_floor_is_given_up() {
        let mut s = Streams::default();
        s.restart(&[(30, 4.0)]);
        let mut asked = Vec::new();
        for k in 0..10 {
            let Some((_, hz)) = s.poll(f64::from(k)) else { break };
            asked.push(hz);
            s.on_ack(2);
        }
        assert_eq!(asked, [4.0, 2.0, 1.0]);
        assert_eq!(s.granted(30), None);
        // Never answered at all: three repeats, then given up.
        s.restart(&[(30, 40.0)]);
        let sent = (0..20).filter_map(|k| s.poll(f64::from(k))).count();
        assert_eq!(sent, 1 + RETRIES as usize);
    }
}
