//! The station's recording: an append-only log of every accepted message,
//! every published command and every control step, one JSON object per line,
//! read back by `keepsight replay`.
//!
//! It owns the on-disk format (documented in `docs/RECORDING.md`), file
//! rotation, the size cap and the flush policy: a background thread flushes
//! the buffer to the operating system at least once per
//! [`RecordConfig::flush_interval`], so a crash (even `kill -9`) loses at most
//! the last interval. It does not decide *what* is recorded (the station does)
//! and knows nothing of Zenoh or HTTP.

use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The schema string of every recording file's first line.
pub const SCHEMA: &str = "keepsight.record/1";

/// At most this many lines are read from one file (bounded memory).
pub const MAX_LINES: usize = 20_000_000;

/// The file name extension of recording files.
pub const EXTENSION: &str = "jsonl";

/// Errors of the recorder and the reader.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file or folder could not be created, written or read.
    #[error("recording {path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// An entry could not be encoded as JSON.
    #[error("recording entry could not be encoded: {0}")]
    Encode(#[from] serde_json::Error),
    /// A line (other than a torn last line) is not a valid entry.
    #[error("recording {path} line {line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The first line is not a header with schema [`SCHEMA`].
    #[error("recording {path}: first line is not a `{SCHEMA}` header ({message})")]
    Header {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A configuration value is out of range.
    #[error("record config: {field} {message}")]
    Config {
        /// The offending field.
        field: &'static str,
        /// What is wrong.
        message: &'static str,
    },
}

pub use crate::control::event::{EntryKind, Event};
use crate::control::replay::Timed;

/// One line of a recording: when, which vehicle, and the [`Event`]. On
/// disk: `{"seq": .., "t_rx": .., "id": .., "kind": .., "payload": ..}`,
/// the kind and the payload being the event's ([`Event::decode`] reads
/// them back, older shapes included).
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Sequence number within the recording session, from 0, without gaps.
    /// The recorder assigns it; the value given to [`Recorder::write`] is
    /// ignored.
    pub seq: u64,
    /// Station receive (or publish) time, seconds since the Unix epoch (UTC).
    pub t_rx: f64,
    /// Vehicle id (one key-expression chunk); empty for the station itself.
    pub id: String,
    /// What happened.
    pub event: Event,
}

impl Entry {
    /// An entry of `event` for vehicle `id`, received at `t_rx` (Unix seconds).
    pub fn new(id: &str, t_rx: f64, event: Event) -> Self {
        Self {
            seq: 0,
            t_rx,
            id: id.to_owned(),
            event,
        }
    }

    /// The event's kind.
    pub fn kind(&self) -> EntryKind {
        self.event.kind()
    }

    /// The entry as the replay reads it ([`crate::control::replay::commands`]).
    pub fn timed(&self) -> Timed<'_> {
        Timed {
            seq: self.seq,
            t_rx: self.t_rx,
            id: &self.id,
            event: &self.event,
        }
    }
}

impl Serialize for Entry {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut m = s.serialize_struct("Entry", 5)?;
        m.serialize_field("seq", &self.seq)?;
        m.serialize_field("t_rx", &self.t_rx)?;
        m.serialize_field("id", &self.id)?;
        m.serialize_field("kind", self.event.kind_str())?;
        m.serialize_field("payload", &self.event.payload())?;
        m.end()
    }
}

/// A line as it is on disk, before its payload is read as its kind's.
#[derive(Deserialize)]
struct Line {
    #[serde(default)]
    seq: u64,
    t_rx: f64,
    id: String,
    kind: String,
    payload: serde_json::Value,
}

impl<'de> Deserialize<'de> for Entry {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let line = Line::deserialize(d)?;
        let event = Event::decode(&line.kind, line.payload).map_err(serde::de::Error::custom)?;
        Ok(Self {
            seq: line.seq,
            t_rx: line.t_rx,
            id: line.id,
            event,
        })
    }
}

