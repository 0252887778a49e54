//! Which station commands a vehicle when several are up: rendezvous
//! (highest-random-weight) hashing of the vehicle id over the names of the
//! alive stations (their liveliness tokens, `PREFIX/station/<name>/alive`).
//! Every station computes the same owner from the same set, with no
//! coordination, and when a station joins or leaves only the vehicles it
//! gains or held move. The owner commands; the others run the same
//! controller on the same frames without publishing (hot standby).
//!
//! A station that becomes the owner takes a new term (`Cmd::term`) above any
//! the vehicle reports, so the vehicle's command gate (`vehicle::gate`) lets it
//! take over at once, and refuses the former owner's commands should it wake
//! from a freeze still believing it owns the vehicle. Pure: no I/O.
//!
//! Capacity: each station's rank is weighted by its `max_vehicles`
//! (weighted rendezvous hashing: score `w / -ln(u)`, `u` the hash in
//! (0, 1)), so a station of twice the capacity gets twice the share; with
//! equal weights the order is the plain rank order. A station that holds
//! as many vehicles as it may command is *full* (its token
//! `PREFIX/station/<name>/full`): it keeps the vehicles it claims (its
//! tokens `PREFIX/claim/<vehicle>/<name>`) and is passed over for the
//! others, which go to the next station in their order ([`Roster::owner_and_heir`]).

use std::collections::{BTreeMap, BTreeSet};
use std::hash::Hasher;

/// The weight of a station that announces no capacity (the default
/// `max_vehicles`).
pub const DEFAULT_CAPACITY: u32 = 1000;

/// What the other stations' tokens say of a station.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StationInfo {
    /// Its `max_vehicles` (its weight), if it announced one.
    pub capacity: Option<u32>,
    /// It commands as many vehicles as it may: it claims no more.
    pub full: bool,
    /// It drops more than its share of frames: no station sheds load to
    /// it (the ownership rule ignores this).
    pub saturated: bool,
}

/// The alive stations and the claims, as their liveliness tokens show
/// them: the input of the ownership rule.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Roster {
    alive: BTreeSet<String>,
    /// What the stations' other tokens say (kept apart from `alive`: the
    /// tokens of one station come and go in any order).
    info: BTreeMap<String, StationInfo>,
    /// vehicle -> station -> the terms of its claim tokens (one, or two
    /// for a moment while a station replaces its claim by one of a new term).
    claims: BTreeMap<String, BTreeMap<String, BTreeSet<u64>>>,
    /// An order given, not computed ([`Roster::ordered`]).
    pinned: Option<Vec<String>>,
}

