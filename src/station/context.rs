//! What the station's tasks share: the messages a vehicle task receives,
//! and the context every vehicle task holds (the session, the fleet view,
//! the recording, the membership of the stations).

use super::StationConfig;
use super::inbox::FrameCounts;
use super::slots::SlotStore;
use crate::control::FleetUpdate;
use crate::record::{Entry, Event, Recorder, now_unix_s};
use crate::telemetry::Fleet;
use crate::wire::keys::{Keys, Topic};
use crate::wire::ownership::Roster;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;
use tokio::sync::{oneshot, watch};

/// What a vehicle task receives.
pub(super) enum VehicleMsg {
    State(Vec<u8>),
    /// A camera frame: it goes to the vehicle's frame slot, not its queue.
    Frame(Vec<u8>),
    Oversized(Topic, usize),
    Token(bool),
    /// A change or read of its configuration (boxed: a change is large).
    Request(Box<ConfigRequest>),
}

/// A change or a read (the empty change) of one vehicle's configuration:
/// the one code path shared by the `config` queryable and the operator
/// channel.
pub(super) struct ConfigRequest {
    pub(super) change: crate::wire::Change,
    pub(super) reply: oneshot::Sender<Result<serde_json::Value, String>>,
}

pub(super) struct VehicleContext {
    pub(super) session: zenoh::Session,
    pub(super) keys: Keys,
    pub(super) fleet: Arc<Fleet>,
    pub(super) config: StationConfig,
    pub(super) recorder: Option<Recorder>,
    /// The alive stations, their capacities, the full ones and the claims
    /// (their liveliness tokens), this station included.
    pub(super) roster: watch::Receiver<Arc<Roster>>,
    /// This station's command slots (`max_vehicles`).
    pub(super) slots: Arc<SlotStore>,
    /// The station's frame counters.
    pub(super) frames: Arc<FrameCounts>,
    /// Whether the recording is failing now (its error is in the fleet view).
    pub(super) record_failing: std::sync::atomic::AtomicBool,
    /// The station's monotonic clock starts here ([`VehicleContext::now`]).
    pub(super) started: Instant,
}

impl VehicleContext {
    /// Seconds since the station started: the loops' `now`.
    pub(super) fn now(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// The instant of a loops' `now` (seconds since the station started).
    pub(super) fn instant_at(&self, now: f64) -> tokio::time::Instant {
        let at = self.started + std::time::Duration::from_secs_f64(now.max(0.0));
        tokio::time::Instant::from_std(at)
    }

    /// Carry a loop's fleet-view update into the fleet store.
    pub(super) fn fleet_update(&self, id: &str, update: FleetUpdate) {
        let fleet = &self.fleet;
        match update {
            FleetUpdate::Rejected { label, reason } => fleet.reject_kind(id, &label, &reason),
            FleetUpdate::Link(link) => fleet.set_link(id, link),
            FleetUpdate::Paused(paused) => fleet.set_paused(id, paused),
            FleetUpdate::Failsafe(failsafe) => fleet.set_failsafe(id, failsafe),
            FleetUpdate::Owner(owner) => fleet.set_owner(id, owner),
            FleetUpdate::Uncommanded(reason) => fleet.set_uncommanded(id, reason),
            FleetUpdate::VehicleRefused(n) => fleet.set_vehicle_refused(id, n),
            FleetUpdate::AutopilotRefused { count, last } => fleet.set_autopilot_refused(id, count, last),
        }
    }

    /// Append one entry to the recording, if recording (`event` is made
    /// only then). A failure is never
    /// fatal: the fleet view (status, dashboard) carries the error while it
    /// lasts, and the log says when it starts and when it ends.
    pub(super) fn record(&self, id: &str, event: impl FnOnce() -> Event) {
        let Some(r) = &self.recorder else {
            return;
        };
        let result = r
            .write(&Entry::new(id, now_unix_s(), event()))
            .map_err(|e| e.to_string());
        match result {
            Ok(_) => {
                if self.record_failing.swap(false, Ordering::Relaxed) {
                    self.fleet.set_recording_error(None);
                    tracing::info!("the recording is written again");
                }
            }
            Err(e) => {
                if !self.record_failing.swap(true, Ordering::Relaxed) {
                    tracing::error!("cannot write the recording: entries are being lost: {e}");
                }
                self.fleet.set_recording_error(Some(e));
            }
        }
    }
}
