//! The fleet benchmark (`keepsight bench fleet`): N simulated vehicles in
//! real time (16 Hz camera, 50 Hz state), each its own Zenoh session,
//! against one station in the same process, reporting the frame-to-command
//! latency measured at the vehicles and the share of frames answered.
//!
//! With `--soak` it is also the load test (`docs/RELIABILITY.md`):
//! it samples the process's resident memory (`VmRSS` of `/proc/self/status`)
//! every `--sample-every` seconds, reports its start, peak and end and its
//! growth after a memory warm-up, and accounts for every frame that was not
//! answered, stage by stage (see [`SoakReport`]).
//!
//! A benchmark, not a test: it asserts nothing. It owns no protocol logic.

use crate::controller::Method;
use crate::session::{SessionParams, free_loopback_endpoint};
use crate::station::{Station, StationConfig};
use crate::telemetry::Fleet;
use crate::vehicle::simulated::{self, VehicleConfig};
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
    /// Soak mode: sample the resident memory and account for every
    /// unanswered frame (the `soak` object of the report).
    #[arg(long)]
    pub soak: bool,
    /// Soak: seconds between two memory samples.
    #[arg(long, default_value_t = 5.0)]
    pub sample_every: f64,
    /// Soak: seconds after which memory counts as warmed up (sessions,
    /// queues, histories and allocator pools filled); the growth is measured
    /// from the first sample at or after it. Clamped to half the duration.
    #[arg(long, default_value_t = 60.0)]
    pub rss_warmup: f64,
    /// Run K stations as separate `keepsight serve` processes and the
    /// vehicles in another (`bench::stations`); without it, one station
    /// and the vehicles in this process.
    #[arg(long)]
    pub stations: Option<usize>,
    /// With `--stations`: every station's `max_vehicles`.
    #[arg(long, default_value_t = 1000)]
    pub max_vehicles: usize,
    /// With `--stations`: kill -9 the station owning the most vehicles this
    /// many times, restarting it after each.
    #[arg(long, alias = "kill-owner", default_value_t = 0)]
    pub takeover_trials: usize,
    /// With `--stations`: seconds from a kill to the restart.
    #[arg(long, default_value_t = 2.0)]
    pub trial_gap: f64,
    /// With `--stations`: seconds after a restart before the next trial;
    /// also the window after a kill or restart in which a change of
    /// station counts as part of it.
    #[arg(long, default_value_t = 3.0)]
    pub settle: f64,
    /// With `--stations`: write each child's stderr to `DIR/NAME.log`.
    #[arg(long)]
    pub log_dir: Option<std::path::PathBuf>,
}

impl FleetArgs {
    /// The defaults of `keepsight bench fleet` for `vehicles` over
    /// `duration` seconds (no soak).
    pub fn new(vehicles: usize, duration: f64) -> Self {
        Self {
            vehicles,
            duration,
            json: false,
            method: Method::Proposed,
            seed: 1,
            warmup: 2.0,
            soak: false,
            sample_every: 5.0,
            rss_warmup: 60.0,
            stations: None,
            max_vehicles: 1000,
            takeover_trials: 0,
            trial_gap: 2.0,
            settle: 3.0,
            log_dir: None,
        }
    }
}

/// One sample of the process's resident memory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RssSample {
    /// Wall seconds since the benchmark started.
    pub t_s: f64,
    /// `VmRSS`, KiB.
    pub rss_kib: u64,
}

