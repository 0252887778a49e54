#!/usr/bin/env python3
"""Read an MCAP file written by `keepsight export --mcap` with the `mcap`
package from PyPI (Foxglove's Python reader, nothing from keepsight) and
hold it against the native recording it came from, which this script reads
itself as JSON lines (docs/RECORDING.md).

Checks: every channel has a schema of encoding `jsonschema` and the message
encoding `json`; every message validates against its channel's schema
(`jsonschema`, the standard validator); per vehicle and kind the channel
holds exactly the recording's entries, in order, with log and publish times
equal to the entry's `t_rx` (within 1 us: the recording stores seconds as
a JSON float) and payloads equal to the entry's (floats within 1e-12
relative); each `state` with a position gives one `foxglove.FrameTransform`.
With `--record-schema` (the committed `docs/schemas/record.schema.json`),
every line of the recording itself is also validated against it.
Prints one JSON line; exits 1 naming the first mismatches.
"""

import argparse
import glob
import json
import os
import sys
from collections import defaultdict

import jsonschema
from mcap.reader import make_reader

TOPIC = {"command": "cmd"}


def same(a, b):
    """Equal JSON, numbers within 1e-12 relative: the recording's reader
    (serde_json without `float_roundtrip`) may move a float's last digit."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a == b or abs(a - b) <= 1e-12 * max(abs(a), abs(b))
    return a == b


def check_lines(entries, schema_path, failures):
    """Validate each native entry against the recording's line schema;
    returns how many were checked."""
    with open(schema_path, encoding="utf-8") as fh:
        doc = json.load(fh)
    cls = jsonschema.validators.validator_for(doc)
    cls.check_schema(doc)
    v = cls(doc)
    for e in entries:
        err = next(iter(v.iter_errors(e)), None)
        if err is not None:
            failures.append(f"recording seq {e.get('seq')} ({e.get('kind')}): {err.message}")
    return len(entries)


def recording(path):
    files = sorted(glob.glob(os.path.join(path, "*.jsonl"))) if os.path.isdir(path) else [path]
    entries = []
    for f in files:
        with open(f, encoding="utf-8") as fh:
            lines = fh.read().split("\n")
        header = json.loads(lines[0])
        assert header["schema"] == "keepsight.record/1", header
        for line in lines[1:]:
            if not line:
                continue
            try:
                entries.append(json.loads(line))
            except json.JSONDecodeError:
                pass  # a torn last line
    return entries


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mcap", required=True)
    ap.add_argument("--recording", required=True)
    ap.add_argument("--record-schema", help="validate each recording line against this JSON Schema")
    a = ap.parse_args()
    failures = []

    entries = recording(a.recording)
    lines_checked = check_lines(entries, a.record_schema, failures) if a.record_schema else 0
    expected = defaultdict(list)
    transforms = defaultdict(int)
    for e in entries:
        expected[f"/{e['id']}/{TOPIC.get(e['kind'], e['kind'])}"].append(e)
        p = e["payload"]
        if e["kind"] == "state" and p.get("x") is not None and p.get("y") is not None:
            transforms[f"/{e['id']}/tf"] += 1
        if e["kind"] == "state" and p.get("target_x") is not None and p.get("target_y") is not None:
            transforms[f"/{e['id']}/target_tf"] += 1

    got = defaultdict(list)
    validators = {}
    schemas_seen = {}
    with open(a.mcap, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            if schema is None or ch.schema_id == 0:
                failures.append(f"{ch.topic} has no schema")
                continue
            if schema.encoding != "jsonschema" or ch.message_encoding != "json":
                failures.append(f"{ch.topic}: schema encoding {schema.encoding}, message encoding {ch.message_encoding}")
            doc = json.loads(schema.data)
            jsonschema.validators.validator_for(doc).check_schema(doc)
            validators[cid] = jsonschema.validators.validator_for(doc)(doc)
            schemas_seen[ch.topic] = schema.name
        for schema, channel, message in reader.iter_messages():
            payload = json.loads(message.data)
            errors = list(validators[channel.id].iter_errors(payload)) if channel.id in validators else []
            if errors:
                failures.append(f"{channel.topic} message {message.sequence}: {errors[0].message}")
            got[channel.topic].append((message.log_time, message.publish_time, message.sequence, payload))

    for topic, entries in expected.items():
        msgs = got.get(topic, [])
        if len(msgs) != len(entries):
            failures.append(f"{topic}: {len(msgs)} messages, the recording has {len(entries)} entries")
            continue
        for e, (log, pub, seq, payload) in zip(entries, msgs):
            if abs(log / 1e9 - e["t_rx"]) > 1e-6 or abs(pub / 1e9 - e["t_rx"]) > 1e-6:
                failures.append(f"{topic} seq {e['seq']}: log/publish time {log}/{pub} ns, t_rx {e['t_rx']} s")
                break
            if seq != e["seq"] % 2**32 or not same(payload, e["payload"]):
                failures.append(f"{topic} seq {e['seq']}: message differs from the entry")
                break
    for topic, n in transforms.items():
        if len(got.get(topic, [])) != n or schemas_seen.get(topic) != "foxglove.FrameTransform":
            failures.append(f"{topic}: {len(got.get(topic, []))} {schemas_seen.get(topic)} messages, {n} positioned states")
    extra = set(got) - set(expected) - set(transforms)
    if extra:
        failures.append(f"channels with no recording entries: {sorted(extra)}")

    print(json.dumps({
        "channels": len(got),
        "messages": sum(len(v) for v in got.values()),
        "entries": sum(len(v) for v in expected.values()),
        "schemas": sorted(set(schemas_seen.values())),
        "lines_validated": lines_checked,
        "failures": failures[:20],
    }))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
