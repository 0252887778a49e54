//! The fleet benchmark (`keepsight bench fleet`): N simulated vehicles in
//! real time (16 Hz camera, 50 Hz state), each its own Zenoh session,
//! against one station in the same process, reporting the frame-to-command
//! latency measured at the vehicles and the share of frames answered.
//!
//! A benchmark, not a test: it asserts nothing. It owns no protocol logic.

use super::session::{SessionParams, free_loopback_endpoint};
use super::station::{Station, StationConfig};
use super::vehicle::{self, VehicleConfig};
use crate::controller::Method;
use crate::telemetry::Fleet;
use anyhow::{Context, Result};
use serde::Serialize;
use tokio::sync::watch;

/// `keepsight bench fleet` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct FleetArgs {
    /// Number of simulated vehicles.
    #[arg(long, default_value_t = 100)]
    pub vehicles: usize,
    /// Wall-clock seconds to run (real time: simulated seconds too).
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Controller method.
    #[arg(long, default_value = "proposed")]
    pub method: Method,
    /// Base seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seconds at the start whose frames count as answered or not but whose
    /// latency is not recorded (sessions connecting, first solves).
    #[arg(long, default_value_t = 2.0)]
    pub warmup: f64,
}

/// The benchmark's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FleetReport {
    /// Vehicles flown.
    pub vehicles: usize,
    /// Controller method.
    pub method: String,
    /// Seconds flown per vehicle.
    pub duration_s: f64,
    /// Build profile: `dev` (debug assertions on) or `release`.
    pub profile: &'static str,
    /// Frames published, all vehicles.
    pub frames: u64,
    /// Frames whose command came back.
    pub answered: u64,
    /// `answered / frames`.
    pub answered_frac: f64,
    /// Warm-up excluded from the latency figures, seconds.
    pub warmup_s: f64,
    /// Median latency, microseconds.
    pub latency_us_p50: f64,
    /// 99th percentile, microseconds.
    pub latency_us_p99: f64,
    /// Largest latency, microseconds.
    pub latency_us_max: f64,
    /// Messages the station dropped because its inbound queue was full.
    pub station_dropped: u64,
    /// Messages the station rejected (all vehicles).
    pub station_rejected: u64,
    /// The distinct last rejection reasons.
    pub rejection_reasons: Vec<String>,
    /// Times a vehicle entered its failsafe.
    pub failsafe_entries: u64,
}

/// Run the benchmark.
///
/// # Errors
/// The station or a vehicle failing to start.
pub async fn run(args: FleetArgs) -> Result<FleetReport> {
    anyhow::ensure!((1..=2000).contains(&args.vehicles), "--vehicles must be in [1, 2000]");
    anyhow::ensure!(
        args.warmup.is_finite() && args.warmup >= 0.0 && args.warmup < args.duration,
        "--warmup must be in [0, --duration)"
    );
    anyhow::ensure!(
        args.duration.is_finite() && args.duration > 0.0 && args.duration <= 86_400.0,
        "--duration must be in (0, 86400] s"
    );
    let endpoint = free_loopback_endpoint().context("choosing a loopback port")?;
    let prefix = format!("ksbench{}", std::process::id());
    let fleet = Fleet::new(16, 64);
    let config = StationConfig {
        prefix: prefix.clone(),
        method: args.method,
        zenoh: SessionParams::listening_on(&endpoint),
        ..StationConfig::default()
    };
    let station = Station::start(config, fleet.clone())
        .await
        .context("starting the station")?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = Vec::new();
    for i in 0..args.vehicles {
        let scenario = super::demo::DEMO_SCENARIOS[i % super::demo::DEMO_SCENARIOS.len()];
        let mut v = VehicleConfig::new(&format!("b{i}"), scenario, &endpoint);
        v.prefix = prefix.clone();
        v.seed = args.seed + i as u64;
        v.duration_s = Some(args.duration);
        v.latency_after_s = args.warmup;
        // Real cameras are not synchronised: spread the vehicles' frame
        // phases evenly over one 16 Hz period.
        v.start_delay_s = 0.0625 * i as f64 / args.vehicles as f64;
        tasks.push(tokio::spawn(vehicle::run(v, stop_rx.clone())));
    }
    let results = futures::future::join_all(tasks).await;
    let _ = stop_tx.send(true);
    let dropped = station.dropped();
    let snapshot = fleet.snapshot();
    let rejected: u64 = snapshot.iter().map(|v| v.rejected).sum();
    let reasons: std::collections::BTreeSet<String> =
        snapshot.iter().filter_map(|v| v.last_rejection.clone()).collect();
    station.shutdown().await;
    let mut lat = Vec::new();
    let (mut frames, mut answered, mut failsafe) = (0, 0, 0);
    for r in results {
        let r = r.context("a vehicle task panicked")??;
        frames += r.frames;
        answered += r.answered;
        failsafe += r.failsafe_entries;
        lat.extend(r.latency_us);
    }
    Ok(FleetReport {
        vehicles: args.vehicles,
        method: args.method.as_str().to_owned(),
        duration_s: args.duration,
        profile: if cfg!(debug_assertions) { "dev" } else { "release" },
        frames,
        answered,
        answered_frac: if frames == 0 {
            0.0
        } else {
            answered as f64 / frames as f64
        },
        warmup_s: args.warmup,
        latency_us_p50: vehicle::quantile(&lat, 0.5),
        latency_us_p99: vehicle::quantile(&lat, 0.99),
        latency_us_max: lat.iter().copied().fold(0.0, f64::max),
        station_dropped: dropped,
        station_rejected: rejected,
        rejection_reasons: reasons.into_iter().collect(),
        failsafe_entries: failsafe,
    })
}
