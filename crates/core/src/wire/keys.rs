//! Every Zenoh key expression keepsight uses, built by functions from one
//! prefix (see `docs/PROTOCOL.md`). No other module spells a key string.
//!
//! This module owns the key layout and the validation of prefixes and
//! vehicle ids; it does not touch sessions or payloads.

/// A problem with a prefix, an id or a received key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    /// The prefix is empty, has an empty chunk or a forbidden character.
    #[error("invalid key prefix `{prefix}`: {reason}")]
    Prefix {
        /// The prefix given.
        prefix: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A vehicle or station id is not one plain chunk.
    #[error("invalid id `{id}`: {reason}")]
    Id {
        /// The id given.
        id: String,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// The longest vehicle or station id accepted, bytes.
pub const MAX_ID_LEN: usize = 64;

/// Check that `id` is one plain key chunk: 1 to [`MAX_ID_LEN`] ASCII letters,
/// digits, `-`, `_` or `.`. Wildcards, `/`, `$`, `#` and `?` are refused.
///
/// # Errors
/// [`KeyError::Id`] with the reason.
pub fn validate_id(id: &str) -> Result<(), KeyError> {
    let bad = |reason| {
        Err(KeyError::Id {
            id: id.chars().take(MAX_ID_LEN * 2).collect(),
            reason,
        })
    };
    if id.is_empty() {
        return bad("must not be empty");
    }
    if id.len() > MAX_ID_LEN {
        return bad("longer than 64 bytes");
    }
    if !id
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
    {
        return bad("only ASCII letters, digits, '-', '_' and '.' are allowed (one key chunk)");
    }
    if id.bytes().all(|b| b == b'.') {
        return bad("must not be made of dots only (`.` and `..` name folders in recordings and paths)");
    }
    Ok(())
}

/// What a per-vehicle key carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// `PREFIX/uav/<id>/pixels`: camera frames, vehicle to station.
    Pixels,
    /// `PREFIX/uav/<id>/state`: attitude and gimbal, vehicle to station.
    State,
    /// `PREFIX/uav/<id>/cmd`: commands, station to vehicle.
    Cmd,
    /// `PREFIX/uav/<id>/status`: one status per control step, station to anyone.
    Status,
    /// `PREFIX/uav/<id>/alive`: the vehicle's liveliness token.
    Alive,
    /// `PREFIX/uav/<id>/config`: the controller parameters queryable.
    Config,
}

impl Topic {
    /// The last chunk of the key.
    pub fn as_str(self) -> &'static str {
        match self {
            Topic::Pixels => "pixels",
            Topic::State => "state",
            Topic::Cmd => "cmd",
            Topic::Status => "status",
            Topic::Alive => "alive",
            Topic::Config => "config",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [
            Topic::Pixels,
            Topic::State,
            Topic::Cmd,
            Topic::Status,
            Topic::Alive,
            Topic::Config,
        ]
        .into_iter()
        .find(|t| t.as_str() == s)
    }
}

/// The key layout under one prefix (default `keepsight`; may have several
/// chunks, e.g. `site1/keepsight`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

/// The default prefix.
pub const DEFAULT_PREFIX: &str = "keepsight";

impl Default for Keys {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_owned(),
        }
    }
}

