//! The JSON API's request handlers: the fleet table, one vehicle's history
//! and the operator's changes.
//!
//! It owns the shapes of the `/api` responses and the edge checks of the
//! operator bodies (well-formed JSON, known fields, finite numbers within
//! their physical bounds); every body becomes one [`wire::Change`], the
//! value that travels to the vehicle's loop and into the recording. A
//! refusal here is counted with the station's (`config_refused`). It must
//! not judge whether a change is acceptable for a vehicle: the station
//! answers that on the request's oneshot, naming the field. No response
//! ever carries the operator token.

use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, RawQuery, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::json;
use tokio::sync::oneshot;

use super::auth::{self, Peer};
pub use super::error::ApiError;
use super::{AppState, MAX_HISTORY_S, OPERATOR_TIMEOUT};
use crate::limits;
use crate::telemetry::{OperatorRequest, Sample, VehicleSummary};
use crate::wire;

/// Longest vehicle id accepted in a path, characters.
pub const MAX_ID_LEN: usize = 64;

/// History length when `seconds` is not given, s.
pub const DEFAULT_HISTORY_S: f64 = 60.0;

/// The body of `GET /api/fleet`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetResponse {
    /// `live` or `replay`.
    pub mode: String,
    /// Whether operator actions are possible (a token is configured and this
    /// is not a replay). The token itself is never shown.
    pub operator_enabled: bool,
    /// Every vehicle, ordered by id.
    pub vehicles: Vec<VehicleSummary>,
    /// The station's own counters and the recording's state.
    #[serde(default)]
    pub station: crate::telemetry::StationSummary,
}

/// The body of `GET /api/uav/{id}/history`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryResponse {
    /// The vehicle.
    pub id: String,
    /// The window asked for, s.
    pub seconds: f64,
    /// Samples, oldest first (vehicle clock).
    pub samples: Vec<Sample>,
}

/// A printable, bounded form of an untrusted id for messages.
fn shown(id: &str) -> String {
    id.chars()
        .take(MAX_ID_LEN)
        .map(|c| if c.is_control() { '?' } else { c })
        .collect()
}

/// A vehicle id from a path: one key-expression chunk of bounded length.
fn check_id(id: &str) -> Result<(), ApiError> {
    let ok = !id.is_empty()
        && id.len() <= MAX_ID_LEN
        && !id
            .chars()
            .any(|c| matches!(c, '/' | '*' | '$' | '?' | '#') || c.is_control() || c.is_whitespace());
    if ok {
        Ok(())
    } else {
        Err(ApiError::bad_request(format!(
            "vehicle id `{}` is not a single key chunk of at most {MAX_ID_LEN} characters",
            shown(id)
        )))
    }
}

fn unknown(id: &str) -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, format!("no vehicle `{}`", shown(id)))
}

/// `GET /api/fleet`: every vehicle's summary.
pub async fn fleet(State(state): State<AppState>) -> Json<FleetResponse> {
    Json(FleetResponse {
        mode: if state.replay.is_some() { "replay" } else { "live" }.to_owned(),
        operator_enabled: state.token.is_some() && state.replay.is_none(),
        vehicles: state.fleet.get().snapshot(),
        station: state.fleet.get().station(),
    })
}

/// Parse `seconds=N` from a query string: a finite number in
/// `(0, MAX_HISTORY_S]`; absent means [`DEFAULT_HISTORY_S`].
fn seconds(query: Option<&str>) -> Result<f64, ApiError> {
    let mut value = None;
    for pair in query.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        if k == "seconds" {
            value = Some(v);
        }
    }
    let Some(v) = value else {
        return Ok(DEFAULT_HISTORY_S);
    };
    match v.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 && s <= MAX_HISTORY_S => Ok(s),
        _ => Err(ApiError::bad_request(format!(
            "seconds must be a number in (0, {MAX_HISTORY_S}], got `{}`",
            shown(v)
        ))),
    }
}

