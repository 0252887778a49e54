//! The station's load, once a second: whether its frames wait too long
//! (it is *saturated*), and what it does about it. Saturated means that in
//! the last second more than [`SATURATED_SHARE`] of the frames it received
//! were dropped, superseded by a newer frame or older than
//! `max_frame_age_ms` at their turn. After [`SHED_AFTER`] saturated
//! seconds in a row it sheds, when another station has room and is not
//! saturated itself (its `saturated` token): it keeps as
//! many vehicles as it answered, less a margin, and gives up the rest
//! (their claims vanish; the next station in their order takes them).
//! Alone, it keeps every vehicle and drops what it cannot answer in time. After [`RESTORE_AFTER`] seconds in
//! a row that are not saturated it gives one tenth of its slots back, up to
//! `max_vehicles`.
//!
//! The figures go to the station's summary (`fleet`, the dashboard,
//! `/metrics`).

use super::inbox::FrameCounts;
use super::slots::SlotStore;
use crate::telemetry::Fleet;
use crate::wire::ownership::Roster;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::watch;

/// Above this share of frames dropped in a second, the station is saturated.
pub const SATURATED_SHARE: f64 = 0.05;
/// Saturated seconds in a row before it sheds vehicles.
pub const SHED_AFTER: u32 = 3;
/// Seconds in a row not saturated before it takes slots back.
pub const RESTORE_AFTER: u32 = 10;
/// The share of the answered vehicles kept when shedding (a margin below
/// what it kept up with).
const KEEP_MARGIN: f64 = 0.9;

/// What a second's figures call for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Action {
    /// Nothing.
    Hold,
    /// Keep this many vehicles; give up the rest.
    Shed(usize),
    /// Give slots back.
    Restore,
}

/// The load's memory from one second to the next (pure).
#[derive(Debug, Default)]
pub(super) struct LoadMonitor {
    received: u64,
    dropped: u64,
    hot: u32,
    cool: u32,
}

impl LoadMonitor {
    /// The counters now (totals since the start), the vehicles held, and
    /// whether the slots are below `max_vehicles`: whether the last second
    /// was saturated, and what to do.
    pub(super) fn second(&mut self, received: u64, dropped: u64, held: usize, shedding: bool) -> (bool, Action) {
        let (r, d) = (
            received.saturating_sub(self.received),
            dropped.saturating_sub(self.dropped),
        );
        self.received = received;
        self.dropped = dropped;
        let share = if r == 0 { 0.0 } else { d as f64 / r as f64 };
        let saturated = share > SATURATED_SHARE;
        if saturated {
            self.hot += 1;
            self.cool = 0;
        } else {
            self.hot = 0;
            self.cool += 1;
        }
        let action = if self.hot >= SHED_AFTER {
            // Wait as long again to see what shedding did.
            self.hot = 0;
            let kept = (held as f64 * (1.0 - share.min(1.0)) * KEEP_MARGIN).floor();
            Action::Shed((kept as usize).min(held.saturating_sub(1)))
        } else if shedding && self.cool >= RESTORE_AFTER {
            self.cool = 0;
            Action::Restore
        } else {
            Action::Hold
        };
        (saturated, action)
    }
}

/// Whether another alive station could take the vehicles station `me`
/// gives up: it has room (no `full` token) and keeps up (no `saturated`
/// token).
fn peer_has_room(r: &Roster, me: &str) -> bool {
    r.alive().any(|s| s != me && !r.info(s).full && !r.info(s).saturated)
}

/// What the load watcher reads and writes.
pub(super) struct LoadWatch {
    pub fleet: Arc<Fleet>,
    pub frames: Arc<FrameCounts>,
    pub slots: Arc<SlotStore>,
    pub roster: watch::Receiver<Arc<Roster>>,
    /// This station's name.
    pub me: String,
    pub max_vehicles: usize,
    /// Whether the station is saturated now (for its `saturated` token).
    pub saturated: watch::Sender<bool>,
}

