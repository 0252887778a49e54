//! What a recording holds: one [`Event`] per entry, one variant per entry
//! kind, each with its own payload type. The per-vehicle loop makes them
//! (as [`Effect::Record`](super::Effect::Record)), the station adds the
//! commands it published, the control steps and its own rejection tallies;
//! the replay (`control::replay`), the dashboard's replay and the MCAP
//! export read them back by matching on the variant, never by looking for
//! keys. Each kind's JSON Schema is generated from its payload type
//! ([`EntryKind::payload_schema`]).
//!
//! It owns the payload types and their JSON (`docs/RECORDING.md`),
//! including how an entry of an older recording maps onto them
//! ([`Event::decode`]). It does not own the file format (headers,
//! sequence numbers, rotation: `record`) and decides nothing about when an
//! event happens (the loop does).

use crate::config::Params;
use crate::controller::Method;
use crate::telemetry::OTHER_REJECTION;
use crate::wire::{Change, Cmd, Pixels, Sample, State};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use super::LoopConfig;

/// `$g.$m::<T>()` for the payload type `T` of kind `$kind`.
macro_rules! by_payload {
    ($kind:expr, $g:ident . $m:ident) => {
        match $kind {
            EntryKind::Pixels => $g.$m::<Pixels>(),
            EntryKind::State => $g.$m::<State>(),
            EntryKind::Command => $g.$m::<Cmd>(),
            EntryKind::Sample => $g.$m::<Sample>(),
            EntryKind::Vehicle => $g.$m::<VehicleEvent>(),
            EntryKind::Params => $g.$m::<ParamsEvent>(),
            EntryKind::Link => $g.$m::<LinkEvent>(),
            EntryKind::Restarted => $g.$m::<RestartedEvent>(),
            EntryKind::Uncommanded => $g.$m::<UncommandedEvent>(),
            EntryKind::Owner => $g.$m::<OwnerEvent>(),
            EntryKind::Commanding => $g.$m::<CommandingEvent>(),
            EntryKind::Paused => $g.$m::<PausedEvent>(),
            EntryKind::Change => $g.$m::<ChangeEvent>(),
            EntryKind::Rejected => $g.$m::<RejectedEvent>(),
            EntryKind::Other => $g.$m::<serde_json::Map<String, serde_json::Value>>(),
        }
    };
}

/// What an entry records: the tag of an [`Event`] (the entry's `kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EntryKind {
    /// An accepted `pixels` message.
    Pixels,
    /// An accepted `state` message.
    State,
    /// A published command.
    Command,
    /// One control step as the dashboard shows it.
    Sample,
    /// A vehicle appeared.
    Vehicle,
    /// The controller parameters changed.
    Params,
    /// The link state changed (alive, stale, forgotten).
    Link,
    /// A consistent restart of the vehicle's clock or `seq` reset the
    /// ordering.
    Restarted,
    /// The vehicle became uncommanded, or commanded again.
    Uncommanded,
    /// The owning station changed, or this station's standing as heir.
    Owner,
    /// This station, as a standby, took command or handed it back.
    Commanding,
    /// The operator paused or resumed the vehicle.
    Paused,
    /// A change of the vehicle's configuration, as received, and whether
    /// it was refused.
    Change,
    /// Rejections counted since the last such entry.
    Rejected,
    /// A kind this reader does not know (written by a newer station).
    Other,
}

impl EntryKind {
    /// Every kind this version writes, in the order of `docs/RECORDING.md`.
    pub const WRITTEN: [EntryKind; 14] = [
        EntryKind::Pixels,
        EntryKind::State,
        EntryKind::Command,
        EntryKind::Sample,
        EntryKind::Vehicle,
        EntryKind::Params,
        EntryKind::Link,
        EntryKind::Restarted,
        EntryKind::Uncommanded,
        EntryKind::Owner,
        EntryKind::Commanding,
        EntryKind::Paused,
        EntryKind::Change,
        EntryKind::Rejected,
    ];

