//! Who commands a vehicle among several stations, as one station sees it:
//! owner, heir (hot standby) or passive, this station's term, and the
//! takeover from a silent owner and the hand-back. The rule that orders the
//! stations is the contract's (`wire::ownership::Roster`); this file applies
//! it per frame for one vehicle and says what changed, as [`Effect`]s. It
//! owns no controller and no history: the loop (`control`) hands it the
//! evidence it needs ([`Evidence`]).
//!
//! What a vehicle's `state` says of the station it follows and the term it
//! applied is evidence, never an order: it counts only when that station
//! says so too, by its own tokens (it is alive and announces a claim on
//! the vehicle, `PREFIX/claim/<id>/<station>/<term>`, of a term no lower
//! than the one reported), and the terms a station claims above come from
//! what the stations announced, never from the vehicle's report. So a
//! forged `state` naming a station that is not there, or a term nobody
//! announced, moves nobody.

use super::effect::{Effect, FleetUpdate};
use super::event::{CommandingEvent, Event, OwnerEvent};
use crate::wire::ownership::{self, Roster};
use std::collections::VecDeque;

/// Seconds (vehicle clock) an owner waits before it takes back a vehicle a
/// standby took over from it: a slow owner and its heir do not command by
/// turns.
pub const REHOME_HOLD_S: f64 = 2.0;

/// Seconds (vehicle clock) after handing a vehicle back before a standby
/// may take it over again: no vehicle switches back to a station within a
/// second of leaving it.
pub const FLAP_GUARD_S: f64 = 1.0;

/// The owner is silent once the vehicle has applied no command for this
/// share of `valid_ms` at least (its failsafe comes at `valid_ms`: a
/// standby that takes over then is in time) ...
pub const SILENT_SHARE_MIN: f64 = 0.5;
/// ... and for this many times the longest gap between two commands it
/// applied in the last [`GAP_WINDOW_S`], so that an owner slowed by a busy
/// machine, whose answers come late but come, is not taken for a frozen
/// one ...
pub const SILENT_GAP_FACTOR: f64 = 1.5;
/// ... but never longer than this share of `valid_ms`.
pub const SILENT_SHARE_MAX: f64 = 0.8;
/// Seconds (vehicle clock) of gaps between applied commands remembered.
pub const GAP_WINDOW_S: f64 = 5.0;
/// Gaps between applied commands that make a rhythm: with fewer in the
/// window (a vehicle just found, an owner just started, whose first answers
/// come while its station is busiest) the owner counts as silent only
/// after [`SILENT_SHARE_MAX`] of `valid_ms`.
pub const RHYTHM_GAPS: usize = 16;
/// A hot standby runs its controller on one frame in this many while the
/// owner answers in rhythm ...
pub const STANDBY_STEP_EVERY: u32 = 4;
/// ... and on every frame once the vehicle has applied no command for this
/// share of `valid_ms` (half the least silence): a standby that takes over
/// has stepped on the frames before.
pub const LATE_SHARE: f64 = 0.25;
/// Nor is an owner silent before a frame it could answer has waited at
/// this station for this share of `valid_ms` (station seconds) with no
/// command applied since: after a stall of the vehicle's own link (its
/// frames and states held back, then delivered at once) the vehicle time
/// since the last applied command is long, but the owner has had no
/// frame to answer.
pub const ANSWER_SHARE: f64 = 0.25;

/// How a hot standby follows a vehicle and when it takes a silent owner's
/// place: part of the loop's settings, and so recorded with them, so that
/// a recording replays with the rule it was made with.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StandbyRule {
    /// It steps on one frame in this many while the owner answers in
    /// rhythm ([`STANDBY_STEP_EVERY`]).
    pub step_every: u32,
    /// Gaps between applied commands that make a rhythm
    /// ([`RHYTHM_GAPS`]).
    pub rhythm_gaps: usize,
    /// The share of `valid_ms` a frame waits unanswered before the owner
    /// can count as silent ([`ANSWER_SHARE`]; 0: no such wait).
    pub answer_share: f64,
}

impl StandbyRule {
    /// Today's rule.
    pub const CURRENT: Self = Self {
        step_every: STANDBY_STEP_EVERY,
        rhythm_gaps: RHYTHM_GAPS,
        answer_share: ANSWER_SHARE,
    };
    /// The rule of recordings that hold none: every frame stepped, no
    /// rhythm needed, no answer wait.
    pub const BEFORE: Self = Self {
        step_every: 1,
        rhythm_gaps: 0,
        answer_share: 0.0,
    };
}