/// `GET /api/uav/{id}/history?seconds=N`: the last `N` seconds of samples.
///
/// # Errors
/// 400 for a bad id or `N`, 404 for an unknown vehicle.
pub async fn history(
    State(state): State<AppState>,
    Path(id): Path<String>,
    RawQuery(query): RawQuery,
) -> Result<Json<HistoryResponse>, ApiError> {
    check_id(&id)?;
    let seconds = seconds(query.as_deref())?;
    let samples = state.fleet.get().history(&id, seconds).ok_or_else(|| unknown(&id))?;
    Ok(Json(HistoryResponse { id, seconds, samples }))
}

/// The body of `POST /api/uav/{id}/ranges`, metres.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangesBody {
    /// New `R_d`.
    pub desired_radius_m: Option<f64>,
    /// New `R_M`.
    pub range_limit_m: Option<f64>,
}

impl RangesBody {
    fn check(&self) -> Result<(), ApiError> {
        if self.desired_radius_m.is_none() && self.range_limit_m.is_none() {
            return Err(ApiError::bad_request(
                "give desired_radius_m and/or range_limit_m, in metres",
            ));
        }
        // The parameters' own physical bounds (`limits::params`), as the
        // station's validation applies them; the station also checks R_d
        // against R_M and Eqs. 17-18, and answers with the field it refuses.
        for (name, v, limit) in [
            (
                "desired_radius_m",
                self.desired_radius_m,
                &limits::params::DESIRED_RADIUS_M,
            ),
            ("range_limit_m", self.range_limit_m, &limits::params::RANGE_LIMIT_M),
        ] {
            if let Some(v) = v
                && !limit.admits(v)
            {
                return Err(ApiError::bad_request(format!("{name} {}, got {v}", limit.reason)));
            }
        }
        Ok(())
    }
}

fn parse_body<T: for<'de> Deserialize<'de>>(body: &Bytes) -> Result<T, ApiError> {
    serde_json::from_slice(body).map_err(|e| ApiError::bad_request(format!("bad JSON body: {e}")))
}

/// The operator token (for `POST /api/uav/{id}/<action>`) and a well-formed id.
fn operator_gate(state: &AppState, headers: &HeaderMap, peer: Peer, id: &str, action: &str) -> Result<(), ApiError> {
    auth::operator(state, headers, &format!("/api/uav/{}/{action}", shown(id)), peer.0)?;
    check_id(id)
}

/// A refused change, counted with the station's refusals
/// (`summary.config_refused`) before it is answered.
fn refused(state: &AppState, e: ApiError) -> ApiError {
    state.fleet.get().station_update(|s| s.config_refused += 1);
    e
}

/// The change a body asked for, to the station; a body refused here (or
/// one that changes nothing) is counted and answered naming the problem.
async fn submit(state: &AppState, id: &str, parsed: Result<wire::Change, ApiError>) -> Result<Response, ApiError> {
    let change = parsed
        .and_then(|c| {
            if c.is_empty() {
                Err(ApiError::bad_request("give `paused` and/or parameter tables to change"))
            } else {
                Ok(c)
            }
        })
        .map_err(|e| refused(state, e))?;
    act(state, id, change).await
}

async fn act(state: &AppState, id: &str, change: wire::Change) -> Result<Response, ApiError> {
    if state.replay.is_some() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "this is a replay: operator actions are disabled",
        ));
    }
    if state.fleet.get().summary(id).is_none() {
        return Err(unknown(id));
    }
    let (reply, answer) = oneshot::channel();
    let request = OperatorRequest {
        id: id.to_owned(),
        change: change.clone(),
        reply,
    };
    state
        .operator
        .send_timeout(request, OPERATOR_TIMEOUT)
        .await
        .map_err(|_| {
            ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "the station is not taking operator actions",
            )
        })?;
    match tokio::time::timeout(OPERATOR_TIMEOUT, answer).await {
        Err(_) => Err(ApiError::new(
            StatusCode::GATEWAY_TIMEOUT,
            "the station did not answer in time",
        )),
        Ok(Err(_)) => Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "the station dropped the request",
        )),
        Ok(Ok(Err(message))) => {
            tracing::info!(id, ?change, %message, "operator's change refused by the station");
            Err(ApiError::bad_request(message))
        }
        Ok(Ok(Ok(params))) => {
            tracing::info!(id, ?change, "operator's change applied");
            Ok(Json(json!({ "id": id, "params": params })).into_response())
        }
    }
}

