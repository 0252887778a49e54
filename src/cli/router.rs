//! `keepsight router`: a Zenoh session in router mode, so a field team can
//! run the hub of `deploy/` without installing zenohd, and so tests can start
//! a router as a separate process (and kill it).
//!
//! It loads a Zenoh JSON5 config file (e.g. `deploy/secure/router.json5`,
//! with `transport/auth/usrpwd` and `access_control`), forces `mode =
//! "router"`, optionally replaces `listen/endpoints`, resolves a relative
//! `dictionary_file` against the config file's folder, prints the endpoints
//! it listens on (one `listening on ENDPOINT` line per endpoint, on stdout)
//! and runs until SIGINT/SIGTERM, then exits 0. It owns no keys and no
//! messages; routing and access control are Zenoh's.

use crate::session::DEFAULT_ENDPOINT;
use crate::shell::Report;
use crate::shutdown::Shutdown;
use anyhow::{Result, bail};
use std::io::Write;
use std::path::{Path, PathBuf};

/// `keepsight router` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct RouterArgs {
    /// A Zenoh JSON5 config (e.g. `deploy/secure/router.json5`). Without
    /// one: a router on loopback with scouting off.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Listen on this endpoint instead of the config's `listen/endpoints`
    /// (e.g. `tcp/127.0.0.1:7447`).
    #[arg(long)]
    pub listen: Option<String>,
}

/// The key of the usrpwd dictionary in a Zenoh config.
const DICTIONARY_KEY: &str = "transport/auth/usrpwd/dictionary_file";

fn set(c: &mut zenoh::Config, key: &str, value: &str) -> Result<()> {
    c.insert_json5(key, value)
        .map_err(|e| anyhow::anyhow!("invalid zenoh setting `{key}` = {value}: {e}"))
}

/// The router's Zenoh config: the file (or loopback defaults), in router
/// mode, with `listen` replacing its endpoints and a relative
/// `dictionary_file` made relative to the file's folder.
///
/// # Errors
/// The file cannot be loaded, a setting is refused by Zenoh (the message
/// names the key), or an endpoint names a link this build does not carry.
pub fn router_config(config: Option<&Path>, listen: Option<&str>) -> Result<zenoh::Config> {
    let mut c = match config {
        Some(path) => {
            let mut c = zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("cannot load zenoh config {}: {e}", path.display()))?;
            // A relative credentials file is relative to the config, not to
            // the working directory.
            if let Ok(json) = c.get_json(DICTIONARY_KEY) {
                if let Ok(Some(file)) = serde_json::from_str::<Option<String>>(&json) {
                    let mut p = PathBuf::from(&file);
                    if p.is_relative() {
                        p = path.parent().unwrap_or(Path::new(".")).join(p);
                        set(&mut c, DICTIONARY_KEY, &serde_json::to_string(&p)?)?;
                    }
                    warn_if_readable_by_others(&p);
                }
            }
            c
        }
        None => {
            let mut c = zenoh::Config::default();
            set(&mut c, "listen/endpoints", &serde_json::to_string(&[DEFAULT_ENDPOINT])?)?;
            set(&mut c, "scouting/multicast/enabled", "false")?;
            set(&mut c, "scouting/gossip/enabled", "false")?;
            set(
                &mut c,
                "transport/link/rx/max_message_size",
                &crate::session::MAX_MESSAGE_BYTES.to_string(),
            )?;
            // The listener's caps, as every keepsight session's.
            for (key, value) in [
                (
                    "transport/unicast/accept_timeout",
                    crate::session::ACCEPT_TIMEOUT_MS as usize,
                ),
                ("transport/unicast/accept_pending", crate::session::ACCEPT_PENDING),
                ("transport/unicast/max_sessions", crate::session::MAX_SESSIONS),
            ] {
                set(&mut c, key, &value.to_string())?;
            }
            c
        }
    };
    set(&mut c, "mode", "\"router\"")?;
    if let Some(endpoint) = listen {
        set(&mut c, "listen/endpoints", &serde_json::to_string(&[endpoint])?)?;
    }
    crate::session::check_links(&c)?;
    Ok(c)
}

/// Warn when the credentials file `path` can be read by other users.
fn warn_if_readable_by_others(path: &Path) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        if let Ok(m) = std::fs::metadata(path) {
            if m.permissions().mode() & 0o077 != 0 {
                tracing::warn!(
                    file = %path.display(),
                    mode = format!("{:o}", m.permissions().mode() & 0o777),
                    "the router's credentials file is readable by other users: chmod 600 it"
                );
            }
        }
    }
}

/// The endpoints a config listens on.
fn listen_endpoints(c: &zenoh::Config) -> Vec<String> {
    let Ok(json) = c.get_json("listen/endpoints") else {
        return Vec::new();
    };
    // Either a plain list or a per-role map ({router: [...], peer: [...]}).
    match serde_json::from_str::<serde_json::Value>(&json) {
        Ok(serde_json::Value::Array(v)) => v.iter().filter_map(|e| e.as_str().map(str::to_owned)).collect(),
        Ok(serde_json::Value::Object(m)) => m
            .get("router")
            .and_then(|v| v.as_array())
            .map(|v| v.iter().filter_map(|e| e.as_str().map(str::to_owned)).collect())
            .unwrap_or_default(),
        _ => Vec::new(),
    }
}

/// `keepsight router`: open the router session, print `listening on
/// ENDPOINT` per endpoint, run until `shutdown` (SIGINT/SIGTERM), close.
///
/// # Errors
/// A bad config or a failure to open the session (e.g. the port is taken).
pub async fn run(args: RouterArgs, mut shutdown: Shutdown) -> Result<Report> {
    let config = router_config(args.config.as_deref(), args.listen.as_deref())?;
    let endpoints = listen_endpoints(&config);
    crate::session::warn_exposed("the router", &endpoints);
    if endpoints.is_empty() {
        bail!("the router listens nowhere: set `listen/endpoints` or pass --listen");
    }
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("cannot open the router session: {e}"))?;
    {
        // Printed at once, not in the final report: a supervisor (or a
        // test) waits for these lines to know the router is up.
        let mut out = std::io::stdout().lock();
        for e in &endpoints {
            writeln!(out, "listening on {e}")?;
        }
        out.flush()?;
    }
    tracing::info!(zid = %session.zid(), "router up");
    shutdown.wait().await;
    tracing::info!("router shutting down");
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the router session: {e}"))?;
    Ok(Report::none())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listen_replaces_the_endpoints_and_mode_is_forced() {
        let c = router_config(None, Some("tcp/127.0.0.1:17999")).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(listen_endpoints(&c), vec!["tcp/127.0.0.1:17999".to_owned()]);
    }

    #[test]
    fn a_listen_endpoint_on_a_link_not_built_is_refused_by_name() {
        let e = router_config(None, Some("quic/127.0.0.1:17999"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("quic/127.0.0.1:17999") && e.contains("not `quic`"), "{e}");
    }

    #[test]
    fn a_relative_dictionary_is_resolved_against_the_config_folder() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("r.json5");
        std::fs::write(
            &f,
            r#"{ mode: "peer", transport: { auth: { usrpwd: { dictionary_file: "creds.txt" } } } }"#,
        )
        .unwrap();
        let c = router_config(Some(&f), None).unwrap();
        let d: String = serde_json::from_str(&c.get_json(DICTIONARY_KEY).unwrap()).unwrap();
        assert_eq!(PathBuf::from(d), dir.path().join("creds.txt"));
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
    }
}
