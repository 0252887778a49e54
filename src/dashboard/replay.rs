//! `keepsight replay FILE`: a recorded session served on the same dashboard,
//! with play, pause and seek.
//!
//! It owns the replay driver (which feeds a [`Fleet`] from the recording at
//! the recorded pace, scaled by a speed factor), the `/api/replay/*`
//! endpoints and the `replay` subcommand's arguments. It reads recordings
//! only through [`crate::record`] and never writes them; it sends no
//! operator action (the dashboard refuses them in replay).
//!
//! Events are applied by kind (`record::Event`): `sample` is recorded as a
//! control step; `vehicle`, `link`, `uncommanded`, `owner`, `paused` and
//! `rejected` update the fleet table as they did the live station's (a
//! `forgotten` link removes the row); the raw `pixels`, `state` and
//! `command` messages and the rest are counted but not drawn (each step's
//! `sample` carries what the dashboard shows).

use anyhow::Context as _;
use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

use super::error::ApiError;
use super::{AppState, DashboardConfig, FleetSource};
use crate::control::event::{LinkChange, RejectedEvent};
use crate::record::{Entry, Event};
use crate::shell::Report;
use crate::shutdown::Shutdown;
use crate::telemetry::{Fleet, LinkState};

/// Samples kept per vehicle in a replay's fleet.
pub const REPLAY_HISTORY_LEN: usize = 4096;

/// The replay clock's tick.
pub const TICK: Duration = Duration::from_millis(50);

/// Fastest and slowest replay speed factors.
pub const SPEED_RANGE: (f64, f64) = (0.05, 64.0);

/// Arguments of `keepsight replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// A recording file, or a folder of recording files (read in name order).
    pub file: PathBuf,
    /// Where the dashboard listens.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: SocketAddr,
    /// Replay speed factor (1 = recorded pace).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Start paused at the beginning instead of playing.
    #[arg(long)]
    pub paused: bool,
}

/// The replay's position, as `GET /api/replay` reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayStatus {
    /// Whether the clock runs.
    pub playing: bool,
    /// Position, seconds from the recording's first entry.
    pub position_s: f64,
    /// Length of the recording, s.
    pub duration_s: f64,
    /// Speed factor.
    pub speed: f64,
    /// Entries in the recording.
    pub entries: usize,
    /// Entries applied so far.
    pub applied: usize,
}

#[derive(Debug)]
struct Cursor {
    next: usize,
    position_s: f64,
    playing: bool,
    speed: f64,
}

#[derive(Debug)]
struct Inner {
    entries: Vec<Entry>,
    start: f64,
    duration: f64,
    source: Arc<FleetSource>,
    cursor: Mutex<Cursor>,
}

/// A handle on the replay driver; cheap to clone.
#[derive(Debug, Clone)]
pub struct ReplayHandle(Arc<Inner>);

fn new_fleet() -> Arc<Fleet> {
    Fleet::new(REPLAY_HISTORY_LEN, REPLAY_HISTORY_LEN)
}

/// Apply one entry to `fleet`, as the live station did.
fn apply(fleet: &Fleet, e: &Entry) {
    let id = e.id.as_str();
    match &e.event {
        Event::Sample(s) => fleet.record(id, (**s).clone(), true),
        Event::Vehicle(v) => fleet.register(id, v.method.as_str()),
        Event::Link(l) => match l.link {
            LinkChange::Alive => fleet.set_link(id, LinkState::Alive),
            LinkChange::Stale => fleet.set_link(id, LinkState::Stale),
            LinkChange::Forgotten => fleet.remove(id),
        },
        Event::Uncommanded(u) => fleet.set_uncommanded(id, u.reason.clone()),
        Event::Owner(o) => fleet.set_owner(id, o.owner.clone()),
        Event::Paused(p) => fleet.set_paused(id, p.paused),
        Event::Rejected(r) => apply_rejected(fleet, id, r),
        Event::Pixels(_)
        | Event::State(_)
        | Event::Command(_)
        | Event::Params(_)
        | Event::Change(_)
        | Event::Restarted(_)
        | Event::Commanding(_)
        | Event::Other { .. } => {}
    }
}

/// A tally: per kind for a vehicle; the empty id is the station itself
/// (messages for unknown ids that created no vehicle).
fn apply_rejected(fleet: &Fleet, id: &str, r: &RejectedEvent) {
    if id.is_empty() {
        fleet.refuse_unknown(r.n, &r.reason);
    } else {
        for (kind, n) in &r.counts {
            fleet.reject_n(id, kind, &r.reason, *n);
        }
    }
}

