//! The ground station (`keepsight serve`): discovers vehicles at run time,
//! runs one controller task per vehicle, pairs each camera frame with the
//! vehicle state interpolated at the frame's capture time, publishes `cmd`
//! and `status` every step, serves the `config` and `fleet` queryables, and
//! writes every step into [`Fleet`].
//!
//! Untrusted bytes enter through [`wire`]'s decoders; a rejected message is
//! counted for its vehicle, logged once per kind, and never touches another
//! vehicle. Zenoh callbacks only copy bytes into bounded channels; every
//! Zenoh call happens in a task. This module owns the station's tasks; it
//! does not touch the controllers' internals or the dashboard.

use super::keys::{Keys, Topic};
use super::ownership;
use super::session::SessionParams;
use super::wire::{self, Cmd, Pixels, State, Status};
use crate::config::Params;
use crate::controller::{self, Method, Observation};
use crate::geometry::{Attitude, GimbalAngles};
use crate::record::{Entry, EntryKind, RecordConfig, Recorder, now_unix_s};
use crate::telemetry::{Fleet, LinkState, OperatorAction, OperatorRequest, Sample};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot, watch};
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;

mod health;

/// A problem starting the station.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// The station config is invalid; the message names the field.
    #[error("invalid station config: {0}")]
    Config(String),
    /// The controller parameters are invalid.
    #[error(transparent)]
    Params(#[from] crate::config::ConfigError),
    /// A key is invalid.
    #[error(transparent)]
    Key(#[from] super::keys::KeyError),
    /// The session could not be opened.
    #[error(transparent)]
    Session(#[from] super::session::SessionError),
    /// A Zenoh declaration failed.
    #[error("zenoh: cannot declare {what}: {message}")]
    Declare {
        /// What was being declared.
        what: String,
        /// Zenoh's message.
        message: String,
    },
}

fn declare_err(what: &str, e: impl std::fmt::Display) -> StationError {
    StationError::Declare {
        what: what.to_owned(),
        message: e.to_string(),
    }
}

/// The station's settings, as in `config/station.toml` (strict: unknown keys
/// are errors; missing keys take the defaults shown there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StationConfig {
    /// The station's name: one key chunk, used in `PREFIX/station/<name>/alive`.
    pub name: String,
    /// The key prefix (one or more chunks).
    pub prefix: String,
    /// The controller each vehicle gets.
    pub method: Method,
    /// A controller parameter file (as `config/default.toml`); relative paths
    /// are resolved against the station config's directory. None: defaults.
    pub params_file: Option<PathBuf>,
    /// The parameters in force (loaded from `params_file`, not read from TOML).
    #[serde(skip)]
    pub params: Params,
    /// How long a command stays valid at the vehicle, milliseconds.
    pub valid_ms: u32,
    /// No data for this long marks a vehicle stale, milliseconds.
    pub data_timeout_ms: u64,
    /// A frame may lead the newest state by at most this, milliseconds
    /// (the newest state is then held), else it is dropped.
    pub max_state_lead_ms: u64,
    /// States kept per vehicle for interpolation.
    pub state_history: usize,
    /// A timestamp jumping further than this ahead of the previous one is
    /// refused as "far in the future", seconds.
    pub max_time_jump_s: f64,
    /// The most vehicles served at once; further ids are refused.
    pub max_vehicles: usize,
    /// A vehicle stale for this long is forgotten (its task, its row in the
    /// fleet view), seconds.
    pub forget_stale_s: f64,
    /// The Zenoh session.
    pub zenoh: SessionParams,
    /// Where to record every accepted message, every published command and
    /// every control step (`docs/RECORDING.md`); `None`: no recording.
    pub record_dir: Option<PathBuf>,
    /// The dashboard of `keepsight serve` (`[dashboard]`: `bind`, `token`).
    /// Never serialised: the token is a secret.
    #[serde(skip_serializing)]
    pub dashboard: crate::dashboard::DashboardConfig,
}

impl Default for StationConfig {
    fn default() -> Self {
        Self {
            name: "ground".to_owned(),
            prefix: super::keys::DEFAULT_PREFIX.to_owned(),
            method: Method::Proposed,
            params_file: None,
            params: Params::default(),
            valid_ms: 500,
            data_timeout_ms: 1000,
            max_state_lead_ms: 250,
            state_history: 100,
            max_time_jump_s: 5.0,
            max_vehicles: 1000,
            forget_stale_s: 60.0,
            zenoh: SessionParams::default(),
            record_dir: None,
            dashboard: crate::dashboard::DashboardConfig::default(),
        }
    }
}

impl StationConfig {
    /// Parse TOML text, load the parameter file it names (relative to
    /// `base_dir`) and validate.
    ///
    /// # Errors
    /// [`StationError::Config`] naming the key, or [`StationError::Params`].
    pub fn from_toml(text: &str, base_dir: &Path) -> Result<Self, StationError> {
        let mut c: StationConfig = toml::from_str(text).map_err(|e| StationError::Config(e.to_string()))?;
        if let Some(p) = &c.params_file {
            let p = if p.is_relative() { base_dir.join(p) } else { p.clone() };
            c.params = Params::from_file(&p)?;
        }
        if let Some(p) = &c.zenoh.config_file {
            if p.is_relative() {
                c.zenoh.config_file = Some(base_dir.join(p));
            }
        }
        if let Some(p) = &c.record_dir {
            if p.is_relative() {
                c.record_dir = Some(base_dir.join(p));
            }
        }
        c.validate()?;
        Ok(c)
    }

    /// Read a station config file.
    ///
    /// # Errors
    /// As [`StationConfig::from_toml`], or a read error naming the path.
    pub fn from_file(path: &Path) -> Result<Self, StationError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| StationError::Config(format!("cannot read {}: {e}", path.display())))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_toml(&text, base).map_err(|e| match e {
            StationError::Config(m) => StationError::Config(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// Check every value.
    ///
    /// # Errors
    /// [`StationError::Config`] naming the field.
    pub fn validate(&self) -> Result<(), StationError> {
        let bad = |field: &str, why: &str| Err(StationError::Config(format!("`{field}` {why}")));
        super::keys::validate_id(&self.name).map_err(|e| StationError::Config(format!("`name`: {e}")))?;
        Keys::new(&self.prefix).map_err(|e| StationError::Config(format!("`prefix`: {e}")))?;
        if !(1..=60_000).contains(&self.valid_ms) {
            return bad("valid_ms", "must be in [1, 60000]");
        }
        if !(10..=60_000).contains(&self.data_timeout_ms) {
            return bad("data_timeout_ms", "must be in [10, 60000]");
        }
        if self.max_state_lead_ms > 10_000 {
            return bad("max_state_lead_ms", "must be at most 10000");
        }
        if !(2..=10_000).contains(&self.state_history) {
            return bad("state_history", "must be in [2, 10000]");
        }
        if !(self.max_time_jump_s.is_finite() && self.max_time_jump_s > 0.0) {
            return bad("max_time_jump_s", "must be a finite number > 0");
        }
        if !(1..=100_000).contains(&self.max_vehicles) {
            return bad("max_vehicles", "must be in [1, 100000]");
        }
        if !(self.forget_stale_s.is_finite() && (1.0..=86_400.0).contains(&self.forget_stale_s)) {
            return bad("forget_stale_s", "must be in [1, 86400] s");
        }
        self.params.validate()?;
        Ok(())
    }
}

/// What a vehicle task receives.
enum VehicleMsg {
    State(Vec<u8>),
    Pixels(Vec<u8>),
    Oversized(Topic, usize),
    Token(bool),
    Request(ConfigRequest),
}

/// A change or a read of one vehicle's controller configuration: the one
/// code path shared by the `config` queryable and the operator channel.
struct ConfigRequest {
    patch: Option<serde_json::Map<String, serde_json::Value>>,
    paused: Option<bool>,
    reply: oneshot::Sender<Result<serde_json::Value, String>>,
}

/// A running station.
pub struct StationHandle {
    operator: mpsc::Sender<OperatorRequest>,
    shutdown: watch::Sender<bool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    session: zenoh::Session,
    router: Arc<Router>,
}

impl std::fmt::Debug for StationHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StationHandle").finish_non_exhaustive()
    }
}

impl StationHandle {
    /// The sender for operator actions (bounded; the station owns the receiver).
    pub fn operator(&self) -> mpsc::Sender<OperatorRequest> {
        self.operator.clone()
    }

    /// Messages dropped because the station's inbound queue was full.
    pub fn dropped(&self) -> u64 {
        self.router.dropped.load(Ordering::Relaxed)
    }

    /// The station's Zenoh session (its id, for diagnostics).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Stop every task, undeclare everything and close the session.
    pub async fn shutdown(self) {
        let _ = self.shutdown.send(true);
        for t in self.tasks {
            let _ = tokio::time::timeout(Duration::from_secs(2), t).await;
        }
        let vehicles = std::mem::take(&mut *self.router.tasks.lock().unwrap_or_else(|e| e.into_inner()));
        for t in vehicles {
            let _ = tokio::time::timeout(Duration::from_secs(1), t).await;
        }
        self.router.vehicles.write().unwrap_or_else(|e| e.into_inner()).clear();
        self.router.flush_pending();
        if let Some(r) = &self.router.ctx.recorder {
            if let Err(e) = r.flush() {
                tracing::warn!("recording: final flush failed: {e}");
            }
        }
        let _ = self.session.close().await;
    }
}

/// The recording's id for entries about the station itself (no vehicle id
/// is empty).
pub const STATION_ENTRY_ID: &str = "";

/// The furthest a frame's `seq` may leap ahead of the previous one.
pub const MAX_SEQ_LEAP: u64 = 1000;

/// Consecutive messages refused for their order, but consistent among
/// themselves, after which the vehicle's clock or sequence is taken to have
/// restarted (its ordering and history are reset).
pub const RESTART_RUN: u32 = 3;

/// The bounded queue of each vehicle task.
const VEHICLE_CAPACITY: usize = 512;

/// The station.
#[derive(Debug)]
pub struct Station;

impl Station {
    /// Open the session, declare the subscribers, queryables and the station's
    /// liveliness token, and start the tasks. Returns once everything is
    /// declared.
    ///
    /// # Errors
    /// An invalid config, or a session or declaration failure.
    pub async fn start(config: StationConfig, fleet: Arc<Fleet>) -> Result<StationHandle, StationError> {
        config.validate()?;
        let keys = Keys::new(&config.prefix)?;
        let recorder = match &config.record_dir {
            Some(dir) => Some(
                Recorder::open(dir, RecordConfig::default())
                    .map_err(|e| StationError::Config(format!("`record_dir` {}: {e}", dir.display())))?,
            ),
            None => None,
        };
        if let Some(r) = &recorder {
            tracing::info!(path = %r.current_path().display(), "recording");
        }
        let session = config.zenoh.open().await?;
        let (shutdown, shutdown_rx) = watch::channel(false);
        let (members_tx, members_rx) =
            watch::channel(Arc::new(std::collections::BTreeSet::from([config.name.clone()])));
        let router = Arc::new(Router {
            ctx: Arc::new(VehicleContext {
                session: session.clone(),
                keys: keys.clone(),
                fleet: fleet.clone(),
                config: config.clone(),
                recorder,
                members: members_rx,
                record_failing: std::sync::atomic::AtomicBool::new(false),
            }),
            runtime: tokio::runtime::Handle::current(),
            stop: shutdown_rx.clone(),
            vehicles: std::sync::RwLock::new(HashMap::new()),
            tasks: std::sync::Mutex::new(Vec::new()),
            dropped: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            pending: std::sync::Mutex::new(std::collections::BTreeMap::new()),
        });
        fleet.set_probe(health::probe(&router));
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
                        VehicleMsg::Pixels(bytes.to_bytes().into_owned())
                    } else {
                        VehicleMsg::State(bytes.to_bytes().into_owned())
                    };
                    router.route(id, msg);
                })
                .await
                .map_err(|e| declare_err(&keys.all(topic), e))?;
            subs.push(sub);
        }
        let alive = {
            let (router, k) = (router.clone(), keys.clone());
            session
                .liveliness()
                .declare_subscriber(keys.all(Topic::Alive))
                .history(true)
                .callback(move |sample| {
                    if let Ok((id, Topic::Alive)) = k.parse_uav(sample.key_expr().as_str()) {
                        // A full vehicle queue drops the event; the data
                        // timeout still catches a loss.
                        router.route(id, VehicleMsg::Token(sample.kind() == SampleKind::Put));
                    }
                })
                .await
                .map_err(|e| declare_err(&keys.all(Topic::Alive), e))?
        };
        // The other stations: who owns which vehicle follows from this set
        // (`bus::ownership`).
        let stations = {
            let (k, own) = (keys.clone(), config.name.clone());
            session
                .liveliness()
                .declare_subscriber(keys.all_stations())
                .history(true)
                .callback(move |sample| {
                    let Some(name) = k.parse_station(sample.key_expr().as_str()) else {
                        return;
                    };
                    let alive = sample.kind() == SampleKind::Put;
                    members_tx.send_if_modified(|m| {
                        let changed = if alive {
                            !m.contains(name)
                        } else {
                            name != own && m.contains(name)
                        };
                        if changed {
                            let mut next = (**m).clone();
                            if alive {
                                next.insert(name.to_owned());
                            } else {
                                next.remove(name);
                            }
                            tracing::info!(station = name, alive, "station membership changed");
                            *m = Arc::new(next);
                        }
                        changed
                    });
                })
                .await
                .map_err(|e| declare_err(&keys.all_stations(), e))?
        };
        let token = session
            .liveliness()
            .declare_token(keys.station_alive(&config.name))
            .await
            .map_err(|e| declare_err(&keys.station_alive(&config.name), e))?;
        let config_q = session
            .declare_queryable(keys.all(Topic::Config))
            .await
            .map_err(|e| declare_err(&keys.all(Topic::Config), e))?;
        let fleet_q = session
            .declare_queryable(keys.fleet())
            .await
            .map_err(|e| declare_err(&keys.fleet(), e))?;

        let schema_q = session
            .declare_queryable(keys.all_schemas())
            .await
            .map_err(|e| declare_err(&keys.all_schemas(), e))?;

        let (op_tx, op_rx) = mpsc::channel::<OperatorRequest>(64);
        let mut tasks = Vec::new();

        // The config queryable: each query becomes a ConfigRequest.
        {
            let (keys, router, mut stop) = (keys.clone(), router.clone(), shutdown_rx.clone());
            tasks.push(tokio::spawn(async move {
                loop {
                    let q = tokio::select! {
                        q = config_q.recv_async() => match q { Ok(q) => q, Err(_) => break },
                        _ = stop.changed() => break,
                    };
                    let (keys, router) = (keys.clone(), router.clone());
                    tokio::spawn(async move { answer_config_query(q, &keys, &router).await });
                }
            }));
        }
        // The fleet queryable: answered from the fleet store.
        {
            let (fleet, name, mut stop) = (fleet.clone(), config.name.clone(), shutdown_rx.clone());
            tasks.push(tokio::spawn(async move {
                loop {
                    let q = tokio::select! {
                        q = fleet_q.recv_async() => match q { Ok(q) => q, Err(_) => break },
                        _ = stop.changed() => break,
                    };
                    let reply = wire::FleetReply {
                        schema: wire::SCHEMA,
                        station: name.clone(),
                        vehicles: fleet.snapshot(),
                        summary: fleet.station(),
                    };
                    let key = q.key_expr().clone();
                    if let Err(e) = q
                        .reply(key, wire::encode(&reply))
                        .encoding(Encoding::APPLICATION_JSON)
                        .await
                    {
                        tracing::debug!("fleet reply failed: {e}");
                    }
                }
            }));
        }
        // The schema queryable: the JSON Schema of each wire message, as
        // committed in docs/schemas/.
        {
            let mut stop = shutdown_rx.clone();
            tasks.push(tokio::spawn(async move {
                loop {
                    let q = tokio::select! {
                        q = schema_q.recv_async() => match q { Ok(q) => q, Err(_) => break },
                        _ = stop.changed() => break,
                    };
                    answer_schema_query(&q).await;
                }
            }));
        }
        // The operator channel: each action becomes a ConfigRequest on the
        // same path as the queryable.
        {
            let (router, mut stop) = (router.clone(), shutdown_rx.clone());
            let mut op_rx = op_rx;
            tasks.push(tokio::spawn(async move {
                loop {
                    let r = tokio::select! {
                        r = op_rx.recv() => match r { Some(r) => r, None => break },
                        _ = stop.changed() => break,
                    };
                    let (patch, paused) = operator_request(&r.action);
                    let req = ConfigRequest {
                        patch,
                        paused,
                        reply: r.reply,
                    };
                    router.request(&r.id, req);
                }
            }));
        }
        // Refusals for unknown ids: one recording line per second at most.
        {
            let (router, mut stop) = (router.clone(), shutdown_rx.clone());
            tasks.push(tokio::spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_secs(1));
                loop {
                    tokio::select! {
                        _ = tick.tick() => {}
                        _ = stop.changed() => break,
                    }
                    router.flush_pending();
                }
            }));
        }
        // Keep the declarations alive until shutdown.
        {
            let mut stop = shutdown_rx.clone();
            tasks.push(tokio::spawn(async move {
                let _ = stop.changed().await;
                for s in subs {
                    let _ = s.undeclare().await;
                }
                let _ = alive.undeclare().await;
                let _ = stations.undeclare().await;
                let _ = token.undeclare().await;
            }));
        }
        tracing::info!(station = %config.name, prefix = %config.prefix, method = %config.method, "station up");
        Ok(StationHandle {
            operator: op_tx,
            shutdown,
            tasks,
            session,
            router,
        })
    }
}

