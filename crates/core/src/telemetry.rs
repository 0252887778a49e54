//! The station's live view of the fleet: what the Zenoh edge writes after
//! every control step and the dashboard reads.
//!
//! It is bounded everywhere: each vehicle keeps a ring of its most recent
//! samples, and the live channel is a bounded broadcast that drops the oldest
//! events for a slow reader rather than growing. It knows nothing of Zenoh or
//! HTTP; operator actions reach the station through [`OperatorRequest`]s on
//! a bounded channel that the station owns.

use prometheus_client::metrics::histogram::Histogram;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;
use tokio::sync::{broadcast, oneshot};

use crate::wire::Mode;
pub use crate::wire::{LinkState, Sample, StationSummary, VehicleSummary};

/// The one-word state of a vehicle, worst first: the dashboard's label
/// (`web/app/app.js` `stateOf` applies the same order) and the `state` label
/// of the `keepsight_vehicles` gauge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleState {
    /// No data within the timeout, or its liveliness token vanished.
    Stale,
    /// Paused by the operator.
    Paused,
    /// The target is not seen.
    Lost,
    /// `R > R_M`.
    OutOfRange,
    /// The solver ran out of time or the fallback command was used.
    Fallback,
    /// Registered, no control step yet.
    NoData,
    /// Tracking inside `R_M`.
    Ok,
}

impl VehicleState {
    /// Every state, worst first.
    pub const ALL: [Self; 7] = [
        Self::Stale,
        Self::Paused,
        Self::Lost,
        Self::OutOfRange,
        Self::Fallback,
        Self::NoData,
        Self::Ok,
    ];

    /// The snake-case name (`out_of_range`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Stale => "stale",
            Self::Paused => "paused",
            Self::Lost => "lost",
            Self::OutOfRange => "out_of_range",
            Self::Fallback => "fallback",
            Self::NoData => "no_data",
            Self::Ok => "ok",
        }
    }
}

impl VehicleSummary {
    /// This vehicle's state, worst first.
    pub fn state(&self) -> VehicleState {
        let s = self.last.as_ref();
        if self.link == LinkState::Stale {
            VehicleState::Stale
        } else if self.paused || s.is_some_and(|s| s.mode == Mode::Paused) {
            VehicleState::Paused
        } else if let Some(s) = s {
            match s.range_m {
                _ if s.mode == Mode::Lost => VehicleState::Lost,
                None => VehicleState::Lost,
                Some(r) if r > s.range_limit_m => VehicleState::OutOfRange,
                Some(_) if s.is_fallback() => VehicleState::Fallback,
                Some(_) => VehicleState::Ok,
            }
        } else {
            VehicleState::NoData
        }
    }
}

impl Sample {
    /// Whether this step used the fallback command or the solver ran out of
    /// time.
    pub fn is_fallback(&self) -> bool {
        self.mode == Mode::Fallback || self.solver == "out_of_time"
    }
}

/// Upper bounds of the solve-time and frame-latency histogram buckets,
/// seconds: 50 us to 250 ms (a frame period at 16 Hz is 62.5 ms).
pub const LATENCY_BUCKETS_S: [f64; 13] = [
    5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 2.5e-2, 5e-2, 0.0625, 0.1, 0.25,
];

/// Most distinct rejection kinds counted per vehicle; further kinds are
/// counted as [`OTHER_REJECTION`] (so a metric's label set stays bounded).
pub const MAX_REJECTION_KINDS: usize = 32;

/// The rejection kind of a rejection given without one, or beyond
/// [`MAX_REJECTION_KINDS`].
pub const OTHER_REJECTION: &str = "other";

/// A gap between two control steps longer than this (a stale link, a
/// pause in the data) counts at most this much towards the time outside
/// `R_M`, seconds.
pub const MAX_STEP_GAP_S: f64 = 1.0;

