//! `keepsight bench fleet --stations K`: the stations as separate
//! processes, the vehicles in another, so that what saturates is a station.
//!
//! The layout, all on loopback with scouting off:
//!
//! - one `keepsight router` process on a free port (the hub: killing a
//!   station never takes the network down with it);
//! - K `keepsight serve --headless --no-record` processes (this binary,
//!   `std::env::current_exe()`), each a Zenoh client of the router with its
//!   own station file in a temporary folder: names `st1` ... `stK`, the
//!   shared prefix, `max_vehicles` from `--max-vehicles`;
//! - one `keepsight bench vehicles` process ([`super::vehicles`]): every
//!   vehicle on one session, replaying a precomputed track through the real
//!   command gate.
//!
//! The run: the vehicles warm up (`--warmup`), then a measured window of
//! `--duration` seconds in which nothing is disturbed: each station's CPU
//! time (`utime + stime` of `/proc/<pid>/stat`) and its `frames` and
//! `commands` counters (the `fleet` queryable, summed over its vehicles)
//! are read at both ends. Then `--takeover-trials N` trials: kill -9 the
//! station that owns the most vehicles (the `owner` field of the fleet
//! replies), wait `--trial-gap` seconds, restart it with the same file,
//! wait `--settle` seconds. Everything is read back from the vehicles'
//! timelines of applied commands ([`StationsReport`]).
//!
//! A benchmark: it asserts nothing. Every wait is bounded; every child is
//! killed when the run ends, fails or is interrupted (`kill_on_drop`, and
//! the vehicles stop at the end of their stdin).

use super::fleet::FleetArgs;
use super::vehicles::{BenchVehicle, Percentiles, VehiclesReport, unix_now};
use crate::session::{SessionMode, SessionParams, free_loopback_endpoint};
use crate::shutdown::Shutdown;
use crate::wire::keys::Keys;
use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::mpsc;
mod procs;
mod report;

use procs::*;
pub use report::*;

/// What the steady phase measured: the vehicles' process (still running),
/// the fleet replies, the stations' and the vehicles' CPU seconds at its
/// start (`*0`) and end (`*1`), and its end (Unix seconds).
struct Steady {
    vehicles: Proc,
    replies0: BTreeMap<String, serde_json::Value>,
    replies1: BTreeMap<String, serde_json::Value>,
    cpu0: BTreeMap<String, Option<f64>>,
    cpu1: BTreeMap<String, Option<f64>>,
    vcpu0: Option<f64>,
    vcpu1: Option<f64>,
    steady_end: f64,
}

/// Start the vehicles' process and measure the stations over its steady
/// phase (between its `phase steady_start` and `phase steady_end` lines).
#[allow(clippy::too_many_arguments)] // the bench's running parts, each used
async fn steady_phase(
    args: &FleetArgs,
    endpoint: &str,
    prefix: &str,
    log_dir: Option<&Path>,
    observer: &zenoh::Session,
    keys: &Keys,
    procs: &mut BTreeMap<String, Proc>,
    shutdown: &mut Shutdown,
) -> Result<Steady> {
    let mut cmd = Command::new(exe()?);
    cmd.args(["bench", "vehicles", "--connect", endpoint, "--prefix", prefix])
        .args(["--vehicles", &args.vehicles.to_string()])
        .args(["--warmup", &args.warmup.to_string()])
        .args(["--steady", &args.duration.to_string()])
        .args(["--seed", &args.seed.to_string()])
        .args(["--max-seconds", "86400"])
        .stderr(stderr_for(log_dir, "vehicles")?);
    let mut vehicles = spawn(&mut cmd, "the vehicles", true)?;
    let vehicles_pid = vehicles.child.id();
    let start_limit = Duration::from_secs_f64(args.warmup + 60.0);
    tokio::select! {
        r = line_starting(&mut vehicles, "phase steady_start", start_limit, "the vehicles") => { r?; }
        () = shutdown.wait() => bail!("interrupted"),
    }
    let replies0 = fleet_replies(observer, keys).await;
    let cpu0: BTreeMap<String, Option<f64>> = procs
        .iter()
        .map(|(n, p)| (n.clone(), p.child.id().and_then(crate::shell::cpu_seconds_of)))
        .collect();
    let vcpu0 = vehicles_pid.and_then(crate::shell::cpu_seconds_of);
    let end_limit = Duration::from_secs_f64(args.duration + 60.0);
    let steady_end_line = tokio::select! {
        r = line_starting(&mut vehicles, "phase steady_end", end_limit, "the vehicles") => r?,
        () = shutdown.wait() => bail!("interrupted"),
    };
    let steady_end: f64 = steady_end_line
        .rsplit(' ')
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(unix_now);
    let cpu1: BTreeMap<String, Option<f64>> = procs
        .iter()
        .map(|(n, p)| (n.clone(), p.child.id().and_then(crate::shell::cpu_seconds_of)))
        .collect();
    let vcpu1 = vehicles_pid.and_then(crate::shell::cpu_seconds_of);
    let replies1 = fleet_replies(observer, keys).await;
    Ok(Steady {
        vehicles,
        replies0,
        replies1,
        cpu0,
        cpu1,
        vcpu0,
        vcpu1,
        steady_end,
    })
}

