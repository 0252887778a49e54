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
//! It also measures, at the vehicle, the latency from a frame's publication
//! to the arrival of the command that echoes its `seq`. This module owns the
//! vehicle's loop; it does not touch the station or the simulator's inside.

use crate::controller::Command;
use crate::session::SessionParams;
use crate::sim::{Scenario, World};
use crate::vehicle::gate::{CommandGate, GateConfig, RateLimits};
use crate::wire;
use crate::wire::keys::Keys;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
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

    let VehicleLink {
        mut cmds,
        pixels: pix_pub,
        state: state_pub,
        cmd_sub,
        token,
    } = VehicleLink::declare(&session, &keys, &id).await?;

    if config.wait_for_station_s > 0.0 {
        wait_for_station(&session, &keys, config.wait_for_station_s, &id).await;
    }
    if config.start_delay_s > 0.0 {
        tokio::time::sleep(Duration::from_secs_f64(config.start_delay_s)).await;
    }

    let params = scenario.params().clone();
    let alpha = params.alpha();
    let focal = params.camera.focal_px;
    let end = config.duration_s.unwrap_or_else(|| scenario.duration_s());
    let loiter = Command {
        yaw_rate: -scenario.airspeed_mps() / params.perception.desired_radius_m,
        pan_rate: 0.0,
        tilt_rate: 0.0,
    };
    let mut world = World::new(&scenario, config.seed);
    let state_period = 1.0 / config.state_rate_hz;
    let mut next_state_t: f64 = 0.0;
    // One pass per state period (20 ms at 50 Hz and 1x), at least 1 ms.
    let tick = Duration::from_secs_f64((state_period / config.speed).clamp(0.001, 0.02));

    let mut r = VehicleReport {
        id: id.clone(),
        scenario: scenario.name().to_owned(),
        duration_s: 0.0,
        frames: 0,
        commands: 0,
        answered: 0,
        rejected_cmds: 0,
        refused_cmds: 0,
        refusals: std::collections::BTreeMap::new(),
        stations: Vec::new(),
        station_switches: 0,
        flaps: 0,
        rmse_s2_px: 0.0,
        max_range_m: 0.0,
        range_limit_m: params.perception.range_limit_m,
        frac_outside: 0.0,
        mode_switches: 0,
        failsafe_entries: 0,
        failsafe_s: 0.0,
        latency_us: Vec::new(),
    };
    let (mut sq, mut n_s2, mut outside) = (0.0, 0u64, 0u64);
    // (seq, publication instant, whether its latency is recorded)
    let mut sent: VecDeque<(u64, Instant, bool)> = VecDeque::with_capacity(256);
    let mut seq = 0u64;
    // Who may command this vehicle, on its (simulated) clock, and within
    // its own airframe's and gimbal's rates (announced in its `state`).
    let mut gate = CommandGate::new(GateConfig {
        max_valid_ms: config.max_valid_ms,
        window_s: config.cmd_window_s * config.speed,
        limits: RateLimits {
            yaw_rate: params.uav.yaw_rate_max,
            pan_rate: params.gimbal.pan_rate_max,
            tilt_rate: params.gimbal.tilt_rate_max,
        },
        ..GateConfig::default()
    });
    let mut logged_refusal = false;
    // The station followed, and the one left last with when.
    let mut followed: Option<String> = None;
    let mut left: Option<(String, f64)> = None;
    let mut last_mode: Option<wire::Mode> = None;
    let mut valid_until = config.startup_grace_s;
    let mut failsafe = false;
    let mut logged_bad_cmd = false;
    let start = Instant::now();

    loop {
        // 1. Commands that arrived since the last pass.
        while let Ok((bytes, arrived)) = cmds.try_recv() {
            let cmd = match wire::decode_cmd(&bytes) {
                Ok(c) => c,
                Err(e) => {
                    r.rejected_cmds += 1;
                    if !logged_bad_cmd {
                        logged_bad_cmd = true;
                        tracing::warn!(%id, "refused a command: {e}");
                    }
                    continue;
                }
            };
            let accepted = match gate.check(&cmd, world.time()) {
                Ok(a) => a,
                Err(why) => {
                    if !logged_refusal {
                        logged_refusal = true;
                        tracing::warn!(%id, station = %wire::printable(&cmd.station), seq = cmd.seq,
                            "refused a command ({why}); further refusals are counted in `state`");
                    }
                    continue;
                }
            };
            if accepted.new_station {
                tracing::info!(%id, station = %cmd.station, term = cmd.term, "following station");
                let now = world.time();
                if let Some(previous) = followed.replace(cmd.station.clone()) {
                    r.station_switches += 1;
                    if left.as_ref().is_some_and(|(s, at)| *s == cmd.station && now - at < 1.0) {
                        r.flaps += 1;
                    }
                    left = Some((previous, now));
                }
                if !r.stations.contains(&cmd.station) {
                    r.stations.push(cmd.station.clone());
                }
            }
            if let Some(pos) = sent.iter().position(|(s, _, _)| *s == cmd.seq) {
                if let Some((_, at, keep)) = sent.get(pos) {
                    if *keep && r.latency_us.len() < MAX_LATENCY_SAMPLES {
                        r.latency_us
                            .push(arrived.saturating_duration_since(*at).as_secs_f64() * 1e6);
                    }
                    r.answered += 1;
                }
                sent.drain(..=pos);
            }
            world.apply(&Command {
                yaw_rate: cmd.yaw_rate,
                pan_rate: cmd.pan_rate,
                tilt_rate: cmd.tilt_rate,
            });
            r.commands += 1;
            valid_until = accepted.valid_until;
            if failsafe {
                failsafe = false;
                tracing::info!(%id, t = world.time(), "valid command: failsafe ends");
            }
            if last_mode.is_some_and(|m| m != cmd.mode) {
                r.mode_switches += 1;
            }
            last_mode = Some(cmd.mode);
        }

        // 2. Advance the truth to where the wall clock says, stopping at every
        //    state publication and frame delivery.
        let target = (start.elapsed().as_secs_f64() * config.speed).min(end);
        for _ in 0..100_000 {
            if world.time() >= target - 1e-12 {
                break;
            }
            let t0 = world.time();
            let next = next_state_t.min(world.next_delivery_t()).min(target).max(t0);
            world.advance(next - t0);
            if failsafe {
                r.failsafe_s += world.time() - t0;
            }
            for frame in world.take_frames() {
                seq += 1;
                r.frames += 1;
                if let Some(p) = crate::sim::runner::truth_ideal_pixel(&frame.truth, focal, alpha) {
                    sq += p.u * p.u + p.v * p.v;
                    n_s2 += 1;
                }
                r.max_range_m = r.max_range_m.max(frame.truth.range_m);
                if frame.truth.range_m > r.range_limit_m {
                    outside += 1;
                }
                let msg = frame.wire_pixels(seq);
                if sent.len() >= 256 {
                    sent.pop_front();
                }
                sent.push_back((seq, Instant::now(), frame.capture_t >= config.latency_after_s));
                gate.sent(seq, frame.capture_t, world.time());
                if let Err(e) = pix_pub.put(wire::encode(&msg)).await {
                    tracing::debug!(%id, "cannot publish pixels: {e}");
                }
            }
            if world.time() >= next_state_t - 1e-9 {
                next_state_t += state_period;
                let s = world.sensors();
                let mut msg = s.wire_state(world.time(), failsafe);
                gate.report(&mut msg);
                if let Err(e) = state_pub.put(wire::encode(&msg)).await {
                    tracing::debug!(%id, "cannot publish state: {e}");
                }
            }
        }

        // 3. The onboard failsafe.
        if !failsafe && world.time() > valid_until {
            failsafe = true;
            r.failsafe_entries += 1;
            world.apply(&loiter);
            tracing::warn!(%id, t = world.time(), "no valid command: failsafe loiter");
        }

        if world.time() >= end - 1e-9 {
            break;
        }
        tokio::select! {
            () = tokio::time::sleep(tick) => {}
            _ = stop.changed() => break,
        }
    }

    // Let the commands for the last frames arrive (bounded: 300 ms wall),
    // counting them as answered without applying them.
    let finished = world.time() >= end - 1e-9;
    let drain_until = Instant::now() + Duration::from_millis(300);
    while finished && !sent.is_empty() && Instant::now() < drain_until {
        while let Ok((bytes, arrived)) = cmds.try_recv() {
            let Ok(cmd) = wire::decode_cmd(&bytes) else { continue };
            if let Some(pos) = sent.iter().position(|(s, _, _)| *s == cmd.seq) {
                if let Some((_, at, keep)) = sent.get(pos) {
                    if *keep && r.latency_us.len() < MAX_LATENCY_SAMPLES {
                        r.latency_us
                            .push(arrived.saturating_duration_since(*at).as_secs_f64() * 1e6);
                    }
                    r.answered += 1;
                }
                sent.drain(..=pos);
            }
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    tracing::debug!(%id, unanswered = ?sent.iter().map(|s| s.0).collect::<Vec<_>>(), "end of run");
    r.duration_s = world.time();
    r.refused_cmds = gate.refused();
    r.refusals = gate
        .refused_by_kind()
        .map(|(k, n)| (k.as_str().to_owned(), n))
        .collect();
    r.rmse_s2_px = if n_s2 == 0 { 0.0 } else { (sq / n_s2 as f64).sqrt() };
    r.frac_outside = if r.frames == 0 {
        0.0
    } else {
        outside as f64 / r.frames as f64
    };
    VehicleLink {
        cmds,
        pixels: pix_pub,
        state: state_pub,
        cmd_sub,
        token,
    }
    .undeclare()
    .await;
    let _ = session.close().await;
    Ok(r)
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