/// Watch the load once a second until `stop`; keep the station's summary.
/// It sheds only when another station has room and is not saturated
/// itself: when every station is saturated (a machine busy with other
/// work), moving vehicles between them only adds takeovers.
pub(super) async fn watch_load(w: LoadWatch, mut stop: watch::Receiver<bool>) {
    let LoadWatch {
        fleet,
        frames,
        slots,
        roster,
        me,
        max_vehicles,
        saturated: saturated_tx,
    } = w;
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut monitor = LoadMonitor::default();
    let mut shed_total = 0u64;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = stop.changed() => break,
        }
        let received = frames.received.load(Ordering::Relaxed);
        let superseded = frames.superseded.load(Ordering::Relaxed);
        let late = frames.late.load(Ordering::Relaxed);
        let (held, _) = slots.counts();
        let (saturated, action) = monitor.second(received, superseded + late, held, slots.shedding());
        saturated_tx.send_if_modified(|s| std::mem::replace(s, saturated) != saturated);
        let peer_has_room = peer_has_room(&roster.borrow(), &me);
        match action {
            Action::Shed(keep) if peer_has_room => {
                let n = slots.shed(keep);
                shed_total += n as u64;
                tracing::warn!(keep, shed = n, "the station is saturated: giving up vehicles");
            }
            Action::Restore => {
                if slots.restore(max_vehicles.div_ceil(10)) {
                    tracing::info!("the station keeps up again: slots restored by a tenth");
                }
            }
            Action::Shed(_) | Action::Hold => {}
        }
        let (held, cap) = slots.counts();
        let stations: Vec<String> = roster.borrow().alive().map(str::to_owned).collect();
        let full = *slots.full().borrow();
        fleet.station_update(|s| {
            s.stations = stations;
            s.commanding = held as u64;
            s.max_vehicles = max_vehicles as u64;
            s.slots = cap as u64;
            s.full = full;
            s.saturated = saturated;
            s.frames_received = received;
            s.frames_superseded = superseded;
            s.frames_late = late;
            s.shed = shed_total;
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_shedding_to_a_full_or_saturated_peer() {
        let mut r = Roster::of(["alpha", "bravo", "charlie"]);
        assert!(peer_has_room(&r, "alpha"));
        r.set_full("bravo", true);
        assert!(peer_has_room(&r, "alpha"), "charlie has room");
        r.set_saturated("charlie", true);
        assert!(!peer_has_room(&r, "alpha"), "every peer is full or saturated");
        r.set_saturated("charlie", false);
        assert!(peer_has_room(&r, "alpha"));
        // Alone: nobody to shed to.
        assert!(!peer_has_room(&Roster::of(["alpha"]), "alpha"));
    }

    #[test]
    fn sustained_overload_sheds_and_a_quiet_spell_restores() {
        let mut m = LoadMonitor::default();
        // 100 frames a second, none dropped: not saturated.
        assert_eq!(m.second(100, 0, 50, false), (false, Action::Hold));
        // A single bad second saturates but does not shed.
        assert_eq!(m.second(200, 20, 50, false), (true, Action::Hold));
        assert_eq!(m.second(300, 20, 50, false), (false, Action::Hold));
        // Three in a row at 20 % dropped: keep 50 x 0.8 x 0.9 = 36.
        assert_eq!(m.second(400, 40, 50, false), (true, Action::Hold));
        assert_eq!(m.second(500, 60, 50, false), (true, Action::Hold));
        assert_eq!(m.second(600, 80, 50, false), (true, Action::Shed(36)));
        // Ten quiet seconds give slots back, while it is below its cap.
        for i in 0..RESTORE_AFTER - 1 {
            let t = 700 + 100 * u64::from(i);
            assert_eq!(m.second(t, 80, 36, true), (false, Action::Hold));
        }
        assert_eq!(m.second(2000, 80, 36, true), (false, Action::Restore));
        // No frames at all: not saturated.
        assert_eq!(m.second(2000, 80, 36, false), (false, Action::Hold));
        // Even at 100 % dropped, one vehicle fewer at least.
        let mut m = LoadMonitor::default();
        for _ in 0..2 {
            m.second(0, 0, 0, false);
        }
        let mut last = (false, Action::Hold);
        for i in 1..=3u64 {
            last = m.second(100 * i, 100 * i, 1, false);
        }
        assert_eq!(last, (true, Action::Shed(0)));
    }
}