/// Ask the vehicles' process to stop (a `stop` line on its stdin) and read
/// the report it prints.
async fn stop_vehicles(mut vehicles: Proc, shutdown: &mut Shutdown) -> Result<VehiclesReport> {
    let mut stdin = vehicles.child.stdin.take();
    if let Some(s) = stdin.as_mut() {
        let _ = s.write_all(b"stop\n").await;
        let _ = s.flush().await;
    }
    drop(stdin);
    let json = tokio::select! {
        r = line_starting(&mut vehicles, "{", Duration::from_secs(60), "the vehicles") => r?,
        () = shutdown.wait() => bail!("interrupted"),
    };
    let _ = tokio::time::timeout(Duration::from_secs(10), vehicles.child.wait()).await;
    serde_json::from_str(&json).context("parsing the vehicles' report")
}

/// The bench's arguments, each within its stated range.
fn check_args(args: &FleetArgs, k: usize) -> Result<()> {
    anyhow::ensure!((1..=16).contains(&k), "--stations must be in [1, 16]");
    anyhow::ensure!((1..=5000).contains(&args.vehicles), "--vehicles must be in [1, 5000]");
    anyhow::ensure!(
        (1..=100_000).contains(&args.max_vehicles),
        "--max-vehicles must be in [1, 100000]"
    );
    anyhow::ensure!(args.takeover_trials <= 1000, "--takeover-trials must be at most 1000");
    anyhow::ensure!(!args.soak, "--soak is the in-process bench's: not with --stations");
    for (name, v, lo) in [
        ("--duration", args.duration, 0.5),
        ("--warmup", args.warmup, 0.0),
        ("--trial-gap", args.trial_gap, 0.2),
        ("--settle", args.settle, 0.5),
    ] {
        anyhow::ensure!(
            v.is_finite() && v >= lo && v <= 86_400.0,
            "{name} must be in [{lo}, 86400] s"
        );
    }
    anyhow::ensure!(args.trial_gap >= 0.2, "--trial-gap must be at least 0.2 s");
    Ok(())
}

/// Start a router on a free loopback port (retried: another process may
/// take the port): the process and its endpoint.
async fn start_router(log_dir: Option<&Path>) -> Result<(Proc, String)> {
    let mut router = None;
    for _ in 0..3 {
        let endpoint = free_loopback_endpoint().context("choosing a loopback port")?;
        let mut cmd = Command::new(exe()?);
        cmd.args(["router", "--listen", &endpoint])
            .stderr(stderr_for(log_dir, "router")?);
        let mut p = spawn(&mut cmd, "the router", true)?;
        if line_starting(&mut p, "listening on ", Duration::from_secs(20), "the router")
            .await
            .is_ok()
        {
            router = Some((p, endpoint));
            break;
        }
    }
    router.context("the router did not start on any of 3 free ports")
}

