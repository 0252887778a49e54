//! The simulated vehicle (`keepsight vehicle`): runs the truth simulator
//! ([`crate::sim::World`]) in real time or `speed` times faster, publishes
//! `pixels` at the camera rate and `state` at 50 Hz (simulated time), applies
//! the commands it receives, and flies its onboard failsafe when they stop.
//!
//! **Failsafe.** A valid command stays valid for its `valid_ms` (vehicle
//! clock) from its arrival. With none valid, the vehicle holds a
//! constant-rate loiter (yaw rate `-V_t / R_d`: the clockwise circle of
//! radius `R_d`, gimbal held) and reports `"failsafe": true` in its state
//! until a valid command arrives. At start it waits `startup_grace_s` for a
//! first command, flying straight.
//!
//! The gate, the failsafe timer and the latency accounting (from a frame's
//! publication to the arrival of the command that echoes its `seq`, on the
//! wall clock) are the shared vehicle core's (`vehicle::side`); the range
//! and pixel figures are `sim::metrics::FrameTally`'s. This module owns
//! the simulated vehicle's I/O loop around them; it does not touch the
//! station or the simulator's inside.

use crate::controller::Command;
use crate::session::SessionParams;
use crate::sim::metrics::FrameTally;
use crate::sim::{Scenario, World};
use crate::vehicle::gate::{GateConfig, RateLimits};
use crate::vehicle::{CoreConfig, Decision, Echo, Outcome, VehicleCore};
use crate::wire;
use crate::wire::keys::Keys;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use zenoh::Session;
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};

/// A problem running a vehicle.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    /// The settings are invalid; the message names the field.
    #[error("invalid vehicle setting: {0}")]
    Config(String),
    /// The scenario cannot be loaded.
    #[error(transparent)]
    Scenario(#[from] crate::sim::ScenarioError),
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

/// A simulated vehicle's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleConfig {
    /// The vehicle id: one key chunk.
    pub id: String,
    /// Scenario name (`config/scenarios/NAME.toml`) or path.
    pub scenario: String,
    /// Simulated seconds per wall-clock second (1 = real time).
    pub speed: f64,
    /// Seed of the truth simulator.
    pub seed: u64,
    /// Key prefix.
    pub prefix: String,
    /// The Zenoh session (a peer connecting to the station by default).
    pub zenoh: SessionParams,
    /// Simulated seconds to fly; `None`: the scenario's duration.
    pub duration_s: Option<f64>,
    /// State publication rate, Hz of simulated time.
    pub state_rate_hz: f64,
    /// Simulated seconds to wait for a first command before the failsafe.
    pub startup_grace_s: f64,
    /// Wall seconds to wait for a station's liveliness token before the
    /// simulated clock starts (0: do not wait).
    pub wait_for_station_s: f64,
    /// Latencies of frames captured before this simulated time are not
    /// recorded (a benchmark's warm-up), seconds.
    pub latency_after_s: f64,
    /// Wall seconds to wait, after the station is seen, before the simulated
    /// clock starts: de-phases the cameras of a simulated fleet.
    pub start_delay_s: f64,
    /// The longest validity a command may claim, milliseconds of simulated
    /// time (`vehicle::gate`).
    pub max_valid_ms: u32,
    /// A command must answer a frame published at most this many wall
    /// seconds ago (`vehicle::gate`).
    pub cmd_window_s: f64,
}

impl VehicleConfig {
    /// Defaults for vehicle `id` on `scenario`, connecting to `endpoint`.
    pub fn new(id: &str, scenario: &str, endpoint: &str) -> Self {
        Self {
            id: id.to_owned(),
            scenario: scenario.to_owned(),
            speed: 1.0,
            seed: 1,
            prefix: crate::wire::keys::DEFAULT_PREFIX.to_owned(),
            zenoh: SessionParams::connecting_to(endpoint),
            duration_s: None,
            state_rate_hz: 50.0,
            startup_grace_s: 1.0,
            wait_for_station_s: 10.0,
            latency_after_s: 0.0,
            start_delay_s: 0.0,
            max_valid_ms: 1000,
            cmd_window_s: 1.0,
        }
    }

