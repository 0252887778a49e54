//! Gimbal protocol v2 arbitration, as one small state machine over plain
//! numbers (the MAVLink gimbal protocol v2, mavlink.io
//! `services/gimbal_v2.md`: a gimbal manager acts for the component that
//! holds primary control; MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE asks for it,
//! GIMBAL_MANAGER_STATUS says who holds it):
//!
//! - the bridge asks for primary control (at most once a second) only while
//!   nobody holds it, or while the manager has not said yet (then every 3 s):
//!   it never takes the gimbal from another controller;
//! - it streams rates only while GIMBAL_MANAGER_STATUS names it;
//! - when another component (a GCS operator in QGroundControl) holds it, the
//!   bridge yields: no setpoint, `state.gimbal_control = "yielded"`; once
//!   nobody holds it again it asks again (`reclaim`), or stays `released`.
//!
//! Without the handshake (`gimbal.handshake = false`) the bridge streams
//! unconditionally (`unmanaged`).
//!
//! The mount's joint limits ([`LimitsRequests`]): the bridge asks for
//! GIMBAL_MANAGER_INFORMATION (ArduPilot sends it only when asked) until it
//! comes. Pure logic: no clock, no I/O.

/// Who holds the gimbal, as the bridge reports it in `state.gimbal_control`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// No handshake configured: the bridge streams without asking.
    Unmanaged,
    /// Asked (or about to ask); not yet confirmed by GIMBAL_MANAGER_STATUS.
    Requested,
    /// GIMBAL_MANAGER_STATUS names this bridge: it streams.
    Held,
    /// Another component holds primary control: the bridge sends nothing.
    Yielded {
        /// Its system id.
        system: u8,
        /// Its component id.
        component: u8,
    },
    /// Nobody holds it after another controller let go, and `reclaim` is off.
    Released,
}

impl Control {
    /// The `state.gimbal_control` value (docs/PROTOCOL.md).
    pub fn label(self) -> &'static str {
        match self {
            Self::Unmanaged => "unmanaged",
            Self::Requested => "requested",
            Self::Held => "held",
            Self::Yielded { .. } => "yielded",
            Self::Released => "released",
        }
    }
}

/// Seconds between requests while nobody holds the gimbal.
const REQUEST_PERIOD_S: f64 = 1.0;
/// Seconds between requests while the manager has not reported yet.
const BLIND_REQUEST_PERIOD_S: f64 = 3.0;

/// The arbitration state of one gimbal.
#[derive(Debug, Clone)]
pub struct Arbiter {
    handshake: bool,
    reclaim: bool,
    us: (u8, u8),
    primary: Option<(u8, u8)>,
    yielded_once: bool,
    last_request: Option<f64>,
    requests: u64,
    yields: u64,
}

impl Arbiter {
    /// The arbiter for the bridge `(system, component)`.
    pub fn new(handshake: bool, reclaim: bool, us: (u8, u8)) -> Self {
        Self {
            handshake,
            reclaim,
            us,
            primary: None,
            yielded_once: false,
            last_request: None,
            requests: 0,
            yields: 0,
        }
    }

    /// GIMBAL_MANAGER_STATUS named `(system, component)` as primary control
    /// (`(0, 0)`: nobody). Returns the new state when it changed.
    pub fn on_status(&mut self, primary: (u8, u8)) -> Option<Control> {
        let before = self.control();
        if primary != self.us && primary != (0, 0) && self.primary != Some(primary) {
            self.yields += 1;
            self.yielded_once = true;
        }
        self.primary = Some(primary);
        let after = self.control();
        (after != before).then_some(after)
    }

    /// The state now.
    pub fn control(&self) -> Control {
        if !self.handshake {
            return Control::Unmanaged;
        }
        match self.primary {
            Some(p) if p == self.us => Control::Held,
            Some((0, 0)) if self.yielded_once && !self.reclaim => Control::Released,
            Some((0, 0)) | None => Control::Requested,
            Some((system, component)) => Control::Yielded { system, component },
        }
    }

    /// Whether rate setpoints may go out.
    pub fn may_stream(&self) -> bool {
        matches!(self.control(), Control::Unmanaged | Control::Held)
    }

    /// Whether to send MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE now (`now_s`,
    /// seconds); counts the request when it says yes.
    pub fn request_due(&mut self, now_s: f64) -> bool {
        if self.control() != Control::Requested {
            return false;
        }
        let period = if self.primary.is_some() {
            REQUEST_PERIOD_S
        } else {
            BLIND_REQUEST_PERIOD_S
        };
        if self.last_request.is_some_and(|t| now_s - t < period) {
            return false;
        }
        self.last_request = Some(now_s);
        self.requests += 1;
        true
    }