/// What `--soak` adds to the report: memory and the fate of every frame.
///
/// Frame accounting, all vehicles, each stage a subset of the one before:
/// `frames` (sent by the vehicles) >= `station_accepted` (taken by the
/// station's controllers) >= `station_commands` (commands published) >=
/// `answered` (commands that reached their vehicle, matched by `seq`).
/// The differences are the documented drop policies of
/// `docs/RELIABILITY.md`: the station refuses frames it cannot use
/// (`station_rejected`, with reasons) or cannot queue (`station_dropped`);
/// a command is withheld while a vehicle's link is stale; a command still
/// in flight when its vehicle stops is never counted as answered.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoakReport {
    /// Seconds between memory samples.
    pub sample_every_s: f64,
    /// Memory warm-up actually used, seconds.
    pub rss_warmup_s: f64,
    /// First sample, KiB (sessions open, before the first frame).
    pub rss_start_kib: u64,
    /// First sample at or after the memory warm-up, KiB.
    pub rss_warm_kib: u64,
    /// Largest sample, KiB.
    pub rss_peak_kib: u64,
    /// Last sample before the vehicles stopped, KiB.
    pub rss_end_kib: u64,
    /// `rss_end_kib - rss_warm_kib`, KiB (negative: it shrank).
    pub rss_growth_after_warmup_kib: i64,
    /// Least-squares slope of the samples after the warm-up, KiB per minute.
    pub rss_slope_kib_per_min: f64,
    /// Bytes of latency samples the benchmark itself keeps to compute its
    /// percentiles (8 per answered frame after `warmup_s`, capacity
    /// rounding aside): part of the growth that is not the station's.
    pub latency_samples_bytes: u64,
    /// Every memory sample.
    pub rss_samples: Vec<RssSample>,
    /// Frames the station accepted into a controller (its `frames`).
    pub station_accepted: u64,
    /// Commands the station published (its `commands`).
    pub station_commands: u64,
    /// Commands the vehicles received, decoded and applied (the commands of
    /// the last frames, drained for 300 ms after the flight, count as
    /// answered but are not applied, so this may be below `answered`).
    pub vehicle_commands: u64,
    /// Commands the vehicles' decoders refused.
    pub vehicle_rejected_cmds: u64,
    /// `frames - answered`.
    pub unanswered: u64,
    /// `frames - station_accepted`: refused or dropped at the station.
    pub lost_at_station: u64,
    /// `station_accepted - station_commands`: stepped but not published
    /// (link stale).
    pub withheld: u64,
    /// `station_commands - answered` (saturating): published but not
    /// matched at the vehicle (in flight at stop, or lost in transport).
    pub lost_after_publish: u64,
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
    /// `--soak` only: memory and frame accounting.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub soak: Option<SoakReport>,
}

/// The resident set size of this process, KiB (`VmRSS` in
/// `/proc/self/status`); `None` where there is no such file (not Linux).
pub fn rss_kib() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_vm_rss(&text)
}

/// The `VmRSS` value of a `/proc/<pid>/status` text, KiB.
pub fn parse_vm_rss(status: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let mut words = line["VmRSS:".len()..].split_whitespace();
    let value: u64 = words.next()?.parse().ok()?;
    match words.next() {
        Some("kB") | None => Some(value),
        Some(_) => None,
    }
}

/// Least-squares slope of `samples` at or after `from_s`, KiB per minute; 0
/// with fewer than two.
fn slope_kib_per_min(samples: &[RssSample], from_s: f64) -> f64 {
    let pts: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.t_s >= from_s)
        .map(|s| (s.t_s / 60.0, s.rss_kib as f64))
        .collect();
    if pts.len() < 2 {
        return 0.0;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx > 0.0 { sxy / sxx } else { 0.0 }
}

/// Sample [`rss_kib`] every `every` seconds (the first at once) until `stop`
/// turns true.
async fn sample_rss(every: f64, mut stop: watch::Receiver<bool>) -> Vec<RssSample> {
    let start = std::time::Instant::now();
    let mut out = Vec::new();
    let mut tick = tokio::time::interval(std::time::Duration::from_secs_f64(every));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {
                if let Some(kib) = rss_kib() {
                    out.push(RssSample { t_s: start.elapsed().as_secs_f64(), rss_kib: kib });
                }
            }
            r = stop.changed() => {
                if r.is_err() || *stop.borrow() {
                    break;
                }
            }
        }
    }
    out
}

