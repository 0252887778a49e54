//! The bench's child processes (the router, the stations, their stdout
//! lines) and the readers of the stations' `fleet` replies.

use super::*;
/// A child killed when dropped, with its stdout lines.
pub(super) struct Proc {
    pub(super) child: Child,
    pub(super) lines: Option<mpsc::Receiver<String>>,
}

pub(super) fn exe() -> Result<PathBuf> {
    std::env::current_exe().context("locating the keepsight binary")
}

/// Where children's stderr goes: `DIR/NAME.log` with `--log-dir`, else nowhere.
pub(super) fn stderr_for(log_dir: Option<&Path>, name: &str) -> Result<Stdio> {
    Ok(match log_dir {
        Some(d) => {
            let f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(d.join(format!("{name}.log")))
                .with_context(|| format!("opening {}/{name}.log", d.display()))?;
            Stdio::from(f)
        }
        None => Stdio::null(),
    })
}

pub(super) fn spawn(cmd: &mut Command, what: &str, piped: bool) -> Result<Proc> {
    cmd.env_remove("ZENOH_CONFIG").kill_on_drop(true).stdin(Stdio::piped());
    if piped {
        cmd.stdout(Stdio::piped());
    } else {
        cmd.stdout(Stdio::null());
    }
    let mut child = cmd.spawn().with_context(|| format!("starting {what}"))?;
    let lines = child.stdout.take().map(|out| {
        let (tx, rx) = mpsc::channel(64);
        tokio::spawn(async move {
            let mut r = BufReader::new(out).lines();
            while let Ok(Some(l)) = r.next_line().await {
                if tx.send(l).await.is_err() {
                    break;
                }
            }
        });
        rx
    });
    Ok(Proc { child, lines })
}

/// The next stdout line of `p` starting with `prefix`, within `limit`.
pub(super) async fn line_starting(p: &mut Proc, prefix: &str, limit: Duration, what: &str) -> Result<String> {
    let rx = p.lines.as_mut().context("no stdout")?;
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        match tokio::time::timeout_at(deadline, rx.recv()).await {
            Ok(Some(l)) if l.starts_with(prefix) => return Ok(l),
            Ok(Some(_)) => {}
            Ok(None) => bail!("{what} exited before printing `{prefix}`"),
            Err(_) => bail!("{what} printed no `{prefix}` within {limit:?}"),
        }
    }
}

/// Every station's fleet reply (a get on `PREFIX/fleet`, bounded), as JSON,
/// by station name.
pub(super) async fn fleet_replies(session: &zenoh::Session, keys: &Keys) -> BTreeMap<String, serde_json::Value> {
    let mut out = BTreeMap::new();
    // Every station answers on the same key: ask them all, keep every reply.
    let Ok(replies) = session
        .get(keys.fleet())
        .target(zenoh::query::QueryTarget::All)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(3))
        .await
    else {
        return out;
    };
    drain(&replies, Duration::from_secs(4), |s| {
        if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&s.payload().to_bytes())
            && let Some(name) = v["station"].as_str()
        {
            out.insert(name.to_owned(), v);
        }
    })
    .await;
    out
}

/// Hand every successful reply to `each`, until none comes within `wait`
/// (or 1000 replies: bounded in count and time).
pub(super) async fn drain(
    replies: &zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>,
    wait: Duration,
    mut each: impl FnMut(&zenoh::sample::Sample),
) {
    for _ in 0..1000 {
        match tokio::time::timeout(wait, replies.recv_async()).await {
            Ok(Ok(r)) => {
                if let Ok(s) = r.result() {
                    each(s);
                }
            }
            _ => break,
        }
    }
}

/// How many station liveliness tokens are up now.
pub(super) async fn stations_alive(session: &zenoh::Session, keys: &Keys) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let Ok(replies) = session
        .liveliness()
        .get(keys.all_stations())
        .timeout(Duration::from_secs(1))
        .await
    else {
        return out;
    };
    drain(&replies, Duration::from_millis(1500), |s| {
        if let Some(n) = keys.parse_station(s.key_expr().as_str()) {
            out.insert(n.to_owned());
        }
    })
    .await;
    out
}