/// Turn an operator action into the shared request form.
fn operator_request(action: &OperatorAction) -> (Option<serde_json::Map<String, serde_json::Value>>, Option<bool>) {
    match action {
        OperatorAction::SetRanges {
            desired_radius_m,
            range_limit_m,
        } => {
            let mut perception = serde_json::Map::new();
            if let Some(r) = desired_radius_m {
                perception.insert("desired_radius_m".into(), serde_json::json!(r));
            }
            if let Some(r) = range_limit_m {
                perception.insert("range_limit_m".into(), serde_json::json!(r));
            }
            let mut patch = serde_json::Map::new();
            patch.insert("perception".into(), serde_json::Value::Object(perception));
            (Some(patch), None)
        }
        OperatorAction::Pause => (None, Some(true)),
        OperatorAction::Resume => (None, Some(false)),
    }
}

/// Answer a `PREFIX/schema/<name>` get with that schema, or an error
/// naming the known ones.
async fn answer_schema_query(q: &zenoh::query::Query) {
    let key = q.key_expr().clone();
    let name = key.as_str().rsplit('/').next().unwrap_or("");
    let sent = match crate::schemas::named(name) {
        Some(schema) => {
            q.reply(key.clone(), crate::schemas::text(&schema))
                .encoding(Encoding::APPLICATION_JSON)
                .await
        }
        None => {
            let known: Vec<&str> = crate::schemas::all().iter().map(|(n, _)| *n).collect();
            let body = serde_json::json!({
                "schema": wire::SCHEMA,
                "error": format!("no schema `{}`; known: {}", wire::printable(name), known.join(", ")),
            });
            q.reply_err(body.to_string()).encoding(Encoding::APPLICATION_JSON).await
        }
    };
    if let Err(e) = sent {
        tracing::debug!("schema reply failed: {e}");
    }
}