/// The arguments' bounds.
fn check_args(args: &FleetArgs) -> Result<()> {
    anyhow::ensure!((1..=2000).contains(&args.vehicles), "--vehicles must be in [1, 2000]");
    anyhow::ensure!(
        args.warmup.is_finite() && args.warmup >= 0.0 && args.warmup < args.duration,
        "--warmup must be in [0, --duration)"
    );
    anyhow::ensure!(
        args.duration.is_finite() && args.duration > 0.0 && args.duration <= 86_400.0,
        "--duration must be in (0, 86400] s"
    );
    if args.soak {
        anyhow::ensure!(
            args.sample_every.is_finite() && (0.05..=600.0).contains(&args.sample_every),
            "--sample-every must be in [0.05, 600] s"
        );
        anyhow::ensure!(
            args.rss_warmup.is_finite() && args.rss_warmup >= 0.0,
            "--rss-warmup must be finite and >= 0"
        );
    }
    Ok(())
}

/// What the vehicles counted, summed over them.
#[derive(Default)]
struct Flown {
    frames: u64,
    answered: u64,
    failsafe: u64,
    commands: u64,
    rejected_cmds: u64,
    latency_us: Vec<f64>,
}

/// The `--soak` figures of the memory `samples` and the frames' accounting
/// at the station (`accepted`, `commands`) and at the vehicles (`flown`).
fn soak_report(args: &FleetArgs, samples: Vec<RssSample>, accepted: u64, commands: u64, flown: &Flown) -> SoakReport {
    let rss_warmup_s = args.rss_warmup.min(args.duration / 2.0);
    let first = samples.first().map_or(0, |s| s.rss_kib);
    let warm = samples
        .iter()
        .find(|s| s.t_s >= rss_warmup_s)
        .map_or(first, |s| s.rss_kib);
    let end = samples.last().map_or(0, |s| s.rss_kib);
    SoakReport {
        sample_every_s: args.sample_every,
        rss_warmup_s,
        rss_start_kib: first,
        rss_warm_kib: warm,
        rss_peak_kib: samples.iter().map(|s| s.rss_kib).max().unwrap_or(0),
        rss_end_kib: end,
        rss_growth_after_warmup_kib: end as i64 - warm as i64,
        rss_slope_kib_per_min: slope_kib_per_min(&samples, rss_warmup_s),
        latency_samples_bytes: 8 * flown.latency_us.len() as u64,
        rss_samples: samples,
        station_accepted: accepted,
        station_commands: commands,
        vehicle_commands: flown.commands,
        vehicle_rejected_cmds: flown.rejected_cmds,
        unanswered: flown.frames.saturating_sub(flown.answered),
        lost_at_station: flown.frames.saturating_sub(accepted),
        withheld: accepted.saturating_sub(commands),
        lost_after_publish: commands.saturating_sub(flown.answered),
    }
}

