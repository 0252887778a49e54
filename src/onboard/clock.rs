//! Aligning clocks: camera capture times and the autopilot's time.
//!
//! keepsight's `pixels.t` and `state.t` are both on the vehicle's clock;
//! the bridge takes the autopilot's boot time (`ATTITUDE.time_boot_ms`) as
//! that clock, so the station pairs each frame with the attitude the
//! autopilot measured at its capture. [`AutopilotClock`] models autopilot
//! time as a line of the bridge's monotonic clock, `autopilot = a + K *
//! local`, fitted from the arrival of timestamped messages. A real
//! autopilot's K is 1 within its crystal's tolerance; a lockstep simulator's
//! is its real-time factor (PX4's SIH lags on a loaded machine, a SITL at
//! speed-up 3 runs at K = 3), and any one offset drifts away from it by
//! `K - 1` seconds per second.
//!
//! - The rate K is the slope of the upper envelope of `(local, autopilot)`
//!   over the last [`WINDOW_S`] seconds: the least-delayed sample of each
//!   half of the window (a message can arrive late, never early), refined
//!   twice; it is fitted once the window spans [`MIN_SPAN_S`], bounded to
//!   [`RATE_MIN`]..[`RATE_MAX`], and 1 before.
//! - The intercept `a` is the least-delayed sample of the last
//!   [`RECENT_S`]: a rate that changes within the window moves the line's
//!   slope, not where it passes now.
//! - Where the autopilot answers TIMESYNC (PX4 and ArduPilot both do: `tc1`
//!   is their boot time in ns), the answer of the fastest round trip of the
//!   last [`TIMESYNC_KEEP_S`] measures what the least-delayed ATTITUDE still carries, its one-way
//!   delay (`(sent + received) / 2` against `tc1`, at most half the round
//!   trip), and that delay is added to the intercept. A delay, unlike an
//!   offset, does not go stale when the rate changes.
//! - A jump starts afresh: the autopilot's time going back (a reboot,
//!   [`AutopilotClock::resets`]), a sample more than [`JUMP_S`] ahead of
//!   the line (a message cannot arrive before it was stamped), or the
//!   recent samples all more than [`JUMP_S`] behind it (a simulator paused;
//!   [`AutopilotClock::jumps`]). One late burst (a bridge stalled) is only
//!   delay and moves nothing. The rate fitted before is kept until the
//!   window spans [`MIN_SPAN_S`] again.
//!
//! A capture time on the bridge's clock then maps to autopilot time as
//! `a + K * local`. Pure arithmetic over seconds: no clock of its own, no I/O.

use std::collections::VecDeque;

/// Seconds of samples the rate is fitted over.
pub const WINDOW_S: f64 = 6.0;

/// The most samples kept (6 s at 100 Hz, with room).
pub const MAX_SAMPLES: usize = 1000;

/// The window must span this long (bridge seconds) before the rate is
/// fitted; the rate before is 1 (or the one fitted before a jump).
pub const MIN_SPAN_S: f64 = 2.0;

/// The intercept is the least-delayed sample of this many last seconds.
pub const RECENT_S: f64 = 0.25;

/// The least rate believed, autopilot seconds per bridge second.
pub const RATE_MIN: f64 = 0.05;

/// The greatest rate believed (the SITL speed-ups the tests use reach 20).
pub const RATE_MAX: f64 = 20.0;

/// A sample this far off the line (autopilot seconds) is a jump.
pub const JUMP_S: f64 = 1.0;

/// TIMESYNC answers are used for this many bridge seconds: the delay they
/// measure is against the line of their time.
pub const TIMESYNC_KEEP_S: f64 = 4.0;

/// TIMESYNC answers kept at most.
const TIMESYNC_MAX: usize = 64;

/// The rate is fitted again after this many bridge seconds.
const REFIT_S: f64 = 0.25;

/// One sample: bridge time, autopilot time, seconds.
#[derive(Debug, Clone, Copy)]
struct Sample {
    local: f64,
    autopilot: f64,
}

/// The bridge-to-autopilot clock model (see the module docs).
#[derive(Debug, Clone)]
pub struct AutopilotClock {
    samples: VecDeque<Sample>,
    /// `(arrival, round trip, one-way delay of the attitude stream)` of the
    /// recent TIMESYNC answers, s (arrival on the bridge's clock, the delay
    /// in autopilot seconds).
    timesync: VecDeque<(f64, f64, f64)>,
    rate: f64,
    /// Where the rate was last fitted, bridge seconds.
    fitted_at: Option<f64>,
    /// The least-delayed attitude's intercept, autopilot seconds.
    intercept: Option<f64>,
    last_autopilot_s: Option<f64>,
    resets: u64,
    jumps: u64,
}

