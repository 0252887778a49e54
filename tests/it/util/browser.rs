//! A real headless Chromium driven over WebDriver (fantoccini), for the
//! dashboard tests that judge what a person sees. Callers check
//! `skip::without_browser` first.

use super::process::Kid;
use super::skip::{CHROMEDRIVER, CHROMIUM};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Start chromedriver and open a headless Chromium session.
pub async fn browser() -> (Kid, fantoccini::Client, tempfile::TempDir) {
    if let Some(missing) = super::skip::missing_browser() {
        panic!("the browser is missing: {missing}");
    }
    let port = super::net::free_tcp_port();
    let driver = Kid(Some(
        Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    ));
    let end = Instant::now() + Duration::from_secs(15);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < end, "chromedriver did not start on port {port}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let profile = tempfile::tempdir().unwrap();
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".to_owned(),
        json!({
            "binary": CHROMIUM,
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--window-size=1600,1000", "--hide-scrollbars",
                format!("--user-data-dir={}", profile.path().display()),
            ],
        }),
    );
    let client = fantoccini::ClientBuilder::native()
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{port}"))
        .await
        .unwrap();
    (driver, client, profile)
}

pub fn artifacts() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Run `body` with a browser session, closing the session whatever happens.
pub async fn with_browser<F, Fut>(body: F)
where
    F: FnOnce(fantoccini::Client) -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    use futures::FutureExt as _;
    let (_driver, client, _profile) = browser().await;
    let outcome = std::panic::AssertUnwindSafe(body(client.clone())).catch_unwind().await;
    let _ = client.close().await;
    if let Err(panic) = outcome {
        std::panic::resume_unwind(panic);
    }
}

/// Poll a JS expression until it is true (bounded).
pub async fn wait_js(client: &fantoccini::Client, expr: &str, within: Duration) -> Value {
    let end = Instant::now() + within;
    let script = format!("return (function(){{ try {{ return {expr}; }} catch (e) {{ return null; }} }})();");
    loop {
        let v = client.execute(&script, vec![]).await.unwrap();
        if v.as_bool() == Some(true) || (v.is_number() || v.is_string()) && v != json!(0) && v != json!("") {
            return v;
        }
        if Instant::now() > end {
            let page = client.source().await.unwrap_or_default();
            let tail: String = page.chars().take(3000).collect();
            panic!("timed out waiting for `{expr}` (last value {v}); page: {tail}");
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Click the element with id `id` (it must exist).
pub async fn click(client: &fantoccini::Client, id: &str) {
    click_at(client, fantoccini::Locator::Id(id)).await;
}

/// Click the first element matching the CSS `selector` (it must exist).
pub async fn click_css(client: &fantoccini::Client, selector: &str) {
    click_at(client, fantoccini::Locator::Css(selector)).await;
}

/// Find and click, as a user would. The dashboard redraws its lists on
/// every update, so an element found a moment ago may be replaced before
/// the click lands (WebDriver's "stale element reference"): then find it
/// again, up to 10 times within 5 s.
async fn click_at(client: &fantoccini::Client, at: fantoccini::Locator<'_>) {
    let end = Instant::now() + Duration::from_secs(5);
    for attempt in 1..=10 {
        let found = client
            .find(at)
            .await
            .unwrap_or_else(|e| panic!("no element {at:?}: {e}"));
        match found.click().await {
            Ok(()) => return,
            Err(fantoccini::error::CmdError::Standard(e))
                if e.error == fantoccini::error::ErrorStatus::StaleElementReference
                    && attempt < 10
                    && Instant::now() < end =>
            {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            Err(e) => panic!("cannot click {at:?}: {e}"),
        }
    }
}
