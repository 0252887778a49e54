//! Who commands a vehicle among several stations, as one station sees it:
//! owner, heir (hot standby) or passive, this station's term, and the
//! takeover from a silent owner and the hand-back. The rule that orders the
//! stations is the contract's (`wire::ownership::Roster`); this file applies
//! it per frame for one vehicle and says what changed, as [`Effect`]s. It
//! owns no controller and no history: the loop (`control`) hands it the
//! evidence it needs ([`Evidence`]).

use super::effect::{Effect, FleetUpdate};
use super::event::{CommandingEvent, Event, OwnerEvent};
use crate::wire::ownership::{self, Roster};

/// Seconds (vehicle clock) an owner waits before it takes back a vehicle a
/// standby took over from it: a slow owner and its heir do not command by
/// turns.
pub const REHOME_HOLD_S: f64 = 2.0;

/// Seconds (vehicle clock) after handing a vehicle back before a standby
/// may take it over again: no vehicle switches back to a station within a
/// second of leaving it.
pub const FLAP_GUARD_S: f64 = 1.0;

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
/// evidence for [`Ownership::update`].
#[derive(Debug, Clone, Copy)]
pub struct Evidence<'a> {
    /// The station whose command the vehicle applied last.
    pub cmd_station: Option<&'a str>,
    /// That command's term.
    pub cmd_term: Option<u64>,
    /// The vehicle has applied no command for longer than half of
    /// `valid_ms` of its own clock, though it reported one before: its
    /// commanding station is silent.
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
    /// This station holds its claim token for the vehicle.
    claimed: bool,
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

    /// This station's term (0 before it first commanded the vehicle).
    pub fn term(&self) -> u64 {
        self.term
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
        if is_owner != self.claimed {
            self.claimed = is_owner;
            out.push(Effect::Claim(is_owner));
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
        let follows_other = evidence.cmd_station.is_some_and(|s| s != name);
        let other_term_not_below = follows_other && evidence.cmd_term.is_some_and(|t| t >= self.term);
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
            self.term = ownership::claim_term(members.unix_ms, self.term, evidence.cmd_term);
            if !is_owner {
                tracing::warn!(id = %id, term = self.term, "the owner is silent: this standby takes over");
                out.push(Effect::Record(Event::Commanding(CommandingEvent {
                    commanding: true,
                    term: Some(self.term),
                })));
            }
        } else if commanding && is_owner && other_term_not_below {
            self.term = ownership::claim_term(self.term, self.term, evidence.cmd_term);
        } else if !commanding && self.commanding {
            self.handed_back_at = Some(vehicle_t);
            tracing::info!(id = %id, "another station commands the vehicle again: standing by");
            out.push(Effect::Record(Event::Commanding(CommandingEvent {
                commanding: false,
                term: None,
            })));
        }
        self.commanding = commanding;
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
