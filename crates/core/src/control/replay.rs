//! A recording fed back through the loop: every accepted input of a live
//! session (states, frames, pauses, parameter changes, link and ownership
//! changes, restarts) goes into a fresh [`VehicleLoop`] per vehicle, in
//! the recorded order, and the commands it produces are set beside the
//! commands the station published. Equal commands prove that the
//! recording holds every input and that the station ran this loop.
//!
//! Determinism needs what the simulator also needs: a solver stopped by
//! its iteration limits, not by its wall-clock deadline (a station whose
//! solver ran out of time made a choice the recording cannot show).
//!
//! Ownership replays from what the recording holds. The `owner` entry a
//! frame decided is written after that frame's `pixels` entry, so the
//! replay puts the stations it names in play before it feeds the frame
//! (`owner_decided_by`), as the station had them when it decided. And a
//! recording does not hold the other stations' claim tokens: the replay
//! takes the term a vehicle reports of the station it follows as that
//! station's announced claim, as the stations that wrote such recordings
//! did (before claims were checked): so a standby that took over a silent
//! owner hands back when the vehicle applies the owner's command again.

use super::event::{EntryKind, Event, LinkChange, LinkEvent, OwnerEvent, VehicleEvent};
use super::{Effect, Membership, VehicleLoop};
use crate::wire::Cmd;
use crate::wire::ownership::Roster;
use std::collections::BTreeMap;

/// One entry of a recording as the replay needs it: when it was received
/// (Unix seconds), for which vehicle, and what happened. `record::Entry`
/// gives one (`record::Entry::timed`).
#[derive(Debug, Clone, Copy)]
pub struct Timed<'a> {
    /// The entry's sequence number (for errors).
    pub seq: u64,
    /// Station receive time, Unix seconds.
    pub t_rx: f64,
    /// The vehicle id.
    pub id: &'a str,
    /// The event.
    pub event: &'a Event,
}
/// One vehicle's commands: as recorded and as replayed.
#[derive(Debug, Clone, PartialEq)]
pub struct Replayed {
    /// The vehicle id.
    pub id: String,
    /// The commands the station published (recorded).
    pub recorded: Vec<Cmd>,
    /// The commands the loop gives again from the recorded inputs.
    pub replayed: Vec<Cmd>,
}

impl Replayed {
    /// The largest difference between a recorded and a replayed command's
    /// rates (rad/s), or why they cannot be compared (a count, `seq`, `t`
    /// or mode differs).
    ///
    /// # Errors
    /// The first command that differs in anything but its rates.
    pub fn max_rate_difference(&self) -> Result<f64, String> {
        if self.recorded.len() != self.replayed.len() {
            return Err(format!(
                "{}: {} commands recorded, {} replayed",
                self.id,
                self.recorded.len(),
                self.replayed.len()
            ));
        }
        let mut worst = 0.0_f64;
        for (a, b) in self.recorded.iter().zip(&self.replayed) {
            if a.seq != b.seq || a.t != b.t || a.mode != b.mode || a.valid_ms != b.valid_ms {
                return Err(format!("{}: recorded {a:?}, replayed {b:?}", self.id));
            }
            for (x, y) in [
                (a.yaw_rate, b.yaw_rate),
                (a.pan_rate, b.pan_rate),
                (a.tilt_rate, b.tilt_rate),
            ] {
                worst = worst.max((x - y).abs());
            }
        }
        Ok(worst)
    }
}

struct Replaying {
    lp: VehicleLoop,
    owner: Roster,
    out: Replayed,
}

impl Replaying {
    /// The loop of a `vehicle` event, or why the recording cannot replay.
    fn new(e: &Timed<'_>, v: &VehicleEvent) -> Result<Self, String> {
        let (Some(config), Some(params)) = (&v.loop_config, &v.params) else {
            return Err(format!(
                "entry {} (vehicle {}): no `loop` or `params` (recorded by an older station?)",
                e.seq, e.id
            ));
        };
        let mut scratch = Vec::new();
        Ok(Self {
            lp: VehicleLoop::new(e.id, config.clone(), params.clone(), e.t_rx, &mut scratch),
            owner: Roster::of([config.station.as_str()]),
            out: Replayed {
                id: e.id.to_owned(),
                recorded: Vec::new(),
                replayed: Vec::new(),
            },
        })
    }

