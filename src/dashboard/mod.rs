//! The browser dashboard: an axum edge over the fleet store.
//!
//! It owns the HTTP API (`/api/fleet`, `/api/uav/{id}/history`, the live SSE
//! stream `/api/live`, the operator actions and, in replay mode,
//! `/api/replay/*`), the operator-token check and the embedded web assets.
//! It reads [`Fleet`] and sends
//! [`OperatorRequest`]s to the station; it never touches the controller or
//! Zenoh, and it never validates parameters beyond finiteness and sign (the
//! station owns that and answers with an error naming the field).
//!
//! Everything is bounded: request bodies ([`MAX_BODY_BYTES`]), request time
//! ([`REQUEST_TIMEOUT`]), live clients ([`MAX_LIVE_CLIENTS`]) and each live
//! batch ([`live::MAX_BATCH_EVENTS`]).

pub mod assets;
pub mod auth;
pub mod conns;
pub mod error;
pub mod guard;
pub mod live;
pub mod metrics;
pub mod replay;
pub mod routes;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::StatusCode;
use axum::routing::{any, get, post};
use std::future::Future;
use std::net::{Ipv4Addr, SocketAddr};
use std::sync::{Arc, RwLock};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tower_http::timeout::TimeoutLayer;

use crate::telemetry::{Fleet, OperatorRequest};

/// The environment variable that supplies the operator token when the
/// configuration gives none.
pub const TOKEN_ENV: &str = "KEEPSIGHT_TOKEN";

/// Largest accepted request body, bytes.
pub const MAX_BODY_BYTES: usize = 4096;

/// No request (other than the live stream, whose headers are sent at once)
/// takes longer than this.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(5);

/// How long an operator action waits for the station's answer.
pub const OPERATOR_TIMEOUT: Duration = Duration::from_secs(2);

/// Most simultaneous live-stream clients; a client beyond them takes the
/// place of the oldest stream of a client without the operator token.
pub const MAX_LIVE_CLIENTS: usize = 32;

/// Longest history a client may ask for, seconds.
pub const MAX_HISTORY_S: f64 = 3600.0;

/// Most simultaneous connections, so the dashboard never holds more than
/// this many file descriptors; a connection beyond them takes the place of
/// the one idle longest (no request in progress), and is closed at once
/// only when none is idle.
pub const MAX_CONNECTIONS: usize = 256;

/// A connection must send a request's headers within this time, and an idle
/// keep-alive connection is closed after it.
pub const HEADER_READ_TIMEOUT: Duration = Duration::from_secs(10);

/// How long a stopping dashboard waits for requests in flight.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(2);

/// Errors of the dashboard server.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// The listening socket could not be bound.
    #[error("dashboard: cannot bind {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The server failed while running.
    #[error("dashboard: server failed: {0}")]
    Serve(#[source] std::io::Error),
}

/// Where the dashboard listens and which operator token it accepts. It
/// reads from a `[dashboard]` table of a config file (unknown fields are
/// refused); call [`DashboardConfig::resolved`] to apply the environment.
#[derive(Clone, PartialEq, Eq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DashboardConfig {
    /// Listening address; default `127.0.0.1:8080`. On any address other than
    /// loopback, every endpoint requires the token.
    pub bind: SocketAddr,
    /// The operator token (`Authorization: Bearer TOKEN`). `None` disables the
    /// operator actions (and, off loopback, the whole dashboard).
    pub token: Option<String>,
    /// Host names the dashboard answers to besides IP literals and
    /// `localhost` (a browser sends the name it resolved in `Host`; any
    /// other name is refused, so a DNS-rebinding page cannot read the fleet).
    pub allowed_hosts: Vec<String>,
}

impl DashboardConfig {
    /// The dashboard of a config file's `[dashboard]` table (strict:
    /// unknown keys are errors), or the defaults without one.
    ///
    /// # Errors
    /// A message naming the offending key.
    pub fn from_table(table: Option<&toml::Table>) -> Result<Self, String> {
        match table {
            None => Ok(Self::default()),
            Some(t) => t
                .clone()
                .try_into()
                .map_err(|e| format!("invalid `[dashboard]` table: {e}")),
        }
    }
}