/// Each station's figures over the steady phase, from the fleet replies
/// and CPU times at its start (`*0`) and end (`*1`).
fn station_figures(
    names: &[String],
    replies0: &BTreeMap<String, serde_json::Value>,
    replies1: &BTreeMap<String, serde_json::Value>,
    cpu0: &BTreeMap<String, Option<f64>>,
    cpu1: &BTreeMap<String, Option<f64>>,
    owners1: &BTreeMap<String, BTreeMap<String, String>>,
    exited: &BTreeSet<String>,
) -> Vec<StationFigures> {
    let mut per_station = Vec::new();
    for name in names {
        let (r0, r1) = (replies0.get(name), replies1.get(name));
        let diff = |f: &str| match (r0, r1) {
            (Some(a), Some(b)) => sum_field(b, f).saturating_sub(sum_field(a, f)),
            (None, Some(b)) => sum_field(b, f),
            _ => 0,
        };
        let cpu = match (cpu0.get(name).copied().flatten(), cpu1.get(name).copied().flatten()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        };
        let (received, answered) = (diff("frames"), diff("commands"));
        let per = |n: u64| (n > 0).then(|| cpu / n as f64 * 1e6);
        let mut summary = BTreeMap::new();
        if let Some(r) = r1 {
            numeric_fields("", &r["summary"], &mut summary);
        }
        per_station.push(StationFigures {
            name: name.clone(),
            cpu_s: cpu,
            frames_received: received,
            frames_answered: answered,
            cpu_us_per_answered: per(answered),
            cpu_us_per_received: per(received),
            vehicles_known: r1.and_then(|r| r["vehicles"].as_array()).map_or(0, Vec::len),
            owned: owners1
                .get(name)
                .map_or(0, |m| m.values().filter(|o| *o == name).count()),
            summary,
            exited: exited.contains(name),
        });
    }
    per_station
}

/// One takeover trial: the station killed, when it was killed and
/// restarted, how long its token took to come back, when the trial settled
/// (Unix seconds).
struct Event {
    killed: String,
    kill: f64,
    restart: f64,
    token_s: f64,
    settled: f64,
}

/// What the takeover trials need of the running bench.
struct TrialSetup<'a> {
    names: &'a [String],
    files: &'a BTreeMap<String, PathBuf>,
    log_dir: Option<&'a Path>,
    observer: &'a zenoh::Session,
    keys: &'a Keys,
    gap_s: f64,
    settle_s: f64,
}

/// Run `count` takeover trials: each kills the station owning the most
/// vehicles (`owned_now`; ties rotate by trial), restarts it after the gap
/// and lets the fleet settle.
async fn takeover_trials(
    setup: &TrialSetup<'_>,
    procs: &mut BTreeMap<String, Proc>,
    mut owned_now: BTreeMap<String, usize>,
    count: usize,
    shutdown: &mut Shutdown,
) -> Result<Vec<Event>> {
    let mut events = Vec::new();
    for trial in 0..count {
        // The station owning the most vehicles (ties: rotate by trial).
        let max = owned_now.values().copied().max().unwrap_or(0);
        let candidates: Vec<&String> = setup.names.iter().filter(|n| owned_now.get(*n) == Some(&max)).collect();
        let victim = candidates[trial % candidates.len().max(1)].clone();
        let mut p = procs.remove(&victim).context("the victim's process")?;
        let kill = unix_now();
        p.child.start_kill().context("kill -9")?;
        let _ = tokio::time::timeout(Duration::from_secs(5), p.child.wait()).await;
        drop(p);
        pause(setup.gap_s, shutdown).await?;
        let restart = unix_now();
        procs.insert(
            victim.clone(),
            spawn_station(&setup.files[&victim], &victim, setup.log_dir)?,
        );
        let t0 = Instant::now();
        let mut token_s = f64::NAN;
        for _ in 0..100 {
            if stations_alive(setup.observer, setup.keys).await.contains(&victim) {
                token_s = t0.elapsed().as_secs_f64();
                break;
            }
            pause(0.1, shutdown).await?;
        }
        pause(setup.settle_s, shutdown).await?;
        let settled = unix_now();
        let replies = fleet_replies(setup.observer, setup.keys).await;
        let o = owners(&replies);
        owned_now = setup
            .names
            .iter()
            .map(|n| {
                (
                    n.clone(),
                    o.get(n).map_or(0, |m| m.values().filter(|x| *x == n).count()),
                )
            })
            .collect();
        events.push(Event {
            killed: victim,
            kill,
            restart,
            token_s,
            settled,
        });
    }
    Ok(events)
}