impl Default for StandbyRule {
    fn default() -> Self {
        Self::CURRENT
    }
}

/// When the vehicle applied the commands it reports (`state.cmd_seq`
/// changing), on its own clock, and the gaps between them, and since when
/// a frame has waited here with no command applied: the evidence of a
/// silent owner ([`Evidence::silent`]).
#[derive(Debug, Clone, Default)]
pub struct Applied {
    at: Option<f64>,
    seq: Option<u64>,
    station: Option<String>,
    /// (when, gap) of the recent gaps, vehicle seconds.
    gaps: VecDeque<(f64, f64)>,
    /// When (station seconds) the oldest frame that arrived after the
    /// last applied command arrived.
    unanswered_since: Option<f64>,
}

impl Applied {
    /// A `state` at vehicle time `t` reports the frame `seq` of the command
    /// it applied last, from `station`.
    pub fn report(&mut self, t: f64, seq: Option<u64>, station: Option<&str>) {
        if seq.is_some() && (seq != self.seq || station != self.station.as_deref()) {
            if let Some(previous) = self.at {
                while self.gaps.front().is_some_and(|(at, _)| *at < t - GAP_WINDOW_S) || self.gaps.len() >= 256 {
                    self.gaps.pop_front();
                }
                self.gaps.push_back((t, t - previous));
            }
            self.at = Some(t);
            self.station = station.map(str::to_owned);
            self.unanswered_since = None;
        }
        self.seq = seq;
    }

    /// A usable frame arrived at `now` (station seconds): the owner may
    /// answer it from now on.
    pub fn frame(&mut self, now: f64) {
        self.unanswered_since.get_or_insert(now);
    }

    /// Whether, at the vehicle's newest state `newest_t` and the station's
    /// `now`, its commanding station is silent: it applied a command
    /// before, and none for longer than [`SILENT_SHARE_MIN`] of `valid_ms`
    /// and [`SILENT_GAP_FACTOR`] times its recent longest gap (at most
    /// [`SILENT_SHARE_MAX`] of `valid_ms`, which is also the threshold
    /// while fewer than [`RHYTHM_GAPS`] gaps are known), and a frame it
    /// could answer has waited here for [`ANSWER_SHARE`] of `valid_ms`.
    pub fn silent(&self, newest_t: f64, now: f64, valid_ms: u32, rule: &StandbyRule) -> bool {
        let Some(at) = self.at else {
            return false;
        };
        let valid = f64::from(valid_ms) / 1000.0;
        if rule.answer_share > 0.0
            && self
                .unanswered_since
                .is_none_or(|since| now - since <= rule.answer_share * valid)
        {
            return false;
        }
        let recent = self.gaps.iter().filter(|(t, _)| *t >= newest_t - GAP_WINDOW_S);
        let (count, longest) = recent.fold((0, 0.0_f64), |(n, m), (_, g)| (n + 1, m.max(*g)));
        let threshold = if count < rule.rhythm_gaps {
            SILENT_SHARE_MAX * valid
        } else {
            (SILENT_GAP_FACTOR * longest).clamp(SILENT_SHARE_MIN * valid, SILENT_SHARE_MAX * valid)
        };
        newest_t - at > threshold
    }

    /// Whether, at `newest_t`, the vehicle has applied no command for
    /// [`LATE_SHARE`] of `valid_ms` (or never reported one): a standby
    /// steps on every frame from then on.
    pub fn late(&self, newest_t: f64, valid_ms: u32) -> bool {
        self.at
            .is_none_or(|at| newest_t - at > LATE_SHARE * f64::from(valid_ms) / 1000.0)
    }
}

/// The stations alive now (this one included), what their tokens say,
/// this station's own room, and the wall clock a new owner's term starts
/// from.
#[derive(Clone, Copy)]
pub struct Membership<'a> {
    /// The alive stations, their capacities, which are full, the claims.
    pub stations: &'a Roster,
    /// Milliseconds since the Unix epoch (a claimed term starts here).
    pub unix_ms: u64,
    /// This station's command slots (`max_vehicles`).
    pub slots: &'a dyn Slots,
}

