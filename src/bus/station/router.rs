//! Routing: from Zenoh's callbacks to one bounded queue and task per
//! vehicle, and what the vehicle tasks share (the session, the fleet view,
//! the recording, the membership of the stations).

use super::StationConfig;
use super::vehicle::vehicle_task;
use crate::bus::keys::{Keys, Topic};
use crate::bus::wire;
use crate::control::{FleetUpdate, RejectKind, Rejection, Source, Tally};
use crate::record::{Entry, EntryKind, Recorder, now_unix_s};
use crate::telemetry::Fleet;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;
use tokio::sync::{mpsc, oneshot, watch};

/// The recording's id for entries about the station itself (no vehicle id
/// is empty).
pub const STATION_ENTRY_ID: &str = "";

/// The bounded queue of each vehicle task.
const VEHICLE_CAPACITY: usize = 512;

/// What a vehicle task receives.
pub(super) enum VehicleMsg {
    State(Vec<u8>),
    Pixels(Vec<u8>),
    Oversized(Topic, usize),
    Token(bool),
    Request(ConfigRequest),
}

/// A change or a read of one vehicle's controller configuration: the one
/// code path shared by the `config` queryable and the operator channel.
pub(super) struct ConfigRequest {
    pub(super) patch: Option<serde_json::Map<String, serde_json::Value>>,
    pub(super) paused: Option<bool>,
    pub(super) reply: oneshot::Sender<Result<serde_json::Value, String>>,
}

