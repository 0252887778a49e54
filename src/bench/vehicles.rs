//! The vehicles process of `keepsight bench fleet --stations K` (the hidden
//! `keepsight bench vehicles`): N cheap vehicles on ONE Zenoh session, so
//! that the stations, not the vehicles, are what saturates.
//!
//! **Cheap frames.** One track is simulated once up front: the truth
//! simulator ([`crate::sim::World`]) on one scenario (`static` by default)
//! flying the onboard failsafe loiter (yaw rate `-V_t / R_d`, gimbal held:
//! the same law as [`crate::vehicle::simulated`]), for a whole number of orbits.
//! Every vehicle replays it from its own start point, looping, with its
//! timestamps shifted so its clock only grows: per message the process
//! clones a precomputed `pixels` or `state`, stamps it and encodes it. The
//! commands do not move the replayed vehicle (an open loop), so the frames
//! the station sees do not depend on its answers; the target stays in the
//! image (on `static`, the loiter circle passes 15 m from the target).
//!
//! **Real acceptance.** Each vehicle runs every `cmd` through the shared
//! vehicle core ([`VehicleCore`]: the real command gate and failsafe timer
//! of the simulated vehicle and of the onboard bridge) and reports the
//! gate's fields in its `state` ([`VehicleCore::report`]), so the stations'
//! ownership and silent-owner logic see what a real vehicle shows them. It
//! flags its failsafe (`"failsafe": true`) when no valid command is in
//! force, as the simulated vehicle does.
//!
//! **Timing.** Frames at the camera rate (16 Hz), `state` at 50 Hz, the
//! vehicles' phases spread evenly over one frame period. Each vehicle is a
//! task that sleeps until its next message or until a command arrives.
//!
//! **What it measures** (see [`VehiclesReport`]): per frame, whether a
//! command for it was applied, the latency of the first command that
//! echoes it (applied or not), the age of each applied command; the
//! failsafe entries; the refusals by kind; and per vehicle the runs of
//! applied commands by station (the timeline the orchestrator reads
//! takeovers and moves from). Times shared with the orchestrator are Unix
//! seconds (one machine, one clock).
//!
//! It prints `phase steady_start <unix>` and `phase steady_end <unix>` on
//! stdout as the measured window opens and closes, stops at end of stdin
//! (or a `stop` line, or `--max-seconds`), and prints one JSON object.

use crate::controller::Command;
use crate::session::{SessionMode, SessionParams};
use crate::sim::{Scenario, World};
use crate::vehicle::gate::{GateConfig, RateLimits};
use crate::vehicle::simulated::VehicleLink;
use crate::vehicle::{CoreConfig, VehicleCore, side};
use crate::wire::keys::Keys;
use crate::wire::{self, Pixels, State};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::watch;

/// `keepsight bench vehicles` arguments (spawned by `bench fleet --stations`).
#[derive(Debug, Clone, clap::Args)]
pub struct VehiclesArgs {
    /// The router (or station) endpoint to connect to, as a Zenoh client.
    #[arg(long)]
    pub connect: String,
    /// Key prefix.
    #[arg(long)]
    pub prefix: String,
    /// Number of vehicles (ids `v0`, `v1`, ...).
    #[arg(long, default_value_t = 100)]
    pub vehicles: usize,
    /// Wall seconds before the measured window opens.
    #[arg(long, default_value_t = 3.0)]
    pub warmup: f64,
    /// Length of the measured (steady) window, wall seconds.
    #[arg(long, default_value_t = 20.0)]
    pub steady: f64,
    /// Stop after this many wall seconds whatever happens.
    #[arg(long, default_value_t = 3600.0)]
    pub max_seconds: f64,
    /// Seconds a vehicle waits for its first command before its failsafe.
    #[arg(long, default_value_t = 3.0)]
    pub grace: f64,
    /// The scenario whose loiter is replayed.
    #[arg(long, default_value = "static")]
    pub scenario: String,
    /// Seed of the simulator that computes the track.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// A run of consecutive applied commands from one station at one vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationRun {
    /// The station.
    pub station: String,
    /// Unix seconds of the run's first applied command.
    pub first: f64,
    /// Unix seconds of its last.
    pub last: f64,
    /// Commands applied in the run.
    pub commands: u64,
}

