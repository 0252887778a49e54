//! The station's operational endpoints: `GET /metrics` (the Prometheus text
//! format, version 0.0.4), `GET /healthz` (the process answers) and
//! `GET /readyz` (the station's Zenoh session is up and its recording
//! writable).
//!
//! Every value is read from the fleet store at scrape time
//! ([`Fleet::ops`], [`Fleet::station_health`]): the per-vehicle counters are
//! the very ones the `fleet` queryable and `/api/fleet` show, not a second
//! count. The encoding is `prometheus-client`'s (the Prometheus project's
//! Rust client): its [`Collector`] reads the fleet on each scrape, and it
//! keeps no global registry, so every server (and every test) has its own.
//!
//! Labels are bounded: `vehicle` by the station's vehicle cap
//! (`max_tracked`), `kind` by [`MAX_REJECTION_KINDS`] per vehicle, `state`
//! by [`VehicleState::ALL`].
//!
//! [`MAX_REJECTION_KINDS`]: crate::telemetry::MAX_REJECTION_KINDS

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric, prometheus_text};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::Registry;
use serde_json::json;
use std::sync::Arc;

use super::AppState;
use crate::telemetry::{Fleet, StationHealth, StationSummary, VehicleOps, VehicleState, VehicleSummary};

/// The `Content-Type` of `/metrics`.
pub const CONTENT_TYPE: &str = prometheus_text::CONTENT_TYPE;

/// Reads the fleet (and the station's probe) on every scrape.
#[derive(Debug)]
struct FleetCollector {
    fleet: Arc<Fleet>,
    replay: bool,
}

type Rows = [(VehicleSummary, VehicleOps)];

fn counter<N: prometheus_client::encoding::EncodeCounterValue + Copy>(
    encoder: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    rows: &Rows,
    value: impl Fn(&VehicleSummary, &VehicleOps) -> N,
) -> Result<(), std::fmt::Error> {
    let mut m = encoder.encode_descriptor(name, help, None, MetricType::Counter)?;
    for (s, o) in rows {
        ConstCounter::new(value(s, o)).encode(m.encode_family(&[("vehicle", s.id.as_str())])?)?;
    }
    Ok(())
}

fn gauge(encoder: &mut DescriptorEncoder, name: &str, help: &str, value: f64) -> Result<(), std::fmt::Error> {
    ConstGauge::new(value).encode(encoder.encode_descriptor(name, help, None, MetricType::Gauge)?)
}

fn station(encoder: &mut DescriptorEncoder, h: &StationHealth) -> Result<(), std::fmt::Error> {
    gauge(
        encoder,
        "keepsight_station_session_up",
        "1 while the station's Zenoh session is open",
        f64::from(u8::from(h.session_up)),
    )?;
    gauge(
        encoder,
        "keepsight_station_ready",
        "1 while /readyz answers 200 (session up, recording writable)",
        f64::from(u8::from(h.ready())),
    )?;
    gauge(
        encoder,
        "keepsight_station_saturation",
        "Fill of the fullest vehicle inbound queue, 0 to 1",
        h.queue_fill,
    )?;
    gauge(
        encoder,
        "keepsight_station_max_tracked",
        "The most vehicles with a row (max_tracked), the bound of the vehicle label",
        h.max_vehicles as f64,
    )?;
    ConstCounter::new(h.queue_dropped).encode(encoder.encode_descriptor(
        "keepsight_station_queue_dropped",
        "Messages dropped because a vehicle inbound queue was full",
        None,
        MetricType::Counter,
    )?)?;
    ConstCounter::new(h.vehicles_refused).encode(encoder.encode_descriptor(
        "keepsight_station_vehicles_refused",
        "Messages refused from vehicles beyond the vehicle cap",
        None,
        MetricType::Counter,
    )?)?;
    if let Some(r) = &h.recording {
        gauge(
            encoder,
            "keepsight_recording_bytes",
            "Bytes of recording files in the recording folder",
            r.bytes as f64,
        )?;
        gauge(
            encoder,
            "keepsight_recording_writable",
            "1 while the recording file can be written",
            f64::from(u8::from(r.writable)),
        )?;
    }
    Ok(())
}