/// One vehicle's operational counters, kept by the [`Fleet`] beside its
/// summary (for `/metrics`): everything the summary does not count.
#[derive(Debug, Clone)]
pub struct VehicleOps {
    /// Vehicle-clock seconds with `R > R_M` (each step's interval up to the
    /// previous step, at most [`MAX_STEP_GAP_S`]).
    pub seconds_outside: f64,
    /// Control steps that used the fallback command or ran out of time.
    pub fallbacks: u64,
    /// Entries into the vehicle's onboard failsafe (its `state` says
    /// `failsafe: true` after `false` or nothing).
    pub failsafes: u64,
    /// Rejected messages by kind (`pixels:order`, `state:malformed`, ...).
    pub rejections: BTreeMap<String, u64>,
    /// Solve time of every control step, seconds.
    pub solve_time: Histogram,
    /// From a frame reaching the vehicle's control task to its control step
    /// being recorded (command and status published), seconds.
    pub frame_latency: Histogram,
    /// From a frame's arrival at the station to its control task taking it,
    /// seconds: every frame taken, those then dropped as late (beyond
    /// `max_frame_age_ms`) too. Where a loaded station's time goes before
    /// the step.
    pub frame_wait: Histogram,
    frame_started: Option<Instant>,
}

impl Default for VehicleOps {
    fn default() -> Self {
        Self {
            seconds_outside: 0.0,
            fallbacks: 0,
            failsafes: 0,
            rejections: BTreeMap::new(),
            solve_time: Histogram::new(LATENCY_BUCKETS_S),
            frame_latency: Histogram::new(LATENCY_BUCKETS_S),
            frame_wait: Histogram::new(LATENCY_BUCKETS_S),
            frame_started: None,
        }
    }
}

/// The state of a station's recording, as its probe sees it. Its
/// serialised form (in `/readyz`, which anyone who reaches the dashboard may
/// read) names no local path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingHealth {
    /// The recording folder (never serialised).
    #[serde(skip)]
    pub dir: PathBuf,
    /// Whether the file being written can still be written.
    pub writable: bool,
    /// Why not, when it cannot.
    pub error: Option<String>,
    /// Bytes of recording files in the folder.
    pub bytes: u64,
}

/// What a running station says about itself, for `/readyz` and `/metrics`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationHealth {
    /// Whether its Zenoh session is open.
    pub session_up: bool,
    /// Its recording, when it records.
    pub recording: Option<RecordingHealth>,
    /// Messages dropped because a vehicle's inbound queue was full.
    pub queue_dropped: u64,
    /// Messages from vehicles refused beyond the vehicle cap.
    pub vehicles_refused: u64,
    /// The fullest vehicle queue's fill, 0 to 1 (the station's saturation).
    pub queue_fill: f64,
    /// The most vehicles with a row (`max_tracked`): the bound of every
    /// per-vehicle label.
    pub max_vehicles: usize,
}

impl StationHealth {
    /// Ready: the session is up and the recording, if any, writable.
    pub fn ready(&self) -> bool {
        self.session_up && self.recording.as_ref().is_none_or(|r| r.writable)
    }
}

/// A station's health, read on demand (installed with [`Fleet::set_probe`]).
pub type StationProbe = Arc<dyn Fn() -> StationHealth + Send + Sync>;

/// A change to the fleet, pushed to live readers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LiveEvent {
    /// A new control step.
    Sample {
        /// Vehicle id.
        id: String,
        /// The step.
        sample: Sample,
    },
    /// A vehicle's link, pause state or counters changed.
    Vehicle {
        /// The new summary (without history).
        summary: VehicleSummary,
    },
}

struct Track {
    summary: VehicleSummary,
    history: VecDeque<Sample>,
    ops: VehicleOps,
}

/// The fleet store, shared behind an [`Arc`].
pub struct Fleet {
    tracks: Mutex<BTreeMap<String, Track>>,
    station: Mutex<StationSummary>,
    history_len: usize,
    live: broadcast::Sender<LiveEvent>,
    probe: Mutex<Option<StationProbe>>,
}