impl ReplayHandle {
    /// A replay of `entries` (sorted by receive time here), positioned at the
    /// start; playing unless `paused`, at `speed` (clamped to
    /// [`SPEED_RANGE`]; a non-finite speed means 1).
    pub fn new(mut entries: Vec<Entry>, speed: f64, paused: bool) -> Self {
        entries.retain(|e| e.t_rx.is_finite());
        entries.sort_by(|a, b| a.t_rx.total_cmp(&b.t_rx).then(a.seq.cmp(&b.seq)));
        let start = entries.first().map_or(0.0, |e| e.t_rx);
        let duration = entries.last().map_or(0.0, |e| e.t_rx - start);
        Self(Arc::new(Inner {
            entries,
            start,
            duration,
            source: FleetSource::new(new_fleet()),
            cursor: Mutex::new(Cursor {
                next: 0,
                position_s: 0.0,
                playing: !paused,
                speed: clamp_speed(speed),
            }),
        }))
    }

    fn cursor(&self) -> MutexGuard<'_, Cursor> {
        self.0.cursor.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The fleet source the dashboard shows.
    pub fn source(&self) -> Arc<FleetSource> {
        Arc::clone(&self.0.source)
    }

    /// Where the replay stands.
    pub fn status(&self) -> ReplayStatus {
        let c = self.cursor();
        ReplayStatus {
            playing: c.playing,
            position_s: c.position_s,
            duration_s: self.0.duration,
            speed: c.speed,
            entries: self.0.entries.len(),
            applied: c.next,
        }
    }

    /// Run the clock; optionally change the speed.
    pub fn play(&self, speed: Option<f64>) {
        let mut c = self.cursor();
        if c.next >= self.0.entries.len() {
            drop(c);
            self.seek(0.0);
            c = self.cursor();
        }
        c.playing = true;
        if let Some(s) = speed {
            c.speed = clamp_speed(s);
        }
    }

    /// Stop the clock.
    pub fn pause(&self) {
        self.cursor().playing = false;
    }

    /// Jump to `t` seconds from the start (clamped to the recording): the
    /// fleet is rebuilt from the entries up to `t` and live clients reload.
    pub fn seek(&self, t: f64) {
        let t = if t.is_finite() {
            t.clamp(0.0, self.0.duration)
        } else {
            0.0
        };
        let mut c = self.cursor();
        let fleet = new_fleet();
        let end = self.0.entries.partition_point(|e| e.t_rx - self.0.start <= t);
        for e in &self.0.entries[..end] {
            apply(&fleet, e);
        }
        c.next = end;
        c.position_s = t;
        self.0.source.replace(fleet);
    }

    /// Advance the clock by `dt` of wall time and apply what falls due.
    pub fn advance(&self, dt: Duration) {
        let mut c = self.cursor();
        if !c.playing {
            return;
        }
        c.position_s = (c.position_s + dt.as_secs_f64() * c.speed).min(self.0.duration);
        let fleet = self.0.source.get();
        while let Some(e) = self.0.entries.get(c.next) {
            if e.t_rx - self.0.start > c.position_s {
                break;
            }
            apply(&fleet, e);
            c.next += 1;
        }
        if c.next >= self.0.entries.len() {
            c.playing = false;
        }
    }

    /// Drive the replay every [`TICK`] until `stop` resolves.
    pub async fn run(self, stop: impl std::future::Future<Output = ()>) {
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut last = Instant::now();
        tokio::pin!(stop);
        loop {
            tokio::select! {
                () = &mut stop => return,
                _ = tick.tick() => {
                    let now = Instant::now();
                    self.advance(now - last);
                    last = now;
                }
            }
        }
    }
}

fn clamp_speed(s: f64) -> f64 {
    if s.is_finite() {
        s.clamp(SPEED_RANGE.0, SPEED_RANGE.1)
    } else {
        1.0
    }
}

fn handle(state: &AppState) -> Result<&ReplayHandle, ApiError> {
    state
        .replay
        .as_ref()
        .ok_or_else(|| ApiError::new(StatusCode::NOT_FOUND, "not a replay: start `keepsight replay FILE`"))
}

/// `GET /api/replay`: the replay's status.
///
/// # Errors
/// 404 when the dashboard is live.
pub async fn status(State(state): State<AppState>) -> Result<Json<ReplayStatus>, ApiError> {
    Ok(Json(handle(&state)?.status()))
}

/// The optional body of `POST /api/replay/play`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlayBody {
    speed: Option<f64>,
}

/// The body of `POST /api/replay/seek`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SeekBody {
    /// Seconds from the start.
    t: f64,
}