impl Roster {
    /// A roster whose stations are alive in this order of preference for
    /// every vehicle (a replay's, as recorded), none full.
    pub fn ordered<'a>(names: impl IntoIterator<Item = &'a str>) -> Self {
        let names: Vec<String> = names.into_iter().map(str::to_owned).collect();
        Self {
            alive: names.iter().cloned().collect(),
            pinned: Some(names),
            ..Self::default()
        }
    }

    /// A roster of these alive stations, none full, none claiming.
    pub fn of<'a>(names: impl IntoIterator<Item = &'a str>) -> Self {
        Self {
            alive: names.into_iter().map(str::to_owned).collect(),
            ..Self::default()
        }
    }

    /// The alive stations' names.
    pub fn alive(&self) -> impl Iterator<Item = &str> {
        self.alive.iter().map(String::as_str)
    }

    /// What the tokens say of station `name`.
    pub fn info(&self, name: &str) -> StationInfo {
        self.info.get(name).copied().unwrap_or_default()
    }

    /// Whether `name` is alive.
    pub fn contains(&self, name: &str) -> bool {
        self.alive.contains(name)
    }

    /// The stations claiming `vehicle`.
    pub fn claims(&self, vehicle: &str) -> impl Iterator<Item = &str> {
        self.claims
            .get(vehicle)
            .into_iter()
            .flat_map(|c| c.keys())
            .map(String::as_str)
    }

    /// The term station `station` announces for `vehicle` (its claim
    /// token's; the highest while it replaces one), if it claims it.
    pub fn claim_term(&self, vehicle: &str, station: &str) -> Option<u64> {
        self.claims.get(vehicle)?.get(station)?.last().copied()
    }

    /// Station `name`'s token appeared or vanished; true when that changed
    /// the roster. A station that leaves takes its claims with it.
    pub fn set_alive(&mut self, name: &str, alive: bool) -> bool {
        if alive {
            return self.alive.insert(name.to_owned());
        }
        if !self.alive.remove(name) {
            return false;
        }
        for c in self.claims.values_mut() {
            c.remove(name);
        }
        self.claims.retain(|_, c| !c.is_empty());
        true
    }

    fn update(&mut self, name: &str, f: impl FnOnce(&mut StationInfo)) -> bool {
        let before = self.info(name);
        let mut after = before;
        f(&mut after);
        if after == StationInfo::default() {
            self.info.remove(name);
        } else {
            self.info.insert(name.to_owned(), after);
        }
        after != before
    }

    /// Station `name` announced its capacity (`None`: the token vanished).
    pub fn set_capacity(&mut self, name: &str, capacity: Option<u32>) -> bool {
        self.update(name, |i| i.capacity = capacity)
    }

    /// Station `name` is full (its `full` token) or not.
    pub fn set_full(&mut self, name: &str, full: bool) -> bool {
        self.update(name, |i| i.full = full)
    }

    /// Station `name` is saturated (its `saturated` token) or not.
    pub fn set_saturated(&mut self, name: &str, saturated: bool) -> bool {
        self.update(name, |i| i.saturated = saturated)
    }

    /// Station `station` claims `vehicle` with `term` (its claim token) or
    /// no longer.
    pub fn set_claim(&mut self, vehicle: &str, station: &str, term: u64, claimed: bool) -> bool {
        if claimed {
            return self
                .claims
                .entry(vehicle.to_owned())
                .or_default()
                .entry(station.to_owned())
                .or_default()
                .insert(term);
        }
        let Some(c) = self.claims.get_mut(vehicle) else {
            return false;
        };
        let Some(terms) = c.get_mut(station) else {
            return false;
        };
        let changed = terms.remove(&term);
        if terms.is_empty() {
            c.remove(station);
        }
        if c.is_empty() {
            self.claims.remove(vehicle);
        }
        changed
    }

    /// The alive stations in `vehicle`'s order of preference: the highest
    /// weighted rendezvous score first (ties to the smaller name).
    pub fn order(&self, vehicle: &str) -> Vec<&str> {
        if let Some(p) = &self.pinned {
            return p.iter().map(String::as_str).collect();
        }
        let mut v: Vec<(&str, f64)> = self
            .alive
            .iter()
            .map(|n| {
                let w = self.info(n).capacity.unwrap_or(DEFAULT_CAPACITY);
                (n.as_str(), score(n, vehicle, w))
            })
            .collect();
        v.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(b.0)));
        v.into_iter().map(|(n, _)| n).collect()
    }

    /// Whether another station `name` would take `vehicle`: it is not
    /// full, or it claims the vehicle already.
    fn takes(&self, name: &str, vehicle: &str) -> bool {
        !self.info(name).full || self.claims.get(vehicle).is_some_and(|c| c.contains_key(name))
    }

    /// The owner of `vehicle`, as station `me` sees it: the first station in
    /// the vehicle's order that takes it. Whether `me` takes it is `me`'s
    /// own call (`mine`, asked only when its turn comes: it may take a
    /// slot); the others' comes from their tokens. `None` when no alive
    /// station takes it. Also the heir: the next station after the owner
    /// that would take it (the hot standby).
    pub fn owner_and_heir<'a>(
        &'a self,
        vehicle: &str,
        me: &'a str,
        mut mine: impl FnMut() -> bool,
        my_room: bool,
    ) -> (Option<&'a str>, Option<&'a str>) {
        let mut owner = None;
        for name in self.order(vehicle) {
            let takes = if name == me {
                if owner.is_none() { mine() } else { my_room }
            } else {
                self.takes(name, vehicle)
            };
            if !takes {
                continue;
            }
            match owner {
                None => owner = Some(name),
                Some(_) => return (owner, Some(name)),
            }
        }
        (owner, None)
    }
}