/// The first line of every recording file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// The session name, shared by all files of one recording.
    pub session: String,
    /// Index of this file within the session, from 1.
    pub part: u32,
    /// When the file was opened, Unix seconds.
    pub opened: f64,
}

/// Limits and flush policy of a [`Recorder`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecordConfig {
    /// A file is closed and a new one started once it reaches this size, bytes.
    /// Default 64 MiB.
    pub max_file_bytes: u64,
    /// The oldest recording files in the folder are deleted while all of them
    /// together exceed this size, bytes. Default 1 GiB.
    pub max_total_bytes: u64,
    /// The buffer is flushed to the operating system at least this often.
    /// Default 1 s; at most 1 s is accepted.
    pub flush_interval: Duration,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self {
            max_file_bytes: 64 << 20,
            max_total_bytes: 1 << 30,
            flush_interval: Duration::from_secs(1),
        }
    }
}

impl RecordConfig {
    fn validate(&self) -> Result<(), RecordError> {
        if self.max_file_bytes < 4096 {
            return Err(RecordError::Config {
                field: "max_file_bytes",
                message: "must be at least 4096",
            });
        }
        if self.max_total_bytes < self.max_file_bytes {
            return Err(RecordError::Config {
                field: "max_total_bytes",
                message: "must be at least max_file_bytes",
            });
        }
        if self.flush_interval.is_zero() || self.flush_interval > Duration::from_secs(1) {
            return Err(RecordError::Config {
                field: "flush_interval",
                message: "must be more than 0 and at most 1 s",
            });
        }
        Ok(())
    }
}

/// Seconds since the Unix epoch, now.
pub fn now_unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

struct Inner {
    dir: PathBuf,
    session: String,
    config: RecordConfig,
    part: u32,
    path: PathBuf,
    writer: BufWriter<File>,
    file_bytes: u64,
    seq: u64,
    dirty: bool,
    last_flush: Instant,
    /// The background flush is failing (logged once until it recovers).
    flush_failing: bool,
}

impl Inner {
    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RecordError + '_ {
        move |source| RecordError::Io {
            path: path.to_owned(),
            source,
        }
    }

    fn open_part(dir: &Path, session: &str, part: u32) -> Result<(PathBuf, BufWriter<File>, u64), RecordError> {
        let path = dir.join(format!("{session}.{part:06}.{EXTENSION}"));
        let mut options = OpenOptions::new();
        options.create_new(true).append(true);
        // A recording holds the mission: readable by its owner only.
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
        let file = options.open(&path).map_err(Self::io(&path))?;
        let mut writer = BufWriter::with_capacity(64 << 10, file);
        let header = Header {
            schema: SCHEMA.to_owned(),
            session: session.to_owned(),
            part,
            opened: now_unix_s(),
        };
        let mut line = serde_json::to_vec(&header)?;
        line.push(b'\n');
        writer.write_all(&line).map_err(Self::io(&path))?;
        writer.flush().map_err(Self::io(&path))?;
        Ok((path, writer, line.len() as u64))
    }

    fn write(&mut self, entry: &Entry) -> Result<u64, RecordError> {
        if self.flush_failing {
            // The background flush failed (a full disk): say so to the
            // writer until the buffer reaches the disk again.
            self.flush()?;
            self.flush_failing = false;
        }
        if self.file_bytes >= self.config.max_file_bytes {
            self.rotate()?;
        }
        let mut e = entry.clone();
        e.seq = self.seq;
        let mut line = serde_json::to_vec(&e)?;
        line.push(b'\n');
        self.writer.write_all(&line).map_err(Self::io(&self.path))?;
        self.file_bytes += line.len() as u64;
        self.seq += 1;
        self.dirty = true;
        if self.last_flush.elapsed() >= self.config.flush_interval {
            self.flush()?;
        }
        Ok(e.seq)
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush().map_err(Self::io(&self.path))?;
        self.dirty = false;
        self.last_flush = Instant::now();
        Ok(())
    }

    fn rotate(&mut self) -> Result<(), RecordError> {
        self.flush()?;
        self.writer.get_ref().sync_data().map_err(Self::io(&self.path))?;
        let (path, writer, bytes) = Self::open_part(&self.dir, &self.session, self.part + 1)?;
        self.part += 1;
        self.path = path;
        self.writer = writer;
        self.file_bytes = bytes;
        enforce_cap(&self.dir, self.config.max_total_bytes, &self.path)
    }
}