impl Default for DashboardConfig {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from((Ipv4Addr::LOCALHOST, 8080)),
            token: None,
            allowed_hosts: Vec::new(),
        }
    }
}

impl std::fmt::Debug for DashboardConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The token itself never appears in logs.
        f.debug_struct("DashboardConfig")
            .field("bind", &self.bind)
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .field("allowed_hosts", &self.allowed_hosts)
            .finish()
    }
}

impl DashboardConfig {
    /// The configuration for `bind`, with the token from `token` or, when that
    /// is `None`, from [`TOKEN_ENV`]. An empty token counts as none.
    pub fn new(bind: SocketAddr, token: Option<String>) -> Self {
        let given = |t: &String| !t.trim().is_empty();
        let token = token
            .filter(given)
            .or_else(|| std::env::var(TOKEN_ENV).ok())
            .filter(given);
        Self {
            bind,
            token,
            allowed_hosts: Vec::new(),
        }
    }

    /// This configuration with the token taken from [`TOKEN_ENV`] when the
    /// file gave none.
    #[must_use]
    pub fn resolved(self) -> Self {
        Self {
            allowed_hosts: self.allowed_hosts,
            ..Self::new(self.bind, self.token)
        }
    }

    /// Whether [`Self::bind`] is a loopback address.
    pub fn is_loopback(&self) -> bool {
        self.bind.ip().is_loopback()
    }
}

/// The fleet the dashboard shows. Live, it never changes; in replay a seek
/// swaps in a freshly filled fleet and bumps the generation so live clients
/// resubscribe and reload.
#[derive(Debug)]
pub struct FleetSource {
    current: RwLock<Arc<Fleet>>,
    generation: watch::Sender<u64>,
}

impl FleetSource {
    /// A source showing `fleet`.
    pub fn new(fleet: Arc<Fleet>) -> Arc<Self> {
        let (generation, _) = watch::channel(0);
        Arc::new(Self {
            current: RwLock::new(fleet),
            generation,
        })
    }

    /// The fleet shown now.
    pub fn get(&self) -> Arc<Fleet> {
        Arc::clone(&self.current.read().unwrap_or_else(|e| e.into_inner()))
    }

    /// Show `fleet` from now on; live clients are told to reload.
    pub fn replace(&self, fleet: Arc<Fleet>) {
        *self.current.write().unwrap_or_else(|e| e.into_inner()) = fleet;
        self.generation.send_modify(|g| *g += 1);
    }

    /// A receiver that changes on every [`Self::replace`].
    pub fn generations(&self) -> watch::Receiver<u64> {
        self.generation.subscribe()
    }
}

/// Everything the handlers share.
#[derive(Clone)]
pub struct AppState {
    /// The fleet shown.
    pub fleet: Arc<FleetSource>,
    /// Where operator actions go (the station owns the receiver).
    pub operator: mpsc::Sender<OperatorRequest>,
    /// The operator token, if any.
    pub(crate) token: Option<Arc<str>>,
    /// Whether every endpoint (not just the operator ones) needs the token.
    pub(crate) token_everywhere: bool,
    /// The replay driver, in replay mode.
    pub replay: Option<replay::ReplayHandle>,
    /// Resolves live streams when the server stops.
    pub(crate) stopping: watch::Receiver<bool>,
    stop_tx: Arc<watch::Sender<bool>>,
    /// Bounds the number of live clients.
    pub(crate) live_slots: Arc<conns::LiveStreams>,
    /// Host names accepted besides IP literals and `localhost`.
    pub(crate) allowed_hosts: Arc<[String]>,
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState")
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .field("token_everywhere", &self.token_everywhere)
            .field("replay", &self.replay.is_some())
            .finish_non_exhaustive()
    }
}