pub(super) struct VehicleContext {
    pub(super) session: zenoh::Session,
    pub(super) keys: Keys,
    pub(super) fleet: Arc<Fleet>,
    pub(super) config: StationConfig,
    pub(super) recorder: Option<Recorder>,
    /// The alive stations (their liveliness tokens), this one included.
    pub(super) members: watch::Receiver<Arc<std::collections::BTreeSet<String>>>,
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
        }
    }

    /// Append one entry to the recording, if recording. A failure is never
    /// fatal: the fleet view (status, dashboard) carries the error while it
    /// lasts, and the log says when it starts and when it ends.
    pub(super) fn record(&self, id: &str, kind: EntryKind, payload: impl serde::Serialize) {
        let Some(r) = &self.recorder else {
            return;
        };
        let result = serde_json::to_value(payload).map_err(|e| e.to_string()).and_then(|p| {
            r.write(&Entry::new(id, kind, now_unix_s(), p))
                .map_err(|e| e.to_string())
        });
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

/// Routes messages straight from Zenoh's callbacks to the vehicle tasks
/// (one bounded channel each), starting a task for a new id. It only takes a
/// lock and calls `try_send` or `spawn`: no Zenoh call, no blocking, and the
/// order of one vehicle's messages is kept from discovery on.
pub(super) struct Router {
    pub(super) ctx: Arc<VehicleContext>,
    pub(super) runtime: tokio::runtime::Handle,
    pub(super) stop: watch::Receiver<bool>,
    pub(super) vehicles: std::sync::RwLock<HashMap<String, mpsc::Sender<VehicleMsg>>>,
    pub(super) tasks: std::sync::Mutex<Vec<tokio::task::JoinHandle<()>>>,
    pub(super) dropped: AtomicU64,
    pub(super) refused: AtomicU64,
    /// Refusals counted here since the last write to the recording, by id
    /// ([`STATION_ENTRY_ID`] for unknown ids; a vehicle's id for messages
    /// dropped at its full queue).
    pub(super) pending: std::sync::Mutex<std::collections::BTreeMap<String, Tally>>,
}

/// Whether `msg` may make an unknown id a vehicle: `Err(None)` when not,
/// but not worth counting.
pub(super) fn admissible(msg: &VehicleMsg) -> Result<(), Option<Rejection>> {
    match msg {
        VehicleMsg::Token(true) => Ok(()),
        VehicleMsg::Token(false) | VehicleMsg::Request(_) => Err(None),
        VehicleMsg::State(b) => wire::decode_state(b)
            .map(|_| ())
            .map_err(|e| Some(Rejection::decoding(Source::State, &e))),
        VehicleMsg::Pixels(b) => wire::decode_pixels(b)
            .map(|_| ())
            .map_err(|e| Some(Rejection::decoding(Source::Pixels, &e))),
        VehicleMsg::Oversized(topic, len) => {
            let source = if *topic == Topic::Pixels {
                Source::Pixels
            } else {
                Source::State
            };
            let e = wire::WireError::TooLarge {
                len: *len,
                max: wire::MAX_PAYLOAD_BYTES,
            };
            Err(Some(Rejection::decoding(source, &e)))
        }
    }
}

impl Router {
    /// Hand `msg` to vehicle `id`'s task, creating it if needed: a vehicle
    /// exists only after a valid message or its liveliness token.
    pub(super) fn route(self: &Arc<Self>, id: &str, msg: VehicleMsg) {
        let msg = {
            let map = self.vehicles.read().unwrap_or_else(|e| e.into_inner());
            match map.get(id) {
                Some(tx) => return self.deliver(id, tx, msg),
                None => msg,
            }
        };
        if let Err(refusal) = admissible(&msg) {
            if let Some(r) = refusal {
                self.refuse_unknown(id, &r);
            }
            return;
        }
        let mut map = self.vehicles.write().unwrap_or_else(|e| e.into_inner());
        if !map.contains_key(id) {
            if map.len() >= self.ctx.config.max_vehicles {
                if self.refused.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!(%id, max = self.ctx.config.max_vehicles, "refusing a vehicle beyond max_vehicles");
                }
                self.ctx.fleet.refuse_unknown(1, "a vehicle beyond max_vehicles");
                return;
            }
            let (tx, rx) = mpsc::channel(VEHICLE_CAPACITY);
            let task = self
                .runtime
                .spawn(vehicle_task(self.clone(), id.to_owned(), rx, self.stop.clone()));
            let mut tasks = self.tasks.lock().unwrap_or_else(|e| e.into_inner());
            tasks.retain(|t| !t.is_finished());
            tasks.push(task);
            map.insert(id.to_owned(), tx);
        }
        if let Some(tx) = map.get(id) {
            self.deliver(id, tx, msg);
        }
    }

    /// A message for an unknown id that cannot create a vehicle: counted
    /// for the station, aggregated in the recording, logged once per kind.
    pub(super) fn refuse_unknown(&self, id: &str, r: &Rejection) {
        let (kind, reason) = (r.kind.as_str(), r.reason.as_str());
        self.ctx.fleet.refuse_unknown(1, reason);
        if self.count(STATION_ENTRY_ID, kind, reason) {
            tracing::warn!(
                id = %wire::printable(id),
                "refused a message for an unknown vehicle: {reason} (further `{kind}` refusals are counted, not logged)"
            );
        }
    }

    /// Count a refusal for `id` in the pending tallies; true the first time
    /// this kind is seen for it.
    pub(super) fn count(&self, id: &str, kind: &str, reason: &str) -> bool {
        let mut pending = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        pending.entry(id.to_owned()).or_default().add(kind, reason)
    }

    /// Write the pending tallies to the recording (one entry per id).
    pub(super) fn flush_pending(&self) {
        let taken: Vec<(String, serde_json::Value)> = {
            let mut pending = self.pending.lock().unwrap_or_else(|e| e.into_inner());
            let known = self.vehicles.read().unwrap_or_else(|e| e.into_inner());
            // Tallies of forgotten vehicles go once they are written.
            pending.retain(|id, t| id.is_empty() || known.contains_key(id) || !t.is_empty());
            pending
                .iter_mut()
                .filter_map(|(id, t)| t.take().map(|p| (id.clone(), p)))
                .collect()
        };
        for (id, p) in taken {
            self.ctx.record(&id, EntryKind::Rejected, p);
        }
    }

    /// Forget vehicle `id` (its task is ending).
    pub(super) fn forget(&self, id: &str) {
        self.vehicles.write().unwrap_or_else(|e| e.into_inner()).remove(id);
        self.ctx.fleet.remove(id);
    }

    /// Hand a config request to an existing vehicle's task.
    pub(super) fn request(&self, id: &str, req: ConfigRequest) {
        let map = self.vehicles.read().unwrap_or_else(|e| e.into_inner());
        match map.get(id) {
            Some(tx) => self.deliver(id, tx, VehicleMsg::Request(req)),
            None => {
                let _ = req.reply.send(Err(format!("unknown vehicle `{id}`")));
            }
        }
    }

    pub(super) fn deliver(&self, id: &str, tx: &mpsc::Sender<VehicleMsg>, msg: VehicleMsg) {
        use mpsc::error::TrySendError::{Closed, Full};
        match tx.try_send(msg) {
            Ok(()) | Err(Closed(_)) => {}
            Err(Full(VehicleMsg::Request(req))) => {
                let _ = req.reply.send(Err("station busy: try again".to_owned()));
            }
            Err(Full(_)) => {
                if self.dropped.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!(%id, "a vehicle queue is full: dropping messages");
                }
                let r = Rejection::new(
                    Source::Station,
                    RejectKind::QueueFull,
                    "station queue for this vehicle full: message dropped",
                );
                self.ctx.fleet.reject_kind(id, &r.label(), &r.reason);
                self.count(id, r.kind.as_str(), &r.reason);
            }
        }
    }
}