    fn validate(&self) -> Result<(), VehicleError> {
        let bad = |m: &str| Err(VehicleError::Config(m.to_owned()));
        crate::wire::keys::validate_id(&self.id).map_err(|e| VehicleError::Config(format!("`id`: {e}")))?;
        Keys::new(&self.prefix).map_err(|e| VehicleError::Config(format!("`prefix`: {e}")))?;
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 1000.0) {
            return bad("`speed` must be in (0, 1000]");
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > 0.0 && d <= 1.0e6) {
                return bad("`duration_s` must be in (0, 1e6] s");
            }
        }
        if !(self.state_rate_hz.is_finite() && (1.0..=1000.0).contains(&self.state_rate_hz)) {
            return bad("`state_rate_hz` must be in [1, 1000]");
        }
        if !(self.startup_grace_s.is_finite() && self.startup_grace_s >= 0.0) {
            return bad("`startup_grace_s` must be finite and >= 0");
        }
        if !(self.start_delay_s.is_finite() && (0.0..=3600.0).contains(&self.start_delay_s)) {
            return bad("`start_delay_s` must be in [0, 3600]");
        }
        if !(self.wait_for_station_s.is_finite() && self.wait_for_station_s >= 0.0) {
            return bad("`wait_for_station_s` must be finite and >= 0");
        }
        if !(1..=60_000).contains(&self.max_valid_ms) {
            return bad("`max_valid_ms` must be in [1, 60000]");
        }
        if !(self.cmd_window_s.is_finite() && self.cmd_window_s > 0.0 && self.cmd_window_s <= 60.0) {
            return bad("`cmd_window_s` must be in (0, 60] s");
        }
        Ok(())
    }
}

/// What a vehicle saw, for `--json`, the demo and the tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleReport {
    /// Vehicle id.
    pub id: String,
    /// Scenario name.
    pub scenario: String,
    /// Simulated seconds flown.
    pub duration_s: f64,
    /// Frames published.
    pub frames: u64,
    /// Valid commands received and applied.
    pub commands: u64,
    /// Frames whose command came back (matched by `seq`).
    pub answered: u64,
    /// Commands refused by the decoder.
    pub rejected_cmds: u64,
    /// Valid commands refused by the command gate (`vehicle::gate`): not an
    /// answer to a recent frame, repeated, or from a station not followed.
    #[serde(default)]
    pub refused_cmds: u64,
    /// Those refusals by kind (`too_old`, `superseded`, ...).
    #[serde(default)]
    pub refusals: std::collections::BTreeMap<String, u64>,
    /// The stations whose commands were applied, in the order first applied.
    #[serde(default)]
    pub stations: Vec<String>,
    /// Times the applied command's station changed.
    #[serde(default)]
    pub station_switches: u64,
    /// Switches back to a station within 1 s of leaving it (two stations
    /// commanding by turns: split-brain).
    #[serde(default)]
    pub flaps: u64,
    /// RMSE of the truth ideal-state pixel `s2` over every frame whose `s2`
    /// exists (as `sim::metrics`), pixels.
    pub rmse_s2_px: f64,
    /// Largest true horizontal range to the target at a frame, metres.
    pub max_range_m: f64,
    /// `R_M` of the scenario, metres.
    pub range_limit_m: f64,
    /// Share of frames with the true range beyond `R_M`.
    pub frac_outside: f64,
    /// Changes of the commanded `mode` between consecutive commands.
    pub mode_switches: u64,
    /// Times the failsafe loiter was entered.
    pub failsafe_entries: u64,
    /// Simulated seconds spent in failsafe.
    pub failsafe_s: f64,
    /// Frame-to-command latencies, microseconds, in arrival order (at most
    /// [`MAX_LATENCY_SAMPLES`]).
    pub latency_us: Vec<f64>,
    /// The vehicle core's decisions in order, repeats folded
    /// (`vehicle::Event::label`: `applied`, `refused:KIND`, `failsafe`,
    /// `loiter`, `resumed`).
    #[serde(default)]
    pub decisions: Vec<String>,
}

/// The most latency samples a report keeps.
pub const MAX_LATENCY_SAMPLES: usize = 200_000;

fn declare_err(what: &str, e: impl std::fmt::Display) -> VehicleError {
    VehicleError::Declare {
        what: what.to_owned(),
        message: e.to_string(),
    }
}

