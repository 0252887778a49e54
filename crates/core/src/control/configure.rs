//! A change of a vehicle's configuration in the loop: an operator's or a
//! peer's [`wire::Change`] applied to the parameters in force (validated as
//! a whole) and the pause, each recorded. It decides nothing about the
//! step; the loop (`control`) owns the rest of the vehicle's state.

use super::event::{ChangeEvent, Event, ParamsEvent, PausedEvent};
use super::{Effect, FleetUpdate, VehicleLoop};
use crate::config::Params;
use crate::controller::feasible;
use crate::wire;

impl VehicleLoop {
    /// A change of the vehicle's configuration (an operator's, a `config`
    /// get's, another station's forward): its parameters, validated as a
    /// whole, and/or a pause. A change that changes anything is recorded
    /// (a `change` entry) before what it brings about, refused or not; the
    /// empty change is a read. Returns the `config` reply.
    ///
    /// # Errors
    /// A message naming the field at fault and its range, or the parameter
    /// that leaves no orbit to fly ([`feasible::flyable`]); nothing changes
    /// then.
    pub fn configure(&mut self, change: &wire::Change, out: &mut Vec<Effect>) -> Result<wire::ConfigReply, String> {
        if !change.is_empty() {
            // Valid field by field and as a whole, and flyable: a change
            // that leaves no orbit inside R_M - dR is refused as well.
            let applied = change
                .applied_to(&self.params)
                .map_err(|e| e.to_string())
                .and_then(|p| feasible::flyable(&p).map(|()| p));
            out.push(Effect::Record(Event::Change(Box::new(ChangeEvent {
                change: change.clone(),
                refused: applied.as_ref().err().cloned(),
            }))));
            let params = applied?;
            if change.changes_params() {
                self.set_params(params, out);
                tracing::info!(id = %self.id, "controller parameters changed");
            }
            if let Some(paused) = change.paused {
                self.set_paused(paused, out);
            }
        }
        Ok(wire::ConfigReply {
            schema: wire::SCHEMA,
            id: self.id.clone(),
            method: self.config.method.as_str().to_owned(),
            params: self.params.clone(),
        })
    }

    /// Put `params` (validated) in force, and record them.
    pub fn set_params(&mut self, params: Params, out: &mut Vec<Effect>) {
        self.controller.set_params(&params);
        self.params = params;
        out.push(Effect::Record(Event::Params(Box::new(ParamsEvent {
            params: self.params.clone(),
        }))));
    }

    /// Pause (loiter, gimbal held) or resume control.
    pub fn set_paused(&mut self, paused: bool, out: &mut Vec<Effect>) {
        if paused != self.paused {
            self.paused = paused;
            out.push(Effect::Fleet(FleetUpdate::Paused(paused)));
            out.push(Effect::Record(Event::Paused(PausedEvent { paused })));
            tracing::info!(id = %self.id, paused, "operator pause state changed");
        }
    }
}
