//! The station's command slots: at most `max_vehicles` vehicles commanded
//! at once, fewer while the station sheds load. The loops ask for a slot
//! when the ownership rule reaches this station ([`control::Slots`]); the
//! station announces `full` (its token) while none is free, so the other
//! stations pass it over for new vehicles (`wire::ownership::Roster`).
//!
//! Shedding: when the station's frames wait too long (it is saturated,
//! `SlotStore::shed`), its cap drops below the vehicles it holds and the
//! ones ranked lowest for it are given up on their next frame; their
//! claims vanish, and the next station in their order takes them. The cap
//! comes back a step at a time once the station keeps up again.

use crate::control::Slots;
use crate::wire::ownership;
use std::collections::BTreeSet;
use std::sync::Mutex;
use tokio::sync::watch;

struct Inner {
    held: BTreeSet<String>,
    /// Vehicles to give up on their next frame.
    shed: BTreeSet<String>,
    /// The slots now (`max_vehicles`, or fewer while shedding).
    cap: usize,
}

/// The slots of one station.
pub(super) struct SlotStore {
    station: String,
    max: usize,
    inner: Mutex<Inner>,
    /// Whether the station is full (for its `full` token).
    full: watch::Sender<bool>,
}

impl SlotStore {
    pub(super) fn new(station: &str, max: usize) -> Self {
        Self {
            station: station.to_owned(),
            max,
            inner: Mutex::new(Inner {
                held: BTreeSet::new(),
                shed: BTreeSet::new(),
                cap: max,
            }),
            full: watch::channel(false).0,
        }
    }

    /// Whether the station is full, now and as it changes.
    pub(super) fn full(&self) -> watch::Receiver<bool> {
        self.full.subscribe()
    }

    /// (vehicles commanded, slots now).
    pub(super) fn counts(&self) -> (usize, usize) {
        let g = self.lock();
        (g.held.len(), g.cap)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn announce(&self, g: &Inner) {
        let full = g.held.len() >= g.cap;
        self.full.send_if_modified(|f| std::mem::replace(f, full) != full);
    }

    /// Lower the cap to `keep` (at least one) and mark the vehicles beyond
    /// it, the ones this station ranks lowest, to be given up; returns how
    /// many.
    pub(super) fn shed(&self, keep: usize) -> usize {
        let mut g = self.lock();
        g.cap = keep.clamp(1, self.max);
        let excess = g.held.len().saturating_sub(g.cap);
        let mut ranked: Vec<(f64, String)> = g
            .held
            .iter()
            .filter(|id| !g.shed.contains(*id))
            .map(|id| (ownership::score(&self.station, id, 1), id.clone()))
            .collect();
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
        let n = excess.saturating_sub(g.shed.len());
        for (_, id) in ranked.into_iter().take(n) {
            g.shed.insert(id);
        }
        self.announce(&g);
        n
    }

    /// Raise the cap by `step` (up to `max_vehicles`); true when it rose.
    pub(super) fn restore(&self, step: usize) -> bool {
        let mut g = self.lock();
        if g.cap >= self.max {
            return false;
        }
        g.cap = (g.cap + step.max(1)).min(self.max);
        self.announce(&g);
        true
    }

    /// Whether the cap is below `max_vehicles` (the station shed load).
    pub(super) fn shedding(&self) -> bool {
        self.lock().cap < self.max
    }
}

impl Slots for SlotStore {
    fn take(&self, id: &str) -> bool {
        let mut g = self.lock();
        if g.shed.remove(id) {
            g.held.remove(id);
            self.announce(&g);
            return false;
        }
        if g.held.contains(id) {
            return true;
        }
        if g.held.len() >= g.cap {
            return false;
        }
        g.held.insert(id.to_owned());
        self.announce(&g);
        true
    }

    fn room(&self, id: &str) -> bool {
        let g = self.lock();
        !g.shed.contains(id) && (g.held.contains(id) || g.held.len() < g.cap)
    }

    fn release(&self, id: &str) {
        let mut g = self.lock();
        g.shed.remove(id);
        if g.held.remove(id) {
            self.announce(&g);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_store_takes_no_more_and_says_so() {
        let s = SlotStore::new("alpha", 2);
        let full = s.full();
        assert!(s.take("a") && s.take("a") && s.take("b"));
        assert!(*full.borrow());
        assert!(!s.take("c") && !s.room("c") && s.room("a"));
        s.release("a");
        assert!(!*full.borrow());
        assert!(s.take("c"));
        assert_eq!(s.counts(), (2, 2));
    }

    #[test]
    fn shedding_gives_up_the_lowest_ranked_vehicles_then_the_cap_comes_back() {
        let s = SlotStore::new("alpha", 10);
        let ids: Vec<String> = (0..10).map(|i| format!("uav{i}")).collect();
        for id in &ids {
            assert!(s.take(id));
        }
        assert_eq!(s.shed(7), 3);
        assert!(s.shedding());
        let mut ranked = ids.clone();
        ranked.sort_by(|a, b| ownership::score("alpha", a, 1).total_cmp(&ownership::score("alpha", b, 1)));
        // The three lowest ranked are given up on their next frame, the
        // others kept.
        for id in &ranked[..3] {
            assert!(!s.room(id) && !s.take(id), "{id} kept");
        }
        for id in &ranked[3..] {
            assert!(s.take(id), "{id} given up");
        }
        assert_eq!(s.counts(), (7, 7));
        assert!(!s.take("new"));
        assert!(s.restore(2));
        assert!(s.take("new") && s.take("newer"));
        assert!(s.restore(5) && !s.restore(1));
        assert_eq!(s.counts(), (9, 10));
        assert!(!s.shedding());
    }
}