    /// Configure requests sent so far.
    pub fn requests(&self) -> u64 {
        self.requests
    }

    /// Times another controller took the gimbal.
    pub fn yields(&self) -> u64 {
        self.yields
    }
}

/// Seconds between GIMBAL_MANAGER_INFORMATION requests, the first few.
const LIMITS_PERIOD_S: f64 = 2.0;
/// Requests at [`LIMITS_PERIOD_S`] before they slow down.
const LIMITS_FAST_REQUESTS: u64 = 5;
/// Seconds between requests after those.
const LIMITS_SLOW_PERIOD_S: f64 = 10.0;

/// When to ask for the mount's GIMBAL_MANAGER_INFORMATION (its joint
/// limits): at once, every 2 s for five requests, then every 10 s, until
/// one arrives (a lost request or answer on a lossy link is asked again; a
/// mount that never answers costs a command every 10 s).
#[derive(Debug, Clone, Default)]
pub struct LimitsRequests {
    last: Option<f64>,
    requests: u64,
    received: bool,
}

impl LimitsRequests {
    /// Whether to ask now (`now_s`, seconds); counts the request when it
    /// says yes.
    pub fn due(&mut self, now_s: f64) -> bool {
        let period = if self.requests < LIMITS_FAST_REQUESTS {
            LIMITS_PERIOD_S
        } else {
            LIMITS_SLOW_PERIOD_S
        };
        if self.received || self.last.is_some_and(|t| now_s - t < period) {
            return false;
        }
        self.last = Some(now_s);
        self.requests += 1;
        true
    }

    /// The limits arrived: no more requests.
    pub fn received(&mut self) {
        self.received = true;
    }

    /// Requests sent.
    pub fn requests(&self) -> u64 {
        self.requests
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limits_are_asked_for_until_they_come() {
        let mut r = LimitsRequests::default();
        assert!(r.due(0.0), "at once");
        assert!(!r.due(1.9) && r.due(2.0), "every 2 s");
        let asked: Vec<f64> = (1..=400).map(|k| f64::from(k) / 10.0).filter(|&t| r.due(t)).collect();
        // 0 and 2 above, then 4, 6 and 8; every 10 s after the fifth.
        assert_eq!(r.requests(), 8, "{asked:?}");
        assert!(
            (asked[2] - 8.0).abs() < 1e-9 && (asked[3] - 18.0).abs() < 1e-9,
            "{asked:?}"
        );
        r.received();
        assert!(!r.due(100.0), "not once they came");
        assert_eq!(r.requests(), 8);
    }

    #[test]
    fn streams_only_once_the_manager_names_the_bridge() {
        let mut a = Arbiter::new(true, true, (1, 191));
        assert_eq!(a.control(), Control::Requested);
        assert!(!a.may_stream());
        assert!(a.request_due(0.0));
        assert!(!a.request_due(1.0), "blind requests every 3 s");
        assert!(a.request_due(3.0));
        assert_eq!(a.on_status((0, 0)), None, "still requested");
        assert!(!a.request_due(3.5) && a.request_due(4.0), "then every second");
        assert_eq!(a.on_status((1, 191)), Some(Control::Held));
        assert!(a.may_stream() && !a.request_due(10.0));
        assert_eq!(a.requests(), 3);
    }

    #[test]
    fn yields_to_a_gcs_and_never_takes_the_gimbal_from_it() {
        let mut a = Arbiter::new(true, true, (1, 191));
        a.on_status((1, 191));
        assert_eq!(
            a.on_status((255, 190)),
            Some(Control::Yielded {
                system: 255,
                component: 190
            })
        );
        assert!(!a.may_stream());
        for k in 0..10 {
            assert!(!a.request_due(f64::from(k)), "no request while another holds it");
        }
        assert_eq!(a.control().label(), "yielded");
        assert_eq!(a.yields(), 1);
        // The GCS lets go: the bridge asks again.
        assert_eq!(a.on_status((0, 0)), Some(Control::Requested));
        assert!(a.request_due(20.0));
        // Without reclaim it stays released.
        let mut b = Arbiter::new(true, false, (1, 191));
        b.on_status((255, 190));
        assert_eq!(b.on_status((0, 0)), Some(Control::Released));
        assert!(!b.request_due(100.0) && !b.may_stream());
        // Without the handshake the bridge streams and never asks.
        let mut c = Arbiter::new(false, true, (1, 191));
        assert!(c.may_stream() && !c.request_due(0.0));
        assert_eq!(c.control().label(), "unmanaged");
    }
}
