//! The web UI's files, embedded in the binary: ours from `web/app/`, and
//! uPlot's distribution files from `web/node_modules/uplot/dist/` (installed
//! from npm by `build.rs`), served under `/vendor/uplot/`.
//!
//! It owns the mapping from URL paths to embedded files and their headers.
//! It must not serve anything outside those two folders.

use axum::http::{HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use rust_embed::RustEmbed;

/// The dashboard's own HTML, JS and CSS.
#[derive(RustEmbed)]
#[folder = "web/app/"]
struct Ui;

/// uPlot's `dist/` folder (MIT licence), from npm.
#[derive(RustEmbed)]
#[folder = "web/node_modules/uplot/dist/"]
struct Uplot;

/// The URL prefix of uPlot's files.
pub const VENDOR_PREFIX: &str = "vendor/uplot/";

/// The embedded file for a URL path (without the leading `/`), if any.
pub fn lookup(path: &str) -> Option<(std::borrow::Cow<'static, [u8]>, String)> {
    let path = if path.is_empty() { "index.html" } else { path };
    let file = match path.strip_prefix(VENDOR_PREFIX) {
        Some(rest) => Uplot::get(rest)?,
        None => Ui::get(path)?,
    };
    let mime = mime_guess::from_path(path).first_or_octet_stream().to_string();
    Some((file.data, mime))
}

/// Serve an embedded file, or 404.
pub async fn asset(uri: Uri) -> Response {
    let path = uri.path().trim_start_matches('/');
    let Some((data, mime)) = lookup(path) else {
        return (StatusCode::NOT_FOUND, "not found").into_response();
    };
    let mut response = (StatusCode::OK, data.into_owned()).into_response();
    let headers = response.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&mime) {
        headers.insert(header::CONTENT_TYPE, v);
    }
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    // nosniff and the Content-Security-Policy come with every response
    // (`guard::security_headers`).
    response
}
