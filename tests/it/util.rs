//! Shared fixtures for the integration tests.

#![allow(dead_code)]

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
