//! What the per-vehicle loop asks its host to do: [`Effect`]s in order (a
//! command and a status to publish, entries to record, fleet-view updates,
//! a claim token, forgetting the vehicle). Data only: the loop
//! (`control`) makes them, the hosts (the station's task, the simulator's
//! runner, replay) carry them out.

use super::event::Event;
use crate::wire::{AutopilotRefusal, Cmd, LinkState, Sample, Status};

/// What the loop asks its host to do, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Publish this command; once it is out, record it
    /// ([`Event::Command`]) and call [`VehicleLoop::command_sent`](super::VehicleLoop::command_sent).
    Command(Cmd),
    /// Publish this status.
    Status(Status),
    /// Record this event.
    Record(Event),
    /// One control step as the dashboard shows it: record it
    /// ([`Event::Sample`]) and give it to the fleet view; `commanded`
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
    /// Requests the vehicle says its autopilot refused, and the last.
    AutopilotRefused {
        /// How many so far.
        count: u64,
        /// The last one.
        last: Option<AutopilotRefusal>,
    },
}