impl Keys {
    /// The layout under `prefix`.
    ///
    /// # Errors
    /// [`KeyError::Prefix`] when the prefix is empty, has an empty chunk, or
    /// holds a wildcard or one of `$ # ?`.
    pub fn new(prefix: &str) -> Result<Self, KeyError> {
        let bad = |reason| {
            Err(KeyError::Prefix {
                prefix: prefix.to_owned(),
                reason,
            })
        };
        if prefix.is_empty() {
            return bad("must not be empty");
        }
        for chunk in prefix.split('/') {
            if chunk.is_empty() {
                return bad("has an empty chunk (leading, trailing or double '/')");
            }
            if chunk.contains(['*', '$', '#', '?']) {
                return bad("must not contain '*', '$', '#' or '?'");
            }
        }
        Ok(Self {
            prefix: prefix.to_owned(),
        })
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `PREFIX/uav/<id>/<topic>`; `id` must be valid (see [`validate_id`]).
    pub fn uav(&self, id: &str, topic: Topic) -> String {
        format!("{}/uav/{id}/{}", self.prefix, topic.as_str())
    }

    /// `PREFIX/uav/*/<topic>`: the topic of every vehicle.
    pub fn all(&self, topic: Topic) -> String {
        format!("{}/uav/*/{}", self.prefix, topic.as_str())
    }

    /// `PREFIX/uav/<id>/pixels`.
    pub fn pixels(&self, id: &str) -> String {
        self.uav(id, Topic::Pixels)
    }

    /// `PREFIX/uav/<id>/state`.
    pub fn state(&self, id: &str) -> String {
        self.uav(id, Topic::State)
    }

    /// `PREFIX/uav/<id>/cmd`.
    pub fn cmd(&self, id: &str) -> String {
        self.uav(id, Topic::Cmd)
    }

    /// `PREFIX/uav/<id>/status`.
    pub fn status(&self, id: &str) -> String {
        self.uav(id, Topic::Status)
    }

    /// `PREFIX/uav/<id>/alive`.
    pub fn alive(&self, id: &str) -> String {
        self.uav(id, Topic::Alive)
    }

    /// `PREFIX/uav/<id>/config`.
    pub fn config(&self, id: &str) -> String {
        self.uav(id, Topic::Config)
    }

    /// `PREFIX/fleet`: the fleet queryable.
    pub fn fleet(&self) -> String {
        format!("{}/fleet", self.prefix)
    }

    /// `PREFIX/schema/<name>`: the JSON Schema of wire message `name`.
    pub fn schema(&self, name: &str) -> String {
        format!("{}/schema/{name}", self.prefix)
    }

    /// `PREFIX/schema/*`: every wire message's JSON Schema (a queryable).
    pub fn all_schemas(&self) -> String {
        format!("{}/schema/*", self.prefix)
    }

    /// `PREFIX/station/<name>/alive`: a station's liveliness token.
    pub fn station_alive(&self, name: &str) -> String {
        format!("{}/station/{name}/alive", self.prefix)
    }

    /// `PREFIX/station/*/alive`: every station's liveliness token.
    pub fn all_stations(&self) -> String {
        format!("{}/station/*/alive", self.prefix)
    }

    /// `PREFIX/station/<name>/capacity/<n>`: a station's `max_vehicles`,
    /// announced as a liveliness token for as long as it runs.
    pub fn station_capacity(&self, name: &str, capacity: u32) -> String {
        format!("{}/station/{name}/capacity/{capacity}", self.prefix)
    }

    /// `PREFIX/station/<name>/full`: held while a station commands as many
    /// vehicles as it may (it claims no more).
    pub fn station_full(&self, name: &str) -> String {
        format!("{}/station/{name}/full", self.prefix)
    }

    /// `PREFIX/station/<name>/saturated`: held while a station drops more
    /// than its share of frames (it is no room for another's vehicles).
    pub fn station_saturated(&self, name: &str) -> String {
        format!("{}/station/{name}/saturated", self.prefix)
    }

    /// `PREFIX/station/**`: every token of every station.
    pub fn all_station_tokens(&self) -> String {
        format!("{}/station/**", self.prefix)
    }

    /// `PREFIX/claim/<id>/<station>/<term>`: held while `station` owns or
    /// commands vehicle `id` with `term` (decimal): what the other stations
    /// check a vehicle's report of who commands it against.
    pub fn claim(&self, id: &str, station: &str, term: u64) -> String {
        format!("{}/claim/{id}/{station}/{term}", self.prefix)
    }

    /// `PREFIX/claim/*/*/*`: every claim.
    pub fn all_claims(&self) -> String {
        format!("{}/claim/*/*/*", self.prefix)
    }

    /// The station and what one of its tokens says, from a key under
    /// `PREFIX/station/`, if it is one with a valid name.
    pub fn parse_station_token<'k>(&self, key: &'k str) -> Option<(&'k str, StationToken)> {
        let rest = key.strip_prefix(self.prefix.as_str())?.strip_prefix("/station/")?;
        let (name, what) = rest.split_once('/')?;
        validate_id(name).ok()?;
        let token = match what {
            "alive" => StationToken::Alive,
            "full" => StationToken::Full,
            "saturated" => StationToken::Saturated,
            _ => StationToken::Capacity(what.strip_prefix("capacity/")?.parse().ok()?),
        };
        Some((name, token))
    }

