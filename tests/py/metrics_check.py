#!/usr/bin/env python3
"""Scrape a live station's `/metrics` and hold it against the station's
`fleet` queryable, with nothing from keepsight: the Prometheus project's
own Python text parser (`prometheus_client.parser`) and the eclipse-zenoh
client.

It first sends one malformed `pixels` message for a vehicle (so a
rejection kind is counted), then queries the fleet, scrapes, and queries the
fleet again. Every per-vehicle counter the scrape shows must lie between the
two fleet answers (the demo keeps flying in between), the histograms must
count one observation per accepted frame, and the vehicles-by-state gauge
must add up to the fleet. Prints one JSON line; exits 1 naming the first
mismatch.
"""

import argparse
import json
import os
import sys
import time
import urllib.request

import jsonschema
import zenoh
from prometheus_client.parser import text_string_to_metric_families

with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "schemas",
                       "fleet.schema.json"), encoding="utf-8") as _f:
    FLEET_SCHEMA = json.load(_f)


def fleet(session, prefix):
    """The fleet queryable's answer, validated against docs/schemas/fleet.schema.json."""
    for reply in session.get(f"{prefix}/fleet", timeout=5.0):
        if reply.ok is not None:
            msg = json.loads(reply.ok.payload.to_string())
            jsonschema.validate(msg, FLEET_SCHEMA)
            return {v["id"]: v for v in msg["vehicles"]}
    raise SystemExit("no answer from the fleet queryable")


def scrape(url):
    with urllib.request.urlopen(url, timeout=5) as r:
        ctype = r.headers.get("Content-Type", "")
        text = r.read().decode("utf-8")
    if not ctype.startswith("text/plain"):
        raise SystemExit(f"/metrics Content-Type is {ctype!r}, not the text format")
    samples = {}
    types = {}
    for family in text_string_to_metric_families(text):
        types[family.name] = family.type
        for s in family.samples:
            key = (s.name, tuple(sorted(s.labels.items())))
            if key in samples:
                raise SystemExit(f"duplicate sample {key}")
            samples[key] = s.value
    return samples, types


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--metrics", required=True, help="http://HOST:PORT/metrics")
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--prefix", required=True)
    ap.add_argument("--reject", default="uav1", help="vehicle to send one malformed pixels message for")
    a = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([a.endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    failures = []

    def check(ok, what):
        if not ok:
            failures.append(what)

    session.put(f"{a.prefix}/uav/{a.reject}/pixels", b"{not json")
    deadline = time.monotonic() + 10
    while True:
        before = fleet(session, a.prefix)
        v = before.get(a.reject)
        if v and v["rejected"] >= 1:
            break
        if time.monotonic() > deadline:
            raise SystemExit(f"the malformed message to {a.reject} was never counted: {v}")
        time.sleep(0.2)
    samples, types = scrape(a.metrics)
    after = fleet(session, a.prefix)
    session.close()

    def value(name, **labels):
        return samples.get((name, tuple(sorted(labels.items()))))

    for name in ["keepsight_frames", "keepsight_commands", "keepsight_mode_switches",
                 "keepsight_rejections", "keepsight_fallbacks", "keepsight_failsafes",
                 "keepsight_autopilot_refusals",
                 "keepsight_outside_range_seconds"]:
        check(types.get(name) == "counter", f"{name} is {types.get(name)}, not a counter")
    for name in ["keepsight_solve_time_seconds", "keepsight_frame_latency_seconds", "keepsight_frame_wait_seconds"]:
        check(types.get(name) == "histogram", f"{name} is {types.get(name)}, not a histogram")

    ids = sorted(after)
    check(sorted(before) == ids, f"the fleet changed its vehicles: {sorted(before)} -> {ids}")
    for vid in ids:
        b, f = before[vid], after[vid]
        for field, metric in [("frames", "keepsight_frames_total"), ("commands", "keepsight_commands_total"),
                              ("mode_switches", "keepsight_mode_switches_total")]:
            m = value(metric, vehicle=vid)
            check(m is not None and b[field] <= m <= f[field],
                  f"{metric}{{vehicle={vid}}} = {m}, fleet said {b[field]} then {f[field]}")
        kinds = {dict(k[1])["kind"]: val for k, val in samples.items()
                 if k[0] == "keepsight_rejections_total" and dict(k[1]).get("vehicle") == vid}
        total = sum(kinds.values())
        check(b["rejected"] <= total <= f["rejected"],
              f"rejections of {vid} add up to {total}, fleet said {b['rejected']} then {f['rejected']}")
        for hist in ["keepsight_solve_time_seconds", "keepsight_frame_latency_seconds"]:
            count = value(f"{hist}_count", vehicle=vid)
            inf = value(f"{hist}_bucket", vehicle=vid, le="+Inf")
            check(count is not None and count == inf, f"{hist}{{vehicle={vid}}} count {count} != +Inf bucket {inf}")
            check(count is not None and b["frames"] <= count <= f["frames"] + 1,
                  f"{hist}{{vehicle={vid}}} counted {count} steps, fleet said {b['frames']} then {f['frames']} frames")
            buckets = sorted(((float(dict(k[1])["le"]), val) for k, val in samples.items()
                              if k[0] == f"{hist}_bucket" and dict(k[1]).get("vehicle") == vid))
            check(all(x[1] <= y[1] for x, y in zip(buckets, buckets[1:])), f"{hist} buckets not cumulative: {buckets}")
        # Every frame taken by the task waited first: as many waits as
        # steps, more when some were dropped as late.
        waits = value("keepsight_frame_wait_seconds_count", vehicle=vid)
        steps = value("keepsight_frame_latency_seconds_count", vehicle=vid)
        check(waits is not None and steps is not None and waits >= steps,
              f"keepsight_frame_wait_seconds{{vehicle={vid}}} counted {waits} frames for {steps} steps")
        check(waits == value("keepsight_frame_wait_seconds_bucket", vehicle=vid, le="+Inf"),
              f"keepsight_frame_wait_seconds{{vehicle={vid}}} count {waits} != its +Inf bucket")
    rejected_kind = {dict(k[1])["kind"] for k in samples
                     if k[0] == "keepsight_rejections_total" and dict(k[1]).get("vehicle") == a.reject}
    check("pixels:malformed" in rejected_kind, f"no pixels:malformed rejection for {a.reject}: {rejected_kind}")
    states = {dict(k[1])["state"]: val for k, val in samples.items() if k[0] == "keepsight_vehicles"}
    check(sum(states.values()) == len(ids), f"vehicles by state {states} do not add up to {len(ids)}")
    check(value("keepsight_station_session_up") == 1, "keepsight_station_session_up is not 1")

    out = {
        "vehicles": ids,
        "frames": {vid: value("keepsight_frames_total", vehicle=vid) for vid in ids},
        "rejection_kinds": sorted(rejected_kind),
        "states": states,
        "recording_bytes": value("keepsight_recording_bytes"),
        "series": len(samples),
        "failures": failures,
    }
    print(json.dumps(out))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
