//! PX4's OFFBOARD mode entered and left by PX4's rules (`docs/ONBOARD.md`,
//! PX4): the commander refuses OFFBOARD ("Switching to Offboard is
//! currently not available", TEMPORARILY_REJECTED) unless offboard
//! setpoints already arrive (`offboardCheck`: the last
//! `offboard_control_mode` younger than COM_OF_LOSS_T), and PX4 uses those
//! setpoints only once in OFFBOARD (`mavlink_receiver.cpp` publishes the
//! trajectory setpoint only in that nav state). So the bridge:
//!
//! - streams its setpoint while armed and commanded in a mode it may take
//!   over from (`[px4] take_from`, AUTO.LOITER by default), before it asks,
//!   and through its own loss-of-command orbit (a harmless point PX4 ignores
//!   outside OFFBOARD), so that OFFBOARD is available the moment commands
//!   return;
//! - asks for OFFBOARD (DO_SET_MODE) only once that stream has flowed
//!   without a gap for [`PRESTREAM_S`]; asks again after a
//!   TEMPORARILY_REJECTED ([`RETRY_BUSY_S`]), later after a refusal
//!   ([`RETRY_REFUSED_S`]) or an unanswered request, and counts each
//!   answer;
//! - yields when OFFBOARD is left without its asking: it asks nothing more
//!   until OFFBOARD is entered again by someone else. A PX4 failsafe that
//!   took it out (the heartbeat's `system_status` CRITICAL: PX4 sets it
//!   while armed in a failsafe, e.g. its own offboard-loss failsafe) is
//!   counted apart from a mode change by the pilot or a GCS.
//!
//! With `[px4] switch = "pilot"` it never asks: the stream flows while
//! commanded and the pilot switches. Pure: the caller passes its clock
//! (seconds) and what the heartbeat says; no I/O, no MAVLink types. It
//! decides nothing about commands (the vehicle core does) or setpoint
//! values (`setpoints`).

use serde::{Deserialize, Serialize};

/// The setpoint stream must have flowed this long without a gap before
/// OFFBOARD is asked, s. PX4 itself needs only one setpoint younger than
/// COM_OF_LOSS_T (0.5-1 s) to reach the commander; 2 s at the loop rate
/// (40 setpoints at 20 Hz) shows it a steady stream, not a first packet
/// (the SIH accepted after 2 s, `SITL-FINDINGS` 5), and is 4 x
/// COM_OF_LOSS_T, so a stream that is about to lapse is not taken for one.
pub const PRESTREAM_S: f64 = 2.0;
/// A pause longer than this between two setpoints restarts the count, s:
/// COM_OF_LOSS_T as measured on the SIH (the offboard signal counts as lost
/// after it, `SITL-FINDINGS` 5).
pub const STREAM_GAP_S: f64 = 0.5;
/// After TEMPORARILY_REJECTED the request is repeated this soon, s.
pub const RETRY_BUSY_S: f64 = 0.5;
/// After DENIED, FAILED or UNSUPPORTED, this much later, s.
pub const RETRY_REFUSED_S: f64 = 5.0;
/// An unanswered request, or an accepted one whose heartbeat (1 Hz) does
/// not show OFFBOARD yet, is repeated after this long, s.
pub const CONFIRM_S: f64 = 2.5;

/// Who switches PX4 into OFFBOARD.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Switch {
    /// The bridge asks for OFFBOARD once commands are in force and the
    /// setpoint has flowed (from a mode of `take_from` only).
    Bridge,
    /// The bridge streams while commanded; the pilot switches.
    Pilot,
}

/// What the autopilot's heartbeat and the vehicle core say now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Observed {
    /// Armed.
    pub armed: bool,
    /// In OFFBOARD.
    pub offboard: bool,
    /// In a mode the bridge may take over from (`[px4] take_from`).
    pub may_take: bool,
    /// A station command is in force.
    pub commanded: bool,
}

