//! Routing: from Zenoh's callbacks to one bounded queue and task per
//! vehicle, and the counting of what no vehicle task can take. A new id
//! becomes a vehicle only once `admission` admits it; a camera frame is
//! decoded here, so that only a valid one can take the vehicle's frame slot.

use super::admission::{Admission, Sign, Verdict};
use super::context::{ConfigRequest, VehicleContext, VehicleMsg};
use super::error::{StationError, declare_err};
use super::inbox::{FrameCounts, FrameSlot};
use super::task::vehicle_task;
use crate::control::event::RejectedEvent;
use crate::control::{RejectKind, Rejection, Source, Tally};
use crate::record::Event;
use crate::wire;
use crate::wire::keys::{Keys, Topic};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

/// The recording's id for entries about the station itself (no vehicle id
/// is empty).
pub const STATION_ENTRY_ID: &str = "";

/// The bounded queue of each vehicle task.
const VEHICLE_CAPACITY: usize = 512;

/// A vehicle task's inputs: its bounded queue (states, tokens, requests,
/// in order) and its frame slot.
pub(super) struct Inbox {
    pub(super) tx: mpsc::Sender<VehicleMsg>,
    pub(super) frame: Arc<FrameSlot>,
}

/// Routes messages straight from Zenoh's callbacks to the vehicle tasks
/// (one bounded channel and one frame slot each), starting a task for a
/// new id. It only takes a
/// lock and calls `try_send` or `spawn`: no Zenoh call, no blocking, and the
/// order of one vehicle's messages is kept from discovery on.
pub(super) struct Router {
    pub(super) ctx: Arc<VehicleContext>,
    pub(super) runtime: tokio::runtime::Handle,
    pub(super) stop: watch::Receiver<bool>,
    pub(super) vehicles: std::sync::RwLock<HashMap<String, Inbox>>,
    pub(super) frames: Arc<FrameCounts>,
    pub(super) tasks: std::sync::Mutex<Vec<tokio::task::JoinHandle<()>>>,
    pub(super) dropped: AtomicU64,
    pub(super) refused: AtomicU64,
    /// Refusals counted here since the last write to the recording, by id
    /// ([`STATION_ENTRY_ID`] for unknown ids; a vehicle's id for messages
    /// dropped at its full queue).
    pub(super) pending: std::sync::Mutex<std::collections::BTreeMap<String, Tally>>,
    /// The ids not admitted yet, and the admission rate.
    pub(super) admission: std::sync::Mutex<Admission>,
}