/// `POST /api/replay/play` with an optional `{"speed": x}`.
///
/// # Errors
/// 404 when live, 400 for a bad body.
pub async fn play(State(state): State<AppState>, body: Bytes) -> Result<Json<ReplayStatus>, ApiError> {
    let h = handle(&state)?;
    let speed = if body.iter().all(u8::is_ascii_whitespace) {
        None
    } else {
        let b: PlayBody = serde_json::from_slice(&body)
            .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("bad JSON body: {e}")))?;
        match b.speed {
            Some(s) if !(s.is_finite() && s > 0.0) => {
                return Err(ApiError::new(
                    StatusCode::BAD_REQUEST,
                    "speed must be a positive number",
                ));
            }
            s => s,
        }
    };
    h.play(speed);
    Ok(Json(h.status()))
}

/// `POST /api/replay/pause`.
///
/// # Errors
/// 404 when live.
pub async fn pause(State(state): State<AppState>) -> Result<Json<ReplayStatus>, ApiError> {
    let h = handle(&state)?;
    h.pause();
    Ok(Json(h.status()))
}

/// `POST /api/replay/seek` with `{"t": seconds_from_start}`.
///
/// # Errors
/// 404 when live, 400 for a bad body or a non-finite `t`.
pub async fn seek(State(state): State<AppState>, body: Bytes) -> Result<Json<ReplayStatus>, ApiError> {
    let h = handle(&state)?;
    let b: SeekBody = serde_json::from_slice(&body)
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("bad JSON body: {e}")))?;
    if !b.t.is_finite() {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "t must be a finite number of seconds",
        ));
    }
    h.seek(b.t);
    Ok(Json(h.status()))
}

/// Dashboard state for a replay of `entries`.
pub fn replay_state(
    entries: Vec<Entry>,
    speed: f64,
    paused: bool,
    config: &DashboardConfig,
) -> (AppState, ReplayHandle) {
    let handle = ReplayHandle::new(entries, speed, paused);
    // Nobody receives operator actions in a replay; the handlers refuse them
    // before sending.
    let (operator, _) = mpsc::channel(1);
    let state = AppState::new(handle.source().get(), operator, config).with_replay(handle.clone());
    (state, handle)
}

/// Run `keepsight replay`: read the recording, serve it until `shutdown`
/// (SIGINT/SIGTERM).
///
/// # Errors
/// An unreadable recording, a bad address, or a server failure.
pub async fn run(args: ReplayArgs, shutdown: Shutdown) -> anyhow::Result<Report> {
    anyhow::ensure!(
        args.speed.is_finite() && args.speed > 0.0,
        "--speed must be a positive number, got {}",
        args.speed
    );
    let entries = crate::record::read_all(&args.file)
        .with_context(|| format!("reading the recording {}", args.file.display()))?;
    anyhow::ensure!(
        !entries.is_empty(),
        "the recording {} holds no entries",
        args.file.display()
    );
    let config = DashboardConfig::new(args.http, None);
    let (state, handle) = replay_state(entries, args.speed, args.paused, &config);
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let driver = tokio::spawn(handle.run(async move {
        let mut rx = stop_rx;
        let _ = rx.wait_for(|s| *s).await;
    }));
    tracing::info!(url = %format!("http://{}/", config.bind), "replay served");
    let mut shutdown = shutdown;
    let served = super::serve_state(&config, state, async move { shutdown.wait().await }).await;
    let _ = stop_tx.send(true);
    let _ = driver.await;
    served.map_err(anyhow::Error::from)?;
    Ok(Report::none())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::Sample;

    fn sample_entry(t: f64, mode: &str) -> Entry {
        let s = Sample {
            status: crate::wire::Status {
                t,
                mode: mode.parse().unwrap(),
                range_limit_m: 300.0,
                ..Default::default()
            },
            ..Sample::default()
        };
        Entry::new("uav1", 1000.0 + t, Event::Sample(Box::new(s)))
    }

    #[test]
    fn play_seek_and_pause() {
        let entries: Vec<Entry> = (0..100)
            .map(|i| sample_entry(f64::from(i) * 0.1, if i < 50 { "J1" } else { "Jg" }))
            .collect();
        let h = ReplayHandle::new(entries, 2.0, false);
        h.advance(Duration::from_secs(1));
        let st = h.status();
        assert!((st.position_s - 2.0).abs() < 1e-9, "{st:?}");
        assert_eq!(st.applied, 21);
        assert_eq!(h.source().get().summary("uav1").unwrap().frames, 21);
        h.seek(6.0);
        let f = h.source().get();
        let s = f.summary("uav1").unwrap();
        assert_eq!(s.frames, 61);
        assert_eq!(s.mode_switches, 1);
        h.pause();
        h.advance(Duration::from_secs(1));
        assert_eq!(h.status().applied, 61);
        h.play(None);
        h.advance(Duration::from_secs(100));
        let st = h.status();
        assert!(!st.playing);
        assert_eq!(st.applied, 100);
        h.seek(f64::NAN);
        assert_eq!(h.status().position_s, 0.0);
    }
}