/// The trials as the vehicles saw them.
struct TrialAnalysis {
    trials: Vec<Trial>,
    takeovers_ms: Vec<f64>,
    not_taken_over: usize,
    failsafe_entries: usize,
}

/// Analyse each trial from the vehicles' reports: who was affected, taken
/// over (and how fast), moved at the kill and at the restart, the failsafe
/// entries. Times in the report are relative to `steady_end`.
fn analyse_trials(events: &[Event], vs: &[BenchVehicle], steady_end: f64) -> TrialAnalysis {
    let mut trials = Vec::new();
    let mut all_takeovers = Vec::new();
    let (mut not_taken_over, mut failsafe_in_trials) = (0, 0);
    for e in events {
        let mut times = Vec::new();
        let (mut affected, mut taken) = (0, 0);
        let (mut mk, mut mku, mut mr, mut mru) = (0, 0, 0, 0);
        for v in vs {
            let at_kill = station_at(v, e.kill);
            let at_restart = station_at(v, e.restart);
            let at_settled = station_at(v, e.settled);
            if at_kill == Some(e.killed.as_str()) {
                affected += 1;
                if let Some(ms) = takeover_ms(v, &e.killed, e.kill, e.restart) {
                    taken += 1;
                    times.push(ms);
                }
            }
            if at_kill != at_restart {
                mk += 1;
                if at_kill != Some(e.killed.as_str()) {
                    mku += 1;
                }
            }
            if at_restart != at_settled {
                mr += 1;
                if at_settled != Some(e.killed.as_str()) {
                    mru += 1;
                }
            }
        }
        let entries = |from: f64, to: f64| {
            vs.iter()
                .flat_map(|v| &v.failsafe_at)
                .filter(|t| **t >= from && **t < to)
                .count()
        };
        let fs = entries(e.kill, e.settled);
        not_taken_over += affected - taken;
        failsafe_in_trials += fs;
        all_takeovers.extend_from_slice(&times);
        trials.push(Trial {
            killed: e.killed.clone(),
            kill_at_s: e.kill - steady_end,
            affected,
            taken_over: taken,
            takeover_ms: Percentiles::of(&times),
            failsafe_entries: fs,
            failsafe_entries_before_restart: entries(e.kill, e.restart),
            moved_at_kill: mk,
            moved_at_kill_unexpected: mku,
            moved_at_restart: mr,
            moved_at_restart_unexpected: mru,
            restart_token_s: e.token_s,
        });
    }
    TrialAnalysis {
        trials,
        takeovers_ms: all_takeovers,
        not_taken_over,
        failsafe_entries: failsafe_in_trials,
    }
}

/// The station side of the steady phase: each station's figures, whether
/// the stations agree on every vehicle's owner, and how many vehicles none
/// of them owns.
struct Stations {
    per_station: Vec<StationFigures>,
    owners_agree: bool,
    vehicles_without_owner: usize,
}

/// What the stations said at the end of the steady phase (`steady`), the
/// ones whose process had exited (`exited`) among `names`.
fn stations_at_steady_end(names: &[String], steady: &Steady, exited: &BTreeSet<String>, vehicles: usize) -> Stations {
    let owners1 = owners(&steady.replies1);
    let per_station = station_figures(
        names,
        &steady.replies0,
        &steady.replies1,
        &steady.cpu0,
        &steady.cpu1,
        &owners1,
        exited,
    );
    let mut named: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    for m in owners1.values() {
        for (id, o) in m {
            named.entry(id.as_str()).or_default().insert(o.as_str());
        }
    }
    Stations {
        per_station,
        owners_agree: named.values().all(|s| s.len() == 1) && owners1.len() == names.len(),
        vehicles_without_owner: vehicles.saturating_sub(named.len()),
    }
}

