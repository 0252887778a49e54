//! How keepsight opens its Zenoh sessions: [`SessionParams`], a plain struct
//! with a safe [`Default`] (an embedded peer on `tcp/127.0.0.1:7447`,
//! multicast and gossip scouting off, so nothing leaks beyond the laptop).
//!
//! A Zenoh JSON5 config file (`config_file`, or the `ZENOH_CONFIG`
//! environment variable) replaces the built-in settings entirely: that is how
//! a deployment selects client mode against zenohd routers, other endpoints,
//! TLS or access control (see `deploy/`). This module owns session opening
//! only; it knows no keys and no messages.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The station's default listen endpoint.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// First wait before trying a lost connection again, milliseconds
/// (Zenoh's default is 1000).
pub const CONNECT_RETRY_INIT_MS: u64 = 250;

/// The largest message a session reassembles, bytes
/// (`transport/link/rx/max_message_size`): far above every keepsight
/// message (8 KiB on the vehicle topics; a `fleet` reply of 1000 vehicles is
/// under 1 MiB), far below Zenoh's default of 1 GiB.
pub const MAX_MESSAGE_BYTES: usize = 2 << 20;

/// Longest wait between connection attempts, milliseconds (Zenoh's default
/// is 4000): bounds how late a restarted station or router is found.
pub const CONNECT_RETRY_MAX_MS: u64 = 1000;

/// How long a connection to a listener may take to finish Zenoh's
/// handshake, milliseconds (`transport/unicast/accept_timeout`; Zenoh's
/// default is 10000): an idle TCP connection holds one of the pending
/// handshakes for at most this long. A handshake is two round trips (four
/// with a login): 2 s leaves room for a 250 ms radio round trip.
pub const ACCEPT_TIMEOUT_MS: u64 = 2000;

/// Handshakes a listener runs at once (`transport/unicast/accept_pending`,
/// Zenoh's default); a connection beyond them is closed at once, so idle
/// connections hold at most this many descriptors.
pub const ACCEPT_PENDING: usize = 100;

/// Sessions a listener keeps (`transport/unicast/max_sessions`, Zenoh's
/// default): one per vehicle, station or tool connected in peer mode, one
/// per router in client mode.
pub const MAX_SESSIONS: usize = 1000;

/// A problem opening a session.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// A setting cannot be applied to the Zenoh config.
    #[error("invalid zenoh setting `{key}`: {message}")]
    Config {
        /// The Zenoh config key, e.g. `listen/endpoints`.
        key: String,
        /// Zenoh's message.
        message: String,
    },
    /// The config file cannot be loaded.
    #[error("cannot load zenoh config {path}: {message}")]
    File {
        /// The file.
        path: String,
        /// Zenoh's message.
        message: String,
    },
    /// An endpoint names a link this build does not carry.
    #[error("zenoh endpoint `{endpoint}`: {message}")]
    Link {
        /// The endpoint, e.g. `quic/192.168.1.5:7447`.
        endpoint: String,
        /// Which links this build carries, and how to get the missing one.
        message: String,
    },
    /// Zenoh refused to open the session.
    #[error("cannot open zenoh session: {0}")]
    Open(String),
}

/// The Zenoh role of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SessionMode {
    /// A peer: talks directly to the peers it connects to or that connect to it.
    #[default]
    Peer,
    /// A client of routers (or of a peer that accepts it).
    Client,
    /// A router (used in tests as a stand-in for zenohd).
    Router,
}

impl SessionMode {
    fn as_str(self) -> &'static str {
        match self {
            SessionMode::Peer => "peer",
            SessionMode::Client => "client",
            SessionMode::Router => "router",
        }
    }
}

