//! The bus's subcommands (`serve`, `vehicle`, `demo`): their arguments and
//! the work behind them, each an `async fn` of its arguments and a
//! [`Shutdown`] that returns what to print. The runtime, the logging and
//! the signals are the shell's (`crate::shell`); `cli` only dispatches.

use crate::session::{DEFAULT_ENDPOINT, SessionParams};
use crate::shell::Report;
use crate::shutdown::Shutdown;
use crate::station::{Station, StationConfig};
use crate::telemetry::Fleet;
use crate::vehicle::simulated::{self, VehicleConfig};
use anyhow::{Context, Result};
use serde::Deserialize;
use std::path::PathBuf;
use tokio::sync::watch;

/// `keepsight serve` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Station config (as `config/station.toml`); default: built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Record into this folder (overrides the config's `record_dir`).
    /// Without a config file the station records into `recordings/`.
    #[arg(long, conflicts_with = "no_record")]
    pub record: Option<PathBuf>,
    /// Do not record.
    #[arg(long)]
    pub no_record: bool,
    /// Dashboard address (overrides the config's `[dashboard] bind`).
    #[arg(long)]
    pub http: Option<std::net::SocketAddr>,
    /// No dashboard.
    #[arg(long)]
    pub headless: bool,
}

/// `keepsight vehicle` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct VehicleArgs {
    /// Vehicle id: one key chunk (letters, digits, '-', '_', '.').
    #[arg(long)]
    pub id: String,
    /// Scenario name (config/scenarios/NAME.toml) or path.
    #[arg(long)]
    pub scenario: String,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Seed of the truth simulator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Vehicle config: `prefix` and a `[zenoh]` table (as in
    /// `config/station.toml`); default: a peer connecting to --connect.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The station's endpoint, when no --config is given.
    #[arg(long, default_value = DEFAULT_ENDPOINT)]
    pub connect: String,
    /// Key prefix, when no --config is given.
    #[arg(long, default_value = crate::wire::keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Simulated seconds to fly (default: the scenario's duration).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print the vehicle's report as one JSON object at the end.
    #[arg(long)]
    pub json: bool,
}

/// The `--config` file of `keepsight vehicle`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct VehicleFile {
    #[serde(default)]
    prefix: Option<String>,
    #[serde(default)]
    zenoh: Option<SessionParams>,
}

/// `keepsight serve`: run the station until SIGINT/SIGTERM.
///
/// # Errors
/// A bad config file or a failure to open the session.
pub async fn serve(args: ServeArgs, mut shutdown: Shutdown) -> Result<Report> {
    let mut config = match &args.config {
        Some(p) => StationConfig::from_file(p)?,
        None => StationConfig {
            record_dir: Some(PathBuf::from("recordings")),
            ..StationConfig::default()
        },
    };
    if let Some(dir) = &args.record {
        config.record_dir = Some(dir.clone());
    }
    if args.no_record {
        config.record_dir = None;
    }
    let mut dashboard = crate::dashboard::DashboardConfig::from_table(config.dashboard.as_ref())
        .map_err(|e| anyhow::anyhow!("station config: {e}"))?;
    if let Some(bind) = args.http {
        dashboard.bind = bind;
    }
    let dashboard = dashboard.resolved();
    // What the airframe cannot fly with these settings, said once at start
    // (`keepsight params --check` prints the whole table).
    for f in crate::controller::feasible::check(&config.params, 0.0).findings {
        tracing::warn!(parameter = f.parameter, "parameters: {}", f.message);
    }
    // Every listener is capped: the process must be able to hold them all.
    let zenoh = config.zenoh.descriptors()?;
    let http = if args.headless {
        0
    } else {
        crate::dashboard::MAX_CONNECTIONS as u64
    };
    crate::shell::ensure_open_files(
        zenoh + http,
        &format!("Zenoh sessions and pending handshakes {zenoh}, dashboard connections {http}"),
    )?;
    let fleet = Fleet::new(1024, 1024);
    let station = Station::start(config, fleet.clone()).await?;
    let (stop_tx, mut stop_rx) = watch::channel(false);
    let http = (!args.headless).then(|| {
        let stopped = async move {
            let _ = stop_rx.wait_for(|s| *s).await;
        };
        tokio::spawn(crate::dashboard::serve(dashboard, fleet, station.operator(), stopped))
    });
    shutdown.wait().await;
    tracing::info!("shutting down");
    let _ = stop_tx.send(true);
    if let Some(h) = http {
        match h.await {
            Ok(Err(e)) => tracing::error!("dashboard: {e:#}"),
            Err(e) => tracing::error!("dashboard task: {e}"),
            Ok(Ok(())) => {}
        }
    }
    station.shutdown().await;
    Ok(Report::none())
}

/// `keepsight vehicle`: fly one simulated vehicle.
///
/// # Errors
/// Bad settings, a missing scenario or a Zenoh failure.
pub async fn vehicle(args: VehicleArgs, shutdown: Shutdown) -> Result<Report> {
    let mut v = VehicleConfig::new(&args.id, &args.scenario, &args.connect);
    v.speed = args.speed;
    v.seed = args.seed;
    v.prefix = args.prefix.clone();
    v.duration_s = args.duration;
    if let Some(path) = &args.config {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let f: VehicleFile = toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        if let Some(p) = f.prefix {
            v.prefix = p;
        }
        if let Some(mut z) = f.zenoh {
            if let Some(c) = &z.config_file {
                if c.is_relative() {
                    z.config_file = path.parent().map(|d| d.join(c));
                }
            }
            v.zenoh = z;
        }
    }
    let report = simulated::run(v, shutdown.receiver()).await?;
    if args.json {
        Report::json(&report)
    } else {
        Ok(Report::none().and_note(format_args!(
            "{}: {} frames, {} commands, {} answered, max range {:.1} m, RMSE(s2) {:.1} px, failsafe {} times",
            report.id,
            report.frames,
            report.commands,
            report.answered,
            report.max_range_m,
            report.rmse_s2_px,
            report.failsafe_entries
        )))
    }
}

/// `keepsight demo`.
///
/// # Errors
/// The station or a vehicle failing to start.
pub async fn demo(args: super::demo::DemoArgs, shutdown: Shutdown) -> Result<Report> {
    let json = args.json;
    let report = super::demo::run(args, shutdown).await?;
    if json {
        Report::json(&report)
    } else {
        let mut out = Report::none();
        for (id, v) in &report.vehicles {
            out = out.and_line(format_args!(
                "{id:6} {:22} frames {:6} commands {:6} RMSE(s2) {:7.1} px  max R {:6.1} m  outside {:5.1} %  switches {}",
                v.scenario,
                v.frames,
                v.commands,
                v.rmse_s2_px,
                v.max_range_m,
                100.0 * v.frac_outside,
                v.mode_switches
            ));
        }
        Ok(out.and_line(format_args!(
            "latency frame -> command: p50 {:.0} us, p99 {:.0} us",
            report.latency_us_p50, report.latency_us_p99
        )))
    }
}