/// Run the benchmark.
///
/// # Errors
/// Bad arguments, or the station or a vehicle failing to start.
pub async fn run(args: FleetArgs) -> Result<FleetReport> {
    check_args(&args)?;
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
    let (rss_stop_tx, rss_stop_rx) = watch::channel(false);
    let sampler = args
        .soak
        .then(|| tokio::spawn(sample_rss(args.sample_every, rss_stop_rx)));
    let mut tasks = Vec::new();
    for i in 0..args.vehicles {
        let scenario = crate::sim::scenario::fleet_scenario(i);
        let mut v = VehicleConfig::new(&format!("b{i}"), scenario, &endpoint);
        v.prefix = prefix.clone();
        v.seed = args.seed + i as u64;
        v.duration_s = Some(args.duration);
        v.latency_after_s = args.warmup;
        // Real cameras are not synchronised: spread the vehicles' frame
        // phases evenly over one 16 Hz period.
        v.start_delay_s = 0.0625 * i as f64 / args.vehicles as f64;
        tasks.push(tokio::spawn(simulated::run(v, stop_rx.clone())));
    }
    let results = futures::future::join_all(tasks).await;
    let _ = rss_stop_tx.send(true);
    let samples = match sampler {
        Some(h) => Some(h.await.context("the memory sampler panicked")?),
        None => None,
    };
    let _ = stop_tx.send(true);
    let dropped = station.dropped();
    let snapshot = fleet.snapshot();
    let rejected: u64 = snapshot.iter().map(|v| v.rejected).sum();
    let station_accepted: u64 = snapshot.iter().map(|v| v.frames).sum();
    let station_commands: u64 = snapshot.iter().map(|v| v.commands).sum();
    let reasons: std::collections::BTreeSet<String> =
        snapshot.iter().filter_map(|v| v.last_rejection.clone()).collect();
    station.shutdown().await;
    let mut flown = Flown::default();
    for r in results {
        let r = r.context("a vehicle task panicked")??;
        flown.frames += r.frames;
        flown.answered += r.answered;
        flown.failsafe += r.failsafe_entries;
        flown.commands += r.commands;
        flown.rejected_cmds += r.rejected_cmds;
        flown.latency_us.extend(r.latency_us);
    }
    let soak = samples.map(|samples| soak_report(&args, samples, station_accepted, station_commands, &flown));
    let (frames, answered, lat) = (flown.frames, flown.answered, &flown.latency_us);
    Ok(FleetReport {
        vehicles: args.vehicles,
        method: args.method.as_str().to_owned(),
        duration_s: args.duration,
        profile: super::profile(),
        frames,
        answered,
        answered_frac: super::share(answered, frames),
        warmup_s: args.warmup,
        latency_us_p50: crate::sim::metrics::quantile_of(lat, 0.5),
        latency_us_p99: crate::sim::metrics::quantile_of(lat, 0.99),
        latency_us_max: lat.iter().copied().fold(0.0, f64::max),
        station_dropped: dropped,
        station_rejected: rejected,
        rejection_reasons: reasons.into_iter().collect(),
        failsafe_entries: flown.failsafe,
        soak,
    })
}

/// `keepsight bench fleet` without `--stations`: run the benchmark; one
/// JSON object or the summary lines to print.
///
/// # Errors
/// As [`run`].
pub async fn command(args: FleetArgs) -> Result<crate::shell::Report> {
    let json = args.json;
    let r = run(args).await?;
    if json {
        return crate::shell::Report::json(&r);
    }
    let mut out = crate::shell::Report::line(format_args!(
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
    ));
    if let Some(s) = &r.soak {
        out = out.and_line(format_args!(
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
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vm_rss_is_read_in_kib() {
        let text = "Name:\tkeepsight\nVmPeak:\t  9000 kB\nVmRSS:\t   12345 kB\nThreads:\t4\n";
        assert_eq!(parse_vm_rss(text), Some(12345));
        assert_eq!(parse_vm_rss("VmRSS:\t12 MB\n"), None);
        assert_eq!(parse_vm_rss("Name: x\n"), None);
        assert!(rss_kib().is_some_and(|k| k > 0));
    }

    #[test]
    fn slope_of_a_line_is_its_gradient() {
        let s: Vec<RssSample> = (0..10u32)
            .map(|i| RssSample {
                t_s: 30.0 * f64::from(i),
                rss_kib: 1000 + 50 * u64::from(i),
            })
            .collect();
        // 50 KiB per 30 s = 100 KiB/min, from any start.
        assert!((slope_kib_per_min(&s, 0.0) - 100.0).abs() < 1e-9);
        assert!((slope_kib_per_min(&s, 100.0) - 100.0).abs() < 1e-9);
        assert_eq!(slope_kib_per_min(&s, 1e6), 0.0);
    }
}
