//! The process shell: the one place that builds the tokio runtime, sets up
//! logging (`tracing` on stderr, text or JSON lines), turns SIGINT/SIGTERM
//! into a [`Shutdown`] and prints what a command reports or the error that
//! stopped it. Commands are plain functions of their arguments: the ones on
//! the network are `async fn run(args, shutdown) -> Result<Report>` driven
//! by [`block_on`]; the computing ones (`sim`, `compare`, `export`, `bench
//! solver`, `params`) are `fn run(args) -> Result<Report>` and need no
//! runtime. `cli` parses the command line and hands each command here.
//! It also checks the process's open-file limit against what a long-running
//! command's connection caps may hold ([`ensure_open_files`]). Log lines
//! carry no terminal colour codes unless stderr is a terminal.

use crate::shutdown::Shutdown;
use anyhow::{Context, Result};
use std::future::Future;
use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

/// What a command leaves to print when it ends: text for stdout (the
/// result, e.g. one JSON object) and for stderr (notes for the person at
/// the terminal). The shell prints stderr first, then stdout.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
#[must_use]
pub struct Report {
    /// Written to stdout as is.
    pub stdout: String,
    /// Written to stderr as is.
    pub stderr: String,
}

impl Report {
    /// Nothing to print.
    pub fn none() -> Self {
        Self::default()
    }

    /// `line` and a newline on stdout.
    pub fn line(line: impl std::fmt::Display) -> Self {
        Self::default().and_line(line)
    }

    /// `value` as one JSON line on stdout.
    ///
    /// # Errors
    /// A value that does not serialise.
    pub fn json<T: serde::Serialize>(value: &T) -> Result<Self> {
        Ok(Self::line(serde_json::to_string(value)?))
    }

    /// This report with `text` appended to stdout (no newline added).
    pub fn and_text(mut self, text: impl AsRef<str>) -> Self {
        self.stdout.push_str(text.as_ref());
        self
    }

    /// This report with `line` and a newline appended to stdout.
    pub fn and_line(mut self, line: impl std::fmt::Display) -> Self {
        self.stdout.push_str(&format!("{line}\n"));
        self
    }

    /// This report with `line` and a newline appended to stderr.
    pub fn and_note(mut self, line: impl std::fmt::Display) -> Self {
        self.stderr.push_str(&format!("{line}\n"));
        self
    }

    /// Write the report: stderr, then stdout.
    ///
    /// # Errors
    /// A closed stdout or stderr.
    pub fn print(&self) -> std::io::Result<()> {
        if !self.stderr.is_empty() {
            let mut e = std::io::stderr().lock();
            e.write_all(self.stderr.as_bytes())?;
            e.flush()?;
        }
        if !self.stdout.is_empty() {
            let mut o = std::io::stdout().lock();
            o.write_all(self.stdout.as_bytes())?;
            o.flush()?;
        }
        Ok(())
    }
}

/// How long the runtime waits for blocking tasks once a command returned
/// (the onboard bridge's MAVLink receiver blocks in `recv()`; the process
/// exit ends it).
const RUNTIME_SHUTDOWN: Duration = Duration::from_millis(200);

/// Run an async command on a fresh multi-thread tokio runtime: `command`
/// gets the [`Shutdown`] that SIGINT or SIGTERM sets.
///
/// # Errors
/// The runtime failing to start, or whatever the command returns.
pub fn block_on<F, Fut>(command: F) -> Result<Report>
where
    F: FnOnce(Shutdown) -> Fut,
    Fut: Future<Output = Result<Report>>,
{
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let result = runtime.block_on(async move { command(Shutdown::on_signal()).await });
    runtime.shutdown_timeout(RUNTIME_SHUTDOWN);
    result
}

