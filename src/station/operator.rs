//! The operator's changes: a dashboard's [`wire::Change`] becomes the same
//! request the `config` queryable makes, goes to the vehicle's task, and,
//! once it is in force here, to every other station's `config` queryable
//! as that same change, so that the owner (and every standby) applies it
//! whichever dashboard it came from.

use super::context::ConfigRequest;
use super::dispatch::Router;
use crate::telemetry::OperatorRequest;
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
            let (reply, local) = oneshot::channel();
            let req = ConfigRequest {
                change: r.change.clone(),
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
                    Ok(_) => forward(&session, &keys, &r.id, &r.change).await,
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

/// Send an operator's change of vehicle `id` to every other station's
/// `config` queryable (the owner among them); their answers are logged.
async fn forward(session: &zenoh::Session, keys: &Keys, id: &str, change: &wire::Change) {
    let key = keys.config(id);
    let replies = match session
        .get(&key)
        .payload(wire::encode(change))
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
