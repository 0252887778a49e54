//! The dashboard's bounded tables of what it holds open: its connections
//! ([`Connections`], at most `MAX_CONNECTIONS`) and its live streams
//! ([`LiveStreams`], at most `MAX_LIVE_CLIENTS`). When a table is full a
//! newcomer takes the place of the one that has waited longest for nothing
//! (a connection with no request in progress; a live stream of a client
//! without the operator token), instead of being turned away, so sockets
//! that are opened and left idle cannot lock the operator out. It decides
//! nothing about tokens (`auth` does) and owns no socket: a holder is told
//! to let go through its [`Notify`].

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::Notify;

/// What the server and the handlers share about one connection.
#[derive(Debug)]
pub struct Connection {
    /// Requests in progress on it.
    busy: AtomicUsize,
    /// It carries a live stream (ended by [`LiveStreams`], not here).
    streaming: AtomicBool,
    /// When it last became idle (accepted, or its last response sent).
    idle_since: Mutex<Instant>,
    /// Told when the connection must close.
    pub close: Notify,
}

impl Connection {
    fn new(now: Instant) -> Self {
        Self {
            busy: AtomicUsize::new(0),
            streaming: AtomicBool::new(false),
            idle_since: Mutex::new(now),
            close: Notify::new(),
        }
    }

    /// A request starts on it.
    pub fn request_started(&self) {
        self.busy.fetch_add(1, Ordering::Relaxed);
    }

    /// A request's response is sent (its body may still stream).
    pub fn request_done(&self) {
        *self.idle_since.lock().unwrap_or_else(|e| e.into_inner()) = Instant::now();
        self.busy.fetch_sub(1, Ordering::Relaxed);
    }

    /// It carries a live stream from now on.
    pub fn set_streaming(&self) {
        self.streaming.store(true, Ordering::Relaxed);
    }

    /// Since when it waits for a request, if it does.
    fn idle(&self) -> Option<Instant> {
        let idle = self.busy.load(Ordering::Relaxed) == 0 && !self.streaming.load(Ordering::Relaxed);
        idle.then(|| *self.idle_since.lock().unwrap_or_else(|e| e.into_inner()))
    }
}

/// The open connections, at most `max`.
#[derive(Debug)]
pub struct Connections {
    max: usize,
    open: Mutex<Vec<(u64, Arc<Connection>)>>,
    next: std::sync::atomic::AtomicU64,
    evicted: std::sync::atomic::AtomicU64,
}

impl Connections {
    /// An empty table for at most `max` connections.
    pub fn new(max: usize) -> Self {
        Self {
            max,
            open: Mutex::new(Vec::new()),
            next: std::sync::atomic::AtomicU64::new(0),
            evicted: std::sync::atomic::AtomicU64::new(0),
        }
    }

    /// Room for a new connection: its id and state, after closing the one
    /// idle longest if the table is full; `None` when every connection is
    /// in a request or a stream (the newcomer is turned away).
    pub fn admit(&self) -> Option<(u64, Arc<Connection>)> {
        let now = Instant::now();
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if open.len() >= self.max {
            let (i, _) = open
                .iter()
                .enumerate()
                .filter_map(|(i, (_, c))| c.idle().map(|at| (i, at)))
                .min_by_key(|(_, at)| *at)?;
            let (_, c) = open.swap_remove(i);
            c.close.notify_one();
            self.evicted.fetch_add(1, Ordering::Relaxed);
        }
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let c = Arc::new(Connection::new(now));
        open.push((id, c.clone()));
        Some((id, c))
    }

    /// Connection `id` closed.
    pub fn closed(&self, id: u64) {
        self.open
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .retain(|(i, _)| *i != id);
    }

    /// Idle connections closed to make room, since the start.
    pub fn evicted(&self) -> u64 {
        self.evicted.load(Ordering::Relaxed)
    }
}