/// The report of a run of `k` stations from what the vehicles flew (`report`), the
/// trials' kills and restarts (`events`), the stations' side and the
/// vehicles' CPU seconds at the steady phase's ends.
fn stations_report(
    args: &FleetArgs,
    k: usize,
    report: VehiclesReport,
    events: &[Event],
    stations: Stations,
    steady: (f64, Option<f64>, Option<f64>),
) -> StationsReport {
    let (steady_end, vcpu0, vcpu1) = steady;
    let vs = &report.per_vehicle;
    let frames: u64 = vs.iter().map(|v| v.steady_frames).sum();
    let answered: u64 = vs.iter().map(|v| v.steady_answered).sum();
    let in_window = |t: f64| t >= report.steady_from && t < report.steady_until;
    let failsafe_entries = vs
        .iter()
        .flat_map(|v| &v.failsafe_at)
        .filter(|t| in_window(**t))
        .count();
    let failsafe_total = vs.iter().map(|v| v.failsafe_at.len()).sum();
    let mut refused = BTreeMap::new();
    for v in vs {
        for (kind, n) in &v.refused {
            *refused.entry(kind.clone()).or_insert(0) += n;
        }
    }
    let analysis = analyse_trials(events, vs, steady_end);
    let changes: Vec<f64> = events.iter().flat_map(|e| [e.kill, e.restart]).collect();
    let vehicles_cpu_us_per_frame = match (vcpu0, vcpu1) {
        (Some(a), Some(b)) if frames > 0 => Some((b - a) / frames as f64 * 1e6),
        _ => None,
    };
    StationsReport {
        stations: k,
        vehicles: args.vehicles,
        max_vehicles: args.max_vehicles,
        method: args.method.as_str().to_owned(),
        profile: super::profile(),
        warmup_s: args.warmup,
        duration_s: args.duration,
        frames,
        answered,
        answered_frac: super::share(answered, frames),
        latency_ms: report.steady_latency_ms,
        age_ms: report.steady_age_ms,
        failsafe_entries,
        failsafe_entries_total: failsafe_total,
        refused,
        rejected_cmds: vs.iter().map(|v| v.rejected_cmds).sum(),
        per_station: stations.per_station,
        vehicles_cpu_us_per_frame,
        owners_agree: stations.owners_agree,
        vehicles_without_owner: stations.vehicles_without_owner,
        vehicles_never_answered: vs.iter().filter(|v| v.steady_answered == 0).count(),
        two_stations: two_stations(vs, &changes, args.settle),
        trials: analysis.trials,
        takeover_ms: Percentiles::of(&analysis.takeovers_ms),
        not_taken_over: analysis.not_taken_over,
        failsafe_entries_in_trials: analysis.failsafe_entries,
        trials_latency_ms: report.later_latency_ms,
        trials_age_ms: report.later_age_ms,
    }
}

/// Run the several-station benchmark.
///
/// # Errors
/// Bad arguments, a child that does not start, or an interruption.
pub async fn run(args: &FleetArgs, k: usize, mut shutdown: Shutdown) -> Result<StationsReport> {
    check_args(args, k)?;
    let prefix = format!("ksbench{}", std::process::id());
    let keys = Keys::new(&prefix)?;
    let dir = TempDir(std::env::temp_dir().join(format!("keepsight-bench-{}", std::process::id())));
    std::fs::create_dir_all(&dir.0).with_context(|| format!("creating {}", dir.0.display()))?;
    let log_dir = args.log_dir.as_deref();
    if let Some(d) = log_dir {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }

    let (router, endpoint) = start_router(log_dir).await?;
    let observer = SessionParams {
        mode: SessionMode::Client,
        listen: Vec::new(),
        connect: vec![endpoint.clone()],
        use_env: false,
        ..SessionParams::default()
    }
    .open()
    .await
    .context("opening the observer's session")?;

    let names: Vec<String> = (1..=k).map(|i| format!("st{i}")).collect();
    let (files, mut procs) = start_stations(&names, &dir.0, &prefix, &endpoint, args, log_dir)?;
    wait_for_stations(&observer, &keys, k, &mut shutdown).await?;

    let steady = steady_phase(
        args,
        &endpoint,
        &prefix,
        log_dir,
        &observer,
        &keys,
        &mut procs,
        &mut shutdown,
    )
    .await?;
    let mut exited = BTreeSet::new();
    for (n, p) in &mut procs {
        if matches!(p.child.try_wait(), Ok(Some(_))) {
            exited.insert(n.clone());
        }
    }
    let stations = stations_at_steady_end(&names, &steady, &exited, args.vehicles);

    let per_station_owned: BTreeMap<String, usize> =
        stations.per_station.iter().map(|s| (s.name.clone(), s.owned)).collect();
    let trial_setup = TrialSetup {
        names: &names,
        files: &files,
        log_dir,
        observer: &observer,
        keys: &keys,
        gap_s: args.trial_gap,
        settle_s: args.settle,
    };
    let events = takeover_trials(
        &trial_setup,
        &mut procs,
        per_station_owned,
        args.takeover_trials,
        &mut shutdown,
    )
    .await?;
    let Steady {
        vehicles,
        vcpu0,
        vcpu1,
        steady_end,
        ..
    } = steady;
    let report = stop_vehicles(vehicles, &mut shutdown).await?;
    let _ = observer.close().await;
    drop(procs);
    drop(router);
    Ok(stations_report(
        args,
        k,
        report,
        &events,
        stations,
        (steady_end, vcpu0, vcpu1),
    ))
}