/// Session settings, as in the `[zenoh]` table of `config/station.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SessionParams {
    /// Peer, client or router.
    pub mode: SessionMode,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Multicast scouting (224.0.0.224:7446): off by default.
    pub multicast_scouting: bool,
    /// Gossip scouting: off by default.
    pub gossip_scouting: bool,
    /// Link lease, milliseconds: how soon a hung peer's tokens vanish
    /// (Zenoh's default is 10000).
    pub lease_ms: Option<u64>,
    /// A Zenoh JSON5 config file that replaces every setting above.
    pub config_file: Option<PathBuf>,
    /// Read `ZENOH_CONFIG` when `config_file` is unset (on by default;
    /// tests turn it off so a developer's environment cannot leak in).
    pub use_env: bool,
    /// Handshake deadline of an incoming connection, milliseconds
    /// ([`ACCEPT_TIMEOUT_MS`]).
    pub accept_timeout_ms: u64,
    /// Handshakes in progress at once ([`ACCEPT_PENDING`]).
    pub accept_pending: usize,
    /// Sessions kept at once ([`MAX_SESSIONS`]).
    pub max_sessions: usize,
}

impl Default for SessionParams {
    fn default() -> Self {
        Self {
            mode: SessionMode::Peer,
            listen: vec![DEFAULT_ENDPOINT.to_owned()],
            connect: Vec::new(),
            multicast_scouting: false,
            gossip_scouting: false,
            lease_ms: None,
            config_file: None,
            use_env: true,
            accept_timeout_ms: ACCEPT_TIMEOUT_MS,
            accept_pending: ACCEPT_PENDING,
            max_sessions: MAX_SESSIONS,
        }
    }
}

impl SessionParams {
    /// A peer that listens nowhere and connects to `endpoint`: how a
    /// simulated vehicle reaches the station.
    pub fn connecting_to(endpoint: &str) -> Self {
        Self {
            listen: Vec::new(),
            connect: vec![endpoint.to_owned()],
            use_env: false,
            ..Self::default()
        }
    }

    /// A peer listening on `endpoint` only, ignoring `ZENOH_CONFIG`.
    pub fn listening_on(endpoint: &str) -> Self {
        Self {
            listen: vec![endpoint.to_owned()],
            use_env: false,
            ..Self::default()
        }
    }

    fn file(&self) -> Option<PathBuf> {
        self.config_file.clone().or_else(|| {
            if self.use_env {
                std::env::var_os("ZENOH_CONFIG").map(PathBuf::from)
            } else {
                None
            }
        })
    }

    /// The Zenoh config these settings describe.
    ///
    /// # Errors
    /// [`SessionError::File`] or [`SessionError::Config`], naming the key.
    pub fn to_config(&self) -> Result<zenoh::Config, SessionError> {
        let c = self.unchecked_config()?;
        check_links(&c)?;
        Ok(c)
    }