/// A vehicle's side of the wire contract on one session: the `cmd`
/// subscriber, the `pixels` and `state` publishers and the liveliness
/// token, declared under the vehicle's own keys. The simulated vehicle and
/// the onboard bridge both fly through it.
pub struct VehicleLink {
    /// Raw `cmd` payloads with their arrival instants, for the caller to
    /// decode (the subscriber's callback only copies: never zenoh there).
    pub cmds: mpsc::Receiver<(Vec<u8>, Instant)>,
    /// `PREFIX/uav/<id>/pixels`, express: a frame starts the control loop.
    pub pixels: Publisher<'static>,
    /// `PREFIX/uav/<id>/state`.
    pub state: Publisher<'static>,
    /// The `cmd` subscriber feeding [`VehicleLink::cmds`].
    pub cmd_sub: Subscriber<()>,
    /// `PREFIX/uav/<id>/alive`.
    pub token: LivelinessToken,
}

impl VehicleLink {
    /// Declare everything for vehicle `id` on `session`.
    ///
    /// # Errors
    /// The first declaration Zenoh refuses, naming its key.
    pub async fn declare(session: &Session, keys: &Keys, id: &str) -> Result<Self, VehicleError> {
        let (tx, cmds) = mpsc::channel::<(Vec<u8>, Instant)>(256);
        let cmd_sub = session
            .declare_subscriber(keys.cmd(id))
            .callback(move |s| {
                // Copy and hand over; never call zenoh here.
                let _ = tx.try_send((s.payload().to_bytes().into_owned(), Instant::now()));
            })
            .await
            .map_err(|e| declare_err(&keys.cmd(id), e))?;
        let pixels = session
            .declare_publisher(keys.pixels(id))
            .encoding(Encoding::APPLICATION_JSON)
            // A frame is the start of the control loop: no batching delay.
            .express(true)
            .await
            .map_err(|e| declare_err(&keys.pixels(id), e))?;
        let state = session
            .declare_publisher(keys.state(id))
            .encoding(Encoding::APPLICATION_JSON)
            .await
            .map_err(|e| declare_err(&keys.state(id), e))?;
        let token = session
            .liveliness()
            .declare_token(keys.alive(id))
            .await
            .map_err(|e| declare_err(&keys.alive(id), e))?;
        Ok(Self {
            cmds,
            pixels,
            state,
            cmd_sub,
            token,
        })
    }

    /// Undeclare the token first (the station sees the vehicle leave), then
    /// the rest. Errors are ignored: the session may already be gone.
    pub async fn undeclare(self) {
        let _ = self.token.undeclare().await;
        let _ = self.cmd_sub.undeclare().await;
        let _ = self.pixels.undeclare().await;
        let _ = self.state.undeclare().await;
    }
}

/// One simulated flight: the truth, the vehicle core it is driven by, and
/// what it measured. The host loop ([`run`]) only moves bytes and time.
struct Flight {
    id: String,
    world: World,
    core: VehicleCore,
    tally: FrameTally,
    limit_m: f64,
    focal: f64,
    alpha: f64,
    loiter: Command,
    state_period: f64,
    next_state_t: f64,
    latency_after_s: f64,
    latency_us: Vec<f64>,
    logged_bad_cmd: bool,
    logged_refusal: bool,
    start: Instant,
}