    /// The entry's `kind` string (`other` for [`EntryKind::Other`]).
    pub fn as_str(self) -> &'static str {
        match self {
            EntryKind::Pixels => "pixels",
            EntryKind::State => "state",
            EntryKind::Command => "command",
            EntryKind::Sample => "sample",
            EntryKind::Vehicle => "vehicle",
            EntryKind::Params => "params",
            EntryKind::Link => "link",
            EntryKind::Restarted => "restarted",
            EntryKind::Uncommanded => "uncommanded",
            EntryKind::Owner => "owner",
            EntryKind::Commanding => "commanding",
            EntryKind::Paused => "paused",
            EntryKind::Change => "change",
            EntryKind::Rejected => "rejected",
            EntryKind::Other => "other",
        }
    }

    /// The kind a `kind` string names ([`EntryKind::Other`] when unknown).
    pub fn of(kind: &str) -> Self {
        EntryKind::WRITTEN
            .into_iter()
            .find(|k| k.as_str() == kind)
            .unwrap_or(EntryKind::Other)
    }

    /// The JSON Schema of this kind's payload, generated from its type
    /// (any JSON object for [`EntryKind::Other`]): a root schema, as the
    /// MCAP export gives each channel.
    pub fn payload_schema(self) -> schemars::Schema {
        let g = schemars::SchemaGenerator::default();
        by_payload!(self, g.into_root_schema_for)
    }

    /// This kind's payload schema inside a larger one: a reference into
    /// the definitions `g` collects (the recording's line schema).
    pub fn payload_subschema(self, g: &mut schemars::SchemaGenerator) -> schemars::Schema {
        by_payload!(self, g.subschema_for)
    }

    /// The name of this kind's payload schema (the MCAP schema name).
    pub fn schema_name(self) -> &'static str {
        match self {
            EntryKind::Pixels => "keepsight.Pixels",
            EntryKind::State => "keepsight.State",
            EntryKind::Command => "keepsight.Cmd",
            EntryKind::Sample => "keepsight.Sample",
            EntryKind::Vehicle => "keepsight.VehicleEvent",
            EntryKind::Params => "keepsight.ParamsEvent",
            EntryKind::Link => "keepsight.LinkEvent",
            EntryKind::Restarted => "keepsight.RestartedEvent",
            EntryKind::Uncommanded => "keepsight.UncommandedEvent",
            EntryKind::Owner => "keepsight.OwnerEvent",
            EntryKind::Commanding => "keepsight.CommandingEvent",
            EntryKind::Paused => "keepsight.PausedEvent",
            EntryKind::Change => "keepsight.ChangeEvent",
            EntryKind::Rejected => "keepsight.RejectedEvent",
            EntryKind::Other => "keepsight.OtherEvent",
        }
    }
}

/// The payload of a `vehicle` entry: the controller, its parameters and
/// the loop's settings, so that the session replays through the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.VehicleEvent")]
pub struct VehicleEvent {
    /// The controller method the vehicle gets (its command-line name).
    #[schemars(with = "String")]
    pub method: Method,
    /// The controller parameters it starts with (as `config/default.toml`);
    /// absent in recordings made before the replay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<serde_json::Map<String, serde_json::Value>>")]
    pub params: Option<Params>,
    /// The per-vehicle loop's settings ([`LoopConfig`]); absent in
    /// recordings made before the replay.
    #[serde(default, rename = "loop", skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<serde_json::Map<String, serde_json::Value>>")]
    pub loop_config: Option<LoopConfig>,
}

/// The payload of a `params` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.ParamsEvent")]
pub struct ParamsEvent {
    /// The controller parameters now in force (as `config/default.toml`).
    #[schemars(with = "serde_json::Map<String, serde_json::Value>")]
    pub params: Params,
}

/// A link state as the recording names it: the wire's two
/// ([`LinkState`](crate::wire::LinkState)) and the end of a stale spell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LinkChange {
    /// Fresh data from a stale vehicle: control resumes.
    Alive,
    /// No data within `data_timeout_ms`, or the liveliness token vanished.
    Stale,
    /// Stale for `forget_stale_s`: the station forgets the vehicle.
    Forgotten,
}

/// The payload of a `link` entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.LinkEvent")]
pub struct LinkEvent {
    /// The new link state.
    pub link: LinkChange,
}

