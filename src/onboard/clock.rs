//! Aligning clocks: camera capture times and the autopilot's time.
//!
//! keepsight's `pixels.t` and `state.t` are both on the vehicle's clock;
//! the bridge takes the autopilot's boot time (`ATTITUDE.time_boot_ms`) as
//! that clock, so the station pairs each frame with the attitude the
//! autopilot measured at its capture. [`AutopilotClock`] estimates the
//! offset between the bridge's monotonic clock and autopilot time from the
//! arrival of timestamped messages: `offset = min(local_rx - t_autopilot)`
//! over the last [`WINDOW`] samples (the least-delayed message bounds the
//! offset best); a jump backwards of the autopilot's time (a reboot) starts
//! afresh. Where the autopilot answers TIMESYNC (PX4 and ArduPilot both
//! do: `tc1` is their boot time in ns), the answer of the fastest recent
//! round trip sets the offset instead: `offset = (sent + received) / 2 -
//! tc1`, which removes the one-way delay the ATTITUDE bound keeps (half the
//! round trip at most). A capture time on the bridge's clock then maps to
//! autopilot time as `local - offset`.
//!
//! Pure arithmetic over seconds: no clock of its own, no I/O.

use std::collections::VecDeque;

/// Samples kept for the offset estimate (4 s at 50 Hz).
pub const WINDOW: usize = 200;

/// TIMESYNC answers kept (16 s at 1 Hz).
pub const TIMESYNC_WINDOW: usize = 16;

/// The bridge-to-autopilot clock offset.
#[derive(Debug, Clone, Default)]
pub struct AutopilotClock {
    offsets: VecDeque<f64>,
    /// `(round trip, offset)` of the recent TIMESYNC answers, s.
    timesync: VecDeque<(f64, f64)>,
    last_autopilot_s: Option<f64>,
    resets: u64,
}

impl AutopilotClock {
    /// A message stamped `autopilot_s` (autopilot time, s) arrived at
    /// `local_s` (bridge clock, s). Non-finite values are ignored.
    pub fn observe(&mut self, autopilot_s: f64, local_s: f64) {
        if !(autopilot_s.is_finite() && local_s.is_finite()) {
            return;
        }
        if self.last_autopilot_s.is_some_and(|last| autopilot_s < last - 1.0) {
            self.offsets.clear();
            self.timesync.clear();
            self.resets += 1;
        }
        self.last_autopilot_s = Some(autopilot_s);
        if self.offsets.len() >= WINDOW {
            self.offsets.pop_front();
        }
        self.offsets.push_back(local_s - autopilot_s);
    }

    /// A TIMESYNC answer: our request stamped `request_local_s` (bridge
    /// clock) came back at `now_local_s` with the autopilot's time
    /// `autopilot_s`. Answers older than 1 s, or from a different boot than
    /// the ATTITUDE stream's, are ignored.
    pub fn observe_timesync(&mut self, request_local_s: f64, autopilot_s: f64, now_local_s: f64) {
        let rtt = now_local_s - request_local_s;
        if !(request_local_s.is_finite() && autopilot_s.is_finite() && (0.0..1.0).contains(&rtt)) {
            return;
        }
        if self
            .last_autopilot_s
            .is_some_and(|last| (autopilot_s - last).abs() > 5.0)
        {
            return;
        }
        if self.timesync.len() >= TIMESYNC_WINDOW {
            self.timesync.pop_front();
        }
        self.timesync
            .push_back((rtt, (request_local_s + now_local_s) / 2.0 - autopilot_s));
    }

    /// The TIMESYNC offset `local - autopilot` of the fastest recent round
    /// trip, seconds.
    pub fn timesync_offset(&self) -> Option<f64> {
        self.timesync
            .iter()
            .copied()
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, o)| o)
    }

    /// The offset `local - autopilot`, seconds, or `None` before any sample:
    /// TIMESYNC's where it answers, else the least-delayed ATTITUDE's.
    pub fn offset(&self) -> Option<f64> {
        self.timesync_offset()
            .or_else(|| self.offsets.iter().copied().reduce(f64::min))
    }

    /// Autopilot time of the bridge-clock instant `local_s`, seconds.
    pub fn to_autopilot(&self, local_s: f64) -> Option<f64> {
        self.offset().map(|o| local_s - o)
    }

    /// How often the autopilot's clock restarted.
    pub fn resets(&self) -> u64 {
        self.resets
    }
}

/// A detector capture time on the bridge clock, s: from a Unix capture time
/// `capture_unix_s`, the Unix time `now_unix_s` and the bridge time
/// `now_local_s` read together.
pub fn local_from_unix(capture_unix_s: f64, now_unix_s: f64, now_local_s: f64) -> f64 {
    now_local_s - (now_unix_s - capture_unix_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_least_delayed_message_sets_the_offset() {
        let mut c = AutopilotClock::default();
        assert!(c.to_autopilot(1.0).is_none());
        // Autopilot booted 100 s before the bridge's clock origin... in
        // reverse: autopilot time = local + 100, delays 2-10 ms.
        for k in 0..50 {
            let ap = 100.0 + f64::from(k) * 0.02;
            let delay = 0.002 + 0.008 * f64::from(k % 5) / 4.0;
            c.observe(ap, ap - 100.0 + delay);
        }
        let t = c.to_autopilot(0.5).unwrap();
        assert!((t - 100.498).abs() < 1e-9, "{t}");
        // A reboot: the autopilot restarts from 0.
        c.observe(0.0, 1.5);
        assert_eq!(c.resets(), 1);
        assert!((c.to_autopilot(1.6).unwrap() - 0.1).abs() < 1e-12);
        c.observe(f64::NAN, 1.7);
        assert!((c.offset().unwrap() - 1.5).abs() < 1e-12);
    }

    #[test]
    fn timesync_removes_the_one_way_delay() {
        let mut c = AutopilotClock::default();
        // Autopilot time = local + 100; every ATTITUDE arrives 4 ms late.
        for k in 0..50 {
            let ap = 100.0 + f64::from(k) * 0.02;
            c.observe(ap, ap - 100.0 + 0.004);
        }
        assert!((c.offset().unwrap() + 99.996).abs() < 1e-9);
        // Round trips of 10 ms and 2 ms, symmetric: the 2 ms one wins and
        // gives the true offset.
        c.observe_timesync(1.000, 101.005, 1.010);
        c.observe_timesync(2.000, 102.001, 2.002);
        assert!((c.offset().unwrap() + 100.0).abs() < 1e-9, "{:?}", c.offset());
        // Garbage and stale answers change nothing.
        c.observe_timesync(3.0, f64::NAN, 3.001);
        c.observe_timesync(1.0, 104.0, 4.0);
        assert!((c.offset().unwrap() + 100.0).abs() < 1e-9);
        // A reboot forgets the TIMESYNC answers too.
        c.observe(0.0, 5.0);
        assert!((c.offset().unwrap() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn unix_captures_map_onto_the_bridge_clock() {
        // Captured 80 ms before now.
        let l = local_from_unix(1_765_600_000.0, 1_765_600_000.08, 12.0);
        assert!((l - 11.92).abs() < 1e-6);
    }
}