async fn answer_config_query(q: zenoh::query::Query, keys: &Keys, router: &Router) {
    let key = q.key_expr().clone();
    let result = async {
        let (id, _) = keys.parse_uav(key.as_str()).map_err(|e| e.to_string())?;
        let patch = match q.payload() {
            Some(p) if !p.is_empty() => Some(wire::decode_config_patch(&p.to_bytes()).map_err(|e| e.to_string())?),
            _ => None,
        };
        let (reply, rx) = oneshot::channel();
        router.request(
            id,
            ConfigRequest {
                patch,
                paused: None,
                reply,
            },
        );
        match tokio::time::timeout(Duration::from_secs(2), rx).await {
            Ok(Ok(r)) => r,
            _ => Err("the vehicle task did not answer".to_owned()),
        }
    }
    .await;
    let sent = match result {
        Ok(v) => q.reply(key, v.to_string()).encoding(Encoding::APPLICATION_JSON).await,
        Err(e) => {
            let body = serde_json::json!({"schema": wire::SCHEMA, "error": e});
            q.reply_err(body.to_string()).encoding(Encoding::APPLICATION_JSON).await
        }
    };
    if let Err(e) = sent {
        tracing::debug!("config reply failed: {e}");
    }
}

struct VehicleContext {
    session: zenoh::Session,
    keys: Keys,
    fleet: Arc<Fleet>,
    config: StationConfig,
    recorder: Option<Recorder>,
    /// The alive stations (their liveliness tokens), this one included.
    members: watch::Receiver<Arc<std::collections::BTreeSet<String>>>,
    /// Whether the recording is failing now (its error is in the fleet view).
    record_failing: std::sync::atomic::AtomicBool,
}