/// One bench vehicle's account.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchVehicle {
    /// Its id.
    pub id: String,
    /// Frames sent inside the measured window.
    pub steady_frames: u64,
    /// Of those, frames whose command was applied.
    pub steady_answered: u64,
    /// Frames sent after the measured window.
    pub later_frames: u64,
    /// Of those, frames whose command was applied.
    pub later_answered: u64,
    /// Unix seconds of each failsafe entry.
    pub failsafe_at: Vec<f64>,
    /// The runs of applied commands, by station, in order (at most
    /// [`MAX_RUNS`]).
    pub runs: Vec<StationRun>,
    /// Commands the gate refused, by kind (`vehicle::gate::Refusal`).
    pub refused: BTreeMap<String, u64>,
    /// Commands the decoder refused.
    pub rejected_cmds: u64,
    /// The vehicle core's decisions in order, repeats folded
    /// (`vehicle::Event::label`).
    #[serde(default)]
    pub decisions: Vec<String>,
}

/// Percentiles of a set of samples, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Percentiles {
    /// Samples.
    pub n: u64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles of `v` (the crate's one definition,
    /// [`crate::sim::metrics::quantile_of`]).
    pub fn of(v: &[f64]) -> Self {
        Self {
            n: v.len() as u64,
            p50: crate::sim::metrics::quantile_of(v, 0.5),
            p90: crate::sim::metrics::quantile_of(v, 0.9),
            p99: crate::sim::metrics::quantile_of(v, 0.99),
            max: v.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// What the vehicles process prints at the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehiclesReport {
    /// Vehicles flown.
    pub vehicles: usize,
    /// The measured window, Unix seconds.
    pub steady_from: f64,
    /// Its end, Unix seconds.
    pub steady_until: f64,
    /// Length of the replayed track, seconds.
    pub track_s: f64,
    /// Latency from a frame's publication to the arrival of the first
    /// command that echoes it, from any station, applied or not (frames
    /// sent in the measured window), ms.
    pub steady_latency_ms: Percentiles,
    /// Age at the vehicle of each applied command (arrival minus its
    /// frame's publication; measured window), ms.
    pub steady_age_ms: Percentiles,
    /// As `steady_latency_ms`, frames sent after the window (takeover trials).
    pub later_latency_ms: Percentiles,
    /// As `steady_age_ms`, after the window.
    pub later_age_ms: Percentiles,
    /// Every vehicle's account.
    pub per_vehicle: Vec<BenchVehicle>,
}

/// The most runs a vehicle keeps (a tug of war between two stations would
/// otherwise grow without bound).
pub const MAX_RUNS: usize = 20_000;

/// Samples of latency or age kept per vehicle and phase.
const MAX_SAMPLES: usize = 100_000;

/// Offset of every vehicle clock, seconds: keeps message times positive.
const CLOCK_BASE_S: f64 = 1000.0;

/// Unix seconds now.
pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The precomputed track every vehicle replays: frames (with their
/// delivery time) and states, on the track's clock, for `len_s` seconds.
#[derive(Debug)]
pub struct Track {
    /// `(delivery time, frame)`, in time order.
    pub frames: Vec<(f64, Pixels)>,
    /// States at the state rate, in time order.
    pub states: Vec<State>,
    /// The track's length: it loops after this, seconds.
    pub len_s: f64,
    /// The rates the scenario's airframe and gimbal apply: what its
    /// vehicles announce and admit.
    pub limits: RateLimits,
}

impl Track {
    /// Simulate `scenario` flying its loiter for a whole number of orbits
    /// (at least `min_s` seconds), states at `state_hz`.
    ///
    /// # Errors
    /// The scenario does not load.
    pub fn loiter(scenario: &str, seed: u64, min_s: f64, state_hz: f64) -> Result<Self> {
        let scenario = Scenario::load(scenario).with_context(|| format!("loading scenario {scenario}"))?;
        let params = scenario.params();
        let v = scenario.airspeed_mps();
        let r = params.perception.desired_radius_m;
        let orbit = std::f64::consts::TAU * r / v;
        let len_s = (min_s / orbit).ceil().max(1.0) * orbit;
        let mut world = World::new(&scenario, seed);
        world.apply(&Command {
            yaw_rate: -v / r,
            pan_rate: 0.0,
            tilt_rate: 0.0,
        });
        let period = 1.0 / state_hz;
        let mut next_state_t = 0.0f64;
        let (mut frames, mut states) = (Vec::new(), Vec::new());
        let passes = (len_s * (state_hz + 100.0)) as usize + 1000;
        for _ in 0..passes {
            let t0 = world.time();
            if t0 >= len_s - 1e-9 {
                break;
            }
            let next = next_state_t.min(world.next_delivery_t()).min(len_s).max(t0);
            world.advance(next - t0);
            for f in world.take_frames() {
                frames.push((world.time(), f.wire_pixels(0)));
            }
            if world.time() >= next_state_t - 1e-9 {
                next_state_t += period;
                states.push(world.sensors().wire_state(world.time(), false));
            }
        }
        anyhow::ensure!(
            !frames.is_empty() && !states.is_empty(),
            "the track of {} has no frames",
            scenario.name()
        );
        Ok(Self {
            frames,
            states,
            len_s,
            limits: RateLimits::of(params),
        })
    }
}

/// A position in the looping track: loop `k`, entry `i`.
#[derive(Debug, Clone, Copy)]
struct Cursor {
    k: u64,
    i: usize,
}

impl Cursor {
    fn advance(&mut self, len: usize) {
        self.i += 1;
        if self.i >= len {
            self.i = 0;
            self.k += 1;
        }
    }
}

/// What one vehicle task returns.
struct Outcome {
    account: BenchVehicle,
    steady_latency: Vec<f64>,
    steady_age: Vec<f64>,
    later_latency: Vec<f64>,
    later_age: Vec<f64>,
}

/// Shared timing of the run.
#[derive(Clone, Copy)]
struct Window {
    /// Instant and Unix seconds of the process's start.
    start: Instant,
    start_unix: f64,
    steady_from: Instant,
    steady_until: Instant,
}

impl Window {
    fn unix(&self, at: Instant) -> f64 {
        self.start_unix + self.secs(at)
    }

    /// Seconds since the start: the vehicles' latency clock.
    fn secs(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.start).as_secs_f64()
    }

    /// Which part of the run a frame sent at `secs` (latency clock) belongs
    /// to: `Some(true)` the measured window, `Some(false)` after it, `None`
    /// the warm-up.
    fn phase(&self, secs: f64) -> Option<bool> {
        if secs < self.secs(self.steady_from) {
            None
        } else {
            Some(secs < self.secs(self.steady_until))
        }
    }
}

fn push(v: &mut Vec<f64>, x: f64) {
    if v.len() < MAX_SAMPLES {
        v.push(x);
    }
}

/// One bench vehicle: the replayed track and the vehicle core (gate,
/// failsafe, frame numbering, latency), with what it measured.
struct BenchFlight {
    track: Arc<Track>,
    core: VehicleCore,
    window: Window,
    begin: Instant,
    offset_s: f64,
    fc: Cursor,
    sc: Cursor,
    account: BenchVehicle,
    latency: [Vec<f64>; 2],
    age: [Vec<f64>; 2],
}

impl BenchFlight {
    /// The vehicle clock at `at`, seconds.
    fn clock(&self, at: Instant) -> f64 {
        CLOCK_BASE_S + at.saturating_duration_since(self.begin).as_secs_f64()
    }

    /// The wall instant of a track time `tau` in loop `k`.
    fn wall(&self, k: u64, tau: f64) -> Instant {
        self.begin + Duration::from_secs_f64((k as f64 * self.track.len_s + tau - self.offset_s).max(0.0))
    }

    fn shift(&self, k: u64) -> f64 {
        CLOCK_BASE_S + k as f64 * self.track.len_s - self.offset_s
    }

    fn next_frame(&self) -> Instant {
        self.wall(self.fc.k, self.track.frames[self.fc.i].0)
    }

    fn next_state(&self) -> Instant {
        self.wall(self.sc.k, self.track.states[self.sc.i].t)
    }

    /// When the failsafe is next due, as an instant.
    fn deadline(&self) -> Option<Instant> {
        let d = self.core.next_deadline()? - CLOCK_BASE_S;
        Some(self.begin + Duration::from_secs_f64(d.clamp(0.0, 1e7)))
    }

    fn on_cmd(&mut self, bytes: &[u8], arrived: Instant) {
        let (now, wall) = (self.clock(arrived), self.window.secs(arrived));
        let (echo, station) = match self.core.on_cmd(bytes, now, wall) {
            side::Outcome::Rejected(_) => {
                self.account.rejected_cmds += 1;
                return;
            }
            side::Outcome::Refused { echo, .. } => (echo, None),
            side::Outcome::Applied { echo, cmd, .. } => (echo, Some(cmd.station)),
        };
        if let Some(e) = echo {
            let phase = self.window.phase(e.sent_wall);
            if let (true, Some(p)) = (e.first, phase) {
                push(&mut self.latency[usize::from(p)], e.latency_s * 1e3);
            }
            if let (Some(_), Some(p)) = (&station, phase) {
                if p {
                    self.account.steady_answered += 1;
                } else {
                    self.account.later_answered += 1;
                }
                push(&mut self.age[usize::from(p)], e.latency_s * 1e3);
            }
        }
        if let Some(station) = station {
            self.account_run(station, self.window.unix(arrived));
        }
    }

    fn account_run(&mut self, station: String, at: f64) {
        let n = self.account.runs.len();
        match self.account.runs.last_mut() {
            Some(r) if r.station == station => {
                r.last = at;
                r.commands += 1;
            }
            _ if n < MAX_RUNS => self.account.runs.push(StationRun {
                station,
                first: at,
                last: at,
                commands: 1,
            }),
            _ => {}
        }
    }

    /// The next message due at `now_i`: a frame or a state, encoded.
    fn next_message(&mut self, now_i: Instant) -> (bool, Vec<u8>) {
        let now = self.clock(now_i);
        let wall = self.window.secs(now_i);
        if self.next_frame() <= self.next_state() {
            let mut p = self.track.frames[self.fc.i].1.clone();
            p.t += self.shift(self.fc.k);
            match self.window.phase(wall) {
                Some(true) => self.account.steady_frames += 1,
                Some(false) => self.account.later_frames += 1,
                None => {}
            }
            p.seq = self.core.frame_sent(p.t, now, wall);
            self.fc.advance(self.track.frames.len());
            (true, wire::encode(&p))
        } else {
            let mut s = self.track.states[self.sc.i].clone();
            s.t += self.shift(self.sc.k);
            self.core.report(&mut s, now);
            self.sc.advance(self.track.states.len());
            (false, wire::encode(&s))
        }
    }

    /// The failsafe at `now_i`: an episode's start is recorded (the
    /// replayed track flies on: the loiter is the track itself).
    fn poll(&mut self, now_i: Instant) {
        let entries = self.core.failsafe_entries();
        self.core.poll(self.clock(now_i), true);
        if self.core.failsafe_entries() != entries {
            self.account.failsafe_at.push(self.window.unix(now_i));
        }
    }

    fn finish(mut self) -> Outcome {
        for (kind, n) in self.core.gate().refused_by_kind() {
            if n > 0 {
                self.account.refused.insert(kind.as_str().to_owned(), n);
            }
        }
        self.account.decisions = self.core.trace_labels();
        let [ll, sl] = self.latency;
        let [la, sa] = self.age;
        Outcome {
            account: self.account,
            steady_latency: sl,
            steady_age: sa,
            later_latency: ll,
            later_age: la,
        }
    }
}

/// The settings of one bench vehicle.
struct FlySpec {
    id: String,
    track: Arc<Track>,
    phase_s: f64,
    offset_s: f64,
    grace_s: f64,
    window: Window,
}

async fn fly(link: VehicleLink, spec: FlySpec, mut stop: watch::Receiver<bool>) -> Outcome {
    let mut link = link;
    let track = spec.track;
    let fc = Cursor {
        k: 0,
        i: track.frames.iter().position(|f| f.0 >= spec.offset_s).unwrap_or(0),
    };
    let sc = Cursor {
        k: 0,
        i: track.states.iter().position(|s| s.t >= spec.offset_s).unwrap_or(0),
    };
    let mut f = BenchFlight {
        core: VehicleCore::new(CoreConfig {
            gate: GateConfig {
                limits: track.limits,
                ..GateConfig::default()
            },
            grace_until: Some(CLOCK_BASE_S + spec.grace_s),
        }),
        track,
        window: spec.window,
        begin: spec.window.start + Duration::from_secs_f64(spec.phase_s),
        offset_s: spec.offset_s,
        fc,
        sc,
        account: BenchVehicle {
            id: spec.id,
            steady_frames: 0,
            steady_answered: 0,
            later_frames: 0,
            later_answered: 0,
            failsafe_at: Vec::new(),
            runs: Vec::new(),
            refused: BTreeMap::new(),
            rejected_cmds: 0,
            decisions: Vec::new(),
        },
        latency: [Vec::new(), Vec::new()],
        age: [Vec::new(), Vec::new()],
    };
    for _ in 0..u64::MAX {
        let next_message = f.next_frame().min(f.next_state());
        let next = f.deadline().map_or(next_message, |d| d.min(next_message));
        tokio::select! {
            c = link.cmds.recv() => {
                let Some((bytes, arrived)) = c else { break };
                f.on_cmd(&bytes, arrived);
            }
            () = tokio::time::sleep_until(next.into()) => {
                let now_i = Instant::now();
                if now_i >= next_message {
                    let (frame, bytes) = f.next_message(now_i);
                    let _ = if frame { link.pixels.put(bytes).await } else { link.state.put(bytes).await };
                }
                f.poll(now_i);
            }
            _ = stop.changed() => break,
        }
    }
    link.undeclare().await;
    f.finish()
}

/// Run the vehicles until stdin ends (or a `stop` line, `--max-seconds`,
/// or `shutdown`: SIGINT or SIGTERM).
///
/// # Errors
/// Bad arguments, a scenario that does not load, a session or declaration
/// failure.
pub async fn run(args: VehiclesArgs, mut shutdown: crate::shutdown::Shutdown) -> Result<VehiclesReport> {
    anyhow::ensure!((1..=5000).contains(&args.vehicles), "--vehicles must be in [1, 5000]");
    for (name, v) in [
        ("--warmup", args.warmup),
        ("--steady", args.steady),
        ("--grace", args.grace),
    ] {
        anyhow::ensure!(
            v.is_finite() && (0.0..=86_400.0).contains(&v),
            "{name} must be in [0, 86400] s"
        );
    }
    anyhow::ensure!(
        args.max_seconds.is_finite() && args.max_seconds > 0.0 && args.max_seconds <= 86_400.0,
        "--max-seconds must be in (0, 86400]"
    );
    let keys = Keys::new(&args.prefix).context("--prefix")?;
    let track = Arc::new(Track::loiter(&args.scenario, args.seed, 60.0, 50.0)?);
    let session = SessionParams {
        mode: SessionMode::Client,
        listen: Vec::new(),
        connect: vec![args.connect.clone()],
        use_env: false,
        ..SessionParams::default()
    }
    .open()
    .await
    .context("opening the vehicles' session")?;
    let mut links = Vec::with_capacity(args.vehicles);
    for i in 0..args.vehicles {
        let id = format!("v{i}");
        links.push((id.clone(), VehicleLink::declare(&session, &keys, &id).await?));
    }
    let start = Instant::now() + Duration::from_millis(200);
    let window = Window {
        start,
        start_unix: unix_now() + 0.2,
        steady_from: start + Duration::from_secs_f64(args.warmup),
        steady_until: start + Duration::from_secs_f64(args.warmup + args.steady),
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let frame_period = track.frames.get(1).map_or(0.0625, |f| f.0) - track.frames[0].0;
    let frame_period = if frame_period > 0.0 { frame_period } else { 0.0625 };
    let mut tasks = Vec::with_capacity(args.vehicles);
    for (i, (id, link)) in links.into_iter().enumerate() {
        let phase = frame_period * i as f64 / args.vehicles as f64;
        // Start points spread over the track (golden-ratio steps).
        let offset = (i as f64 * 0.618_033_988_75).fract() * track.len_s;
        let spec = FlySpec {
            id,
            track: track.clone(),
            phase_s: phase + 0.2,
            offset_s: offset,
            grace_s: args.grace,
            window,
        };
        tasks.push(tokio::spawn(fly(link, spec, stop_rx.clone())));
    }
    // The phase lines, on time.
    let phases = tokio::spawn(async move {
        tokio::time::sleep_until(window.steady_from.into()).await;
        println!("phase steady_start {:.6}", window.unix(window.steady_from));
        tokio::time::sleep_until(window.steady_until.into()).await;
        println!("phase steady_end {:.6}", window.unix(window.steady_until));
    });
    // Stop at end of stdin, a `stop` line, the time limit or a signal.
    let stdin = tokio::task::spawn_blocking(|| {
        let mut line = String::new();
        for _ in 0..1_000_000 {
            line.clear();
            match std::io::stdin().read_line(&mut line) {
                Ok(0) | Err(_) => break,
                Ok(_) if line.trim() == "stop" => break,
                Ok(_) => {}
            }
        }
    });
    let limit = tokio::time::sleep(Duration::from_secs_f64(args.max_seconds));
    tokio::select! {
        _ = stdin => {}
        () = limit => tracing::warn!("--max-seconds reached: stopping"),
        () = shutdown.wait() => tracing::info!("stopping on a signal"),
    }
    phases.abort();
    let _ = stop_tx.send(true);
    let mut per_vehicle = Vec::with_capacity(tasks.len());
    let (mut sl, mut sa, mut ll, mut la) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for t in tasks {
        let o = t.await.context("a bench vehicle task panicked")?;
        per_vehicle.push(o.account);
        sl.extend(o.steady_latency);
        sa.extend(o.steady_age);
        ll.extend(o.later_latency);
        la.extend(o.later_age);
    }
    let _ = session.close().await;
    Ok(VehiclesReport {
        vehicles: args.vehicles,
        steady_from: window.unix(window.steady_from),
        steady_until: window.unix(window.steady_until),
        track_s: track.len_s,
        steady_latency_ms: Percentiles::of(&sl),
        steady_age_ms: Percentiles::of(&sa),
        later_latency_ms: Percentiles::of(&ll),
        later_age_ms: Percentiles::of(&la),
        per_vehicle,
    })
}

/// `keepsight bench vehicles`: run, then print the report as one JSON line.
///
/// # Errors
/// As [`run`].
pub async fn command(args: VehiclesArgs, shutdown: crate::shutdown::Shutdown) -> Result<crate::shell::Report> {
    let r = run(args, shutdown).await?;
    crate::shell::Report::json(&r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loiter_track_keeps_the_target_in_the_image_and_loops_on_whole_orbits() {
        let t = Track::loiter("static", 1, 60.0, 50.0).unwrap();
        let orbit = std::f64::consts::TAU * 70.0 / 16.0;
        let orbits = t.len_s / orbit;
        assert!((orbits - orbits.round()).abs() < 1e-9 && t.len_s >= 60.0, "{}", t.len_s);
        let detected = t.frames.iter().filter(|f| f.1.detected).count();
        assert!(
            detected as f64 >= 0.95 * t.frames.len() as f64,
            "{detected} of {}",
            t.frames.len()
        );
        // 50 Hz states over the track (one per 20 ms, to a state).
        let expected = t.len_s * 50.0;
        assert!((t.states.len() as f64 - expected).abs() <= 2.0, "{}", t.states.len());
    }
}