    fn unchecked_config(&self) -> Result<zenoh::Config, SessionError> {
        if let Some(path) = self.file() {
            return zenoh::Config::from_file(&path).map_err(|e| SessionError::File {
                path: path.display().to_string(),
                message: e.to_string(),
            });
        }
        let mut c = zenoh::Config::default();
        let json = |v: &Vec<String>| serde_json::to_string(v).unwrap_or_else(|_| "[]".to_owned());
        let mut set = |key: &str, value: String| {
            c.insert_json5(key, &value).map_err(|e| SessionError::Config {
                key: key.to_owned(),
                message: e.to_string(),
            })
        };
        set("mode", format!("\"{}\"", self.mode.as_str()))?;
        set("listen/endpoints", json(&self.listen))?;
        set("connect/endpoints", json(&self.connect))?;
        set("scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        set("scouting/gossip/enabled", self.gossip_scouting.to_string())?;
        // Reconnect soon after losing the station or the router: Zenoh's
        // default backs off from 1 s to 4 s between attempts, so a
        // restarted station or router was found up to 4 s late.
        set(
            "connect/retry",
            format!(
                "{{\"period_init_ms\": {CONNECT_RETRY_INIT_MS}, \"period_max_ms\": {CONNECT_RETRY_MAX_MS}, \"period_increase_factor\": 2}}"
            ),
        )?;
        // Zenoh reassembles a fragmented message up to 1 GiB by default
        // before any check of ours runs: bound it (a larger message is
        // dropped by Zenoh, uncounted by keepsight; docs/RELIABILITY.md).
        set("transport/link/rx/max_message_size", MAX_MESSAGE_BYTES.to_string())?;
        // Bounded connections on the listener (Zenoh's own settings): idle
        // TCP connections hold at most `accept_pending` descriptors, each
        // for at most `accept_timeout_ms`; sessions are capped.
        set("transport/unicast/accept_timeout", self.accept_timeout_ms.to_string())?;
        set("transport/unicast/accept_pending", self.accept_pending.to_string())?;
        set("transport/unicast/max_sessions", self.max_sessions.to_string())?;
        if let Some(ms) = self.lease_ms {
            set("transport/link/tx/lease", ms.to_string())?;
        }
        Ok(c)
    }

    /// The descriptors a session of these settings may hold through its
    /// listeners at most: its sessions and its pending handshakes (read
    /// from the Zenoh config, so a config file's own caps count).
    ///
    /// # Errors
    /// As [`SessionParams::to_config`].
    pub fn descriptors(&self) -> Result<u64, SessionError> {
        let c = self.to_config()?;
        let read = |key: &str, default: usize| {
            c.get_json(key)
                .ok()
                .and_then(|v| v.trim().parse::<u64>().ok())
                .unwrap_or(default as u64)
        };
        Ok(read("transport/unicast/max_sessions", MAX_SESSIONS)
            + read("transport/unicast/accept_pending", ACCEPT_PENDING))
    }

    /// Open a session.
    ///
    /// # Errors
    /// As [`SessionParams::to_config`], or [`SessionError::Open`].
    pub async fn open(&self) -> Result<zenoh::Session, SessionError> {
        if self.file().is_none() {
            warn_exposed("this session", &self.listen);
        }
        let c = self.to_config()?;
        zenoh::open(c).await.map_err(|e| SessionError::Open(e.to_string()))
    }
}

/// The Zenoh links this build carries (Cargo.toml's `zenoh` features): TCP
/// and Unix sockets always, TLS with the `tls` feature. QUIC, UDP and
/// WebSocket are not built: no deployment here names them.
pub fn link_is_built(proto: &str) -> bool {
    matches!(proto, "tcp" | "unixsock-stream") || (proto == "tls" && cfg!(feature = "tls"))
}

/// Every listen and connect endpoint of `c` (a plain list or a per-role
/// map), refused with [`SessionError::Link`] where its link is not built.
/// Zenoh alone would refuse a listener only when it opens, and would retry a
/// connection it can never make without a word.
///
/// # Errors
/// [`SessionError::Link`], naming the first such endpoint.
pub fn check_links(c: &zenoh::Config) -> Result<(), SessionError> {
    fn strings<'a>(v: &'a serde_json::Value, out: &mut Vec<&'a str>) {
        match v {
            serde_json::Value::String(s) => out.push(s),
            serde_json::Value::Array(a) => a.iter().for_each(|v| strings(v, out)),
            serde_json::Value::Object(m) => m.values().for_each(|v| strings(v, out)),
            _ => {}
        }
    }
    for key in ["listen/endpoints", "connect/endpoints"] {
        let Some(value) = c
            .get_json(key)
            .ok()
            .and_then(|j| serde_json::from_str::<serde_json::Value>(&j).ok())
        else {
            continue;
        };
        let mut endpoints = Vec::new();
        strings(&value, &mut endpoints);
        for endpoint in endpoints {
            let proto = endpoint.split_once('/').map_or(endpoint, |(p, _)| p);
            if link_is_built(proto) {
                continue;
            }
            let message = if proto == "tls" {
                "this keepsight was built without TLS: build it with `cargo build --release --features tls`".to_owned()
            } else {
                format!(
                    "keepsight carries Zenoh's tcp, unixsock-stream and tls (`--features tls`) links, not `{proto}`"
                )
            };
            return Err(SessionError::Link {
                endpoint: endpoint.to_owned(),
                message,
            });
        }
    }
    Ok(())
}

/// Whether a Zenoh endpoint (`tcp/HOST:PORT`, `udp/...`, `tls/...`) listens
/// beyond this machine: any host that is not a loopback address or
/// `localhost` (`0.0.0.0` and `[::]` listen on every interface).
pub fn endpoint_is_exposed(endpoint: &str) -> bool {
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return false;
    };
    if !matches!(proto, "tcp" | "udp" | "tls" | "quic" | "ws") {
        return false; // unix sockets, serial, shared memory: local
    }
    let addr = rest.split(['#', '?']).next().unwrap_or(rest);
    let host = addr.rsplit_once(':').map_or(addr, |(h, _)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.eq_ignore_ascii_case("localhost") {
        return false;
    }
    host.parse::<std::net::IpAddr>().map_or(true, |ip| !ip.is_loopback())
}