impl std::fmt::Debug for Fleet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fleet")
            .field("history_len", &self.history_len)
            .finish_non_exhaustive()
    }
}

impl Fleet {
    /// A fleet keeping at most `history_len` samples per vehicle, with a live
    /// channel of `live_capacity` events.
    pub fn new(history_len: usize, live_capacity: usize) -> Arc<Self> {
        let (live, _) = broadcast::channel(live_capacity.max(1));
        Arc::new(Self {
            tracks: Mutex::new(BTreeMap::new()),
            station: Mutex::new(StationSummary::default()),
            history_len: history_len.max(1),
            live,
            probe: Mutex::new(None),
        })
    }

    fn lock(&self) -> MutexGuard<'_, BTreeMap<String, Track>> {
        // A panic while holding the lock cannot leave a track half-written in
        // a way that matters to readers, so a poisoned lock is still usable.
        self.tracks.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn track<'a>(map: &'a mut BTreeMap<String, Track>, id: &str, method: &str) -> &'a mut Track {
        map.entry(id.to_owned()).or_insert_with(|| Track {
            summary: VehicleSummary {
                id: id.to_owned(),
                link: LinkState::Alive,
                paused: false,
                method: method.to_owned(),
                frames: 0,
                commands: 0,
                rejected: 0,
                last_rejection: None,
                mode_switches: 0,
                uncommanded: false,
                uncommanded_reason: None,
                vehicle_refused_cmds: 0,
                owner: None,
                failsafe: false,
                autopilot_refused: 0,
                autopilot_refusal: None,
                last: None,
            },
            history: VecDeque::new(),
            ops: VehicleOps::default(),
        })
    }

    /// Register a vehicle (idempotent) running `method`.
    pub fn register(&self, id: &str, method: &str) {
        let summary = {
            let mut map = self.lock();
            let t = Self::track(&mut map, id, method);
            t.summary.method = method.to_owned();
            t.summary.clone()
        };
        let _ = self.live.send(LiveEvent::Vehicle { summary });
    }

    /// Record one control step; `commanded` says whether a command was published.
    pub fn record(&self, id: &str, sample: Sample, commanded: bool) {
        {
            let mut map = self.lock();
            let t = Self::track(&mut map, id, "");
            t.ops.step(t.summary.last.as_ref(), &sample);
            let s = &mut t.summary;
            s.frames += 1;
            if commanded {
                s.commands += 1;
            }
            if s.last.as_ref().is_some_and(|l| l.mode != sample.mode) {
                s.mode_switches += 1;
            }
            s.last = Some(sample.clone());
            if t.history.len() == self.history_len {
                t.history.pop_front();
            }
            t.history.push_back(sample.clone());
        }
        let _ = self.live.send(LiveEvent::Sample {
            id: id.to_owned(),
            sample,
        });
    }

    fn update(&self, id: &str, f: impl FnOnce(&mut VehicleSummary)) {
        let summary = {
            let mut map = self.lock();
            let t = Self::track(&mut map, id, "");
            f(&mut t.summary);
            t.summary.clone()
        };
        let _ = self.live.send(LiveEvent::Vehicle { summary });
    }

    /// Set a vehicle's link state.
    pub fn set_link(&self, id: &str, link: LinkState) {
        self.update(id, |s| s.link = link);
    }

    /// Set a vehicle's paused flag.
    pub fn set_paused(&self, id: &str, paused: bool) {
        self.update(id, |s| s.paused = paused);
    }

    /// Count a rejected message with its reason (kind [`OTHER_REJECTION`]).
    pub fn reject(&self, id: &str, reason: &str) {
        self.reject_n(id, OTHER_REJECTION, reason, 1);
    }

    /// Count a rejected message of `kind` (a short bounded name such as
    /// `pixels:order`) with its reason.
    pub fn reject_kind(&self, id: &str, kind: &str, reason: &str) {
        self.reject_n(id, kind, reason, 1);
    }

    /// Count `n` rejected messages of `kind`, the last with `reason`.
    pub fn reject_n(&self, id: &str, kind: &str, reason: &str, n: u64) {
        let summary = {
            let mut map = self.lock();
            let t = Self::track(&mut map, id, "");
            let kinds = &mut t.ops.rejections;
            let kind = if kinds.contains_key(kind) || kinds.len() < MAX_REJECTION_KINDS - 1 {
                kind
            } else {
                OTHER_REJECTION
            };
            *kinds.entry(kind.to_owned()).or_insert(0) += n;
            t.summary.rejected += n;
            t.summary.last_rejection = Some(reason.to_owned());
            t.summary.clone()
        };
        let _ = self.live.send(LiveEvent::Vehicle { summary });
    }
    /// A frame of `id` was taken by its control task after waiting `waited`
    /// seconds since it reached the station (`frame_wait`), and dropped as
    /// late.
    pub fn frame_waited(&self, id: &str, waited: f64) {
        if let Some(t) = self.lock().get_mut(id) {
            t.ops.frame_wait.observe(waited);
        }
    }

    /// A frame of `id` reached its control task after waiting `waited`
    /// seconds (`frame_wait`; `None`: not through the frame slot, so not
    /// timed), and is stepped: the frame latency runs from here to the
    /// [`Fleet::record`] of its control step. One lock for both.
    pub fn frame_started(&self, id: &str, waited: Option<f64>) {
        if let Some(t) = self.lock().get_mut(id) {
            if let Some(w) = waited {
                t.ops.frame_wait.observe(w);
            }
            t.ops.frame_started = Some(Instant::now());
        }
    }

    /// Whether vehicle `id` says it flies its onboard failsafe loiter (the
    /// `failsafe` of the state its frame is paired with): an entry is
    /// counted on each change to `true`.
    pub fn set_failsafe(&self, id: &str, failsafe: bool) {
        let changed = {
            let mut map = self.lock();
            let Some(t) = map.get_mut(id) else {
                return;
            };
            if failsafe && !t.summary.failsafe {
                t.ops.failsafes += 1;
            }
            let changed = t.summary.failsafe != failsafe;
            t.summary.failsafe = failsafe;
            changed.then(|| t.summary.clone())
        };
        if let Some(summary) = changed {
            let _ = self.live.send(LiveEvent::Vehicle { summary });
        }
    }

    /// Every vehicle's summary with its operational counters, ordered by id.
    /// The counters are copies; the histograms are shared handles, so they
    /// may hold a few steps more by the time they are read.
    pub fn ops(&self) -> Vec<(VehicleSummary, VehicleOps)> {
        self.lock()
            .values()
            .map(|t| (t.summary.clone(), t.ops.clone()))
            .collect()
    }

    /// Attach the station's health probe (the station does, once started).
    pub fn set_probe(&self, probe: StationProbe) {
        *self.probe.lock().unwrap_or_else(|e| e.into_inner()) = Some(probe);
    }

    /// The station's health, when a station attached its probe.
    pub fn station_health(&self) -> Option<StationHealth> {
        let probe = self.probe.lock().unwrap_or_else(|e| e.into_inner()).clone();
        probe.map(|p| p())
    }

    /// Set or clear why a vehicle is uncommanded.
    pub fn set_uncommanded(&self, id: &str, reason: Option<String>) {
        self.update(id, |s| {
            s.uncommanded = reason.is_some();
            s.uncommanded_reason = reason;
        });
    }

    /// The vehicle's own count of refused commands.
    pub fn set_vehicle_refused(&self, id: &str, refused: u64) {
        self.update(id, |s| s.vehicle_refused_cmds = refused);
    }

    /// The vehicle's own count of requests its autopilot refused, and the
    /// last of them.
    pub fn set_autopilot_refused(&self, id: &str, count: u64, last: Option<crate::wire::AutopilotRefusal>) {
        self.update(id, |s| {
            s.autopilot_refused = count;
            s.autopilot_refusal = last.map(Box::new);
        });
    }

    /// Set the station that owns a vehicle.
    pub fn set_owner(&self, id: &str, owner: Option<String>) {
        self.update(id, |s| s.owner = owner);
    }

    /// Forget a vehicle (stale for too long).
    pub fn remove(&self, id: &str) {
        self.lock().remove(id);
        self.station_update(|s| s.forgotten += 1);
    }

    /// Update the station's own summary.
    pub fn station_update(&self, f: impl FnOnce(&mut StationSummary)) {
        f(&mut self.station.lock().unwrap_or_else(|e| e.into_inner()));
    }

    /// Count a message refused before any vehicle was known for it.
    pub fn refuse_unknown(&self, n: u64, reason: &str) {
        self.station_update(|s| {
            s.refused_unknown += n;
            s.last_refused_unknown = Some(reason.to_owned());
        });
    }

    /// Set (or clear) the recording's error.
    pub fn set_recording_error(&self, error: Option<String>) {
        self.station_update(|s| s.recording_error = error);
    }

    /// The station's own summary.
    pub fn station(&self) -> StationSummary {
        self.station.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Every vehicle's summary, ordered by id.
    pub fn snapshot(&self) -> Vec<VehicleSummary> {
        self.lock().values().map(|t| t.summary.clone()).collect()
    }

    /// One vehicle's summary.
    pub fn summary(&self, id: &str) -> Option<VehicleSummary> {
        self.lock().get(id).map(|t| t.summary.clone())
    }

    /// The samples of the last `seconds` (vehicle clock) of one vehicle, oldest first.
    pub fn history(&self, id: &str, seconds: f64) -> Option<Vec<Sample>> {
        let map = self.lock();
        let t = map.get(id)?;
        let newest = t.history.back().map_or(0.0, |s| s.t);
        Some(t.history.iter().filter(|s| s.t >= newest - seconds).cloned().collect())
    }

    /// A receiver of live events from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<LiveEvent> {
        self.live.subscribe()
    }
}