impl Default for AutopilotClock {
    fn default() -> Self {
        Self {
            samples: VecDeque::new(),
            timesync: VecDeque::new(),
            rate: 1.0,
            fitted_at: None,
            intercept: None,
            last_autopilot_s: None,
            resets: 0,
            jumps: 0,
        }
    }
}

impl AutopilotClock {
    /// A message stamped `autopilot_s` (autopilot time, s) arrived at
    /// `local_s` (bridge clock, s). Non-finite values are ignored.
    pub fn observe(&mut self, autopilot_s: f64, local_s: f64) {
        if !(autopilot_s.is_finite() && local_s.is_finite()) {
            return;
        }
        if self.last_autopilot_s.is_some_and(|last| autopilot_s < last - JUMP_S) {
            self.restart();
            self.resets += 1;
        } else if self.line(local_s).is_some_and(|model| autopilot_s > model + JUMP_S) {
            // A message cannot arrive before it was stamped: the
            // autopilot's time leapt forward.
            self.restart();
            self.jumps += 1;
        }
        self.last_autopilot_s = Some(autopilot_s);
        while self.samples.len() >= MAX_SAMPLES || self.samples.front().is_some_and(|s| s.local < local_s - WINDOW_S) {
            self.samples.pop_front();
        }
        self.samples.push_back(Sample {
            local: local_s,
            autopilot: autopilot_s,
        });
        if let (Some(new), Some(old)) = (self.recent_intercept(local_s), self.intercept)
            && (new - old).abs() > JUMP_S
        {
            // Every recent sample fell that far behind the line: the
            // autopilot's time stood still (a simulator paused) or slowed
            // sharply. The older samples describe another line.
            self.samples.retain(|s| s.local >= local_s - RECENT_S);
            self.timesync.clear();
            self.fitted_at = None;
            self.jumps += 1;
        }
        if self.fitted_at.is_none_or(|at| local_s - at >= REFIT_S || local_s < at) {
            self.fitted_at = Some(local_s);
            if let Some(rate) = fit_rate(&self.samples, self.rate) {
                self.rate = rate;
            }
        }
        self.intercept = self.recent_intercept(local_s);
    }

    /// The least-delayed intercept of the samples of the last [`RECENT_S`]
    /// before `local_s`, at the current rate.
    fn recent_intercept(&self, local_s: f64) -> Option<f64> {
        envelope(
            self.samples.iter().rev().take_while(|s| s.local >= local_s - RECENT_S),
            self.rate,
        )
    }

    /// Forget the samples and the TIMESYNC answers; keep the rate.
    fn restart(&mut self) {
        self.samples.clear();
        self.timesync.clear();
        self.intercept = None;
        self.fitted_at = None;
    }

    /// The attitude stream's line at `local_s`, without the TIMESYNC delay.
    fn line(&self, local_s: f64) -> Option<f64> {
        self.intercept.map(|a| a + self.rate * local_s)
    }

    /// A TIMESYNC answer: our request stamped `request_local_s` (bridge
    /// clock) came back at `now_local_s` with the autopilot's time
    /// `autopilot_s`. Answers with a round trip of 1 s or more, from a
    /// different boot than the ATTITUDE stream's, or before any ATTITUDE
    /// are ignored.
    pub fn observe_timesync(&mut self, request_local_s: f64, autopilot_s: f64, now_local_s: f64) {
        let rtt = now_local_s - request_local_s;
        if !(request_local_s.is_finite() && autopilot_s.is_finite() && (0.0..1.0).contains(&rtt)) {
            return;
        }
        let mid = (request_local_s + now_local_s) / 2.0;
        let Some(line) = self.line(mid) else { return };
        if (autopilot_s - line).abs() > JUMP_S {
            return;
        }
        // The attitude line runs late by the stream's one-way delay.
        let delay = autopilot_s - line;
        while self.timesync.len() >= TIMESYNC_MAX
            || self
                .timesync
                .front()
                .is_some_and(|a| a.0 < now_local_s - TIMESYNC_KEEP_S)
        {
            self.timesync.pop_front();
        }
        self.timesync.push_back((now_local_s, rtt, delay));
    }

    /// The one-way delay of the attitude stream that the fastest TIMESYNC
    /// round trip of the last [`TIMESYNC_KEEP_S`] measured, autopilot
    /// seconds.
    pub fn timesync_delay(&self) -> Option<f64> {
        let newest = self.timesync.back()?.0;
        self.timesync
            .iter()
            .filter(|a| a.0 >= newest - TIMESYNC_KEEP_S)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|a| a.2)
    }

    /// Autopilot seconds per bridge second (1 until fitted).
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Autopilot time of the bridge-clock instant `local_s`, seconds, or
    /// `None` before any sample.
    pub fn to_autopilot(&self, local_s: f64) -> Option<f64> {
        self.line(local_s).map(|t| t + self.timesync_delay().unwrap_or(0.0))
    }

    /// How often the autopilot's clock restarted (went back by more than
    /// [`JUMP_S`]).
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// How often a sample was more than [`JUMP_S`] off the fitted line.
    pub fn jumps(&self) -> u64 {
        self.jumps
    }
}

