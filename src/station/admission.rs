//! Who becomes a vehicle: an id the station has not seen costs it nothing
//! (no task, no row, no recording, no command slot) until it has shown it
//! is alive for a while, and vehicles are admitted at a bounded rate, so a
//! flood of valid messages on fresh ids cannot take the station's CPU,
//! memory or slots from the vehicles that fly.
//!
//! An id is a *candidate* from its first valid message or liveliness token.
//! It is admitted when its token is present, or after [`ADMIT_MESSAGES`]
//! valid messages spanning at least [`ADMIT_SPAN`], and only while the
//! admission bucket has room ([`ADMIT_BURST`] at once, [`ADMIT_PER_S`] a
//! second after that). Candidates are few ([`MAX_CANDIDATES`]: the one seen
//! least recently makes way for a new one) and hold three numbers each.
//! Pure: the caller passes the clock. The router (`dispatch`) asks it for
//! every message of an unknown id; it does not touch Zenoh or the tasks.

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Valid messages a candidate without a liveliness token sends before it
/// is admitted ...
pub const ADMIT_MESSAGES: u32 = 3;
/// ... over at least this long (a vehicle sends `state` at 20 Hz or more).
pub const ADMIT_SPAN: Duration = Duration::from_secs(1);
/// Vehicles admitted at once ...
pub const ADMIT_BURST: f64 = 64.0;
/// ... and per second after that.
pub const ADMIT_PER_S: f64 = 32.0;
/// Candidates kept at most.
pub const MAX_CANDIDATES: usize = 1024;

/// What an id showed of itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Sign {
    /// Its liveliness token appeared.
    Token,
    /// A valid message.
    Message,
}

/// The answer for one message of an id that is no vehicle yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Verdict {
    /// Make it a vehicle now.
    Admit,
    /// Not yet: it has not shown it is alive for long enough.
    Unproven,
    /// It has, but the admission rate is spent for now.
    Throttled,
}

impl Verdict {
    /// Why the message was not taken, for the station's counters.
    pub(super) fn reason(self) -> &'static str {
        match self {
            Verdict::Admit => "admitted",
            Verdict::Unproven => {
                "a new vehicle id is admitted with its liveliness token, or after 3 valid messages over 1 s"
            }
            Verdict::Throttled => "new vehicles are admitted at most 32 a second: try again",
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    first: Instant,
    last: Instant,
    messages: u32,
    token: bool,
}

/// The candidates and the admission bucket (see the module docs).
#[derive(Debug)]
pub(super) struct Admission {
    candidates: HashMap<String, Candidate>,
    tokens: f64,
    refilled: Instant,
}

impl Admission {
    /// No candidates, a full bucket, at `now`.
    pub(super) fn new(now: Instant) -> Self {
        Self {
            candidates: HashMap::new(),
            tokens: ADMIT_BURST,
            refilled: now,
        }
    }

    /// Candidates kept now.
    #[cfg(test)]
    pub(super) fn candidates(&self) -> usize {
        self.candidates.len()
    }

    /// Id `id` showed `sign` at `now` (its message already validated):
    /// admit it, or say why not.
    pub(super) fn observe(&mut self, id: &str, sign: Sign, now: Instant) -> Verdict {
        if !self.candidates.contains_key(id) && self.candidates.len() >= MAX_CANDIDATES {
            self.evict_least_recent();
        }
        let c = self.candidates.entry(id.to_owned()).or_insert(Candidate {
            first: now,
            last: now,
            messages: 0,
            token: false,
        });
        c.last = now;
        match sign {
            Sign::Token => c.token = true,
            Sign::Message => c.messages = c.messages.saturating_add(1),
        }
        let proven = c.token || (c.messages >= ADMIT_MESSAGES && now.duration_since(c.first) >= ADMIT_SPAN);
        if !proven {
            return Verdict::Unproven;
        }
        self.refill(now);
        if self.tokens < 1.0 {
            return Verdict::Throttled;
        }
        self.tokens -= 1.0;
        self.candidates.remove(id);
        Verdict::Admit
    }

    /// The id's token vanished: it proves nothing any more.
    pub(super) fn token_gone(&mut self, id: &str) {
        if let Some(c) = self.candidates.get_mut(id) {
            c.token = false;
        }
    }

    fn refill(&mut self, now: Instant) {
        let dt = now.saturating_duration_since(self.refilled).as_secs_f64();
        self.tokens = (self.tokens + dt * ADMIT_PER_S).min(ADMIT_BURST);
        self.refilled = now;
    }

    fn evict_least_recent(&mut self) {
        let oldest = self
            .candidates
            .iter()
            .min_by_key(|(_, c)| c.last)
            .map(|(id, _)| id.clone());
        if let Some(id) = oldest {
            self.candidates.remove(&id);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_admits_at_once_and_messages_only_over_a_second() {
        let t0 = Instant::now();
        let mut a = Admission::new(t0);
        assert_eq!(a.observe("tok", Sign::Token, t0), Verdict::Admit);
        assert!(a.candidates() == 0, "an admitted id stays a candidate");
        // One message per id, however many ids: nobody is admitted.
        for i in 0..4000 {
            assert_eq!(a.observe(&format!("g{i}"), Sign::Message, t0), Verdict::Unproven);
        }
        assert!(a.candidates() <= MAX_CANDIDATES);
        // A vehicle sending at 50 Hz without a token: admitted after 1 s.
        let mut admitted_at = None;
        for k in 0..60u32 {
            let at = t0 + Duration::from_millis(20 * u64::from(k));
            if a.observe("quiet", Sign::Message, at) == Verdict::Admit {
                admitted_at = Some(at.duration_since(t0));
                break;
            }
        }
        assert_eq!(admitted_at, Some(ADMIT_SPAN), "admitted at {admitted_at:?}");
    }

    #[test]
    fn admission_is_rate_bounded() {
        let t0 = Instant::now();
        let mut a = Admission::new(t0);
        let admitted = (0..200)
            .filter(|i| a.observe(&format!("v{i}"), Sign::Token, t0) == Verdict::Admit)
            .count();
        assert_eq!(admitted, ADMIT_BURST as usize);
        // The rest are throttled until the bucket refills: a throttled
        // candidate keeps its token and gets in on a later message.
        assert_eq!(a.observe("v100", Sign::Message, t0), Verdict::Throttled);
        let later = t0 + Duration::from_millis(100);
        let more = (64..200)
            .filter(|i| a.observe(&format!("v{i}"), Sign::Message, later) == Verdict::Admit)
            .count();
        assert_eq!(more, (0.1 * ADMIT_PER_S) as usize);
        a.token_gone("v199");
        let much_later = t0 + Duration::from_secs(60);
        assert_eq!(a.observe("v199", Sign::Message, much_later), Verdict::Unproven);
    }
}
