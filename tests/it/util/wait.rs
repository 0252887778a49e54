//! Bounded waits.

use std::time::{Duration, Instant};

/// Poll `f` every 20 ms for at most `limit`; the time it took to hold.
pub async fn wait_until(limit: Duration, mut f: impl FnMut() -> bool) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if f() {
            return Some(start.elapsed());
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    None
}