/// Create `dir` and its missing parents; a folder created here is
/// accessible to its owner only (an existing one is left as it is).
fn create_private_dir(dir: &Path) -> std::io::Result<()> {
    let mut builder = std::fs::DirBuilder::new();
    builder.recursive(true);
    #[cfg(unix)]
    std::os::unix::fs::DirBuilderExt::mode(&mut builder, 0o700);
    builder.create(dir)
}

/// Delete the oldest recording files in `dir` (never `keep`) while their total
/// size exceeds `cap` bytes.
fn enforce_cap(dir: &Path, cap: u64, keep: &Path) -> Result<(), RecordError> {
    let mut files = recording_files(dir)?;
    let mut sizes: Vec<u64> = files
        .iter()
        .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
        .collect();
    let mut total: u64 = sizes.iter().sum();
    // Names start with the session's start time, so name order is age order.
    while total > cap && !files.is_empty() {
        let oldest = files.remove(0);
        let size = sizes.remove(0);
        if oldest == keep {
            break;
        }
        std::fs::remove_file(&oldest).map_err(Inner::io(&oldest))?;
        tracing::info!(file = %oldest.display(), "recording size cap reached: oldest file deleted");
        total -= size;
    }
    Ok(())
}

/// Recording files (`*.jsonl`) in `dir`, sorted by name (oldest first).
///
/// # Errors
/// [`RecordError::Io`] if the folder cannot be listed.
pub fn recording_files(dir: &Path) -> Result<Vec<PathBuf>, RecordError> {
    let mut files = Vec::new();
    for item in std::fs::read_dir(dir).map_err(Inner::io(dir))? {
        let item = item.map_err(Inner::io(dir))?;
        let path = item.path();
        if path.is_file() && path.extension().is_some_and(|e| e == EXTENSION) {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// An open recording session: append-only, rotated, size-capped, and flushed
/// at least every [`RecordConfig::flush_interval`] by a background thread.
/// Share it behind an [`Arc`]; [`Recorder::write`] takes `&self`.
pub struct Recorder {
    inner: Arc<Mutex<Inner>>,
    stop: Option<mpsc::SyncSender<()>>,
    flusher: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let inner = lock(&self.inner);
        f.debug_struct("Recorder")
            .field("path", &inner.path)
            .field("seq", &inner.seq)
            .finish_non_exhaustive()
    }
}

fn lock(inner: &Mutex<Inner>) -> MutexGuard<'_, Inner> {
    // A panic mid-write leaves at worst a torn line, which the reader
    // tolerates at the end of a file; keep recording.
    inner.lock().unwrap_or_else(|e| e.into_inner())
}

impl Recorder {
    /// Start a new session in `dir` (created if missing). Files are named
    /// `keepsight-<unix ms>-<pid>-<n>.<part>.jsonl` (`n` counts the sessions
    /// this process opened).
    ///
    /// # Errors
    /// [`RecordError::Config`] for a bad `config`, [`RecordError::Io`] if the
    /// folder or the first file cannot be created.
    pub fn open(dir: &Path, config: RecordConfig) -> Result<Self, RecordError> {
        config.validate()?;
        create_private_dir(dir).map_err(Inner::io(dir))?;
        let ms = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis());
        static OPENED: AtomicU32 = AtomicU32::new(0);
        let n = OPENED.fetch_add(1, Ordering::Relaxed);
        let session = format!("keepsight-{ms:015}-{}-{n}", std::process::id());
        let (path, writer, bytes) = Inner::open_part(dir, &session, 1)?;
        enforce_cap(dir, config.max_total_bytes, &path)?;
        let interval = config.flush_interval;
        let inner = Arc::new(Mutex::new(Inner {
            dir: dir.to_owned(),
            session,
            config,
            part: 1,
            path,
            writer,
            file_bytes: bytes,
            seq: 0,
            dirty: false,
            last_flush: Instant::now(),
            flush_failing: false,
        }));
        let (stop, stopped) = mpsc::sync_channel::<()>(1);
        let shared = Arc::clone(&inner);
        let flusher = std::thread::Builder::new()
            .name("keepsight-record-flush".to_owned())
            .spawn(move || {
                // Ends on the stop message or when the recorder is gone.
                while let Err(RecvTimeoutError::Timeout) = stopped.recv_timeout(interval / 2) {
                    let mut g = lock(&shared);
                    if g.dirty {
                        let r = g.flush().and_then(|()| {
                            g.writer.get_ref().sync_data().map_err(|source| RecordError::Io {
                                path: g.path.clone(),
                                source,
                            })
                        });
                        // Logged when it starts failing and when it recovers,
                        // not at every attempt (a full disk stays full).
                        match (r, g.flush_failing) {
                            (Err(e), false) => {
                                tracing::warn!(error = %e, "recording flush failed; retrying quietly");
                                g.flush_failing = true;
                            }
                            (Ok(()), true) => {
                                tracing::info!("recording flushed again");
                                g.flush_failing = false;
                            }
                            _ => {}
                        }
                    }
                }
            })
            .map_err(Inner::io(dir))?;
        Ok(Self {
            inner,
            stop: Some(stop),
            flusher: Some(flusher),
        })
    }

    /// Append one entry; returns the sequence number it was given. This is a
    /// buffered append (a flush at most once per interval), cheap enough to
    /// call from async tasks.
    ///
    /// # Errors
    /// [`RecordError::Io`] if the file cannot be written or rotated.
    pub fn write(&self, entry: &Entry) -> Result<u64, RecordError> {
        lock(&self.inner).write(entry)
    }

    /// Flush the buffer to the operating system now.
    ///
    /// # Errors
    /// [`RecordError::Io`] if the flush fails.
    pub fn flush(&self) -> Result<(), RecordError> {
        lock(&self.inner).flush()
    }

    /// The file being written now.
    pub fn current_path(&self) -> PathBuf {
        lock(&self.inner).path.clone()
    }

    /// The session name (the common prefix of its files).
    pub fn session(&self) -> String {
        lock(&self.inner).session.clone()
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.try_send(());
        }
        if let Some(h) = self.flusher.take() {
            let _ = h.join();
        }
        let mut g = lock(&self.inner);
        if let Err(e) = g.flush() {
            tracing::warn!(error = %e, "recording final flush failed");
        }
    }
}

