//! The bridge's safety rules, as one small state machine over plain numbers:
//!
//! - setpoints go out only while the autopilot is armed, in the configured
//!   mode, and a station `cmd` is valid (it arrived less than its `valid_ms`
//!   ago, on the bridge's clock);
//! - when the last valid command expires while the bridge was in control
//!   (armed, in the mode), streaming stops and one loiter request goes out:
//!   once per timeout episode; a fresh command ends the episode;
//! - disarmed or in another mode, nothing is sent: the pilot or the
//!   autopilot has the aircraft.
//!
//! The autopilots' mode numbers live in [`super::autopilot`].
//! Pure logic: no clock of its own, no I/O.

/// What the bridge does on this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Stream the current setpoints.
    Stream,
    /// Send nothing.
    Hold,
    /// Send nothing but one loiter request: the command just expired.
    RequestLoiter,
}

/// The timeout state: when the last command stops being valid, and whether
/// this episode's loiter request went out. Times are seconds on the
/// bridge's monotonic clock.
#[derive(Debug, Clone, Default)]
pub struct Safety {
    valid_until: Option<f64>,
    loiter_sent: bool,
    loiter_requests: u64,
}

impl Safety {
    /// A command arrived at `now_s`, valid for `valid_ms` milliseconds.
    pub fn on_command(&mut self, now_s: f64, valid_ms: u32) {
        self.valid_until = Some(now_s + f64::from(valid_ms) / 1000.0);
        self.loiter_sent = false;
    }

    /// Whether a command is valid at `now_s`.
    pub fn command_valid(&self, now_s: f64) -> bool {
        self.valid_until.is_some_and(|u| now_s <= u)
    }

    /// The decision at `now_s` for an autopilot that is (or not) `armed`
    /// and in the configured mode (`in_mode`).
    pub fn decide(&mut self, now_s: f64, armed: bool, in_mode: bool) -> Decision {
        let in_control = armed && in_mode;
        if self.command_valid(now_s) {
            return if in_control { Decision::Stream } else { Decision::Hold };
        }
        if self.valid_until.is_some() && !self.loiter_sent && in_control {
            self.loiter_sent = true;
            self.loiter_requests += 1;
            return Decision::RequestLoiter;
        }
        Decision::Hold
    }

    /// True from a command's expiry until the next command: the autopilot's
    /// own failsafe (the requested loiter) flies the aircraft.
    pub fn failsafe(&self, now_s: f64) -> bool {
        self.valid_until.is_some() && !self.command_valid(now_s)
    }

    /// Loiter requests so far.
    pub fn loiter_requests(&self) -> u64 {
        self.loiter_requests
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_setpoint_unless_armed_in_mode_and_commanded() {
        let mut s = Safety::default();
        assert_eq!(s.decide(0.0, true, true), Decision::Hold, "no command yet");
        s.on_command(1.0, 500);
        assert_eq!(s.decide(1.1, false, true), Decision::Hold, "disarmed");
        assert_eq!(s.decide(1.1, true, false), Decision::Hold, "wrong mode");
        assert_eq!(s.decide(1.2, true, true), Decision::Stream);
        assert_eq!(s.decide(1.5, true, true), Decision::Stream, "valid up to 1.5 s");
    }

    #[test]
    fn one_loiter_request_per_timeout_episode() {
        let mut s = Safety::default();
        s.on_command(0.0, 500);
        assert_eq!(s.decide(0.4, true, true), Decision::Stream);
        assert!(!s.failsafe(0.4));
        assert_eq!(s.decide(0.55, true, true), Decision::RequestLoiter);
        assert!(s.failsafe(0.55));
        for k in 0..20 {
            assert_eq!(s.decide(0.6 + f64::from(k) * 0.05, true, true), Decision::Hold);
        }
        assert_eq!(s.loiter_requests(), 1);
        // Fresh commands resume streaming, and a second loss is a second episode.
        s.on_command(2.0, 500);
        assert_eq!(s.decide(2.1, true, true), Decision::Stream);
        assert_eq!(s.decide(2.6, true, true), Decision::RequestLoiter);
        assert_eq!(s.loiter_requests(), 2);
        // Expiry while disarmed asks for nothing: the pilot has the aircraft.
        let mut d = Safety::default();
        d.on_command(0.0, 100);
        assert_eq!(d.decide(0.5, false, true), Decision::Hold);
        assert_eq!(d.loiter_requests(), 0);
    }
}