impl<'a> Membership<'a> {
    /// These stations, with no limit on this station's slots.
    pub fn new(stations: &'a Roster, unix_ms: u64) -> Self {
        Self {
            stations,
            unix_ms,
            slots: &Unlimited,
        }
    }
}

impl std::fmt::Debug for Membership<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Membership")
            .field("stations", self.stations)
            .field("unix_ms", &self.unix_ms)
            .finish_non_exhaustive()
    }
}

/// A station's command slots: how many vehicles it may command at once
/// (its `max_vehicles`, lowered while it sheds load). Shared by all of a
/// station's loops, so it is the one thing a loop asks rather than
/// computes; the station's implementation counts and announces when it is
/// full, the simulator's is [`Unlimited`].
pub trait Slots: Send + Sync {
    /// Take a slot for vehicle `id`, or keep the one it holds: false when
    /// there is none to take (the station is full) or the station gives
    /// this vehicle up (it sheds load).
    fn take(&self, id: &str) -> bool;
    /// Whether `id` holds a slot or one is free (nothing changes).
    fn room(&self, id: &str) -> bool;
    /// Vehicle `id` no longer needs its slot (if it held one).
    fn release(&self, id: &str);
}

/// No limit: every vehicle gets a slot.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unlimited;

impl Slots for Unlimited {
    fn take(&self, _: &str) -> bool {
        true
    }
    fn room(&self, _: &str) -> bool {
        true
    }
    fn release(&self, _: &str) {}
}

/// What the vehicle's latest `state` says of the command it applied, as
/// evidence for [`Ownership::update`] (checked there against the stations'
/// own announcements).
#[derive(Debug, Clone, Copy)]
pub struct Evidence<'a> {
    /// The station whose command the vehicle applied last.
    pub cmd_station: Option<&'a str>,
    /// That command's term.
    pub cmd_term: Option<u64>,
    /// The vehicle has applied no command for longer than its commanding
    /// station's answers ever took of late ([`Applied::silent`]), though it
    /// reported one before: that station is silent.
    pub silent: bool,
    /// The vehicle's clock at its newest state, seconds.
    pub vehicle_t: f64,
}

/// One station's standing for one vehicle.
#[derive(Debug, Clone, Default)]
pub struct Ownership {
    /// The owner by the ownership rule, as last computed (`None` before
    /// the first frame: see [`Ownership::owns`]; `Some(None)` when no
    /// station takes the vehicle).
    owner: Option<Option<String>>,
    /// This station's term while it commands the vehicle.
    term: u64,
    /// This station is the vehicle's heir (the next station after the
    /// owner that would take it): its hot standby.
    heir: bool,
    /// The term of the claim token this station holds for the vehicle.
    claimed: Option<u64>,
    /// The highest term another station announced for the vehicle (its
    /// claim token), alive now or not: a term this station claims is
    /// above it.
    seen_term: u64,
    /// Vehicle-clock times: when a standby took the vehicle from this
    /// owner, and when this station last stopped commanding it (handed
    /// back, or displaced): no takeover within [`FLAP_GUARD_S`] of that.
    displaced_at: Option<f64>,
    handed_back_at: Option<f64>,
    /// Neither owner nor heir: the controller does not run (it starts
    /// afresh when the station becomes either).
    passive: bool,
    /// Whether this station commands the vehicle: as its owner, or as a
    /// standby that took over from a silent owner ([`Ownership::update`]).
    commanding: bool,
}

impl Ownership {
    /// Whether this station commands the vehicle: as its owner by the
    /// ownership rule, or as a standby that took over from a silent owner
    /// (and, before the vehicle's first frame, by default).
    pub fn owns(&self) -> bool {
        self.owner.is_none() || self.commanding
    }

    /// Whether this station runs no controller for the vehicle (neither
    /// its owner nor its heir).
    pub fn passive(&self) -> bool {
        self.passive
    }

    /// The owner by the ownership rule, once a frame decided it.
    pub fn owner(&self) -> Option<&str> {
        self.owner.as_ref().and_then(Option::as_deref)
    }

    /// Whether this station is the vehicle's hot standby and does not
    /// command it (it runs the controller to be ready, and sends nothing).
    pub fn standing_by(&self) -> bool {
        self.heir && !self.commanding && !self.passive
    }