/// The intercept of the upper envelope of `samples` at slope `rate`: the
/// least-delayed sample's `autopilot - rate * local`.
fn envelope<'a>(samples: impl Iterator<Item = &'a Sample>, rate: f64) -> Option<f64> {
    samples.map(|s| s.autopilot - rate * s.local).reduce(f64::max)
}

/// The least-delayed sample of those with `local` in `range`, at `rate`.
fn best(samples: &VecDeque<Sample>, range: std::ops::Range<f64>, rate: f64) -> Option<Sample> {
    samples
        .iter()
        .filter(|s| range.contains(&s.local))
        .copied()
        .max_by(|a, b| (a.autopilot - rate * a.local).total_cmp(&(b.autopilot - rate * b.local)))
}

/// The slope of the upper envelope of `samples` (the chord between the
/// least-delayed sample of each half, refined twice from `prior`), within
/// [`RATE_MIN`]..[`RATE_MAX`]; `None` while they span less than
/// [`MIN_SPAN_S`].
fn fit_rate(samples: &VecDeque<Sample>, prior: f64) -> Option<f64> {
    let (first, last) = (samples.front()?.local, samples.back()?.local);
    if last - first < MIN_SPAN_S {
        return None;
    }
    let mid = (first + last) / 2.0;
    let mut rate = prior;
    for _ in 0..3 {
        let (a, b) = (best(samples, first..mid, rate)?, best(samples, mid..last + 1.0, rate)?);
        if b.local - a.local < MIN_SPAN_S / 4.0 {
            break;
        }
        rate = ((b.autopilot - a.autopilot) / (b.local - a.local)).clamp(RATE_MIN, RATE_MAX);
    }
    rate.is_finite().then_some(rate)
}

/// A detector capture time on the bridge clock, s: from a Unix capture time
/// `capture_unix_s`, the Unix time `now_unix_s` and the bridge time
/// `now_local_s` read together.
pub fn local_from_unix(capture_unix_s: f64, now_unix_s: f64, now_local_s: f64) -> f64 {
    now_local_s - (now_unix_s - capture_unix_s)
}

/// Rates this close to 1 are a real autopilot's crystal and the clock
/// model's noise: the control clock is then the bridge's own.
pub const PACE_SNAP: f64 = 0.05;

/// A change of the autopilot's rate smaller than this share leaves the
/// control clock's pace as it is.
pub const PACE_HYSTERESIS: f64 = 0.02;

/// The bridge's control clock: seconds that pass at the autopilot's pace.
///
/// A station command's validity, the loss-of-command grace and the
/// setpoint stream's period are about the aircraft's flight, so they run on
/// the autopilot's time, not the companion computer's: a simulator at
/// speed-up 3 flies a 0.5 s validity in 0.5 of its seconds (1/6 s of wall
/// time) and gets its setpoints at the configured rate of its own seconds.
/// The pace is [`AutopilotClock::rate`], snapped to exactly 1 within
/// [`PACE_SNAP`] (a real autopilot), and changed only when the rate moves
/// by more than [`PACE_HYSTERESIS`]; every change starts a new segment
/// from the current reading, so the clock is continuous and never goes
/// back. Pure arithmetic over bridge seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pace {
    /// Where the current segment starts: bridge seconds and control seconds.
    from_local: f64,
    from: f64,
    /// Control seconds per bridge second.
    rate: f64,
}

impl Default for Pace {
    fn default() -> Self {
        Self {
            from_local: 0.0,
            from: 0.0,
            rate: 1.0,
        }
    }
}

impl Pace {
    /// Control seconds at bridge second `local_s`.
    pub fn at(&self, local_s: f64) -> f64 {
        self.from + (local_s - self.from_local) * self.rate
    }

    /// The bridge second at which the control clock reads `t`.
    pub fn local_of(&self, t: f64) -> f64 {
        self.from_local + (t - self.from) / self.rate
    }

    /// Control seconds per bridge second.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Follow the autopilot's `rate` (autopilot seconds per bridge second)
    /// from bridge second `local_s` on. A rate that is not finite or not
    /// positive is ignored.
    pub fn follow(&mut self, local_s: f64, rate: f64) {
        if !(rate.is_finite() && rate > 0.0) {
            return;
        }
        let rate = if (rate - 1.0).abs() <= PACE_SNAP { 1.0 } else { rate };
        if (rate - self.rate).abs() > PACE_HYSTERESIS * self.rate {
            self.from = self.at(local_s);
            self.from_local = local_s;
            self.rate = rate;
        }
    }
}

#[cfg(test)]
mod tests;