/// Log a warning for each endpoint of `endpoints` that listens beyond this
/// machine, naming `who` listens.
pub fn warn_exposed<'a>(who: &str, endpoints: impl IntoIterator<Item = &'a String>) {
    for e in endpoints {
        if endpoint_is_exposed(e) {
            tracing::warn!(
                endpoint = %e,
                "{who} listens beyond this machine: any host that reaches it can join the Zenoh network \
                 (peer mode has no login: see docs/SECURITY.md and deploy/secure/)"
            );
        }
    }
}

/// A free TCP endpoint on loopback, `tcp/127.0.0.1:PORT`, for tests and the
/// demo's `--listen auto`. The port is free when chosen; another process
/// could take it before Zenoh binds it, so callers retry on failure.
pub fn free_loopback_endpoint() -> std::io::Result<String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(format!("tcp/127.0.0.1:{}", l.local_addr()?.port()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_beyond_loopback_are_told_apart() {
        for exposed in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "udp/192.168.1.5:7447",
            "tls/example.org:7447",
            "tcp/10.0.0.1:1",
        ] {
            assert!(endpoint_is_exposed(exposed), "{exposed}");
        }
        for local in [
            "tcp/127.0.0.1:7447",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "udp/127.0.0.2:9",
            "unixsock-stream//tmp/z.sock",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert!(!endpoint_is_exposed(local), "{local}");
        }
    }

    #[test]
    fn default_config_is_a_loopback_peer_without_scouting() {
        let p = SessionParams {
            use_env: false,
            ..SessionParams::default()
        };
        let c = p.to_config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert!(c.get_json("listen/endpoints").unwrap().contains("127.0.0.1:7447"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        let retry: serde_json::Value = serde_json::from_str(&c.get_json("connect/retry").unwrap()).unwrap();
        assert_eq!(retry["period_max_ms"], 1000, "{retry}");
        assert_eq!(c.get_json("transport/unicast/accept_timeout").unwrap(), "2000");
        assert_eq!(c.get_json("transport/unicast/accept_pending").unwrap(), "100");
        assert_eq!(p.descriptors().unwrap(), 1100);
    }

    #[test]
    fn endpoints_on_links_this_build_lacks_are_refused_by_name() {
        let with = |listen: &str, connect: &str| SessionParams {
            listen: vec![listen.to_owned()],
            connect: vec![connect.to_owned()],
            use_env: false,
            ..SessionParams::default()
        };
        assert!(
            with("tcp/127.0.0.1:7447", "unixsock-stream//tmp/z.sock")
                .to_config()
                .is_ok()
        );
        let e = with("tcp/127.0.0.1:7447", "quic/192.168.1.5:7447")
            .to_config()
            .unwrap_err()
            .to_string();
        assert!(e.contains("quic/192.168.1.5:7447") && e.contains("not `quic`"), "{e}");
        let tls = with("tls/127.0.0.1:7447", "tcp/127.0.0.1:7448").to_config();
        if cfg!(feature = "tls") {
            assert!(tls.is_ok(), "{:?}", tls.err());
        } else {
            let e = tls.unwrap_err().to_string();
            assert!(e.contains("tls/127.0.0.1:7447") && e.contains("--features tls"), "{e}");
        }
        // A config file's per-role map is read too.
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("z.json5");
        std::fs::write(
            &file,
            r#"{ mode: "client", connect: { endpoints: { client: ["udp/10.0.0.1:7447"] } } }"#,
        )
        .unwrap();
        let p = SessionParams {
            config_file: Some(file),
            ..SessionParams::default()
        };
        let e = p.to_config().unwrap_err().to_string();
        assert!(e.contains("udp/10.0.0.1:7447"), "{e}");
    }

    #[test]
    fn a_missing_config_file_is_named() {
        let p = SessionParams {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..SessionParams::default()
        };
        let e = p.to_config().unwrap_err().to_string();
        assert!(e.contains("/nonexistent/zenoh.json5"), "{e}");
    }
}
