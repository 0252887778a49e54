//! The bus's subcommands (`serve`, `vehicle`, `demo`, `bench fleet`): their
//! arguments and the work behind them, so `cli.rs` only dispatches. Each
//! builds a tokio multi-thread runtime, logs with `tracing` to stderr, and
//! stops on SIGINT/SIGTERM.

use super::session::{DEFAULT_ENDPOINT, SessionParams};
use super::station::{Station, StationConfig};
use super::vehicle::{self, VehicleConfig};
use crate::telemetry::Fleet;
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
    #[arg(long, default_value = super::keys::DEFAULT_PREFIX)]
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

/// `keepsight bench` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum BenchCommand {
    /// N simulated vehicles at 16 Hz against one station: latency and share answered.
    Fleet(super::bench::FleetArgs),
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")
}

/// The most Zenoh's session module may log: its debug output holds the
/// client's configuration, password included.
const SESSION_LOG_CAP: &str = "zenoh::api::session=info";

/// The environment variable that selects the log format (`text` or `json`)
/// when `--log-format` is not given.
pub const LOG_FORMAT_ENV: &str = "KEEPSIGHT_LOG_FORMAT";

/// How log lines are written to stderr.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines (the default).
    #[default]
    Text,
    /// One JSON object per line (`timestamp`, `level`, `target`, `fields`,
    /// `span`s), for journald, Loki or any log shipper.
    Json,
}

impl std::str::FromStr for LogFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "text" | "" => Ok(Self::Text),
            "json" => Ok(Self::Json),
            other => Err(format!("{LOG_FORMAT_ENV} must be `text` or `json`, not `{other}`")),
        }
    }
}

static LOG_FORMAT: std::sync::OnceLock<LogFormat> = std::sync::OnceLock::new();

/// Choose the log format for this process (the `--log-format` flag); call
/// before [`init_tracing`]. The first call wins.
pub fn set_log_format(format: LogFormat) {
    let _ = LOG_FORMAT.set(format);
}

/// The log format: the flag, else [`LOG_FORMAT_ENV`], else text. A bad
/// value of the variable is named on stderr and text is used.
pub fn log_format() -> LogFormat {
    if let Some(f) = LOG_FORMAT.get() {
        return *f;
    }
    match std::env::var(LOG_FORMAT_ENV) {
        Err(_) => LogFormat::Text,
        Ok(v) => v.parse().unwrap_or_else(|e| {
            eprintln!("keepsight: {e}; logging as text");
            LogFormat::Text
        }),
    }
}

/// Log to stderr with `RUST_LOG` (default `info`), as text or JSON lines
/// ([`log_format`]).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=error"));
    // Zenoh's session logs its whole configuration at debug level, and a
    // client's configuration holds its password: never below info there,
    // whatever RUST_LOG asks for.
    let filter = match SESSION_LOG_CAP.parse() {
        Ok(cap) => filter.add_directive(cap),
        Err(_) => filter,
    };
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = match log_format() {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// `keepsight serve`: run the station until SIGINT/SIGTERM.
///
/// # Errors
/// A bad config file or a failure to open the session.
pub fn serve(args: ServeArgs) -> Result<()> {
    init_tracing();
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
    let mut dashboard = config.dashboard.clone();
    if let Some(bind) = args.http {
        dashboard.bind = bind;
    }
    let dashboard = dashboard.resolved();
    runtime()?.block_on(async move {
        let fleet = Fleet::new(1024, 1024);
        let station = Station::start(config, fleet.clone()).await?;
        let (stop_tx, mut stop_rx) = watch::channel(false);
        let http = (!args.headless).then(|| {
            let shutdown = async move {
                let _ = stop_rx.wait_for(|s| *s).await;
            };
            tokio::spawn(crate::dashboard::serve(dashboard, fleet, station.operator(), shutdown))
        });
        crate::shutdown::signal().await;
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
        Ok(())
    })
}

/// `keepsight vehicle`: fly one simulated vehicle.
///
/// # Errors
/// Bad settings, a missing scenario or a Zenoh failure.
pub fn vehicle(args: VehicleArgs) -> Result<()> {
    init_tracing();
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
    let report = runtime()?.block_on(async move {
        let (tx, rx) = watch::channel(false);
        tokio::spawn(async move {
            crate::shutdown::signal().await;
            let _ = tx.send(true);
        });
        vehicle::run(v, rx).await
    })?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        eprintln!(
            "{}: {} frames, {} commands, {} answered, max range {:.1} m, RMSE(s2) {:.1} px, failsafe {} times",
            report.id,
            report.frames,
            report.commands,
            report.answered,
            report.max_range_m,
            report.rmse_s2_px,
            report.failsafe_entries
        );
    }
    Ok(())
}

/// `keepsight demo`.
///
/// # Errors
/// The station or a vehicle failing to start.
pub fn demo(args: super::demo::DemoArgs) -> Result<()> {
    init_tracing();
    let json = args.json;
    let report = runtime()?.block_on(super::demo::run(args))?;
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        for (id, v) in &report.vehicles {
            println!(
                "{id:6} {:22} frames {:6} commands {:6} RMSE(s2) {:7.1} px  max R {:6.1} m  outside {:5.1} %  switches {}",
                v.scenario,
                v.frames,
                v.commands,
                v.rmse_s2_px,
                v.max_range_m,
                100.0 * v.frac_outside,
                v.mode_switches
            );
        }
        println!(
            "latency frame -> command: p50 {:.0} us, p99 {:.0} us",
            report.latency_us_p50, report.latency_us_p99
        );
    }
    Ok(())
}

/// `keepsight bench ...`.
///
/// # Errors
/// The benchmark failing to start.
pub fn bench(cmd: BenchCommand) -> Result<()> {
    init_tracing();
    match cmd {
        BenchCommand::Fleet(args) => {
            let json = args.json;
            let r = runtime()?.block_on(super::bench::run(args))?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "{} vehicles x {:.0} s ({} profile, {}): {} frames, {:.4} answered, latency p50 {:.0} us, p99 {:.0} us, max {:.0} us, station dropped {}",
                    r.vehicles,
                    r.duration_s,
                    r.profile,
                    r.method,
                    r.frames,
                    r.answered_frac,
                    r.latency_us_p50,
                    r.latency_us_p99,
                    r.latency_us_max,
                    r.station_dropped
                );
                if let Some(s) = &r.soak {
                    println!(
                        "soak: RSS start {} KiB, warm {} KiB, peak {} KiB, end {} KiB, growth after warm-up {} KiB ({:.1} KiB/min); unanswered {} (at station {}, withheld {}, after publish {})",
                        s.rss_start_kib,
                        s.rss_warm_kib,
                        s.rss_peak_kib,
                        s.rss_end_kib,
                        s.rss_growth_after_warmup_kib,
                        s.rss_slope_kib_per_min,
                        s.unanswered,
                        s.lost_at_station,
                        s.withheld,
                        s.lost_after_publish
                    );
                }
            }
            Ok(())
        }
    }
}