/// The station's load and ownership figures (its summary).
fn load(encoder: &mut DescriptorEncoder, s: &StationSummary) -> Result<(), std::fmt::Error> {
    for (name, help, value) in [
        (
            "keepsight_station_commanding",
            "Vehicles this station commands by the ownership rule",
            s.commanding as f64,
        ),
        (
            "keepsight_station_max_vehicles",
            "The most vehicles it may command (max_vehicles)",
            s.max_vehicles as f64,
        ),
        (
            "keepsight_station_slots",
            "Its command slots now (max_vehicles, fewer while it sheds load)",
            s.slots as f64,
        ),
        (
            "keepsight_station_full",
            "1 while it claims no more vehicles",
            f64::from(u8::from(s.full)),
        ),
        (
            "keepsight_station_saturated",
            "1 while more than 5 % of its frames are dropped as superseded or late",
            f64::from(u8::from(s.saturated)),
        ),
        (
            "keepsight_stations_alive",
            "Stations seen alive, this one included",
            s.stations.len() as f64,
        ),
    ] {
        gauge(encoder, name, help, value)?;
    }
    for (name, help, value) in [
        ("keepsight_station_frames", "Camera frames received", s.frames_received),
        (
            "keepsight_station_frames_superseded",
            "Frames dropped because a newer one arrived before their turn",
            s.frames_superseded,
        ),
        (
            "keepsight_station_frames_late",
            "Frames dropped because they waited longer than max_frame_age_ms",
            s.frames_late,
        ),
        ("keepsight_station_shed", "Vehicles given up to shed load", s.shed),
    ] {
        ConstCounter::new(value).encode(encoder.encode_descriptor(name, help, None, MetricType::Counter)?)?;
    }
    Ok(())
}

impl Collector for FleetCollector {
    fn encode(&self, mut encoder: DescriptorEncoder) -> Result<(), std::fmt::Error> {
        let rows = self.fleet.ops();
        let e = &mut encoder;
        gauge(
            e,
            "keepsight_replay",
            "1 when this dashboard plays a recording back",
            f64::from(u8::from(self.replay)),
        )?;
        {
            let mut m = e.encode_descriptor(
                "keepsight_vehicles",
                "Vehicles by state (the dashboard's label)",
                None,
                MetricType::Gauge,
            )?;
            for state in VehicleState::ALL {
                let n = rows.iter().filter(|(s, _)| s.state() == state).count();
                ConstGauge::new(n as i64).encode(m.encode_family(&[("state", state.as_str())])?)?;
            }
        }
        counter(e, "keepsight_frames", "Frames accepted, per vehicle", &rows, |s, _| {
            s.frames
        })?;
        counter(
            e,
            "keepsight_commands",
            "Commands published, per vehicle",
            &rows,
            |s, _| s.commands,
        )?;
        counter(
            e,
            "keepsight_mode_switches",
            "Changes of the control mode between consecutive steps",
            &rows,
            |s, _| s.mode_switches,
        )?;
        counter(
            e,
            "keepsight_outside_range_seconds",
            "Vehicle-clock seconds with the range R beyond R_M",
            &rows,
            |_, o| o.seconds_outside,
        )?;
        counter(
            e,
            "keepsight_fallbacks",
            "Control steps that used the fallback command or ran out of time",
            &rows,
            |_, o| o.fallbacks,
        )?;
        counter(
            e,
            "keepsight_failsafes",
            "Entries into the vehicle's onboard failsafe loiter, as it reports them",
            &rows,
            |_, o| o.failsafes,
        )?;
        counter(
            e,
            "keepsight_autopilot_refusals",
            "Requests the vehicle's autopilot refused, as the vehicle reports them",
            &rows,
            |s, _| s.autopilot_refused,
        )?;
        {
            let mut m = e.encode_descriptor(
                "keepsight_rejections",
                "Messages rejected, per vehicle and kind",
                None,
                MetricType::Counter,
            )?;
            for (s, o) in rows.iter() {
                for (kind, n) in &o.rejections {
                    ConstCounter::new(*n)
                        .encode(m.encode_family(&[("vehicle", s.id.as_str()), ("kind", kind.as_str())])?)?;
                }
            }
        }
        for (name, help, pick) in [
            (
                "keepsight_solve_time_seconds",
                "Controller solve time per control step",
                (|o: &VehicleOps| &o.solve_time) as fn(&VehicleOps) -> &_,
            ),
            (
                "keepsight_frame_latency_seconds",
                "From a frame reaching its control task to its command and status published",
                |o: &VehicleOps| &o.frame_latency,
            ),
            (
                "keepsight_frame_wait_seconds",
                "From a frame reaching the station to its control task taking it (late frames included)",
                |o: &VehicleOps| &o.frame_wait,
            ),
        ] {
            let mut m = e.encode_descriptor(name, help, None, MetricType::Histogram)?;
            for (s, o) in rows.iter() {
                pick(o).encode(m.encode_family(&[("vehicle", s.id.as_str())])?)?;
            }
        }
        if let Some(h) = self.fleet.station_health() {
            station(e, &h)?;
            load(e, &self.fleet.station())?;
        }
        Ok(())
    }
}

