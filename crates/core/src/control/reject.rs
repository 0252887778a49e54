//! Why the loop refused a message: one enum of rejection kinds, their
//! labels (`pixels:order`, `state:roll`, `station:queue_full`) and the
//! per-second tally the recording gets instead of one line per message.

use super::event::RejectedEvent;
use crate::wire::WireError;
use std::collections::{BTreeMap, BTreeSet};

/// Where a refused message came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// A `pixels` message.
    Pixels,
    /// A `state` message.
    State,
    /// The station itself (its queue for the vehicle was full, or a frame
    /// was dropped under overload).
    Station,
}

impl Source {
    /// The label's first half.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Pixels => "pixels",
            Source::State => "state",
            Source::Station => "station",
        }
    }
}

/// What was wrong with a refused message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectKind {
    /// Larger than the wire's payload limit, refused unread.
    TooLarge,
    /// Not JSON of the message's shape (unknown or missing fields, ...).
    Malformed,
    /// A wrong `schema` version.
    Schema,
    /// This field is out of range, not finite, or missing its pair.
    Field(&'static str),
    /// Its time (or `seq`) does not increase.
    Order,
    /// Its time leaps further ahead than `max_time_jump_s`.
    Future,
    /// Its `seq` leaps ahead by more than [`super::MAX_SEQ_LEAP`].
    Leap,
    /// No vehicle state brackets (or closely precedes) the frame's time.
    NoState,
    /// The frame and its state make no valid observation.
    Observation,
    /// The frame names a camera the parameters cannot take.
    Camera,
    /// The station's queue for the vehicle was full.
    QueueFull,
    /// A newer frame arrived before the station took this one: the newest
    /// wins.
    Superseded,
    /// The frame waited longer than `max_frame_age_ms` for its turn: a
    /// late answer is worse than none.
    Late,
    /// A message of an id the station has not admitted as a vehicle (yet).
    Unadmitted,
}

impl RejectKind {
    /// The kind of a decoding error.
    pub fn of(e: &WireError) -> Self {
        match e {
            WireError::TooLarge { .. } => RejectKind::TooLarge,
            WireError::Malformed { .. } => RejectKind::Malformed,
            WireError::Schema(_) => RejectKind::Schema,
            WireError::NotFinite(f) | WireError::Missing(f, _) | WireError::OutOfRange { field: f, .. } => {
                RejectKind::Field(f)
            }
        }
    }

    /// The label's second half (a field's name for [`RejectKind::Field`]).
    pub fn as_str(self) -> &'static str {
        match self {
            RejectKind::TooLarge => "too_large",
            RejectKind::Malformed => "malformed",
            RejectKind::Schema => "schema",
            RejectKind::Field(f) => f,
            RejectKind::Order => "order",
            RejectKind::Future => "future",
            RejectKind::Leap => "leap",
            RejectKind::NoState => "nostate",
            RejectKind::Observation => "observation",
            RejectKind::Camera => "camera",
            RejectKind::QueueFull => "queue_full",
            RejectKind::Superseded => "superseded",
            RejectKind::Late => "late",
            RejectKind::Unadmitted => "unadmitted",
        }
    }
}

/// A refused message: where from, what kind, and the reason in words
/// (naming the field or the rule).
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    /// Where it came from.
    pub source: Source,
    /// What was wrong.
    pub kind: RejectKind,
    /// The reason, for people (`pixels: frame out of order ...`).
    pub reason: String,
}

impl Rejection {
    /// A rejection of `kind` from `source`.
    pub fn new(source: Source, kind: RejectKind, reason: impl Into<String>) -> Self {
        Self {
            source,
            kind,
            reason: reason.into(),
        }
    }

    /// A message that failed to decode.
    pub fn decoding(source: Source, e: &WireError) -> Self {
        Self::new(source, RejectKind::of(e), format!("{}: {e}", source.as_str()))
    }

    /// The label counted in the fleet view and on `/metrics`:
    /// `source:kind` (`pixels:order`, `state:roll`, ...).
    pub fn label(&self) -> String {
        format!("{}:{}", self.source.as_str(), self.kind.as_str())
    }
}

/// The most rejection kinds a tally names (the kinds are a small set; this
/// only bounds memory if that ever changes).
const MAX_TALLY_KINDS: usize = 64;

/// Rejections counted by kind between two writes to the recording: the
/// recording gets one line per second with the counts, never one per
/// rejected message.
#[derive(Debug, Default, Clone)]
pub struct Tally {
    counts: BTreeMap<String, u64>,
    last: Option<String>,
    kinds_seen: BTreeSet<String>,
}

impl Tally {
    /// Count one rejection of `kind`; true the first time this kind is seen
    /// (log it then, count it after).
    pub fn add(&mut self, kind: &str, reason: &str) -> bool {
        let kind = if self.kinds_seen.contains(kind) || self.kinds_seen.len() < MAX_TALLY_KINDS {
            kind
        } else {
            "other"
        };
        *self.counts.entry(kind.to_owned()).or_default() += 1;
        self.last = Some(reason.to_owned());
        self.kinds_seen.insert(kind.to_owned())
    }

    /// Whether nothing was counted since the last [`Tally::take`].
    pub fn is_empty(&self) -> bool {
        self.counts.is_empty()
    }

    /// The recording event of what was counted since the last call, if
    /// anything: the last reason, the total and the count of each kind.
    pub fn take(&mut self) -> Option<RejectedEvent> {
        if self.counts.is_empty() {
            return None;
        }
        let counts = std::mem::take(&mut self.counts);
        Some(RejectedEvent {
            reason: self.last.take().unwrap_or_default(),
            n: counts.values().sum(),
            counts,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_name_the_source_and_the_field() {
        let e = crate::wire::decode_state(br#"{"schema":1}"#).unwrap_err();
        let r = Rejection::decoding(Source::State, &e);
        assert_eq!(r.source, Source::State);
        assert!(r.label().starts_with("state:"), "{}", r.label());
        assert_eq!(
            Rejection::new(Source::Pixels, RejectKind::Order, "x").label(),
            "pixels:order"
        );
        assert_eq!(RejectKind::Field("roll").as_str(), "roll");
        assert_eq!(
            Rejection::new(Source::Station, RejectKind::QueueFull, "x").label(),
            "station:queue_full"
        );
    }

    #[test]
    fn the_tally_counts_by_kind_and_empties() {
        let mut t = Tally::default();
        assert!(t.add("order", "a"));
        assert!(!t.add("order", "b"));
        assert!(t.add("future", "c"));
        let p = t.take().unwrap();
        assert_eq!(p.n, 3);
        assert_eq!(p.counts["order"], 2);
        assert_eq!(p.reason, "c");
        assert!(t.take().is_none() && t.is_empty());
    }
}