impl VehicleOps {
    /// Count one control step `now` that follows `previous`.
    fn step(&mut self, previous: Option<&Sample>, now: &Sample) {
        if let (Some(prev), Some(r)) = (previous, now.range_m)
            && r > now.range_limit_m
        {
            let dt = now.t - prev.t;
            if dt.is_finite() && dt > 0.0 {
                self.seconds_outside += dt.min(MAX_STEP_GAP_S);
            }
        }
        if now.is_fallback() {
            self.fallbacks += 1;
        }
        if now.solve_us.is_finite() && now.solve_us >= 0.0 {
            self.solve_time.observe(now.solve_us * 1e-6);
        }
        if let Some(t0) = self.frame_started.take() {
            self.frame_latency.observe(t0.elapsed().as_secs_f64());
        }
    }
}

/// An operator's change on its way to the station, with the channel for
/// the answer: the vehicle's controller parameters in force as JSON, or an
/// error that names the field at fault.
#[derive(Debug)]
pub struct OperatorRequest {
    /// The vehicle.
    pub id: String,
    /// What to change.
    pub change: crate::wire::Change,
    /// Where the station answers.
    pub reply: oneshot::Sender<Result<serde_json::Value, String>>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_is_bounded_and_switches_are_counted() {
        let fleet = Fleet::new(3, 8);
        fleet.register("a", "proposed");
        for (i, mode) in ["J1", "J1", "Jg", "J2", "J1"].iter().enumerate() {
            let s = Sample {
                status: crate::wire::Status {
                    t: i as f64,
                    mode: mode.parse().unwrap(),
                    ..Default::default()
                },
                ..Sample::default()
            };
            fleet.record("a", s, true);
        }
        let h = fleet.history("a", 100.0).unwrap();
        assert_eq!(h.len(), 3);
        assert_eq!(h[0].t, 2.0);
        let s = fleet.summary("a").unwrap();
        assert_eq!((s.frames, s.commands, s.mode_switches), (5, 5, 3));
        assert!(fleet.history("zz", 1.0).is_none());
    }
}