    /// The stations in play after an `owner` event: the station stood by
    /// as the heir when the event says so.
    fn set_owner(&mut self, o: &OwnerEvent) {
        let me = self.lp.config().station.clone();
        let mut roster = match &o.owner {
            Some(owner) if *owner == me => Roster::ordered([owner.as_str()]),
            Some(owner) if o.heir => Roster::ordered([owner.as_str(), me.as_str()]),
            Some(owner) => Roster::ordered([owner.as_str()]),
            None => Roster::ordered([]),
        };
        // The claims seen so far stay with the stations still in play.
        let id = self.out.id.as_str();
        for station in self.owner.claims(id) {
            if let (true, Some(term)) = (roster.contains(station), self.owner.claim_term(id, station)) {
                roster.set_claim(id, station, term, true);
            }
        }
        self.owner = roster;
    }

    /// The vehicle reports the command of another station in play: that
    /// station claims the term reported (see the module docs).
    fn reported(&mut self, station: Option<&str>, term: Option<u64>) {
        let (Some(station), Some(term)) = (station, term) else {
            return;
        };
        let id = self.out.id.clone();
        if station != self.lp.config().station && self.owner.contains(station) {
            let before = self.owner.claim_term(&id, station);
            if before != Some(term) {
                if let Some(old) = before {
                    self.owner.set_claim(&id, station, old, false);
                }
                self.owner.set_claim(&id, station, term, true);
            }
        }
    }

    /// Feed one event to the loop (a frame's commands are kept).
    fn apply(&mut self, t_rx: f64, event: &Event, scratch: &mut Vec<Effect>) {
        scratch.clear();
        match event {
            Event::State(s) => {
                self.reported(s.cmd_station.as_deref(), s.cmd_term);
                self.lp.on_state(t_rx, (**s).clone(), scratch);
            }
            Event::Pixels(p) => {
                let members = Membership::new(&self.owner, 0);
                self.lp.on_pixels(t_rx, p.clone(), members, scratch);
                for fx in scratch.drain(..) {
                    if let Effect::Command(c) = fx {
                        self.lp.command_sent(t_rx);
                        self.out.replayed.push(c);
                    }
                }
            }
            Event::Command(c) => self.out.recorded.push(c.clone()),
            Event::Paused(p) => self.lp.set_paused(p.paused, scratch),
            Event::Params(p) => self.lp.set_params(p.params.clone(), scratch),
            Event::Restarted(_) => self.lp.reset(),
            Event::Owner(o) => self.set_owner(o),
            Event::Link(LinkEvent {
                link: LinkChange::Stale,
            }) => self.lp.mark_stale(t_rx, scratch),
            // What the loop derives itself (a link coming back, the
            // uncommanded rule, a standby's takeover, the tallies, the
            // samples), that the `params` and `paused` entries after it
            // carry (a change), or that is not an input.
            Event::Link(_)
            | Event::Change(_)
            | Event::Uncommanded(_)
            | Event::Commanding(_)
            | Event::Rejected(_)
            | Event::Sample(_)
            | Event::Vehicle(_)
            | Event::Other { .. } => {}
        }
    }
}

/// Replay `entries` (one recording, in order) through the loop.
///
/// # Errors
/// A vehicle recorded without its parameters or loop settings (by an
/// older station), which cannot replay.
pub fn commands<'a>(entries: impl IntoIterator<Item = Timed<'a>>) -> Result<Vec<Replayed>, String> {
    let entries: Vec<Timed<'a>> = entries.into_iter().collect();
    let mut vehicles: BTreeMap<String, Replaying> = BTreeMap::new();
    let mut scratch = Vec::new();
    for (i, e) in entries.iter().copied().enumerate() {
        if let Event::Vehicle(v) = e.event {
            let fresh = Replaying::new(&e, v)?;
            match vehicles.get_mut(e.id) {
                // Forgotten and discovered again: a new loop, the same
                // lists of commands.
                Some(known) => {
                    known.lp = fresh.lp;
                    known.owner = fresh.owner;
                }
                None => {
                    vehicles.insert(e.id.to_owned(), fresh);
                }
            }
        } else if let Some(v) = vehicles.get_mut(e.id) {
            if let (Event::Pixels(_), Some(o)) = (e.event, owner_decided_by(&entries[i + 1..], e.id)) {
                v.set_owner(o);
            }
            v.apply(e.t_rx, e.event, &mut scratch);
        }
    }
    Ok(vehicles.into_values().map(|v| v.out).collect())
}

/// The `owner` entry of vehicle `id` that its frame just before `after`
/// decided: one among the entries that frame brought about, before the
/// vehicle's next input (a `state`, `pixels` or `vehicle` entry).
fn owner_decided_by<'e>(after: &[Timed<'e>], id: &str) -> Option<&'e OwnerEvent> {
    after
        .iter()
        .filter(|e| e.id == id)
        .take_while(|e| {
            !matches!(
                e.event.kind(),
                EntryKind::State | EntryKind::Pixels | EntryKind::Vehicle
            )
        })
        .find_map(|e| match e.event {
            Event::Owner(o) => Some(o),
            _ => None,
        })
}