    /// This station's term (0 before it first commanded the vehicle).
    pub fn term(&self) -> u64 {
        self.term
    }

    /// The vehicle went stale: this station stops commanding it and gives
    /// back its claim (and with it, at the station, its command slot) at
    /// once, so that a vehicle that is not flying never keeps a station
    /// full; its row stays until it is forgotten, and its next frame
    /// decides again (with a new term).
    pub fn vacate(&mut self, out: &mut Vec<Effect>) {
        self.commanding = false;
        if self.claimed.take().is_some() {
            out.push(Effect::Claim(None));
        }
    }

    /// The ownership rule's answer for this frame: whether this station is
    /// the owner, and whether it is the heir (logged and recorded when it
    /// changes); a station that is not the owner gives back its slot.
    fn apply_rule(&mut self, id: &str, name: &str, members: Membership<'_>, out: &mut Vec<Effect>) -> (bool, bool) {
        let (owner, heir) = {
            let slots = members.slots;
            let (o, h) = members
                .stations
                .owner_and_heir(id, name, || slots.take(id), slots.room(id));
            (o.map(str::to_owned), h == Some(name))
        };
        let is_owner = owner.as_deref() == Some(name);
        if !is_owner {
            members.slots.release(id);
        }
        if self.owner.as_ref() != Some(&owner) {
            if is_owner {
                tracing::info!(id = %id, "this station owns the vehicle: commanding");
            } else if heir {
                tracing::info!(id = %id, owner = ?owner, "another station owns the vehicle: standing by");
            } else {
                tracing::info!(id = %id, owner = ?owner, "another station owns the vehicle: passive");
            }
            out.push(owner_event(&owner, heir));
            out.push(Effect::Fleet(FleetUpdate::Owner(owner.clone())));
            self.owner = Some(owner);
        } else if heir != self.heir {
            out.push(owner_event(&owner, heir));
        }
        self.heir = heir;
        (is_owner, heir)
    }

    /// Who commands the vehicle, recomputed on every frame of vehicle `id`
    /// at station `name`, from the stations alive
    /// (`members`) and what the vehicle's latest state says (`evidence`).
    /// Returns whether the controller must start afresh (the station was
    /// passive and is not any more).
    ///
    /// - The owner by the ownership rule (`wire::ownership::Roster`: the
    ///   first alive station in the vehicle's weighted order that takes it;
    ///   this station takes it when it gets a slot) commands it. On taking
    ///   it, or when the vehicle follows another station of a term not
    ///   below its own (both claimed while the membership settled), it
    ///   claims a term above every term seen (`wire::ownership::claim_term`).
    /// - The heir (the next station that would take it) stands by: it runs
    ///   the controller on the same frames, takes over when the owner is
    ///   silent ([`Evidence::silent`]) with a term above the
    ///   vehicle's, and hands back as soon as the vehicle applies another
    ///   station's command of a higher term (the owner is back and claimed
    ///   above).
    /// - Any other station is passive: no controller, no takeover.
    pub fn update(
        &mut self,
        id: &str,
        name: &str,
        members: Membership<'_>,
        evidence: Evidence<'_>,
        out: &mut Vec<Effect>,
    ) -> bool {
        let (is_owner, heir) = self.apply_rule(id, name, members, out);
        let roster = members.stations;
        for s in roster.claims(id).filter(|s| *s != name) {
            self.seen_term = self.seen_term.max(roster.claim_term(id, s).unwrap_or(0));
        }
        // The vehicle follows another station only if that station says it
        // commands the vehicle, with a term no lower than the reported one.
        let verified = evidence
            .cmd_station
            .filter(|s| *s != name)
            .and_then(|s| roster.claim_term(id, s))
            .and_then(|announced| evidence.cmd_term.filter(|t| *t <= announced));
        let other_term_not_below = verified.is_some_and(|t| t >= self.term);
        let silent = evidence.silent;
        let vehicle_t = evidence.vehicle_t;
        let since = |at: Option<f64>| at.map_or(f64::INFINITY, |at| vehicle_t - at);
        // An owner whose vehicle a standby took over (the owner was silent
        // or slow) waits before it takes it back, so that a slow owner and
        // its heir do not command by turns.
        if is_owner && self.commanding && other_term_not_below {
            self.displaced_at = Some(vehicle_t);
            // Nor does it take over again within a second, should the
            // standby fall silent.
            self.handed_back_at = Some(vehicle_t);
            tracing::warn!(id = %id, "a standby took the vehicle over: taking it back in {REHOME_HOLD_S} s");
        }
        let holding = is_owner && since(self.displaced_at) < REHOME_HOLD_S;
        let commanding = if is_owner && !holding {
            true
        } else if !heir && !holding {
            false
        } else if self.commanding {
            // A standby in command hands back once another station's
            // command of a term not below its own is applied again.
            !other_term_not_below || silent
        } else {
            // A silent owner is replaced, but not within a second of
            // handing it back.
            silent && since(self.handed_back_at) >= FLAP_GUARD_S
        };
        if commanding && !self.commanding {
            self.term = ownership::claim_term(members.unix_ms, self.term, Some(self.seen_term));
            if !is_owner {
                tracing::warn!(id = %id, term = self.term, "the owner is silent: this standby takes over");
                out.push(Effect::Record(Event::Commanding(CommandingEvent {
                    commanding: true,
                    term: Some(self.term),
                })));
            }
        } else if commanding && is_owner && other_term_not_below {
            self.term = ownership::claim_term(self.term, self.term, Some(self.seen_term));
        } else if !commanding && self.commanding {
            self.handed_back_at = Some(vehicle_t);
            tracing::info!(id = %id, "another station commands the vehicle again: standing by");
            out.push(Effect::Record(Event::Commanding(CommandingEvent {
                commanding: false,
                term: None,
            })));
        }
        self.commanding = commanding;
        // The claim token says who commands, with which term: the owner
        // (also while it waits to take back), or a standby standing in.
        let claim = (is_owner || commanding).then_some(self.term);
        if claim != self.claimed {
            self.claimed = claim;
            out.push(Effect::Claim(claim));
        }
        let passive = !is_owner && !heir;
        // Leaving a passive spell, the controller's state is as old as it.
        let restart = self.passive && !passive;
        self.passive = passive;
        restart
    }
}