/// Which of a vehicle's streams restarted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Stream {
    /// Its `pixels` (time and `seq`).
    Pixels,
    /// Its `state` (time).
    State,
}

/// The payload of a `restarted` entry: three consistent refused messages
/// of `stream` were taken as a restart of the vehicle's clock or `seq`,
/// and the ordering, the history and the controller started over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.RestartedEvent")]
pub struct RestartedEvent {
    /// The stream whose clock or sequence restarted.
    pub stream: Stream,
}

/// The payload of an `uncommanded` entry.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.UncommandedEvent")]
pub struct UncommandedEvent {
    /// Why the alive vehicle is not under this station's control, in
    /// words; `null` when it is commanded again.
    pub reason: Option<String>,
}

/// The payload of an `owner` entry (several stations: `docs/PROTOCOL.md`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.OwnerEvent")]
pub struct OwnerEvent {
    /// The owning station by the ownership rule; `null` when no alive
    /// station takes the vehicle.
    pub owner: Option<String>,
    /// Whether this station stands by as the heir (runs the controller,
    /// takes over a silent owner).
    pub heir: bool,
}

/// The payload of a `commanding` entry: a standby took command from a
/// silent owner (`true`, with the term it claimed) or handed it back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.CommandingEvent")]
pub struct CommandingEvent {
    /// Whether this station now commands the vehicle.
    pub commanding: bool,
    /// The term of its commands, when it took command.
    pub term: Option<u64>,
}

/// The payload of a `paused` entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.PausedEvent")]
pub struct PausedEvent {
    /// Whether the operator paused the vehicle (loiter, gimbal held).
    pub paused: bool,
}

/// The payload of a `change` entry: a change of the vehicle's
/// configuration as the loop received it (the operator's, a `config`
/// get's, another station's forward), written before the `params` and
/// `paused` entries it brings about.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.ChangeEvent")]
pub struct ChangeEvent {
    /// The change.
    pub change: Change,
    /// Why it was refused, naming the field; `null` when it is in force.
    pub refused: Option<String>,
}

/// The payload of a `rejected` entry: the rejections counted since the
/// last one (at most one entry per vehicle per second).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(title = "keepsight.RejectedEvent")]
pub struct RejectedEvent {
    /// The last reason, in words.
    pub reason: String,
    /// How many messages were rejected.
    pub n: u64,
    /// How many of each kind (`pixels:order`, `station:queue_full`, ...).
    pub counts: BTreeMap<String, u64>,
}

/// One recording entry's content, by kind (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// An accepted `pixels` message.
    Pixels(Pixels),
    /// An accepted `state` message.
    State(Box<State>),
    /// A command the station published.
    Command(Cmd),
    /// One control step as the dashboard shows it.
    Sample(Box<Sample>),
    /// A vehicle appeared.
    Vehicle(Box<VehicleEvent>),
    /// The controller parameters changed.
    Params(Box<ParamsEvent>),
    /// The link state changed.
    Link(LinkEvent),
    /// The vehicle's clock or sequence restarted.
    Restarted(RestartedEvent),
    /// The vehicle became uncommanded, or commanded again.
    Uncommanded(UncommandedEvent),
    /// The owner changed.
    Owner(OwnerEvent),
    /// This station took command as a standby, or handed it back.
    Commanding(CommandingEvent),
    /// The operator paused or resumed.
    Paused(PausedEvent),
    /// A change of the configuration, as received.
    Change(Box<ChangeEvent>),
    /// Rejections counted.
    Rejected(RejectedEvent),
    /// A kind this reader does not know, kept as read.
    Other {
        /// The entry's `kind`.
        kind: String,
        /// The entry's payload.
        payload: serde_json::Value,
    },
}

