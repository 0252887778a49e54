//! The operator's changes: a dashboard's action becomes the same request
//! the `config` queryable makes, goes to the vehicle's task, and, once it
//! is in force here, to every other station's `config` queryable, so that
//! the owner (and every standby) applies it whichever dashboard it came
//! from.

use super::context::ConfigRequest;
use super::dispatch::Router;
use crate::telemetry::{OperatorAction, OperatorRequest};
use crate::wire;
use crate::wire::keys::Keys;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{mpsc, oneshot, watch};
use zenoh::bytes::Encoding;

/// The most characters of another station's refusal that the log shows.
const MAX_REPLY_LOGGED: usize = 512;

/// Serve the operator channel until `stop`: each action becomes a
/// [`ConfigRequest`] of its vehicle's task and, when accepted, is
/// forwarded to the other stations.
pub(super) fn spawn(
    router: Arc<Router>,
    session: zenoh::Session,
    keys: Keys,
    mut op_rx: mpsc::Receiver<OperatorRequest>,
    mut stop: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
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
            let (session, keys, fleet) = (session.clone(), keys.clone(), router.ctx.fleet.clone());
            tokio::spawn(async move {
                let result = match tokio::time::timeout(Duration::from_secs(2), local).await {
                    Ok(Ok(x)) => x,
                    _ => Err("the vehicle task did not answer".to_owned()),
                };
                match &result {
                    Ok(_) => forward(&session, &keys, &r.id, patch, paused).await,
                    Err(e) => {
                        fleet.station_update(|s| s.config_refused += 1);
                        tracing::warn!(id = %wire::printable(&r.id), "the operator's change is refused: {}", wire::printable(e));
                    }
                }
                let _ = r.reply.send(result);
            });
        }
    })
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
                // The reply comes from whoever answers the queryable: only
                // escaped (no newline forges a log line) and bounded text
                // reaches the log.
                let why = e.payload().try_to_string().map(|s| s.into_owned()).unwrap_or_default();
                let why: String = why.chars().take(MAX_REPLY_LOGGED).collect();
                tracing::warn!(%id, "another station refused the operator's change: {}", wire::printable(&why));
            }
        }
    }
    tracing::info!(%id, applied = ok, refused = failed, "operator's change forwarded to the other stations");
}
