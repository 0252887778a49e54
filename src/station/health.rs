//! The station's health probe: what `/readyz` and `/metrics` read about the
//! station itself (its Zenoh session, its recording, its queues), installed
//! in the fleet store with [`Fleet::set_probe`](crate::telemetry::Fleet::set_probe).

use super::Router;
use crate::record;
use crate::telemetry::{RecordingHealth, StationHealth, StationProbe};
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// A probe reading the station's `router` (and through it the session) on
/// every call; it holds no strong reference, so a stopped station reads as
/// down.
pub(super) fn probe(router: &Arc<Router>) -> StationProbe {
    let router = Arc::downgrade(router);
    Arc::new(move || {
        let Some(router) = router.upgrade() else {
            return StationHealth {
                session_up: false,
                recording: None,
                queue_dropped: 0,
                vehicles_refused: 0,
                queue_fill: 0.0,
                max_vehicles: 0,
            };
        };
        let queue_fill = router
            .vehicles
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .map(|i| 1.0 - i.tx.capacity() as f64 / i.tx.max_capacity().max(1) as f64)
            .fold(0.0, f64::max);
        StationHealth {
            session_up: !router.ctx.session.is_closed(),
            recording: recording(&router),
            queue_dropped: router.dropped.load(Ordering::Relaxed),
            vehicles_refused: router.refused.load(Ordering::Relaxed),
            queue_fill,
            max_vehicles: router.ctx.config.tracked_limit(),
        }
    })
}

/// The recording's state: writable when the buffer flushes and the file
/// being written still opens for appending (a deleted folder, a read-only
/// or full file system fail here); its size is every recording file's in
/// the folder.
fn recording(router: &Router) -> Option<RecordingHealth> {
    let (recorder, dir) = (router.ctx.recorder.as_ref()?, router.ctx.config.record_dir.clone()?);
    let path = recorder.current_path();
    let check = recorder.flush().map_err(|e| e.to_string()).and_then(|()| {
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map(drop)
            .map_err(|e| format!("the recording file cannot be appended to: {e}"))
    });
    // The probe's answer reaches unauthenticated replies: no local path.
    let folder = dir.display().to_string();
    let check = check.map_err(|e| {
        if folder.is_empty() {
            e
        } else {
            e.replace(&folder, "<record_dir>")
        }
    });
    let bytes = record::recording_files(&dir)
        .map(|files| {
            files
                .iter()
                .filter_map(|f| std::fs::metadata(f).ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0);
    Some(RecordingHealth {
        dir,
        writable: check.is_ok(),
        error: check.err(),
        bytes,
    })
}