impl Event {
    /// This event's kind.
    pub fn kind(&self) -> EntryKind {
        match self {
            Event::Pixels(_) => EntryKind::Pixels,
            Event::State(_) => EntryKind::State,
            Event::Command(_) => EntryKind::Command,
            Event::Sample(_) => EntryKind::Sample,
            Event::Vehicle(_) => EntryKind::Vehicle,
            Event::Params(_) => EntryKind::Params,
            Event::Link(_) => EntryKind::Link,
            Event::Restarted(_) => EntryKind::Restarted,
            Event::Uncommanded(_) => EntryKind::Uncommanded,
            Event::Owner(_) => EntryKind::Owner,
            Event::Commanding(_) => EntryKind::Commanding,
            Event::Paused(_) => EntryKind::Paused,
            Event::Change(_) => EntryKind::Change,
            Event::Rejected(_) => EntryKind::Rejected,
            Event::Other { .. } => EntryKind::Other,
        }
    }

    /// The entry's `kind` string: the kind's, or an unknown kind as read.
    pub fn kind_str(&self) -> &str {
        match self {
            Event::Other { kind, .. } => kind,
            e => e.kind().as_str(),
        }
    }

    /// The payload alone, serialisable (what the entry's `payload` holds).
    pub fn payload(&self) -> EventPayload<'_> {
        EventPayload(self)
    }

    /// The event an entry of `kind` with `payload` records. Entries of
    /// older recordings map onto today's kinds: a `link` entry that also
    /// names `restarted`, `uncommanded`, `owner` or `commanding` (one kind
    /// for all of them before) is that kind's event, and a `rejected` entry
    /// of a single message (`{"reason": ...}`, no count) counts one of
    /// kind `other`.
    ///
    /// # Errors
    /// A payload that is not of its kind's shape, in words.
    pub fn decode(kind: &str, payload: serde_json::Value) -> Result<Event, String> {
        let known = EntryKind::of(kind);
        let event = match known {
            EntryKind::Pixels => from(payload).map(Event::Pixels),
            EntryKind::State => from(payload).map(|s| Event::State(Box::new(s))),
            EntryKind::Command => from(payload).map(Event::Command),
            EntryKind::Sample => from(payload).map(|s| Event::Sample(Box::new(s))),
            EntryKind::Vehicle => from(payload).map(|v| Event::Vehicle(Box::new(v))),
            EntryKind::Params => from(payload).map(|p| Event::Params(Box::new(p))),
            EntryKind::Link => legacy_link(payload),
            EntryKind::Restarted => from(payload).map(Event::Restarted),
            EntryKind::Uncommanded => from(payload).map(Event::Uncommanded),
            EntryKind::Owner => from(payload).map(Event::Owner),
            EntryKind::Commanding => from(payload).map(Event::Commanding),
            EntryKind::Paused => from(payload).map(Event::Paused),
            EntryKind::Change => from(payload).map(|c| Event::Change(Box::new(c))),
            EntryKind::Rejected => legacy_rejected(payload),
            EntryKind::Other => Ok(Event::Other {
                kind: kind.to_owned(),
                payload,
            }),
        };
        event.map_err(|e| format!("a `{kind}` payload: {e}"))
    }
}

fn from<T: serde::de::DeserializeOwned>(payload: serde_json::Value) -> Result<T, String> {
    serde_json::from_value(payload).map_err(|e| e.to_string())
}

/// A `link` payload: today's `{"link": ...}`, or one of the shapes the
/// kinds `restarted`, `uncommanded`, `owner` and `commanding` had inside
/// `link` before they were kinds of their own (told apart here, and only
/// here, by the key each had beside `link`).
fn legacy_link(payload: serde_json::Value) -> Result<Event, String> {
    let has = |k: &str| payload.get(k).is_some();
    if has("restarted") {
        let stream = payload.get("restarted").cloned().unwrap_or_default();
        Ok(Event::Restarted(RestartedEvent { stream: from(stream)? }))
    } else if has("uncommanded") {
        let reason = payload.get("uncommanded").cloned().unwrap_or_default();
        Ok(Event::Uncommanded(UncommandedEvent { reason: from(reason)? }))
    } else if has("owner") {
        let owner = payload.get("owner").cloned().unwrap_or_default();
        // Before heirs, every standby ran the controller: an heir.
        let heir = payload.get("heir").and_then(serde_json::Value::as_bool) != Some(false);
        Ok(Event::Owner(OwnerEvent {
            owner: from(owner)?,
            heir,
        }))
    } else if has("commanding") {
        let mut c: CommandingEvent = from(payload)?;
        if !c.commanding {
            c.term = None;
        }
        Ok(Event::Commanding(c))
    } else {
        from(payload).map(Event::Link)
    }
}