/// What [`read_file`] found in one file.
#[derive(Debug, Clone, PartialEq)]
pub struct FileContents {
    /// The header line.
    pub header: Header,
    /// The entries, in file order.
    pub entries: Vec<Entry>,
    /// Whether the last line was torn (cut short by a crash) and dropped.
    pub torn_tail: bool,
}

/// Read one recording file. A torn last line (no newline, or not valid JSON)
/// is dropped and reported in [`FileContents::torn_tail`]; a bad line
/// elsewhere is an error.
///
/// # Errors
/// [`RecordError::Io`], [`RecordError::Header`] or [`RecordError::Parse`].
pub fn read_file(path: &Path) -> Result<FileContents, RecordError> {
    let file = File::open(path).map_err(Inner::io(path))?;
    let mut reader = BufReader::new(file);
    let mut lines: Vec<(String, bool)> = Vec::new();
    loop {
        let mut buf = Vec::new();
        let n = reader.read_until(b'\n', &mut buf).map_err(Inner::io(path))?;
        if n == 0 {
            break;
        }
        let complete = buf.last() == Some(&b'\n');
        lines.push((String::from_utf8_lossy(&buf).trim_end().to_owned(), complete));
        if lines.len() > MAX_LINES {
            return Err(RecordError::Parse {
                path: path.to_owned(),
                line: lines.len(),
                message: format!("more than {MAX_LINES} lines in one file"),
            });
        }
    }
    let Some((first, _)) = lines.first() else {
        return Err(RecordError::Header {
            path: path.to_owned(),
            message: "the file is empty".to_owned(),
        });
    };
    let header: Header = serde_json::from_str(first).map_err(|e| RecordError::Header {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    if header.schema != SCHEMA {
        return Err(RecordError::Header {
            path: path.to_owned(),
            message: format!("schema is `{}`", header.schema),
        });
    }
    let last = lines.len() - 1;
    let mut entries = Vec::with_capacity(last);
    let mut torn_tail = false;
    for (i, (text, complete)) in lines.iter().enumerate().skip(1) {
        if text.is_empty() && *complete {
            continue;
        }
        match serde_json::from_str::<Entry>(text) {
            Ok(e) => entries.push(e),
            Err(_) if i == last => torn_tail = true,
            Err(e) => {
                return Err(RecordError::Parse {
                    path: path.to_owned(),
                    line: i + 1,
                    message: e.to_string(),
                });
            }
        }
    }
    Ok(FileContents {
        header,
        entries,
        torn_tail,
    })
}

/// Read a recording: one file, or every recording file in a folder (in name
/// order, so the parts of a session follow each other). A torn last line of
/// a file is dropped, and logged as a warning naming the file.
///
/// # Errors
/// As [`read_file`], for the first file that fails.
pub fn read_all(path: &Path) -> Result<Vec<Entry>, RecordError> {
    let (entries, torn) = read_all_noting_torn(path)?;
    for f in torn {
        tracing::warn!(file = %f.display(), "the last line of a recording file was torn (cut short by a crash): skipped");
    }
    Ok(entries)
}

/// As [`read_all`], returning also the files whose torn last line was
/// dropped (so a reader can say so).
///
/// # Errors
/// As [`read_file`], for the first file that fails.
pub fn read_all_noting_torn(path: &Path) -> Result<(Vec<Entry>, Vec<PathBuf>), RecordError> {
    let files = if path.is_dir() {
        recording_files(path)?
    } else {
        vec![path.to_owned()]
    };
    let mut entries = Vec::new();
    let mut torn = Vec::new();
    for f in &files {
        let c = read_file(f)?;
        if c.torn_tail {
            torn.push(f.clone());
        }
        entries.extend(c.entries);
    }
    Ok((entries, torn))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(i: u64) -> Entry {
        let r = crate::control::event::RejectedEvent {
            reason: "test".into(),
            n: i,
            counts: Default::default(),
        };
        Entry::new("uav1", i as f64, Event::Rejected(r))
    }

    /// The number [`entry`] wrote.
    fn n_of(e: &Entry) -> u64 {
        match &e.event {
            Event::Rejected(r) => r.n,
            other => panic!("not a test entry: {other:?}"),
        }
    }

    #[test]
    fn round_trip_rotation_and_torn_tail() {
        let dir = tempfile::tempdir().unwrap();
        let config = RecordConfig {
            max_file_bytes: 4096,
            max_total_bytes: 1 << 20,
            flush_interval: Duration::from_millis(200),
        };
        let rec = Recorder::open(dir.path(), config).unwrap();
        for i in 0..300 {
            assert_eq!(rec.write(&entry(i)).unwrap(), i);
        }
        let last = rec.current_path();
        drop(rec);
        let files = recording_files(dir.path()).unwrap();
        assert!(files.len() > 2, "rotation should have made several files: {files:?}");
        // Tear the last line of the last file.
        let mut text = std::fs::read_to_string(&last).unwrap();
        text.truncate(text.len() - 5);
        std::fs::write(&last, text).unwrap();
        let back = read_all(dir.path()).unwrap();
        assert_eq!(back.len(), 299);
        for (i, e) in back.iter().enumerate() {
            assert_eq!(e.seq, i as u64);
            assert_eq!(n_of(e), i as u64);
        }
        assert!(read_file(&last).unwrap().torn_tail);
        let (_, torn) = read_all_noting_torn(dir.path()).unwrap();
        assert_eq!(torn, vec![last.clone()], "the torn file is named");
    }

    #[test]
    fn size_cap_deletes_oldest_files() {
        let dir = tempfile::tempdir().unwrap();
        let config = RecordConfig {
            max_file_bytes: 4096,
            max_total_bytes: 3 * 4096,
            flush_interval: Duration::from_millis(200),
        };
        let rec = Recorder::open(dir.path(), config).unwrap();
        for i in 0..2000 {
            rec.write(&entry(i)).unwrap();
        }
        drop(rec);
        let files = recording_files(dir.path()).unwrap();
        let total: u64 = files.iter().map(|p| std::fs::metadata(p).unwrap().len()).sum();
        assert!(total <= 3 * 4096 + 4096, "total {total} over the cap");
        let back = read_all(dir.path()).unwrap();
        assert_eq!(back.last().unwrap().seq, 1999);
        // What survives is contiguous.
        for w in back.windows(2) {
            assert_eq!(w[1].seq, w[0].seq + 1);
        }
    }

    #[test]
    fn bad_middle_line_and_bad_header_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.jsonl");
        std::fs::write(&p, "{\"schema\":\"other\",\"session\":\"s\",\"part\":1,\"opened\":0}\n").unwrap();
        assert!(matches!(read_file(&p), Err(RecordError::Header { .. })));
        let h = serde_json::to_string(&Header {
            schema: SCHEMA.into(),
            session: "s".into(),
            part: 1,
            opened: 0.0,
        })
        .unwrap();
        let good = serde_json::to_string(&entry(1)).unwrap();
        std::fs::write(&p, format!("{h}\n{good}\nnot json\n{good}\n")).unwrap();
        let err = read_file(&p).unwrap_err().to_string();
        assert!(err.contains("line 3"), "{err}");
        let bad = RecordConfig {
            flush_interval: Duration::from_secs(5),
            ..RecordConfig::default()
        };
        let err = Recorder::open(dir.path(), bad).unwrap_err().to_string();
        assert!(err.contains("flush_interval"), "{err}");
    }

    #[cfg(unix)]
    #[test]
    fn recordings_are_readable_by_their_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("new");
        let r = Recorder::open(&sub, RecordConfig::default()).unwrap();
        r.write(&entry(0)).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&r.current_path()), 0o600);
        assert_eq!(mode(&sub), 0o700);
    }

    #[test]
    fn two_sessions_in_one_folder_do_not_collide() {
        let dir = tempfile::tempdir().unwrap();
        let a = Recorder::open(dir.path(), RecordConfig::default()).unwrap();
        let b = Recorder::open(dir.path(), RecordConfig::default()).unwrap();
        assert_ne!(a.session(), b.session());
        a.write(&entry(1)).unwrap();
        b.write(&entry(2)).unwrap();
        drop((a, b));
        assert_eq!(read_all(dir.path()).unwrap().len(), 2);
    }

    #[test]
    fn unknown_kinds_read_as_other_and_write_back_as_read() {
        let line = r#"{"seq":3,"t_rx":1.5,"id":"a","kind":"future_kind","payload":{"x":[1,2]}}"#;
        let e: Entry = serde_json::from_str(line).unwrap();
        assert_eq!(e.kind(), EntryKind::Other);
        assert_eq!(serde_json::to_string(&e).unwrap(), line);
    }

    /// A known kind whose payload is not of its shape is an error naming
    /// the kind, the line and the field.
    #[test]
    fn a_payload_not_of_its_kind_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.jsonl");
        let h = r#"{"schema":"keepsight.record/1","session":"s","part":1,"opened":0}"#;
        let bad = r#"{"seq":0,"t_rx":1.0,"id":"a","kind":"paused","payload":{"paused":"yes"}}"#;
        std::fs::write(&p, format!("{h}\n{bad}\n{bad}\n")).unwrap();
        let err = read_file(&p).unwrap_err().to_string();
        assert!(err.contains("line 2") && err.contains("`paused`"), "{err}");
    }
}
