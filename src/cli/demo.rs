//! The one-process demo (`keepsight demo`): the station, N simulated
//! vehicles (each its own Zenoh session connected to the station's
//! endpoint) on a mix of the paper's scenarios, and the dashboard, on a
//! fresh machine with no router. `--json` prints one summary object.
//!
//! This module wires existing parts together; it owns no protocol logic.

use crate::controller::Method;
use crate::session::{DEFAULT_ENDPOINT, SessionParams};
use crate::shutdown::Shutdown;
use crate::station::{Station, StationConfig};
use crate::telemetry::Fleet;
use crate::vehicle::simulated::{self, VehicleConfig, VehicleReport};
use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use tokio::sync::watch;

/// `keepsight demo` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Number of simulated vehicles (ids uav1, uav2, ...).
    #[arg(long, default_value_t = 3)]
    pub vehicles: usize,
    /// No dashboard: station and vehicles only.
    #[arg(long)]
    pub headless: bool,
    /// Simulated seconds to fly (default: each scenario's duration).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print one JSON summary object at the end.
    #[arg(long)]
    pub json: bool,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Base seed; vehicle i uses seed + i.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Dashboard address.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: std::net::SocketAddr,
    /// The station's Zenoh listen endpoint.
    #[arg(long, default_value = DEFAULT_ENDPOINT)]
    pub listen: String,
    /// Controller method.
    #[arg(long, default_value = "proposed")]
    pub method: Method,
    /// Key prefix.
    #[arg(long, default_value = crate::wire::keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Record the session into this folder (`keepsight replay DIR` plays it back).
    #[arg(long)]
    pub record: Option<std::path::PathBuf>,
}

/// One vehicle's line in the demo summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoVehicle {
    /// Scenario flown.
    pub scenario: String,
    /// Frames published.
    pub frames: u64,
    /// Commands applied.
    pub commands: u64,
    /// RMSE of the truth `s2`, pixels.
    pub rmse_s2_px: f64,
    /// Largest true range, metres.
    pub max_range_m: f64,
    /// Share of frames beyond `R_M`.
    pub frac_outside: f64,
    /// Mode changes between consecutive commands.
    pub mode_switches: u64,
}

/// The demo summary printed by `--json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoReport {
    /// Per vehicle id.
    pub vehicles: BTreeMap<String, DemoVehicle>,
    /// Median frame-to-command latency over every vehicle, microseconds.
    pub latency_us_p50: f64,
    /// 99th percentile of the same, microseconds.
    pub latency_us_p99: f64,
}

/// Summarise vehicle reports.
pub fn summarize(reports: &[VehicleReport]) -> DemoReport {
    let all: Vec<f64> = reports.iter().flat_map(|r| r.latency_us.iter().copied()).collect();
    DemoReport {
        vehicles: reports
            .iter()
            .map(|r| {
                (
                    r.id.clone(),
                    DemoVehicle {
                        scenario: r.scenario.clone(),
                        frames: r.frames,
                        commands: r.commands,
                        rmse_s2_px: r.rmse_s2_px,
                        max_range_m: r.max_range_m,
                        frac_outside: r.frac_outside,
                        mode_switches: r.mode_switches,
                    },
                )
            })
            .collect(),
        latency_us_p50: crate::sim::metrics::quantile_of(&all, 0.5),
        latency_us_p99: crate::sim::metrics::quantile_of(&all, 0.99),
    }
}

/// Run the demo until the vehicles finish or `shutdown` is set (SIGINT,
/// SIGTERM), then stop the dashboard, the vehicles and the station.
///
/// # Errors
/// The station or a vehicle failing to start.
pub async fn run(args: DemoArgs, mut shutdown: Shutdown) -> Result<DemoReport> {
    anyhow::ensure!((1..=1000).contains(&args.vehicles), "--vehicles must be in [1, 1000]");
    let fleet = Fleet::new(2048, 1024);
    let config = StationConfig {
        prefix: args.prefix.clone(),
        method: args.method,
        zenoh: SessionParams::listening_on(&args.listen),
        record_dir: args.record.clone(),
        ..StationConfig::default()
    };
    let station = Station::start(config, fleet.clone())
        .await
        .with_context(|| format!("starting the station on {}", args.listen))?;
    let (stop_tx, stop_rx) = watch::channel(false);

    let mut tasks = Vec::new();
    for i in 0..args.vehicles {
        let mut v = VehicleConfig::new(
            &format!("uav{}", i + 1),
            crate::sim::scenario::fleet_scenario(i),
            &args.listen,
        );
        v.speed = args.speed;
        v.seed = args.seed + i as u64;
        v.prefix = args.prefix.clone();
        v.duration_s = args.duration;
        let stop = stop_rx.clone();
        tasks.push(tokio::spawn(simulated::run(v, stop)));
    }

    // The dashboard, on the same fleet store and operator channel.
    let dashboard = if args.headless {
        None
    } else {
        let mut config = crate::dashboard::DashboardConfig::new(args.http, None);
        if config.token.is_none() {
            // No operator token configured: make one for this demo and tell
            // the person at the terminal (not the log), so the operator
            // actions work out of the box and still need the token.
            let token = format!("{:032x}", rand::random::<u128>());
            eprintln!("dashboard: http://{}  operator token: {token}", args.http);
            config.token = Some(token);
        } else {
            eprintln!(
                "dashboard: http://{}  operator token: from {}",
                args.http,
                crate::dashboard::TOKEN_ENV
            );
        }
        let mut stop = stop_rx.clone();
        let shutdown = async move {
            let _ = stop.wait_for(|s| *s).await;
        };
        let (fleet, operator) = (fleet.clone(), station.operator());
        Some(tokio::spawn(crate::dashboard::serve(config, fleet, operator, shutdown)))
    };

    let all = futures::future::join_all(tasks);
    tokio::pin!(all);
    let results = tokio::select! {
        r = &mut all => r,
        () = shutdown.wait() => {
            let _ = stop_tx.send(true);
            all.await
        }
    };
    let _ = stop_tx.send(true);
    if let Some(d) = dashboard {
        match tokio::time::timeout(std::time::Duration::from_secs(5), d).await {
            Ok(Ok(Err(e))) => tracing::error!("dashboard: {e}"),
            Ok(Err(e)) => tracing::error!("dashboard task: {e}"),
            _ => {}
        }
    }
    station.shutdown().await;
    let mut reports = Vec::new();
    for r in results {
        reports.push(r.context("a vehicle task panicked")??);
    }
    Ok(summarize(&reports))
}
