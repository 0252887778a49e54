//! Every fixture the integration tests share, in one place:
//!
//! - [`attack`]: the Python attacker, a station process with its log, its
//!   CPU, memory and descriptors, attacked and unattacked vehicles flown
//!   together;
//! - [`net`]: free loopback ports, a unique key prefix, client sessions of
//!   a router, HTTP GETs;
//! - [`process`]: the `keepsight` binary, kill-on-drop guards, bounded
//!   waits for a child, router and station processes, SIGTERM and exit 0;
//! - [`station`]: a station in the test process on a free port, a
//!   hand-driven vehicle and its messages;
//! - [`wait`]: bounded polling;
//! - [`browser`]: headless Chromium over WebDriver;
//! - [`skip`]: the heavy tests' prerequisites (browser, Python peers), and
//!   skipping with a message when they are missing;
//! - [`sitl`]: the real autopilots (ArduPlane and PX4 SITL) and the camera
//!   stand-in; [`flight`]: one closed-loop flight on them.
//!
//! Temporary directories come from `tempfile::tempdir()` directly.

#![allow(dead_code)]

pub mod attack;
pub mod browser;
pub mod flight;
pub mod net;
pub mod process;
pub mod sitl;
pub mod skip;
pub mod station;
pub mod wait;

use std::path::PathBuf;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `|a - b| <= rel * max(|a|, |b|) + abs`.
pub fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()) + abs
}

/// Assert [`close`], with both numbers in the message.
#[track_caller]
pub fn assert_close(a: f64, b: f64, rel: f64, abs: f64, what: &str) {
    assert!(close(a, b, rel, abs), "{what}: {a} vs {b} (rel {rel}, abs {abs})");
}
