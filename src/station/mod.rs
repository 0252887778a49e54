//! The ground station (`keepsight serve`): discovers vehicles at run time,
//! runs one controller task per vehicle, pairs each camera frame with the
//! vehicle state interpolated at the frame's capture time, publishes `cmd`
//! and `status` every step, serves the `config` and `fleet` queryables, and
//! writes every step into [`Fleet`].
//!
//! Untrusted bytes enter through [`crate::wire`]'s decoders; a rejected message is
//! counted for its vehicle, logged once per kind, and never touches another
//! vehicle. Zenoh callbacks only copy bytes into bounded channels; every
//! Zenoh call happens in a task. This module owns the station's tasks; it
//! does not touch the controllers' internals or the dashboard.

use crate::record::{RecordConfig, Recorder};
use crate::telemetry::{Fleet, OperatorRequest};
use crate::wire::keys::Keys;
use crate::wire::ownership::Roster;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;

mod admission;
mod config;
mod context;
mod dispatch;
mod error;
mod health;
mod inbox;
mod load;
mod membership;
mod operator;
mod queries;
mod slots;
mod task;

pub use config::StationConfig;
use context::VehicleContext;
use dispatch::Router;
pub use dispatch::STATION_ENTRY_ID;
pub use error::StationError;
use inbox::FrameCounts;
use slots::SlotStore;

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
        let (shutdown, stop) = watch::channel(false);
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
            stop: stop.clone(),
            vehicles: std::sync::RwLock::new(HashMap::new()),
            tasks: std::sync::Mutex::new(Vec::new()),
            frames: frames.clone(),
            dropped: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            pending: std::sync::Mutex::new(std::collections::BTreeMap::new()),
            admission: std::sync::Mutex::new(admission::Admission::new(Instant::now())),
        });
        fleet.set_probe(health::probe(&router));

        let mut subscribers = dispatch::declare_inputs(&session, &keys, &router).await?;
        subscribers.extend(membership::declare_subscribers(&session, &keys, &config.name, &roster_tx).await?);
        let tokens = membership::declare_tokens(&session, &keys, &config.name, capacity).await?;
        let (op_tx, op_rx) = mpsc::channel::<OperatorRequest>(64);
        let (saturated_tx, saturated_rx) = watch::channel(false);
        let tasks = vec![
            queries::spawn_config(&session, &keys, router.clone(), stop.clone()).await?,
            queries::spawn_fleet(&session, &keys, fleet.clone(), config.name.clone(), stop.clone()).await?,
            queries::spawn_schemas(&session, &keys, stop.clone()).await?,
            operator::spawn(router.clone(), session.clone(), keys.clone(), op_rx, stop.clone()),
            dispatch::spawn_pending_flush(router.clone(), stop.clone()),
            // The load, once a second: saturation, shedding, the summary.
            tokio::spawn(load::watch_load(
                load::LoadWatch {
                    fleet: fleet.clone(),
                    frames: frames.clone(),
                    slots: slots.clone(),
                    roster: roster_rx.clone(),
                    me: config.name.clone(),
                    max_vehicles: config.max_vehicles,
                    saturated: saturated_tx,
                },
                stop.clone(),
            )),
            membership::spawn_flag_token(
                session.clone(),
                keys.station_full(&config.name),
                slots.full(),
                (
                    "the station is full: it claims no more vehicles",
                    "the station has room again",
                ),
                stop.clone(),
            ),
            membership::spawn_flag_token(
                session.clone(),
                keys.station_saturated(&config.name),
                saturated_rx,
                (
                    "the station is saturated: no station sheds vehicles to it",
                    "the station keeps up again",
                ),
                stop.clone(),
            ),
            hold_until_stop(subscribers, tokens, stop),
        ];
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

/// Keep the declarations alive until `stop`, then undeclare them.
fn hold_until_stop(
    subscribers: Vec<Subscriber<()>>,
    tokens: Vec<LivelinessToken>,
    mut stop: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let _ = stop.changed().await;
        for s in subscribers {
            let _ = s.undeclare().await;
        }
        for t in tokens {
            let _ = t.undeclare().await;
        }
    })
}