impl AppState {
    /// State for a live station: `fleet` is shown, actions go to `operator`,
    /// and `config` decides the token policy.
    pub fn new(fleet: Arc<Fleet>, operator: mpsc::Sender<OperatorRequest>, config: &DashboardConfig) -> Self {
        let (stop_tx, stopping) = watch::channel(false);
        Self {
            fleet: FleetSource::new(fleet),
            operator,
            token: config.token.as_deref().map(Arc::from),
            token_everywhere: !config.is_loopback(),
            replay: None,
            stopping,
            stop_tx: Arc::new(stop_tx),
            live_slots: conns::LiveStreams::new(MAX_LIVE_CLIENTS),
            allowed_hosts: config.allowed_hosts.iter().map(|h| h.to_ascii_lowercase()).collect(),
        }
    }

    /// The same state in replay mode, driven by `replay` (whose fleet source
    /// replaces this state's).
    pub fn with_replay(mut self, replay: replay::ReplayHandle) -> Self {
        self.fleet = replay.source();
        self.replay = Some(replay);
        self
    }

    /// End every live stream (called when the server shuts down).
    pub fn stop_live(&self) {
        let _ = self.stop_tx.send(true);
    }
}

/// The dashboard's router: the API, the live stream and the embedded UI.
pub fn app(state: AppState) -> Router {
    let api = Router::new()
        .route("/api/fleet", get(routes::fleet))
        .route("/api/uav/{id}/history", get(routes::history))
        .route("/api/uav/{id}/ranges", post(routes::set_ranges))
        .route("/api/uav/{id}/pause", post(routes::pause))
        .route("/api/uav/{id}/resume", post(routes::resume))
        .route("/api/uav/{id}/config", post(routes::configure))
        .route("/api/replay", get(replay::status))
        .route("/api/replay/play", post(replay::play))
        .route("/api/replay/pause", post(replay::pause))
        .route("/api/replay/seek", post(replay::seek))
        .route("/api/schema/{name}", get(routes::schema))
        .route("/metrics", get(metrics::metrics))
        .route("/healthz", get(metrics::healthz))
        .route("/readyz", get(metrics::readyz))
        .route("/api", any(routes::api_not_found))
        .route("/api/{*rest}", any(routes::api_not_found))
        .fallback(assets::asset)
        .layer(TimeoutLayer::with_status_code(
            StatusCode::GATEWAY_TIMEOUT,
            REQUEST_TIMEOUT,
        ));
    Router::new()
        .route("/api/live", get(live::live))
        .merge(api)
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require_token_everywhere,
        ))
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn_with_state(state.clone(), guard::check_host))
        .layer(axum::middleware::from_fn(guard::security_headers))
        .with_state(state)
}

/// Bind `config.bind` and serve the dashboard for `fleet` until `shutdown`
/// resolves, then stop gracefully (live streams end at once).
///
/// # Errors
/// [`DashboardError::Bind`] if the address cannot be bound,
/// [`DashboardError::Serve`] if the server fails.
pub async fn serve(
    config: DashboardConfig,
    fleet: Arc<Fleet>,
    operator: mpsc::Sender<OperatorRequest>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), DashboardError> {
    let state = AppState::new(fleet, operator, &config);
    serve_state(&config, state, shutdown).await
}

/// Bind `config.bind` and serve `state` (live or replay) until `shutdown`.
///
/// # Errors
/// As [`serve`].
pub async fn serve_state(
    config: &DashboardConfig,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), DashboardError> {
    let listener = tokio::net::TcpListener::bind(config.bind)
        .await
        .map_err(|source| DashboardError::Bind {
            addr: config.bind,
            source,
        })?;
    serve_listener(listener, state, shutdown).await
}