/// A `rejected` payload: a tally, or (older recordings) one message.
fn legacy_rejected(payload: serde_json::Value) -> Result<Event, String> {
    if payload.get("n").is_some() {
        return from(payload).map(Event::Rejected);
    }
    #[derive(Deserialize)]
    struct One {
        reason: String,
    }
    let one: One = from(payload)?;
    Ok(Event::Rejected(RejectedEvent {
        reason: one.reason,
        n: 1,
        counts: BTreeMap::from([(OTHER_REJECTION.to_owned(), 1)]),
    }))
}

/// An [`Event`]'s payload as its JSON ([`Event::payload`]).
#[derive(Debug, Clone, Copy)]
pub struct EventPayload<'a>(&'a Event);

impl Serialize for EventPayload<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            Event::Pixels(x) => x.serialize(s),
            Event::State(x) => x.serialize(s),
            Event::Command(x) => x.serialize(s),
            Event::Sample(x) => x.serialize(s),
            Event::Vehicle(x) => x.serialize(s),
            Event::Params(x) => x.serialize(s),
            Event::Link(x) => x.serialize(s),
            Event::Restarted(x) => x.serialize(s),
            Event::Uncommanded(x) => x.serialize(s),
            Event::Owner(x) => x.serialize(s),
            Event::Commanding(x) => x.serialize(s),
            Event::Paused(x) => x.serialize(s),
            Event::Change(x) => x.serialize(s),
            Event::Rejected(x) => x.serialize(s),
            Event::Other { payload, .. } => payload.serialize(s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// Today's link shapes and yesterday's, each to its one kind.
    #[test]
    fn older_link_entries_map_onto_their_kinds() {
        let cases = [
            (json!({"link": "stale"}), EntryKind::Link),
            (json!({"link": "forgotten"}), EntryKind::Link),
            (json!({"link": "alive", "restarted": "pixels"}), EntryKind::Restarted),
            (json!({"link": "alive", "uncommanded": null}), EntryKind::Uncommanded),
            (json!({"link": "stale", "owner": "b", "heir": false}), EntryKind::Owner),
            (
                json!({"link": "alive", "commanding": true, "term": 7}),
                EntryKind::Commanding,
            ),
        ];
        for (payload, kind) in cases {
            let e = Event::decode("link", payload.clone()).unwrap();
            assert_eq!(e.kind(), kind, "{payload}");
        }
        assert_eq!(
            Event::decode("link", json!({"link": "alive", "owner": "b"})).unwrap(),
            Event::Owner(OwnerEvent {
                owner: Some("b".into()),
                heir: true
            }),
            "a recording from before heirs: every standby was one"
        );
        let err = Event::decode("link", json!({"link": "gone"})).unwrap_err();
        assert!(err.contains("`link`") && err.contains("gone"), "{err}");
    }

    #[test]
    fn a_single_rejection_counts_one_and_unknown_kinds_are_kept() {
        let Event::Rejected(r) = Event::decode("rejected", json!({"reason": "x"})).unwrap() else {
            panic!("not a rejection");
        };
        assert_eq!((r.n, r.counts[OTHER_REJECTION]), (1, 1));
        let e = Event::decode("future_kind", json!({"a": 1})).unwrap();
        assert_eq!((e.kind(), e.kind_str()), (EntryKind::Other, "future_kind"));
        assert_eq!(serde_json::to_value(e.payload()).unwrap(), json!({"a": 1}));
    }

    /// Every kind's name reads back as that kind, and each payload schema
    /// names its type.
    #[test]
    fn kinds_and_schemas_agree() {
        for k in EntryKind::WRITTEN {
            assert_eq!(EntryKind::of(k.as_str()), k);
            assert!(k.payload_schema().as_value().is_object(), "{k:?}");
        }
        assert_eq!(
            EntryKind::Link.payload_schema().as_value()["title"],
            EntryKind::Link.schema_name()
        );
    }
}