    /// The vehicle, the station and the term of a
    /// `PREFIX/claim/<id>/<station>/<term>` key.
    pub fn parse_claim<'k>(&self, key: &'k str) -> Option<(&'k str, &'k str, u64)> {
        let rest = key.strip_prefix(self.prefix.as_str())?.strip_prefix("/claim/")?;
        let (id, rest) = rest.split_once('/')?;
        let (station, term) = rest.split_once('/')?;
        validate_id(id).ok()?;
        validate_id(station).ok()?;
        if term.is_empty() || !term.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        Some((id, station, term.parse().ok()?))
    }

    /// Split a received per-vehicle key into its id and topic.
    ///
    /// # Errors
    /// [`KeyError::Id`] when the key is not `PREFIX/uav/<id>/<topic>` with a
    /// valid id and a known topic.
    pub fn parse_uav<'k>(&self, key: &'k str) -> Result<(&'k str, Topic), KeyError> {
        let bad = |reason| KeyError::Id {
            id: key.chars().take(200).collect(),
            reason,
        };
        let rest = key
            .strip_prefix(self.prefix.as_str())
            .and_then(|r| r.strip_prefix("/uav/"))
            .ok_or_else(|| bad("key is not under PREFIX/uav/"))?;
        let (id, topic) = rest.split_once('/').ok_or_else(|| bad("key has no topic"))?;
        let topic = Topic::parse(topic).ok_or_else(|| bad("unknown topic"))?;
        validate_id(id)?;
        Ok((id, topic))
    }

    /// The station name of a `PREFIX/station/<name>/alive` key, if it is one
    /// with a valid name.
    pub fn parse_station<'k>(&self, key: &'k str) -> Option<&'k str> {
        let name = key
            .strip_prefix(self.prefix.as_str())?
            .strip_prefix("/station/")?
            .strip_suffix("/alive")?;
        validate_id(name).ok().map(|()| name)
    }
}

/// What one of a station's tokens says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StationToken {
    /// `alive`: the station runs.
    Alive,
    /// `capacity/<n>`: its `max_vehicles`.
    Capacity(u32),
    /// `full`: it claims no more vehicles.
    Full,
    /// `saturated`: it drops more than its share of frames.
    Saturated,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_of_dots_only_are_refused() {
        for id in [".", "..", "..."] {
            assert!(validate_id(id).is_err(), "{id}");
        }
        assert!(validate_id("uav.1").is_ok());
        assert!(validate_id(".hidden").is_ok());
    }

    #[test]
    fn keys_round_trip_through_parse() {
        let k = Keys::new("site1/keepsight").unwrap();
        assert_eq!(k.pixels("uav1"), "site1/keepsight/uav/uav1/pixels");
        assert_eq!(k.parse_uav(&k.cmd("uav-7")).unwrap(), ("uav-7", Topic::Cmd));
        assert_eq!(k.all(Topic::Alive), "site1/keepsight/uav/*/alive");
        assert_eq!(k.fleet(), "site1/keepsight/fleet");
        assert_eq!(k.station_alive("ground"), "site1/keepsight/station/ground/alive");
        assert_eq!(k.parse_station("site1/keepsight/station/ground/alive"), Some("ground"));
        assert_eq!(k.parse_station("site1/keepsight/station/a/b/alive"), None);
        assert_eq!(k.parse_station("other/station/ground/alive"), None);
        let t = |key: &str| k.parse_station_token(key).map(|(n, t)| (n.to_owned(), t));
        assert_eq!(t(&k.station_alive("a")), Some(("a".to_owned(), StationToken::Alive)));
        assert_eq!(t(&k.station_full("a")), Some(("a".to_owned(), StationToken::Full)));
        assert_eq!(
            t(&k.station_saturated("a")),
            Some(("a".to_owned(), StationToken::Saturated))
        );
        assert_eq!(
            t(&k.station_capacity("a", 40)),
            Some(("a".to_owned(), StationToken::Capacity(40)))
        );
        assert_eq!(t("site1/keepsight/station/a/capacity/x"), None);
        assert_eq!(t("site1/keepsight/station/a/other"), None);
        assert_eq!(k.parse_claim(&k.claim("uav1", "a", 7)), Some(("uav1", "a", 7)));
        assert_eq!(
            k.parse_claim(&k.claim("uav1", "a", u64::MAX)),
            Some(("uav1", "a", u64::MAX))
        );
        assert_eq!(k.parse_claim("site1/keepsight/claim/uav1"), None);
        assert_eq!(k.parse_claim("site1/keepsight/claim/uav1/a"), None);
        assert_eq!(k.parse_claim("site1/keepsight/claim/uav1/a/+7"), None);
        assert_eq!(k.parse_claim("site1/keepsight/claim/uav1/a/18446744073709551616"), None);
    }

    #[test]
    fn bad_prefixes_ids_and_keys_are_refused() {
        for p in ["", "a//b", "/a", "a/", "a/*", "a$b", "x/#"] {
            assert!(Keys::new(p).is_err(), "{p}");
        }
        for id in ["", "a/b", "*", "a$", "x?", &"a".repeat(65)] {
            assert!(validate_id(id).is_err(), "{id}");
        }
        let k = Keys::default();
        assert!(k.parse_uav("keepsight/uav/a/b/pixels").is_err());
        assert!(k.parse_uav("keepsight/uav/a/nope").is_err());
        assert!(k.parse_uav("other/uav/a/pixels").is_err());
    }
}