/// The OFFBOARD requests and what became of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct OffboardCounts {
    /// DO_SET_MODE OFFBOARD requests sent.
    pub requests: u64,
    /// Of their answers, TEMPORARILY_REJECTED (no stream seen yet).
    pub busy: u64,
    /// Of their answers, DENIED, FAILED or UNSUPPORTED.
    pub refused: u64,
    /// Times OFFBOARD was entered (seen in the heartbeat).
    pub entries: u64,
    /// Times OFFBOARD was left without the bridge asking and not in a
    /// failsafe: a pilot's or a GCS's mode change (it yielded).
    pub yields: u64,
    /// Times PX4's own failsafe took it out of OFFBOARD (the heartbeat's
    /// `system_status` CRITICAL; e.g. the offboard-loss failsafe after
    /// COM_OF_LOSS_T without setpoints). It yielded too.
    #[serde(default)]
    pub failsafes: u64,
}

/// The OFFBOARD sequencing (see the module docs).
#[derive(Debug, Clone)]
pub struct Offboard {
    switch: Switch,
    stream_since: Option<f64>,
    last_sent: Option<f64>,
    in_flight: Option<f64>,
    next_at: f64,
    was_offboard: Option<bool>,
    asked_out: bool,
    loitering: bool,
    yielded: bool,
    counts: OffboardCounts,
}

impl Offboard {
    /// The sequencing under `switch`.
    pub fn new(switch: Switch) -> Self {
        Self {
            switch,
            stream_since: None,
            last_sent: None,
            in_flight: None,
            next_at: f64::NEG_INFINITY,
            was_offboard: None,
            asked_out: false,
            loitering: false,
            yielded: false,
            counts: OffboardCounts::default(),
        }
    }

    /// Whether the setpoint is to stream at `now` although the vehicle core
    /// holds (commanded out of OFFBOARD, or in the bridge's own loiter).
    pub fn keep_streaming(&self, o: Observed) -> bool {
        if !o.armed {
            return false;
        }
        if self.loitering {
            // Through its own loiter (the heartbeat may still say OFFBOARD
            // for up to a second: the point streamed is the orbit's centre).
            return true;
        }
        let allowed = o.may_take || self.yielded || self.switch == Switch::Pilot;
        !o.offboard && o.commanded && allowed
    }

    /// A setpoint went out at `now` (s): the stream's continuity.
    pub fn streamed(&mut self, now: f64) {
        if self.last_sent.is_none_or(|l| now - l > STREAM_GAP_S || now < l) {
            self.stream_since = Some(now);
        }
        self.last_sent = Some(now);
    }

    /// How long the stream has flowed without a gap at `now`, s.
    pub fn flowed(&self, now: f64) -> f64 {
        match (self.stream_since, self.last_sent) {
            (Some(s), Some(l)) if now - l <= STREAM_GAP_S => now - s,
            _ => 0.0,
        }
    }

    /// The heartbeat's mode: entries and exits of OFFBOARD, `failsafe`
    /// when its `system_status` says PX4 is in a failsafe.
    pub fn observe(&mut self, offboard: bool, failsafe: bool) {
        match (self.was_offboard, offboard) {
            (Some(true), true) | (Some(false) | None, false) => {}
            (Some(false) | None, true) => {
                self.counts.entries += 1;
                self.yielded = false;
                self.asked_out = false;
                self.loitering = false;
                self.in_flight = None;
            }
            (Some(true), false) => {
                if self.asked_out {
                    self.asked_out = false;
                } else {
                    self.yielded = true;
                    if failsafe {
                        self.counts.failsafes += 1;
                    } else {
                        self.counts.yields += 1;
                    }
                }
            }
        }
        self.was_offboard = Some(offboard);
    }

    /// The bridge asked for its loss-of-command loiter: leaving OFFBOARD
    /// now is its own doing, and the setpoint keeps OFFBOARD available.
    pub fn loiter_requested(&mut self) {
        self.asked_out = true;
        self.loitering = true;
    }

    /// Whether to send DO_SET_MODE OFFBOARD at `now` (counted if so).
    pub fn request_due(&mut self, now: f64, o: Observed) -> bool {
        let wanted = self.switch == Switch::Bridge && o.armed && o.commanded && o.may_take && !o.offboard;
        if !wanted || self.yielded || self.flowed(now) < PRESTREAM_S || now < self.next_at {
            return false;
        }
        self.in_flight = Some(now);
        self.next_at = now + CONFIRM_S;
        self.counts.requests += 1;
        true
    }

