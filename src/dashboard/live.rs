//! The live push channel: one Server-Sent-Events stream (`GET /api/live`)
//! multiplexing every vehicle, batched every [`BATCH_PERIOD`] (10 Hz).
//!
//! It owns the stream's event names and shapes:
//! - `snapshot`: `{"generation": n, "vehicles": [VehicleSummary...]}`, sent
//!   first and again whenever the fleet shown is replaced (a replay seek), so
//!   the page reloads its buffers;
//! - `batch`: `{"events": [LiveEvent...], "dropped": n}`, where `dropped`
//!   counts events lost to a slow reader since the last batch.
//!
//! It must not block the fleet's writers (the broadcast drops for a slow
//! reader) and it ends every stream when the server stops. A stream whose
//! client takes no event for [`STALL_TIMEOUT`] is ended, and when all
//! `MAX_LIVE_CLIENTS` places are taken a new client ends the oldest stream
//! of a client without the operator token (`conns::LiveStreams`), so
//! streams left open by someone else never keep the operator's view out.

use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use futures::Stream;
use serde::Serialize;
use std::convert::Infallible;
use std::time::Duration;
use tokio::sync::broadcast::error::RecvError;
use tokio::sync::{mpsc, watch};
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

use super::AppState;
use super::conns::{Connection, LiveSlot};
use super::error::ApiError;
use crate::telemetry::{LiveEvent, VehicleSummary};

/// How often a batch is sent, at most.
pub const BATCH_PERIOD: Duration = Duration::from_millis(100);

/// Most events in one batch; more are counted as dropped.
pub const MAX_BATCH_EVENTS: usize = 4096;

/// A stream whose client has not taken an event for this long is ended (a
/// browser that reconnects gets a fresh snapshot).
pub const STALL_TIMEOUT: Duration = Duration::from_secs(10);

/// The `snapshot` event's data.
#[derive(Debug, Serialize)]
struct Snapshot {
    generation: u64,
    vehicles: Vec<VehicleSummary>,
}

/// The `batch` event's data.
#[derive(Debug, Serialize)]
struct Batch<'a> {
    events: &'a [LiveEvent],
    dropped: u64,
}

/// `GET /api/live`: the SSE stream. A client that shows the operator
/// token (the header, or the cookie) keeps its place against newcomers.
///
/// # Errors
/// 503 when [`MAX_LIVE_CLIENTS`](super::MAX_LIVE_CLIENTS) streams are open
/// and every one is an operator's.
pub async fn live(
    State(state): State<AppState>,
    headers: HeaderMap,
    connection: Option<axum::Extension<std::sync::Arc<Connection>>>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let operator = super::auth::check(&state, &headers, true).is_ok();
    let slot = state
        .live_slots
        .open(operator)
        .ok_or_else(|| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "too many live clients"))?;
    if let Some(axum::Extension(c)) = connection {
        c.set_streaming();
    }
    let (tx, rx) = mpsc::channel::<Event>(8);
    tokio::spawn(pump(state, tx, slot));
    Ok(Sse::new(ReceiverStream::new(rx).map(Ok)).keep_alive(KeepAlive::default()))
}

/// Send `event` unless the client left, stalls for [`STALL_TIMEOUT`], lost
/// its place or the server stops; `false` means stop.
async fn send(tx: &mpsc::Sender<Event>, event: Event, stopping: &mut watch::Receiver<bool>, slot: &LiveSlot) -> bool {
    tokio::select! {
        r = tokio::time::timeout(STALL_TIMEOUT, tx.send(event)) => matches!(r, Ok(Ok(()))),
        _ = stopping.wait_for(|s| *s) => false,
        () = slot.ended.notified() => false,
    }
}

fn event<T: Serialize>(name: &str, data: &T) -> Option<Event> {
    match Event::default().event(name).json_data(data) {
        Ok(e) => Some(e),
        Err(e) => {
            tracing::warn!(error = %e, "live event could not be encoded");
            None
        }
    }
}

async fn pump(state: AppState, tx: mpsc::Sender<Event>, slot: LiveSlot) {
    let mut generations = state.fleet.generations();
    let mut stopping = state.stopping.clone();
    if *stopping.borrow() {
        return;
    }
    loop {
        let generation = *generations.borrow_and_update();
        let fleet = state.fleet.get();
        let mut sub = fleet.subscribe();
        let snapshot = Snapshot {
            generation,
            vehicles: fleet.snapshot(),
        };
        drop(fleet);
        if let Some(e) = event("snapshot", &snapshot)
            && !send(&tx, e, &mut stopping, &slot).await
        {
            return;
        }
        let mut tick = tokio::time::interval(BATCH_PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut events: Vec<LiveEvent> = Vec::new();
        let mut dropped = 0u64;
        let mut closed = false;
        loop {
            let due = tokio::select! {
                _ = stopping.wait_for(|s| *s) => return,
                () = tx.closed() => return,
                () = slot.ended.notified() => return,
                r = generations.changed() => {
                    if r.is_err() {
                        return;
                    }
                    break;
                }
                r = sub.recv(), if !closed => {
                    match r {
                        Ok(e) if events.len() < MAX_BATCH_EVENTS => events.push(e),
                        Ok(_) => dropped += 1,
                        Err(RecvError::Lagged(n)) => dropped += n,
                        // The fleet is gone (a replay replaced it): wait for
                        // the generation change.
                        Err(RecvError::Closed) => closed = true,
                    }
                    false
                }
                _ = tick.tick() => !events.is_empty() || dropped > 0,
            };
            if due {
                let batch = Batch {
                    events: &events,
                    dropped,
                };
                if let Some(e) = event("batch", &batch)
                    && !send(&tx, e, &mut stopping, &slot).await
                {
                    return;
                }
                events.clear();
                dropped = 0;
            }
        }
    }
}
