//! What the per-vehicle loop asks its host to do: [`Effect`]s in order (a
//! command and a status to publish, entries to record, fleet-view updates,
//! a claim token, forgetting the vehicle). Data only: the loop
//! (`control`) makes them, the hosts (the station's task, the simulator's
//! runner, replay) carry them out.

use crate::record::EntryKind;
use crate::wire::{Cmd, LinkState, Pixels, Sample, State, Status};
use serde::Serialize;

/// What the loop asks its host to do, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Publish this command; once it is out, record it
    /// ([`EntryKind::Command`]) and call [`VehicleLoop::command_sent`](super::VehicleLoop::command_sent).
    Command(Cmd),
    /// Publish this status.
    Status(Status),
    /// Record this entry.
    Record(EntryKind, Payload),
    /// One control step as the dashboard shows it: record it
    /// ([`EntryKind::Sample`]) and give it to the fleet view; `commanded`
    /// when a command went out for it.
    Sample {
        /// The step.
        sample: Box<Sample>,
        /// Whether a command went out for it.
        commanded: bool,
    },
    /// Update the fleet view.
    Fleet(FleetUpdate),
    /// This station owns or commands the vehicle with this term
    /// (`Some(term)`: declare its claim token
    /// `PREFIX/claim/<vehicle>/<station>/<term>` in place of any previous
    /// one) or no longer (`None`: undeclare it).
    Claim(Option<u64>),
    /// The vehicle was stale for `forget_stale_s`: forget it (its task,
    /// its row).
    Forget,
}

/// A recording entry's payload.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// An accepted state.
    State(Box<State>),
    /// An accepted frame.
    Pixels(Pixels),
    /// Anything else, as JSON.
    Json(serde_json::Value),
}

impl Serialize for Payload {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Payload::State(x) => x.serialize(s),
            Payload::Pixels(x) => x.serialize(s),
            Payload::Json(x) => x.serialize(s),
        }
    }
}

/// A change to the vehicle's row in the fleet view.
#[derive(Debug, Clone, PartialEq)]
pub enum FleetUpdate {
    /// A message was rejected: its label and reason.
    Rejected {
        /// `source:kind`.
        label: String,
        /// In words.
        reason: String,
    },
    /// The link state changed.
    Link(LinkState),
    /// The operator's pause changed.
    Paused(bool),
    /// Whether the vehicle reports its failsafe (per frame).
    Failsafe(bool),
    /// The owning station, by the ownership rule.
    Owner(Option<String>),
    /// Why the vehicle is uncommanded, or `None` when it is commanded again.
    Uncommanded(Option<String>),
    /// Commands the vehicle says it refused.
    VehicleRefused(u64),
}

/// A link entry for the recording (`EntryKind::Link`).
pub(crate) fn link_entry(payload: serde_json::Value) -> Effect {
    Effect::Record(EntryKind::Link, Payload::Json(payload))
}