/// The weighted rendezvous score of `station` for `vehicle`: `w / -ln(u)`
/// with `u` the rank mapped into (0, 1); the owner has the highest.
pub fn score(station: &str, vehicle: &str, weight: u32) -> f64 {
    let u = (rank(station, vehicle) as f64 + 0.5) / 18_446_744_073_709_551_616.0;
    f64::from(weight.max(1)) / -u.min(1.0 - f64::EPSILON).ln()
}

/// The rank of `station` for `vehicle`: the owner is the alive station of
/// the highest rank. FNV-1a over the two names, then the SplitMix64
/// finaliser so that names that differ in one byte spread evenly.
pub fn rank(station: &str, vehicle: &str) -> u64 {
    let mut h = fnv::FnvHasher::default();
    h.write(station.as_bytes());
    h.write_u8(0);
    h.write(vehicle.as_bytes());
    let mut z = h.finish();
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The owner of `vehicle` among `stations` (ties, which need a hash
/// collision, go to the smaller name); `None` when there is no station.
pub fn owner<'a>(vehicle: &str, stations: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    stations
        .into_iter()
        .max_by(|a, b| rank(a, vehicle).cmp(&rank(b, vehicle)).then_with(|| b.cmp(a)))
}

/// The term a station takes when it becomes a vehicle's owner at `now_ms`
/// (ms since the Unix epoch): above its own previous term and above the
/// term the vehicle last applied, so it never waits for the former owner's
/// command to lapse even when the clocks of the two machines differ.
pub fn claim_term(now_ms: u64, previous: u64, vehicle_term: Option<u64>) -> u64 {
    now_ms
        .max(previous.saturating_add(1))
        .max(vehicle_term.map_or(0, |t| t.saturating_add(1)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn spread(stations: &[&str], vehicles: usize) -> BTreeMap<String, usize> {
        let mut n = BTreeMap::new();
        for v in 0..vehicles {
            let id = format!("uav{v}");
            *n.entry(owner(&id, stations.iter().copied()).unwrap().to_owned())
                .or_insert(0) += 1;
        }
        n
    }

    #[test]
    fn vehicles_spread_evenly_and_only_a_leaving_stations_share_moves() {
        let four = ["alpha", "bravo", "charlie", "delta"];
        let n = spread(&four, 4000);
        for (s, k) in &n {
            // 1000 expected each; a binomial sd of about 27.
            assert!((880..=1120).contains(k), "{s}: {k} of 4000");
        }
        let three = ["alpha", "bravo", "delta"];
        for v in 0..4000 {
            let id = format!("uav{v}");
            let before = owner(&id, four).unwrap();
            let after = owner(&id, three).unwrap();
            if before != "charlie" {
                assert_eq!(before, after, "{id} moved though its owner stayed");
            }
        }
        assert_eq!(owner("uav1", std::iter::empty()), None);
        // The order the set is given in does not matter.
        assert_eq!(owner("uav7", ["delta", "alpha"]), owner("uav7", ["alpha", "delta"]));
    }

    fn roster_owner(r: &Roster, vehicle: &str) -> Option<String> {
        // As a station outside the roster sees it.
        r.owner_and_heir(vehicle, "", || false, false).0.map(str::to_owned)
    }

    #[test]
    fn equal_capacities_keep_the_plain_rank_order() {
        let four = ["alpha", "bravo", "charlie", "delta"];
        let r = Roster::of(four);
        for v in 0..500 {
            let id = format!("uav{v}");
            assert_eq!(roster_owner(&r, &id).as_deref(), owner(&id, four), "{id}");
        }
    }

    #[test]
    fn a_station_of_twice_the_capacity_gets_twice_the_share() {
        let mut r = Roster::of(["alpha", "bravo", "charlie"]);
        r.set_capacity("alpha", Some(200));
        r.set_capacity("bravo", Some(100));
        r.set_capacity("charlie", Some(100));
        let mut n = BTreeMap::new();
        for v in 0..4000 {
            *n.entry(roster_owner(&r, &format!("uav{v}")).unwrap()).or_insert(0) += 1;
        }
        // Shares 1/2, 1/4, 1/4 of 4000: binomial sd about 32 and 27.
        assert!((1850..=2150).contains(&n["alpha"]), "{n:?}");
        assert!((880..=1120).contains(&n["bravo"]), "{n:?}");
        assert!((880..=1120).contains(&n["charlie"]), "{n:?}");
    }

    #[test]
    fn a_full_station_keeps_its_claims_and_is_passed_over_for_the_rest() {
        let mut r = Roster::of(["alpha", "bravo"]);
        let (mine, theirs): (Vec<String>, Vec<String>) = (0..40)
            .map(|v| format!("uav{v}"))
            .partition(|id| roster_owner(&r, id).as_deref() == Some("alpha"));
        assert!(!mine.is_empty() && !theirs.is_empty());
        // alpha is full and claims only its first vehicle.
        r.set_full("alpha", true);
        r.set_claim(&mine[0], "alpha", 5, true);
        assert_eq!(r.claim_term(&mine[0], "alpha"), Some(5));
        // A new claim of a higher term before the old one goes: the higher.
        r.set_claim(&mine[0], "alpha", 9, true);
        assert_eq!(r.claim_term(&mine[0], "alpha"), Some(9));
        r.set_claim(&mine[0], "alpha", 5, false);
        assert_eq!(r.claim_term(&mine[0], "alpha"), Some(9));
        assert_eq!(roster_owner(&r, &mine[0]).as_deref(), Some("alpha"));
        for id in &mine[1..] {
            assert_eq!(roster_owner(&r, id).as_deref(), Some("bravo"), "{id}");
        }
        for id in &theirs {
            assert_eq!(roster_owner(&r, id).as_deref(), Some("bravo"), "{id}");
        }
        // Both full: nobody takes a vehicle nobody claims.
        r.set_full("bravo", true);
        assert_eq!(roster_owner(&r, &mine[1]), None);
        // The heir: the next station that would take it.
        r.set_full("bravo", false);
        let (o, h) = r.owner_and_heir(&mine[0], "", || false, false);
        assert_eq!((o, h), (Some("alpha"), Some("bravo")));
        // A station that leaves takes its claims with it.
        r.set_alive("alpha", false);
        assert_eq!(r.claims(&mine[0]).count(), 0);
        assert_eq!(roster_owner(&r, &mine[0]).as_deref(), Some("bravo"));
    }

    #[test]
    fn my_own_slot_is_asked_for_only_when_my_turn_comes() {
        let r = Roster::of(["alpha", "bravo"]);
        let id = (0..100)
            .map(|v| format!("uav{v}"))
            .find(|id| r.order(id)[0] == "bravo")
            .unwrap();
        let mut asked = 0;
        // alpha is second for this vehicle: its slot is not taken.
        let (o, h) = r.owner_and_heir(
            &id,
            "alpha",
            || {
                asked += 1;
                true
            },
            true,
        );
        assert_eq!((o, h, asked), (Some("bravo"), Some("alpha"), 0));
        // bravo, asking for itself, with no room: alpha owns it.
        let (o, _) = r.owner_and_heir(&id, "bravo", || false, false);
        assert_eq!(o, Some("alpha"));
    }

    #[test]
    fn a_claim_term_is_above_every_term_seen() {
        assert_eq!(claim_term(1000, 0, None), 1000);
        assert_eq!(claim_term(1000, 1000, None), 1001);
        // The former owner's clock runs ahead: still above its term.
        assert_eq!(claim_term(1000, 0, Some(5000)), 5001);
        assert_eq!(claim_term(0, u64::MAX, Some(u64::MAX)), u64::MAX);
    }
}
