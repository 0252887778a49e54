//! The station's queryables: `config` (a vehicle's parameters, changed by
//! a [`wire::Change`]), `fleet` (the fleet store) and `schema` (the wire's JSON
//! Schemas), each served by one task until shutdown.

use super::context::ConfigRequest;
use super::dispatch::Router;
use super::error::{StationError, declare_err};
use crate::telemetry::Fleet;
use crate::wire;
use crate::wire::keys::{Keys, Topic};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{oneshot, watch};
use zenoh::bytes::Encoding;

/// Declare the `config` queryable and serve it: each query becomes a
/// [`ConfigRequest`] of its vehicle's task.
pub(super) async fn spawn_config(
    session: &zenoh::Session,
    keys: &Keys,
    router: Arc<Router>,
    mut stop: watch::Receiver<bool>,
) -> Result<tokio::task::JoinHandle<()>, StationError> {
    let config_q = session
        .declare_queryable(keys.all(Topic::Config))
        .await
        .map_err(|e| declare_err(&keys.all(Topic::Config), e))?;
    let keys = keys.clone();
    Ok(tokio::spawn(async move {
        loop {
            let q = tokio::select! {
                q = config_q.recv_async() => match q { Ok(q) => q, Err(_) => break },
                _ = stop.changed() => break,
            };
            let (keys, router) = (keys.clone(), router.clone());
            tokio::spawn(async move { answer_config_query(q, &keys, &router).await });
        }
    }))
}

/// Declare the `fleet` queryable and serve it from the fleet store.
pub(super) async fn spawn_fleet(
    session: &zenoh::Session,
    keys: &Keys,
    fleet: Arc<Fleet>,
    name: String,
    mut stop: watch::Receiver<bool>,
) -> Result<tokio::task::JoinHandle<()>, StationError> {
    let fleet_q = session
        .declare_queryable(keys.fleet())
        .await
        .map_err(|e| declare_err(&keys.fleet(), e))?;
    Ok(tokio::spawn(async move {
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
    }))
}

/// Declare the `schema` queryable and serve the JSON Schema of each wire
/// message, as committed in docs/schemas/.
pub(super) async fn spawn_schemas(
    session: &zenoh::Session,
    keys: &Keys,
    mut stop: watch::Receiver<bool>,
) -> Result<tokio::task::JoinHandle<()>, StationError> {
    let schema_q = session
        .declare_queryable(keys.all_schemas())
        .await
        .map_err(|e| declare_err(&keys.all_schemas(), e))?;
    Ok(tokio::spawn(async move {
        loop {
            let q = tokio::select! {
                q = schema_q.recv_async() => match q { Ok(q) => q, Err(_) => break },
                _ = stop.changed() => break,
            };
            answer_schema_query(&q).await;
        }
    }))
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
        let bytes = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
        let change = wire::decode_change(&bytes).map_err(|e| e.to_string())?;
        let (reply, rx) = oneshot::channel();
        router.request(id, ConfigRequest { change, reply });
        match tokio::time::timeout(Duration::from_secs(2), rx).await {
            Ok(Ok(r)) => r,
            _ => Err("the vehicle task did not answer".to_owned()),
        }
    }
    .await;
    let sent = match result {
        Ok(v) => q.reply(key, v.to_string()).encoding(Encoding::APPLICATION_JSON).await,
        Err(e) => {
            // Counted, not logged: anyone who reaches the queryable may ask.
            router.ctx.fleet.station_update(|s| s.config_refused += 1);
            let body = serde_json::json!({"schema": wire::SCHEMA, "error": e});
            q.reply_err(body.to_string()).encoding(Encoding::APPLICATION_JSON).await
        }
    };
    if let Err(e) = sent {
        tracing::debug!("config reply failed: {e}");
    }
}
