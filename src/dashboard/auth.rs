//! The operator token: who may steer a vehicle, and, off loopback, who may
//! see the dashboard at all.
//!
//! It owns the token comparison and the refusal (401, logged with the path,
//! the peer and the reason, never the token). It must not log or echo a
//! presented or configured token, and it does not decide which routes are
//! operator actions (the handlers call [`operator`]).

use axum::extract::{ConnectInfo, FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{Html, IntoResponse, Response};
use std::net::SocketAddr;

use super::AppState;
use super::error::ApiError;

/// The cookie the web UI sets from its token field, accepted for `GET` only
/// (operator actions always need the `Authorization` header).
pub const COOKIE: &str = "keepsight_token";

/// The peer's address, when the server knows it (not in router tests).
#[derive(Debug, Clone, Copy)]
pub struct Peer(pub Option<SocketAddr>);

impl<S: Send + Sync> FromRequestParts<S> for Peer {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        Ok(Self(parts.extensions.get::<ConnectInfo<SocketAddr>>().map(|c| c.0)))
    }
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// No operator token is configured: operator actions are disabled.
    NotConfigured,
    /// The request carried no token.
    Missing,
    /// The request carried a token that does not match.
    Wrong,
}

impl Refusal {
    /// A message for logs and clients (no secret in it).
    pub fn message(self) -> &'static str {
        match self {
            Self::NotConfigured => {
                "operator actions are disabled: no operator token is configured (set KEEPSIGHT_TOKEN)"
            }
            Self::Missing => "operator token missing: send `Authorization: Bearer TOKEN`",
            Self::Wrong => "operator token wrong",
        }
    }
}

/// Equal in time independent of where the first difference lies.
fn same(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn bearer(headers: &HeaderMap) -> Option<&str> {
    let v = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = v.trim().split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

fn cookie(headers: &HeaderMap) -> Option<String> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == COOKIE)
        .map(|(_, v)| v.trim().to_owned())
}

/// Check the token presented in `headers` (and, if `allow_cookie`, the
/// [`COOKIE`]) against the configured one.
///
/// # Errors
/// The [`Refusal`].
pub fn check(state: &AppState, headers: &HeaderMap, allow_cookie: bool) -> Result<(), Refusal> {
    let Some(expected) = state.token.as_deref() else {
        return Err(Refusal::NotConfigured);
    };
    let presented = bearer(headers)
        .map(str::to_owned)
        .or_else(|| allow_cookie.then(|| cookie(headers)).flatten());
    match presented {
        None => Err(Refusal::Missing),
        Some(t) if t.is_empty() => Err(Refusal::Missing),
        Some(t) if same(t.as_bytes(), expected.as_bytes()) => Ok(()),
        Some(_) => Err(Refusal::Wrong),
    }
}

fn log_refusal(refusal: Refusal, path: &str, peer: Option<SocketAddr>) {
    let peer = peer.map_or_else(|| "unknown".to_owned(), |p| p.to_string());
    tracing::warn!(path, peer = %peer, reason = refusal.message(), "request refused");
}

/// Require the operator token for an operator action on `path`.
///
/// # Errors
/// A 401 [`ApiError`] naming the reason; the refusal is logged.
pub fn operator(state: &AppState, headers: &HeaderMap, path: &str, peer: Option<SocketAddr>) -> Result<(), ApiError> {
    check(state, headers, false).map_err(|r| {
        log_refusal(r, path, peer);
        ApiError::new(StatusCode::UNAUTHORIZED, r.message())
    })
}

const LOGIN_PAGE: &str = r#"<!doctype html><html lang="en"><head><meta charset="utf-8"><title>keepsight: token</title></head>
<body style="font-family:sans-serif;margin:3em"><h1>keepsight</h1>
<p>This dashboard is not on loopback: enter the operator token.</p>
<form id="f"><input id="t" type="password" autocomplete="current-password" aria-label="operator token"> <button>Open</button></form>
<script>document.getElementById('f').onsubmit=function(e){e.preventDefault();
sessionStorage.setItem('keepsight_token',document.getElementById('t').value);
document.cookie='keepsight_token='+encodeURIComponent(document.getElementById('t').value)+';path=/;SameSite=Strict';location.reload();};</script>
</body></html>"#;

/// Middleware: when the dashboard is bound off loopback, every request needs
/// the token (header, or the cookie for `GET`). A refused page request gets a
/// small form to enter it; a refused API request gets a JSON 401.
pub async fn require_token_everywhere(State(state): State<AppState>, request: Request, next: Next) -> Response {
    if !state.token_everywhere {
        return next.run(request).await;
    }
    let allow_cookie = matches!(*request.method(), Method::GET | Method::HEAD);
    match check(&state, request.headers(), allow_cookie) {
        Ok(()) => next.run(request).await,
        Err(r) => {
            let peer = request.extensions().get::<ConnectInfo<SocketAddr>>().map(|c| c.0);
            let path = request.uri().path().to_owned();
            log_refusal(r, &path, peer);
            if path.starts_with("/api") {
                ApiError::new(StatusCode::UNAUTHORIZED, r.message()).into_response()
            } else {
                // Its one inline script needs 'unsafe-inline'; nothing
                // else is served under this policy.
                (
                    StatusCode::UNAUTHORIZED,
                    [(
                        axum::http::header::CONTENT_SECURITY_POLICY,
                        "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; frame-ancestors 'none'",
                    )],
                    Html(LOGIN_PAGE),
                )
                    .into_response()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comparison_and_header_parsing() {
        assert!(same(b"abc", b"abc"));
        assert!(!same(b"abc", b"abd"));
        assert!(!same(b"abc", b"abcd"));
        let mut h = HeaderMap::new();
        h.insert(header::AUTHORIZATION, "Bearer  s3cret ".parse().unwrap());
        assert_eq!(bearer(&h), Some("s3cret"));
        h.insert(header::COOKIE, "a=1; keepsight_token=xyz".parse().unwrap());
        assert_eq!(cookie(&h).as_deref(), Some("xyz"));
    }
}