impl VehicleContext {
    /// Append one entry to the recording, if recording. A failure is never
    /// fatal: the fleet view (status, dashboard) carries the error while it
    /// lasts, and the log says when it starts and when it ends.
    fn record(&self, id: &str, kind: EntryKind, payload: impl serde::Serialize) {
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
struct Router {
    ctx: Arc<VehicleContext>,
    runtime: tokio::runtime::Handle,
    stop: watch::Receiver<bool>,
    vehicles: std::sync::RwLock<HashMap<String, mpsc::Sender<VehicleMsg>>>,
    tasks: std::sync::Mutex<Vec<tokio::task::JoinHandle<()>>>,
    dropped: AtomicU64,
    refused: AtomicU64,
    /// Refusals counted here since the last write to the recording, by id
    /// ([`STATION_ENTRY_ID`] for unknown ids; a vehicle's id for messages
    /// dropped at its full queue).
    pending: std::sync::Mutex<std::collections::BTreeMap<String, Tally>>,
}

/// Rejections counted by kind between two writes to the recording: the
/// recording gets one line per second with the counts, never one per
/// rejected message.
#[derive(Debug, Default)]
struct Tally {
    counts: std::collections::BTreeMap<String, u64>,
    last: Option<String>,
    kinds_seen: HashSet<String>,
}

/// The most rejection kinds a tally names (the kinds are a fixed, small set;
/// this only bounds memory if that ever changes).
const MAX_TALLY_KINDS: usize = 64;

impl Tally {
    /// Count one rejection; true the first time this kind is seen (log it).
    fn add(&mut self, kind: &str, reason: &str) -> bool {
        let kind = if self.kinds_seen.contains(kind) || self.kinds_seen.len() < MAX_TALLY_KINDS {
            kind
        } else {
            "other"
        };
        *self.counts.entry(kind.to_owned()).or_default() += 1;
        self.last = Some(reason.to_owned());
        self.kinds_seen.insert(kind.to_owned())
    }

    /// The recording payload of what was counted since the last call, if
    /// anything: `{"reason": the last, "n": total, "counts": {kind: n}}`.
    fn take(&mut self) -> Option<serde_json::Value> {
        if self.counts.is_empty() {
            return None;
        }
        let counts = std::mem::take(&mut self.counts);
        let n: u64 = counts.values().sum();
        Some(serde_json::json!({ "reason": self.last.take(), "n": n, "counts": counts }))
    }
}

/// Whether `msg` may make an unknown id a vehicle: `Err((kind, reason))`
/// when not (an empty kind: not worth counting).
fn admissible(msg: &VehicleMsg) -> Result<(), (&'static str, String)> {
    match msg {
        VehicleMsg::Token(true) => Ok(()),
        VehicleMsg::Token(false) | VehicleMsg::Request(_) => Err(("", String::new())),
        VehicleMsg::State(b) => wire::decode_state(b)
            .map(|_| ())
            .map_err(|e| (kind_of(&e), format!("state: {e}"))),
        VehicleMsg::Pixels(b) => wire::decode_pixels(b)
            .map(|_| ())
            .map_err(|e| (kind_of(&e), format!("pixels: {e}"))),
        VehicleMsg::Oversized(topic, len) => Err((
            "too_large",
            format!(
                "{}: {}",
                topic.as_str(),
                wire::WireError::TooLarge {
                    len: *len,
                    max: wire::MAX_PAYLOAD_BYTES
                }
            ),
        )),
    }
}

impl Router {
    /// Hand `msg` to vehicle `id`'s task, creating it if needed: a vehicle
    /// exists only after a valid message or its liveliness token.
    fn route(self: &Arc<Self>, id: &str, msg: VehicleMsg) {
        let msg = {
            let map = self.vehicles.read().unwrap_or_else(|e| e.into_inner());
            match map.get(id) {
                Some(tx) => return self.deliver(id, tx, msg),
                None => msg,
            }
        };
        if let Err((kind, reason)) = admissible(&msg) {
            if !kind.is_empty() {
                self.refuse_unknown(id, kind, &reason);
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
    fn refuse_unknown(&self, id: &str, kind: &str, reason: &str) {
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
    fn count(&self, id: &str, kind: &str, reason: &str) -> bool {
        let mut pending = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        pending.entry(id.to_owned()).or_default().add(kind, reason)
    }

    /// Write the pending tallies to the recording (one entry per id).
    fn flush_pending(&self) {
        let taken: Vec<(String, serde_json::Value)> = {
            let mut pending = self.pending.lock().unwrap_or_else(|e| e.into_inner());
            let known = self.vehicles.read().unwrap_or_else(|e| e.into_inner());
            // Tallies of forgotten vehicles go once they are written.
            pending.retain(|id, t| id.is_empty() || known.contains_key(id) || !t.counts.is_empty());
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
    fn forget(&self, id: &str) {
        self.vehicles.write().unwrap_or_else(|e| e.into_inner()).remove(id);
        self.ctx.fleet.remove(id);
    }

    /// Hand a config request to an existing vehicle's task.
    fn request(&self, id: &str, req: ConfigRequest) {
        let map = self.vehicles.read().unwrap_or_else(|e| e.into_inner());
        match map.get(id) {
            Some(tx) => self.deliver(id, tx, VehicleMsg::Request(req)),
            None => {
                let _ = req.reply.send(Err(format!("unknown vehicle `{id}`")));
            }
        }
    }

    fn deliver(&self, id: &str, tx: &mpsc::Sender<VehicleMsg>, msg: VehicleMsg) {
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
                let reason = "station queue for this vehicle full: message dropped";
                self.ctx.fleet.reject_kind(id, "station:queue_full", reason);
                self.count(id, "queue_full", reason);
            }
        }
    }
}

/// The angle `a + w (b - a)` along the shorter way round, radians.
fn lerp_angle(a: f64, b: f64, w: f64) -> f64 {
    let d = (b - a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    a + w * d
}

/// The vehicle state at time `t`, interpolated between the two states that
/// bracket it (angles the shorter way round), or the newest one held when
/// `t` leads it by at most `max_lead` seconds.
///
/// # Errors
/// Why no state fits: `t` older than the history, or too far ahead of it.
pub fn state_at(states: &VecDeque<State>, t: f64, max_lead: f64) -> Result<State, &'static str> {
    let (Some(first), Some(last)) = (states.front(), states.back()) else {
        return Err("no vehicle state received yet");
    };
    if t > last.t {
        return if t - last.t <= max_lead {
            Ok(last.clone())
        } else {
            Err("frame is newer than every state by more than max_state_lead_ms")
        };
    }
    if t < first.t {
        return Err("frame is older than the state history (stale frame)");
    }
    let i = states.partition_point(|s| s.t <= t);
    let (Some(a), Some(b)) = (states.get(i.saturating_sub(1)), states.get(i)) else {
        return Ok(last.clone());
    };
    let w = if b.t > a.t { (t - a.t) / (b.t - a.t) } else { 0.0 };
    let lin = |x: f64, y: f64| x + w * (y - x);
    let lin_opt = |x: Option<f64>, y: Option<f64>| match (x, y) {
        (Some(x), Some(y)) => Some(lin(x, y)),
        (x, y) => y.or(x),
    };
    Ok(State {
        schema: wire::SCHEMA,
        t,
        roll: lin(a.roll, b.roll),
        pitch: lin(a.pitch, b.pitch),
        yaw: lerp_angle(a.yaw, b.yaw, w),
        pan: lerp_angle(a.pan, b.pan, w),
        tilt: lin(a.tilt, b.tilt),
        airspeed: lin(a.airspeed, b.airspeed),
        altitude: lin(a.altitude, b.altitude),
        x: lin_opt(a.x, b.x),
        y: lin_opt(a.y, b.y),
        target_x: lin_opt(a.target_x, b.target_x),
        target_y: lin_opt(a.target_y, b.target_y),
        failsafe: b.failsafe,
        ground_vx: lin_opt(a.ground_vx, b.ground_vx),
        ground_vy: lin_opt(a.ground_vy, b.ground_vy),
        wind_x: lin_opt(a.wind_x, b.wind_x),
        wind_y: lin_opt(a.wind_y, b.wind_y),
        cmd_seq: b.cmd_seq,
        cmd_station: b.cmd_station.clone(),
        cmd_term: b.cmd_term,
        cmds_refused: b.cmds_refused,
        cmd_refusal: b.cmd_refusal.clone(),
        gimbal_control: b.gimbal_control.clone(),
    })
}

/// Deep-merge `patch` into `base` (objects merge key by key; anything else replaces).
fn merge(base: &mut serde_json::Value, patch: &serde_json::Map<String, serde_json::Value>) {
    let serde_json::Value::Object(b) = base else {
        *base = serde_json::Value::Object(patch.clone());
        return;
    };
    for (k, v) in patch {
        match (b.get_mut(k), v) {
            (Some(bv @ serde_json::Value::Object(_)), serde_json::Value::Object(pv)) => merge(bv, pv),
            _ => {
                b.insert(k.clone(), v.clone());
            }
        }
    }
}

/// Apply a JSON patch to `params`, strictly (unknown keys are errors) and
/// validated.
///
/// # Errors
/// A message naming the offending field.
pub fn patched_params(params: &Params, patch: &serde_json::Map<String, serde_json::Value>) -> Result<Params, String> {
    let mut v = serde_json::to_value(params).map_err(|e| e.to_string())?;
    merge(&mut v, patch);
    let p: Params = serde_json::from_value(v).map_err(|e| format!("invalid parameters: {e}"))?;
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}

struct Vehicle {
    id: String,
    ctx: Arc<VehicleContext>,
    params: Params,
    controller: Box<dyn controller::Controller>,
    states: VecDeque<State>,
    last_frame: Option<(f64, u64)>,
    /// When the last message was accepted (rejected ones do not count).
    last_data: Instant,
    token: Option<bool>,
    link: LinkState,
    /// Since when the vehicle has been stale.
    stale_since: Option<Instant>,
    paused: bool,
    rejected: u64,
    /// Rejections since the last write to the recording (also the log-once set).
    tally: Tally,
    last_tally_flush: Instant,
    /// Runs of frames and states refused for their order (restart detection).
    frame_restart: Restart,
    state_restart: Restart,
    /// When the task started and when it last published a command.
    born: Instant,
    last_cmd_at: Option<Instant>,
    /// What the vehicle's newest state reports of its command acceptance.
    reported: Reported,
    /// Why the vehicle is uncommanded, as last published.
    uncommanded: Option<Uncommanded>,
    /// The station that owns the vehicle by the ownership rule, as last
    /// computed, and this station's term while it is the owner.
    owner: Option<String>,
    term: u64,
    previous_yaw_rate: f64,
    cmd_pub: zenoh::pubsub::Publisher<'static>,
    status_pub: zenoh::pubsub::Publisher<'static>,
}

/// What a vehicle's `state` reports of its command acceptance.
#[derive(Debug, Default, Clone, PartialEq)]
struct Reported {
    failsafe: bool,
    cmd_station: Option<String>,
    cmd_term: Option<u64>,
    cmds_refused: u64,
    cmd_refusal: Option<String>,
}

/// Why an alive vehicle is not under this station's control.
#[derive(Debug, Clone, PartialEq)]
enum Uncommanded {
    /// No command went out for longer than `valid_ms`.
    NoCommand {
        valid_ms: u32,
        last_rejection: Option<String>,
    },
    /// The vehicle says it flies its failsafe.
    Failsafe,
    /// The vehicle applied another station's command last.
    Follows(String),
}

impl Uncommanded {
    fn reason(&self) -> String {
        match self {
            Uncommanded::NoCommand {
                valid_ms,
                last_rejection,
            } => match last_rejection {
                Some(r) => format!("no command sent within valid_ms ({valid_ms} ms); last rejection: {r}"),
                None => format!("no command sent within valid_ms ({valid_ms} ms): no usable frame"),
            },
            Uncommanded::Failsafe => "the vehicle reports its failsafe loiter".to_owned(),
            Uncommanded::Follows(s) => format!("the vehicle follows station `{s}`"),
        }
    }

    fn same_kind(&self, other: &Self) -> bool {
        std::mem::discriminant(self) == std::mem::discriminant(other)
            && !matches!((self, other), (Uncommanded::Follows(a), Uncommanded::Follows(b)) if a != b)
    }
}

/// Messages refused for their order in a row, consistent among
/// themselves: after [`RESTART_RUN`] of them the sender restarted its clock
/// or its sequence.
#[derive(Debug, Default, Clone)]
struct Restart {
    last: Option<(f64, u64)>,
    run: u32,
}

impl Restart {
    /// A message at `(t, seq)` was refused for its order; true when the run
    /// is long enough to take it as a restart.
    /// States carry no `seq` (`None`).
    fn refused(&mut self, t: f64, seq: Option<u64>, max_jump_s: f64) -> bool {
        let seq = seq.unwrap_or(0);
        let consistent = self.last.is_some_and(|(lt, ls)| {
            t > lt && t <= lt + max_jump_s && (seq == 0 || (seq > ls && seq <= ls.saturating_add(MAX_SEQ_LEAP)))
        });
        self.run = if consistent { self.run + 1 } else { 1 };
        self.last = Some((t, seq));
        if self.run >= RESTART_RUN {
            *self = Self::default();
            return true;
        }
        false
    }

    fn clear(&mut self) {
        self.run = 0;
        self.last = None;
    }
}

async fn vehicle_task(
    router: Arc<Router>,
    id: String,
    mut rx: mpsc::Receiver<VehicleMsg>,
    mut stop: watch::Receiver<bool>,
) {
    let ctx = router.ctx.clone();
    let cmd_pub = ctx
        .session
        .declare_publisher(ctx.keys.cmd(&id))
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .await;
    let status_pub = ctx
        .session
        .declare_publisher(ctx.keys.status(&id))
        .encoding(Encoding::APPLICATION_JSON)
        .await;
    let (cmd_pub, status_pub) = match (cmd_pub, status_pub) {
        (Ok(c), Ok(s)) => (c, s),
        (Err(e), _) | (_, Err(e)) => {
            tracing::error!(%id, "cannot declare the vehicle's publishers: {e}");
            router.forget(&id);
            return;
        }
    };
    let params = ctx.config.params.clone();
    ctx.fleet.register(&id, ctx.config.method.as_str());
    ctx.record(
        &id,
        EntryKind::Vehicle,
        serde_json::json!({ "method": ctx.config.method.as_str() }),
    );
    tracing::info!(%id, "vehicle discovered");
    let now = Instant::now();
    let mut v = Vehicle {
        controller: controller::build(ctx.config.method, &params),
        id,
        params,
        states: VecDeque::with_capacity(ctx.config.state_history),
        last_frame: None,
        last_data: now,
        token: None,
        link: LinkState::Alive,
        stale_since: None,
        paused: false,
        rejected: 0,
        tally: Tally::default(),
        last_tally_flush: now,
        frame_restart: Restart::default(),
        state_restart: Restart::default(),
        born: now,
        last_cmd_at: None,
        reported: Reported::default(),
        uncommanded: None,
        owner: None,
        term: 0,
        previous_yaw_rate: 0.0,
        cmd_pub,
        status_pub,
        ctx,
    };
    let forget_after = Duration::from_secs_f64(v.ctx.config.forget_stale_s);
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            m = rx.recv() => match m {
                Some(m) => v.handle(m).await,
                None => break,
            },
            _ = tick.tick() => {
                v.check_link().await;
                if v.stale_since.is_some_and(|t| t.elapsed() > forget_after) {
                    v.ctx.record(&v.id, EntryKind::Link, serde_json::json!({ "link": "forgotten" }));
                    tracing::info!(id = %v.id, "stale for forget_stale_s: vehicle forgotten");
                    router.forget(&v.id);
                    break;
                }
            }
            _ = stop.changed() => break,
        }
    }
    v.flush_tally();
    let _ = v.cmd_pub.undeclare().await;
    let _ = v.status_pub.undeclare().await;
}

impl Vehicle {
    fn reject(&mut self, kind: &str, reason: &str) {
        self.rejected += 1;
        self.ctx.fleet.reject_kind(&self.id, kind, reason);
        if self.tally.add(kind, reason) {
            tracing::warn!(id = %self.id, "rejected a message: {reason} (further `{kind}` rejections are counted, not logged)");
        }
    }

    /// Write the rejections counted since the last call as one recording entry.
    fn flush_tally(&mut self) {
        self.last_tally_flush = Instant::now();
        if let Some(p) = self.tally.take() {
            self.ctx.record(&self.id, EntryKind::Rejected, p);
        }
    }

    /// Forget the vehicle's ordering, history and controller state: its
    /// clock may have restarted.
    fn reset(&mut self) {
        self.states.clear();
        self.last_frame = None;
        self.controller.reset();
        self.previous_yaw_rate = 0.0;
        self.frame_restart.clear();
        self.state_restart.clear();
    }

    /// Fresh data from a stale vehicle: it is back. Its clock may have
    /// restarted, so forget the ordering and the controller's state.
    fn revive(&mut self) {
        if self.link == LinkState::Stale && self.token != Some(false) {
            self.link = LinkState::Alive;
            self.stale_since = None;
            self.reset();
            self.ctx.fleet.set_link(&self.id, LinkState::Alive);
            self.ctx
                .record(&self.id, EntryKind::Link, serde_json::json!({ "link": "alive" }));
            tracing::info!(id = %self.id, "link back: control resumes");
        }
    }

    /// A consistent run of `what` refused for its order: the vehicle
    /// restarted its clock or sequence (an autopilot reboot behind the
    /// bridge does). Start over from this message.
    fn restarted(&mut self, what: &str) {
        tracing::warn!(id = %self.id, "{what} restarted its clock or sequence: ordering and history reset");
        self.ctx.record(
            &self.id,
            EntryKind::Link,
            serde_json::json!({ "link": "alive", "restarted": what }),
        );
        self.reset();
    }

    async fn handle(&mut self, m: VehicleMsg) {
        match m {
            VehicleMsg::Token(alive) => {
                self.token = Some(alive);
                if !alive {
                    self.check_link().await;
                }
            }
            VehicleMsg::State(bytes) => match wire::decode_state(&bytes) {
                Err(e) => self.reject(&format!("state:{}", kind_of(&e)), &format!("state: {e}")),
                Ok(s) => {
                    self.revive();
                    let jump = self.ctx.config.max_time_jump_s;
                    let refusal = self.states.back().and_then(|last| {
                        if s.t <= last.t {
                            Some(("state:order", "state: timestamp out of order or repeated"))
                        } else if s.t > last.t + jump {
                            Some(("state:future", "state: timestamp far in the future"))
                        } else {
                            None
                        }
                    });
                    match refusal {
                        Some(_) if self.state_restart.refused(s.t, None, jump) => {
                            self.restarted("state");
                        }
                        Some((kind, reason)) => return self.reject(kind, reason),
                        None => self.state_restart.clear(),
                    }
                    if self.states.len() >= self.ctx.config.state_history {
                        self.states.pop_front();
                    }
                    self.last_data = Instant::now();
                    self.ctx.record(&self.id, EntryKind::State, &s);
                    self.report(&s);
                    self.states.push_back(s);
                }
            },
            VehicleMsg::Pixels(bytes) => match wire::decode_pixels(&bytes) {
                Err(e) => self.reject(&format!("pixels:{}", kind_of(&e)), &format!("pixels: {e}")),
                Ok(p) => {
                    self.revive();
                    self.frame(p).await;
                }
            },
            VehicleMsg::Oversized(topic, len) => {
                let e = wire::WireError::TooLarge {
                    len,
                    max: wire::MAX_PAYLOAD_BYTES,
                };
                self.reject(
                    &format!("{}:too_large", topic.as_str()),
                    &format!("{}: {e}", topic.as_str()),
                );
            }
            VehicleMsg::Request(r) => {
                let out = self.configure(r.patch, r.paused);
                let _ = r.reply.send(out);
            }
        }
    }

    /// Take what the vehicle's state says of its command acceptance.
    fn report(&mut self, s: &State) {
        let r = Reported {
            failsafe: s.failsafe == Some(true),
            cmd_station: s.cmd_station.clone(),
            cmd_term: s.cmd_term,
            cmds_refused: s.cmds_refused.unwrap_or(0),
            cmd_refusal: s.cmd_refusal.clone(),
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
            self.ctx.fleet.set_vehicle_refused(&self.id, r.cmds_refused);
        }
        self.reported = r;
    }

    /// Why the vehicle is alive but not under this station's control, if it is.
    fn uncommanded_now(&self) -> Option<Uncommanded> {
        if self.link != LinkState::Alive {
            return None;
        }
        let valid_ms = self.ctx.config.valid_ms;
        let since = self.last_cmd_at.unwrap_or(self.born);
        if self.owns() && since.elapsed() > Duration::from_millis(u64::from(valid_ms)) {
            let last_rejection = self.ctx.fleet.summary(&self.id).and_then(|s| s.last_rejection);
            return Some(Uncommanded::NoCommand {
                valid_ms,
                last_rejection,
            });
        }
        if self.reported.failsafe {
            return Some(Uncommanded::Failsafe);
        }
        let expected = self.owner.as_deref().unwrap_or(&self.ctx.config.name);
        match &self.reported.cmd_station {
            Some(s) if s != expected => Some(Uncommanded::Follows(s.clone())),
            _ => None,
        }
    }

    /// Whether this station owns the vehicle (as last computed).
    fn owns(&self) -> bool {
        self.owner.as_deref().is_none_or(|o| o == self.ctx.config.name)
    }

    /// Recompute the owner from the alive stations; on becoming the owner,
    /// take a term above every term seen (`ownership::claim_term`).
    fn update_owner(&mut self) {
        let owner = {
            let members = self.ctx.members.borrow();
            ownership::owner(&self.id, members.iter().map(String::as_str)).map(str::to_owned)
        };
        let name = &self.ctx.config.name;
        if owner == self.owner {
            // Owning, yet the vehicle follows another station of a term
            // not below ours (both claimed while the membership settled):
            // claim above it rather than wait for its command to lapse.
            let overtaken = self.reported.cmd_station.as_ref().is_some_and(|s| s != name)
                && self.reported.cmd_term.is_some_and(|t| t >= self.term);
            if self.owns() && overtaken {
                self.term = ownership::claim_term(self.term, self.term, self.reported.cmd_term);
            }
            return;
        }
        if owner.as_deref() == Some(name.as_str()) {
            let now_ms = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX));
            self.term = ownership::claim_term(now_ms, self.term, self.reported.cmd_term);
            tracing::info!(id = %self.id, term = self.term, "this station owns the vehicle: commanding");
        } else {
            tracing::info!(id = %self.id, owner = ?owner, "another station owns the vehicle: standing by");
        }
        self.ctx.record(
            &self.id,
            EntryKind::Link,
            serde_json::json!({ "link": self.link, "owner": owner }),
        );
        self.ctx.fleet.set_owner(&self.id, owner.clone());
        self.owner = owner;
    }

    /// The camera a `pixels` message names (`f`, `width`, `height`) is the
    /// vehicle's camera: when it differs from the controller's, the
    /// controller takes it, after the same validation as any parameter
    /// change (a focal length that makes `alpha` or the range inconsistent
    /// is refused, naming the field).
    fn adopt_camera(&mut self, p: &Pixels) -> Result<(), String> {
        let cam = &self.params.camera;
        if cam.focal_px == p.f && cam.width_px == p.width && cam.height_px == p.height {
            return Ok(());
        }
        let mut params = self.params.clone();
        params.camera.focal_px = p.f;
        params.camera.width_px = p.width;
        params.camera.height_px = p.height;
        params.validate().map_err(|e| e.to_string())?;
        tracing::info!(
            id = %self.id,
            f = p.f,
            width = p.width,
            height = p.height,
            "the vehicle's camera differs from the configured one: the controller takes it"
        );
        self.controller.set_params(&params);
        self.params = params;
        Ok(())
    }

    fn configure(
        &mut self,
        patch: Option<serde_json::Map<String, serde_json::Value>>,
        paused: Option<bool>,
    ) -> Result<serde_json::Value, String> {
        if let Some(patch) = patch {
            let p = patched_params(&self.params, &patch)?;
            self.controller.set_params(&p);
            self.params = p;
            tracing::info!(id = %self.id, "controller parameters changed");
        }
        if let Some(paused) = paused {
            if paused != self.paused {
                self.paused = paused;
                self.ctx.fleet.set_paused(&self.id, paused);
                self.recorded(EntryKind::Paused, serde_json::json!({ "paused": paused }));
                tracing::info!(id = %self.id, paused, "operator pause state changed");
            }
        }
        let reply = wire::ConfigReply {
            schema: wire::SCHEMA,
            id: self.id.clone(),
            method: self.ctx.config.method.as_str().to_owned(),
            params: self.params.clone(),
        };
        serde_json::to_value(reply).map_err(|e| e.to_string())
    }

    async fn check_link(&mut self) {
        if self.last_tally_flush.elapsed() >= Duration::from_secs(1) {
            self.flush_tally();
        }
        let now = self.uncommanded_now();
        let changed = match (&now, &self.uncommanded) {
            (Some(a), Some(b)) => !a.same_kind(b),
            (a, b) => a.is_some() != b.is_some(),
        };
        if changed {
            let reason = now.as_ref().map(Uncommanded::reason);
            match &reason {
                Some(r) => tracing::warn!(id = %self.id, "vehicle uncommanded: {r}"),
                None => tracing::info!(id = %self.id, "vehicle commanded again"),
            }
            self.ctx.record(
                &self.id,
                EntryKind::Link,
                serde_json::json!({ "link": self.link, "uncommanded": reason }),
            );
            self.ctx.fleet.set_uncommanded(&self.id, reason);
            self.uncommanded = now;
        }
        if self.link == LinkState::Stale {
            return;
        }
        let timeout = Duration::from_millis(self.ctx.config.data_timeout_ms);
        let why = if self.token == Some(false) {
            "liveliness token gone"
        } else if self.last_data.elapsed() > timeout {
            "no data within data_timeout_ms"
        } else {
            return;
        };
        self.link = LinkState::Stale;
        self.stale_since = Some(Instant::now());
        self.ctx.fleet.set_link(&self.id, LinkState::Stale);
        self.recorded(EntryKind::Link, serde_json::json!({ "link": "stale" }));
        tracing::warn!(id = %self.id, "link lost ({why}): vehicle stale, no further commands");
        let t = self.last_frame.map_or(0.0, |(t, _)| t);
        let status = Status {
            schema: wire::SCHEMA,
            t,
            mode: "stale".to_owned(),
            n1: None,
            g1: None,
            range_m: None,
            range_limit_m: self.params.perception.range_limit_m,
            yaw_rate: 0.0,
            pan_rate: 0.0,
            tilt_rate: 0.0,
            solve_us: 0.0,
            solver: "none".to_owned(),
            rejected: self.rejected,
        };
        // The fleet store learns it through `set_link` above; no sample is
        // recorded, so `frames` keeps counting frames only.
        let _ = self.status_pub.put(wire::encode(&status)).await;
    }

    /// Why frame `p` is out of order, if it is.
    fn frame_order(&self, p: &Pixels) -> Option<(&'static str, &'static str)> {
        let (t, seq) = self.last_frame?;
        if p.seq <= seq || p.t <= t {
            Some((
                "pixels:order",
                "pixels: frame out of order or repeated (seq or t not increasing)",
            ))
        } else if p.t > t + self.ctx.config.max_time_jump_s {
            Some(("pixels:future", "pixels: timestamp far in the future"))
        } else if p.seq > seq.saturating_add(MAX_SEQ_LEAP) {
            Some(("pixels:leap", "pixels: seq leaps ahead by more than 1000"))
        } else {
            None
        }
    }

    async fn frame(&mut self, p: Pixels) {
        self.ctx.fleet.frame_started(&self.id);
        match self.frame_order(&p) {
            Some(_)
                if self
                    .frame_restart
                    .refused(p.t, Some(p.seq), self.ctx.config.max_time_jump_s) =>
            {
                self.restarted("pixels");
            }
            Some((kind, reason)) => return self.reject(kind, reason),
            None => self.frame_restart.clear(),
        }
        // A frame in order proves the vehicle is there (even if no command
        // can answer it: that shows as `uncommanded`); one refused for its
        // order proves nothing.
        self.last_data = Instant::now();
        let lead = self.ctx.config.max_state_lead_ms as f64 / 1000.0;
        let s = match state_at(&self.states, p.t, lead) {
            Ok(s) => s,
            Err(why) => return self.reject("pixels:nostate", &format!("pixels: {why}")),
        };
        self.last_frame = Some((p.t, p.seq));
        self.ctx.fleet.set_failsafe(&self.id, s.failsafe == Some(true));
        self.recorded(EntryKind::Pixels, &p);
        let obs = Observation {
            t: p.t,
            pixel: p.pixel(),
            attitude: Attitude {
                roll: s.roll,
                pitch: s.pitch,
                yaw: s.yaw,
            },
            gimbal: GimbalAngles {
                pan: s.pan,
                tilt: s.tilt,
            },
            airspeed: s.airspeed,
            altitude: s.altitude,
            gps_position: s.x.zip(s.y).map(|(x, y)| [x, y]),
            ground_velocity: s.ground_vx.zip(s.ground_vy).map(|(x, y)| [x, y]),
            wind: s.wind_x.zip(s.wind_y).map(|(x, y)| [x, y]),
        };
        if let Err(e) = obs.validate(p.width, p.height) {
            return self.reject("pixels:observation", &format!("pixels: {e}"));
        }
        if let Err(why) = self.adopt_camera(&p) {
            return self.reject("pixels:camera", &format!("pixels: {why}"));
        }
        let step = match self.controller.step(&obs) {
            Ok(step) => step,
            Err(e) => return self.reject("pixels:observation", &format!("pixels: {e}")),
        };
        self.update_owner();
        let pr = &self.params;
        let (mut command, mut mode) = (step.command, step.mode.as_str().to_owned());
        if self.paused {
            // Operator pause: loiter on the safe clockwise orbit, gimbal held.
            command.yaw_rate = controller::lost_yaw_rate(&obs, pr, self.previous_yaw_rate);
            let (pan, tilt) = controller::gimbal::hold(obs.gimbal, pr.mpc.dt_s, &pr.gimbal);
            command.pan_rate = pan;
            command.tilt_rate = tilt;
            mode = "paused".to_owned();
        }
        // Last line of defence: never publish a NaN or out-of-limit command.
        let yaw = controller::enforce_yaw_limits(
            command.yaw_rate,
            self.previous_yaw_rate,
            pr.uav.yaw_rate_max,
            pr.uav.yaw_rate_step_max,
        );
        let clip = |x: f64, m: f64| if x.is_finite() { x.clamp(-m, m) } else { 0.0 };
        command.yaw_rate = yaw;
        command.pan_rate = clip(command.pan_rate, pr.gimbal.pan_rate_max);
        command.tilt_rate = clip(command.tilt_rate, pr.gimbal.tilt_rate_max);
        self.previous_yaw_rate = yaw;
        let alive = self.link == LinkState::Alive && self.owns();
        if alive {
            let cmd = Cmd {
                schema: wire::SCHEMA,
                t: p.t,
                seq: p.seq,
                yaw_rate: command.yaw_rate,
                pan_rate: command.pan_rate,
                tilt_rate: command.tilt_rate,
                mode: mode.clone(),
                valid_ms: self.ctx.config.valid_ms,
                station: self.ctx.config.name.clone(),
                term: self.term,
            };
            match self.cmd_pub.put(wire::encode(&cmd)).await {
                Ok(()) => {
                    self.last_cmd_at = Some(Instant::now());
                    self.recorded(EntryKind::Command, &cmd);
                }
                Err(e) => tracing::warn!(id = %self.id, "cannot publish cmd: {e}"),
            }
        }
        let status = Status {
            schema: wire::SCHEMA,
            t: p.t,
            mode: mode.clone(),
            n1: step.n1,
            g1: step.perception.map(|q| q.g1),
            range_m: step.perception.map(|q| q.range),
            range_limit_m: pr.perception.range_limit_m,
            yaw_rate: command.yaw_rate,
            pan_rate: command.pan_rate,
            tilt_rate: command.tilt_rate,
            solve_us: step.solve.time_us.max(0.0),
            solver: step.solve.outcome.as_str().to_owned(),
            rejected: self.rejected,
        };
        if alive {
            if let Err(e) = self.status_pub.put(wire::encode(&status)).await {
                tracing::debug!(id = %self.id, "cannot publish status: {e}");
            }
        }
        let estimate = self.controller.target_estimate();
        let uav_xy = s.x.zip(s.y).map(|(x, y)| [x, y]);
        let finite2 = |v: [f64; 2]| v.iter().all(|x| x.is_finite()).then_some(v);
        let sample = Sample {
            t: p.t,
            mode,
            n1: step.n1,
            g1: status.g1,
            range_m: status.range_m,
            range_limit_m: pr.perception.range_limit_m,
            desired_radius_m: pr.perception.desired_radius_m,
            yaw_rate: command.yaw_rate,
            pan_rate: command.pan_rate,
            tilt_rate: command.tilt_rate,
            solve_us: status.solve_us,
            solver: status.solver,
            pixel: obs.pixel.map(|q| [q.u, q.v]),
            ideal_pixel: step.ideal_pixel.map(|q| [q.u, q.v]),
            uav_xy,
            uav_yaw: Some(s.yaw),
            target_xy: s.target_x.zip(s.target_y).map(|(x, y)| [x, y]),
            target_velocity: estimate.and_then(|e| finite2(e.velocity)),
            target_velocity_std: estimate
                .map(|e| e.velocity_std()[0].max(e.velocity_std()[1]))
                .filter(|x| x.is_finite()),
            target_xy_estimate: estimate.zip(uav_xy).and_then(|(e, u)| finite2(e.target_position(u))),
            wind: self.controller.wind_estimate().and_then(|w| finite2(w.wind)),
            crab_rad: crate::controller::wind::crab_angle(
                s.yaw,
                s.airspeed,
                obs.ground_velocity,
                self.controller.wind_estimate().map(|w| w.wind),
            ),
            rejected: self.rejected,
            gimbal_control: s.gimbal_control.clone(),
        };
        self.recorded(EntryKind::Sample, &sample);
        self.ctx.fleet.record(&self.id, sample, alive);
    }

    /// Record an entry (see [`VehicleContext::record`]).
    fn recorded(&self, kind: EntryKind, payload: impl serde::Serialize) {
        self.ctx.record(&self.id, kind, payload);
    }
}

/// A short, bounded name for a decoding error's kind (for log-once).
fn kind_of(e: &wire::WireError) -> &'static str {
    match e {
        wire::WireError::TooLarge { .. } => "too_large",
        wire::WireError::Malformed { .. } => "malformed",
        wire::WireError::Schema(_) => "schema",
        wire::WireError::NotFinite(f)
        | wire::WireError::Missing(f, _)
        | wire::WireError::OutOfRange { field: f, .. } => f,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(t: f64, yaw: f64) -> State {
        State {
            schema: 1,
            t,
            roll: t,
            pitch: 0.0,
            yaw,
            pan: 0.0,
            tilt: -0.5,
            airspeed: 16.0,
            altitude: 50.0,
            x: Some(10.0 * t),
            y: None,
            target_x: None,
            target_y: None,
            failsafe: None,
            ..State::default()
        }
    }

    #[test]
    fn interpolation_brackets_wraps_and_refuses_outside() {
        let h: VecDeque<_> = [st(0.0, 3.1), st(0.1, -3.1), st(0.2, -3.0)].into_iter().collect();
        let s = state_at(&h, 0.05, 0.1).unwrap();
        assert!((s.roll - 0.05).abs() < 1e-12);
        assert!((s.x.unwrap() - 0.5).abs() < 1e-12);
        // Halfway from 3.1 to -3.1 the short way is pi, not 0.
        assert!((s.yaw.abs() - std::f64::consts::PI).abs() < 1e-9, "{}", s.yaw);
        assert_eq!(state_at(&h, 0.25, 0.1).unwrap().t, 0.2);
        assert!(state_at(&h, 0.5, 0.1).is_err());
        assert!(state_at(&h, -0.1, 0.1).is_err());
        assert!(state_at(&VecDeque::new(), 0.0, 0.1).is_err());
    }

    #[test]
    fn config_patches_are_strict_and_validated() {
        let p = Params::default();
        let ok = wire::decode_config_patch(br#"{"perception":{"desired_radius_m":60.0}}"#).unwrap();
        assert_eq!(patched_params(&p, &ok).unwrap().perception.desired_radius_m, 60.0);
        let unknown = wire::decode_config_patch(br#"{"perception":{"radius":60.0}}"#).unwrap();
        assert!(patched_params(&p, &unknown).unwrap_err().contains("radius"));
        let bad = wire::decode_config_patch(br#"{"perception":{"desired_radius_m":5.0}}"#).unwrap();
        assert!(
            patched_params(&p, &bad)
                .unwrap_err()
                .contains("perception.desired_radius_m")
        );
    }

    #[test]
    fn shipped_station_config_loads_and_bad_fields_are_named() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        StationConfig::from_file(&root.join("config/station.toml")).unwrap();
        let e = StationConfig::from_toml("valid_msx = 3\n", root)
            .unwrap_err()
            .to_string();
        assert!(e.contains("valid_msx"), "{e}");
        let e = StationConfig::from_toml("valid_ms = 0\n", root)
            .unwrap_err()
            .to_string();
        assert!(e.contains("valid_ms"), "{e}");
    }
}