/// Serve `state` on an already bound `listener` until `shutdown` (tests bind
/// port 0 and read the port from the listener).
///
/// # Errors
/// [`DashboardError::Serve`] if the server fails.
pub async fn serve_listener(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), DashboardError> {
    let addr = listener.local_addr().map_err(DashboardError::Serve)?;
    if !addr.ip().is_loopback() {
        tracing::warn!(
            %addr,
            "the dashboard is reachable from other hosts: every request needs the operator token (docs/SECURITY.md)"
        );
    }
    if state.token.is_none() && state.token_everywhere {
        tracing::warn!(%addr, "dashboard bound off loopback without an operator token: every request will be refused");
    } else if state.token.is_none() {
        tracing::info!(%addr, "dashboard listening; no operator token set: operator actions are disabled");
    } else {
        tracing::info!(%addr, token_everywhere = state.token_everywhere, "dashboard listening");
    }
    let stopper = state.clone();
    let router = app(state);
    let connections = Arc::new(conns::Connections::new(MAX_CONNECTIONS));
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let mut refused = guard::LogEvery::new(Duration::from_secs(10));
    let mut evicted = guard::LogEvery::new(Duration::from_secs(10));
    let mut accept_failed = guard::LogEvery::new(Duration::from_secs(10));
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    // Out of file descriptors (EMFILE) and the like: back
                    // off instead of spinning, and say so now and then.
                    if let Some(n) = accept_failed.tick() {
                        tracing::warn!(%addr, "dashboard cannot accept connections ({n} times): {e}");
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let before = connections.evicted();
        let Some((id, conn)) = connections.admit() else {
            if let Some(n) = refused.tick() {
                tracing::warn!(%addr, %peer, "dashboard at its {MAX_CONNECTIONS} connections, all busy: closed {n} new ones");
            }
            drop(stream);
            continue;
        };
        if connections.evicted() > before
            && let Some(n) = evicted.tick()
        {
            tracing::warn!(%addr, "dashboard at its {MAX_CONNECTIONS} connections: closed {n} idle ones to make room");
        }
        let service = hyper_util::service::TowerToHyperService::new(
            router
                .clone()
                .layer(axum::Extension(axum::extract::ConnectInfo(peer)))
                .layer(axum::Extension(conn.clone())),
        );
        let tracked = {
            let conn = conn.clone();
            hyper::service::service_fn(move |request| {
                conn.request_started();
                let response = hyper::service::Service::call(&service, request);
                let conn = conn.clone();
                async move {
                    let r = response.await;
                    conn.request_done();
                    r
                }
            })
        };
        let served = hyper::server::conn::http1::Builder::new()
            .timer(hyper_util::rt::TokioTimer::new())
            .header_read_timeout(HEADER_READ_TIMEOUT)
            .serve_connection(hyper_util::rt::TokioIo::new(stream), tracked);
        let served = graceful.watch(served);
        let table = connections.clone();
        tokio::spawn(async move {
            tokio::select! {
                r = served => if let Err(e) = r {
                    tracing::debug!(%peer, "dashboard connection ended: {e}");
                },
                () = conn.close.notified() => tracing::debug!(%peer, "dashboard connection closed to make room"),
            }
            table.closed(id);
        });
    }
    stopper.stop_live();
    tracing::info!("dashboard stopping");
    drop(listener);
    if tokio::time::timeout(SHUTDOWN_GRACE, graceful.shutdown()).await.is_err() {
        tracing::debug!("dashboard: connections still open after the grace period");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_reads_from_toml_and_hides_the_token() {
        let c: DashboardConfig = toml::from_str("bind = \"0.0.0.0:9000\"\ntoken = \"abc\"").unwrap();
        assert_eq!(c.bind.port(), 9000);
        assert!(!c.is_loopback());
        assert!(!format!("{c:?}").contains("abc"));
        let d: DashboardConfig = toml::from_str("").unwrap();
        assert_eq!(d, DashboardConfig::default());
        assert!(d.is_loopback());
        let err = toml::from_str::<DashboardConfig>("bnd = \"127.0.0.1:1\"")
            .unwrap_err()
            .to_string();
        assert!(err.contains("bnd"), "{err}");
        let empty = DashboardConfig::new(d.bind, Some("  ".to_owned()));
        assert!(empty.token.is_none() || std::env::var(TOKEN_ENV).is_ok());
    }
}
