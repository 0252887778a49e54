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

use super::event::{Event, LinkChange, LinkEvent, OwnerEvent, VehicleEvent};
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
        self.owner = match &o.owner {
            Some(owner) if *owner == me => Roster::ordered([owner.as_str()]),
            Some(owner) if o.heir => Roster::ordered([owner.as_str(), me.as_str()]),
            Some(owner) => Roster::ordered([owner.as_str()]),
            None => Roster::ordered([]),
        };
    }

    /// Feed one event to the loop (a frame's commands are kept).
    fn apply(&mut self, t_rx: f64, event: &Event, scratch: &mut Vec<Effect>) {
        scratch.clear();
        match event {
            Event::State(s) => self.lp.on_state(t_rx, (**s).clone(), scratch),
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
    let mut vehicles: BTreeMap<String, Replaying> = BTreeMap::new();
    let mut scratch = Vec::new();
    for e in entries {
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
            v.apply(e.t_rx, e.event, &mut scratch);
        }
    }
    Ok(vehicles.into_values().map(|v| v.out).collect())
}