/// One live stream's place in [`LiveStreams`]; dropping it frees the place.
#[derive(Debug)]
pub struct LiveSlot {
    id: u64,
    table: Arc<LiveStreams>,
    /// Told when the stream must end (a newcomer took its place).
    pub ended: Arc<Notify>,
}

impl Drop for LiveSlot {
    fn drop(&mut self) {
        let mut open = self.table.open.lock().unwrap_or_else(|e| e.into_inner());
        open.retain(|s| s.id != self.id);
    }
}

#[derive(Debug)]
struct Stream {
    id: u64,
    opened: Instant,
    operator: bool,
    ended: Arc<Notify>,
}

/// The open live streams, at most `max`.
#[derive(Debug)]
pub struct LiveStreams {
    max: usize,
    open: Mutex<Vec<Stream>>,
    next: std::sync::atomic::AtomicU64,
}

impl LiveStreams {
    /// An empty table for at most `max` streams.
    pub fn new(max: usize) -> Arc<Self> {
        Arc::new(Self {
            max,
            open: Mutex::new(Vec::new()),
            next: std::sync::atomic::AtomicU64::new(0),
        })
    }

    /// A place for a new stream (`operator`: its client showed the
    /// operator token), after ending the oldest stream of a client without
    /// the token if the table is full; `None` when every stream is an
    /// operator's.
    pub fn open(self: &Arc<Self>, operator: bool) -> Option<LiveSlot> {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if open.len() >= self.max {
            let (i, _) = open
                .iter()
                .enumerate()
                .filter(|(_, s)| !s.operator)
                .min_by_key(|(_, s)| s.opened)?;
            let s = open.swap_remove(i);
            s.ended.notify_one();
        }
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let ended = Arc::new(Notify::new());
        open.push(Stream {
            id,
            opened: Instant::now(),
            operator,
            ended: ended.clone(),
        });
        Some(LiveSlot {
            id,
            table: self.clone(),
            ended,
        })
    }

    /// Streams open now.
    pub fn len(&self) -> usize {
        self.open.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Whether no stream is open.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_table_closes_the_connection_idle_longest_never_a_busy_one() {
        let t = Connections::new(3);
        let a = t.admit().unwrap();
        let b = t.admit().unwrap();
        let c = t.admit().unwrap();
        a.1.request_started();
        c.1.set_streaming();
        // b is the only idle one: it makes way.
        let d = t.admit().unwrap();
        assert_eq!(t.evicted(), 1);
        assert!(b.1.idle().is_some());
        // a is busy, c streams, d is idle: d goes next.
        let e = t.admit().unwrap();
        assert_eq!(t.evicted(), 2);
        assert!(d.1.idle().is_some());
        // Nothing idle: turned away.
        e.1.request_started();
        assert!(t.admit().is_none());
        assert_eq!(t.evicted(), 2);
        // a's response is sent: a is idle and makes way.
        a.1.request_done();
        assert!(t.admit().is_some());
        assert_eq!(t.evicted(), 3);
        // A closed connection frees its place without an eviction.
        t.closed(c.0);
        assert!(t.admit().is_some());
        assert_eq!(t.evicted(), 3);
    }

    #[tokio::test]
    async fn a_newcomer_ends_the_oldest_anonymous_stream_but_never_an_operators() {
        let t = LiveStreams::new(2);
        let op = t.open(true).unwrap();
        let anon = t.open(false).unwrap();
        let newer = t.open(false).unwrap();
        // The anonymous one was told to end; the operator's was not.
        tokio::time::timeout(std::time::Duration::from_secs(1), anon.ended.notified())
            .await
            .unwrap();
        drop(anon);
        assert_eq!(t.len(), 2);
        // An operator's newcomer also takes an anonymous stream's place.
        let _again = t.open(true).unwrap();
        tokio::time::timeout(std::time::Duration::from_secs(1), newer.ended.notified())
            .await
            .unwrap();
        drop(newer);
        // Two operators' streams: nobody else gets in.
        assert!(t.open(false).is_none() && t.open(true).is_none());
        drop(op);
        assert!(t.open(false).is_some());
    }
}
