//! The vehicle's failsafe timer and its loiter decision, as one small state
//! machine over plain numbers, the same for every vehicle (the simulated
//! vehicle, the bench's vehicles, the onboard bridge):
//!
//! - a command applied at the gate ([`super::gate`]) is in force until its
//!   `valid_until` (the vehicle's clock, seconds; in force while
//!   `now < valid_until`, the gate's own rule); a vehicle may also start
//!   with a grace period, in force as if a command were (the simulated and
//!   bench vehicles fly straight that long before their failsafe);
//! - while one is in force and the host is in control (the onboard bridge:
//!   armed and in the command mode; a simulated vehicle always), the
//!   decision is [`Decision::Stream`]: the command's setpoints go out;
//! - when it lapses, a failsafe episode begins (counted, flagged in
//!   `state.failsafe`) and one loiter request goes out, the first time the
//!   host is in control during the episode; a fresh command ends the
//!   episode;
//! - before any command (and without a grace period), or out of control,
//!   nothing is sent: the pilot or the autopilot has the aircraft.
//!
//! [`Failsafe::next_deadline`] says when the decision changes by itself
//! (the lapse), so a host sleeps until then instead of ticking. Pure: the
//! caller passes the clock; no I/O.

/// What the vehicle does now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// A command is in force and the host is in control: its setpoints go out.
    Stream,
    /// Send nothing.
    Hold,
    /// Send nothing but one loiter request: a failsafe episode just began
    /// (or the host just regained control in one).
    RequestLoiter,
}

/// The failsafe timer (see the module docs). Times are seconds on the
/// vehicle's clock.
#[derive(Debug, Clone, Default)]
pub struct Failsafe {
    /// When the command (or the grace period) in force lapses; `None`
    /// before any.
    valid_until: Option<f64>,
    /// When the current episode began.
    since: Option<f64>,
    loiter_sent: bool,
    entries: u64,
    loiter_requests: u64,
    /// Seconds spent in closed episodes.
    closed_s: f64,
}

impl Failsafe {
    /// A timer with no command yet; with `grace_until`, the vehicle counts
    /// as commanded until then.
    pub fn new(grace_until: Option<f64>) -> Self {
        Self {
            valid_until: grace_until.filter(|g| g.is_finite()),
            ..Self::default()
        }
    }

    /// A command applied at `now` is in force until `valid_until`; it ends
    /// the current episode. Returns whether an episode ended.
    pub fn on_command(&mut self, now: f64, valid_until: f64) -> bool {
        self.valid_until = Some(valid_until);
        self.loiter_sent = false;
        match self.since.take() {
            Some(since) => {
                self.closed_s += (now - since).max(0.0);
                true
            }
            None => false,
        }
    }

    /// Whether a command (or the grace period) is in force at `now`.
    pub fn command_valid(&self, now: f64) -> bool {
        self.valid_until.is_some_and(|u| now < u)
    }

    /// The decision at `now` for a host that is (or not) `in_control`;
    /// opens the episode when the command has just lapsed.
    pub fn decide(&mut self, now: f64, in_control: bool) -> Decision {
        if self.command_valid(now) {
            return if in_control { Decision::Stream } else { Decision::Hold };
        }
        if self.valid_until.is_none() {
            return Decision::Hold;
        }
        if self.since.is_none() {
            self.since = Some(now);
            self.entries += 1;
        }
        if !self.loiter_sent && in_control {
            self.loiter_sent = true;
            self.loiter_requests += 1;
            return Decision::RequestLoiter;
        }
        Decision::Hold
    }

    /// True from a command's lapse until the next command: the failsafe
    /// (the requested loiter) flies the aircraft.
    pub fn active(&self, now: f64) -> bool {
        self.valid_until.is_some() && !self.command_valid(now)
    }

    /// When the decision next changes by itself: the lapse of the command
    /// in force, if one is and no episode is open yet.
    pub fn next_deadline(&self) -> Option<f64> {
        self.valid_until.filter(|_| self.since.is_none())
    }

    /// Episodes begun so far.
    pub fn entries(&self) -> u64 {
        self.entries
    }

    /// Loiter requests so far (at most one per episode).
    pub fn loiter_requests(&self) -> u64 {
        self.loiter_requests
    }

    /// Seconds spent in episodes up to `now`, the open one included.
    pub fn seconds(&self, now: f64) -> f64 {
        self.closed_s + self.since.map_or(0.0, |s| (now - s).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_setpoint_unless_in_control_and_commanded() {
        let mut s = Failsafe::new(None);
        assert_eq!(s.decide(0.0, true), Decision::Hold, "no command yet");
        assert!(!s.active(0.0) && s.next_deadline().is_none());
        s.on_command(1.0, 1.5);
        assert_eq!(s.decide(1.1, false), Decision::Hold, "out of control");
        assert_eq!(s.decide(1.2, true), Decision::Stream);
        assert_eq!(s.decide(1.499, true), Decision::Stream, "in force until 1.5 s");
        assert_eq!(s.next_deadline(), Some(1.5));
        assert_eq!(s.decide(1.5, true), Decision::RequestLoiter, "lapsed at 1.5 s");
        assert_eq!(s.next_deadline(), None, "nothing more is due by itself");
    }

    #[test]
    fn one_loiter_request_per_episode_and_its_time_counted() {
        let mut s = Failsafe::new(None);
        s.on_command(0.0, 0.5);
        assert_eq!(s.decide(0.4, true), Decision::Stream);
        assert!(!s.active(0.4));
        assert_eq!(s.decide(0.55, true), Decision::RequestLoiter);
        assert!(s.active(0.55));
        for k in 0..20 {
            assert_eq!(s.decide(0.6 + f64::from(k) * 0.05, true), Decision::Hold);
        }
        assert_eq!((s.entries(), s.loiter_requests()), (1, 1));
        // A fresh command ends the episode (1.45 s long); a second loss is a second one.
        assert!(s.on_command(2.0, 2.5));
        assert!((s.seconds(2.0) - 1.45).abs() < 1e-12);
        assert_eq!(s.decide(2.1, true), Decision::Stream);
        assert_eq!(s.decide(2.6, true), Decision::RequestLoiter);
        assert_eq!((s.entries(), s.loiter_requests()), (2, 2));
        assert!((s.seconds(3.0) - 1.85).abs() < 1e-12, "the open episode counts");
        // A lapse out of control opens the episode but asks nothing until
        // the host is in control again.
        let mut d = Failsafe::new(None);
        d.on_command(0.0, 0.1);
        assert_eq!(d.decide(0.5, false), Decision::Hold);
        assert_eq!((d.entries(), d.loiter_requests()), (1, 0));
        assert_eq!(d.decide(0.6, true), Decision::RequestLoiter);
        assert_eq!(d.decide(0.7, true), Decision::Hold);
    }

    #[test]
    fn a_grace_period_counts_as_a_command() {
        let mut s = Failsafe::new(Some(1.0));
        assert_eq!(s.decide(0.5, true), Decision::Stream);
        assert_eq!(s.next_deadline(), Some(1.0));
        assert_eq!(s.decide(1.0, true), Decision::RequestLoiter);
        assert!(s.active(1.2));
        assert!(!Failsafe::new(Some(f64::NAN)).active(5.0), "no grace from garbage");
    }
}