/// An `owner` event for the recording.
fn owner_event(owner: &Option<String>, heir: bool) -> Effect {
    Effect::Record(Event::Owner(OwnerEvent {
        owner: owner.clone(),
        heir,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn evidence(station: Option<&str>, term: Option<u64>, vehicle_t: f64) -> Evidence<'_> {
        Evidence {
            cmd_station: station,
            cmd_term: term,
            silent: false,
            vehicle_t,
        }
    }

    /// One frame of vehicle `id` at station `a` (alive link, wall clock
    /// `unix_ms`): the effects.
    fn step(o: &mut Ownership, id: &str, r: &Roster, unix_ms: u64, e: Evidence<'_>) -> Vec<Effect> {
        let mut out = Vec::new();
        o.update(id, "a", Membership::new(r, unix_ms), e, &mut out);
        out
    }

    #[test]
    fn a_report_no_station_announces_moves_nobody_and_raises_no_term() {
        let mut r = Roster::of(["a", "b"]);
        let id = (0..1000)
            .map(|v| format!("uav{v}"))
            .find(|id| r.order(id) == ["a", "b"])
            .unwrap();
        let mut o = Ownership::default();
        let out = step(&mut o, &id, &r, 100, evidence(None, None, 0.0));
        assert!(o.owns() && o.term() == 100);
        assert!(out.contains(&Effect::Claim(Some(100))), "{out:?}");
        // The vehicle's word alone: a station that is not there, one that
        // is there but claims nothing, one that claims below the reported
        // term.
        let mut k = 0.0;
        let mut forged = |o: &mut Ownership, r: &Roster, station: &'static str| {
            k += 0.1;
            step(o, &id, r, 100, evidence(Some(station), Some(u64::MAX), k))
        };
        for station in ["evil", "b"] {
            let out = forged(&mut o, &r, station);
            assert!(o.owns(), "the owner stood by for a report naming `{station}`");
            assert_eq!(o.term(), 100);
            assert!(!out.iter().any(|e| matches!(e, Effect::Claim(_))), "{out:?}");
        }
        r.set_claim(&id, "b", 50, true);
        forged(&mut o, &r, "b");
        assert!(o.owns() && o.term() == 100);
        // b really stands in above a's term: a waits (and then claims above
        // what b announced, never above what the vehicle said).
        r.set_claim(&id, "b", 200, true);
        step(&mut o, &id, &r, 100, evidence(Some("b"), Some(200), 1.0));
        assert!(!o.owns(), "a standby's real takeover was ignored");
        let out = step(
            &mut o,
            &id,
            &r,
            100,
            evidence(Some("b"), Some(200), 1.0 + REHOME_HOLD_S),
        );
        assert!(o.owns() && o.term() == 201, "term {}", o.term());
        assert!(out.contains(&Effect::Claim(Some(201))), "{out:?}");
    }

    /// Two seconds of an owner answering every frame at 16 Hz (a rhythm);
    /// the last applied command at 31/16 s.
    fn answered_at_16_hz() -> Applied {
        let mut a = Applied::default();
        for k in 0..32u64 {
            a.report(k as f64 / 16.0, Some(k), Some("o"));
        }
        a
    }

    #[test]
    fn a_slow_owner_is_not_taken_for_a_silent_one_but_a_frozen_one_is() {
        // An owner answering every frame (16 Hz): silent past valid_ms / 2.
        let mut a = answered_at_16_hz();
        let last = 31.0 / 16.0;
        // The vehicle's clock runs with the station's here; a frame came
        // right after the last applied command.
        a.frame(last + 0.01);
        let silent = |a: &Applied, t: f64| a.silent(t, t, 500, &StandbyRule::CURRENT);
        assert!(!silent(&a, last + 0.24) && silent(&a, last + 0.26));
        // Slowed down: gaps of 0.2 s, and one of 0.3 s, come and go.
        let mut t = last;
        for k in 32..40u64 {
            t += if k == 36 { 0.3 } else { 0.2 };
            a.report(t, Some(k), Some("o"));
        }
        a.frame(t + 0.01);
        // 1.5 x 0.3 s = 0.45 s before it counts as silent (at most 0.4 s).
        assert!(!silent(&a, t + 0.39), "a slow owner taken for a frozen one");
        assert!(silent(&a, t + 0.41), "a frozen owner never counts as silent");
        // Five seconds later the slow spell is forgotten.
        let mut t2 = t;
        for k in 40..140u64 {
            t2 += 1.0 / 16.0;
            a.report(t2, Some(k), Some("o"));
        }
        a.frame(t2 + 0.01);
        assert!(silent(&a, t2 + 0.26));
        // No report of an applied command: never silent.
        assert!(!silent(&Applied::default(), 100.0));
    }

    #[test]
    fn an_owner_with_no_frame_to_answer_is_not_silent() {
        let mut a = answered_at_16_hz();
        let last = 31.0 / 16.0;
        // The vehicle's link stalls for 0.6 s: no frame reaches the
        // station, then its held-back frames and states arrive at once
        // (vehicle times up to last + 0.6, all at station time last + 0.6).
        let burst = last + 0.6;
        a.frame(burst);
        assert!(
            !a.silent(burst, burst, 500, &StandbyRule::CURRENT),
            "an owner that had no frame to answer was taken for a silent one"
        );
        // The owner answers within 0.125 s of the burst: never silent.
        assert!(!a.silent(burst + 0.12, burst + 0.12, 500, &StandbyRule::CURRENT));
        a.report(burst + 0.12, Some(40), Some("o"));
        assert!(!a.silent(burst + 0.2, burst + 0.2, 500, &StandbyRule::CURRENT));
        // An owner that answers none of the burst's frames is silent once
        // they have waited 0.125 s.
        let mut b = answered_at_16_hz();
        b.frame(burst);
        assert!(b.silent(burst + 0.13, burst + 0.13, 500, &StandbyRule::CURRENT));
    }

    #[test]
    fn a_stale_vehicle_gives_back_its_claim_and_the_next_frame_claims_again() {
        let r = Roster::of(["a"]);
        let mut o = Ownership::default();
        let out = step(&mut o, "uav1", &r, 7, evidence(None, None, 0.0));
        assert!(out.contains(&Effect::Claim(Some(7))));
        let mut out = Vec::new();
        o.vacate(&mut out);
        assert_eq!(out, vec![Effect::Claim(None)]);
        assert!(!o.owns());
        let out = step(&mut o, "uav1", &r, 9, evidence(None, None, 5.0));
        assert!(o.owns() && out.contains(&Effect::Claim(Some(9))), "{out:?}");
    }
}
