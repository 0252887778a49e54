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

use crate::record::{RecordConfig, Recorder};
use crate::telemetry::{Fleet, OperatorAction, OperatorRequest};
use crate::wire;
use crate::wire::keys::{Keys, StationToken, Topic};
use crate::wire::ownership::Roster;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot, watch};
use zenoh::bytes::Encoding;
use zenoh::sample::SampleKind;

mod config;
mod context;
mod dispatch;
mod health;
mod inbox;
mod load;
mod slots;
mod task;

pub use config::StationConfig;
use context::{ConfigRequest, VehicleContext, VehicleMsg};
use dispatch::Router;
pub use dispatch::STATION_ENTRY_ID;
use inbox::FrameCounts;
use slots::SlotStore;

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
    Key(#[from] crate::wire::keys::KeyError),
    /// The session could not be opened.
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    /// A Zenoh declaration failed.
    #[error("zenoh: cannot declare {what}: {message}")]
    Declare {
        /// What was being declared.
        what: String,
        /// Zenoh's message.
        message: String,
    },
}

/// Apply `edit` to a copy of the shared roster and publish the copy when
/// `edit` says it changed something; returns whether it did.
fn edit_roster(roster: &watch::Sender<Arc<Roster>>, edit: impl FnOnce(&mut Roster) -> bool) -> bool {
    roster.send_if_modified(|r| {
        let mut next = (**r).clone();
        let changed = edit(&mut next);
        if changed {
            *r = Arc::new(next);
        }
        changed
    })
}