/// Sum of a numeric field over a fleet reply's vehicles.
pub(super) fn sum_field(reply: &serde_json::Value, field: &str) -> u64 {
    reply["vehicles"]
        .as_array()
        .map_or(0, |vs| vs.iter().filter_map(|v| v[field].as_u64()).sum())
}

/// Every numeric field of `v`, nested keys joined with `.`.
pub(super) fn numeric_fields(prefix: &str, v: &serde_json::Value, out: &mut BTreeMap<String, f64>) {
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.insert(prefix.to_owned(), x);
            }
        }
        serde_json::Value::Bool(b) => {
            out.insert(prefix.to_owned(), f64::from(u8::from(*b)));
        }
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                numeric_fields(&key, x, out);
            }
        }
        _ => {}
    }
}

/// Vehicle id to owner, as each station names them.
pub(super) fn owners(replies: &BTreeMap<String, serde_json::Value>) -> BTreeMap<String, BTreeMap<String, String>> {
    replies
        .iter()
        .map(|(station, r)| {
            let m = r["vehicles"]
                .as_array()
                .map(|vs| {
                    vs.iter()
                        .filter_map(|v| Some((v["id"].as_str()?.to_owned(), v["owner"].as_str()?.to_owned())))
                        .collect()
                })
                .unwrap_or_default();
            (station.clone(), m)
        })
        .collect()
}

/// The station file of `name`.
pub(super) fn station_toml(name: &str, prefix: &str, endpoint: &str, max_vehicles: usize, method: &str) -> String {
    format!(
        "name = \"{name}\"\nprefix = \"{prefix}\"\nmethod = \"{method}\"\nmax_vehicles = {max_vehicles}\n\
         [zenoh]\nmode = \"client\"\nlisten = []\nconnect = [\"{endpoint}\"]\nmulticast_scouting = false\nuse_env = false\n"
    )
}

pub(super) fn spawn_station(file: &Path, name: &str, log_dir: Option<&Path>) -> Result<Proc> {
    let mut cmd = Command::new(exe()?);
    cmd.args(["serve", "--headless", "--no-record", "--config"])
        .arg(file)
        .stderr(stderr_for(log_dir, name)?);
    spawn(&mut cmd, &format!("station {name}"), false)
}

/// A temporary folder, removed when dropped.
pub(super) struct TempDir(pub(super) PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Sleep `s` seconds unless interrupted.
pub(super) async fn pause(s: f64, shutdown: &mut Shutdown) -> Result<()> {
    tokio::select! {
        () = tokio::time::sleep(Duration::from_secs_f64(s)) => Ok(()),
        () = shutdown.wait() => bail!("interrupted"),
    }
}

/// Write each station's file into `dir` and start it: the files and the
/// processes, by name.
pub(super) fn start_stations(
    names: &[String],
    dir: &Path,
    prefix: &str,
    endpoint: &str,
    args: &FleetArgs,
    log_dir: Option<&Path>,
) -> Result<(BTreeMap<String, PathBuf>, BTreeMap<String, Proc>)> {
    let mut files = BTreeMap::new();
    let mut procs: BTreeMap<String, Proc> = BTreeMap::new();
    for name in names {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(
            &file,
            station_toml(name, prefix, endpoint, args.max_vehicles, args.method.as_str()),
        )
        .with_context(|| format!("writing {}", file.display()))?;
        procs.insert(name.clone(), spawn_station(&file, name, log_dir)?);
        files.insert(name.clone(), file);
    }
    Ok((files, procs))
}

/// Wait until `k` stations are alive (100 polls at most, 0.2 s apart).
pub(super) async fn wait_for_stations(
    observer: &zenoh::Session,
    keys: &Keys,
    k: usize,
    shutdown: &mut Shutdown,
) -> Result<()> {
    for _ in 0..100 {
        if stations_alive(observer, keys).await.len() >= k {
            return Ok(());
        }
        pause(0.2, shutdown).await?;
    }
    bail!("the {k} stations did not all come up after 100 polls 0.2 s apart")
}