impl Flight {
    /// Seconds since the flight began on the wall clock: the latency clock.
    fn wall(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.start).as_secs_f64()
    }

    fn keep_latency(&mut self, echo: Option<Echo>, capture_t: f64) {
        if let Some(e) = echo {
            if capture_t >= self.latency_after_s && self.latency_us.len() < MAX_LATENCY_SAMPLES {
                self.latency_us.push(e.latency_s * 1e6);
            }
        }
    }

    /// A `cmd` payload that arrived at `arrived`: through the core, and
    /// applied to the truth if the core applies it.
    fn on_cmd(&mut self, bytes: &[u8], arrived: Instant) {
        let id = &self.id;
        let wall = self.wall(arrived);
        match self.core.on_cmd(bytes, self.world.time(), wall) {
            Outcome::Rejected(e) => {
                if !self.logged_bad_cmd {
                    self.logged_bad_cmd = true;
                    tracing::warn!(%id, "refused a command: {e}");
                }
            }
            Outcome::Refused { cmd, why, .. } => {
                if !self.logged_refusal {
                    self.logged_refusal = true;
                    tracing::warn!(%id, station = %wire::printable(&cmd.station), seq = cmd.seq,
                        "refused a command ({why}); further refusals are counted in `state`");
                }
            }
            Outcome::Applied {
                cmd,
                accepted,
                echo,
                resumed,
            } => {
                if accepted.new_station {
                    tracing::info!(%id, station = %cmd.station, term = cmd.term, "following station");
                }
                if resumed {
                    tracing::info!(%id, t = self.world.time(), "valid command: failsafe ends");
                }
                self.keep_latency(echo, cmd.t);
                self.world.apply(&Command {
                    yaw_rate: cmd.yaw_rate,
                    pan_rate: cmd.pan_rate,
                    tilt_rate: cmd.tilt_rate,
                });
            }
        }
    }

    /// Advance the truth to `target` (simulated s), stopping at every state
    /// publication and frame delivery; returns what to publish, in order.
    fn advance(&mut self, target: f64, out: &mut Vec<Outgoing>) {
        let id = &self.id;
        for _ in 0..100_000 {
            if self.world.time() >= target - 1e-12 {
                break;
            }
            let t0 = self.world.time();
            let next = self.next_state_t.min(self.world.next_delivery_t()).min(target).max(t0);
            self.world.advance(next - t0);
            let now = self.world.time();
            let wall = self.wall(Instant::now());
            for frame in self.world.take_frames() {
                let p = crate::sim::runner::truth_ideal_pixel(&frame.truth, self.focal, self.alpha);
                self.tally.push(frame.truth.range_m, self.limit_m, p);
                let seq = self.core.frame_sent(frame.capture_t, now, wall);
                out.push(Outgoing::Pixels(wire::encode(&frame.wire_pixels(seq))));
            }
            if now >= self.next_state_t - 1e-9 {
                self.next_state_t += self.state_period;
                let mut msg = self.world.sensors().wire_state(now, false);
                self.core.report(&mut msg, now);
                out.push(Outgoing::State(wire::encode(&msg)));
            }
            // The onboard failsafe: the core decides, the truth flies it.
            if self.core.poll(now, true) == Decision::RequestLoiter {
                self.world.apply(&self.loiter);
                tracing::warn!(%id, t = now, "no valid command: failsafe loiter");
            }
        }
    }

    fn report(&self, scenario: &str) -> VehicleReport {
        let c = self.core.counts();
        let now = self.world.time();
        VehicleReport {
            id: self.id.clone(),
            scenario: scenario.to_owned(),
            duration_s: now,
            frames: c.frames,
            commands: c.commands,
            answered: c.answered,
            rejected_cmds: c.rejected_cmds,
            refused_cmds: self.core.gate().refused(),
            refusals: self
                .core
                .gate()
                .refused_by_kind()
                .map(|(k, n)| (k.as_str().to_owned(), n))
                .collect(),
            stations: c.stations.clone(),
            station_switches: c.station_switches,
            flaps: c.flaps,
            rmse_s2_px: self.tally.rmse_s2_px(),
            max_range_m: self.tally.max_range_m(),
            range_limit_m: self.limit_m,
            frac_outside: self.tally.frac_outside(),
            mode_switches: c.mode_switches,
            failsafe_entries: self.core.failsafe_entries(),
            failsafe_s: self.core.failsafe_seconds(now),
            latency_us: self.latency_us.clone(),
            decisions: self.core.trace_labels(),
        }
    }
}

/// A message to publish.
enum Outgoing {
    Pixels(Vec<u8>),
    State(Vec<u8>),
}