/// The `/metrics` text for `fleet`.
///
/// # Errors
/// A formatting error (not expected: the writer is a `String`).
pub fn render(fleet: Arc<Fleet>, replay: bool) -> Result<String, std::fmt::Error> {
    let mut registry = Registry::default();
    registry.register_collector(Box::new(FleetCollector { fleet, replay }));
    let mut text = String::new();
    prometheus_text::encode(&mut text, &registry)?;
    Ok(text)
}

/// `GET /metrics`: the Prometheus text format.
pub async fn metrics(State(state): State<AppState>) -> Response {
    match render(state.fleet.get(), state.replay.is_some()) {
        Ok(text) => ([(header::CONTENT_TYPE, CONTENT_TYPE)], text).into_response(),
        Err(e) => {
            tracing::error!("metrics could not be encoded: {e}");
            (StatusCode::INTERNAL_SERVER_ERROR, "metrics could not be encoded\n").into_response()
        }
    }
}

/// `GET /healthz`: 200 while the server answers.
pub async fn healthz() -> Response {
    axum::Json(json!({ "alive": true })).into_response()
}

/// `GET /readyz`: 200 when the station's Zenoh session is up and its
/// recording (if any) writable, else 503; the body says which. A replay is
/// ready once it serves; a dashboard without a station is not ready.
pub async fn readyz(State(state): State<AppState>) -> Response {
    if state.replay.is_some() {
        return axum::Json(json!({ "ready": true, "mode": "replay" })).into_response();
    }
    match state.fleet.get().station_health() {
        None => (
            StatusCode::SERVICE_UNAVAILABLE,
            axum::Json(json!({ "ready": false, "error": "no station attached to this dashboard" })),
        )
            .into_response(),
        Some(h) => {
            let ready = h.ready();
            let mut problems = Vec::new();
            if !h.session_up {
                problems.push("the Zenoh session is closed".to_owned());
            }
            if let Some(r) = h.recording.as_ref().filter(|r| !r.writable) {
                problems.push(
                    r.error
                        .clone()
                        .unwrap_or_else(|| "the recording is not writable".to_owned()),
                );
            }
            let body = json!({
                "ready": ready,
                "session_up": h.session_up,
                "recording": h.recording,
                "error": (!problems.is_empty()).then(|| problems.join("; ")),
            });
            let status = if ready {
                StatusCode::OK
            } else {
                StatusCode::SERVICE_UNAVAILABLE
            };
            (status, axum::Json(body)).into_response()
        }
    }
}
