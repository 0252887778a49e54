//! What the station's router hands a vehicle task besides its queue: the
//! frame slot (one pending frame per vehicle, decoded, the newest wins),
//! and the station's frame counters.

use crate::wire::Pixels;
use std::sync::Mutex;
use std::sync::atomic::AtomicU64;
use std::time::Instant;
use tokio::sync::Notify;

/// The newest camera frame of one vehicle not yet taken by its task, and
/// when it arrived: one pending frame per vehicle, the newest (by `seq`)
/// wins. Only decoded frames get here, so garbage never displaces one.
#[derive(Default)]
pub(super) struct FrameSlot {
    frame: Mutex<Option<(Instant, Pixels)>>,
    ready: Notify,
}

impl FrameSlot {
    /// Put a frame that arrived at `at`; true when one frame was dropped:
    /// the pending one it replaced, or this one, when the pending frame is
    /// newer (a `seq` no lower than this one's).
    pub(super) fn put(&self, at: Instant, p: Pixels) -> bool {
        let mut slot = self.frame.lock().unwrap_or_else(|e| e.into_inner());
        let dropped = match slot.as_ref() {
            Some((_, pending)) if pending.seq >= p.seq => return true,
            Some(_) => true,
            None => false,
        };
        *slot = Some((at, p));
        drop(slot);
        self.ready.notify_one();
        dropped
    }

    /// The pending frame, if any.
    pub(super) fn take(&self) -> Option<(Instant, Pixels)> {
        self.frame.lock().unwrap_or_else(|e| e.into_inner()).take()
    }

    /// Resolves when a frame was put since the last wait (at once if one
    /// was put while nobody waited).
    pub(super) async fn ready(&self) {
        self.ready.notified().await;
    }
}

/// The station's frame counters (for its saturation, and `fleet`).
#[derive(Default)]
pub(super) struct FrameCounts {
    /// Frames handed to a vehicle task's slot.
    pub(super) received: AtomicU64,
    /// Frames replaced in their slot by a newer one before their turn.
    pub(super) superseded: AtomicU64,
    /// Frames older than `max_frame_age_ms` at their turn, dropped.
    pub(super) late: AtomicU64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u64) -> Pixels {
        Pixels {
            schema: 1,
            t: seq as f64 / 16.0,
            seq,
            detected: false,
            u: None,
            v: None,
            f: 700.0,
            width: 1280,
            height: 720,
        }
    }

    #[tokio::test]
    async fn the_newest_frame_wins_and_one_wake_up_waits_for_the_task() {
        let slot = FrameSlot::default();
        let t0 = Instant::now();
        assert!(!slot.put(t0, frame(1)));
        assert!(slot.put(t0, frame(2)), "the older frame was not replaced");
        // An older frame (a replay, a forgery) does not displace a newer one.
        assert!(slot.put(t0, frame(2)) && slot.put(t0, frame(1)));
        // The task was not waiting: the wake-up is kept for it.
        tokio::time::timeout(std::time::Duration::from_secs(1), slot.ready())
            .await
            .expect("no wake-up kept");
        assert_eq!(slot.take().map(|(_, p)| p.seq), Some(2));
        assert!(slot.take().is_none());
        assert!(!slot.put(t0, frame(3)), "an empty slot counts no drop");
    }
}
