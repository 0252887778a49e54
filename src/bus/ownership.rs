//! Which station commands a vehicle when several are up: rendezvous
//! (highest-random-weight) hashing of the vehicle id over the names of the
//! alive stations (their liveliness tokens, `PREFIX/station/<name>/alive`).
//! Every station computes the same owner from the same set, with no
//! coordination, and when a station joins or leaves only the vehicles it
//! gains or held move. The owner commands; the others run the same
//! controller on the same frames without publishing (hot standby).
//!
//! A station that becomes the owner takes a new term (`Cmd::term`) above any
//! the vehicle reports, so the vehicle's command gate (`bus::gate`) lets it
//! take over at once, and refuses the former owner's commands should it wake
//! from a freeze still believing it owns the vehicle. Pure: no I/O.

use std::hash::Hasher;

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

    #[test]
    fn a_claim_term_is_above_every_term_seen() {
        assert_eq!(claim_term(1000, 0, None), 1000);
        assert_eq!(claim_term(1000, 1000, None), 1001);
        // The former owner's clock runs ahead: still above its term.
        assert_eq!(claim_term(1000, 0, Some(5000)), 5001);
        assert_eq!(claim_term(0, u64::MAX, Some(u64::MAX)), u64::MAX);
    }
}
