//! Loopback networking for tests: free ports, a key prefix no other test
//! uses, client-mode sessions of a router, and plain HTTP GETs. Everything
//! binds 127.0.0.1; scouting stays off (`SessionParams`' defaults).

use keepsight::session::{SessionMode, SessionParams};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

static PREFIX_COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A prefix no other test uses.
pub fn unique_prefix(tag: &str) -> String {
    format!(
        "kstest{}/{tag}{}",
        std::process::id(),
        PREFIX_COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

/// A free loopback TCP port (bound, then released).
pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A free loopback TCP address, `127.0.0.1:PORT`.
pub fn free_tcp_addr() -> String {
    format!("127.0.0.1:{}", free_tcp_port())
}

/// A free loopback UDP port (bound, then released).
pub fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

/// A session in client mode of the router at `endpoint`.
pub fn client_of(endpoint: &str) -> SessionParams {
    SessionParams {
        mode: SessionMode::Client,
        listen: Vec::new(),
        connect: vec![endpoint.to_owned()],
        lease_ms: Some(2000),
        use_env: false,
        ..SessionParams::default()
    }
}

/// `GET path` on `addr` over a fresh connection (bounded: 2 s to
/// connect, 5 s to read): (status, body); `None` when not reachable.
pub async fn http_get(addr: SocketAddr, path: &str) -> Option<(u16, String)> {
    http_request(addr, "GET", path, None, "").await
}

/// `method path` on `addr` with an optional bearer `token` and a JSON
/// `body`, over a fresh connection (bounded as [`http_get`]).
pub async fn http_request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &str,
) -> Option<(u16, String)> {
    let mut s = tokio::time::timeout(Duration::from_secs(2), tokio::net::TcpStream::connect(addr))
        .await
        .ok()?
        .ok()?;
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).await.ok()?;
    let mut buf = Vec::new();
    tokio::time::timeout(Duration::from_secs(5), s.read_to_end(&mut buf))
        .await
        .ok()?
        .ok()?;
    let text = String::from_utf8_lossy(&buf).into_owned();
    let status = text.split(' ').nth(1)?.parse().ok()?;
    let body = text.split_once("\r\n\r\n")?.1.to_owned();
    Some((status, body))
}

/// A dashboard server in a test: where it listens, and the sender that
/// stops it (gracefully) and the task to await after.
pub struct Served {
    /// Its loopback address.
    pub addr: SocketAddr,
    /// Send (or drop) to stop it.
    pub stop: tokio::sync::oneshot::Sender<()>,
    /// The server task.
    pub task: tokio::task::JoinHandle<Result<(), keepsight::dashboard::DashboardError>>,
}

/// What stopping a [`Served`] gave: the server's own result, unless its
/// task failed or it did not stop within the limit.
pub type Stopped = Result<
    Result<Result<(), keepsight::dashboard::DashboardError>, tokio::task::JoinError>,
    tokio::time::error::Elapsed,
>;

impl Served {
    /// Ask the server to stop gracefully and wait for it, at most `limit`.
    /// Panics if the server was already gone.
    pub async fn shut_down(self, limit: Duration) -> Stopped {
        self.stop
            .send(())
            .expect("the dashboard server ended before it was asked to stop");
        tokio::time::timeout(limit, self.task).await
    }
}

/// Serve the dashboard of `state` on a free loopback port until
/// [`Served::stop`] fires.
pub async fn serve_dashboard(state: keepsight::dashboard::AppState) -> Served {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(keepsight::dashboard::serve_listener(listener, state, async move {
        let _ = stop_rx.await;
    }));
    Served { addr, stop, task }
}
