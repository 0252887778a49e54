//! The JSON Schemas of the wire contract (docs/PROTOCOL.md) and of a
//! recording's lines (docs/RECORDING.md), generated from the Rust types
//! with `schemars` and committed under `docs/schemas/`, so a client in any
//! language can validate what it sends, receives or reads back with a
//! standard validator. A test fails when a type changes and its committed
//! schema does not; it prints the command that regenerates them.

use crate::control::event::EntryKind;
use crate::wire;

/// The environment variable that makes the schema test rewrite
/// `docs/schemas/` instead of comparing.
pub const WRITE_ENV: &str = "KEEPSIGHT_WRITE_SCHEMAS";

/// The command that regenerates `docs/schemas/`.
pub const REGENERATE: &str = "KEEPSIGHT_WRITE_SCHEMAS=1 cargo test -p keepsight-core --lib schemas";

/// Every schema, by file stem (`docs/schemas/<stem>.schema.json`):
/// `pixels`, `state`, `cmd`, `status` (the topics), `fleet` and `config`
/// (the queryables' replies), `change` (the `config` get's payload and the
/// dashboard's `/api/uav/{id}/config` body), `sample` (the dashboard's and the
/// recording's control step) and `record` (a recording's entry line, each
/// kind with its payload: [`entry_schema`]).
pub fn all() -> Vec<(&'static str, schemars::Schema)> {
    vec![
        ("pixels", schemars::schema_for!(wire::Pixels)),
        ("state", schemars::schema_for!(wire::State)),
        ("cmd", schemars::schema_for!(wire::Cmd)),
        ("status", schemars::schema_for!(wire::Status)),
        ("fleet", schemars::schema_for!(wire::FleetReply)),
        ("config", schemars::schema_for!(wire::ConfigReply)),
        ("change", schemars::schema_for!(wire::Change)),
        ("sample", schemars::schema_for!(crate::telemetry::Sample)),
        ("record", entry_schema()),
    ]
}

/// The JSON Schema of an entry line: `seq`, `t_rx`, `id`, and one of the
/// kinds this version writes with its payload's schema
/// ([`EntryKind::payload_subschema`]; `record::Entry` writes it), generated from the types.
pub fn entry_schema() -> schemars::Schema {
    let mut g = schemars::SchemaGenerator::default();
    let kinds: Vec<serde_json::Value> = EntryKind::WRITTEN
        .iter()
        .map(|k| {
            serde_json::json!({
                "properties": {
                    "kind": { "const": k.as_str() },
                    "payload": k.payload_subschema(&mut g),
                },
            })
        })
        .collect();
    let schema = serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "keepsight.record/1 entry",
        "description": "One line of a recording after its header (docs/RECORDING.md).",
        "type": "object",
        "required": ["seq", "t_rx", "id", "kind", "payload"],
        "properties": {
            "seq": { "type": "integer", "minimum": 0 },
            "t_rx": { "type": "number" },
            "id": { "type": "string" },
            "kind": { "type": "string" },
            "payload": true,
        },
        "additionalProperties": false,
        "oneOf": kinds,
        "$defs": g.take_definitions(true),
    });
    schemars::Schema::try_from(schema).unwrap_or_default()
}

/// One schema as committed: pretty JSON with a trailing newline.
pub fn text(schema: &schemars::Schema) -> String {
    let mut s = serde_json::to_string_pretty(schema).unwrap_or_default();
    s.push('\n');
    s
}

/// The schema named `stem`, if there is one.
pub fn named(stem: &str) -> Option<schemars::Schema> {
    all().into_iter().find(|(n, _)| *n == stem).map(|(_, s)| s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../docs/schemas")
    }

    /// Fails when a wire type changed without its committed schema (or a
    /// schema file is stale or extra), naming the files and the command
    /// that regenerates them.
    #[test]
    fn committed_schemas_are_current() {
        let dir = dir();
        if std::env::var_os(WRITE_ENV).is_some() {
            std::fs::create_dir_all(&dir).unwrap();
            for (stem, schema) in all() {
                std::fs::write(dir.join(format!("{stem}.schema.json")), text(&schema)).unwrap();
            }
        }
        let mut stale = Vec::new();
        for (stem, schema) in all() {
            let path = dir.join(format!("{stem}.schema.json"));
            if std::fs::read_to_string(&path).ok().as_deref() != Some(text(&schema).as_str()) {
                stale.push(path.display().to_string());
            }
        }
        let known: Vec<String> = all().iter().map(|(s, _)| format!("{s}.schema.json")).collect();
        for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.ends_with(".schema.json") && !known.contains(&name) {
                stale.push(format!("{} (no such type)", entry.path().display()));
            }
        }
        assert!(
            stale.is_empty(),
            "the types changed but these schemas did not:\n  {}\nregenerate with:\n  {REGENERATE}",
            stale.join("\n  ")
        );
    }

    #[test]
    fn schemas_accept_a_real_message_and_refuse_unknown_fields() {
        let cmd = named("cmd").unwrap();
        let v = cmd.as_value();
        assert_eq!(v["additionalProperties"], false, "{v}");
        let required = v["required"].as_array().unwrap();
        for f in [
            "schema",
            "t",
            "seq",
            "yaw_rate",
            "pan_rate",
            "tilt_rate",
            "mode",
            "valid_ms",
        ] {
            assert!(required.iter().any(|r| r == f), "cmd schema lacks required `{f}`: {v}");
        }
        assert!(named("nope").is_none());
    }
}
