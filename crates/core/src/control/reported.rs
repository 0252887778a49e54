//! What a vehicle's `state` reports of itself beyond its attitude: its
//! command acceptance (the failsafe, the station and term it follows, the
//! commands it refused, the rates it applies) and the requests its
//! autopilot refused. The loop keeps the latest ([`Reported`]) for the
//! uncommanded and ownership rules and the command's clamps, and turns
//! what changed into fleet-view updates; it owns no rule itself.

use super::{Effect, FleetUpdate, VehicleLoop};
use crate::wire::{self, State};

/// What a vehicle's `state` reports of its command acceptance and its
/// autopilot's refusals.
#[derive(Debug, Default, Clone, PartialEq)]
pub(super) struct Reported {
    pub(super) failsafe: bool,
    pub(super) cmd_station: Option<String>,
    pub(super) cmd_term: Option<u64>,
    pub(super) cmds_refused: u64,
    pub(super) cmd_refusal: Option<String>,
    /// The yaw, pan and tilt rates the vehicle announces it applies.
    pub(super) rate_limits: Option<[f64; 3]>,
    /// Requests its autopilot refused, and the last.
    pub(super) autopilot_refused: u64,
    pub(super) autopilot_refusal: Option<wire::AutopilotRefusal>,
}

impl VehicleLoop {
    /// Take what the vehicle's state says of its command acceptance.
    pub(super) fn report(&mut self, s: &State, out: &mut Vec<Effect>) {
        self.applied.report(s.t, s.cmd_seq, s.cmd_station.as_deref());
        let r = Reported {
            failsafe: s.failsafe == Some(true),
            cmd_station: s.cmd_station.clone(),
            cmd_term: s.cmd_term,
            cmds_refused: s.cmds_refused.unwrap_or(0),
            cmd_refusal: s.cmd_refusal.clone(),
            rate_limits: s.rate_limits,
            autopilot_refused: s.autopilot_refused.unwrap_or(0),
            autopilot_refusal: s.autopilot_refusal.clone(),
        };
        if r.cmds_refused != self.reported.cmds_refused {
            if r.cmds_refused > self.reported.cmds_refused {
                tracing::warn!(
                    id = %self.id,
                    refused = r.cmds_refused,
                    last = r.cmd_refusal.as_deref().unwrap_or("?"),
                    "the vehicle refused commands"
                );
            }
            out.push(Effect::Fleet(FleetUpdate::VehicleRefused(r.cmds_refused)));
        }
        self.autopilot_refusals(&r, out);
        self.reported = r;
    }

    /// What the vehicle's state says of its autopilot's refusals, into the
    /// fleet view when it changed. A rise is logged with the last refusal,
    /// as a warning when it is another request or answer than the one
    /// before (a request refused again at every resend warns once).
    fn autopilot_refusals(&self, r: &Reported, out: &mut Vec<Effect>) {
        let before = &self.reported;
        if (r.autopilot_refused, &r.autopilot_refusal) == (before.autopilot_refused, &before.autopilot_refusal) {
            return;
        }
        if r.autopilot_refused > before.autopilot_refused {
            let key = |l: &wire::AutopilotRefusal| (l.request.clone(), l.command, l.result);
            let again = r.autopilot_refusal.as_ref().map(key) == before.autopilot_refusal.as_ref().map(key);
            // Validated texts: printable ASCII, bounded.
            let (request, answer) = r
                .autopilot_refusal
                .as_ref()
                .map_or(("?", "?"), |l| (l.request.as_str(), l.answer.as_str()));
            let refused = r.autopilot_refused;
            if again {
                tracing::debug!(id = %self.id, refused, request, answer, "the vehicle's autopilot refused a request again");
            } else {
                tracing::warn!(id = %self.id, refused, request, answer, "the vehicle's autopilot refused a request");
            }
        }
        out.push(Effect::Fleet(FleetUpdate::AutopilotRefused {
            count: r.autopilot_refused,
            last: r.autopilot_refusal.clone(),
        }));
    }
}
