//! The dashboard's outer guards: the `Host` check against DNS rebinding,
//! the security headers on every response, and a rate limit for the log
//! lines of the accept loop. It decides nothing about tokens (`auth` does).

use super::AppState;
use axum::extract::{Request, State};
use axum::http::{HeaderName, HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::time::{Duration, Instant};

/// The Content-Security-Policy of the API and of the UI: only the
/// dashboard's own files, no framing, no plugins.
pub const CSP: &str = "default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; \
                       object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

/// Whether a `Host` header value names this dashboard: an IP literal (with
/// or without a port), `localhost`, or one of `allowed` (lower case).
pub fn host_allowed(host: &str, allowed: &[String]) -> bool {
    let host = host.trim();
    let name = if let Some(rest) = host.strip_prefix('[') {
        // [v6]:port or [v6]
        return rest
            .split_once(']')
            .is_some_and(|(ip, _)| ip.parse::<std::net::Ipv6Addr>().is_ok());
    } else {
        host.rsplit_once(':')
            .filter(|(_, port)| port.bytes().all(|b| b.is_ascii_digit()))
            .map_or(host, |(h, _)| h)
    };
    if name.parse::<std::net::Ipv4Addr>().is_ok() {
        return true;
    }
    let name = name.to_ascii_lowercase();
    let name = name.trim_end_matches('.');
    name == "localhost" || allowed.iter().any(|a| a.trim_end_matches('.') == name)
}

/// Middleware: refuse (421) a request whose `Host` names another site. A
/// page from a DNS-rebinding attacker reaches the dashboard under the
/// attacker's name, so this keeps it from reading the fleet.
pub async fn check_host(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let host = request
        .headers()
        .get(header::HOST)
        .map(|h| h.to_str().unwrap_or("\u{fffd}"));
    match host {
        Some(h) if !host_allowed(h, &state.allowed_hosts) => {
            tracing::warn!(
                host = %crate::wire::printable(h),
                path = %request.uri().path(),
                "dashboard refused a request for another host name (add it to [dashboard] allowed_hosts if it is yours)"
            );
            (
                StatusCode::MISDIRECTED_REQUEST,
                axum::Json(serde_json::json!({
                    "error": "unknown Host: the dashboard answers to IP addresses, localhost and [dashboard] allowed_hosts"
                })),
            )
                .into_response()
        }
        _ => next.run(request).await,
    }
}

/// Middleware: the security headers of every response (a handler may set
/// its own Content-Security-Policy, which is kept).
pub async fn security_headers(request: Request, next: Next) -> Response {
    let mut response = next.run(request).await;
    let h = response.headers_mut();
    let set = [
        (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        (header::X_FRAME_OPTIONS, "DENY"),
        (header::REFERRER_POLICY, "no-referrer"),
        (HeaderName::from_static("cross-origin-resource-policy"), "same-origin"),
    ];
    for (name, value) in set {
        h.insert(name, HeaderValue::from_static(value));
    }
    if !h.contains_key(header::CONTENT_SECURITY_POLICY) {
        h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP));
    }
    response
}

/// Says when to log a repeated event: at the first, then at most once per
/// period, with the count since the last line.
#[derive(Debug)]
pub struct LogEvery {
    period: Duration,
    last: Option<Instant>,
    count: u64,
}

impl LogEvery {
    /// Log at most once per `period`.
    pub fn new(period: Duration) -> Self {
        Self {
            period,
            last: None,
            count: 0,
        }
    }

    /// One more event; `Some(n)` when it is time to log `n` events.
    pub fn tick(&mut self) -> Option<u64> {
        self.count += 1;
        if self.last.is_some_and(|t| t.elapsed() < self.period) {
            return None;
        }
        self.last = Some(Instant::now());
        Some(std::mem::take(&mut self.count))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_names_other_than_ours_are_refused() {
        let allowed = vec!["station.local".to_owned()];
        for ok in [
            "127.0.0.1:8080",
            "127.0.0.1",
            "10.1.2.3:80",
            "[::1]:8080",
            "[fe80::1]",
            "localhost:8080",
            "LOCALHOST",
            "station.local:8080",
            "Station.Local.",
        ] {
            assert!(host_allowed(ok, &allowed), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "evil.example",
            "127.0.0.1.evil.example",
            "[::1",
            "localhost.evil:80",
            "",
        ] {
            assert!(!host_allowed(bad, &allowed), "{bad}");
        }
    }

    #[test]
    fn log_every_counts_between_lines() {
        let mut l = LogEvery::new(Duration::from_secs(3600));
        assert_eq!(l.tick(), Some(1));
        assert_eq!(l.tick(), None);
        assert_eq!(l.tick(), None);
        l.last = Some(Instant::now() - Duration::from_secs(7200));
        assert_eq!(l.tick(), Some(3));
    }
}