/// Print a command's outcome and choose the exit code: the report and 0,
/// or `error: ...` (the whole chain of causes) on stderr and 1.
pub fn finish(outcome: Result<Report>) -> ExitCode {
    let printed = outcome.and_then(|r| r.print().context("writing the report"));
    match printed {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The most Zenoh's session module may log: its debug output holds the
/// client's configuration, password included.
const SESSION_LOG_TARGET: &str = "zenoh::api::session";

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
/// `RUST_LOG` takes `target=level` directives, comma-separated (`info`,
/// `warn,keepsight=debug`); one that does not parse falls back to the
/// default.
pub fn init_tracing() {
    use tracing_subscriber::filter::{LevelFilter, Targets};
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let filter: Targets = std::env::var("RUST_LOG")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| {
            Targets::new()
                .with_default(LevelFilter::INFO)
                .with_target("zenoh", LevelFilter::ERROR)
        });
    // Zenoh's session logs its whole configuration at debug level, and a
    // client's configuration holds its password: never below info there,
    // whatever RUST_LOG asks for (the most specific target wins).
    let filter = filter.with_target(SESSION_LOG_TARGET, LevelFilter::INFO);
    // Colour codes only for a person at a terminal: in a journal, a file or
    // a pipe they are noise a reader has to strip (and can hide text).
    let layer = tracing_subscriber::fmt::layer()
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr);
    let registry = tracing_subscriber::registry().with(filter);
    let _ = match log_format() {
        LogFormat::Text => registry.with(layer).try_init(),
        LogFormat::Json => registry.with(layer.json()).try_init(),
    };
}

/// Descriptors kept beside the connection caps: the runtime, the
/// recording, the scenario and config files, pipes, the listeners.
pub const OPEN_FILES_RESERVE: u64 = 256;

/// The soft open-file limit a long-running command raises itself to, at
/// most (or to the hard limit, when that is lower).
pub const OPEN_FILES_TARGET: u64 = 65_536;

/// The process's open-file limit (`RLIMIT_NOFILE`, systemd's
/// `LimitNOFILE`) raised and checked against `need` descriptors (the
/// connection caps of the listeners, from `what`, plus
/// [`OPEN_FILES_RESERVE`]). The soft limit is raised towards the hard one
/// (up to [`OPEN_FILES_TARGET`]): Zenoh's TCP listener accepts every
/// connection before its own caps (`accept_pending`) close the surplus, so
/// a flood of idle connections holds a descriptor each for a moment, and a
/// shell's soft limit of 1024 is then exhausted ("Too many open files")
/// where the hard limit is not. A hard limit below `need` is an error
/// naming both, so the process stops at start. Returns the soft limit in
/// force.
///
/// # Errors
/// The hard limit is below what the caps may need.
pub fn ensure_open_files(need: u64, what: &str) -> Result<u64> {
    use rustix::process::{Resource, Rlimit, getrlimit, setrlimit};
    let need = need + OPEN_FILES_RESERVE;
    let limit = getrlimit(Resource::Nofile);
    let soft = limit.current.unwrap_or(u64::MAX);
    let hard = limit.maximum.unwrap_or(u64::MAX);
    let target = hard.min(OPEN_FILES_TARGET.max(need));
    let soft = if soft < target {
        let raised = Rlimit {
            current: Some(target),
            maximum: limit.maximum,
        };
        match setrlimit(Resource::Nofile, raised) {
            Ok(()) => {
                tracing::debug!(from = soft, to = target, "raised the open-file limit");
                target
            }
            Err(e) => {
                tracing::warn!(soft, target, "cannot raise the open-file limit: {e}");
                soft
            }
        }
    } else {
        soft
    };
    if soft >= need {
        return Ok(soft);
    }
    anyhow::bail!(
        "the open-file limit (RLIMIT_NOFILE, systemd LimitNOFILE) is {soft} (hard {hard}), below the {need} \
         descriptors the connection caps may hold ({what}, and {OPEN_FILES_RESERVE} in reserve): raise \
         LimitNOFILE or `ulimit -n`, or lower the caps"
    )
}

/// This process's CPU time (user + system), seconds (`/proc/self/stat`).
pub fn own_cpu_seconds() -> Option<f64> {
    cpu_seconds_at("/proc/self/stat")
}

/// Process `pid`'s CPU time (user + system) so far, seconds
/// (`/proc/<pid>/stat`); `None` when the process is gone.
pub fn cpu_seconds_of(pid: u32) -> Option<f64> {
    cpu_seconds_at(&format!("/proc/{pid}/stat"))
}

/// The CPU time (user + system) in a `/proc/<pid>/stat` file (Linux),
/// seconds; `None` elsewhere.
fn cpu_seconds_at(path: &str) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    // The fields after the command name, which is in parentheses.
    let rest = text.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on every Linux platform Rust supports.
    Some(ticks / 100.0)
}