    /// The answer (MAV_RESULT) to a DO_SET_MODE at `now`; false when no
    /// OFFBOARD request of the bridge's is waiting for one (another
    /// DO_SET_MODE's, e.g. the loiter fallback's).
    pub fn on_ack(&mut self, now: f64, result: u8) -> bool {
        if self.in_flight.take().is_none_or(|sent| now - sent > CONFIRM_S) {
            return false;
        }
        match result {
            0 | 5 => self.next_at = now + CONFIRM_S,
            1 => {
                self.counts.busy += 1;
                self.next_at = now + RETRY_BUSY_S;
            }
            _ => {
                self.counts.refused += 1;
                self.next_at = now + RETRY_REFUSED_S;
            }
        }
        true
    }

    /// Whether the bridge yielded OFFBOARD to someone else.
    pub fn yielded(&self) -> bool {
        self.yielded
    }

    /// The counts so far.
    pub fn counts(&self) -> OffboardCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IN_LOITER: Observed = Observed {
        armed: true,
        offboard: false,
        may_take: true,
        commanded: true,
    };
    /// Commanded while the pilot flies POSCTL (not a mode to take from).
    const IN_POSCTL: Observed = Observed {
        may_take: false,
        ..IN_LOITER
    };
    /// In AUTO.LOITER without a command.
    const IDLE: Observed = Observed {
        commanded: false,
        ..IN_LOITER
    };

    /// Stream at 20 Hz from `t0` to `t1`, asking whenever due; the times asked.
    fn run(o: &mut Offboard, t0: f64, t1: f64, seen: Observed) -> Vec<f64> {
        let mut asked = Vec::new();
        let mut t = t0;
        while t < t1 {
            if o.keep_streaming(seen) {
                o.streamed(t);
            }
            if o.request_due(t, seen) {
                asked.push(t);
            }
            t += 0.05;
        }
        asked
    }

    #[test]
    fn offboard_is_asked_only_after_two_seconds_of_stream_and_again_when_busy() {
        let mut o = Offboard::new(Switch::Bridge);
        // Not commanded: nothing streams, nothing is asked.
        assert!(!o.keep_streaming(IDLE));
        assert!(run(&mut o, 0.0, 5.0, IDLE).is_empty());
        // Commanded in AUTO.LOITER: the stream first, the request 2 s later.
        let asked = run(&mut o, 10.0, 12.3, IN_LOITER);
        assert_eq!(asked.len(), 1, "{asked:?}");
        assert!((asked[0] - (10.0 + PRESTREAM_S)).abs() < 0.06, "{asked:?}");
        // TEMPORARILY_REJECTED: asked again 0.5 s later, not sooner.
        assert!(o.on_ack(12.1, 1));
        assert!(run(&mut o, 12.3, 12.55, IN_LOITER).is_empty());
        let again = run(&mut o, 12.55, 12.8, IN_LOITER);
        assert_eq!(again.len(), 1, "{again:?}");
        // Accepted: no repeat while the heartbeat catches up...
        assert!(o.on_ack(12.7, 0));
        assert!(run(&mut o, 12.8, 15.0, IN_LOITER).is_empty());
        // ...and the heartbeat says OFFBOARD: entered, nothing more asked.
        o.observe(true, false);
        let inside = Observed {
            offboard: true,
            ..IN_LOITER
        };
        assert!(!o.keep_streaming(inside), "the core streams in OFFBOARD");
        assert!(run(&mut o, 15.0, 20.0, inside).is_empty());
        let c = o.counts();
        assert_eq!((c.requests, c.busy, c.refused, c.entries), (2, 1, 0, 1));
        // An ACK nobody waits for is not ours.
        assert!(!o.on_ack(20.0, 0));
    }

