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

use super::{Effect, LoopConfig, Membership, VehicleLoop};
use crate::config::Params;
use crate::record::{Entry, EntryKind};
use crate::wire::ownership::Roster;
use crate::wire::{Cmd, Pixels, State};
use std::collections::BTreeMap;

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

fn field<T: serde::de::DeserializeOwned>(e: &Entry, name: &str) -> Result<T, String> {
    let v = e.payload.get(name).ok_or_else(|| {
        format!(
            "entry {} ({:?}): no `{name}` (recorded by an older station?)",
            e.seq, e.kind
        )
    })?;
    serde_json::from_value(v.clone()).map_err(|err| format!("entry {} ({:?}): `{name}`: {err}", e.seq, e.kind))
}

fn payload<T: serde::de::DeserializeOwned>(e: &Entry) -> Result<T, String> {
    serde_json::from_value(e.payload.clone()).map_err(|err| format!("entry {} ({:?}): {err}", e.seq, e.kind))
}

/// Replay `entries` (one recording, in order) through the loop.
///
/// # Errors
/// An entry the replay needs but cannot read (a vehicle recorded without
/// its parameters, by an older station; a malformed payload).
pub fn commands(entries: &[Entry]) -> Result<Vec<Replayed>, String> {
    let mut vehicles: BTreeMap<String, Replaying> = BTreeMap::new();
    let mut scratch = Vec::new();
    for e in entries {
        if e.kind == EntryKind::Vehicle {
            let config: LoopConfig = field(e, "loop")?;
            let params: Params = field(e, "params")?;
            let lp = VehicleLoop::new(&e.id, config.clone(), params, e.t_rx, &mut scratch);
            let replaying = Replaying {
                lp,
                owner: Roster::of([config.station.as_str()]),
                out: Replayed {
                    id: e.id.clone(),
                    recorded: Vec::new(),
                    replayed: Vec::new(),
                },
            };
            vehicles.insert(e.id.clone(), replaying);
            continue;
        }
        let Some(v) = vehicles.get_mut(&e.id) else {
            continue;
        };
        scratch.clear();
        match e.kind {
            EntryKind::State => v.lp.on_state(e.t_rx, payload::<State>(e)?, &mut scratch),
            EntryKind::Pixels => {
                let members = Membership::new(&v.owner, 0);
                v.lp.on_pixels(e.t_rx, payload::<Pixels>(e)?, members, &mut scratch);
                for fx in scratch.drain(..) {
                    if let Effect::Command(c) = fx {
                        v.lp.command_sent(e.t_rx);
                        v.out.replayed.push(c);
                    }
                }
            }
            EntryKind::Command => v.out.recorded.push(payload(e)?),
            EntryKind::Paused => v.lp.set_paused(field(e, "paused")?, &mut scratch),
            EntryKind::Params => v.lp.set_params(field(e, "params")?, &mut scratch),
            EntryKind::Link => {
                if e.payload.get("restarted").is_some() {
                    v.lp.reset();
                }
                if let Some(owner) = e.payload.get("owner") {
                    let owner: Option<String> = serde_json::from_value(owner.clone()).map_err(|err| err.to_string())?;
                    // The station stood by as the heir unless it says it
                    // did not (a recording from before heirs: every
                    // standby ran the controller).
                    let heir = e.payload.get("heir").and_then(serde_json::Value::as_bool) != Some(false);
                    let me = v.lp.config().station.clone();
                    v.owner = match owner {
                        Some(o) if o == me => Roster::ordered([o.as_str()]),
                        Some(o) if heir => Roster::ordered([o.as_str(), me.as_str()]),
                        Some(o) => Roster::ordered([o.as_str()]),
                        None => Roster::ordered([]),
                    };
                }
                if e.payload.get("link").and_then(|l| l.as_str()) == Some("stale")
                    && e.payload.get("uncommanded").is_none()
                    && e.payload.get("owner").is_none()
                    && e.payload.get("commanding").is_none()
                {
                    v.lp.mark_stale(e.t_rx, &mut scratch);
                }
            }
            _ => {}
        }
    }
    Ok(vehicles.into_values().map(|v| v.out).collect())
}