/// Fly one simulated vehicle until its duration ends or `stop` turns true.
///
/// # Errors
/// Invalid settings, a scenario that does not load, or a Zenoh failure at
/// start. Once flying, network trouble never ends the run: the failsafe
/// takes over.
pub async fn run(config: VehicleConfig, mut stop: watch::Receiver<bool>) -> Result<VehicleReport, VehicleError> {
    config.validate()?;
    let scenario = Scenario::load(&config.scenario)?;
    let keys = Keys::new(&config.prefix).map_err(|e| VehicleError::Config(e.to_string()))?;
    let id = config.id.clone();
    let session = config.zenoh.open().await?;
    let mut link = VehicleLink::declare(&session, &keys, &id).await?;
    if config.wait_for_station_s > 0.0 {
        wait_for_station(&session, &keys, config.wait_for_station_s, &id).await;
    }
    if config.start_delay_s > 0.0 {
        tokio::time::sleep(Duration::from_secs_f64(config.start_delay_s)).await;
    }
    let params = scenario.params().clone();
    let end = config.duration_s.unwrap_or_else(|| scenario.duration_s());
    let state_period = 1.0 / config.state_rate_hz;
    // One pass per state period (20 ms at 50 Hz and 1x), at least 1 ms.
    let tick = Duration::from_secs_f64((state_period / config.speed).clamp(0.001, 0.02));
    let mut f = Flight {
        id: id.clone(),
        world: World::new(&scenario, config.seed),
        // Who may command this vehicle, and its failsafe, on its (simulated) clock.
        core: VehicleCore::new(CoreConfig {
            gate: GateConfig {
                max_valid_ms: config.max_valid_ms,
                window_s: config.cmd_window_s * config.speed,
                // Within its own airframe's and gimbal's rates (announced in
                // its `state`).
                limits: RateLimits::of(&params),
                ..GateConfig::default()
            },
            grace_until: Some(config.startup_grace_s),
        }),
        tally: FrameTally::default(),
        limit_m: params.perception.range_limit_m,
        focal: params.camera.focal_px,
        alpha: params.alpha(),
        loiter: Command {
            yaw_rate: -scenario.airspeed_mps() / params.perception.desired_radius_m,
            pan_rate: 0.0,
            tilt_rate: 0.0,
        },
        state_period,
        next_state_t: 0.0,
        latency_after_s: config.latency_after_s,
        latency_us: Vec::new(),
        logged_bad_cmd: false,
        logged_refusal: false,
        start: Instant::now(),
    };
    let mut out = Vec::new();
    loop {
        while let Ok((bytes, arrived)) = link.cmds.try_recv() {
            f.on_cmd(&bytes, arrived);
        }
        let target = (f.start.elapsed().as_secs_f64() * config.speed).min(end);
        f.advance(target, &mut out);
        publish(&link, &id, out.drain(..)).await;
        if f.world.time() >= end - 1e-9 {
            break;
        }
        tokio::select! {
            () = tokio::time::sleep(tick) => {}
            _ = stop.changed() => break,
        }
    }
    // Let the commands for the last frames arrive (bounded: 300 ms wall),
    // counting them as answered without applying them.
    if f.world.time() >= end - 1e-9 {
        drain_late_answers(&mut f, &mut link).await;
    }
    let r = f.report(scenario.name());
    link.undeclare().await;
    let _ = session.close().await;
    Ok(r)
}

async fn publish(link: &VehicleLink, id: &str, out: impl Iterator<Item = Outgoing>) {
    for o in out {
        let (publisher, bytes, what) = match o {
            Outgoing::Pixels(b) => (&link.pixels, b, "pixels"),
            Outgoing::State(b) => (&link.state, b, "state"),
        };
        if let Err(e) = publisher.put(bytes).await {
            tracing::debug!(%id, "cannot publish {what}: {e}");
        }
    }
}

async fn drain_late_answers(f: &mut Flight, link: &mut VehicleLink) {
    let drain_until = Instant::now() + Duration::from_millis(300);
    while f.core.waiting() > 0 && Instant::now() < drain_until {
        while let Ok((bytes, arrived)) = link.cmds.try_recv() {
            let wall = f.wall(arrived);
            let capture_t = wire::decode_cmd(&bytes).map_or(f64::NEG_INFINITY, |c| c.t);
            let echo = f.core.late_answer(&bytes, wall);
            f.keep_latency(echo, capture_t);
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// Wait, at most `limit_s` wall seconds, for any station's liveliness token.
async fn wait_for_station(session: &zenoh::Session, keys: &Keys, limit_s: f64, id: &str) {
    let deadline = Instant::now() + Duration::from_secs_f64(limit_s);
    let mut attempts = 0u32;
    while Instant::now() < deadline && attempts < 10_000 {
        attempts += 1;
        let found = match session
            .liveliness()
            .get(keys.all_stations())
            .timeout(Duration::from_millis(300))
            .await
        {
            Ok(replies) => matches!(
                tokio::time::timeout(Duration::from_millis(400), replies.recv_async()).await,
                Ok(Ok(_))
            ),
            Err(_) => false,
        };
        if found {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tracing::warn!(%id, "no station seen within {limit_s} s: starting anyway");
}