fn declare_err(what: &str, e: impl std::fmt::Display) -> StationError {
    StationError::Declare {
        what: what.to_owned(),
        message: e.to_string(),
    }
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

pub use crate::control::history::state_at;
pub use crate::control::patched_params;
pub use crate::control::{MAX_SEQ_LEAP, RESTART_RUN};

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
        let capacity = u32::try_from(config.max_vehicles).unwrap_or(u32::MAX);
        let mut roster = Roster::of([config.name.as_str()]);
        roster.set_capacity(&config.name, Some(capacity));
        let (roster_tx, roster_rx) = watch::channel(Arc::new(roster));
        let roster_tx = Arc::new(roster_tx);
        let slots = Arc::new(SlotStore::new(&config.name, config.max_vehicles));
        let frames = Arc::new(FrameCounts::default());
        let router = Arc::new(Router {
            ctx: Arc::new(VehicleContext {
                session: session.clone(),
                keys: keys.clone(),
                fleet: fleet.clone(),
                config: config.clone(),
                recorder,
                roster: roster_rx.clone(),
                slots: slots.clone(),
                frames: frames.clone(),
                record_failing: std::sync::atomic::AtomicBool::new(false),
                started: Instant::now(),
            }),
            runtime: tokio::runtime::Handle::current(),
            stop: shutdown_rx.clone(),
            vehicles: std::sync::RwLock::new(HashMap::new()),
            tasks: std::sync::Mutex::new(Vec::new()),
            frames: frames.clone(),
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
        // The other stations and their claims: who owns which vehicle
        // follows from them (`wire::ownership::Roster`).
        let stations = {
            let (k, own, roster) = (keys.clone(), config.name.clone(), roster_tx.clone());
            session
                .liveliness()
                .declare_subscriber(keys.all_station_tokens())
                .history(true)
                .callback(move |sample| {
                    let Some((name, token)) = k.parse_station_token(sample.key_expr().as_str()) else {
                        return;
                    };
                    if name == own {
                        return;
                    }
                    let put = sample.kind() == SampleKind::Put;
                    let changed = edit_roster(&roster, |next| match token {
                        StationToken::Alive => next.set_alive(name, put),
                        StationToken::Capacity(n) => next.set_capacity(name, put.then_some(n)),
                        StationToken::Full => next.set_full(name, put),
                    });
                    if changed {
                        tracing::info!(station = name, ?token, present = put, "station membership changed");
                    }
                })
                .await
                .map_err(|e| declare_err(&keys.all_station_tokens(), e))?
        };
        let claims = {
            let (k, roster) = (keys.clone(), roster_tx.clone());
            session
                .liveliness()
                .declare_subscriber(keys.all_claims())
                .history(true)
                .callback(move |sample| {
                    let Some((id, station)) = k.parse_claim(sample.key_expr().as_str()) else {
                        return;
                    };
                    let put = sample.kind() == SampleKind::Put;
                    edit_roster(&roster, |next| next.set_claim(id, station, put));
                })
                .await
                .map_err(|e| declare_err(&keys.all_claims(), e))?
        };
        let token = session
            .liveliness()
            .declare_token(keys.station_alive(&config.name))
            .await
            .map_err(|e| declare_err(&keys.station_alive(&config.name), e))?;
        let capacity_token = session
            .liveliness()
            .declare_token(keys.station_capacity(&config.name, capacity))
            .await
            .map_err(|e| declare_err(&keys.station_capacity(&config.name, capacity), e))?;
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
        // same path as the queryable, and, once it is in force here, goes
        // to every other station's `config` queryable, so that the owner
        // (and every standby) applies it whichever dashboard it came from.
        {
            let (router, mut stop) = (router.clone(), shutdown_rx.clone());
            let (session, keys) = (session.clone(), keys.clone());
            let mut op_rx = op_rx;
            tasks.push(tokio::spawn(async move {
                loop {
                    let r = tokio::select! {
                        r = op_rx.recv() => match r { Some(r) => r, None => break },
                        _ = stop.changed() => break,
                    };
                    let (patch, paused) = operator_request(&r.action);
                    let (reply, local) = oneshot::channel();
                    let req = ConfigRequest {
                        patch: patch.clone(),
                        paused,
                        reply,
                    };
                    router.request(&r.id, req);
                    let (session, keys) = (session.clone(), keys.clone());
                    tokio::spawn(async move {
                        let result = match tokio::time::timeout(Duration::from_secs(2), local).await {
                            Ok(Ok(x)) => x,
                            _ => Err("the vehicle task did not answer".to_owned()),
                        };
                        if result.is_ok() {
                            forward(&session, &keys, &r.id, patch, paused).await;
                        }
                        let _ = r.reply.send(result);
                    });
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
        // The load, once a second: saturation, shedding, the summary.
        tasks.push(tokio::spawn(load::watch_load(
            fleet.clone(),
            frames.clone(),
            slots.clone(),
            roster_rx.clone(),
            config.name.clone(),
            config.max_vehicles,
            shutdown_rx.clone(),
        )));
        // The `full` token, while no slot is free.
        {
            let (session, key, mut stop) = (session.clone(), keys.station_full(&config.name), shutdown_rx.clone());
            let mut full = slots.full();
            tasks.push(tokio::spawn(async move {
                let mut token = None;
                loop {
                    let now_full = *full.borrow_and_update();
                    if now_full && token.is_none() {
                        match session.liveliness().declare_token(&key).await {
                            Ok(t) => {
                                tracing::info!("the station is full: it claims no more vehicles");
                                token = Some(t);
                            }
                            Err(e) => tracing::warn!("cannot declare the `full` token: {e}"),
                        }
                    } else if !now_full && let Some(t) = token.take() {
                        tracing::info!("the station has room again");
                        let _ = t.undeclare().await;
                    }
                    tokio::select! {
                        r = full.changed() => if r.is_err() { break },
                        _ = stop.changed() => break,
                    }
                }
                if let Some(t) = token {
                    let _ = t.undeclare().await;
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
                let _ = claims.undeclare().await;
                let _ = token.undeclare().await;
                let _ = capacity_token.undeclare().await;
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

/// Send an operator's change of vehicle `id` to every other station's
/// `config` queryable (the owner among them); their answers are logged.
async fn forward(
    session: &zenoh::Session,
    keys: &Keys,
    id: &str,
    patch: Option<serde_json::Map<String, serde_json::Value>>,
    paused: Option<bool>,
) {
    let mut body = patch.unwrap_or_default();
    if let Some(p) = paused {
        body.insert("paused".into(), serde_json::Value::Bool(p));
    }
    let key = keys.config(id);
    let replies = match session
        .get(&key)
        .payload(serde_json::Value::Object(body).to_string())
        .encoding(Encoding::APPLICATION_JSON)
        .allowed_destination(zenoh::sample::Locality::Remote)
        .target(zenoh::query::QueryTarget::All)
        // Every station replies on the same key: keep every reply.
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(2))
        .await
    {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(%id, "cannot forward the operator's change to the other stations: {e}");
            return;
        }
    };
    let (mut ok, mut failed) = (0, 0);
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(_) => ok += 1,
            Err(e) => {
                failed += 1;
                let why = e.payload().try_to_string().map(|s| s.into_owned()).unwrap_or_default();
                tracing::warn!(%id, "another station refused the operator's change: {why}");
            }
        }
    }
    tracing::info!(%id, applied = ok, refused = failed, "operator's change forwarded to the other stations");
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
        let mut patch = match q.payload() {
            Some(p) if !p.is_empty() => Some(wire::decode_config_patch(&p.to_bytes()).map_err(|e| e.to_string())?),
            _ => None,
        };
        // `paused` beside the parameter tables: pause or resume.
        let paused = match patch.as_mut().and_then(|p| p.remove("paused")) {
            None => None,
            Some(serde_json::Value::Bool(b)) => Some(b),
            Some(_) => return Err("`paused` must be true or false".to_owned()),
        };
        let patch = patch.filter(|p| !p.is_empty());
        let (reply, rx) = oneshot::channel();
        router.request(id, ConfigRequest { patch, paused, reply });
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