/// `POST /api/uav/{id}/ranges` with [`RangesBody`]: change `R_d`/`R_M`.
/// Needs the operator token.
///
/// # Errors
/// 401 without the right token, 400 for a bad body or a refusal by the
/// station (its message names the field), 404 for an unknown vehicle, 503/504
/// when the station does not answer.
pub async fn set_ranges(
    State(state): State<AppState>,
    Path(id): Path<String>,
    peer: Peer,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    operator_gate(&state, &headers, peer, &id, "ranges")?;
    let parsed = parse_body::<RangesBody>(&body).and_then(|r| {
        r.check()
            .map(|()| wire::Change::ranges(r.desired_radius_m, r.range_limit_m))
    });
    submit(&state, &id, parsed).await
}

/// `POST /api/uav/{id}/config` with a [`wire::Change`] body (the `config`
/// queryable's payload, `docs/schemas/change.schema.json`): any parameters
/// and/or `paused`. Needs the operator token.
///
/// # Errors
/// As [`set_ranges`]; a bad body is refused naming the field's path
/// (`perception.radius: unknown field ...`).
pub async fn configure(
    State(state): State<AppState>,
    Path(id): Path<String>,
    peer: Peer,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    operator_gate(&state, &headers, peer, &id, "config")?;
    let parsed = wire::decode_change(&body).map_err(|e| ApiError::bad_request(format!("bad change: {e}")));
    submit(&state, &id, parsed).await
}

/// `POST /api/uav/{id}/pause`: the vehicle is commanded to loiter. Needs the
/// operator token.
///
/// # Errors
/// As [`set_ranges`].
pub async fn pause(
    State(state): State<AppState>,
    Path(id): Path<String>,
    peer: Peer,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    operator_gate(&state, &headers, peer, &id, "pause")?;
    act(&state, &id, wire::Change::pause(true)).await
}

/// `POST /api/uav/{id}/resume`: control resumes. Needs the operator token.
///
/// # Errors
/// As [`set_ranges`].
pub async fn resume(
    State(state): State<AppState>,
    Path(id): Path<String>,
    peer: Peer,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    operator_gate(&state, &headers, peer, &id, "resume")?;
    act(&state, &id, wire::Change::pause(false)).await
}

/// `GET /api/schema/{name}`: the JSON Schema of a wire message (`pixels`,
/// `state`, `cmd`, `status`, `fleet`, `config`, `change`, `sample`), as committed in
/// `docs/schemas/`.
///
/// # Errors
/// 404 naming the known schemas for any other name.
pub async fn schema(Path(name): Path<String>) -> Result<Json<serde_json::Value>, ApiError> {
    crate::schemas::named(&name).map(|s| Json(s.to_value())).ok_or_else(|| {
        let known: Vec<&str> = crate::schemas::all().iter().map(|(n, _)| *n).collect();
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no schema `{}`; known: {}", shown(&name), known.join(", ")),
        )
    })
}

/// Any other `/api` path: a JSON 404.
pub async fn api_not_found() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "no such API endpoint")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_are_checked() {
        assert_eq!(seconds(None).unwrap(), DEFAULT_HISTORY_S);
        assert_eq!(seconds(Some("seconds=12.5")).unwrap(), 12.5);
        for bad in [
            "seconds=",
            "seconds=-1",
            "seconds=NaN",
            "seconds=inf",
            "seconds=1e9",
            "seconds=abc",
        ] {
            assert_eq!(seconds(Some(bad)).unwrap_err().status, StatusCode::BAD_REQUEST, "{bad}");
        }
    }

    #[test]
    fn ids_are_single_chunks() {
        assert!(check_id("uav1").is_ok());
        for bad in ["", "a*b", "a$", "a b", &"x".repeat(65)] {
            assert!(check_id(bad).is_err(), "{bad}");
        }
    }
}