    #[test]
    fn a_gap_in_the_stream_restarts_the_count_and_refusals_wait_longer() {
        let mut o = Offboard::new(Switch::Bridge);
        for k in 0..30 {
            o.streamed(f64::from(k) * 0.05);
        }
        assert!((o.flowed(1.45) - 1.45).abs() < 1e-9);
        // 0.6 s of silence: a new stream.
        o.streamed(2.05);
        assert!(o.flowed(2.05) < 1e-9);
        assert!(!o.request_due(2.05, IN_LOITER));
        let asked = run(&mut o, 2.1, 4.2, IN_LOITER);
        assert_eq!(asked.len(), 1, "{asked:?}");
        assert!(o.on_ack(asked[0] + 0.1, 2), "DENIED");
        let next = run(&mut o, 4.2, 12.0, IN_LOITER);
        assert!((next[0] - (asked[0] + 0.1 + RETRY_REFUSED_S)).abs() < 0.06, "{next:?}");
        assert_eq!(o.counts().refused, 1);
        // Unanswered: repeated after CONFIRM_S.
        assert!(
            next.len() >= 2 && (next[1] - next[0] - CONFIRM_S).abs() < 0.06,
            "{next:?}"
        );
    }

    #[test]
    fn never_from_a_mode_it_may_not_take_nor_after_the_pilot_took_over() {
        let mut o = Offboard::new(Switch::Bridge);
        // Commanded while the pilot flies POSCTL: no stream, no request.
        assert!(!o.keep_streaming(IN_POSCTL));
        assert!(run(&mut o, 0.0, 5.0, IN_POSCTL).is_empty());
        // Disarmed: nothing either.
        let disarmed = Observed {
            armed: false,
            ..IN_LOITER
        };
        assert!(run(&mut o, 5.0, 10.0, disarmed).is_empty());
        // In OFFBOARD, then out of it without the bridge asking: yielded,
        // and not asked again even from AUTO.LOITER; the stream goes on so
        // that the pilot can give control back.
        o.observe(true, false);
        o.observe(false, false);
        assert!(o.yielded());
        assert!(o.keep_streaming(IN_POSCTL));
        assert!(run(&mut o, 10.0, 20.0, IN_LOITER).is_empty());
        // The pilot switches OFFBOARD on again: the bridge has it back.
        o.observe(true, false);
        assert!(!o.yielded());
        assert_eq!((o.counts().entries, o.counts().yields), (2, 1));
    }

    #[test]
    fn after_its_own_loiter_the_bridge_keeps_offboard_available_and_takes_it_back() {
        let mut o = Offboard::new(Switch::Bridge);
        o.observe(true, false);
        // Commands lapse: the bridge orbits (AUTO.LOITER), not a yield.
        o.loiter_requested();
        o.observe(false, false);
        assert!(!o.yielded());
        // The harmless setpoint flows through the loiter; nothing is asked.
        assert!(o.keep_streaming(IDLE));
        assert!(run(&mut o, 0.0, 30.0, IDLE).is_empty());
        // Commands return: asked at once (the stream has flowed for 30 s).
        let asked = run(&mut o, 30.0, 30.2, IN_LOITER);
        assert_eq!(asked, vec![30.0]);
        assert_eq!(o.counts().yields, 0);
    }

    #[test]
    fn a_px4_failsafe_out_of_offboard_is_counted_apart_from_a_pilot() {
        let mut o = Offboard::new(Switch::Bridge);
        o.observe(true, false);
        // The stream lapsed past COM_OF_LOSS_T: PX4's failsafe leaves
        // OFFBOARD with the heartbeat CRITICAL. The bridge yields...
        o.observe(false, true);
        assert!(o.yielded());
        assert!(run(&mut o, 0.0, 10.0, IN_LOITER).is_empty());
        // ...until someone enters OFFBOARD again; then a pilot's switch.
        o.observe(true, false);
        o.observe(false, false);
        let c = o.counts();
        assert_eq!((c.entries, c.failsafes, c.yields), (2, 1, 1));
        // A failsafe flag while staying out changes no count.
        o.observe(false, true);
        assert_eq!(o.counts(), c);
    }

    #[test]
    fn under_the_pilot_switch_the_bridge_streams_and_never_asks() {
        let mut o = Offboard::new(Switch::Pilot);
        assert!(o.keep_streaming(IN_POSCTL));
        assert!(run(&mut o, 0.0, 10.0, IN_LOITER).is_empty());
        assert_eq!(o.counts().requests, 0);
    }
}