fn opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_owned(), |v| format!("{v:.0}"))
}

/// `keepsight bench fleet --stations K`: run it; one JSON object or a table.
///
/// # Errors
/// As [`run`].
pub async fn command(args: FleetArgs, k: usize, shutdown: Shutdown) -> Result<crate::shell::Report> {
    let r = run(&args, k, shutdown).await?;
    if args.json {
        return crate::shell::Report::json(&r);
    }
    let p = |x: &Percentiles| format!("{:.1} / {:.1} / {:.1} / {:.1}", x.p50, x.p90, x.p99, x.max);
    let mut out = crate::shell::Report::line(format_args!(
        "{} stations, {} vehicles (max_vehicles {}), {:.0} s window ({} profile, {}): {} frames, {:.4} answered, failsafe entries {}",
        r.stations,
        r.vehicles,
        r.max_vehicles,
        r.duration_s,
        r.profile,
        r.method,
        r.frames,
        r.answered_frac,
        r.failsafe_entries
    ))
    .and_line(format_args!("latency ms p50/p90/p99/max: {}", p(&r.latency_ms)))
    .and_line(format_args!("command age ms p50/p90/p99/max: {}", p(&r.age_ms)))
    .and_line(format_args!(
        "{:8} {:>8} {:>9} {:>9} {:>11} {:>11} {:>6} {:>6}  summary",
        "station", "cpu s", "received", "answered", "us/answered", "us/received", "known", "owned"
    ));
    for s in &r.per_station {
        let mut summary: Vec<String> = s.summary.iter().map(|(k, v)| format!("{k}={v}")).collect();
        if s.exited {
            summary.insert(0, "EXITED".to_owned());
        }
        out = out.and_line(format_args!(
            "{:8} {:8.2} {:9} {:9} {:>11} {:>11} {:6} {:6}  {}",
            s.name,
            s.cpu_s,
            s.frames_received,
            s.frames_answered,
            opt(s.cpu_us_per_answered),
            opt(s.cpu_us_per_received),
            s.vehicles_known,
            s.owned,
            summary.join(" ")
        ));
    }
    out = out.and_line(format_args!(
        "owners agree: {}, without owner: {}, never answered: {}, vehicles process {} us/frame; refused {:?}",
        r.owners_agree,
        r.vehicles_without_owner,
        r.vehicles_never_answered,
        opt(r.vehicles_cpu_us_per_frame),
        r.refused
    ));
    let t = &r.two_stations;
    out = out.and_line(format_args!(
        "station switches {}, two stations within 1 s: {} ({} at kills/restarts, {} outside), back and forth within 1 s: {}",
        t.switches, t.within_1s, t.within_1s_at_changes, t.within_1s_outside_changes, t.flaps
    ));
    for (i, tr) in r.trials.iter().enumerate() {
        out = out.and_line(format_args!(
            "trial {:2}: kill {} ({} affected, {} taken over) takeover ms p50 {:.0} max {:.0}; failsafe {} ({} before the restart); moved at kill {} ({} unexpected), at restart {} ({} unexpected)",
            i + 1,
            tr.killed,
            tr.affected,
            tr.taken_over,
            tr.takeover_ms.p50,
            tr.takeover_ms.max,
            tr.failsafe_entries,
            tr.failsafe_entries_before_restart,
            tr.moved_at_kill,
            tr.moved_at_kill_unexpected,
            tr.moved_at_restart,
            tr.moved_at_restart_unexpected
        ));
    }
    if !r.trials.is_empty() {
        out = out.and_line(format_args!(
            "takeover ms p50/p90/p99/max over {} vehicles x trials: {}; not taken over {}; failsafe entries in trials {}",
            r.takeover_ms.n,
            p(&r.takeover_ms),
            r.not_taken_over,
            r.failsafe_entries_in_trials
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::vehicles::StationRun;

    fn vehicle(runs: &[(&str, f64, f64)]) -> BenchVehicle {
        BenchVehicle {
            id: "v0".into(),
            steady_frames: 0,
            steady_answered: 0,
            later_frames: 0,
            later_answered: 0,
            failsafe_at: Vec::new(),
            runs: runs
                .iter()
                .map(|(s, a, b)| StationRun {
                    station: (*s).into(),
                    first: *a,
                    last: *b,
                    commands: 1,
                })
                .collect(),
            refused: BTreeMap::new(),
            decisions: Vec::new(),
            rejected_cmds: 0,
        }
    }

    #[test]
    fn a_takeover_is_the_first_other_station_after_the_kill() {
        let v = vehicle(&[("st1", 0.0, 9.95), ("st2", 10.12, 14.0), ("st1", 14.3, 20.0)]);
        assert_eq!(station_at(&v, 10.0), Some("st1"));
        assert_eq!(station_at(&v, 12.0), Some("st2"));
        assert_eq!(station_at(&v, -1.0), None);
        let ms = takeover_ms(&v, "st1", 10.0, 12.0).unwrap();
        assert!((ms - 120.0).abs() < 1e-9, "{ms}");
        // Not taken over before the restart.
        assert_eq!(takeover_ms(&v, "st1", 10.0, 10.1), None);
    }

    #[test]
    fn switches_within_a_second_are_told_apart_at_changes_and_outside() {
        // A takeover at 10 s, the hand-back at the restart (14 s), and a
        // tug of war at 30 s that no change explains.
        let v = vehicle(&[
            ("st1", 0.0, 9.95),
            ("st2", 10.12, 14.0),
            ("st1", 14.3, 30.0),
            ("st2", 30.2, 30.4),
            ("st1", 32.0, 40.0),
        ]);
        let t = two_stations(&[v], &[10.0, 14.0], 2.0);
        assert_eq!(t.switches, 4);
        assert_eq!(t.within_1s, 3, "{t:?}");
        assert_eq!(t.within_1s_at_changes, 2, "{t:?}");
        assert_eq!(t.within_1s_outside_changes, 1, "{t:?}");
        // st1 -> st2 (0.4 s) -> st1 at 30-32 s: st1 left at 30.0, back at
        // 32.0, not within a second; a quicker return is a flap.
        assert_eq!(t.flaps, 0, "{t:?}");
        let v = vehicle(&[("st1", 0.0, 5.0), ("st2", 5.1, 5.3), ("st1", 5.5, 9.0)]);
        assert_eq!(two_stations(&[v], &[], 2.0).flaps, 1);
    }

    #[test]
    fn every_numeric_summary_field_is_kept_with_its_path() {
        let v = serde_json::json!({"refused_unknown": 3, "saturated": true, "queue": {"dropped_late": 7}, "last": "x"});
        let mut out = BTreeMap::new();
        numeric_fields("", &v, &mut out);
        assert_eq!(out.get("refused_unknown"), Some(&3.0));
        assert_eq!(out.get("saturated"), Some(&1.0));
        assert_eq!(out.get("queue.dropped_late"), Some(&7.0));
        assert_eq!(out.len(), 3);
    }
}