/// Whether `msg` may make an unknown id a vehicle: `Err(None)` when not,
/// but not worth counting.
pub(super) fn admissible(msg: &VehicleMsg) -> Result<(), Option<Rejection>> {
    match msg {
        VehicleMsg::Token(true) => Ok(()),
        VehicleMsg::Frame(b) => wire::decode_pixels(b)
            .map(|_| ())
            .map_err(|e| Some(Rejection::decoding(Source::Pixels, &e))),
        VehicleMsg::Token(false) | VehicleMsg::Request(_) => Err(None),
        VehicleMsg::State(b) => wire::decode_state(b)
            .map(|_| ())
            .map_err(|e| Some(Rejection::decoding(Source::State, &e))),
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
    /// exists only once `admission` admits it (its liveliness token, or
    /// valid messages over a second; at a bounded rate).
    pub(super) fn route(self: &Arc<Self>, id: &str, msg: VehicleMsg) {
        let msg = {
            let map = self.vehicles.read().unwrap_or_else(|e| e.into_inner());
            match map.get(id) {
                Some(inbox) => return self.deliver(id, inbox, msg),
                None => msg,
            }
        };
        let sign = match &msg {
            VehicleMsg::Token(true) => Sign::Token,
            VehicleMsg::Token(false) => {
                self.lock_admission().token_gone(id);
                return;
            }
            _ => Sign::Message,
        };
        if let Err(refusal) = admissible(&msg) {
            if let Some(r) = refusal {
                self.refuse_unknown(id, &r);
            }
            return;
        }
        let verdict = self.lock_admission().observe(id, sign, Instant::now());
        if verdict != Verdict::Admit {
            self.ctx.fleet.station_update(|s| s.unadmitted += 1);
            let r = Rejection::new(Source::Station, RejectKind::Unadmitted, verdict.reason());
            return self.refuse_unknown(id, &r);
        }
        self.ctx.fleet.station_update(|s| s.admitted += 1);
        let mut map = self.vehicles.write().unwrap_or_else(|e| e.into_inner());
        if !map.contains_key(id) {
            let max = self.ctx.config.tracked_limit();
            if map.len() >= max {
                if self.refused.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!(%id, max, "refusing a vehicle beyond max_tracked");
                }
                self.ctx.fleet.refuse_unknown(1, "a vehicle beyond max_tracked");
                return;
            }
            let (tx, rx) = mpsc::channel(VEHICLE_CAPACITY);
            let frame = Arc::new(FrameSlot::default());
            let task = self.runtime.spawn({
                let (router, id) = (self.clone(), id.to_owned());
                let task = vehicle_task(self.ctx.clone(), id.clone(), rx, frame.clone(), self.stop.clone());
                async move {
                    if task.await {
                        router.forget(&id);
                    }
                }
            });
            let mut tasks = self.tasks.lock().unwrap_or_else(|e| e.into_inner());
            tasks.retain(|t| !t.is_finished());
            tasks.push(task);
            map.insert(id.to_owned(), Inbox { tx, frame });
        }
        if let Some(inbox) = map.get(id) {
            self.deliver(id, inbox, msg);
        }
    }

    fn lock_admission(&self) -> std::sync::MutexGuard<'_, Admission> {
        self.admission.lock().unwrap_or_else(|e| e.into_inner())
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
        let taken: Vec<(String, RejectedEvent)> = {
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
            self.ctx.record(&id, || Event::Rejected(p));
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
            Some(inbox) => self.deliver(id, inbox, VehicleMsg::Request(Box::new(req))),
            None => {
                let _ = req.reply.send(Err(format!("unknown vehicle `{id}`")));
            }
        }
    }

    pub(super) fn deliver(&self, id: &str, inbox: &Inbox, msg: VehicleMsg) {
        use mpsc::error::TrySendError::{Closed, Full};
        let msg = match msg {
            VehicleMsg::Frame(bytes) => {
                // Decoded before it may take the slot: garbage never
                // displaces a good frame waiting for its turn.
                let p = match wire::decode_pixels(&bytes) {
                    Ok(p) => p,
                    Err(e) => {
                        let r = Rejection::decoding(Source::Pixels, &e);
                        self.ctx.fleet.reject_kind(id, &r.label(), &r.reason);
                        self.count(id, r.kind.as_str(), &r.reason);
                        return;
                    }
                };
                self.frames.received.fetch_add(1, Ordering::Relaxed);
                if inbox.frame.put(Instant::now(), p) {
                    self.frames.superseded.fetch_add(1, Ordering::Relaxed);
                    self.drop_counted(
                        id,
                        RejectKind::Superseded,
                        "pixels: a newer frame arrived before this one's turn: dropped",
                    );
                }
                return;
            }
            msg => msg,
        };
        match inbox.tx.try_send(msg) {
            Ok(()) | Err(Closed(_)) => {}
            Err(Full(VehicleMsg::Request(req))) => {
                let _ = req.reply.send(Err("station busy: try again".to_owned()));
            }
            Err(Full(_)) => {
                if self.dropped.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!(%id, "a vehicle queue is full: dropping messages");
                }
                self.drop_counted(
                    id,
                    RejectKind::QueueFull,
                    "station queue for this vehicle full: message dropped",
                );
            }
        }
    }

    /// A message the station drops for vehicle `id` (not the vehicle's
    /// fault): counted in the fleet view and the recording's tally.
    fn drop_counted(&self, id: &str, kind: RejectKind, reason: &str) {
        let r = Rejection::new(Source::Station, kind, reason);
        self.ctx.fleet.reject_kind(id, &r.label(), &r.reason);
        self.count(id, r.kind.as_str(), &r.reason);
    }
}

/// Subscribe to every vehicle's `pixels`, `state` and liveliness token,
/// each sample routed by `router` to its vehicle (a key that is not
/// `PREFIX/uav/<id>/<topic>` is ignored, logged once).
pub(super) async fn declare_inputs(
    session: &zenoh::Session,
    keys: &Keys,
    router: &Arc<Router>,
) -> Result<Vec<Subscriber<()>>, StationError> {
    let bad_keys = Arc::new(AtomicU64::new(0));
    let mut subs = Vec::new();
    for topic in [Topic::Pixels, Topic::State] {
        let (router, k, bad_keys) = (router.clone(), keys.clone(), bad_keys.clone());
        let sub = session
            .declare_subscriber(keys.all(topic))
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let Ok((id, _)) = k.parse_uav(key) else {
                    if bad_keys.fetch_add(1, Ordering::Relaxed) == 0 {
                        tracing::warn!(key, "ignoring a key that is not PREFIX/uav/<id>/<topic>");
                    }
                    return;
                };
                let bytes = sample.payload();
                let msg = if bytes.len() > wire::MAX_PAYLOAD_BYTES {
                    VehicleMsg::Oversized(topic, bytes.len())
                } else if topic == Topic::Pixels {
                    VehicleMsg::Frame(bytes.to_bytes().into_owned())
                } else {
                    VehicleMsg::State(bytes.to_bytes().into_owned())
                };
                router.route(id, msg);
            })
            .await
            .map_err(|e| declare_err(&keys.all(topic), e))?;
        subs.push(sub);
    }
    let (router, k) = (router.clone(), keys.clone());
    let alive = session
        .liveliness()
        .declare_subscriber(keys.all(Topic::Alive))
        .history(true)
        .callback(move |sample| {
            if let Ok((id, Topic::Alive)) = k.parse_uav(sample.key_expr().as_str()) {
                // A full vehicle queue drops the event; the data timeout
                // still catches a loss.
                router.route(id, VehicleMsg::Token(sample.kind() == SampleKind::Put));
            }
        })
        .await
        .map_err(|e| declare_err(&keys.all(Topic::Alive), e))?;
    subs.push(alive);
    Ok(subs)
}

/// Write the refusals counted for unknown ids to the recording, one line
/// per second at most, until `stop`.
pub(super) fn spawn_pending_flush(router: Arc<Router>, mut stop: watch::Receiver<bool>) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = stop.changed() => break,
            }
            router.flush_pending();
        }
    })
}
