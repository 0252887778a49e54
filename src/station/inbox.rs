//! What the station's router hands a vehicle task besides its queue: the
//! frame slot (one pending frame per vehicle, the newest wins), and the
//! station's frame counters.

use std::sync::Mutex;
use std::sync::atomic::AtomicU64;
use std::time::Instant;
use tokio::sync::Notify;

/// The newest camera frame of one vehicle not yet taken by its task, and
/// when it arrived: one pending frame per vehicle, the newest wins.
#[derive(Default)]
pub(super) struct FrameSlot {
    frame: Mutex<Option<(Instant, Vec<u8>)>>,
    ready: Notify,
}

impl FrameSlot {
    /// Put a frame that arrived at `at`; true when it replaced one the task
    /// had not taken (that one is dropped).
    pub(super) fn put(&self, at: Instant, bytes: Vec<u8>) -> bool {
        let replaced = self
            .frame
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .replace((at, bytes))
            .is_some();
        self.ready.notify_one();
        replaced
    }

    /// The pending frame, if any.
    pub(super) fn take(&self) -> Option<(Instant, Vec<u8>)> {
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

    #[tokio::test]
    async fn the_newest_frame_wins_and_one_wake_up_waits_for_the_task() {
        let slot = FrameSlot::default();
        let t0 = Instant::now();
        assert!(!slot.put(t0, b"one".to_vec()));
        assert!(slot.put(t0, b"two".to_vec()), "the older frame was not replaced");
        // The task was not waiting: the wake-up is kept for it.
        tokio::time::timeout(std::time::Duration::from_secs(1), slot.ready())
            .await
            .expect("no wake-up kept");
        assert_eq!(slot.take().map(|(_, b)| b), Some(b"two".to_vec()));
        assert_eq!(slot.take(), None);
        assert!(!slot.put(t0, b"three".to_vec()), "an empty slot counts no drop");
    }
}
